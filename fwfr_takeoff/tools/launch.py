"""
Start the node graph as separate processes, watch it, stop it cleanly.

There is no `ros2 launch` on a machine with the PyPI wheels, so this does its job (the
package's launch file does the same with `ros2 launch` where ROS is installed).

A run uses the exported ROS_DOMAIN_ID when there is one; otherwise it claims its own
(20-99) with an exclusive lock file, so that parallel runs on one machine never share a
domain. DDS stays on loopback unless the user set ROS_AUTOMATIC_DISCOVERY_RANGE
explicitly (`ros_env`). Every node reads one generated ROS 2 parameter file (the resolved
scenario plus node parameters) written into the output folder, and logs to
`<output>/nodes/<node>.log`.
"""
from __future__ import annotations

import fcntl
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from ..children import ends_with_parent
from ..core.contract import NODE_EXIT_MARK
from ..executables import NODES
from ..ros_env import localhost_by_default

DOMAIN_IDS = range(20, 100)


class DomainLock:
    """The exported ROS_DOMAIN_ID, else an exclusive one for this process (released on close)."""

    def __init__(self, env=None):
        env = os.environ if env is None else env
        self._handle = None
        if env.get('ROS_DOMAIN_ID', '').strip():
            self.domain = int(env['ROS_DOMAIN_ID'])
            return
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
        if self._handle is not None:
            self._handle.close()


def graph_environment(domain: int, base=None) -> dict:
    env = localhost_by_default(dict(os.environ if base is None else base))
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
    shared = {'scenario_file': scenario_file, 'use_sim_time': True, **nest(params)}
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

    def start(self, name: str, *ros_args: str, capture_stdout: bool = False) -> GraphProcess:
        """
        Start node `name` with the graph's parameter file (then ros_args, e.g. -p k:=v).

        Its output goes to `<log_dir>/<name>.log`, its process id to `<log_dir>/<name>.pid`.
        """
        log_path = self.log_dir / f'{name}.log'
        log = open(log_path, 'a' if name in self.processes else 'w')   # a restart appends
        command = [sys.executable, '-m', NODES[name], '--ros-args', '--params-file',
                   str(self.parameter_file), *ros_args]
        process = subprocess.Popen(command, env=self.env, stdin=subprocess.DEVNULL,
                                   stdout=subprocess.PIPE if capture_stdout else log,
                                   stderr=log, text=True, start_new_session=True,
                                   preexec_fn=ends_with_parent(signal.SIGTERM))
        # beside the node's log, so that a user (or a fault test) can signal one node
        (self.log_dir / f'{name}.pid').write_text(f'{process.pid}\n')
        self.processes[name] = GraphProcess(name, process, log_path)
        return self.processes[name]

    def log(self, name: str) -> str:
        """Return what node `name` has logged so far."""
        return self.processes[name].log_path.read_text(errors='replace')

    def wait_for_log(self, name: str, text: str, timeout: float = 30.0) -> bool:
        """Wait until node `name` has logged `text`; False after timeout (s) or its exit."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in self.log(name):
                return True
            if self.processes[name].process.poll() is not None:
                return text in self.log(name)
            time.sleep(0.05)
        return False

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
        return {name: exit_code(p) for name, p in self.processes.items()}


TEARDOWN_WATCHDOG = 'Timeout ('   # faulthandler's first line when it ended a hung teardown
# the plant's own lines that open and end its loop (rcl's console time: s since the epoch)
PLANT_EVENT = re.compile(r'\[(\d+\.\d+)\] \[plant\]: (starting|completed|FELL|stalled)')


def plant_loop(log_text: str):
    """
    Return (start, end) of the plant's loop (s since the epoch), from its node log.

    start: when it logged starting the run (its first sample next), end: its completed,
    FELL or stalled line; None if either is missing (it never ran, or has not ended).
    """
    events = {kind: float(t) for t, kind in PLANT_EVENT.findall(log_text)}
    end = next((events[k] for k in ('completed', 'FELL', 'stalled') if k in events), None)
    return None if 'starting' not in events or end is None else (events['starting'], end)


def exit_code(proc: GraphProcess) -> int:
    """
    Return a node's exit code, waiting for it.

    That is the code it printed before its DDS teardown if the teardown hung and
    faulthandler's watchdog ended the process (status 1; nodes/common.py), else its own.
    """
    code = proc.process.wait()
    if code != 1:
        return code
    try:
        text = proc.log_path.read_text(errors='replace')
    except OSError:
        return code
    marks = [line for line in text.splitlines() if line.startswith(NODE_EXIT_MARK)]
    if not marks or TEARDOWN_WATCHDOG not in text.split(marks[-1], 1)[1]:
        return code
    return int(marks[-1][len(NODE_EXIT_MARK):].split()[0])


def log_tail(path: Path, lines: int = 8) -> str:
    """Return a node's last error lines (its reasons), then the last `lines` of its log."""
    try:
        text = path.read_text(errors='replace').strip().splitlines()
    except OSError:
        return ''
    # a teardown traceback after the reason would push it out of the tail
    errors = [line for line in text if line.lstrip().startswith('[ERROR]')][-3:]
    shown = errors + [line for line in text[-lines:] if line not in errors]
    return '\n'.join('      ' + line for line in shown)
