"""`fwfr-takeoff bringup` against the Nucleo emulator, its computations, and bad benches."""
import contextlib
import math
import os
import pty
import re
import subprocess

import numpy as np
import pytest

from fwfr_takeoff.core.bridge import bringup as bu
from fwfr_takeoff.core.bridge import protocol as pr
from fwfr_takeoff.core.bridge.calibration import Calibration
from fwfr_takeoff.core.sim.parameters import read_parameter_file
from fwfr_takeoff.core.sim.scenario import load_scenario
from fwfr_takeoff.ros_env import localhost_by_default
from graph_helpers import CLI, fake_nucleo, nucleo_emulator

# how the emulator's sensors are mounted: offsets and directions a bring-up must find (the
# scales: a turn over the AS5047's 2^14 counts and over the hip ADC's 2^12)
MOUNTING = f"""/plant:
  ros__parameters:
    serial:
      baud: 230400
    calibration:
      offsets: [1000.0, 15000.0, 1800.0]
      scales: [{2 * math.pi / 2 ** 14!r}, {2 * math.pi / 2 ** 14!r}, {2 * math.pi / 2 ** 12!r}]
      directions: [-1.0, 1.0, -1.0]
      torque_gains: [1.0, 1.0]
"""


def _state(k, counts, flags=0):
    return pr.State(seq=k % 256, sample=k, time_us=2000 * k, theta1=counts[0],
                    theta2=counts[1], hip=counts[2], command_seq=0, flags=flags)


@pytest.mark.unit
def test_offsets_directions_and_encoder_checks():
    calibration = Calibration()
    scales = calibration.scales
    pose = np.radians([-90.0, 10.0, -5.0])
    mounted = Calibration((1000, 15000, 1800), scales, (-1, 1, -1))
    counts = mounted.counts(pose)
    assert bu.offsets_at_pose(counts, pose, scales, (-1, 1, -1)) == pytest.approx(
        [1000, 15000, 1800], abs=1.0)
    assert bu.direction(+40.0, -2.0, 1.0, 'θ1') == -1 and bu.direction(-40.0, -2.0, 1.0, 'θ1') == 1
    with pytest.raises(bu.BringupError, match='did not move clearly'):
        bu.direction(3.0, 1.0, 1.0, 'θ2')
    rest = [_state(k, (100 + k % 2, 200, 2000)) for k in range(100)]
    report = bu.encoder_report(rest, calibration)
    assert report[0]['distinct_counts'] == 2 and report[1]['distinct_counts'] == 1
    bu.check_encoders(report, len(rest))
    flagged = rest[:50] + [_state(k, (100, 200, 2000), pr.ENCODER_FAULT) for k in range(50, 53)]
    with pytest.raises(bu.BringupError, match='encoder error flag in 3 of 53'):
        bu.check_encoders(bu.encoder_report(flagged, calibration), len(flagged))
    railed = [_state(k, (100, 200, 4095)) for k in range(10)]
    with pytest.raises(bu.BringupError, match='on a rail'):
        bu.check_encoders(bu.encoder_report(railed, calibration), len(railed))
    # the step torque moves every joint, the way M⁻¹ says
    model = load_scenario('paper_experiment').model
    q = np.radians([-90.0, 0.0, 0.0])
    torque, acceleration = bu.step_torque(model.mass_matrix(q), model.gravity_vector(q),
                                          0.005, [1e-3] * 3)
    assert max(abs(t) for t in torque) == 0.005 and np.all(np.abs(acceleration) > 0.1)


@contextlib.contextmanager
def emulator_port(folder, env, extra=()):
    """Run the emulator with the sensors as MOUNTING says; yield its port, stop it after."""
    mounting = folder / 'mounting.yaml'
    mounting.write_text(MOUNTING)
    with nucleo_emulator(['paper_experiment', '--profile', 'prototype', '--set',
                          'initial.offset_deg=[0]', '--bridge-config', mounting,
                          '--duration', '60', *extra], folder / 'nucleo', env):
        yield folder / 'nucleo'


def cli(env, *args, stdin=None, timeout=120):
    return subprocess.run(CLI + [str(a) for a in args], input=stdin, capture_output=True,
                          text=True, env=env, timeout=timeout)


@pytest.mark.graph
def test_bringup_on_the_emulator_finds_the_mounting_and_the_run_holds(tmp_path):
    env = localhost_by_default(dict(os.environ))
    pose = ','.join(f'{v:.4f}' for v in np.degrees(
        load_scenario('paper_experiment', {'initial.offset_deg': [0.0]}).initial_q))
    with emulator_port(tmp_path, env) as link:
        out = cli(env, 'bringup', link, f'--pose-deg={pose}', '--directions', 'torque', '--yes',
                  '--link-s', '3', '-o', tmp_path / 'cal.yaml')
    assert out.returncode == 0, out.stdout + out.stderr
    for step in ('1 link: handshake accepted', '2 encoders at rest', '3 pose', '4 directions',
                 '5 torque step'):
        assert step in out.stdout, out.stdout
    # the round trip in cycles (the PC's share of it is this machine's: not bounded here),
    # and what it asks for, in the file too
    trip = re.search(r'1 round trip .*acted after (.*); answer_cycles (\d) keeps', out.stdout)
    assert trip, out.stdout
    shares = [float(v) for v in re.findall(r'\d+: ([\d.]+) %', trip.group(1))]
    assert sum(shares) == pytest.approx(100.0, abs=0.1 * len(shares))
    assert f'answer_cycles {trip.group(2)} keeps 99.9 %' in (tmp_path / 'cal.yaml').read_text()
    # and what another baud rate would leave to the PC, from the answers it timed, there too
    for baud in bu.LINK_RATES:
        assert re.search(rf'{baud} bit/s: answer_cycles 1: [\d.]+ % \(', out.stdout), out.stdout
        assert f'# {baud:>7} bit/s: answer_cycles 1:'.replace('#  ', '# ') in \
            (tmp_path / 'cal.yaml').read_text().replace('#  ', '# ')
    found = read_parameter_file(tmp_path / 'cal.yaml')
    np.testing.assert_allclose(found['calibration.offsets'], [1000, 15000, 1800], atol=2.0)
    assert found['calibration.directions'] == [-1.0, 1.0, -1.0]
    assert (tmp_path / 'cal.mcap').stat().st_size > 1000
    # the calibration found makes a run through the bridge hold the hanging robot
    (tmp_path / 'again').mkdir()
    with emulator_port(tmp_path / 'again', env) as link:
        run = cli(env, 'run', 'paper_experiment', '--profile', 'prototype', '--set',
                  'timing.duration=4', '--hardware', link, '--bridge-config',
                  tmp_path / 'cal.yaml', '--no-plots', '-o', tmp_path / 'run', timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    assert 'stayed upright                      yes' in run.stdout, run.stdout


@pytest.mark.graph
def test_an_encoder_flag_or_a_joint_that_does_not_turn_stops_the_bringup(tmp_path):
    env = localhost_by_default(dict(os.environ))
    with emulator_port(tmp_path, env, ('--encoder-fault-rate', '0.01')) as link:
        flagged = cli(env, 'bringup', link, '--yes', '--link-s', '1', '-o', tmp_path / 'cal.yaml')
    assert flagged.returncode == 2, flagged.stdout + flagged.stderr
    assert 'encoder error flag in' in flagged.stderr, flagged.stderr
    assert '5 torque step' not in flagged.stdout and not (tmp_path / 'cal.yaml').exists()
    # by hand: the emulator's joints are not turned, and the step says so before any torque
    (tmp_path / 'hand').mkdir()
    with emulator_port(tmp_path / 'hand', env) as link:
        still = cli(env, 'bringup', link, '--link-s', '1', '-o', tmp_path / 'hand.yaml',
                    stdin='\n' * 8)
    assert still.returncode == 2, still.stdout + still.stderr
    assert 'θ1, turned by hand, did not move clearly' in still.stderr, still.stderr
    assert 'torque step' not in still.stdout and not (tmp_path / 'hand.yaml').exists()


@pytest.mark.unit
def test_bad_benches_are_refused_with_one_line_and_no_torque(tmp_path):
    env = localhost_by_default(dict(os.environ))
    master, slave = pty.openpty()
    silent = os.ttyname(slave)
    bad = tmp_path / 'bad.yaml'
    bad.write_text(MOUNTING.replace('[1000.0, 15000.0, 1800.0]', '[1000.0, 15000.0, 9000.0]'))
    short = tmp_path / 'short.yaml'
    short.write_text(MOUNTING.replace('[1000.0, 15000.0, 1800.0]', '[1000.0, 15000.0]'))
    for args, message in (
            ((silent, '--yes'), 'link:'),
            ((silent, '--bridge-config', str(bad), '--yes'), 'offsets must lie within'),
            ((silent, '--bridge-config', str(short), '--yes'), 'calibration.offsets needs 3'),
            ((silent, '--scenario', 'bird5', '--yes'), 'the prototype has 3 joints'),
            ((silent, '--pose-deg', '0,0', '--yes'), '--pose-deg takes'),
            ((silent, '--step-torque', '0.5', '--yes'), '--step-torque must be')):
        out = cli(env, 'bringup', *args, '-o', tmp_path / 'cal.yaml', timeout=60)
        assert out.returncode == 2, (args, out.stdout, out.stderr)
        assert message in out.stderr and len(out.stderr.strip().splitlines()) == 1, out.stderr
        assert not (tmp_path / 'cal.yaml').exists()   # nothing written, no torque sent
    os.close(slave)
    os.close(master)
    # a board of another protocol version
    path, close = fake_nucleo(pr.HelloAck(0, 1, False, 2000))
    try:
        out = cli(env, 'bringup', path, '--yes', '-o', tmp_path / 'v.yaml', timeout=60)
    finally:
        close()
    assert out.returncode == 2 and 'version' in out.stderr, out.stdout + out.stderr
    assert len(out.stderr.strip().splitlines()) == 1, out.stderr


@pytest.mark.unit
def test_a_faster_link_leaves_the_pc_more_of_the_cycle():
    # answers that took 0.8 ms off the wire and one that took 1.5 ms, at 500 Hz: the wire
    # takes 1.43 ms of the 2 ms cycle at 230400 bit/s, 0.36 ms at 921600
    rows = bu.answers_in_time_by_rate([0.8] * 999 + [1.5], 500.0)
    share = {(baud, cycles): fits for baud, cycles, _, fits in rows}
    pc_ms = {(baud, cycles): left for baud, cycles, left, _ in rows}
    assert pc_ms[(230400, 1)] < 0.8 < pc_ms[(460800, 1)] < 1.5 < pc_ms[(921600, 1)]
    assert share[(230400, 1)] == 0.0 and share[(460800, 1)] == 0.999
    assert share[(921600, 1)] == 1.0 and share[(230400, 2)] == 1.0
    text = bu.format_rates(rows, 'a test')
    assert '921600 bit/s: answer_cycles 1: 100.00 % (1.64 ms)*' in text


def test_the_round_trip_is_read_from_the_command_the_nucleo_applied():
    """answer_lags pairs each STATE's command_seq with the sample that COMMAND answered."""
    sent = [(k % 256, k) for k in range(300)]   # an answer to every sample, seq wrapping
    applied = {k: k - 2 for k in range(2, 300)}  # each acts 2 cycles after its sample ...
    applied.update({150: 147, 151: 148})         # ... but 148's came late: 147 held over
    states = [pr.State(k % 256, k, 0, 0, 0, 0, applied[k] % 256 if k in applied else 0, 0)
              for k in range(300)]
    lags = bu.answer_lags(sent, states)
    assert lags.count(3) == 1 and max(lags) == 3 and min(lags) == 2
    assert len(lags) == 295   # 0..297 applied but 149; seq 0 (samples 0 and 256) left out
    assert bu.answer_cycles_for(lags) == 3 and bu.answer_cycles_for(lags, share=0.99) == 2
    with pytest.raises(bu.BringupError, match='no answer was applied'):
        bu.answer_cycles_for([])


@pytest.mark.graph
def test_a_slow_link_asks_for_more_answer_cycles(tmp_path):
    """2 ms added each way: the answers cannot act before 3 cycles after their sample."""
    env = localhost_by_default(dict(os.environ))
    with emulator_port(tmp_path, env, ['--latency-ms', '2']) as link:
        out = cli(env, 'bringup', link, '--yes', '--link-s', '2', '-o', tmp_path / 'cal.yaml')
    trip = re.search(r'answer_cycles (\d) keeps 99.9 %', out.stdout)
    assert trip and int(trip.group(1)) >= 3, out.stdout + out.stderr
    assert '--set actuators.delay_samples=' in out.stdout
