"""
A run's page: one self-contained HTML file (no network access when opened).

The chain animated over the run on a canvas with a slider (the measured chain, and the true
one over it where the log has the simulated plant's state), the run's figure (joints with
their equilibrium and references, the torques that acted with their limits, the observer,
the tracking and tip errors; plots.run_figure, embedded as PNG), the summary the `report`
command prints (saturation included) and the plant's last diagnostics (the real-time
latencies and late commands). The page checks itself once drawn: it sets
`document.body.dataset` `rendered` to "yes", `inked` to the canvas pixels the chain drew
and `errors` to any script error, so that a headless browser can tell it rendered.

A study's page (`montecarlo --html`): its summary, the distributions, and per controller
every failed draw with its plant and the overrides that run it alone.
"""
from __future__ import annotations

import base64
import html
import io
import json

import numpy as np

from ..core import contract as ifc
from ..core.logs import cdr
from .summary import format_completeness, format_metrics

FRAMES = 1500   # the animation's frames at most (the run decimated evenly)

_SCRIPT = r"""
(function () {
  const errors = [];
  window.addEventListener('error', (event) => { errors.push(String(event.message)); });
  const data = JSON.parse(document.getElementById('chain-data').textContent);
  const canvas = document.getElementById('chain');
  const context = canvas.getContext('2d');
  const slider = document.getElementById('frame');
  const clock = document.getElementById('clock');
  const play = document.getElementById('play');
  const trees = data.trees;
  let extent = 1e-3;
  for (const tree of trees) {
    for (const frame of tree.points) {
      for (const [x, y] of frame) { extent = Math.max(extent, Math.abs(x), Math.abs(y)); }
    }
  }
  const scale = 0.45 * Math.min(canvas.width, canvas.height) / extent;
  const origin = [canvas.width / 2, canvas.height * 0.55];
  function draw(k) {
    context.fillStyle = '#ffffff';
    context.fillRect(0, 0, canvas.width, canvas.height);
    context.strokeStyle = '#8a6d3b';
    context.lineWidth = 6;
    context.beginPath();
    context.moveTo(origin[0] - 40, origin[1]);
    context.lineTo(origin[0] + 40, origin[1]);
    context.stroke();
    for (const tree of trees) {
      context.strokeStyle = tree.color;
      context.globalAlpha = tree.alpha;
      context.lineWidth = tree.width;
      context.beginPath();
      context.moveTo(origin[0], origin[1]);
      for (const [x, y] of tree.points[k]) {
        context.lineTo(origin[0] + scale * x, origin[1] - scale * y);
      }
      context.stroke();
      context.globalAlpha = 1;
    }
    clock.textContent = 't = ' + data.times[k].toFixed(3) + ' s';
  }
  function inked() {   // pixels drawn off the branch: the chain's
    const pixels = context.getImageData(0, 0, canvas.width, canvas.height).data;
    let count = 0;
    for (let i = 0; i < pixels.length; i += 4) {
      const x = (i / 4) % canvas.width, y = Math.floor(i / 4 / canvas.width);
      const branch = Math.abs(y - origin[1]) <= 4 && Math.abs(x - origin[0]) <= 41;
      if (!branch && (pixels[i] < 250 || pixels[i + 1] < 250 || pixels[i + 2] < 250)) {
        count += 1;
      }
    }
    return count;
  }
  let timer = null;
  slider.max = data.times.length - 1;
  slider.addEventListener('input', () => draw(Number(slider.value)));
  play.addEventListener('click', () => {
    if (timer) { clearInterval(timer); timer = null; play.textContent = 'play'; return; }
    play.textContent = 'pause';
    timer = setInterval(() => {
      slider.value = (Number(slider.value) + 1) % data.times.length;
      draw(Number(slider.value));
    }, 1000 * data.frame_period);
  });
  try { draw(0); } catch (error) { errors.push(String(error)); }
  document.body.dataset.inked = String(inked());
  document.body.dataset.errors = errors.join('; ');
  document.body.dataset.rendered = 'yes';
})();
"""


def _chain_points(model, q) -> list:
    """Return the joints and the tip of each frame in the plane (m), rounded for the page."""
    return np.round(model.joint_positions(q), 5).tolist()


def _png(fig) -> str:
    """Return a matplotlib figure as base64 PNG (for a data: URI), and close it."""
    import matplotlib.pyplot as plt
    buffer = io.BytesIO()
    fig.savefig(buffer, format='png', dpi=90)
    plt.close(fig)
    return base64.b64encode(buffer.getvalue()).decode('ascii')


def _figure_png(scenario, series, title: str) -> str:
    from .plots import run_figure
    return _png(run_figure(scenario, series, title))


def _diagnostics_rows(log) -> list:
    statuses = log.messages.get(ifc.DIAGNOSTICS) or []
    if not statuses:
        return []
    try:
        decoded = cdr.decode_diagnostic_array(statuses[-1][1])[2]
    except cdr.CdrError:
        return []
    return [(f'{name}: {key}', value) for _, name, _, _, values in decoded
            for key, value in values]


def run_page(log, scenario, series, metrics) -> str:
    """Return the page of one run (log, its scenario, series_from_log, run_metrics)."""
    stamps = series['stamps_ns']
    picked = np.unique(np.linspace(0, len(stamps) - 1, min(FRAMES, len(stamps))).astype(int))
    trees = [{'name': 'measured', 'color': '#1f4e9c', 'alpha': 1.0, 'width': 4,
              'points': _chain_points(scenario.model, series['q_measured'][picked])}]
    if series['state_source'] == 'true':   # drawn first, wide and pale, under the measured
        trees.insert(0, {'name': 'true', 'color': '#e07b24', 'alpha': 0.45, 'width': 11,
                         'points': _chain_points(scenario.plant_model, series['q'][picked])})
    times = stamps[picked] / 1e9
    frame_period = float(np.median(np.diff(times))) if len(times) > 1 else 0.05
    data = {'times': np.round(times, 4).tolist(), 'trees': trees, 'frame_period': frame_period}
    mode = log.metadata.get('mode', '?')
    title = (f"{scenario.name}, leg controller {mode}, {log.metadata.get('source', '?')} run"
             + (' (truncated log)' if log.truncated else ''))
    names = ifc.joint_names(scenario.model.n)
    summary = format_metrics(metrics, names) + '\n' + format_completeness(metrics['completeness'])
    diagnostics = ''.join(f'<tr><td>{html.escape(k)}</td><td>{html.escape(str(v))}</td></tr>'
                          for k, v in _diagnostics_rows(log))
    legend = ' and '.join(f'<span style="color:{t["color"]}">{t["name"]}</span>'
                          for t in trees)
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>{html.escape(title)}</title>
<style>
body {{ font-family: sans-serif; margin: 1.5em; max-width: 1100px; }}
pre {{ background: #f6f6f6; padding: 0.8em; overflow-x: auto; }}
table {{ border-collapse: collapse; font-size: 0.9em; }}
td {{ border-bottom: 1px solid #ddd; padding: 0.15em 0.8em; }}
canvas {{ border: 1px solid #ccc; }}
</style></head>
<body>
<h1>{html.escape(title)}</h1>
<p>{html.escape(str(log.path))}: {len(stamps)} samples, t = {times[0]:.3f} .. {times[-1]:.3f} s.
The chain, {legend} (the branch at the bottom; x to the right, up the page):</p>
<canvas id="chain" width="640" height="480"></canvas>
<p><button id="play">play</button> <input id="frame" type="range" min="0" value="0"
 style="width: 520px"> <span id="clock"></span></p>
<h2>The run</h2>
<img alt="joints, torques with their limits, observer, errors" style="max-width: 100%"
 src="data:image/png;base64,{_figure_png(scenario, series, title)}">
<h2>Summary</h2>
<pre>{html.escape(summary)}</pre>
<h2>The plant's last diagnostics</h2>
<table>{diagnostics or '<tr><td>none in the log</td></tr>'}</table>
<script type="application/json" id="chain-data">{json.dumps(data)}</script>
<script>{_SCRIPT}</script>
</body></html>
"""


_STUDY_STYLE = """
body { font-family: sans-serif; margin: 1.5em; max-width: 1200px; }
table { border-collapse: collapse; font-size: 0.85em; }
td, th { border-bottom: 1px solid #ddd; padding: 0.15em 0.6em; text-align: right; }
code { font-size: 0.85em; }
"""

# the study page checks itself as the run page does: rows of the failed draws' tables
_STUDY_SCRIPT = r"""
window.addEventListener('error', e => { document.body.dataset.errors += e.message + ';'; });
document.body.dataset.errors = '';
document.body.dataset.failedRows = document.querySelectorAll('tr.failed').length;
document.body.dataset.rendered = 'yes';
"""


def study_page(report: dict, per_mode: dict, study, max_excursion: float) -> str:
    """
    Return the page of a Monte-Carlo study: its summary, distributions and failed draws.

    report: `montecarlo`'s summary ({'scenario', 'profile', 'runs', 'seed', 'vary',
    'modes'}); per_mode: each mode's per-run metrics; study: the MonteCarloStudy (each
    failed draw's plant and the overrides that make `simulate` run it alone).
    """
    from .plots import study_figures
    from .summary import format_study
    uncertainty = study.uncertainty()
    title = (f"{report['scenario']} ({report['profile'] or 'no profile'}): {report['runs']} "
             f"draws, seed {report['seed']}, "
             + (', '.join(f'{k} ±{v}' for k, v in report['vary'].items()) or 'nothing varied'))
    figures = ''.join(f'<img alt="{html.escape(suffix)}" style="max-width: 100%" '
                      f'src="data:image/png;base64,{_png(fig)}">'
                      for suffix, fig in study_figures(per_mode, uncertainty, max_excursion,
                                                       report['scenario']))
    sections = []
    for mode, metrics in per_mode.items():
        failed = [m for m in metrics
                  if not (m['upright'] and m['max_passive_excursion_deg'] <= max_excursion)]
        rows = []
        for m in failed:
            r = m['run']
            overrides = study.run_overrides(r)
            command = ' '.join(f"--set {k}={json.dumps(v, separators=(',', ':'))}"
                               for k, v in overrides.items())
            rows.append(
                f'<tr class="failed"><td>{r}</td><td>{"yes" if m["upright"] else "fell"}</td>'
                f'<td>{m["max_passive_excursion_deg"]:.1f}</td>'
                f'<td>{100 * uncertainty[r]:.1f}</td>'
                f'<td>{" ".join(f"{100 * (f - 1):+.1f}" for f in study.mass_factor[r])}</td>'
                f'<td>{" ".join(f"{100 * (f - 1):+.1f}" for f in study.length_factor[r])}</td>'
                f'<td style="text-align: left"><code>{html.escape(command)}</code></td></tr>')
        sections.append(
            f'<h2>{html.escape(mode)}: {len(failed)} of {len(metrics)} draws failed</h2>'
            '<p>Failed: fell, or upright with |θ1 − θ10| beyond '
            f'{max_excursion:g}°. Each runs alone with <code>fwfr-takeoff simulate '
            f"{html.escape(report['scenario'])} --profile "
            f"{html.escape(report['profile'] or '')} --set controller.mode={html.escape(mode)}"
            '</code> and the overrides in its row.</p>'
            '<table><tr><th>draw</th><th>upright</th><th>max |θ1 − θ10| (°)</th>'
            '<th>largest model error (%)</th><th>masses (%)</th><th>lengths (%)</th>'
            '<th>overrides</th></tr>' + ''.join(rows) + '</table>')
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>{html.escape(title)}</title>
<style>{_STUDY_STYLE}</style></head>
<body>
<h1>{html.escape(title)}</h1>
<pre>{html.escape(format_study(report))}</pre>
{figures}
{''.join(sections)}
<script>{_STUDY_SCRIPT}</script>
</body></html>
"""
