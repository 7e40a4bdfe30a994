"""Helpers for tests that start node processes (DDS on loopback, own domain per test)."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import yaml

from fwfr_takeoff.tools.launch import NODES, DomainLock, graph_environment, nest

REPO = Path(__file__).resolve().parents[1]


class NodeProcesses:
    """Start nodes with one parameter file in an exclusive domain; stop them all."""

    def __init__(self, tmp_path, shared: dict, per_node: dict = None):
        self.domain = DomainLock()
        self.env = graph_environment(self.domain.domain)
        self.env['PYTHONPATH'] = str(REPO) + os.pathsep + self.env.get('PYTHONPATH', '')
        self.params = tmp_path / 'params.yaml'
        document = {'/**': {'ros__parameters': nest(shared)}}
        for node, values in (per_node or {}).items():
            document[f'/{node}'] = {'ros__parameters': values}
        self.params.write_text(yaml.safe_dump(document))
        self.tmp_path = tmp_path
        self.procs = {}

    def start(self, name, *extra):
        log = open(self.tmp_path / f'{name}.log', 'w')
        self.procs[name] = subprocess.Popen(
            [sys.executable, '-m', NODES[name], '--ros-args', '--params-file', str(self.params),
             *extra], env=self.env, stdout=log, stderr=subprocess.STDOUT, text=True,
            start_new_session=True)
        return self.procs[name]

    def log(self, name) -> str:
        return (self.tmp_path / f'{name}.log').read_text()

    def wait_for_log(self, name, text, timeout=30.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in self.log(name):
                return True
            time.sleep(0.1)
        return False

    def signal(self, name, sig):
        os.killpg(self.procs[name].pid, sig)

    def stop(self):
        for proc in self.procs.values():
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGINT)
        for proc in self.procs.values():
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        self.domain.close()
