"""
The serial bridge against the Nucleo emulator (the C firmware core on a pseudo-terminal).

In-process tests drive `NucleoLink` (the PC end) against `NucleoEmulator` in a thread:
handshake, calibration, corrupt bytes, a frozen link, a port closed and reopened. The graph
tests run `fwfr-takeoff run --hardware` against `fwfr-takeoff nucleo-emulator` as the user
would, at 100 Hz: at 200 Hz the graph misses its cycle often enough to lose the inverted
balance now and then, at 500 Hz always (README, "From the simulator to the bench").
"""
import json
import math
import os
import re
import subprocess
import threading
import time

import numpy as np
import pytest

from fwfr_takeoff.core import contract as ifc
from fwfr_takeoff.core.bridge import protocol as pr
from fwfr_takeoff.core.bridge.calibration import Calibration
from fwfr_takeoff.core.logs import cdr
from fwfr_takeoff.core.logs.mcap_log import read_log
from fwfr_takeoff.core.logs.runlog import series_from_log
from fwfr_takeoff.core.sim.scenario import load_scenario
from fwfr_takeoff.core.sim.simulator import simulate
from fwfr_takeoff.hardware.emulator import Faults, NucleoEmulator
from fwfr_takeoff.hardware.link import LinkError, NucleoLink
from fwfr_takeoff.ros_env import localhost_by_default
from graph_helpers import CLI

# the rehearsal rate and the hip tracking that suits it (README, "From the simulator to
# the bench"); paper_experiment is the hanging balance, paper_sim the inverted one
BENCH = {'timing.sample_period': 0.01, 'controller.fl_pole': 15.0}
SAMPLES_10S = round(10.0 / BENCH['timing.sample_period']) + 1
BENCH_ARGS = ['--profile', 'prototype'] + [a for k, v in BENCH.items() for a in
                                           ('--set', f'{k}={v}')]


class Bench:
    """An emulator serving a pty in a thread, and a link to it; stopped on exit."""

    def __init__(self, tmp_path, scenario='paper_experiment', faults=Faults(), stale_s=0.2,
                 firmware='c'):
        self.events, self.states = [], []
        self.emulator = NucleoEmulator(load_scenario(scenario, BENCH, 'prototype'),
                                       faults=faults, link=tmp_path / 'nucleo',
                                       report=self.events.append, firmware=firmware)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.emulator.run,
                                       kwargs={'stop': self.stop.is_set}, daemon=True)
        self.thread.start()
        self.link = NucleoLink(str(tmp_path / 'nucleo'), 230400,
                               lambda state, now: self.states.append((state, now)),
                               stale_s=stale_s, on_event=self.events.append)

    def answer(self, seconds, torques=(0, 0)):
        """Answer every new STATE with an enabled COMMAND for `seconds`."""
        answered, end = 0, time.monotonic() + seconds
        while time.monotonic() < end:
            if len(self.states) > answered:
                answered = len(self.states)
                self.link.send_command(self.states[-1][0].sample, True, *torques)
            time.sleep(0.0005)

    def close(self):
        self.link.close()
        self.stop.set()
        self.thread.join(timeout=5)


@pytest.fixture
def bench(tmp_path):
    made = []

    def make(**kwargs):
        made.append(Bench(tmp_path, **kwargs))
        return made[-1]
    yield make
    for b in made:
        b.close()


@pytest.mark.node
@pytest.mark.parametrize('firmware', ['c', 'python'])
def test_handshake_then_states_read_the_emulated_angles_through_the_calibration(bench,
                                                                                firmware):
    b = bench(firmware=firmware)
    b.link.start()
    b.answer(0.5)
    assert any('link up' in e for e in b.events)
    assert len(b.states) > 0.6 * 0.5 / BENCH['timing.sample_period']   # after the handshake
    samples = [s.sample for s, _ in b.states]
    assert samples == list(range(samples[0], samples[0] + len(samples)))
    angles = Calibration().angles(b.states[-1][0])
    truth = b.emulator.stage.q[0]
    step = 2 * math.pi / 2 ** 12   # the hip ADC's step; the encoders are finer
    assert np.abs(angles - truth).max() < 3 * step + 3e-3   # a cycle of motion, the noise
    assert b.link.counters()['crc_errors'] == 0 and b.link.counters()['lost_frames'] == 0


@pytest.mark.node
def test_a_port_that_cannot_be_opened_is_named(tmp_path):
    link = NucleoLink(str(tmp_path / 'no-such-port'), 230400, lambda *_: None)
    with pytest.raises(LinkError, match='no-such-port'):
        link.start()


@pytest.mark.node
def test_a_nucleo_of_another_protocol_version_is_refused_naming_both(tmp_path):
    master, slave = os.openpty()
    path = os.ttyname(slave)

    def nucleo_v2():   # answers every HELLO as a version-2 firmware would
        reader = pr.FrameReader()
        while True:
            try:
                data = os.read(master, 256)
            except OSError:
                return
            for frame in reader.feed(data):
                if isinstance(frame, pr.Hello):
                    os.write(master, pr.encode_frame(pr.HelloAck(0, 2, False, 2000)))
    threading.Thread(target=nucleo_v2, daemon=True).start()
    link = NucleoLink(path, 230400, lambda *_: None)
    try:
        with pytest.raises(LinkError, match='version 2; this bridge speaks 1'):
            link.start()
    finally:
        link.close()
        os.close(master)
        os.close(slave)


@pytest.mark.node
def test_one_percent_corrupt_bytes_are_counted_on_both_sides_and_the_link_holds(bench):
    b = bench(faults=Faults(corrupt_rate=0.01))
    b.link.start()
    b.answer(2.0, torques=(50, -20))
    counts = b.link.counters()
    nucleo = b.emulator.core.counters()
    assert counts['link'] == 'up' and counts['reconnects'] == 0
    assert counts['crc_errors'] + counts['cobs_errors'] > 5, counts
    assert counts['lost_frames'] > 5                     # STATE frames that were dropped
    assert nucleo['crc_errors'] + nucleo['cobs_errors'] > 5, nucleo
    # at 1 % per byte, a 20-byte STATE survives with probability 0.99^20 = 82 %
    assert len(b.states) > 0.6 * 2.0 / BENCH['timing.sample_period']


@pytest.mark.node
def test_a_frozen_link_zeroes_the_torques_within_the_watchdog_and_is_reported(bench):
    b = bench(faults=Faults(freeze_at=0.5, freeze_ms=400))
    b.link.start()
    b.answer(1.5, torques=(100, 0))
    zeroed = b.emulator.summary()['zeroed_after_freeze_ms']
    assert zeroed <= 50.0, zeroed   # the firmware's watchdog_ms
    assert any('link down: no STATE' in e for e in b.events), b.events
    assert b.link.counters()['reconnects'] == 1 and b.link.up   # back after the freeze
    assert b.emulator.board.enabled                              # and torques again


@pytest.mark.node
def test_a_port_closed_and_reopened_is_reconnected_within_a_second(bench):
    b = bench(faults=Faults(reopen_at=0.5))
    b.link.start()
    b.answer(2.5)
    reopened = [i for i, e in enumerate(b.events) if 'port reopened' in e]
    assert reopened and any('link up' in e for e in b.events[reopened[0]:])
    states_after = [now for _, now in b.states]
    gaps = np.diff(states_after)
    assert gaps.max() < 1.0 + 0.3, gaps.max()   # 0.3 s closed, then reconnected within 1 s
    assert b.link.counters()['reconnects'] == 1


def run_on_emulator(tmp_path, scenario, emulator_args=(), duration=10.0):
    env = localhost_by_default(dict(os.environ))
    link = tmp_path / 'nucleo'
    emulator = subprocess.Popen(
        CLI + ['nucleo-emulator', scenario, *BENCH_ARGS, '--link', str(link),
               *emulator_args, '--json'],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        deadline = time.monotonic() + 60
        while not link.exists() and time.monotonic() < deadline and emulator.poll() is None:
            time.sleep(0.05)
        assert link.exists(), emulator.communicate(timeout=10)
        run = subprocess.run(
            CLI + ['run', scenario, *BENCH_ARGS, '--set', f'timing.duration={duration}',
                   '--hardware', str(link), '--no-plots', '-o', str(tmp_path / 'run')],
            capture_output=True, text=True, env=env, timeout=300)
    finally:
        emulator.terminate()
        out, err = emulator.communicate(timeout=30)
    summary = [line for line in out.splitlines() if line.startswith('{')]
    return run, (json.loads(summary[-1]) if summary else {}), tmp_path / 'run' / f'{scenario}.mcap'


@pytest.mark.graph
@pytest.mark.parametrize('scenario', ['paper_sim', 'paper_experiment'])
def test_the_graph_holds_the_balance_for_10_s_through_the_bridge(tmp_path, scenario):
    run, emulator, log_path = run_on_emulator(tmp_path, scenario)
    assert run.returncode == 0, run.stdout + run.stderr
    assert 'the plant: completed upright (exit 0)' in run.stdout
    log = read_log(log_path)
    assert not log.truncated and len(log.messages[ifc.JOINT_STATES]) == SAMPLES_10S
    series = series_from_log(log, 3)
    assert series['state_source'] == 'measured' and len(series['q']) >= SAMPLES_10S - 5
    offline = simulate(load_scenario(scenario, dict(BENCH, **{'timing.duration': 10.0}),
                                     'prototype')).record.arrays()
    # as physically consistent as a simulated run: the same motion within a degree
    bridge_peak = np.degrees(np.abs(series['q'] - series['q'][0]).max(axis=0))
    offline_peak = np.degrees(np.abs(offline['q'] - offline['q'][0]).max(axis=0))
    assert np.abs(bridge_peak - offline_peak).max() < 1.5, (bridge_peak, offline_peak)
    # the Nucleo's view of the loop's delay: most answers act in the next cycle
    values = dict(cdr.decode_diagnostic_array(log.messages[ifc.DIAGNOSTICS][-1][1])[2][0][4])
    after = dict(item.split(':') for item in values['applied_after_samples'].split())
    assert int(after['1']) >= 0.8 * sum(map(int, after.values())), after
    assert emulator['cycles'] >= SAMPLES_10S - 1, emulator
    assert emulator['frames_ok'] >= 0.95 * SAMPLES_10S, emulator


@pytest.mark.graph
def test_the_hanging_balance_holds_with_one_percent_corrupt_bytes(tmp_path):
    run, emulator, log_path = run_on_emulator(tmp_path, 'paper_experiment',
                                              ['--corrupt-rate', '0.01'], duration=10.0)
    assert run.returncode == 0, run.stdout + run.stderr
    log = read_log(log_path)
    assert len(log.messages[ifc.JOINT_STATES]) > 0.7 * SAMPLES_10S   # lost STATEs are gaps
    values = dict(cdr.decode_diagnostic_array(log.messages[ifc.DIAGNOSTICS][-1][1])[2][0][4])
    assert int(values['crc_errors']) + int(values['cobs_errors']) > 10, values
    assert int(values['lost_frames']) > 10
    assert emulator['crc_errors'] + emulator['cobs_errors'] > 10, emulator
    assert re.search(r'stayed upright\s+yes', run.stdout), run.stdout
