"""
The serial bridge against the Nucleo emulator (the C firmware core on a pseudo-terminal).

In-process tests drive `NucleoLink` (the PC end) against `NucleoEmulator` in a thread:
handshake, calibration, the wire's time, the fixed answer delay, corrupt bytes, a frozen
link, a port closed and reopened. The graph tests run `fwfr-takeoff run --hardware` against
`fwfr-takeoff nucleo-emulator` as the user would, at the prototype's own 500 Hz with the
wire charged at 230400 bit/s and every answer acting two cycles after its sample.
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
from fwfr_takeoff.core.bridge.calibration import Calibration, calibration_from_parameters
from fwfr_takeoff.core.bridge.start import START_STILL_DEG, StartHold
from fwfr_takeoff.core.logs import cdr
from fwfr_takeoff.core.logs.mcap_log import read_log
from fwfr_takeoff.core.logs.runlog import calibration_of_log, series_from_log
from fwfr_takeoff.core.sim.parameters import read_parameter_file
from fwfr_takeoff.core.sim.rerun import replay_robot, rerun_controller
from fwfr_takeoff.core.sim.scenario import build_scenario, hardware_config_path, load_scenario
from fwfr_takeoff.hardware.emulator import Faults, NucleoEmulator
from fwfr_takeoff.hardware.link import LinkError, NucleoLink
from fwfr_takeoff.ros_env import localhost_by_default
from graph_helpers import CLI, fake_nucleo, machine_stalled, nucleo_emulator

# the prototype as it is: 500 Hz, answers two cycles after their sample (its profile);
# paper_experiment is the hanging balance, paper_sim the inverted one
PERIOD = 0.002
ANSWER_CYCLES = 2
SAMPLES_10S = round(10.0 / PERIOD) + 1
BENCH_ARGS = ['--profile', 'prototype']


class Bench:
    """An emulator serving a pty in a thread, and a link to it; stopped on exit."""

    def __init__(self, tmp_path, scenario='paper_experiment', faults=Faults(), stale_s=0.2,
                 firmware='c'):
        self.events, self.states = [], []
        self.emulator = NucleoEmulator(load_scenario(scenario, profile='prototype'),
                                       faults=faults, link=tmp_path / 'nucleo',
                                       report=self.events.append, firmware=firmware)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.emulator.run,
                                       kwargs={'stop': self.stop.is_set}, daemon=True)
        self.thread.start()
        self.link = NucleoLink(str(tmp_path / 'nucleo'), 230400,
                               lambda state, now: self.states.append((state, now)),
                               period_us=round(PERIOD * 1e6), answer_cycles=ANSWER_CYCLES,
                               stale_s=stale_s, on_event=self.events.append)
        self.answered = []   # (steady time, COMMAND seq, the sample it answered) as sent

    def answer(self, seconds, torques=(0, 0), states=None, until=None):
        """
        Answer every new STATE with an enabled COMMAND for `seconds`, or until `states` came.

        With `states` or `until` (a condition), `seconds` only bounds the wait: a test waits
        for what it counts, so that a machine that stalls the emulator's thread delays it,
        not fails it.
        """
        answered, end = 0, time.monotonic() + seconds
        while time.monotonic() < end and (states is None or len(self.states) < states) and \
                (until is None or not until()):
            if len(self.states) > answered:
                answered = len(self.states)
                sample = self.states[-1][0].sample
                seq = self.link.send_command(sample, True, *torques)
                if seq is not None:
                    self.answered.append((time.monotonic(), seq, sample))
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
    b.answer(30.0, states=250)
    assert any('link up' in e for e in b.events)
    assert len(b.states) >= 250   # after the handshake
    samples = [s.sample for s, _ in b.states]
    assert samples == list(range(samples[0], samples[0] + len(samples)))
    angles = Calibration().angles(b.states[-1][0])
    truth = b.emulator.robot.q
    step = 2 * math.pi / 2 ** 12   # the hip ADC's step; the encoders are finer
    assert np.abs(angles - truth).max() < 3 * step + 3e-3   # a cycle of motion, the noise
    assert b.link.counters()['crc_errors'] == 0 and b.link.counters()['lost_frames'] == 0


@pytest.mark.node
def test_the_start_holds_a_still_robot_until_the_first_answer_and_rebases_on_the_newest():
    start, pose = StartHold(), np.radians([110.0, -35.7, -37.8])
    assert not start.waiting and not start.holds(pose, 'before sample 0')
    start.begin(pose)
    still = math.radians(0.9 * START_STILL_DEG)
    for cycle in range(1, 4):   # encoder noise, the robot held: waits
        assert start.holds(pose + still * (-1) ** cycle, cycle)
    assert start.waiting and start.answered() == 3   # sample 0 becomes the newest held
    assert not start.waiting and not start.holds(pose, 4)   # then every STATE is published


def test_the_start_lets_go_of_a_robot_that_moves_and_keeps_the_first_clock():
    start, pose = StartHold(), np.zeros(3)
    start.begin(pose)
    assert start.holds(pose, 1)
    moved = pose + np.radians([0.0, 2 * START_STILL_DEG, 0.0])
    assert not start.holds(moved, 2) and start.moved_deg == pytest.approx(2 * START_STILL_DEG)
    assert not start.waiting and not start.holds(pose, 3)   # for good, back or not
    assert start.answered() is None   # the clock keeps sample 0's time


def test_a_port_that_cannot_be_opened_is_named(tmp_path):
    link = NucleoLink(str(tmp_path / 'no-such-port'), 230400, lambda *_: None, period_us=2000,
                      answer_cycles=2)
    with pytest.raises(LinkError, match='no-such-port'):
        link.start()


@pytest.mark.node
@pytest.mark.parametrize('ack, reason', [
    (pr.HelloAck(0, 3, False, 2000), 'version 3; this bridge speaks 2'),
    (pr.HelloAck(0, 2, False, 2000), 'refused answers 2 cycles after their sample'),
    (pr.HelloAck(0, 2, True, 10000), 'cycles every 10000 µs, the PC every 2000 µs'),
])
def test_a_nucleo_that_refuses_or_runs_another_cycle_is_refused_with_the_reason(ack, reason):
    path, close = fake_nucleo(ack)
    link = NucleoLink(path, 230400, lambda *_: None, period_us=2000, answer_cycles=2)
    try:
        with pytest.raises(LinkError, match=reason):
            link.start()
        assert link.counters()['commands_sent'] == 0   # no torque was ever sent
    finally:
        link.close()
        close()


class SlowHelloNucleo:
    """
    A pty whose far end answers each HELLO `delay_s` late and restarts its session there.

    As the Nucleo does: every accepted HELLO starts a session at sample 0; its STATEs (one
    every 2 ms) carry the session's number in `hip`, so a reader can tell whose they are.
    """

    def __init__(self, delay_s: float):
        self.master, self.slave = os.openpty()
        self.path = os.ttyname(self.slave)
        self.delay_s, self.hellos, self.session, self.sample = delay_s, 0, 0, 0
        self.lock, self.running = threading.Lock(), True
        threading.Thread(target=self._read, daemon=True).start()
        threading.Thread(target=self._stream, daemon=True).start()

    def _read(self):
        reader = pr.FrameReader()
        while self.running:
            try:
                data = os.read(self.master, 256)
            except OSError:
                return
            for frame in reader.feed(data):
                if isinstance(frame, pr.Hello):
                    self.hellos += 1
                    threading.Timer(self.delay_s, self._answer).start()

    def _answer(self):
        with self.lock:
            self.session, self.sample = self.session + 1, 0
            os.write(self.master, pr.encode_frame(pr.HelloAck(self.session, 2, True, 2000)))

    def _stream(self):
        while self.running:
            time.sleep(0.002)
            with self.lock:
                if self.session:
                    os.write(self.master, pr.encode_frame(pr.State(
                        self.sample % 256, self.sample, 2000 * self.sample, 0, 0,
                        self.session, 0, 0)))
                    self.sample += 1

    def close(self):
        self.running = False
        time.sleep(0.05)
        os.close(self.master)
        os.close(self.slave)


@pytest.mark.node
def test_a_hello_answered_late_is_not_answered_by_a_second_session(tmp_path):
    """
    Up at the last HELLO's answer: every STATE passed on is of the session that stands.

    A HELLO_ACK slower than the 100 ms between HELLOs (a busy PC): the bridge has sent
    another, and the Nucleo's session restarts at its answer.
    """
    nucleo = SlowHelloNucleo(delay_s=0.25)
    got = []
    link = NucleoLink(nucleo.path, 230400, lambda state, _: got.append(state),
                      period_us=2000, answer_cycles=2)
    try:
        link.start()
        time.sleep(0.5)
    finally:
        link.close()
        nucleo.close()
    assert nucleo.hellos >= 2, nucleo.hellos   # the case: more than one HELLO went out
    assert got and {s.hip for s in got} == {nucleo.hellos}, sorted({s.hip for s in got})
    samples = [s.sample for s in got]
    assert samples[0] <= 2 and samples == list(range(samples[0], samples[0] + len(samples)))


@pytest.mark.node
def test_frames_take_their_time_on_the_wire_and_answers_act_two_cycles_later(bench):
    b = bench()
    b.link.start()
    b.answer(60.0, torques=(50, 0), states=1000)
    # a STATE leaves at its cycle's start (time_us) and is in when its 20 bytes have
    # crossed at 230400 bit/s: 0.868 ms (the emulator's clock is this process's)
    wire = pr.wire_length(pr.STATE) * 10 / 230400
    lags = [((round(now * 1e6) - s.time_us) % 2 ** 32) / 1e6 for s, now in b.states]
    assert min(lags) >= wire - 50e-6, (min(lags), wire)
    # the Nucleo names the command it applies: each acts exactly 2 cycles after its
    # sample, or later when its answer was late, never earlier
    delays = []
    for state, now in b.states:   # the newest COMMAND of that seq sent before the STATE came
        sent = [sample for at, seq, sample in b.answered if seq == state.command_seq and at < now]
        if state.flags & pr.ENABLED and sent:
            delays.append(state.sample - sent[-1])
    # (how many act on their cycle is this machine's timing: `fwfr-takeoff bench`)
    assert len(delays) > 500 and min(delays) == ANSWER_CYCLES, sorted(set(delays))


@pytest.mark.node
def test_one_percent_corrupt_bytes_are_counted_on_both_sides_and_the_link_holds(bench):
    b = bench(faults=Faults(corrupt_rate=0.01))
    b.link.start()
    b.answer(60.0, torques=(50, -20), states=800)
    counts = b.link.counters()
    nucleo = b.emulator.core.counters()
    assert counts['link'] == 'up' and counts['reconnects'] == 0
    assert counts['crc_errors'] + counts['cobs_errors'] > 5, counts
    assert counts['lost_frames'] > 5                     # STATE frames that were dropped
    assert nucleo['crc_errors'] + nucleo['cobs_errors'] > 5, nucleo
    # at 1 % per byte, a 20-byte STATE survives with probability 0.99^20 = 82 %: of the
    # cycles the STATEs span, most came through (counted on the Nucleo's cycles, not the
    # wall clock's)
    spanned = (b.states[-1][0].sample - b.states[0][0].sample) % 65536 + 1
    assert len(b.states) > 0.6 * spanned, (len(b.states), spanned)


@pytest.mark.node
def test_a_frozen_link_zeroes_the_torques_within_the_watchdog_and_is_reported(bench):
    b = bench(faults=Faults(freeze_at=0.5, freeze_ms=400))
    b.link.start()
    b.answer(30.0, torques=(100, 0), until=lambda: b.link.counters()['reconnects'] == 1 and
             b.link.up and b.emulator.board.enabled)
    zeroed = b.emulator.summary()['zeroed_after_freeze_ms']   # in the board's cycles
    assert zeroed <= 50.0 + PERIOD * 1e3, zeroed   # the firmware's watchdog_ms, and a cycle
    assert any('link down: no STATE' in e for e in b.events), b.events
    assert b.link.counters()['reconnects'] == 1 and b.link.up   # back after the freeze
    assert b.emulator.board.enabled                              # and torques again


@pytest.mark.node
def test_after_the_end_of_a_run_a_link_that_goes_down_starts_no_new_session(bench):
    """The node lives on after its run (until the log holds it): no HELLO in that time."""
    b = bench(faults=Faults(freeze_at=0.8, freeze_ms=300))
    b.link.start()
    b.answer(0.5, torques=(100, 0))
    b.link.end_session(b.states[-1][0].sample)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not any('link down' in e for e in b.events):
        time.sleep(0.05)   # the freeze takes the link down
    time.sleep(1.5)   # it would be back within 0.5 s of the freeze's end
    assert not b.emulator.board.enabled   # the end of the run turned the actuators off
    assert any('link down: no STATE' in e for e in b.events), b.events
    assert b.link.counters()['reconnects'] == 0 and not b.link.up
    assert sum('link up' in e for e in b.events) == 1   # the run's own session only


@pytest.mark.node
def test_a_port_closed_and_reopened_is_reconnected_within_a_second(bench):
    b = bench(faults=Faults(reopen_at=0.5))
    b.link.start()
    b.answer(30.0, until=lambda: b.link.counters()['reconnects'] == 1 and b.link.up)
    b.answer(0.2)
    reopened = [i for i, e in enumerate(b.events) if 'port reopened' in e]
    assert reopened and any('link up' in e for e in b.events[reopened[0]:])
    states_after = [now for _, now in b.states]
    gaps = np.diff(states_after)
    # 0.3 s closed, then the link finds the port gone (stale_s 0.2) and reopens it; the
    # the docs' "within a second" is this machine's time, so the bound leaves room for a
    # stall of the emulator's thread
    assert gaps.max() < 3.0, gaps.max()
    assert b.link.counters()['reconnects'] == 1


def run_on_emulator(tmp_path, scenario, emulator_args=(), duration=10.0, run_args=()):
    """Run through `nucleo-emulator` (its truth in tmp_path/truth.npz); (run, summary, log)."""
    env = localhost_by_default(dict(os.environ))
    link = tmp_path / 'nucleo'
    with nucleo_emulator([scenario, *BENCH_ARGS, *emulator_args, '--json', '--truth',
                          tmp_path / 'truth.npz'], link, env) as emulator:
        run = subprocess.run(
            CLI + ['run', scenario, *BENCH_ARGS, '--set', f'timing.duration={duration}',
                   '--hardware', str(link), '--no-plots', '-o', str(tmp_path / 'run'),
                   *run_args],
            capture_output=True, text=True, env=env, timeout=300)
    summary = [line for line in emulator.output[0].splitlines() if line.startswith('{')]
    return run, (json.loads(summary[-1]) if summary else {}), tmp_path / 'run' / f'{scenario}.mcap'


STALL_MS = 10 * PERIOD * 1e3   # an answer this late: the machine stalled, not the loop


def run_on_emulator_unless_stalled(tmp_path, scenario, repeated, emulator_args=(),
                                   duration=10.0):
    """
    `run_on_emulator`, once more if the run failed while the whole machine stalled.

    The graph and the emulator can stop together for tens of ms (graph_helpers.
    machine_stalled); an inverted robot may fall then. Such a run is repeated once (and
    says so in the test report: conftest `repeated`); a second failure fails.
    """
    first = tmp_path / 'first'
    first.mkdir()
    result = run_on_emulator(first, scenario, emulator_args, duration)
    if result[0].returncode != 0 and machine_stalled(result[2], STALL_MS):
        repeated(f'the machine stalled (an answer >= {STALL_MS:g} ms late) and the run failed')
        first = tmp_path / 'again'
        first.mkdir()
        result = run_on_emulator(first, scenario, emulator_args, duration)
    return (*result, first / 'truth.npz')


# what the sensors add to the true angles: the emulator's Gaussian noise (the profile's
# sensors.noise_std_deg), bounded at 6 sigma (over 3 x 5000 readings the chance of one
# beyond it is 3e-5), and half a count of each sensor's rounding (AS5047: 2^14 a turn,
# the hip ADC: 2^12)
NOISE_SIGMAS = 6.0
HALF_COUNTS_DEG = np.array([180.0 / 2 ** 14, 180.0 / 2 ** 14, 180.0 / 2 ** 12])


@pytest.mark.graph
@pytest.mark.parametrize('scenario, late', [('paper_sim', 0.0), ('paper_experiment', 0.0),
                                            ('paper_sim', 1 / 3)],
                         ids=['paper_sim', 'paper_experiment', 'paper_sim-a-third-late'])
def test_the_graph_holds_the_balance_for_10_s_through_the_bridge(tmp_path, scenario, late,
                                                                 repeated):
    """
    The balance through the bridge, and the same run offline: the same answers on the same cycles.

    What the machine's timing decides (which cycle each answer acted on) is read from the
    log, not asserted: the share on time belongs to `fwfr-takeoff bench`. Given it, the
    offline re-run is the run: the controller gives the recorded commands bit for bit, and
    the robot driven by them on the cycles the Nucleo applied them is the emulator's robot
    bit for bit, at any load.
    """
    run, emulator, log_path, truth_path = run_on_emulator_unless_stalled(
        tmp_path, scenario, repeated, ['--late-share', late] if late else [])
    assert run.returncode == 0, run.stdout + run.stderr
    assert 'the plant: completed upright (exit 0)' in run.stdout
    assert f'answers on their cycle ({ANSWER_CYCLES} after their sample)' in run.stdout
    log = read_log(log_path)
    assert not log.truncated and len(log.messages[ifc.JOINT_STATES]) == SAMPLES_10S
    series = series_from_log(log, 3)
    assert series['state_source'] == 'measured' and len(series['q_measured']) == SAMPLES_10S
    assert series['acted_known'].all()   # the log says which answer acted in every cycle
    scenario_of_log = build_scenario(log.parameters)
    rerun = rerun_controller(scenario_of_log, series)
    assert np.array_equal(rerun['commanded'], series['commanded'])
    robot = replay_robot(scenario_of_log, series, rerun['commanded'], calibration_of_log(log))
    truth = np.load(truth_path)
    cycles = {int(c): i for i, c in enumerate(truth['cycle'])}
    rows = [cycles[int(c)] for c in series['nucleo_cycle'][1:]]   # sample 0: held, read before
    assert np.array_equal(robot['q'][1:], truth['q'][rows])
    assert np.array_equal(robot['dq'][1:], truth['dq'][rows])
    bound = NOISE_SIGMAS * scenario_of_log.params['sensors.noise_std_deg'] + HALF_COUNTS_DEG
    off = np.degrees(np.abs(robot['q'] - series['q_measured'])).max(axis=0)
    assert np.all(off <= bound), (off, bound)
    # and it moved: the balance and the hip's reference, not a robot left hanging still
    assert np.degrees(np.ptp(robot['q'][:, 2])) > 10.0
    # the Nucleo's view of the loop's delay: answers act on their intended cycle (2) or
    # later, never earlier
    pairs = cdr.decode_diagnostic_array(log.messages[ifc.DIAGNOSTICS][-1][1])[2][0][4]
    keys = [key for key, _ in pairs]
    assert len(keys) == len(set(keys)), keys   # each key once (last_fault was twice)
    values = dict(pairs)
    assert float(values['first_answer_ms']) > 0, values
    # the log says how its angles and torques were read: the calibration of the run
    shipped = calibration_from_parameters(read_parameter_file(hardware_config_path('prototype')))
    assert values['calibration.offsets'] == str(list(shipped.offsets)), values
    assert values['calibration.torque_gains'] == str(list(shipped.torque_gains)), values
    after = {int(k.rstrip('+')): int(n) for k, n in
             (item.split(':') for item in values['applied_after_samples'].split())}
    assert min(after) == ANSWER_CYCLES and values['answer_cycles'] == str(ANSWER_CYCLES)
    acted = series['acted_ns'] >= 0
    lags = (series['stamps_ns'][acted] - series['acted_ns'][acted]) // round(PERIOD * 1e9)
    assert lags.min() == ANSWER_CYCLES and np.bincount(lags)[ANSWER_CYCLES] == after[2]
    if late:   # a third of the cycles stalled: their answers acted later, and it held
        assert np.mean(lags > ANSWER_CYCLES) > 0.5 * late, np.bincount(lags)
    assert emulator['cycles'] >= SAMPLES_10S - 1, emulator
    # every COMMAND the bridge sent reached the firmware whole (no fault injected)
    assert emulator['crc_errors'] == emulator['cobs_errors'] == 0, emulator
    assert emulator['frames_ok'] >= int(values['commands_sent']), (emulator, values)


@pytest.mark.graph
def test_the_hanging_balance_holds_with_one_percent_corrupt_bytes(tmp_path, repeated):
    run, emulator, log_path, _ = run_on_emulator_unless_stalled(
        tmp_path, 'paper_experiment', repeated, ['--corrupt-rate', '0.01'], duration=10.0)
    assert run.returncode == 0, run.stdout + run.stderr
    log = read_log(log_path)
    assert len(log.messages[ifc.JOINT_STATES]) > 0.7 * SAMPLES_10S   # lost STATEs are gaps
    values = dict(cdr.decode_diagnostic_array(log.messages[ifc.DIAGNOSTICS][-1][1])[2][0][4])
    assert int(values['crc_errors']) + int(values['cobs_errors']) > 10, values
    assert int(values['lost_frames']) > 10
    assert emulator['crc_errors'] + emulator['cobs_errors'] > 10, emulator
    assert re.search(r'stayed upright\s+yes', run.stdout), run.stdout


@pytest.mark.graph
@pytest.mark.parametrize('fault', [('--freeze-at', '3', '--freeze-ms', '200'),
                                   ('--reopen-at', '3')], ids=['freeze', 'reopen'])
def test_the_run_goes_on_through_a_frozen_or_reopened_link(tmp_path, fault):
    """The hanging balance over a link that stops for 0.2-0.3 s: reconnected, completed."""
    run, emulator, log_path = run_on_emulator(tmp_path, 'paper_experiment', fault, duration=8.0)
    assert run.returncode == 0, run.stdout + run.stderr
    assert 'the plant: completed upright (exit 0)' in run.stdout
    log = read_log(log_path)
    stamps = np.array([cdr.decode_joint_state(data)[0] for _, data in
                       log.messages[ifc.JOINT_STATES]]) / 1e9
    gaps = np.diff(stamps)
    assert gaps.max() < 1.0, gaps.max()                     # back within a second
    assert (gaps > 1.5 * PERIOD).sum() == 1, gaps[gaps > 1.5 * PERIOD]   # one gap only
    values = dict(cdr.decode_diagnostic_array(log.messages[ifc.DIAGNOSTICS][-1][1])[2][0][4])
    assert values['reconnects'] == '1' and values['link'] == 'up', values
    if '--freeze-at' in fault:   # the Nucleo's watchdog zeroed the torques in the gap
        assert emulator['zeroed_after_freeze_ms'] <= 50.0 + PERIOD * 1e3, emulator


@pytest.mark.graph
def test_a_refused_session_stops_the_run_with_the_reason_printed(tmp_path):
    path, close = fake_nucleo(pr.HelloAck(0, 2, True, 10000))   # a 100 Hz Nucleo
    try:
        run = subprocess.run(CLI + ['run', 'paper_experiment', *BENCH_ARGS, '--hardware', path,
                                    '--no-plots', '-o', str(tmp_path / 'run')],
                             capture_output=True, text=True, timeout=120,
                             env=localhost_by_default(dict(os.environ)))
    finally:
        close()
    assert run.returncode == 2, run.stdout + run.stderr
    assert 'cycles every 10000 µs, the PC every 2000 µs' in run.stderr, run.stderr


@pytest.mark.graph
def test_the_trace_times_the_path_from_the_nucleo_back_to_it(tmp_path):
    """
    `run --trace` and `nucleo-emulator --trace`: every hop of every sample, end to end.

    The hops from the Nucleo's cycle to its read of the answer follow one another, so per
    sample they add up to the round trip exactly; `fwfr-takeoff trace` prints them, and the
    misses it counts are answers read after their deadline.
    """
    from fwfr_takeoff.tools.trace import (LINK_RATES as RATES, _spans, answers_in_time_by_rate,
                                          missed_cycles, read_traces)
    nodes = tmp_path / 'run' / 'nodes'
    run, _, _ = run_on_emulator(tmp_path, 'paper_sim', ['--trace', nodes / 'nucleo.trace.csv'],
                                duration=3.0, run_args=['--trace'])
    assert run.returncode == 0, run.stdout + run.stderr
    samples = round(3.0 / PERIOD) + 1
    spans, chain = _spans(read_traces(nodes))
    assert set(chain) <= set(spans), set(chain) - set(spans)
    round_trip = spans['Nucleo cycle -> COMMAND read (round trip)']
    whole = set(round_trip).intersection(*(spans[label] for label in chain))
    # most samples traced end to end (some of the first and the last: the start's held
    # STATEs, an answer after the run's end; a stalled minute in CI left 11 of 1501 out)
    assert len(whole) >= 0.9 * samples
    for stamp in whole:
        total = round_trip[stamp]
        parts = [spans[label][stamp] for label in chain[1:]]   # from the cycle on
        assert abs(sum(parts) - total) < 1e-6, (stamp, parts, total)
        assert total > 0.87   # at least the STATE's time on the wire (20 bytes at 230400)
    misses = missed_cycles(nodes)
    assert misses['answers'] >= 0.9 * samples
    assert sum(misses['by_hop'].values()) == misses['missed']
    # the rates' table: more time left (a faster wire, a cycle more) never fits fewer (how
    # close it comes to the board's own count is the machine's: the emulator's cycles run
    # late in a stalled minute, and its deadlines with them; docs, "On a busy PC")
    rows, what = answers_in_time_by_rate(nodes)
    assert what.startswith('the STATE on the port') and len(rows) == 3 * len(RATES)
    share = {(baud, cycles): fits for baud, cycles, _, fits in rows}
    for (baud, cycles), fits in share.items():
        assert fits <= share.get((baud, cycles + 1), 1.0)
        faster = [b for b in RATES if b > baud]
        assert fits <= (share[(faster[0], cycles)] if faster else 1.0)
    shown = subprocess.run(CLI + ['trace', str(tmp_path / 'run')], capture_output=True,
                           text=True, timeout=60)
    assert shown.returncode == 0, shown.stderr
    assert 'Nucleo cycle -> COMMAND read (round trip)' in shown.stdout
    assert f"answers read after their deadline: {misses['missed']} of" in shown.stdout
    assert '921600 bit/s: answer_cycles 1:' in shown.stdout
