"""Text tables for run metrics and closed-loop analysis (shared by every command)."""
from __future__ import annotations

import math

from ..core.bridge.protocol import MAX_ANSWER_CYCLES


def _fmt_list(values, digits=4):
    return ', '.join(f'{v:.{digits}f}' for v in values)


def _verdict(metrics: dict) -> str:
    ends = f"log ends at t = {metrics['duration_s']:.3f} s (truncated)"
    if metrics.get('fell'):
        # a run ends at its fall by design; only a cut file is called truncated
        return 'NO (fell or diverged)' + (f'; {ends}' if metrics.get('truncated') else '')
    if not metrics.get('complete', True):
        return f'{ends}; upright in all it holds'
    return 'yes'


def format_metrics(metrics: dict, joint_names) -> str:
    """Summary of one run: what a control engineer checks first."""
    act = joint_names[1:]
    ref = joint_names[2:]
    rows = [
        ('scenario / mode', f"{metrics['scenario']} / {metrics['mode']}"),
        ('duration (s), samples', f"{metrics['duration_s']:.3f}, {metrics['samples']}"),
        ('stayed upright', _verdict(metrics)),
        ('max |θ1 - θ10| (deg)', f"{metrics['max_passive_excursion_deg']:.3f}"),
        ('max |θ2 - θ20| (deg)', f"{metrics['max_knee_excursion_deg']:.3f}"),
        ('leg error RMS from balance (deg)', f"{metrics['leg_error_rms_deg']:.3f}"),
        ('tip error RMS from balance (mm)', f"{metrics['tip_error_rms_mm']:.3f}"),
        ('tip error RMS from (θ10, θ20) (mm)',
         f"{metrics['tip_error_operating_point_rms_mm']:.3f}"),
        (f"tracking RMS {'/'.join(ref)} (deg)", _fmt_list(metrics['tracking_rms_deg'])),
        (f"peak torque {'/'.join(act)} (N·m)", _fmt_list(metrics['peak_torque_Nm'])),
        (f"saturation time {'/'.join(act)} (s)", _fmt_list(metrics['saturation_time_s'], 3)),
    ]
    width = max(len(r[0]) for r in rows)
    return '\n'.join(f'  {name:<{width}}  {value}' for name, value in rows)


def format_completeness(rows) -> str:
    """Per topic: the samples the log holds of those the run published; gaps named."""
    gaps = [(t, held, n) for t, held, n in rows if held < n]
    text = '  samples held / published: ' + ', '.join(
        f'{topic} {held}/{n}' for topic, held, n in rows)
    if gaps:
        text += '\n  MISSING from the log: ' + ', '.join(
            f'{topic} {n - held} samples' for topic, held, n in gaps)
    return text


def format_link(values: dict) -> str:
    """
    Say when the answers acted on the robot, from the bridge's last /diagnostics values.

    Each answer acts `answer_cycles` after its sample if it reaches the Nucleo in time, later
    if not. Where most act later, the link (the ST-LINK's USB, the PC) is slower than the
    delay the controllers compensate, and the line says which delay to ask for instead.
    """
    after = {int(k.rstrip('+')): int(n) for k, n in
             (item.split(':') for item in values.get('applied_after_samples', '').split())}
    if not after:
        return '  answers on their cycle: none applied'
    asked = int(values['answer_cycles'])
    text = (f"  answers on their cycle ({asked} after their sample): "
            f"{values['on_intended_cycle_percent']} % (acted after: "
            + ', '.join(f'{k}: {n}' for k, n in sorted(after.items())) + ')')
    usual = max(after, key=after.get)
    if usual > MAX_ANSWER_CYCLES:
        text += (f'\n  most answers acted {usual} or more cycles after their sample, beyond '
                 f'the {MAX_ANSWER_CYCLES} the protocol allows: the link is too slow for '
                 'this sample rate')
    elif usual > asked:
        text += (f'\n  most answers acted {usual} cycles after their sample, the controllers '
                 f'compensate {asked}: run with --set actuators.delay_samples={usual}')
    return text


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


def format_comparison(spreads: dict, metric: str, unit: str) -> str:
    """
    Table of one figure across modes (`montecarlo.spread` each), best median first.

    Each row: the median [min .. max] over the seeds that stayed upright, the falls as a
    count, and the margin of the next row's median.
    """
    def median(item):
        figure = item[1][metric]
        return math.inf if figure is None else figure['median']
    ordered = sorted(spreads.items(), key=median)
    lines = [f'  {metric} ({unit}), best first:']
    for i, (mode, s) in enumerate(ordered):
        figure = s[metric]
        falls = f"  falls in {s['falls']} of {s['runs']}" if s['falls'] else ''
        if figure is None:
            lines.append(f'    {mode:<5} {"-":>10}{falls}')
            continue
        value = figure['median']
        spread = (f" [{figure['min']:.3f} .. {figure['max']:.3f}]"
                  if s['runs'] - s['falls'] > 1 else '')
        margin = ''
        if i + 1 < len(ordered) and ordered[i + 1][1][metric] is not None:
            other = ordered[i + 1][1][metric]['median']
            ratio = other / value if value > 0 else math.inf
            margin = (f'   {ordered[i + 1][0]} is {other - value:+.3f} {unit} '
                      f'({ratio:.2f}x) worse')
        lines.append(f'    {mode:<5} {value:10.3f}{spread}{falls}{margin}')
    return '\n'.join(lines)


def format_loop_poles(mode: str, poles) -> str:
    """One line per mode of the whole-loop analysis (sim.loop_analysis.LoopPoles)."""
    slow = poles.slowest
    verdict = 'STABLE' if poles.stable else 'UNSTABLE'
    period = f', period {poles.period_samples} samples' if poles.period_samples > 1 else ''
    return (f'  {mode:<5} {verdict:<8} slowest pole {slow.real:+.3f}{slow.imag:+.3f}j rad/s '
            f'({len(poles.poles)} poles{period})')


def format_study(report: dict) -> str:
    """Table of a Monte-Carlo study: one row per controller."""
    vary = ', '.join(f'{k} ±{v}' for k, v in report['vary'].items()) or 'nothing'
    lines = [f"Monte Carlo: {report['scenario']}"
             + (f" with profile {report['profile']}" if report['profile'] else '')
             + f", {report['runs']} runs, seed {report['seed']}, varying {vary}"]
    head = (f"  {'mode':<5} {'upright':>8} {'success':>8} {'saturated':>9} "
            f"{'|θ1-θ10| max (deg) med/p95/max':>30} {'θ3.. RMS (deg) med/max':>23} "
            f"{'tip RMS (mm) med':>17} {'knee peak (N·m) max':>20}")
    lines.append(head)

    def fmt(value, digits=2):
        return '-' if value is None else f'{value:.{digits}f}'
    for mode, s in report['modes'].items():
        exc, trk = s['max_excursion_deg'], s['tracking_rms_deg']
        lines.append(
            f"  {mode:<5} {100 * s['upright_rate']:7.1f}% {100 * s['success_rate']:7.1f}% "
            f"{100 * s['saturated_rate']:8.1f}% "
            f"{fmt(exc['median']):>12}/{fmt(exc['p95'])}/{fmt(exc['max'])} "
            f"{fmt(trk['median'], 3):>13}/{fmt(trk['max'], 3)} "
            f"{fmt(s['tip_error_rms_mm']['median']):>17} "
            f"{fmt(s['peak_knee_torque_Nm']['max'], 3):>20}")
    threshold = next(iter(report['modes'].values()))['success_threshold_deg']
    lines.append(f'  (success: upright to the end with |θ1 - θ10| <= {threshold:g} deg; '
                 'saturated: the controller asked for more than a torque limit at least once)')
    return '\n'.join(lines)
