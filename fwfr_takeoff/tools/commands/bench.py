"""
`fwfr-takeoff bench`: every benchmark of the project in one table of ratios.

Each figure is a ratio of two times measured in the same call on the same machine, so a
busy machine shifts both sides: offline single run against real time; the batch
simulator against a loop of single runs; lockstep over the graph against real time and
against offline; start-up from `run` to the plant's first sample; real time at the
sample rate (latency p50 / p99 / max from the plant's /diagnostics, late commands); the
same through the serial bridge and the Nucleo emulator (answers on their cycle). The
floor of the transport (tools/ring.py: three processes, the same message types, no
control) is measured in the same call, lockstep and at 500 Hz, and the graph's figures
are also given as multiples of it.
"""
from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ...core import contract as ifc
from ...core.logs import cdr
from ...core.logs.mcap_log import read_log
from ...core.sim.scenario import load_scenario
from ...core.sim.simulator import simulate, simulate_batch
from ..launch import plant_loop
from ..trace import read_traces
from .common import bridge_config_with

CLI = [sys.executable, '-m', 'fwfr_takeoff.tools.cli']


def _best_wall(job, repeats: int) -> float:
    """Smallest wall time (s) of `repeats` calls of job() after one warm-up call."""
    job()
    best = float('inf')
    for _ in range(repeats):
        start = time.perf_counter()
        job()
        best = min(best, time.perf_counter() - start)
    return best


def offline(repeats: int) -> dict:
    """paper_sim offline, a single run, ideal and with the prototype profile."""
    result = {}
    for profile, prefix in ((None, 'offline'), ('prototype', 'offline_prototype')):
        scenario = load_scenario('paper_sim', profile=profile)
        wall = _best_wall(lambda: simulate(scenario), repeats)
        result.update({f'{prefix}_wall_s': wall,
                       f'{prefix}_x_real_time': scenario.params['timing.duration'] / wall})
    return result


def batch(runs: int) -> dict:
    scenario = load_scenario('paper_sim', {'timing.duration': 1.0}, profile='prototype')
    seeds = list(range(runs))
    batched = _best_wall(lambda: simulate_batch(scenario, runs, seeds=seeds), 1)
    single = _best_wall(lambda: [simulate_batch(scenario, 1, seeds=[s]) for s in seeds], 1)
    return {'batch_runs': runs, 'batch_wall_s': batched, 'singles_wall_s': single,
            'batch_speedup': single / batched}


def graph_run(folder: Path, *args: str) -> dict:
    """`fwfr-takeoff run` with args: its start-up, the plant's loop and the whole time (s)."""
    started = time.time()
    out = subprocess.run(CLI + ['run', *args, '--no-plots', '-o', str(folder)],
                         capture_output=True, text=True, timeout=1800)
    wall = time.time() - started
    loop = plant_loop((folder / 'nodes' / 'plant.log').read_text())
    if loop is None:
        raise RuntimeError(f'run {" ".join(args)} failed:\n{out.stdout}\n{out.stderr}')
    return {'startup_s': loop[0] - started, 'loop_s': loop[1] - loop[0], 'wall_s': wall,
            'exit': out.returncode}


def lockstep(folder: Path, offline_wall: float) -> dict:
    run = graph_run(folder, 'paper_sim')
    duration = load_scenario('paper_sim').params['timing.duration']
    return {'lockstep_x_real_time': duration / run['loop_s'],
            'lockstep_over_offline': run['loop_s'] / offline_wall,
            'lockstep_ms_per_sample': 1e3 * run['loop_s'] / (duration / 0.002),
            'startup_s': run['startup_s']}


def final_status(folder: Path) -> tuple:
    """(message, values) of the plant's last /diagnostics in the run's log in folder."""
    log = read_log(folder / 'paper_sim.mcap')
    status = cdr.decode_diagnostic_array(log.messages['/diagnostics'][-1][1])[2][0]
    return status[2], dict(status[4])


def realtime(folder: Path, seconds: float, period: float = 0.002) -> dict:
    """Run the inverted prototype in real time; figures from the plant's last /diagnostics."""
    run = graph_run(folder, 'paper_sim', '--profile', 'prototype', '--realtime',
                    '--set', f'timing.duration={seconds}',
                    '--set', f'timing.sample_period={period}')
    verdict, values = final_status(folder)
    samples, late = int(values['sample']), int(values['late_commands'])
    return {'realtime_verdict': verdict, 'realtime_rate_hz': samples / run['loop_s'],
            'latency_p50_ms': float(values['latency_p50_ms']),
            'latency_p99_ms': float(values['latency_p99_ms']),
            'latency_max_ms': float(values['latency_max_ms']),
            'late_commands_percent': 100.0 * late / samples}


def bridge(folder: Path, seconds: float, bridge_changes: dict | None = None) -> dict:
    """
    Run the inverted prototype through graph + bridge + `nucleo-emulator` (wire charged).

    bridge_changes: the bridge's parameters changed from config/hardware/prototype.yaml.
    """
    link = folder / 'nucleo'
    folder.mkdir(parents=True, exist_ok=True)
    emulator = subprocess.Popen(CLI + ['nucleo-emulator', 'paper_sim', '--profile', 'prototype',
                                       '--link', str(link)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while not link.exists() and time.monotonic() < deadline and emulator.poll() is None:
            time.sleep(0.05)
        config = bridge_config_with('prototype', bridge_changes or {}, folder / 'bridge.yaml')
        graph_run(folder, 'paper_sim', '--profile', 'prototype', '--set',
                  f'timing.duration={seconds}', '--hardware', str(link),
                  '--bridge-config', str(config))
    finally:
        emulator.terminate()
        emulator.wait(timeout=30)
    _, values = final_status(folder)
    refused = any('serial.tty_worker_priority' in line and 'refused' in line   # its warning
                  for line in (folder / 'nodes' / 'plant.log').read_text().splitlines())
    return {'bridge_on_intended_percent': float(values['on_intended_cycle_percent']),
            'bridge_latency_p99_ms': float(values['latency_p99_ms']),
            'bridge_priority_refused': refused}


def floor(seconds: float) -> dict:
    """
    Measure the ring's lockstep rate and its latency at 500 Hz (tools/ring.py).

    Lockstep also with a fourth process that reads every message, as the recorder does:
    what being read costs the loop, apart from what the recorder does with it.
    """
    from .. import ring   # rclpy: not for the other commands of the command line
    lock = ring.measure(0, 3000)
    read = ring.measure(0, 3000, listener=True)
    timed = ring.measure(500, int(500 * seconds))
    return {'floor_lockstep_ms_per_sample': 1e3 * lock['wall_s'] / lock['samples'],
            'floor_read_lockstep_ms_per_sample': 1e3 * read['wall_s'] / read['samples'],
            'floor_latency_p50_ms': timed['latency_p50_ms'],
            'floor_latency_p99_ms': timed['latency_p99_ms'],
            'floor_missed_percent': timed['missed_percent']}


ROWS = [  # (key, label, format, goal)
    ('offline_x_real_time', 'offline paper_sim, single run / real time', '{:.1f}x', '>= 30x'),
    ('offline_prototype_x_real_time', 'offline, the same with --profile prototype',
     '{:.1f}x', '>= 30x'),
    ('batch_speedup', 'batch simulator / loop of single runs', '{:.1f}x', ''),
    ('lockstep_x_real_time', 'lockstep over the graph / real time', '{:.2f}x', '>= 3x'),
    ('lockstep_over_offline', 'lockstep wall / offline wall', '{:.1f}x', '<= 5x'),
    ('lockstep_ms_per_sample', 'lockstep, ms per sample', '{:.3f}', ''),
    ('floor_lockstep_ms_per_sample', 'floor ring (3 hops, no control), ms per sample',
     '{:.3f}', ''),
    ('floor_read_lockstep_ms_per_sample', 'floor ring with a reader of every message, ms',
     '{:.3f}', ''),
    ('lockstep_over_floor', 'lockstep ms per sample / floor ring', '{:.1f}x', ''),
    ('startup_s', 'run: start to first sample (s)', '{:.2f}', '<= 2 s'),
    ('realtime_rate_hz', 'real time 500 Hz, inverted prototype: rate (Hz)', '{:.0f}', '500'),
    ('latency_p50_ms', 'real time: state-to-command latency p50 (ms)', '{:.3f}', ''),
    ('latency_p99_ms', 'real time: latency p99 (ms)', '{:.3f}', '<= 1 ms'),
    ('latency_max_ms', 'real time: latency max (ms)', '{:.3f}', ''),
    ('late_commands_percent', 'real time: late commands (%)', '{:.2f}', '<= 0.1 %'),
    ('floor_latency_p50_ms', 'floor ring at 500 Hz: latency p50 (ms)', '{:.3f}', ''),
    ('floor_latency_p99_ms', 'floor ring at 500 Hz: latency p99 (ms)', '{:.3f}', ''),
    ('floor_missed_percent', 'floor ring at 500 Hz: missed deadlines (%)', '{:.2f}', ''),
    ('latency_p99_over_floor', 'real time p99 / floor ring p99', '{:.1f}x', ''),
    ('khz_latency_p99_ms', 'real time 1 kHz: latency p99 (ms)', '{:.3f}', ''),
    ('khz_late_commands_percent', 'real time 1 kHz: late commands (%)', '{:.2f}', ''),
    ('bridge_on_intended_percent', 'bridge + emulator, 500 Hz: on their cycle (%)',
     '{:.2f}', '>= 99.9 %'),
    ('bridge_latency_p99_ms', 'bridge: STATE in to COMMAND out, p99 (ms)', '{:.3f}', ''),
    ('bridge_latency_p99_over_floor', 'bridge p99 / floor ring p99', '{:.1f}x', ''),
    ('bridge_missed_percent', 'bridge: answers off their cycle (%)', '{:.2f}',
     '<= 2x floor missed + 0.1'),
    ('bridge_missed_goal_percent', 'bridge: goal, 2x floor ring misses + 0.1 (%)',
     '{:.2f}', ''),
    ('tty_bridge_missed_percent', 'bridge, tty workers at FIFO 45: off cycle (%)',
     '{:.2f}', '<= 2x floor missed + 0.1'),
]
# the kernel's tty workers above the graph for the bridge's run beside the hog (the node's
# serial.tty_worker_priority; docs, "On a busy PC")
TTY_WORKERS = {'serial.tty_worker_priority': 45}
# the rows measured again beside a CPU-bound process (--hog): the busy PC on the bench
HOG_ROWS = ['floor_lockstep_ms_per_sample', 'lockstep_ms_per_sample', 'lockstep_over_floor',
            'floor_missed_percent', 'bridge_missed_percent', 'bridge_missed_goal_percent',
            'bridge_latency_p99_ms', 'bridge_latency_p99_over_floor',
            'tty_bridge_missed_percent']


def _graph_against_floor(folder: Path, seconds: float, offline_wall: float, step,
                         tty_workers: bool = False) -> dict:
    """
    Measure the floor, lockstep and the bridge in one go, each graph figure against it.

    tty_workers: the bridge once more with the kernel's tty workers at TTY_WORKERS.
    """
    result = {}
    step('the floor: a ring of three processes, lockstep and 500 Hz')
    result.update(floor(min(seconds, 20.0)))
    step('lockstep run over the graph')
    result.update(lockstep(folder / 'lockstep', offline_wall))
    result['lockstep_over_floor'] = (result['lockstep_ms_per_sample']
                                     / result['floor_lockstep_ms_per_sample'])
    step(f'the serial bridge and the Nucleo emulator at 500 Hz, {seconds:g} s')
    result.update(bridge(folder / 'bridge', seconds))
    result['bridge_latency_p99_over_floor'] = (result['bridge_latency_p99_ms']
                                               / result['floor_latency_p99_ms'])
    result['bridge_missed_percent'] = 100.0 - result['bridge_on_intended_percent']
    result['bridge_missed_goal_percent'] = 2.0 * result['floor_missed_percent'] + 0.1
    if tty_workers:
        step(f'the bridge again, the kernel\'s tty workers at SCHED_FIFO '
             f'{TTY_WORKERS["serial.tty_worker_priority"]}')
        raised = bridge(folder / 'bridge_tty', seconds, TTY_WORKERS)
        if not raised['bridge_priority_refused']:
            result['tty_bridge_missed_percent'] = 100.0 - raised['bridge_on_intended_percent']
    return result


class CpuHog:
    """A CPU-bound process beside the benchmarks (stopped by its PID on leaving)."""

    def __enter__(self):
        self.process = subprocess.Popen([sys.executable, '-c', 'while True: pass'])
        return self

    def __exit__(self, *_):
        self.process.kill()
        self.process.wait()


def studies(runs: int, step) -> dict:
    """
    Time the study engine against the single-machine path before it, and its scaling.

    The same chunks of a Monte-Carlo study (paper_sim, prototype, 4 s, ±10 % masses and
    lengths) on a fork pool of the machine's cores (the path before the engine) and on the
    engine's local Dask cluster of as many workers, start-up included; the numbers must be
    the same. Then a quarter of the runs on 1 and on 2 workers for the scaling.
    """
    from multiprocessing import get_context
    from ..engine import StudyEngine
    from .simulation import study_chunk, study_chunks
    scenario = load_scenario('paper_sim', {'timing.duration': 4.0}, profile='prototype')
    mode = scenario.params['controller.mode']
    vary = {'masses': 0.1, 'lengths': 0.1}
    jobs = os.cpu_count() or 1

    def on_engine(workers, count):
        chunks = study_chunks(scenario, count, 7, vary, mode)
        start = time.perf_counter()
        with StudyEngine(workers) as engine:
            parts = engine.map(study_chunk, chunks)
        return time.perf_counter() - start, [m for part in parts for m in part], len(chunks)
    chunks = study_chunks(scenario, runs, 7, vary, mode)
    step(f'studies: {runs} draws of 4 s on a fork pool of {jobs}')
    start = time.perf_counter()
    with get_context('fork').Pool(jobs) as pool:
        parts = pool.starmap(study_chunk, [args for _, args in chunks])
    pool_s = time.perf_counter() - start
    step(f'studies: the same on the engine\'s local cluster of {jobs}')
    engine_s, metrics, tasks = on_engine(jobs, runs)
    same = metrics == [m for part in parts for m in part]
    quarter = max(1, runs // 4)
    step(f'studies: {quarter} draws on 1 and on 2 workers')
    one_s = on_engine(1, quarter)[0]
    two_s = on_engine(2, quarter)[0]
    return {'studies_runs': runs, 'studies_tasks': tasks, 'studies_pool_s': pool_s,
            'studies_engine_s': engine_s, 'studies_engine_over_pool': engine_s / pool_s,
            'studies_same_numbers': same, 'studies_scaling_runs': quarter,
            'studies_one_worker_s': one_s, 'studies_two_workers_s': two_s,
            'studies_speedup_two': one_s / two_s,
            'studies_run_ms': 1000 * one_s / quarter}


# the live view's bench: what each run has beside the graph (--foxglove, and which viewer)
# and how long a run is: 20 s of paper_sim (10 000 samples, about 3.5 s of lockstep here),
# so that a busy second of the host shifts a run less than the 5 % to be seen
VIEWER_RUN_S = 20.0
VIEWER_KINDS = {'without': ('without the view', None, None),
                'view': ('with the view (no viewer)', True, None),
                'robot': ('a viewer of /joint_states and the robot', True,
                          (ifc.JOINT_STATES, '/tf', '/tf_static', '/robot_description')),
                'viewer': ('a viewer subscribed to every channel', True, 'all')}


def paired_ratio(base, other, draws: int = 2000, seed: int = 0) -> tuple:
    """
    Return the median of the per-round ratios other[k] / base[k] and its 90 % interval.

    The runs of a round are taken one after the other, so a busy minute of the host
    shifts both: the ratio of a round is steadier than either time. The interval is the
    percentile bootstrap of that median (`draws` resamples of the rounds, seeded).
    """
    ratios = np.asarray(other, float) / np.asarray(base, float)
    resampled = np.random.default_rng(seed).choice(ratios, (draws, len(ratios)))
    medians = np.median(resampled, axis=1)
    return (float(np.median(ratios)), float(np.percentile(medians, 5)),
            float(np.percentile(medians, 95)))


def _free_port() -> int:
    """Return a TCP port on 127.0.0.1 that is free now (for a run's live view)."""
    import socket
    with socket.socket() as probe:
        probe.bind(('127.0.0.1', 0))
        return probe.getsockname()[1]


def viewer(runs: int, step) -> dict:
    """
    Time lockstep paper_sim (VIEWER_RUN_S) without the live view, with it, with viewers.

    `runs` runs of each kind in turns (a busy minute then shifts all of them); per kind the
    plant's loop time (its first sample to its last) and the whole command's (its start-up
    and end too: the view is one more process to start), their medians and ratios to the
    runs without the view, the median of the rounds' ratios with its 90 % interval
    (paired_ratio), and the joint states a second the viewers received. (The CPU
    time of the runs is no steadier here: this VM's host steals time unseen, and what it
    steals is counted to whatever ran.)
    """
    from ..viewer_client import FoxgloveClient
    folder = Path(tempfile.mkdtemp(prefix='fwfr-bench-viewer-'))
    loops: dict = {kind: [] for kind in VIEWER_KINDS}
    walls: dict = {kind: [] for kind in VIEWER_KINDS}
    rates: dict = {kind: [] for kind, (_, _, topics) in VIEWER_KINDS.items() if topics}
    for k in range(runs):
        step(f'viewer: lockstep paper_sim {k + 1} of {runs}, ' + ', '.join(
            label for label, _, _ in VIEWER_KINDS.values()))
        for kind, (_, served, topics) in VIEWER_KINDS.items():
            args = []
            client = None
            if served:
                port = _free_port()
                args = ['--foxglove', str(port)]
                if topics:
                    client = FoxgloveClient(port, topics=None if topics == 'all' else topics)
                    client.start()
            run = graph_run(folder / f'{kind}{k}', 'paper_sim', '--set',
                            f'timing.duration={VIEWER_RUN_S}', *args)
            loops[kind].append(run['loop_s'])
            walls[kind].append(run['wall_s'])
            if client is not None:
                client.join(timeout=30)
                rates[kind].append(len(client.received.get(ifc.JOINT_STATES, []))
                                   / run['loop_s'])
    result = {'viewer_runs': runs, 'viewer_loops_s': loops, 'viewer_walls_s': walls,
              'viewer_joint_states_hz': rates}
    for kind in VIEWER_KINDS:
        result[f'viewer_{kind}_median_s'] = statistics.median(loops[kind])
        result[f'viewer_{kind}_wall_median_s'] = statistics.median(walls[kind])
        if kind != 'without':
            result[f'{kind}_over_without'] = (statistics.median(loops[kind])
                                              / statistics.median(loops['without']))
            result[f'{kind}_paired_over_without'] = paired_ratio(loops['without'], loops[kind])
            result[f'{kind}_wall_over_without'] = (statistics.median(walls[kind])
                                                   / statistics.median(walls['without']))
    return result


# one long lockstep run whose viewer is subscribed in every other window: 20 s of paper_sim
# for each run of the others (at least 40 s), windows of 2 s of the steady clock
TOGGLED_S_PER_RUN, TOGGLED_MIN_S = 20.0, 40.0
TOGGLE_WINDOW_S = 2.0
SETTLE_S = 0.5   # s after each change left out of the steady figure


def viewer_toggled(runs: int, folder: Path, step) -> dict:
    """
    Time one long lockstep run whose viewer of the robot watches in every other window.

    Windows of TOGGLE_WINDOW_S (the steady clock); the plant's samples in each from its
    trace (`run --trace`: when it published each); each window with the viewer against the
    mean time a sample of the windows without it on either side (a host that slows or
    speeds up over the three shifts the mean as it shifts the middle), by paired_ratio.
    Neighbouring windows share the host's minute, which runs taken one after the other do
    not. Each window with the viewer starts with its subscription (the view starts to read
    the log), which a viewer that stays costs once only.
    """
    import threading
    from ..viewer_client import FoxgloveClient
    port = _free_port()
    client = FoxgloveClient(port, topics=VIEWER_KINDS['robot'][2])
    client.start()
    done: dict = {}
    seconds = max(TOGGLED_MIN_S, TOGGLED_S_PER_RUN * runs)
    run = threading.Thread(target=lambda: done.update(graph_run(
        folder / 'toggled', 'paper_sim', '--set', f'timing.duration={seconds}',
        '--foxglove', str(port), '--trace')))
    run.start()
    step(f'viewer: one lockstep run of {seconds:g} s, the viewer of the robot in '
         f'every other {TOGGLE_WINDOW_S:g} s')
    client.connected.wait(timeout=120)
    while run.is_alive():
        run.join(timeout=TOGGLE_WINDOW_S)
        if client.watching.is_set():
            client.watching.clear()
        else:
            client.watching.set()
    client.join(timeout=30)
    if 'loop_s' not in done:
        raise RuntimeError(f'the toggled run failed (its log: {folder / "toggled"})')
    published = np.sort(list(read_traces(folder / 'toggled' / 'nodes')[
        ('plant', 'publish')].values()))
    without, with_viewer = window_times(published, client.toggles, 0)
    if not without:
        raise RuntimeError('the toggled run was shorter than three windows')
    steady = window_times(published, client.toggles, int(SETTLE_S * 1e9))
    return {'toggled_run_s': seconds, 'toggled_pairs': len(without),
            'toggled_ms_per_sample': [1e-6 * float(t) for t in without],
            'toggled_viewer_ms_per_sample': [1e-6 * float(t) for t in with_viewer],
            'toggled_over_without': paired_ratio(without, with_viewer),
            'toggled_steady_over_without': paired_ratio(*steady)}


def window_times(published, toggles: list, settle_ns: int) -> tuple:
    """
    Return the time a sample (ns) of each window with the viewer and of those beside it.

    published: the plant's steady times of its samples (ns, sorted); toggles: (steady ns,
    watching) of each change, each the start of a window; the first settle_ns of every
    window are left out (the view opening or closing its readers). A window with the
    viewer counts where it and a window without it on either side lie within the loop:
    ([the mean of its neighbours' times], [its time]).
    """
    edges = np.array([t for t, _ in toggles])
    starts, ends = edges[:-1] + settle_ns, edges[1:]
    inside = (edges[:-1] >= published[0]) & (ends <= published[-1]) & (ends > starts)
    samples = np.searchsorted(published, ends) - np.searchsorted(published, starts)
    per_sample = np.where(inside & (samples > 0), (ends - starts) / np.maximum(samples, 1), 0)
    watched = [w for _, w in toggles[:-1]]
    without, with_viewer = [], []
    for k in range(1, len(per_sample) - 1):   # a window with it, one without on each side
        if watched[k] and min(per_sample[k - 1:k + 2]) > 0:
            without.append((per_sample[k - 1] + per_sample[k + 1]) / 2)
            with_viewer.append(per_sample[k])
    return without, with_viewer


def _print_viewer(result: dict) -> None:
    r = result
    print(f"the live view's cost to lockstep paper_sim ({VIEWER_RUN_S:g} s, "
          f"{r['viewer_runs']} runs of each in "
          f"turns; median [min-max] of the plant's loop, ratio of the medians to the runs "
          f"without, the median of each round's ratio [its 90 % interval]; the whole "
          f"command's ratio; joint states a second a viewer received):")
    for kind, (label, _, topics) in VIEWER_KINDS.items():
        loops = r['viewer_loops_s'][kind]
        line = (f'  {label:<42} {r[f"viewer_{kind}_median_s"]:.3f} s '
                f'[{min(loops):.3f}-{max(loops):.3f}]')
        if kind != 'without':
            paired, low, high = r[f'{kind}_paired_over_without']
            line += (f"  {r[f'{kind}_over_without']:.2f}x, per round {paired:.2f}x "
                     f"[{low:.2f}-{high:.2f}] (goal <= 1.05x), whole "
                     f"{r[f'{kind}_wall_over_without']:.2f}x")
        if topics:
            line += f"  {statistics.median(r['viewer_joint_states_hz'][kind]):.0f}/s"
        print(line)
    paired, low, high = r['toggled_over_without']
    steady, steady_low, steady_high = r['toggled_steady_over_without']
    print(f"  one lockstep run of {r['toggled_run_s']:g} s, the viewer of the robot subscribed "
          f"in every other {TOGGLE_WINDOW_S:g} s: {r['toggled_pairs']} windows, the time a "
          f"sample with it over the windows on either side: {paired:.2f}x "
          f"[{low:.2f}-{high:.2f}] (goal <= 1.05x; "
          f"{statistics.median(r['toggled_ms_per_sample']):.3f} ms a sample without); "
          f"leaving out {SETTLE_S:g} s after each change (the view opening or closing its "
          f"readers): {steady:.2f}x [{steady_low:.2f}-{steady_high:.2f}]")


def _print_studies(result: dict) -> None:
    r = result
    print(f"study engine ({r['studies_runs']} draws of 4 s, {r['studies_tasks']} tasks, "
          f"{r['cores']} cores):")
    print(f"  fork pool (before the engine)        {r['studies_pool_s']:8.1f} s")
    print(f"  engine, local Dask cluster           {r['studies_engine_s']:8.1f} s   "
          f"{r['studies_engine_over_pool']:.2f}x the pool (goal <= 1.1x), numbers "
          + ('the same' if r['studies_same_numbers'] else 'DIFFERENT'))
    print(f"  {r['studies_scaling_runs']} draws on 1 worker / 2 workers       "
          f"{r['studies_one_worker_s']:6.1f} s / {r['studies_two_workers_s']:.1f} s   "
          f"speed-up {r['studies_speedup_two']:.2f}x")
    per_run = r['studies_run_ms'] / 1000
    task_s = r['studies_runs'] / r['studies_tasks'] * per_run
    rounds = -(-r['studies_tasks'] // 100)
    print(f"  on 100 workers (arithmetic, not measured): {r['studies_tasks']} tasks of about "
          f"{task_s:.2f} s ({1000 * per_run:.1f} ms a draw on one worker) in {rounds} rounds: "
          f"about {rounds * task_s:.1f} s, plus the cluster's start and about 1 ms of the "
          f"scheduler per task; the tasks, not the workers, then limit it: more draws or "
          f"smaller chunks for more workers")


def cmd_bench(args) -> int:
    def say(text):
        print(f'bench: {text}...', file=sys.stderr, flush=True)
    if args.viewer:
        result = {'cores': os.cpu_count(), **viewer(args.viewer, say),
                  **viewer_toggled(args.viewer, Path(tempfile.mkdtemp(
                      prefix='fwfr-bench-viewer-')), say)}
        if args.json:
            print(json.dumps(result, indent=2))
        else:
            _print_viewer(result)
        return 0
    if args.studies:
        result = {'cores': os.cpu_count(), **studies(args.studies, say)}
        if args.json:
            print(json.dumps(result, indent=2))
        else:
            _print_studies(result)
        return 0 if result['studies_same_numbers'] else 1
    folder = Path(tempfile.mkdtemp(prefix='fwfr-bench-'))
    result = {'cores': os.cpu_count(), 'logs': str(folder)}

    def step(text):
        print(f'bench: {text}...', file=sys.stderr, flush=True)

    step('offline single runs')
    result.update(offline(3 if args.quick else 5))
    step('batch against single runs')
    result.update(batch(20 if args.quick else 100))
    if not args.offline_only:
        seconds = 10.0 if args.quick else 60.0
        result.update(_graph_against_floor(folder, seconds, result['offline_wall_s'], step))
        step(f'real-time run of {seconds:g} s at 500 Hz, inverted, prototype profile')
        result.update(realtime(folder / 'realtime', seconds))
        result['latency_p99_over_floor'] = (result['latency_p99_ms']
                                            / result['floor_latency_p99_ms'])
        if args.hog:
            with CpuHog():
                hogged = _graph_against_floor(folder / 'hog', seconds,
                                              result['offline_wall_s'],
                                              lambda text: step(text + ', beside a CPU hog'),
                                              tty_workers=True)
            result.update({f'hog_{key}': hogged[key] for key in HOG_ROWS if key in hogged})
        if not args.quick:
            step(f'real-time run of {seconds:g} s at 1 kHz')
            khz = realtime(folder / 'realtime_1khz', seconds, 0.001)
            result.update({'khz_' + k: v for k, v in khz.items()
                           if k in ('latency_p99_ms', 'late_commands_percent',
                                    'realtime_verdict')})
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"benchmarks ({result['cores']} cores; logs in {folder}):")
    for key, label, fmt, goal in ROWS:
        if key in result:
            print(f'  {label:<48} {fmt.format(result[key]):>10}  {goal}')
    labels = {key: (label, fmt, goal) for key, label, fmt, goal in ROWS}
    if any(f'hog_{key}' in result for key in HOG_ROWS):
        print('  beside a CPU-bound process (--hog), measured the same way:')
        for key in HOG_ROWS:
            label, fmt, goal = labels[key]
            value = result.get(f'hog_{key}')
            print(f'  {label:<48} '
                  + (f'{fmt.format(value):>10}  {goal}' if value is not None
                     else f'{"-":>10}  (the OS refused the priority)'))
    if 'realtime_verdict' in result:
        mode = load_scenario('paper_sim', profile='prototype').params['controller.mode']
        print(f"  (real-time run: {result['realtime_verdict']}; inverted, prototype, {mode}"
              + (f"; at 1 kHz: {result['khz_realtime_verdict']})" if 'khz_realtime_verdict'
                 in result else ')'))
    return 0


def register(sub) -> None:
    text = ('every benchmark in one table: ratios measured in the same call (offline, '
            'batch, lockstep, start-up, real-time latency)')
    p = sub.add_parser('bench', help=text, description=text)
    p.add_argument('--quick', action='store_true',
                   help='fewer repeats, a 10 s real-time run (default 60 s) and no 1 kHz run')
    p.add_argument('--offline-only', action='store_true',
                   help='skip the runs over the graph')
    p.add_argument('--hog', action='store_true',
                   help='measure the floor, lockstep and the bridge again beside a CPU-bound '
                        'process (a busy PC), each against the floor of that minute')
    p.add_argument('--studies', type=int, nargs='?', const=10_000, metavar='DRAWS',
                   help='only the study engine: DRAWS draws of 4 s (default 10000) on its '
                        'local Dask cluster against a fork pool, and on 1 and 2 workers')
    p.add_argument('--viewer', type=int, nargs='?', const=7, metavar='RUNS',
                   help='only the live view\'s cost: RUNS lockstep runs (default 7) each '
                        'without it, with it and with a viewer subscribed, in turns; then '
                        'one run of 20 s a RUN (40 s at least) whose viewer of the robot '
                        'watches in every other 2 s')
    p.add_argument('--json', action='store_true', help='print the figures as JSON')
    p.set_defaults(func=cmd_bench)
