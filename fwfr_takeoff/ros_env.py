"""
DDS on loopback unless the user opts in: the one place that says how (no ROS import here).

Every process this package starts (nodes, `run`, tests, benchmarks) keeps DDS discovery on
loopback: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (Jazzy) and ROS_LOCALHOST_ONLY=1 (older
middlewares). A user who sets ROS_AUTOMATIC_DISCOVERY_RANGE explicitly has chosen, and
keeps the choice (that is the opt-in for a multi-machine setup).
"""
from __future__ import annotations

import os

LOCALHOST_ENV = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'ROS_LOCALHOST_ONLY': '1'}


def localhost_by_default(env=None) -> dict:
    """Set the loopback-only variables in env (default os.environ) unless a range is chosen."""
    env = os.environ if env is None else env
    if 'ROS_AUTOMATIC_DISCOVERY_RANGE' not in env:
        env.update(LOCALHOST_ENV)
    return env
