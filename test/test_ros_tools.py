"""
The package as a ROS user meets it: the real `ros2` command line and `ros2 launch`.

These tests need `../shared/ros-tools` (the ros2 CLI and launch for a PyPI-wheel venv) and
skip with that reason where it is absent; where it is present they install it into this
venv (idempotent) and fail on any error. The project itself never needs it.
"""
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fwfr_takeoff.core import contract as ifc
from fwfr_takeoff.core.logs.mcap_log import read_log
from fwfr_takeoff.tools.launch import DomainLock
from fwfr_takeoff.tools.viewer_client import FoxgloveClient
from graph_helpers import REPO, free_port

ROS_TOOLS = REPO.parent / 'shared' / 'ros-tools'
pytestmark = [pytest.mark.ros_tools, pytest.mark.skipif(
    not (ROS_TOOLS / 'install.sh').is_file(),
    reason=f'{ROS_TOOLS} is absent: the real ros2 command line is not available here')]
VENV = Path(sys.prefix)
NODES = ['plant', 'gpi_observer', 'controller', 'trajectory', 'recorder', 'foxglove_live']


@pytest.fixture(scope='module')
def ros_env(tmp_path_factory):
    """Environment of a shell that sourced ros-tools and the colcon workspace's setup."""
    out = subprocess.run(['bash', str(ROS_TOOLS / 'install.sh'), str(VENV)],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout + out.stderr
    ws = tmp_path_factory.mktemp('ws')
    shutil.copytree(REPO, ws / 'src' / 'fwfr_takeoff', ignore=shutil.ignore_patterns(
        '.git', '.venv', 'runs', 'build', 'install', 'log', '__pycache__', '*.egg-info'))
    lock = DomainLock(env={})
    script = (f'source {ROS_TOOLS / "env.sh"} {VENV} && cd {ws} && '
              'colcon build --base-paths src >colcon.log 2>&1 && set +u && '
              'source install/setup.bash && env -0')
    env = dict(os.environ, ROS_DOMAIN_ID=str(lock.domain))
    out = subprocess.run(['bash', '-c', script], capture_output=True, env=env, timeout=900)
    assert out.returncode == 0, (ws / 'colcon.log').read_text(errors='replace')
    shell = dict(item.split('=', 1) for item in out.stdout.decode().split('\0') if '=' in item)
    shell['ROS_DOMAIN_ID'] = str(lock.domain)
    yield shell, ws
    lock.close()


def ros2(env, *args, timeout=60):
    return subprocess.run(['ros2', *args], env=env, capture_output=True, text=True,
                          timeout=timeout)


def test_launch_runs_the_graph_to_a_complete_log_and_clock_is_current(ros_env, tmp_path):
    env, _ = ros_env
    log_path = tmp_path / 'exp.mcap'
    # real time: the run lasts its 4 s, so that echo, started once the log holds /clock,
    # meets the graph still running (lockstep ran 4 s of samples in about 2 s: the run
    # could end before echo's discovery did)
    launch = subprocess.Popen(
        ['ros2', 'launch', 'fwfr_takeoff', 'graph.launch.py', 'scenario:=paper_experiment',
         'realtime:=true', f'output:={log_path}'], env=env, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (
                log_path.is_file() and read_log(log_path).messages.get(ifc.CLOCK)):
            time.sleep(0.2)
        # with the type given, echo waits for a sample instead of failing when its own
        # discovery has not yet seen the publisher (as it did once in CI)
        echo = ros2(env, 'topic', 'echo', '--once', ifc.CLOCK, ifc.TYPES[ifc.CLOCK],
                    timeout=30)
        output, _ = launch.communicate(timeout=180)
    finally:
        if launch.poll() is None:
            os.killpg(launch.pid, signal.SIGINT)
            launch.wait(timeout=30)
    assert launch.returncode == 0, output
    assert echo.returncode == 0, echo.stdout + echo.stderr
    sec = int(echo.stdout.split('sec:')[1].split()[0])
    nanosec = int(echo.stdout.split('nanosec:')[1].split()[0])
    assert sec + nanosec > 0, 'ros2 topic echo --once /clock printed a stale sample at 0'
    log = read_log(log_path)
    assert not log.truncated and log.metadata['scenario'] == 'paper_experiment'
    assert len(log.messages[ifc.JOINT_STATES]) == 2001   # 4 s at 2 ms, from sample 0


def test_launch_serves_the_live_view_to_a_viewer(ros_env, tmp_path):
    # its own launch: beside the one above it slowed `ros2 topic echo` past the run's end
    env, _ = ros_env
    port = free_port()
    viewer = FoxgloveClient(port, topics=[ifc.JOINT_STATES])
    viewer.start()
    launch = subprocess.Popen(
        ['ros2', 'launch', 'fwfr_takeoff', 'graph.launch.py', 'scenario:=paper_experiment',
         'realtime:=true', f'output:={tmp_path / "exp.mcap"}', f'foxglove:={port}'], env=env,
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        output, _ = launch.communicate(timeout=180)
    finally:
        if launch.poll() is None:
            os.killpg(launch.pid, signal.SIGINT)
            launch.wait(timeout=30)
    viewer.join(timeout=30)
    assert launch.returncode == 0, output
    # real time goes out whole from when the view is up (it starts beside the graph, and
    # on a loaded machine 2 s into the 4 s run now and then: 919 samples in a CI run)
    sent = [log_time for log_time, _ in viewer.received.get(ifc.JOINT_STATES, [])]
    assert len(sent) > 200, sorted(viewer.received)
    span_s = (sent[-1] - sent[0]) / 1e9
    assert len(sent) / span_s > 0.5 * 500, (len(sent), span_s)
    assert set(viewer.received) == {ifc.JOINT_STATES}   # what it subscribed to, only


@pytest.mark.parametrize('node', NODES)
def test_ros2_run_each_node_and_dump_its_parameters(ros_env, tmp_path, node):
    env, _ = ros_env
    args = ['ros2', 'run', 'fwfr_takeoff', node, '--ros-args', '-p',
            'scenario.name:=paper_experiment']
    if node == 'recorder':
        args += ['-p', f'output:={tmp_path / "r.mcap"}']
    if node == 'foxglove_live':
        args += ['-p', 'port:=0']   # any free one
    if node != 'plant':
        args += ['-p', 'use_sim_time:=true']
    proc = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)
    try:
        dump = None
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            dump = ros2(env, 'param', 'dump', f'/{node}', timeout=30)
            if dump.returncode == 0 and 'scenario' in dump.stdout:
                break
            time.sleep(0.5)
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        output, _ = proc.communicate(timeout=30)
    assert dump is not None and dump.returncode == 0, (dump and dump.stderr) + output
    assert 'name: paper_experiment' in dump.stdout and 'model:' in dump.stdout, dump.stdout
    assert proc.returncode in (0, -signal.SIGINT, 130), output
