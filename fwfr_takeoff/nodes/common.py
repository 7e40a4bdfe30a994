"""
What every node shares: localhost-only DDS by default, QoS, stamps, scenario parameters.

Each node declares the whole parameter registry (`core.parameters`) with its descriptions,
taking its defaults from the scenario named by the `scenario` parameter and its overrides
from `--ros-args --params-file` / `-p`; the resolved set is validated by the same code as
the command line, so a bad value stops the node at start-up with a message naming the key.
Scenario parameters are read at start-up only: a later change is refused with a reason.
"""
from __future__ import annotations

import os
import signal
import sys

LOCALHOST_ENV = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'ROS_LOCALHOST_ONLY': '1'}


def localhost_by_default(env=os.environ) -> None:
    """Keep DDS on loopback unless the user chose a discovery range explicitly."""
    if 'ROS_AUTOMATIC_DISCOVERY_RANGE' not in env:
        env.update(LOCALHOST_ENV)


localhost_by_default()

import rclpy  # noqa: E402
from builtin_interfaces.msg import Time  # noqa: E402
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult  # noqa: E402
import rclpy.executors  # noqa: E402
from rclpy.executors import ExternalShutdownException  # noqa: E402
from rclpy.experimental import EventsExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402

from ..core import contract as ifc  # noqa: E402
from ..core.sim import parameters as P  # noqa: E402
from ..core.logs.mcap_log import LogError  # noqa: E402
from ..core.sim.scenario import ScenarioError, build_scenario, scenario_path  # noqa: E402


class NodeStartError(RuntimeError):
    """A node cannot start (bad parameters, bad scenario); the message says why."""


def qos(topic: str, reader: bool = False) -> QoSProfile:
    """Return the QoS of a writer, or (reader=True) of a control-loop reader, on a topic."""
    depth, reliable, latched = ifc.QOS[topic]
    if reader and topic in ifc.READER_VOLATILE:
        latched = False
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                      else DurabilityPolicy.VOLATILE)


def stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def to_time(ns: int) -> Time:
    sec, nanosec = ifc.split_stamp(ns)
    return Time(sec=sec, nanosec=nanosec)


def _descriptor(text: str) -> ParameterDescriptor:
    return ParameterDescriptor(description=text, dynamic_typing=True)


class FwfrNode(Node):
    """A node that knows the scenario. Subclasses call `super().__init__(name)` first."""

    def __init__(self, name: str, extra_parameters=(), **node_options):
        super().__init__(name, **node_options)
        self._startup_done = False
        scenario_name = self.declare_parameter(
            'scenario', 'paper_sim',
            _descriptor('scenario name or YAML file: the defaults of every other parameter')
        ).value
        try:
            file_values = P.read_parameter_file(scenario_path(scenario_name))
        except ScenarioError as exc:
            raise NodeStartError(str(exc)) from None
        values = {}
        for spec in P.SPECS:
            default = file_values.get(spec.name, None if spec.default is P.REQUIRED
                                      else spec.default)
            value = self.declare_parameter(spec.name, default, _descriptor(spec.description)).value
            if value is not None:
                values[spec.name] = list(value) if isinstance(value, (list, tuple)) or \
                    type(value).__name__ == 'array' else value
        self.node_parameters = {}
        for key, default, text, check in extra_parameters:
            value = self.declare_parameter(key, default, _descriptor(text)).value
            why = check(value) if check else None
            if why:
                raise NodeStartError(f'{name}: parameter {key}: {why} (got {value!r}); {text}')
            self.node_parameters[key] = value
        try:
            self.scenario = build_scenario(values)
        except ScenarioError as exc:
            raise NodeStartError(f'{name}: {exc}') from None
        self.n = self.scenario.model.n
        self.joint_names = ifc.joint_names(self.n)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._startup_done = True

    def shutdown_hook(self) -> None:
        """Close files and report when the node stops (called once)."""

    def live_parameters(self) -> dict:
        """{name: check(value) -> reason or None} of parameters a subclass accepts at run time."""
        return {}

    def on_live_parameter(self, name, value) -> None:
        """Apply an accepted run-time change (subclasses)."""

    def _on_set_parameters(self, params):
        if not self._startup_done:
            return SetParametersResult(successful=True)
        live = self.live_parameters()
        for param in params:
            if param.name == 'use_sim_time':
                continue
            if param.name not in live:
                return SetParametersResult(
                    successful=False,
                    reason=f'{param.name} is read at start-up only; restart the node to change it')
            why = live[param.name](param.value)
            if why:
                return SetParametersResult(successful=False, reason=f'{param.name}: {why}')
        for param in params:
            if param.name in live:
                self.on_live_parameter(param.name, param.value)
        return SetParametersResult(successful=True)

    def check_joint_names(self, topic: str, names, expected) -> bool:
        """Return True if names match; else log an error naming both sides (once per topic)."""
        if list(names) == list(expected):
            return True
        key = f'_names_warned_{topic}'
        if not getattr(self, key, False):
            setattr(self, key, True)
            self.get_logger().error(
                f'{topic}: joint names {list(names)} do not match this node\'s scenario '
                f'{list(expected)} ({self.scenario.name}); message ignored')
        return False


def run(node_class, args=None) -> int:
    """
    Start a node, spin until shutdown; exit 0 on a clean stop, 2 on a start-up error.

    Nodes spin on rclpy's SingleThreadedExecutor. FWFR_EXECUTOR=events selects the
    EventsExecutor (experimental in Jazzy): a lockstep sample costs 1.8 ms instead of
    2.8 ms with it, but its spin() never returns to Python, so signals are never handled,
    and even driven by spin_once a node sometimes failed to stop on SIGINT or SIGTERM
    (about one run in ten with two graphs in parallel). A node that cannot be stopped
    loses its log, so the classic executor is the default.
    """
    rclpy.init(args=sys.argv if args is None else args)
    signal.signal(signal.SIGTERM, lambda *_: rclpy.try_shutdown())
    node = None
    code = 0
    try:
        node = node_class()
        if os.environ.get('FWFR_EXECUTOR', 'single') == 'events':
            executor = EventsExecutor()
            executor.add_node(node)
            while rclpy.ok():
                executor.spin_once(timeout_sec=0.1)
        else:
            executor = rclpy.executors.SingleThreadedExecutor()
            executor.add_node(node)
            executor.spin()
        code = getattr(node, 'exit_code', 0)
    except NodeStartError as exc:
        print(f'[ERROR] {exc}', file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        code = getattr(node, 'exit_code', 0)
    except LogError as exc:
        print(f'[ERROR] {exc}', file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            node.shutdown_hook()
            node.destroy_node()
        rclpy.try_shutdown()
    return code
