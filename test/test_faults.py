"""Faults inside the graph: a node killed mid-run, against the policy `run` applies."""
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from fwfr_takeoff.core import contract as ifc
from fwfr_takeoff.core.logs import cdr
from fwfr_takeoff.core.logs.mcap_log import LogError, read_log, repair_log
from fwfr_takeoff.core.logs.recovery import sample_stamp
from fwfr_takeoff.core.logs.runlog import PER_SAMPLE_TOPICS
from fwfr_takeoff.ros_env import localhost_by_default
from graph_helpers import CLI

pytestmark = pytest.mark.graph


# Real time runs the hanging point at the Nucleo's 500 Hz with LQR.
REALTIME = ['paper_experiment', '--realtime', '--mode', 'lqr']


def run_and_kill(tmp_path, node, realtime, at_time=2.4, duration=5.0):
    """Start `fwfr-takeoff run`, SIGKILL `node` once the plant is past `at_time` (s)."""
    out = tmp_path / 'run'
    args = CLI + ['run'] + (REALTIME if realtime else ['paper_sim']) + [
        '--set', f'timing.duration={duration}', '--no-plots', '-o', str(out)]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=localhost_by_default(dict(os.environ)))
    log = out / f"{'paper_experiment' if realtime else 'paper_sim'}.mcap"
    killed_at = None
    deadline = time.monotonic() + 120
    while proc.poll() is None and time.monotonic() < deadline and killed_at is None:
        time.sleep(0.05)
        pid_file = out / 'nodes' / f'{node}.pid'
        if not (pid_file.is_file() and log.is_file()):
            continue
        try:
            clocks = read_log(log).messages.get(ifc.CLOCK, [])
        except LogError:   # the recorder has created the file but not yet written its head
            continue
        if clocks and cdr.decode_clock(clocks[-1][1]) >= at_time * 1e9:
            os.kill(int(pid_file.read_text()), signal.SIGKILL)
            killed_at = time.monotonic()
    stdout, stderr = proc.communicate(timeout=180)
    assert killed_at is not None, stdout + stderr
    return proc.returncode, stdout, stderr, log


def rosbags_message_count(path: Path) -> int:
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        return sum(1 for _ in reader.messages())


@pytest.mark.parametrize('realtime', [False, True], ids=['lockstep', 'realtime'])
def test_killed_recorder_is_restarted_and_the_loop_goes_on(tmp_path, realtime):
    # the restarted recorder needs 1-2 s of wall time to start and be discovered: samples
    # in that gap are not recorded (docs, Faults), so the run goes on for 14 s of its
    # time after the kill (lockstep runs faster than real time: several seconds of wall)
    duration = 16.0
    code, stdout, stderr, first = run_and_kill(tmp_path, 'recorder', realtime,
                                               duration=duration, at_time=2.0)
    assert 'node recorder exited (code -9)' in stderr and 'restarted' in stderr
    assert 'the plant: completed upright (exit 0)' in stdout, stdout + stderr
    assert '(truncated)' in stdout and 'NO (fell' not in stdout
    assert code == 1   # the record is not whole: said in the exit code too
    second = first.with_name(first.stem + '.2.mcap')
    cut = read_log(first)
    assert cut.truncated and len(cut.messages[ifc.JOINT_STATES]) > 200
    report = repair_log(first, tmp_path / 'repaired.mcap')
    assert report.messages == sum(len(m) for m in cut.messages.values())
    assert rosbags_message_count(tmp_path / 'repaired.mcap') == report.messages
    later = read_log(second)
    assert not later.truncated
    if not realtime and not any(later.messages.values()):
        # the DDS failure the docs name (Not done yet): in lockstep, now and then, the
        # new recorder's readers match and yet nothing reaches them; the run must say the
        # segment is empty, not pass it over
        assert f'log segment after a recorder restart: {second} (no samples)' in stdout, stdout
        return
    assert later.messages[ifc.DIAGNOSTICS]
    last_clock = cdr.decode_clock(later.messages[ifc.CLOCK][-1][1])
    assert last_clock == duration * 1e9   # the second segment runs to the last sample
    held = sorted(cdr.decode_joint_state(data)[0] for _, data in
                  later.messages.get(ifc.JOINT_STATES, []))
    if held:   # run prints what the segment holds, from its /joint_states
        assert f'{len(held)} samples, t = {held[0] / 1e9:.3f} .. {duration:.3f} s' in stdout, \
            stdout
    else:
        assert f'{second} (no samples)' in stdout, stdout
        return
    # in its first samples Fast DDS delivers the new recorder some, not all (CI runs lost 69
    # within 0.64 s of run time); what it missed was asked for and sent again: the segment
    # holds every sample of every per-sample stream from its first on (500 Hz; the
    # transient-local streams also hold their writers' history from before it)
    period = 2_000_000
    wanted = set(range(held[0] // period, round(duration * 1e9) // period + 1))
    for topic in PER_SAMPLE_TOPICS:
        samples = {sample_stamp(topic, data) // period
                   for _, data in later.messages.get(topic, [])}
        assert not wanted - samples, (topic, sorted(wanted - samples)[:10],
                                      len(wanted - samples), stdout)


@pytest.mark.parametrize('node', ['controller', 'gpi_observer'])
def test_lockstep_stops_at_once_without_observer_or_controller(tmp_path, node):
    started = time.monotonic()
    code, stdout, stderr, path = run_and_kill(tmp_path, node, False, duration=20.0)
    assert code == 1 and f'node {node} exited (code -9)' in stderr
    assert 'lockstep cannot advance' in stderr
    assert time.monotonic() - started < 60   # not the 20 s of the run after the kill
    log = read_log(path)
    assert not log.truncated   # the recorder closed the log on the stop
    assert '(truncated)' in stdout


def test_realtime_command_timeout_zeroes_torques_and_says_so(tmp_path):
    code, stdout, stderr, path = run_and_kill(tmp_path, 'controller', True, at_time=1.0)
    assert code == 1 and 'command timeout zeroes the torques' in stderr
    log = read_log(path)
    texts = [data for _, data in log.messages[ifc.DIAGNOSTICS]]
    faults = [t for t in texts if b'command timeout at t = ' in t]
    assert faults, 'the plant reported no command timeout on /diagnostics'
    efforts = [cdr.decode_joint_state(d)[5] for _, d in log.messages[ifc.JOINT_STATES][-50:]]
    assert all(e[1:] == [0.0] * (len(e) - 1) for e in efforts)   # zero knee and hip torque


def test_killed_trajectory_node_leaves_the_run_going(tmp_path):
    # lockstep runs at several times real time: the kill must come well before the end
    code, stdout, stderr, _ = run_and_kill(tmp_path, 'trajectory', False, duration=20.0)
    assert 'keeps the trajectory it holds' in stderr
    assert 'the plant: completed upright (exit 0)' in stdout and 'stayed upright' in stdout
    assert code == 1
