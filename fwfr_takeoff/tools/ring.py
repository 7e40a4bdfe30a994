"""
The floor of the graph's transport: three processes in a ring, no control computed.

plant (sensor_msgs/JointState) -> observer (std_msgs/Float64MultiArray) -> controller
(sensor_msgs/JointState) -> plant: the message types, QoS and hops of the adrc control
path, each process an rclpy node spun like the graph's nodes (nodes/spin.py, raw CDR,
SCHED_FIFO where allowed), and nothing else: what rclpy and Fast DDS cost on this machine.
`fwfr-takeoff bench` measures it in the same call as the graph, so that each graph figure
reads as a multiple of this floor.

    python -m fwfr_takeoff.tools.ring [--rate HZ] [--samples N] [--priority P] [--listener]

rate 0 runs lockstep (the plant publishes sample k+1 once the answer to k is in) and
reports samples per second; a rate runs the plant on absolute steady deadlines and
reports the latency from publishing a sample to taking its answer, and the share of
answers that missed the next deadline. --listener adds a fourth process that reads every
message and drops it (a recorder's readership without its work). Prints one JSON line.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

from ..ros_env import localhost_by_default
from ..scheduling import set_fifo_priority

localhost_by_default()

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from ..core import contract as ifc  # noqa: E402
from ..nodes.common import qos  # noqa: E402
from ..nodes.spin import LeanSpin  # noqa: E402

_STATES = ifc.joint_states_layout(3)
_COMMANDS = ifc.commands_layout(3)
_ROLES = ('observer', 'controller', 'plant', 'listener')


def _fifo(priority: int) -> None:
    # refused: the floor is measured on the ordinary scheduler (the graph's nodes warn)
    if priority:
        set_fifo_priority(priority)


class _Relay(Node):
    """observer: state -> estimate; controller: estimate -> command (the ring's hops)."""

    def __init__(self, role: str):
        super().__init__(f'ring_{role}')
        self.deadline_ns = None
        if role == 'observer':
            self.out = self.create_publisher(Float64MultiArray, ifc.OBSERVER,
                                             qos(ifc.OBSERVER))
            self.create_subscription(JointState, ifc.JOINT_STATES, self.on_state,
                                     qos(ifc.JOINT_STATES), raw=True)
        else:
            self.out = self.create_publisher(JointState, ifc.JOINT_COMMANDS,
                                             qos(ifc.JOINT_COMMANDS))
            self.create_subscription(Float64MultiArray, ifc.OBSERVER, self.on_estimate,
                                     qos(ifc.OBSERVER), raw=True)

    def on_state(self, data: bytes):
        stamp, _ = _STATES.unpack(data)
        sec, nanosec = divmod(stamp, 1_000_000_000)
        self.out.publish(ifc.OBSERVER_WIRE.pack((0.0, 0.0, 0.0, 0.0, 0.0, sec, nanosec)))

    def on_estimate(self, data: bytes):
        values = ifc.OBSERVER_WIRE.unpack(data)
        stamp = int(values[5]) * 1_000_000_000 + int(values[6])
        self.out.publish(_COMMANDS.pack(stamp, (0.0, 0.0)))


class _Listener(Node):
    """Reads every message of the ring and drops it: a recorder's share of the transport."""

    def __init__(self):
        super().__init__('ring_listener')
        self.deadline_ns = None
        for topic, kind in ((ifc.JOINT_STATES, JointState), (ifc.OBSERVER, Float64MultiArray),
                            (ifc.JOINT_COMMANDS, JointState)):
            self.create_subscription(kind, topic, lambda data: None, qos(topic), raw=True)


class _Plant(Node):
    """Publishes the samples and times their answers (lockstep or on steady deadlines)."""

    def __init__(self, rate: float, samples: int):
        super().__init__('ring_plant')
        self.rate, self.samples = rate, samples
        self.period_ns = int(1e9 / rate) if rate else 0
        self.done = False
        self.deadline_ns = None
        self.k = 0
        self.sent_at: dict = {}
        self.latencies: list = []
        self.missed = 0
        self.answered = -1
        self.pub = self.create_publisher(JointState, ifc.JOINT_STATES,
                                         qos(ifc.JOINT_STATES))
        self.create_subscription(JointState, ifc.JOINT_COMMANDS, self.on_command,
                                 qos(ifc.JOINT_COMMANDS), raw=True)
        self.started = None

    def publish(self):
        stamp = self.k * 1_000_000
        self.sent_at[stamp] = time.monotonic_ns()
        self.pub.publish(_STATES.pack(stamp, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3))

    def start(self):
        self.started = time.monotonic()
        self.publish()
        if self.rate:
            self.deadline_ns = time.monotonic_ns() + self.period_ns

    def on_command(self, data: bytes):
        stamp, _ = _COMMANDS.unpack(data)
        sent = self.sent_at.pop(stamp, None)
        if sent is None:
            return
        self.latencies.append(time.monotonic_ns() - sent)
        self.answered = stamp // 1_000_000
        if not self.rate:
            self.k += 1
            if self.k >= self.samples:
                self.finish()
            else:
                self.publish()

    def on_deadline(self):
        if self.answered != self.k:
            self.missed += 1
        self.deadline_ns += self.period_ns
        self.k += 1
        if self.k >= self.samples:
            self.finish()
            return
        self.publish()

    def finish(self):
        self.deadline_ns = None
        self.wall = time.monotonic() - self.started
        self.done = True


def _spin(node, until) -> None:
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spin = LeanSpin(node, executor)
    while not until() and rclpy.ok():
        spin.spin_once(0.05)


def _ready(pub, sub) -> bool:
    return pub.get_subscription_count() >= 1 and sub.get_publisher_count() >= 1


def run_role(role: str, rate: float, samples: int, priority: int) -> int:
    rclpy.init()
    try:
        if role == 'plant':
            node = _Plant(rate, samples)
            _fifo(priority)
            sub = next(iter(node.subscriptions))
            deadline = time.monotonic() + 30
            while not _ready(node.pub, sub) and time.monotonic() < deadline:
                time.sleep(0.05)
            time.sleep(1.0)   # the relays' own matches settle
            node.start()
            _spin(node, lambda: node.done)
            lat = np.array(node.latencies) / 1e6
            result = {'samples': node.k, 'wall_s': node.wall,
                      'rate_hz': node.k / node.wall,
                      'latency_p50_ms': float(np.percentile(lat, 50)),
                      'latency_p99_ms': float(np.percentile(lat, 99)),
                      'latency_max_ms': float(lat.max()),
                      'missed_percent': 100.0 * node.missed / max(node.k, 1)}
            print(json.dumps(result), flush=True)
        elif role == 'listener':   # as the recorder: the ordinary scheduler
            _spin(_Listener(), lambda: False)   # until measure() ends it
        else:
            node = _Relay(role)
            _fifo(priority)
            _spin(node, lambda: False)   # until measure() ends it
    finally:
        rclpy.try_shutdown()
    return 0


def measure(rate: float, samples: int, priority: int = 40, env=None,
            listener: bool = False) -> dict:
    """
    Start the ring's three processes (relays first) and return the plant's figures.

    listener: a fourth process reads every message too, as the graph's recorder does.
    """
    command = [sys.executable, '-m', 'fwfr_takeoff.tools.ring', '--rate', str(rate),
               '--samples', str(samples), '--priority', str(priority), '--role']
    roles = ['observer', 'controller'] + (['listener'] if listener else [])
    relays = [subprocess.Popen(command + [role], env=env, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL) for role in roles]
    try:
        plant = subprocess.run(command + ['plant'], env=env, capture_output=True, text=True,
                               timeout=120 + (samples / rate if rate else 0))
    finally:
        for relay in relays:
            relay.kill()
            relay.wait()
    if plant.returncode != 0 or not plant.stdout.strip():
        raise RuntimeError(f'the ring failed: {plant.stderr[-2000:]}')
    return json.loads(plant.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='python -m fwfr_takeoff.tools.ring',
                                     description=__doc__.split('\n\n')[0])
    parser.add_argument('--rate', type=float, default=0.0,
                        help='samples per second on steady deadlines; 0 = lockstep')
    parser.add_argument('--samples', type=int, default=3000, help='samples to send')
    parser.add_argument('--priority', type=int, default=40,
                        help='SCHED_FIFO priority (0 = the ordinary scheduler)')
    parser.add_argument('--listener', action='store_true',
                        help='a fourth process reads every message, as a recorder does')
    parser.add_argument('--role', choices=_ROLES,
                        help='one process of the ring (default: start all of them)')
    args = parser.parse_args(argv)
    if args.role:
        return run_role(args.role, args.rate, args.samples, args.priority)
    print(json.dumps(measure(args.rate, args.samples, args.priority, listener=args.listener)))
    return 0


if __name__ == '__main__':
    sys.exit(main())
