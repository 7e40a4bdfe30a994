"""Replay timing over DDS and the offline re-run of a controller on a log."""
import os
import subprocess
import time

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState

from fwfr_takeoff.core import contract as ifc
from fwfr_takeoff.core.logs import cdr
from fwfr_takeoff.core.logs.mcap_log import read_log
from fwfr_takeoff.core.logs.runlog import write_simulation
from fwfr_takeoff.core.sim.scenario import load_scenario
from fwfr_takeoff.core.sim.simulator import simulate
from fwfr_takeoff.nodes.replay import recorded_qos
from fwfr_takeoff.ros_env import localhost_by_default
from graph_helpers import CLI, close_graph, graph_in_own_domain

pytestmark = pytest.mark.graph


@pytest.fixture(scope='module')
def sim_log(tmp_path_factory):
    path = tmp_path_factory.mktemp('replay') / 'sim.mcap'
    write_simulation(path, simulate(load_scenario('paper_sim', {'timing.duration': 2.0})))
    return path


PERIOD = 0.01   # s: the timing log's samples, so that rate 10 (1 ms) stays measurable


@pytest.fixture(scope='module')
def timing_log(tmp_path_factory):
    path = tmp_path_factory.mktemp('replay') / 'timing.mcap'
    scenario = load_scenario('paper_experiment', {'timing.duration': 2.0,
                                                  'timing.sample_period': PERIOD})
    write_simulation(path, simulate(scenario, 'lqr'))
    return path


def _replay_arrivals(timing_log, tmp_path, rate, offset, expected):
    """Replay /joint_states of timing_log; the (arrival time, stamp) of each message."""
    tmp_path.mkdir()
    graph = graph_in_own_domain(tmp_path, {}, {'replay': {
        'log': str(timing_log), 'rate': rate, 'start_offset': offset,
        'topics': [ifc.JOINT_STATES], 'wait_for_subscribers': 1}})
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=graph.domain.domain)
    node = rclpy.create_node('listener', context=context)
    arrivals = []
    node.create_subscription(JointState, ifc.JOINT_STATES,
                             lambda m: arrivals.append((time.monotonic(), m.header.stamp.sec
                                                        * 1_000_000_000
                                                        + m.header.stamp.nanosec)),
                             recorded_qos(ifc.qos_yaml(ifc.JOINT_STATES)))
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        graph.start('replay')
        deadline = time.monotonic() + 60
        while len(arrivals) < expected and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
        close_graph(graph)
    return arrivals


@pytest.mark.parametrize('rate, offset', [(1.0, 1.0), (10.0, 0.0)])
def test_replay_timing(timing_log, tmp_path, rate, offset, repeated):
    """
    The replay paces the log by its recorded times: never faster, and not held up.

    Scheduled on absolute deadlines, a message may go out late (the machine's timing) but
    never before its time, so the span of the arrivals is at least the recorded span over
    the rate, whatever the load; a replay that ignored the times would send the 200
    messages in milliseconds. Its precision on a busy machine is not a property of the
    replay: the upper bound only says that it did not stall.
    """
    expected = round((2.0 - offset) / PERIOD) + 1
    first = expected // 5
    span = (expected - 1 - first) * PERIOD / rate
    for attempt in ('first', 'again'):
        arrivals = _replay_arrivals(timing_log, tmp_path / attempt, rate, offset, expected)
        assert len(arrivals) == expected
        stamps = [s for _, s in arrivals]
        assert stamps == sorted(stamps) and len(set(stamps)) == expected   # in order, once
        # after the first fifth: the first samples can arrive in a burst once discovery
        # completes the match, which says nothing about the replay's timing
        times = np.array([t for t, _ in arrivals])
        measured = times[-1] - times[first]
        gaps = np.diff(times[first:])
        # a stall of the whole machine (a gap of 50 periods) on the sample the span is
        # measured from shortens it: that run says nothing of the pacing, once
        if attempt == 'first' and gaps.max() > 50 * PERIOD / rate and measured < 0.9 * span:
            repeated(f'the machine stalled ({gaps.max() * 1e3:.1f} ms between two samples)')
            continue
        break
    assert 0.9 * span <= measured <= 3.0 * span + 1.0, (measured, span)


def test_rerun_equals_recorded_and_shows_changes(sim_log, tmp_path):
    out = subprocess.run(CLI + ['rerun', str(sim_log), '-o', str(tmp_path / 'same.mcap')],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert 'knee 0.000e+00, hip 0.000e+00' in out.stdout
    log = read_log(tmp_path / 'same.mcap')
    recorded = [cdr.decode_joint_state(d)[5] for _, d in log.messages[ifc.JOINT_COMMANDS]]
    recomputed = [cdr.decode_joint_state(d)[5] for _, d in log.messages[ifc.RERUN_COMMANDS]]
    assert recorded == recomputed and len(recorded) == 1001
    changed = subprocess.run(CLI + ['rerun', str(sim_log), '--set', 'controller.omega=15',
                                    '-o', str(tmp_path / 'changed.mcap')],
                             capture_output=True, text=True, timeout=120)
    assert changed.returncode == 0 and 'controller.omega=15.0' in changed.stdout
    assert 'knee 0.000e+00' not in changed.stdout


def test_replay_and_rerun_bad_inputs(tmp_path, sim_log):
    for command in (['replay'], ['rerun']):
        out = subprocess.run(CLI + command + [str(tmp_path / 'missing.mcap')],
                             capture_output=True, text=True, timeout=60)
        assert out.returncode == 2 and 'no such file' in out.stderr
    # an offline log has no record of which answer acted: every one acted on its own sample
    out = subprocess.run(CLI + ['rerun', str(sim_log), '--as-acted', '-o',
                                str(tmp_path / 'again.mcap')],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and 'only a real-time run has it' in out.stderr, out.stderr


def test_replay_of_a_whole_log_plays_what_this_ros_install_has_classes_for(sim_log):
    """/tf needs tf2_msgs, which common_interfaces alone lacks: then it is named and skipped."""
    import importlib.util
    env = localhost_by_default(dict(os.environ))
    out = subprocess.run(CLI + ['replay', str(sim_log), '--rate', '20'], capture_output=True,
                         text=True, timeout=120, env=env)
    assert out.returncode == 0, out.stdout + out.stderr
    said = out.stdout + out.stderr
    skipped = 'not replayed (no message class in this ROS install):' in said and \
        '/tf (tf2_msgs/msg/TFMessage)' in said
    assert skipped == (importlib.util.find_spec('tf2_msgs') is None), said
    assert 'on 11 topics' in said or 'on 13 topics' in said, said   # /robot_description too
