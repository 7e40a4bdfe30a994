"""
Start the node graph as separate processes, watch it, stop it cleanly.

There is no `ros2 launch` on a machine with the PyPI wheels, so this does its job.

Each run gets its own ROS_DOMAIN_ID, claimed with an exclusive lock file so that parallel
runs on one machine never share a domain, and DDS stays on loopback unless the user set
ROS_AUTOMATIC_DISCOVERY_RANGE explicitly. Every node reads one generated ROS 2 parameter
file (the resolved scenario plus node parameters) written into the output folder, and logs
to `<output>/nodes/<node>.log`.
"""
from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

NODES = {
    'plant': 'fwfr_takeoff.nodes.plant',
    'gpi_observer': 'fwfr_takeoff.nodes.gpi_observer',
    'controller': 'fwfr_takeoff.nodes.controller',
    'trajectory': 'fwfr_takeoff.nodes.trajectory',
    'recorder': 'fwfr_takeoff.nodes.recorder',
    'replay': 'fwfr_takeoff.nodes.replay',
}
DOMAIN_IDS = range(20, 100)


class DomainLock:
    """An exclusive ROS_DOMAIN_ID for this process, released on close."""

    def __init__(self):
        folder = Path(tempfile.gettempdir())
        for domain in DOMAIN_IDS:
            handle = open(folder / f'fwfr_takeoff-domain-{domain}.lock', 'w')
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                handle.close()
                continue
            self.domain, self._handle = domain, handle
            return
        raise RuntimeError(f'every ROS_DOMAIN_ID in {DOMAIN_IDS.start}..{DOMAIN_IDS.stop - 1} '
                           'is taken by another run')

    def close(self):
        self._handle.close()


def graph_environment(domain: int, base=None) -> dict:
    env = dict(os.environ if base is None else base)
    if 'ROS_AUTOMATIC_DISCOVERY_RANGE' not in env:
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        env['ROS_LOCALHOST_ONLY'] = '1'
    env['ROS_DOMAIN_ID'] = str(domain)
    env['PYTHONUNBUFFERED'] = '1'
    return env


def nest(flat: dict) -> dict:
    tree = {}
    for key, value in flat.items():
        node = tree
        parts = key.split('.')
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return tree


def write_parameter_file(path: Path, scenario_file: str, params: dict, node_params: dict):
    """One ROS 2 parameter file for the whole graph: shared section plus one per node."""
    shared = {'scenario': scenario_file, 'use_sim_time': True, **nest(params)}
    document = {'/**': {'ros__parameters': shared}}
    for node, values in node_params.items():
        document[f'/{node}'] = {'ros__parameters': values}
    path.write_text(yaml.safe_dump(document, sort_keys=False, allow_unicode=True))


@dataclass
class GraphProcess:
    name: str
    process: subprocess.Popen
    log_path: Path


@dataclass
class Graph:
    """The running node processes of one run."""

    env: dict
    parameter_file: Path
    log_dir: Path
    processes: dict = field(default_factory=dict)

    def start(self, name: str, capture_stdout: bool = False) -> GraphProcess:
        log_path = self.log_dir / f'{name}.log'
        log = open(log_path, 'w')
        command = [sys.executable, '-m', NODES[name], '--ros-args', '--params-file',
                   str(self.parameter_file)]
        process = subprocess.Popen(command, env=self.env, stdin=subprocess.DEVNULL,
                                   stdout=subprocess.PIPE if capture_stdout else log,
                                   stderr=log, text=True, start_new_session=True)
        self.processes[name] = GraphProcess(name, process, log_path)
        return self.processes[name]

    def failed_early(self) -> list:
        """Nodes (other than the plant) that exited on their own."""
        return [p for name, p in self.processes.items()
                if name != 'plant' and p.process.poll() is not None]

    def stop(self, timeout: float = 5.0) -> dict:
        """
        SIGINT every node still running, escalate to SIGTERM then SIGKILL; exit codes.

        A node killed by the last step exits with -9 (seen now and then with two graphs
        on two cores: a node that did not return from DDS shutdown).
        """
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            alive = [p for p in self.processes.values() if p.process.poll() is None]
            if not alive:
                break
            for p in alive:
                try:
                    os.killpg(p.process.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline and any(p.process.poll() is None for p in alive):
                time.sleep(0.05)
        return {name: p.process.wait() for name, p in self.processes.items()}


def log_tail(path: Path, lines: int = 8) -> str:
    try:
        text = path.read_text(errors='replace').strip().splitlines()
    except OSError:
        return ''
    return '\n'.join('      ' + line for line in text[-lines:])
