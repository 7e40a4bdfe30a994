"""The live view: a WebSocket client of Foxglove's protocol gets the running graph."""
import json
import os
import socket
import subprocess
import sys

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from fwfr_takeoff.core import contract as ifc
from fwfr_takeoff.core.sim.scenario import load_scenario
from fwfr_takeoff.core.logs import cdr
from fwfr_takeoff.core.logs.cdr_fixed import leading_stamp
from fwfr_takeoff.core.logs.runlog import open_run_log
from fwfr_takeoff.nodes.foxglove_live import (
    BURST_S, READER_DEPTH, LogSource, RateBudget, RunPace, thin)
from fwfr_takeoff.ros_env import localhost_by_default
from fwfr_takeoff.tools.commands.bench import paired_ratio, window_times
from fwfr_takeoff.tools.launch import DomainLock
from fwfr_takeoff.tools.viewer_client import FoxgloveClient
from graph_helpers import CLI, free_port

pytestmark = pytest.mark.graph


def stamp_ns(header) -> int:
    return header.stamp.sec * 10**9 + header.stamp.nanosec


def live_run(tmp_path, seconds: float) -> dict:
    """Run paper_sim in real time served on a free port, a viewer subscribed throughout."""
    port = free_port()
    client = FoxgloveClient(port)
    client.start()
    lock = DomainLock()
    env = localhost_by_default(dict(os.environ, ROS_DOMAIN_ID=str(lock.domain)))
    run = subprocess.run(CLI + ['run', 'paper_sim', '--realtime', '--foxglove', str(port),
                                '--set', f'timing.duration={seconds}',
                                '--no-plots', '-o', str(tmp_path)],
                         capture_output=True, text=True, env=env, timeout=300)
    lock.close()
    client.join(timeout=30)
    assert run.returncode == 0, run.stdout + run.stderr
    assert f'Foxglove: ws://127.0.0.1:{port}' in run.stdout
    assert client.received.get(ifc.JOINT_STATES), (sorted(client.received), client.advertised)
    return client.received


def sample_stamps(payloads) -> list:
    store = get_typestore(Stores.ROS2_JAZZY)
    return [stamp_ns(store.deserialize_cdr(payload, 'sensor_msgs/msg/JointState').header)
            for _, payload in payloads]


def test_a_client_gets_the_joint_states_the_frames_and_the_robot_of_a_live_run(tmp_path):
    seconds = 4.0
    got = live_run(tmp_path, seconds)
    samples = round(seconds / load_scenario('paper_sim').sample_period) + 1
    # real time at 500 Hz goes out whole (max_rate_hz 500); best effort on a shared
    # machine: most samples, in order, at the run's pace (not a backlog)
    states = sample_stamps(got[ifc.JOINT_STATES])
    assert len(states) >= 0.5 * samples and states == sorted(states), len(states)
    span_s = (got[ifc.JOINT_STATES][-1][0] - got[ifc.JOINT_STATES][0][0]) / 1e9
    assert len(states) / span_s > 0.5 * 500, span_s
    store = get_typestore(Stores.ROS2_JAZZY)   # the bytes the log holds: ROS's own TFMessage
    frames = [store.deserialize_cdr(payload, 'tf2_msgs/msg/TFMessage') for _, payload in
              got['/tf'] + got['/tf_static']]
    children = {t.child_frame_id for f in frames for t in f.transforms}
    assert {'measured/link1', 'measured/link3', 'true/link1', 'measured/tip'} <= children
    # the chain's frames of each sample sent
    drawn = [stamp_ns(f.transforms[0].header) for f in frames
             if f.transforms[0].child_frame_id == 'measured/link1']
    assert len(drawn) >= 0.5 * samples and drawn == sorted(drawn)
    assert set(drawn) <= set(states)
    # one message a sample with both chains (as robot_state_publisher sends a sample's frames)
    both = [f for f in frames if {'measured/link1', 'true/link1'}
            <= {t.child_frame_id for t in f.transforms}]
    assert len(both) >= 0.5 * samples and len(got['/tf']) <= len(states) + 1
    assert load_scenario('paper_sim').urdf().encode() in got['/robot_description'][0][1]
    signals = [json.loads(payload) for _, payload in got['/fwfr/view/signals']]
    assert len(signals) >= 0.5 * samples
    assert {'theta1_minus_theta10_deg', 'knee_torque', 'knee_limit'} <= set(signals[-1])


def test_a_lockstep_run_goes_out_thinned_in_fewer_batches(tmp_path):
    port = free_port()
    client = FoxgloveClient(port, topics=[ifc.JOINT_STATES, '/tf'])
    client.start()
    lock = DomainLock()
    env = localhost_by_default(dict(os.environ, ROS_DOMAIN_ID=str(lock.domain)))
    run = subprocess.run(CLI + ['run', 'paper_sim', '--foxglove', str(port), '--set',
                                'timing.duration=20', '--no-plots', '-o', str(tmp_path)],
                         capture_output=True, text=True, env=env, timeout=600)
    lock.close()
    client.join(timeout=30)
    assert run.returncode == 0, run.stdout + run.stderr
    sent = np.array([log_time for log_time, _ in client.received[ifc.JOINT_STATES]])
    span_s = (sent[-1] - sent[0]) / 1e9
    batches = 1 + int(np.sum(np.diff(sent) > 5_000_000))   # a batch's messages go together
    # lockstep (faster than real time after its first 0.5 s) goes out at 100 samples a
    # second in 20 batches, not at 500 in 50: each batch wakes the view and its viewers
    assert 30 < len(sent) / span_s < 200 and batches / span_s < 35, \
        (len(sent), batches, span_s)
    # one a sample, both chains in it (a batch or two differ: the viewer's two
    # subscriptions reach the view one after the other)
    assert abs(len(client.received['/tf']) - len(sent)) <= 0.05 * len(sent)


def test_a_faster_run_is_thinned_evenly_to_the_views_rate():
    assert thin(list(range(8)), 10) == list(range(8))        # fewer than kept: all of them
    kept = thin(list(range(50)), 10)                         # lockstep, five times real time
    assert len(kept) == 10 and kept[-1] == 49 and kept == sorted(set(kept))
    assert {b - a for a, b in zip(kept, kept[1:])} == {5}   # evenly


def spend_each(budget, times, arriving):
    """Send what is due of what arrives at each batch's time; return the samples sent."""
    total = 0
    for now, count in zip(times, arriving):
        sent = min(budget.due(now), count)
        budget.spend(sent)
        total += sent
    return total


def test_a_late_batch_timer_still_sends_the_rate_a_second():
    budget = RateBudget(500.0, now_s=0.0)
    # a 50 Hz timer that ran every 31 ms on a busy core: 10 a batch gave 320 a second;
    # lockstep: more arrives than is due
    sent = spend_each(budget, [0.031 * k for k in range(1, 33)], [100] * 32)   # 0.992 s
    assert 494 <= sent <= 496, sent
    assert budget.due(0.992 + 1e-4) == 1   # a batch right after the last: at least one


def test_a_real_time_run_that_comes_a_chunk_at_a_time_goes_out_whole():
    budget = RateBudget(500.0, now_s=0.0)
    # batches every 20 ms; the log's chunks land every 0.14 s with 70 samples (500 Hz)
    times = [0.02 * k for k in range(1, 71)]
    arriving = [70 if k % 7 == 0 else 0 for k in range(1, 71)]
    assert spend_each(budget, times, arriving) == sum(arriving) == 700
    # and what was not used is not kept for ever: a second later, at most BURST_S of it
    assert budget.due(2.4) == int(500 * BURST_S)


def test_a_run_ahead_of_the_clock_is_taken_for_lockstep_and_real_time_is_not():
    realtime, lockstep = RunPace(), RunPace()
    for k in range(60):   # batches 20 ms apart (+-8 ms late) over 1.2 s
        now = 0.02 * k + (0.008 if k % 3 == 0 else 0.0)
        assert not realtime.faster(int(0.02 * k * 1e9), now)
        lockstep.faster(int(4 * 0.02 * k * 1e9), now)   # four times real time
    assert lockstep.ahead
    assert lockstep.faster(0, 1.3) and not lockstep.faster(10**7, 1.9)   # a new run, slow
    slow = RunPace()   # lockstep on a busy machine, 1.3 times real time: two windows
    assert not slow.faster(0, 0.0) and not slow.faster(int(1.3 * 0.6e9), 0.6)
    assert slow.faster(int(1.3 * 1.2e9), 1.2)
    starved = RunPace()   # real time, one batch found only a sample 0.3 s old
    stamps = [0.0, 0.5 - 0.3, 1.0, 1.5, 2.0]
    assert not any([starved.faster(int(t * 1e9), 0.5 * k) for k, t in enumerate(stamps)])


def test_from_the_log_a_samples_measured_and_true_state_go_out_together(tmp_path):
    """The recorder writes a few hundred of one topic, then of the other (lockstep)."""
    path = tmp_path / 'live.mcap'
    scenario = load_scenario('paper_sim')
    names = ifc.joint_names(scenario.model.n)
    source = LogSource(str(path))
    source.follow({ifc.JOINT_STATES, ifc.TRUE_STATE})
    assert source.take() == {ifc.JOINT_STATES: [], ifc.TRUE_STATE: []}   # no log yet
    handed: dict = {ifc.JOINT_STATES: [], ifc.TRUE_STATE: []}
    with open_run_log(path, scenario, 'adrc', 'test', chunk_size=4096,
                      flush_chunks=True) as log:
        for block in range(6):   # the true states 150 samples behind
            for topic, first in ((ifc.JOINT_STATES, 300 * block),
                                 (ifc.TRUE_STATE, 300 * block - 150)):
                for k in range(max(first, 0), first + 300):
                    log.write(topic, 2_000_000 * k, cdr.encode_joint_state(
                        2_000_000 * k, names, [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]))
            batch = source.take()
            stamps = {topic: [leading_stamp(d) for d in samples]
                      for topic, samples in batch.items()}
            assert stamps[ifc.JOINT_STATES] == stamps[ifc.TRUE_STATE]   # paired
            for topic in handed:
                handed[topic] += stamps[topic]
    # up to the true states' newest (1649, but for the chunk being filled), at most
    # READER_DEPTH a batch (of 300 a block: the newest, as a reader keeps them)
    assert 1600 * 2_000_000 <= handed[ifc.JOINT_STATES][-1] <= 1649 * 2_000_000
    assert len(handed[ifc.JOINT_STATES]) <= 6 * READER_DEPTH
    rest = source.take()   # the log closed (its footer): what was held goes out
    assert leading_stamp(rest[ifc.JOINT_STATES][-1]) == 2_000_000 * 1799
    assert len(rest[ifc.JOINT_STATES]) <= READER_DEPTH
    source.close()


def with_port_in_use(command) -> tuple:
    """Run command(port) (its argv) in a domain of its own, a listener on that port."""
    with socket.socket() as taken:
        taken.bind(('127.0.0.1', 0))
        taken.listen()
        port = taken.getsockname()[1]
        lock = DomainLock()
        env = localhost_by_default(dict(os.environ, ROS_DOMAIN_ID=str(lock.domain)))
        done = subprocess.run(command(port), capture_output=True, text=True, env=env,
                              timeout=300)
        lock.close()
    return port, done


def test_a_port_in_use_is_one_line_that_names_it():
    port, done = with_port_in_use(lambda port: [
        sys.executable, '-m', 'fwfr_takeoff.nodes.foxglove_live', '--ros-args',
        '-p', 'scenario.name:=paper_sim', '-p', f'port:={port}'])
    errors = [line for line in done.stderr.splitlines() if line.startswith('[ERROR]')]
    assert done.returncode == 2 and len(errors) == 1, done.stderr
    assert f'cannot serve on 127.0.0.1:{port}' in errors[0] and 'in use' in errors[0]


def test_a_run_whose_view_cannot_serve_says_so_and_goes_on(tmp_path):
    _, run = with_port_in_use(lambda port: CLI + [
        'run', 'paper_sim', '--foxglove', str(port), '--set', 'timing.duration=1',
        '--no-plots', '-o', str(tmp_path)])
    assert run.returncode == 0, run.stdout + run.stderr
    assert 'Foxglove: the live view is not serving' in run.stdout
    assert 'completed upright' in run.stdout and 'fault:' not in run.stdout
    assert 'live view: node foxglove_live exited (code 2)' in run.stdout


def test_bench_times_the_view_against_the_graph_without_it():
    lock = DomainLock()
    env = localhost_by_default(dict(os.environ, ROS_DOMAIN_ID=str(lock.domain)))
    out = subprocess.run(CLI + ['bench', '--viewer', '1', '--json'], capture_output=True,
                         text=True, env=env, timeout=600)
    lock.close()
    assert out.returncode == 0, out.stdout + out.stderr
    result = json.loads(out.stdout)
    assert {len(v) for v in result['viewer_loops_s'].values()} == {1}
    for ratio in ('view_over_without', 'viewer_over_without', 'robot_over_without',
                  'robot_wall_over_without'):   # a ratio, not a bound
        assert 0.2 < result[ratio] < 5.0, result
    low, median, high = sorted(result['robot_paired_over_without'])
    assert result['robot_paired_over_without'][0] == median and 0.2 < median < 5.0


def test_the_ratio_of_each_round_cancels_a_busy_minute_the_ratio_of_medians_does_not():
    base = [3.5, 7.0, 3.6, 10.0, 3.4]   # the host busy in rounds 2 and 4
    other = [3.6, 7.3, 3.8, 10.2, 12.0]   # +3..6 %, and one round where it went busy
    median, low, high = paired_ratio(base, other)
    assert median == pytest.approx(7.3 / 7.0) and 3.6 / 3.5 <= low <= median <= high
    assert sorted(other)[2] / sorted(base)[2] > 1.9   # what the ratio of medians says
    assert paired_ratio(base, base) == (1.0, 1.0, 1.0)


def test_windows_with_a_viewer_are_timed_against_their_neighbours():
    # a plant whose sample takes 1 ms, 1.1 ms while watched (odd windows of 1 s) and 5 ms
    # over the first 0.2 s after the viewer subscribes; the host slows it 1 % a window
    toggles = [(k * 10**9, k % 2 == 1) for k in range(12)]
    published, t = [], 0.0
    while t < 11e9:
        window = int(t // 1e9)
        ms = 1.0 if window % 2 == 0 else (5.0 if t - window * 1e9 < 0.2e9 else 1.1)
        t += ms * 1e6 * (1 + 0.01 * window)
        published.append(int(t))
    published = np.array(published)
    without, with_viewer = window_times(published, toggles, 0)
    # windows 3, 5, 7, 9: a neighbour on either side within the loop (window 0 starts
    # before the first sample)
    assert len(without) == 4
    whole = paired_ratio(without, with_viewer)[0]
    steady = paired_ratio(*window_times(published, toggles, int(0.5e9)))[0]
    assert whole > 1.2 and steady == pytest.approx(1.1, rel=0.01)
