"""
DDS on loopback unless the user opts in: the one place that says how (no ROS import here).

Every process this package starts (nodes, `run`, tests, benchmarks) keeps DDS discovery on
loopback: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (Jazzy) and ROS_LOCALHOST_ONLY=1 (older
middlewares). A user who sets ROS_AUTOMATIC_DISCOVERY_RANGE explicitly has chosen, and
keeps the choice (that is the opt-in for a multi-machine setup).

The nodes also load the package's Fast DDS profile (config/fastdds.xml: a reliable
writer's heartbeat every 50 ms instead of 3 s, so that a sample a busy reader lost is sent
again within 50 ms) unless the user names a profile file of their own.
"""
from __future__ import annotations

import os

LOCALHOST_ENV = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'ROS_LOCALHOST_ONLY': '1'}
# Fast DDS 2 (Jazzy's rmw_fastrtps) reads the first, Fast DDS 3 the second
PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')


def localhost_by_default(env=None) -> dict:
    """Set the loopback-only variables in env (default os.environ) unless a range is chosen."""
    env = os.environ if env is None else env
    if 'ROS_AUTOMATIC_DISCOVERY_RANGE' not in env:
        env.update(LOCALHOST_ENV)
    return env


def fastdds_profile_by_default(env=None) -> dict:
    """Point env (default os.environ) at config/fastdds.xml unless a profile file is set."""
    env = os.environ if env is None else env
    if not any(name in env for name in PROFILE_VARIABLES):
        from .core.sim.scenario import config_dirs   # numpy: only where nodes start
        found = [folder / 'fastdds.xml' for folder in config_dirs()
                 if (folder / 'fastdds.xml').is_file()]
        if found:
            env.update({name: str(found[0]) for name in PROFILE_VARIABLES})
    return env
