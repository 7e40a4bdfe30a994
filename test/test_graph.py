"""The real graph: nodes as separate processes over DDS (loopback, a domain per test)."""
import os
import re
import signal
import subprocess
import time

import numpy as np
import pytest
import rclpy
from sensor_msgs.msg import JointState

from fwfr_takeoff.core import contract as ifc
from fwfr_takeoff.core.logs.mcap_log import read_log
from fwfr_takeoff.core.logs.runlog import series_from_log
from fwfr_takeoff.core.sim.scenario import load_scenario
from fwfr_takeoff.core.sim.simulator import simulate
from fwfr_takeoff.core.dynamics.verification import JacobianChain, one_step_errors
from fwfr_takeoff.nodes.common import qos
from graph_helpers import CLI, close_graph, graph_in_own_domain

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


def test_realtime_run_stays_upright(tmp_path):
    """
    Real time on the hanging point with LQR, at 200 Hz.

    At 500 Hz the node-to-node latency of rclpy on this 2-core machine (1-2 ms, tails of
    tens of ms) makes many commands late, and even the LQR loop then falls now and then
    (README, "Performance"; the benchmark measures 500 Hz). At 200 Hz the latency fits
    in the period, so this tests the real-time mechanism itself: steady-clock ticks,
    held commands, diagnostics.
    """
    result = run_cli('run', 'paper_experiment', '--realtime', '--mode', 'lqr',
                     '--set', 'timing.duration=3.0', '--set', 'timing.sample_period=0.005',
                     '--no-plots', '-o', str(tmp_path))
    assert result.returncode == 0, result.stdout + result.stderr
    assert re.search(r'stayed upright\s+yes', result.stdout), result.stdout
    log = read_log(tmp_path / 'paper_experiment.mcap')
    final = log.messages['/diagnostics'][-1][1]
    from fwfr_takeoff.core.logs import cdr
    status = cdr.decode_diagnostic_array(final)[2][0]
    values = dict(status[4])
    assert status[2] == 'completed' and values['sample'] == '600'
    assert 0 <= int(values['late_commands']) < 600 and int(values['zeroed_samples']) == 0
    p50, p99 = float(values['latency_p50_ms']), float(values['latency_p99_ms'])
    assert 0 < p50 <= p99 <= float(values['latency_max_ms'])


def test_parallel_runs_do_not_cross_talk(tmp_path):
    """
    Two graphs at once, each in its own domain, overlapping in time.

    The second starts 2 s after the first: twelve processes discovering each other at
    the same instant on two cores can match the recorder so late that its log is not
    complete when the run reads it (README, "Not done yet").
    """
    procs = {}
    env = {k: v for k, v in os.environ.items() if k != 'ROS_DOMAIN_ID'}   # each claims one
    for mode in ('lqr', 'adrc'):
        procs[mode] = subprocess.Popen(
            CLI + ['run', 'paper_experiment', '--mode', mode, '--set', 'timing.duration=4.0',
                   '--no-plots', '-o', str(tmp_path / mode)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        time.sleep(2.0)
    domains = set()
    for mode, proc in procs.items():
        out, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, out + err
        domains.add(re.search(r'ROS_DOMAIN_ID=(\d+)', out).group(1))
    assert len(domains) == 2
    for mode in procs:
        log = read_log(tmp_path / mode / 'paper_experiment.mcap')
        assert log.metadata['mode'] == mode
        offline = simulate(load_scenario('paper_experiment', {'timing.duration': 4.0}), mode)
        graph = series_from_log(log, 3)
        assert np.abs(graph['q'] - offline.record.arrays()['q']).max() <= 1e-9
        per_sample = (ifc.JOINT_STATES, ifc.TRUE_STATE, ifc.OBSERVER,
                      ifc.JOINT_COMMANDS, ifc.REFERENCE)
        counts = {topic: len(log.messages[topic]) for topic in per_sample}
        assert counts == dict.fromkeys(per_sample, 2001), (mode, counts)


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
