"""The package builds with colcon like any ament_python package, and its nodes start."""
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from graph_helpers import REPO

pytestmark = pytest.mark.graph

NODES = ['plant', 'gpi_observer', 'controller', 'trajectory', 'recorder', 'replay',
         'foxglove_live']


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory):
    ws = tmp_path_factory.mktemp('ws')
    src = ws / 'src' / 'fwfr_takeoff'
    shutil.copytree(REPO, src, ignore=shutil.ignore_patterns(
        '.git', '.venv', 'runs', 'build', 'install', 'log', '__pycache__', '*.egg-info'))
    env = dict(os.environ)
    env['PATH'] = str(Path(sys.executable).parent) + os.pathsep + env['PATH']
    colcon = shutil.which('colcon', path=env['PATH'])
    assert colcon, 'colcon must be installed (the test extra brings colcon-common-extensions)'
    out = subprocess.run([colcon, 'build', '--base-paths', 'src'], cwd=ws, env=env,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout + out.stderr
    return ws / 'install' / 'fwfr_takeoff'


def test_colcon_layout(colcon_install):
    lib = colcon_install / 'lib' / 'fwfr_takeoff'
    for node in NODES + ['fwfr-takeoff']:
        assert (lib / node).is_file() and os.access(lib / node, os.X_OK), node
    share = colcon_install / 'share'
    assert (share / 'ament_index' / 'resource_index' / 'packages' / 'fwfr_takeoff').is_file()
    assert (share / 'fwfr_takeoff' / 'package.xml').is_file()
    configs = {p.name for p in (share / 'fwfr_takeoff' / 'config').glob('*.yaml')}
    assert {'paper_sim.yaml', 'paper_experiment.yaml', 'bird5.yaml'} <= configs
    assert (share / 'fwfr_takeoff' / 'config' / 'fastdds.xml').is_file()
    assert (share / 'fwfr_takeoff' / 'urdf' / 'paper_sim.urdf').is_file()


def test_installed_node_starts_and_finds_its_config(colcon_install, tmp_path):
    from fwfr_takeoff.tools.launch import DomainLock, graph_environment
    lock = DomainLock()
    env = graph_environment(lock.domain)
    env['AMENT_PREFIX_PATH'] = str(colcon_install)
    # what `source install/setup.bash` does for this package
    env['PYTHONPATH'] = str(next((colcon_install / 'lib').glob('python3*/site-packages')))
    log = open(tmp_path / 'observer.log', 'w')
    proc = subprocess.Popen([str(colcon_install / 'lib' / 'fwfr_takeoff' / 'gpi_observer'),
                             '--ros-args', '-p', 'scenario.name:=paper_experiment'],
                            env=env, stdout=log, stderr=subprocess.STDOUT, cwd=tmp_path,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and 'waiting for' not in \
                (tmp_path / 'observer.log').read_text():
            time.sleep(0.1)
        text = (tmp_path / 'observer.log').read_text()
        assert 'waiting for /joint_states (paper_experiment' in text, text
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        assert proc.wait(timeout=10) == 0
        lock.close()


# rosdep keys of system Python packages, as rosdep's rosdistro/rosdep/python.yaml defines
# them for Debian and Ubuntu (looked up by hand: rosdep needs the network); mcap and rosbags
# have no key and come from pip (package.xml says so)
ROSDEP_PYTHON_KEYS = {'python3-numpy', 'python3-scipy', 'python3-yaml', 'python3-matplotlib',
                      'python3-serial', 'python3-pytest', 'python3-numba'}


# Jazzy packages that the PyPI wheels of this venv do not register in its ament index
# (launch and launch_ros come with ../shared/ros-tools; the linters and urdfdom_py, the
# test's URDF parser, as plain Python from PyPI)
ROS_PACKAGES_OUTSIDE_THE_INDEX = {'launch', 'launch_ros', 'ament_flake8', 'ament_pep257',
                                  'urdfdom_py'}


def test_package_xml_names_only_resolvable_rosdep_keys():
    import xml.etree.ElementTree as ET
    root = ET.parse(REPO / 'package.xml').getroot()
    keys = [e.text.strip() for e in root if e.tag.endswith('depend')]
    index = Path(sys.prefix) / 'share' / 'ament_index' / 'resource_index' / 'packages'
    unknown = [key for key in keys if key not in ROSDEP_PYTHON_KEYS
               and key not in ROS_PACKAGES_OUTSIDE_THE_INDEX and not (index / key).is_file()]
    assert keys and not unknown, f'no rosdep key or ROS package for: {unknown}'
