"""
Shared fixtures.

DDS stays on loopback for every test that starts rclpy (here or in a child process):
these variables are set before anything imports rclpy.
"""
import os

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ['ROS_LOCALHOST_ONLY'] = '1'
os.environ.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from fwfr_takeoff.core.dynamics.model import ChainModel  # noqa: E402

PROTOTYPE = ([0.158, 0.025, 0.0285], [0.075, 0.125, 0.158])
BIRD = ([0.158, 0.025, 0.0285, 0.012, 0.008], [0.075, 0.125, 0.158, 0.06, 0.05])


@pytest.fixture(params=[PROTOTYPE, BIRD], ids=['n3', 'n5'])
def chain(request):
    return ChainModel(*request.param)


@pytest.fixture
def prototype():
    return ChainModel(*PROTOTYPE)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


# tests that ran their run again, and why (docs, Development, lists them): printed at the end
# of every session, so that a repeat is never silent
_REPEATS: list = []


@pytest.fixture
def repeated(request):
    """Call with the reason when the test runs its run again; the session's report says so."""
    def note(reason: str) -> None:
        _REPEATS.append((request.node.nodeid, reason))
        print(f'run again: {reason}')
    return note


def pytest_terminal_summary(terminalreporter):
    if _REPEATS:
        terminalreporter.section('tests that ran their run again')
        for nodeid, reason in _REPEATS:
            terminalreporter.line(f'{nodeid}: {reason}')
