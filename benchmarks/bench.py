"""
Benchmarks: print the figures, as ratios against a baseline measured in the same run.

1. offline paper_sim: simulated time / wall time (goal >= 20x real time);
2. lockstep over DDS (the real graph, `fwfr-takeoff run`): loop speed from the plant's
   first to its last sample, against real time (goal >= 5x) and against the offline
   simulator measured in step 1 (goal: within 3x), with both executors;
3. real time at 500 Hz for 30 s (hanging point, LQR): state-to-command latency p50/p99
   and the share of late commands (goal: p99 <= 1 ms, <= 0.1 % late).

Usage: .venv/bin/python benchmarks/bench.py [--quick]  (--quick: 10 s real-time run).
DDS stays on loopback (each run takes its own domain, see fwfr_takeoff.tools.launch).
"""
import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_LOCALHOST_ONLY', '1')

from fwfr_takeoff.core.logs import cdr  # noqa: E402
from fwfr_takeoff.core.logs.mcap_log import read_log  # noqa: E402
from fwfr_takeoff.core.sim.scenario import load_scenario  # noqa: E402
from fwfr_takeoff.core.sim.simulator import simulate  # noqa: E402

CLI = [sys.executable, '-m', 'fwfr_takeoff.tools.cli']
STAMP = re.compile(r'\[(\d+\.\d+)\] \[plant\]: (starting|completed|FELL)')


def offline_ratio(repeats=5):
    scenario = load_scenario('paper_sim')
    simulate(scenario)   # warm-up (imports, caches)
    walls = []
    for _ in range(repeats):
        start = time.perf_counter()
        simulate(scenario)
        walls.append(time.perf_counter() - start)
    wall = statistics.median(walls)
    return scenario.params['timing.duration'] / wall, wall


def graph_loop(folder: Path, executor: str, *extra):
    env = dict(os.environ, FWFR_EXECUTOR=executor)
    out = subprocess.run(CLI + ['run', *extra, '--no-plots', '-o', str(folder)],
                         capture_output=True, text=True, env=env, timeout=900)
    stamps = dict((kind, float(t)) for t, kind in
                  STAMP.findall((folder / 'nodes' / 'plant.log').read_text()))
    end = stamps.get('completed', stamps.get('FELL'))
    if 'starting' not in stamps or end is None:
        raise SystemExit(f'run failed ({executor}):\n{out.stdout}\n{out.stderr}')
    return end - stamps['starting']


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--quick', action='store_true', help='real-time run of 10 s, not 30 s')
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix='fwfr-bench-'))

    ratio, wall = offline_ratio()
    duration = load_scenario('paper_sim').params['timing.duration']
    print(f'offline paper_sim: {duration:.1f} s simulated in {wall * 1e3:.0f} ms -> '
          f'{ratio:.1f}x real time (goal >= 20x)')

    for executor in ('events', 'single'):
        loop = graph_loop(tmp / f'lockstep-{executor}', executor, 'paper_sim')
        print(f'lockstep over DDS ({executor} executor): {duration:.1f} s simulated in '
              f'{loop:.2f} s -> {duration / loop:.2f}x real time (goal >= 5x), '
              f'{loop / wall:.1f}x slower than offline (goal <= 3x), '
              f'{loop / (duration / 0.002) * 1e3:.3f} ms per sample')

    seconds = 10.0 if args.quick else 30.0
    for executor in ('single', 'events'):
        realtime(tmp / f'realtime-{executor}', executor, seconds)
    print(f'(machine: {os.cpu_count()} cores; logs in {tmp})')


def realtime(folder, executor, seconds):
    loop = graph_loop(folder, executor, 'paper_experiment', '--realtime', '--mode',
                      'lqr', '--set', f'timing.duration={seconds}')
    log = read_log(folder / 'paper_experiment.mcap')
    values = dict(cdr.decode_diagnostic_array(log.messages['/diagnostics'][-1][1])[2][0][4])
    samples = int(values['sample'])
    late = int(values['late_commands'])
    status = cdr.decode_diagnostic_array(log.messages['/diagnostics'][-1][1])[2][0][2]
    print(f'real time at 500 Hz, {seconds:.0f} s ({status}): {samples} samples took '
          f'{loop:.2f} s wall '
          f'({samples / loop:.0f} Hz achieved); latency p50 {values["latency_p50_ms"]} ms, '
          f'p99 {values["latency_p99_ms"]} ms (goal <= 1 ms), max {values["latency_max_ms"]} ms; '
          f'late commands {late} = {100 * late / samples:.1f} % (goal <= 0.1 %), '
          f'zeroed samples {values["zeroed_samples"]} [{executor} executor]')


if __name__ == '__main__':
    main()
