"""Stops that always work: every node leaves on the first SIGINT or SIGTERM, in any phase."""
import os
import random
import signal
import subprocess
import time

import pytest

from fwfr_takeoff.core import contract as ifc
from fwfr_takeoff.core.logs.mcap_log import read_log
from fwfr_takeoff.ros_env import localhost_by_default
from graph_helpers import CLI, close_graph, graph_in_own_domain, process_running

pytestmark = pytest.mark.graph
NODES = ('recorder', 'gpi_observer', 'controller', 'trajectory', 'plant')
# CI runs 4 cycles per mode (a DDS-shutdown hang, docs, Not done yet, makes more flaky);
# FWFR_STOP_CYCLES=50 is the full study (docs, Faults)
CYCLES = int(os.environ.get('FWFR_STOP_CYCLES', '4'))
# the goal is 2 s, and a node is not in a hurry: `run` and the launch file send SIGTERM
# after 5 s and SIGKILL 5 s later (launch.Graph.stop). What must hold on any machine is
# that the first signal is enough: a node that exits by itself, however slowly, did so
# (on a busy 2-core machine, with QEMU and another test suite beside it, a graph signalled
# during start-up took more than 5 s); the test fails only for one still running LIMIT_S
# after the signal (stuck, not slow) or killed, and prints the cycles that missed the goal
GOAL_S, LIMIT_S = 2.0, 30.0


@pytest.mark.parametrize('realtime', [False, True], ids=['lockstep', 'realtime'])
def test_every_node_stops_on_the_first_signal(tmp_path, realtime):
    rng = random.Random(3)
    slow = []
    for cycle in range(CYCLES):
        sig = (signal.SIGINT, signal.SIGTERM)[cycle % 2]
        folder = tmp_path / f'c{cycle}'
        folder.mkdir()
        graph = graph_in_own_domain(folder, {'scenario.name': 'paper_sim',
                                             'timing.duration': 30.0}, {
            'plant': {'realtime': realtime, 'wait_for_subscribers': 3,
                      'wait_for_recorder': True},
            'recorder': {'output': str(folder / 'r.mcap')}})
        try:
            for name in NODES:
                graph.start(name)
            # anywhere from start-up (rclpy import, discovery) to the middle of the run
            time.sleep(rng.uniform(0.2, 6.0))
            for proc in graph.processes.values():
                os.kill(proc.process.pid, sig)
            signalled = time.monotonic()
            late = None
            while time.monotonic() < signalled + LIMIT_S and any(
                    p.process.poll() is None for p in graph.processes.values()):
                if late is None and time.monotonic() > signalled + GOAL_S:
                    late = [n for n, p in graph.processes.items() if p.process.poll() is None]
                time.sleep(0.02)
            alive = [n for n, p in graph.processes.items() if p.process.poll() is None]
            if late:
                print(f'cycle {cycle} ({sig.name}): still running after {GOAL_S} s: {late}')
            if alive:
                slow.append((cycle, sig.name, alive))
        finally:
            codes = close_graph(graph)
        assert all(code != -signal.SIGKILL for code in codes.values()), (cycle, codes)
        if (folder / 'r.mcap').is_file() and (folder / 'r.mcap').stat().st_size:
            assert not read_log(folder / 'r.mcap').truncated, cycle   # closed, not cut
    assert not slow, f'nodes still running {LIMIT_S} s after the signal: {slow}'


def test_the_nodes_of_a_run_killed_outright_stop_and_close_the_log(tmp_path):
    """
    SIGKILL to `fwfr-takeoff run`: its nodes get SIGTERM from the kernel (PR_SET_PDEATHSIG).

    Left running, they went on in a DDS domain whose lock had gone with the run, and met
    a later graph there; the recorder closes its log as on Ctrl-C.
    """
    run = subprocess.Popen(CLI + ['run', 'paper_sim', '--realtime', '--set',
                                  'timing.duration=60', '--no-plots', '-o', str(tmp_path)],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                           env=localhost_by_default(dict(os.environ)))
    pid_files = [tmp_path / 'nodes' / f'{name}.pid' for name in NODES]
    log = tmp_path / 'paper_sim.mcap'
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (
            all(p.is_file() for p in pid_files) and log.is_file() and log.stat().st_size):
        time.sleep(0.1)
    pids = {p.stem: int(p.read_text()) for p in pid_files if p.is_file()}
    time.sleep(1.0)
    run.kill()
    run.wait()
    killed = time.monotonic()
    while time.monotonic() < killed + LIMIT_S and any(map(process_running, pids.values())):
        time.sleep(0.1)
    alive = [name for name, pid in pids.items() if process_running(pid)]
    for name in alive:
        os.kill(pids[name], signal.SIGKILL)
    assert len(pids) == len(NODES), sorted(pids)
    assert not alive, f'nodes still running {LIMIT_S} s after their run was killed: {alive}'
    recorded = read_log(log)
    assert not recorded.truncated and recorded.messages[ifc.JOINT_STATES]
