"""
Paper-style figures from any log (matplotlib, written as PNG without a display).

* `plot_run`: like the paper's Fig. 3: joint angles with the equilibrium / references,
  torques with their limits, the GPI observer's disturbance estimate ẑ, and the tracking
  errors. A truncated log plots up to its last complete sample.
* `plot_comparison`: like Fig. 4: the angles and the tip tracking error of several runs
  (none / LQR / ADRC) of one scenario on one figure.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..core import contract as ifc  # noqa: E402
from ..core.logs.mcap_log import LogError  # noqa: E402
from ..core.sim.metrics import tip_error  # noqa: E402
from .logfiles import load_run  # noqa: E402

GREEK = ['θ1', 'θ2', 'θ3', 'θ4', 'θ5', 'θ6', 'θ7', 'θ8']


def _tip_error_mm(scenario, series):
    return 1e3 * tip_error(scenario, series['q'], series['reference'])


def run_figure(scenario, series, title: str):
    t = series['stamps_ns'] / 1e9
    q = np.degrees(series['q'])
    q0 = np.degrees(scenario.q0)
    n = scenario.model.n
    names = ifc.joint_names(n)
    fig, axes = plt.subplots(4, 1, figsize=(10, 11), sharex=True)
    ax = axes[0]
    for i in range(n):
        line, = ax.plot(t, q[:, i], label=f'{GREEK[i]} ({names[i]})')
        if i < 2:
            ax.axhline(q0[i], color=line.get_color(), ls=':', lw=1,
                       label=f'{GREEK[i]} equilibrium')
        else:
            ax.plot(t, np.degrees(series['reference'][:, i - 2]), color=line.get_color(),
                    ls='--', lw=1, label=f'{GREEK[i]}* reference')
    ax.set_ylabel('angle (deg)')
    ax.legend(ncol=3, fontsize=8, loc='best')
    ax.set_title(title)
    ax = axes[1]
    limits = scenario.torque_limits
    for j in range(n - 1):
        line, = ax.plot(t, series['effort'][:, j + 1], label=f'Γ{j + 2} applied ({names[j + 1]})')
        ax.axhline(limits[j], color=line.get_color(), ls=':', lw=1)
        ax.axhline(-limits[j], color=line.get_color(), ls=':', lw=1)
    ax.set_ylabel('torque that acted (N·m)')
    ax.legend(fontsize=8, loc='best', title='dotted: limits', title_fontsize=8)
    ax = axes[2]
    z = series['observer'][:, 4]
    ax.plot(t, z, color='tab:purple', label='ẑ (GPI disturbance estimate)')
    ax.plot(t, series['observer'][:, 0], color='tab:gray', lw=1, label='ŷ (flat output estimate)')
    ax.set_ylabel('ẑ (flat-output units/s⁴)')
    ax.legend(fontsize=8, loc='best')
    ax = axes[3]
    for i in range(2, n):
        ax.plot(t, q[:, i] - np.degrees(series['reference'][:, i - 2]),
                label=f'{GREEK[i]} - {GREEK[i]}* (deg)')
    ax.plot(t, q[:, 0] - q0[0], label='θ1 - θ10 (deg)')
    ax2 = ax.twinx()
    ax2.plot(t, _tip_error_mm(scenario, series), color='k', lw=1, label='tip error (mm)')
    ax2.set_ylabel('tip error (mm)')
    ax.set_ylabel('error (deg)')
    ax.set_xlabel('time (s)')
    handles = ax.get_legend_handles_labels()
    handles2 = ax2.get_legend_handles_labels()
    ax.legend(handles[0] + handles2[0], handles[1] + handles2[1], fontsize=8, loc='best')
    for a in axes:
        a.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def plot_run(path, out_dir) -> list:
    """Write <log name>_fig3.png into out_dir; returns the written paths."""
    log, scenario, series = load_run(path)
    mode = log.metadata.get('mode', '?')
    note = ' (truncated log)' if log.truncated else ''
    fig = run_figure(scenario, series, f'{scenario.name}, leg controller {mode}, '
                     f"{log.metadata.get('source', '?')} run{note}")
    out = Path(out_dir) / f'{Path(path).stem}_fig3.png'
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return [out]


def comparison_figure(runs: list):
    """Draw several runs [(label, scenario, series)] of one scenario on one figure."""
    scenario = runs[0][1]
    n = scenario.model.n
    fig, axes = plt.subplots(n + 1, 1, figsize=(10, 2.6 * (n + 1)), sharex=True)
    for label, sc, series in runs:
        t = series['stamps_ns'] / 1e9
        q = np.degrees(series['q'])
        for i in range(n):
            axes[i].plot(t, q[:, i], label=label)
        axes[n].plot(t, _tip_error_mm(sc, series), label=label)
    t = runs[0][2]['stamps_ns'] / 1e9
    for i in range(2, n):
        axes[i].plot(t, np.degrees(runs[0][2]['reference'][:, i - 2]), 'k--', lw=1,
                     label='reference')
    for i in range(n):
        axes[i].set_ylabel(f'{GREEK[i]} (deg)')
    axes[n].set_ylabel('tip tracking error (mm)')
    axes[n].set_xlabel('time (s)')
    axes[0].set_title(f'{scenario.name}: leg controllers compared (like the paper\'s Fig. 4)')
    for a in axes:
        a.grid(alpha=0.3)
        a.legend(fontsize=8, loc='best')
    fig.tight_layout()
    return fig


def plot_comparison(paths, out_path) -> Path:
    runs = []
    for path in paths:
        log, scenario, series = load_run(path)
        runs.append((log.metadata.get('mode', Path(path).stem), scenario, series))
    names = {r[1].name for r in runs}
    if len(names) != 1:
        raise LogError(f'a comparison needs logs of one scenario, got {sorted(names)}')
    fig = comparison_figure(runs)
    fig.savefig(out_path, dpi=110)
    plt.close(fig)
    return Path(out_path)


def study_figures(per_mode: dict, uncertainty, max_excursion: float, name: str) -> list:
    """
    Return the figures of a Monte-Carlo study: [(file suffix, matplotlib figure)].

    Distributions of the largest |θ1 - θ10|, of the tip error and of the peak knee torque
    per controller, and (where the draws vary the model) the success rate against the
    largest relative model error of each run.
    """
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    for mode, metrics in per_mode.items():
        excursion = np.array([m['max_passive_excursion_deg'] for m in metrics])
        upright = np.array([m['upright'] for m in metrics])
        axes[0].hist(np.minimum(excursion, 45), bins=40, range=(0, 45), histtype='step', lw=1.5,
                     label=f'{mode} ({100 * np.mean(upright & (excursion <= max_excursion)):.0f}%'
                           ' succeed)')
        tip = np.array([m['tip_error_rms_mm'] for m in metrics])[upright]
        if tip.size:
            axes[1].hist(tip, bins=40, histtype='step', lw=1.5, label=mode)
        axes[2].hist([m['peak_torque_Nm'][0] for m in metrics], bins=40, histtype='step',
                     lw=1.5, label=mode)
    axes[0].axvline(max_excursion, color='k', ls=':', lw=1)
    axes[0].set_xlabel('max |θ1 - θ10| (deg, clipped at 45)')
    axes[1].set_xlabel('tip error RMS of upright runs (mm)')
    axes[2].set_xlabel('peak knee torque (N·m)')
    for a in axes:
        a.set_ylabel('runs')
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.suptitle(f'{name}: Monte-Carlo distributions')
    fig.tight_layout()
    figures = [('montecarlo_distributions', fig)]
    uncertainty = np.asarray(uncertainty) * 100
    if np.ptp(uncertainty) > 0:
        edges = np.linspace(0, uncertainty.max() + 1e-9, 9)
        fig, ax = plt.subplots(figsize=(7, 4.5))
        centers = 0.5 * (edges[:-1] + edges[1:])
        for mode, metrics in per_mode.items():
            ok = np.array([m['upright'] and m['max_passive_excursion_deg'] <= max_excursion
                           for m in metrics])
            rate = [np.mean(ok[(uncertainty >= a) & (uncertainty < b)]) * 100
                    if np.any((uncertainty >= a) & (uncertainty < b)) else np.nan
                    for a, b in zip(edges[:-1], edges[1:])]
            ax.plot(centers, rate, 'o-', label=mode)
        ax.set_xlabel('largest relative error of any mass or length (%)')
        ax.set_ylabel('success rate (%)')
        ax.set_ylim(-5, 105)
        ax.grid(alpha=0.3)
        ax.legend()
        ax.set_title(f'{name}: success against model error')
        fig.tight_layout()
        figures.append(('montecarlo_success', fig))
    return figures


def plot_study(per_mode: dict, uncertainty, max_excursion: float, out_dir, name: str) -> list:
    """Write the figures of a Monte-Carlo study (`study_figures`) as PNG; return their paths."""
    paths = []
    for suffix, fig in study_figures(per_mode, uncertainty, max_excursion, name):
        paths.append(Path(out_dir) / f'{name}_{suffix}.png')
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    return paths
