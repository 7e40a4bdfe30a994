"""The real graph: nodes as separate processes over DDS (loopback, a domain per test)."""
import contextlib
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import rclpy
from sensor_msgs.msg import JointState

from fwfr_takeoff.core import contract as ifc
from fwfr_takeoff.core.logs import cdr
from fwfr_takeoff.core.logs.mcap_log import read_log
from fwfr_takeoff.core.logs.runlog import completeness, series_from_log
from fwfr_takeoff.core.sim.rerun import reenact
from fwfr_takeoff.core.sim.scenario import build_scenario, load_scenario
from fwfr_takeoff.core.sim.simulator import simulate
from fwfr_takeoff.core.dynamics.verification import JacobianChain, one_step_errors
from fwfr_takeoff.nodes.common import qos
from graph_helpers import CLI, close_graph, graph_in_own_domain, machine_stalled

pytestmark = pytest.mark.graph


def run_cli(*args, timeout=300):
    return subprocess.run(CLI + list(args), capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope='module')
def lockstep_run(tmp_path_factory):
    out = tmp_path_factory.mktemp('paper_sim')
    result = run_cli('run', 'paper_sim', '-o', str(out))
    return result, out


def test_lockstep_run_reproduces_offline_simulator(lockstep_run):
    result, out = lockstep_run
    assert result.returncode == 0, result.stdout + result.stderr
    assert re.search(r'stayed upright\s+yes', result.stdout), result.stdout
    log = read_log(out / 'paper_sim.mcap')
    assert not log.truncated and log.metadata['source'] == 'graph'
    graph = series_from_log(log, 3)
    offline = simulate(load_scenario('paper_sim')).record.arrays()
    assert len(graph['q']) == len(offline['q'])
    assert np.abs(graph['q'] - offline['q']).max() <= 1e-9
    assert np.abs(graph['commanded'] - offline['commanded']).max() <= 1e-9
    assert (out / 'paper_sim_fig3.png').stat().st_size > 20000


def test_graph_log_is_physically_consistent(lockstep_run):
    _, out = lockstep_run
    log = read_log(out / 'paper_sim.mcap')
    p = log.parameters
    chain = JacobianChain(p['model.masses'], p['model.lengths'], p['model.gravity'])
    dq, dv = one_step_errors(chain, series_from_log(log, 3), p['timing.sample_period'], every=25)
    assert dq.max() < 1e-6 and dv.max() < 1e-5


def test_realtime_run_at_500_hz_stays_upright_inverted(tmp_path, repeated):
    """
    Real time at the Nucleo's rate: the inverted balance of the prototype at 500 Hz, 10 s.

    This tests the real-time mechanism (steady deadlines, held commands, diagnostics) and
    that the loop holds the robot up. Which answer acted over each period is the machine's
    timing: the log says it (/fwfr/plant/acted), the test does not bound it (the late share
    and the latencies belong to `fwfr-takeoff bench`, against the machine's floor in the same
    call). Given it, the run is the offline simulation bit for bit, at any load.
    """
    def realtime_run(out):
        result = run_cli('run', 'paper_sim', '--profile', 'prototype', '--realtime',
                         '--set', 'timing.duration=10.0', '--no-plots', '-o', str(out))
        log = read_log(out / 'paper_sim.mcap')
        status = cdr.decode_diagnostic_array(log.messages['/diagnostics'][-1][1])[2][0]
        return result, status, dict(status[4]), log

    result, status, values, log = realtime_run(tmp_path / 'first')
    # a command missing for command_timeout (50 ms) zeroes the torques, and an inverted robot
    # may fall then: on this shared machine the graph can stall that long, once then
    if result.returncode != 0 and machine_stalled(tmp_path / 'first' / 'paper_sim.mcap', 50.0):
        repeated('the machine stalled (an answer >= 50 ms late) and the run failed')
        result, status, values, log = realtime_run(tmp_path / 'again')
    assert result.returncode == 0, result.stdout + result.stderr
    assert re.search(r'stayed upright\s+yes', result.stdout), result.stdout
    assert status[2] == 'completed' and values['sample'] == '5000'
    assert float(values['first_answer_ms']) > 0   # the clock started with it
    p50, p99 = float(values['latency_p50_ms']), float(values['latency_p99_ms'])
    assert 0 < p50 <= p99 <= float(values['latency_max_ms'])
    series = series_from_log(log, 3)
    assert series['acted_known'][:-1].all()   # every period's answer is in the log
    # the plant's counters are what the log says acted: late = an earlier answer held over,
    # zeroed = none (no answer yet, or command_timeout)
    periods = slice(0, -1)
    acted, own = series['acted_ns'][periods], series['stamps_ns'][periods]
    assert int(values['late_commands']) == int(np.sum(acted != own))
    assert int(values['zeroed_samples']) == int(np.sum(acted == ifc.NO_ANSWER))
    again = reenact(build_scenario(log.parameters), series)
    for name in ('q', 'dq', 'q_measured', 'dq_measured', 'effort_measured', 'commanded'):
        assert np.array_equal(again[name], series[name]), name


@contextlib.contextmanager
def cpu_hog(seconds: float):
    """Run a CPU-bound process beside the test (bounded in time), as on a busy machine."""
    hog = subprocess.Popen([sys.executable, '-c', 'import time\nend = time.time() + '
                            f'{seconds}\nwhile time.time() < end: pass'])
    try:
        yield
    finally:
        hog.kill()
        hog.wait()


def _run_at_once(tmp_path, runs: dict) -> dict:
    """Start every run of {name: args} at the same instant; {name: (stdout, stderr)}."""
    env = {k: v for k, v in os.environ.items() if k != 'ROS_DOMAIN_ID'}   # each claims one
    procs = {name: subprocess.Popen(CLI + ['run', *args, '--no-plots', '-o',
                                           str(tmp_path / name)],
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                    text=True, env=env)
             for name, args in runs.items()}
    results = {}
    for name, proc in procs.items():
        out, err = proc.communicate(timeout=600)
        assert proc.returncode == 0, out + err
        results[name] = (out, err)
    return results


def test_parallel_runs_do_not_cross_talk(tmp_path):
    """
    Two graphs started at the same instant beside a CPU hog, each in its own domain.

    Each log holds its own run whole, equal to the offline one: a first sample Fast DDS
    lost to the starved recorder is asked for and sent again (core/logs/recovery.py).
    """
    with cpu_hog(120):
        results = _run_at_once(tmp_path, {
            mode: ['paper_experiment', '--mode', mode, '--set', 'timing.duration=4.0']
            for mode in ('lqr', 'adrc')})
    domains = {re.search(r'ROS_DOMAIN_ID=(\d+)', out).group(1) for out, _ in results.values()}
    assert len(domains) == 2
    for mode, (out, _) in results.items():
        log = read_log(tmp_path / mode / 'paper_experiment.mcap')
        assert log.metadata['mode'] == mode
        offline = simulate(load_scenario('paper_experiment', {'timing.duration': 4.0}), mode)
        rows = completeness(log)
        assert all(held == n == 2001 for _, held, n in rows), (mode, rows, out)
        graph = series_from_log(log, 3)
        assert np.abs(graph['q'] - offline.record.arrays()['q']).max() <= 1e-9


def test_four_graphs_at_once_each_log_complete_or_its_gap_named(tmp_path):
    """
    Make the race of a late match with the recorder likely: four graphs at once, twice.

    Four graphs discover each other at the same instant on two cores with a CPU hog
    beside them. A log never has a silent gap: what `run` prints per topic is what the log
    holds against the run's samples (also in its metadata); and with the history kept for
    the recorder and the lockstep plant waiting for it, every log is complete.
    """
    for repeat in range(2):
        with cpu_hog(300):
            results = _run_at_once(tmp_path / str(repeat), {
                f'{mode}{k}': ['paper_sim', '--mode', mode, '--set', 'timing.duration=1.0']
                for k, mode in enumerate(('lqr', 'none', 'lqr', 'adrc'))})
        for name, (out, _) in results.items():
            log = read_log(tmp_path / str(repeat) / name / 'paper_sim.mcap')
            rows = completeness(log)
            assert log.metadata['run_samples'] == 501
            printed = re.search(r'samples held / published: (.*)', out).group(1)
            assert printed == ', '.join(f'{t} {held}/{n}' for t, held, n in rows)
            assert ('MISSING' in out) == any(held < n for _, held, n in rows)
            assert all(held == n == 501 for _, held, n in rows), (name, rows)


def test_run_refuses_unwritable_output_before_starting():
    result = run_cli('run', 'paper_sim', '-o', '/proc/forbidden/run')
    assert result.returncode == 2 and 'cannot be written' in result.stderr
    assert 'running paper_sim' not in result.stdout


def test_node_alone_says_what_it_waits_for(tmp_path):
    graph = graph_in_own_domain(tmp_path, {'scenario.name': 'paper_sim'})
    try:
        graph.start('plant')
        assert graph.wait_for_log('plant', f'no publisher on {ifc.JOINT_COMMANDS}')
        graph.start('controller')
        assert graph.wait_for_log('controller', f'waiting for {ifc.TRAJECTORY}')
    finally:
        close_graph(graph)


def test_bad_parameter_stops_node_with_its_name(tmp_path):
    graph = graph_in_own_domain(tmp_path, {'scenario.name': 'paper_sim', 'observer.omega': -5.0})
    try:
        assert graph.start('gpi_observer').process.wait(timeout=60) == 2
        assert 'observer.omega: must be > 0' in graph.log('gpi_observer')
    finally:
        close_graph(graph)


class Publisher:
    """A JointState source in the test process, in the recorder's domain."""

    def __init__(self, domain):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node('test_source', context=self.context)
        self.pub = self.node.create_publisher(JointState, ifc.JOINT_STATES,
                                              qos(ifc.JOINT_STATES))
        self.sent = 0

    def wait_for_subscriber(self, timeout=30):
        deadline = time.monotonic() + timeout
        while self.pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert self.pub.get_subscription_count() >= 1
        time.sleep(0.5)   # the writer sees the reader before the reader has matched it

    def send(self, count, rate=2500.0):
        """Publish count messages at `rate` Hz (5x the control loop's rate)."""
        start = time.monotonic()
        for _ in range(count):
            while time.monotonic() < start + self.sent / rate:
                time.sleep(0.0002)
            msg = JointState()
            msg.header.stamp.nanosec = self.sent
            msg.name = ['ankle', 'knee', 'hip']
            msg.position = [1.0, 2.0, 3.0]
            self.pub.publish(msg)
            self.sent += 1

    def close(self):
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM, signal.SIGKILL])
def test_recorder_survives_stop_signals(tmp_path, sig):
    path = tmp_path / 'rec.mcap'
    graph = graph_in_own_domain(tmp_path, {'scenario.name': 'paper_sim'},
                                {'recorder': {'output': str(path)}})
    source = Publisher(graph.domain.domain)
    try:
        graph.start('recorder')
        source.wait_for_subscriber()
        source.send(3000)                      # several 64 KiB chunks
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and path.stat().st_size < 200_000:
            time.sleep(0.1)
        time.sleep(1.0)
        os.killpg(graph.processes['recorder'].process.pid, sig)
        graph.processes['recorder'].process.wait(timeout=30)
    finally:
        source.close()
        close_graph(graph)
    log = read_log(path)
    received = len(log.messages['/joint_states'])
    if sig == signal.SIGKILL:
        assert log.truncated and received > 500   # everything up to the last complete chunk
    else:
        assert not log.truncated and received == 3000
    stamps = [int.from_bytes(data[8:12], 'little') for _, data in log.messages['/joint_states']]
    assert stamps == list(range(len(stamps)))   # in order, none lost before the cut


def test_floor_ring_answers_every_sample_in_lockstep():
    from fwfr_takeoff.tools import ring
    result = ring.measure(0, 300, priority=0)
    assert result['samples'] == 300 and result['rate_hz'] > 0
    assert 0 < result['latency_p50_ms'] <= result['latency_p99_ms'] <= result['latency_max_ms']


def test_trace_budget_joins_the_nodes_by_stamp(tmp_path):
    """Each hop is end minus start of the same sample; the whole loop is their sum."""
    rows = {'plant': [('publish', s, 1000 * s) for s in range(3)]
            + [('take', s, 1000 * s + 700) for s in range(3)],
            'controller': [('take_state', s, 1000 * s + 200) for s in range(3)]
            + [('publish', s, 1000 * s + 500) for s in range(3)]}
    for node, events in rows.items():
        (tmp_path / f'{node}.trace.csv').write_text(
            'node,event,stamp_ns,monotonic_ns\n'
            + ''.join(f'{node},{e},{s},{t}\n' for e, s, t in events))
    from fwfr_takeoff.tools.trace import hop_budget
    budget = {label: p50 for label, n, p50, _, _ in hop_budget(tmp_path)}
    assert budget == {'plant -> controller (DDS, state)': 2e-4, 'controller (compute)': 3e-4,
                      'controller -> plant (DDS)': 2e-4,
                      'whole loop: plant publish -> plant take': 7e-4}


def test_a_missed_answer_is_put_down_to_the_hop_that_grew_most(tmp_path):
    """Three samples on time, one whose DDS delivery to the controller took 3 ms more."""
    offsets = {('nucleo', 'tick'): 0, ('nucleo', 'cycle'): 10, ('nucleo', 'state_out'): 900,
               ('plant', 'arrive'): 950, ('plant', 'publish'): 1050,
               ('controller', 'take_state'): 1200, ('controller', 'publish'): 1300,
               ('plant', 'take'): 1400, ('plant', 'write'): 1500,
               ('nucleo', 'command_in'): 1550, ('nucleo', 'deadline'): 3400}
    late_from = ('controller', 'take_state')
    rows: dict = {}
    for sample in range(4):
        for (node, event), at_us in offsets.items():
            shift = 3000 if sample == 2 and at_us >= offsets[late_from] and \
                event != 'deadline' else 0
            rows.setdefault(node, []).append(
                (event, sample * 2_000_000, sample * 2_000_000 + 1000 * (at_us + shift)))
    for node, events in rows.items():
        (tmp_path / f'{node}.trace.csv').write_text(
            'node,event,stamp_ns,monotonic_ns\n'
            + ''.join(f'{node},{e},{s},{t}\n' for e, s, t in events))
    from fwfr_takeoff.tools.trace import missed_cycles
    assert missed_cycles(tmp_path) == {'answers': 4, 'missed': 1,
                                       'by_hop': {'plant -> controller (DDS, state)': 1}}


def test_the_graph_log_holds_the_robot_and_its_frames(lockstep_run):
    """/robot_description (the run's URDF) and /tf of both trees, read with rosbags."""
    from pathlib import Path
    from rosbags.highlevel import AnyReader
    from fwfr_takeoff.core.logs.robot_frames import TREES
    _, out = lockstep_run
    scenario = load_scenario('paper_sim')
    samples = scenario.steps + 1
    with AnyReader([Path(out / 'paper_sim.mcap')]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts['/robot_description'] == 1 and counts['/tf_static'] == 1
        assert counts['/tf'] == len(TREES) * samples
        by_topic = {}
        for connection, _, raw in reader.messages(connections=[
                c for c in reader.connections if c.topic in ('/robot_description', '/tf')]):
            by_topic.setdefault(connection.topic, []).append(
                reader.deserialize(raw, connection.msgtype))
    assert by_topic['/robot_description'][0].data == scenario.urdf()
    true_states = {}
    for _, data in read_log(out / 'paper_sim.mcap').messages[ifc.TRUE_STATE]:
        stamp, _, _, position, _, _ = cdr.decode_joint_state(data)
        true_states[stamp] = position
    for message in by_topic['/tf']:
        first = message.transforms[0]
        if first.child_frame_id != 'true/link1':
            continue
        stamp = first.header.stamp.sec * 10**9 + first.header.stamp.nanosec
        # the first link's turn about -y is θ1 of the true state at that stamp
        angle = -2 * np.arctan2(first.transform.rotation.y, first.transform.rotation.w)
        assert abs(np.angle(np.exp(1j * (angle - true_states[stamp][0])))) < 1e-12
