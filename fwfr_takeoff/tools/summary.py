"""Text tables for run metrics and closed-loop analysis (shared by every command)."""
from __future__ import annotations

import math


def _fmt_list(values, digits=4):
    return ', '.join(f'{v:.{digits}f}' for v in values)


def format_metrics(metrics: dict, joint_names) -> str:
    """Summary of one run: what a control engineer checks first."""
    act = joint_names[1:]
    ref = joint_names[2:]
    rows = [
        ('scenario / mode', f"{metrics['scenario']} / {metrics['mode']}"),
        ('duration (s), samples', f"{metrics['duration_s']:.3f}, {metrics['samples']}"),
        ('stayed upright', 'yes' if metrics['upright'] else 'NO (fell or diverged)'),
        ('max |θ1 - θ10| (deg)', f"{metrics['max_passive_excursion_deg']:.3f}"),
        ('max |θ2 - θ20| (deg)', f"{metrics['max_knee_excursion_deg']:.3f}"),
        ('leg error RMS |q12 - q12_0| (deg)', f"{metrics['leg_error_rms_deg']:.3f}"),
        ('tip error RMS (mm)', f"{metrics['tip_error_rms_mm']:.3f}"),
        (f"tracking RMS {'/'.join(ref)} (deg)", _fmt_list(metrics['tracking_rms_deg'])),
        (f"peak torque {'/'.join(act)} (N·m)", _fmt_list(metrics['peak_torque_Nm'])),
        (f"saturation time {'/'.join(act)} (s)", _fmt_list(metrics['saturation_time_s'], 3)),
    ]
    width = max(len(r[0]) for r in rows)
    return '\n'.join(f'  {name:<{width}}  {value}' for name, value in rows)


def format_poles(result) -> str:
    poles = result.poles
    kind = ('continuous' if result.sample_period == 0
            else f'sampled at h = {result.sample_period} s')
    verdict = 'STABLE' if result.stable else 'UNSTABLE'
    slow = result.slowest
    lines = [f'  {result.mode} ({kind}): {verdict}, slowest pole {slow.real:+.3f}'
             f'{slow.imag:+.3f}j rad/s']
    if len(poles) <= 12:
        lines.append('    poles: ' + ', '.join(f'{p.real:+.2f}{p.imag:+.2f}j' for p in poles))
    return '\n'.join(lines)


def format_comparison(results: dict, metric: str, unit: str) -> str:
    """Table of one metric across modes, sorted, with the margins between neighbours."""
    ordered = sorted(results.items(), key=lambda kv: kv[1][metric])
    lines = [f'  {metric} ({unit}), best first:']
    for i, (mode, m) in enumerate(ordered):
        value = m[metric]
        margin = ''
        if i + 1 < len(ordered):
            other = ordered[i + 1][1][metric]
            ratio = other / value if value > 0 else math.inf
            margin = (f'   {ordered[i + 1][0]} is {other - value:+.3f} {unit} '
                      f'({ratio:.2f}x) worse')
        upright = '' if m['upright'] else '  (fell)'
        lines.append(f'    {mode:<5} {value:10.3f}{upright}{margin}')
    return '\n'.join(lines)
