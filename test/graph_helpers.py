"""Tests that start node processes (the launcher in a domain of their own), and a fake board."""
import contextlib
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import yaml

from fwfr_takeoff.core import contract as ifc
from fwfr_takeoff.core.bridge import protocol as pr
from fwfr_takeoff.core.logs import cdr
from fwfr_takeoff.core.logs.mcap_log import LogError, read_log
from fwfr_takeoff.tools.launch import DomainLock, Graph, graph_environment, nest

REPO = Path(__file__).resolve().parents[1]
CLI = [sys.executable, '-m', 'fwfr_takeoff.tools.cli']   # the front end, as a process


def graph_in_own_domain(tmp_path, shared: dict, per_node: dict = None) -> Graph:
    """
    Return a launch.Graph whose nodes read one parameter file in an exclusive domain.

    The domain lock is kept on the graph (`graph.domain`); `close_graph` releases it.
    """
    domain = DomainLock(env={})
    env = graph_environment(domain.domain)
    env['PYTHONPATH'] = str(REPO) + os.pathsep + env.get('PYTHONPATH', '')
    params = tmp_path / 'params.yaml'
    document = {'/**': {'ros__parameters': nest(shared)}}
    for node, values in (per_node or {}).items():
        document[f'/{node}'] = {'ros__parameters': values}
    params.write_text(yaml.safe_dump(document))
    graph = Graph(env, params, tmp_path)
    graph.domain = domain
    return graph


def close_graph(graph: Graph) -> dict:
    """Stop every node of the graph (SIGINT first), release its domain; exit codes."""
    codes = graph.stop()
    graph.domain.close()
    return codes


def fake_nucleo(ack):
    """
    Open a pty whose far end answers every HELLO with the HELLO_ACK `ack`; (path, close).

    A board that answers, with another version, cycle or delay than the PC asks for.
    """
    master, slave = os.openpty()

    def serve():
        reader = pr.FrameReader()
        while True:
            try:
                data = os.read(master, 256)
            except OSError:
                return
            for frame in reader.feed(data):
                if isinstance(frame, pr.Hello):
                    os.write(master, pr.encode_frame(ack))
    threading.Thread(target=serve, daemon=True).start()

    def close():
        os.close(master)
        os.close(slave)
    return os.ttyname(slave), close


@contextlib.contextmanager
def nucleo_emulator(args, link, env):
    """
    Run `fwfr-takeoff nucleo-emulator *args --link link`; yield it once its port is up.

    On leaving, it is stopped and its (stdout, stderr) are in `.output`.
    """
    emulator = subprocess.Popen(CLI + ['nucleo-emulator', *map(str, args), '--link', str(link)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env=env)
    try:
        deadline = time.monotonic() + 60
        while not link.exists() and time.monotonic() < deadline and emulator.poll() is None:
            time.sleep(0.05)
        assert link.exists(), emulator.communicate(timeout=10)
        yield emulator
    finally:
        emulator.terminate()
        emulator.output = emulator.communicate(timeout=30)


def free_port() -> int:
    """Return a TCP port of 127.0.0.1 that nothing listens on now."""
    with socket.socket() as probe:
        probe.bind(('127.0.0.1', 0))
        return probe.getsockname()[1]


def process_running(pid: int) -> bool:
    """Return whether process `pid` runs (a zombie has ended; its parent did not reap it)."""
    try:
        with open(f'/proc/{pid}/status') as status:
            return 'zombie' not in status.read().lower()
    except (FileNotFoundError, ProcessLookupError):   # gone, or gone between open and read
        return False


def machine_stalled(log_path, stall_ms: float) -> bool:
    """
    Tell whether the plant's last /diagnostics in the log saw an answer stall_ms late or more.

    On this shared machine the whole graph can stop for tens of ms; a real-time run may then
    miss what it asserts. That is the machine's timing, which `fwfr-takeoff bench` measures
    against the floor ring, not the loop's behaviour: such a run is repeated once.
    """
    try:
        final = read_log(log_path).messages[ifc.DIAGNOSTICS][-1][1]
    except (LogError, KeyError, IndexError):
        return False
    return float(dict(cdr.decode_diagnostic_array(final)[2][0][4])['latency_max_ms']) \
        >= stall_ms
