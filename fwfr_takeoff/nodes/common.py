"""
What every node shares: loopback DDS, QoS, stamps, typed parameters, the run's end, the spin.

Parameters. A node declares the registry parameters of its own stage
(`core.sim.parameters.specs_for`: the robot and the run are shared, the rest belongs to one
stage) with typed, read-only descriptors that state their ranges, plus its own node
parameters. `scenario.name` (or `scenario_file`, a YAML path) selects the scenario file
that gives the defaults, with the profile `scenario.profile` laid over it; a params file
or `-p` overrides them. So `--params-file config/paper_experiment.yaml` alone selects its
own scenario. An integer given for a float parameter is taken as a float; a parameter that
no stage knows stops the node with the nearest known name; a wrong type or value stops it
with the rule. Scenario parameters are read at start-up only: a later change is refused.

The end of a run. The plant publishes /fwfr/plant/run_end (std_msgs/UInt64: the samples it
published; latched) when its run completes, falls or stalls, and exits. Every other node
of the graph exits when that arrives (node parameter `exit_with_run`, default true), once
it has handled as many samples (the observer and the controller count theirs; at most
1 s later); the recorder first drains what is still in flight. A node also exits on the
first SIGINT or SIGTERM: its spin loop checks a flag every 50 ms, so no signal is ever
lost in the middleware.
"""
from __future__ import annotations

import faulthandler
import gc
import math
import signal
import sys
import time
from types import SimpleNamespace
from typing import Optional

from ..ros_env import fastdds_profile_by_default, localhost_by_default
from ..scheduling import set_fifo_priority

localhost_by_default()
fastdds_profile_by_default()

import rclpy  # noqa: E402
from builtin_interfaces.msg import Time  # noqa: E402
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange,  # noqa: E402
                                ParameterDescriptor, ParameterType, SetParametersResult)
import rclpy.executors  # noqa: E402
from rclpy.exceptions import (InvalidParameterTypeException,  # noqa: E402
                              InvalidParameterValueException)
from rclpy.clock import Clock, ClockType  # noqa: E402
from rclpy.duration import Duration  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402
from std_msgs.msg import String, UInt64  # noqa: E402

from ..core import contract as ifc  # noqa: E402
from ..core.logs import cdr  # noqa: E402
from ..core.logs.mcap_log import LogError  # noqa: E402
from ..core.logs.recovery import KeptSamples, parse_request  # noqa: E402
from ..core.sim import parameters as P  # noqa: E402
from ..core.sim.scenario import (ScenarioError, build_scenario, profile_values,  # noqa: E402
                                 scenario_path)
from .spin import LeanSpin  # noqa: E402

STEADY = Clock(clock_type=ClockType.STEADY_TIME)   # timers that must not follow sim time
SPIN_PERIOD = 0.05   # s: the longest a stop request waits for the spin loop
TEARDOWN_LIMIT = 2.0   # s: the longest the DDS teardown may take once the node's work is saved
DELIVERY_LIMIT = 0.5   # s: the longest a stopping node waits for its readers to acknowledge
RUN_END_GRACE_S = 1.0  # s: the longest a node handles queued samples after the run's end
RECORDER_SILENT_S = 6.0   # s: no progress from the recorder for this long: it is gone
# (longer than Fast DDS's 3 s heartbeat, which repairs a sample the recorder missed)

_TYPES = {float: ParameterType.PARAMETER_DOUBLE, int: ParameterType.PARAMETER_INTEGER,
          str: ParameterType.PARAMETER_STRING, bool: ParameterType.PARAMETER_BOOL,
          list: ParameterType.PARAMETER_DOUBLE_ARRAY}
# what declares a statically typed parameter without a value
_UNSET = {float: Parameter.Type.DOUBLE, int: Parameter.Type.INTEGER,
          str: Parameter.Type.STRING, bool: Parameter.Type.BOOL,
          list: Parameter.Type.DOUBLE_ARRAY}
# names rclpy or a launch system may set on any node
_ALWAYS_ALLOWED = ('use_sim_time', 'start_type_description_service')


def _log_calls_without_source_reads() -> None:
    """
    Let rclpy find a log call's caller without reading the caller's source.

    rclpy's logger (rclpy/impl/rcutils_logger.py) takes the caller's file and line from
    inspect.getframeinfo(frame), whose default context of one source line makes inspect
    resolve the real path of every imported module at the first call: 80 ms of CPU at each
    node's first log line, while five nodes start together on two cores. It reads the file
    name only, which context=0 gives alike. Left as it is where rclpy's logger differs.
    """
    from rclpy.impl import rcutils_logger
    real = getattr(rcutils_logger, 'inspect', None)
    if real is None or not hasattr(real, 'getframeinfo'):
        return
    rcutils_logger.inspect = SimpleNamespace(
        currentframe=real.currentframe,
        getframeinfo=lambda frame, context=0: real.getframeinfo(frame, context))


_log_calls_without_source_reads()


class NodeStartError(RuntimeError):
    """A node cannot start (bad parameters, bad scenario); the message says why."""


def qos(topic: str) -> QoSProfile:
    """Return the QoS of a topic of the contract (writers and readers use the same)."""
    depth, reliable, transient_local = ifc.QOS[topic]
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if transient_local
                      else DurabilityPolicy.VOLATILE)


def stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def to_time(ns: int) -> Time:
    sec, nanosec = ifc.split_stamp(ns)
    return Time(sec=sec, nanosec=nanosec)


def descriptor(kind: type, text: str, check=None, read_only: bool = True) -> ParameterDescriptor:
    """Build a typed ROS parameter descriptor stating the range the check enforces, if any."""
    desc = ParameterDescriptor(type=_TYPES[kind], description=text, read_only=read_only)
    bounds = getattr(check, 'bounds', None)
    if bounds and kind is float:
        desc.floating_point_range = [FloatingPointRange(from_value=float(bounds[0]),
                                                        to_value=float(bounds[1]))]
    elif bounds and kind is int and all(math.isfinite(b) for b in bounds):
        desc.integer_range = [IntegerRange(from_value=int(bounds[0]), to_value=int(bounds[1]))]
    return desc


def _value(parameter) -> object:
    value = parameter.value
    if isinstance(value, (list, tuple)) or type(value).__name__ == 'array':
        return [float(v) for v in value]
    return value


class FwfrNode(Node):
    """
    A node of the graph that knows the scenario of its stage.

    stage: the key of `core.sim.parameters.STAGE_GROUPS` whose parameters it declares;
    extra_parameters: (name, default, description, check[, live]) of its own parameters;
    needs_sim_time: warn (with the reason) when started without use_sim_time.
    """

    def __init__(self, name: str, stage: str, extra_parameters=(), needs_sim_time: str = '',
                 exit_with_run: bool = True, **node_options):
        super().__init__(name, **node_options)
        self._startup_done = False
        self.done = False        # the spin loop ends once this is set
        self.exit_code = 0
        self.samples_handled = None   # a per-sample node counts here what it handled
        self._end_samples = None
        self._promote_integer_overrides(stage, extra_parameters)
        file_values = self._scenario_defaults()
        values = dict(file_values)   # another stage's groups come from the scenario file
        for spec in P.specs_for(stage):
            default = file_values.get(spec.name, spec.default)
            # no value to declare (required), or an empty list that a user sets: rclpy would
            # take [] for a byte array and refuse the doubles given, so the parameter is
            # declared by its type and takes the user's value (an empty list nobody sets
            # stays [], which `ros2 param dump` can write, an unset parameter not)
            unset = default is P.REQUIRED or (spec.kind is list and not default
                                              and spec.name in self._parameter_overrides)
            declared = self._declare(spec.name, _UNSET[spec.kind] if unset else default,
                                     descriptor(spec.kind, spec.description, spec.check), spec)
            if declared.type_ != Parameter.Type.NOT_SET:
                values[spec.name] = _value(declared)
        self.node_parameters = {}
        for key, default, text, check, *live in extra_parameters:
            declared = self._declare(key, default, descriptor(
                type(default), text, check, read_only=not (live and live[0])))
            value = _value(declared)
            why = check(value) if check else None
            if why:
                raise NodeStartError(f'{name}: parameter {key}: {why} (got {value!r}); {text}')
            self.node_parameters[key] = value
        if exit_with_run:
            self.declare_parameter('exit_with_run', True, descriptor(
                bool, 'exit when the plant publishes the end of the run'))
        if name not in ('plant', 'recorder'):   # the plant declares its own (start and end)
            self.declare_parameter('wait_for_recorder', False, descriptor(
                bool, 'at the end of the run, exit only once the recorder holds it (or was '
                f'silent for {RECORDER_SILENT_S} s; set by fwfr-takeoff run and the launch '
                'file when they record)'))
        self._declare('trace_file', '', descriptor(
            str, 'write the steady-clock time (CLOCK_MONOTONIC, ns) of each sample\'s take '
            'and publish in this node to this CSV file at exit ("" = off; fwfr-takeoff '
            'run --trace and bench use it)'))
        trace_file = self.get_parameter('trace_file').value
        self._trace = [] if trace_file else None
        self._trace_file = trace_file
        self._declare('realtime_priority', 0, descriptor(
            int, 'SCHED_FIFO priority of every thread of the node (1-99; 0 = the ordinary '
            'scheduler); where the OS refuses it, a one-line warning and the ordinary '
            'scheduler', _priority_check))
        self._refuse_unknown_overrides()
        try:
            self.scenario = build_scenario(values, check_controller=stage == 'controller')
        except ScenarioError as exc:
            raise NodeStartError(f'{name}: {exc}') from None
        self.n = self.scenario.model.n
        self.joint_names = ifc.joint_names(self.n)
        if needs_sim_time and not self.get_parameter('use_sim_time').value:
            self.get_logger().warning(f'use_sim_time is false: {needs_sim_time}. Set '
                                      'use_sim_time:=true when the plant runs lockstep.')
        if exit_with_run and self.get_parameter('exit_with_run').value:
            self.create_subscription(UInt64, ifc.RUN_END, self.on_run_end, qos(ifc.RUN_END))
        self.recorder_progress = -1   # the newest sample the recorder said it holds
        self.progress_at = 0.0        # steady time of its last progress (s)
        # the per-sample messages this node wrote, kept for the recorder's requests where a
        # recorder records the run (wait_for_recorder)
        self._kept: Optional[KeptSamples] = None
        self._sample_writers: dict = {}
        # the recorder's progress matters only to a node that waits for it (its exit, a
        # lockstep plant's hold-back): to any other it was a wake-up every 100 samples
        if name != 'recorder' and self.has_parameter('wait_for_recorder') and \
                self.get_parameter('wait_for_recorder').value:
            self.create_subscription(UInt64, ifc.RECORDER_PROGRESS, self.on_recorder_progress,
                                     qos(ifc.RECORDER_PROGRESS))
            self._kept = KeptSamples()
            self.create_subscription(String, ifc.RECORDER_MISSING, self.on_missing,
                                     qos(ifc.RECORDER_MISSING))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._startup_done = True

    # --- parameters -------------------------------------------------------------------
    def _declare(self, key, default, desc, spec=None):
        """Declare a parameter; a value ROS refuses stops the node with the reason."""
        try:
            return self.declare_parameter(key, default, desc)
        except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
            reason = str(exc)
            override = self._parameter_overrides.get(key)
            if spec is not None and override is not None:
                try:
                    P.resolve({spec.name: _value(override)}, only=spec.name)
                except P.ConfigError as rule:
                    reason = str(rule)
            raise NodeStartError(f'{self.get_name()}: parameter {key}: {reason}') from None

    def _promote_integer_overrides(self, stage, extra_parameters) -> None:
        """Take an integer given for a float parameter as that float (ROS would refuse it)."""
        floats = {s.name for s in P.SPECS if s.kind is float}
        floats |= {p[0] for p in extra_parameters if isinstance(p[1], float)}
        for key, parameter in list(self._parameter_overrides.items()):
            if key in floats and parameter.type_ == Parameter.Type.INTEGER:
                self._parameter_overrides[key] = Parameter(key, Parameter.Type.DOUBLE,
                                                           float(parameter.value))
            elif parameter.type_ == Parameter.Type.INTEGER_ARRAY and key in P.SPEC_BY_NAME:
                self._parameter_overrides[key] = Parameter(
                    key, Parameter.Type.DOUBLE_ARRAY, [float(v) for v in parameter.value])

    def _override(self, key: str, default):
        parameter = self._parameter_overrides.get(key)
        return default if parameter is None else parameter.value

    def _scenario_defaults(self) -> dict:
        """Read the scenario file (scenario_file / scenario.name) with the profile laid over."""
        self.declare_parameter('scenario_file', '', descriptor(
            str, 'scenario YAML file giving the defaults; "" = config/<scenario.name>.yaml'))
        source = self.get_parameter('scenario_file').value or \
            self._override('scenario.name', 'paper_sim')
        profile = self._override('scenario.profile', '')
        try:
            values = P.read_parameter_file(scenario_path(source))
            if profile:
                values.update(profile_values(profile))
        except ScenarioError as exc:
            raise NodeStartError(f'{self.get_name()}: {exc}') from None
        return values

    def _refuse_unknown_overrides(self) -> None:
        declared = set(self._parameters)
        known = declared | set(P.SPEC_BY_NAME)   # another stage's parameter: not for us
        for key in self._parameter_overrides:
            if key in known or key in _ALWAYS_ALLOWED or key.startswith('qos_overrides.'):
                continue
            raise NodeStartError(f"{self.get_name()}: unknown parameter '{key}'"
                                 f'{P.suggest(key, declared | set(P.SPEC_BY_NAME))}')

    def on_live_parameter(self, name, value) -> None:
        """Apply an accepted run-time change (nodes with live parameters override this)."""

    def live_checks(self) -> dict:
        """{name: check(value) -> reason or None} of the parameters accepted at run time."""
        return {}

    def _on_set_parameters(self, params):
        if not self._startup_done:
            return SetParametersResult(successful=True)
        live = self.live_checks()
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

    # --- discovery --------------------------------------------------------------------
    def unmatched(self, writers=(), readers=()) -> list:
        """
        Say which endpoints DDS has not yet matched with as many peers as they need.

        writers / readers: (publisher or subscription, the peers it needs). The ROS graph
        (count_publishers / count_subscribers) is fed by its own discovery topic and may
        know of a peer before DDS has matched the two endpoints; a volatile writer
        delivers only to the readers it has matched, so a sample published in between is
        lost to that reader. Readiness is therefore judged on the matched counts
        (rcl_publisher_get_subscription_count and its reader twin). A peer the graph
        knows but DDS never matches (incompatible QoS, a user's tool) does not block.
        """
        missing = []
        for pub, needed in writers:
            matched = pub.get_subscription_count()
            if matched < needed:
                missing.append(f'{pub.topic_name}: {matched} of {needed} subscribers matched')
        for sub, needed in readers:
            matched = sub.get_publisher_count()
            if matched < needed:
                missing.append(f'{sub.topic_name}: {matched} of {needed} publishers matched')
        return missing

    # --- tracing the path of a sample ---------------------------------------------------
    def trace(self, event: str, stamp: int, at_ns: Optional[int] = None) -> None:
        """
        Note that `event` (take, publish...) happened for the sample stamped `stamp`.

        at_ns: when it happened on CLOCK_MONOTONIC (ns), if not now (another thread's stamp).
        """
        if self._trace is not None:
            self._trace.append((event, stamp, time.monotonic_ns() if at_ns is None else at_ns))

    def write_trace(self) -> None:
        if self._trace:
            with open(self._trace_file, 'w') as out:
                out.write('node,event,stamp_ns,monotonic_ns\n')
                name = self.get_name()
                out.writelines(f'{name},{e},{s},{t}\n' for e, s, t in self._trace)

    # --- messages ---------------------------------------------------------------------
    def read_joint_state(self, topic: str, data: bytes, layout) -> Optional[tuple]:
        """
        (stamp_ns, names, position, velocity, effort) of a raw sensor_msgs/JointState.

        The graph's own layout (core/contract.py) is read by one struct; anything else
        (another node's frame_id or arrays) by the full decoder. Bytes that are no
        JointState are logged and give None.
        """
        fast = layout.unpack(data)
        if fast is not None:
            stamp, arrays = fast
            values = dict(zip(layout.fields, arrays))
            return (stamp, layout.names, values.get('position', ()),
                    values.get('velocity', ()), values.get('effort', ()))
        try:
            stamp, _, names, position, velocity, effort = cdr.decode_joint_state(data)
        except cdr.CdrError as exc:
            self.get_logger().error(f'{topic}: {exc}; ignored')
            return None
        return stamp, names, position, velocity, effort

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

    # --- the end ----------------------------------------------------------------------
    def on_run_end(self, msg: UInt64) -> None:
        """Stop once this node has handled the run's samples (at most RUN_END_GRACE_S)."""
        if self._end_samples is not None:
            return
        self._end_samples = int(msg.data)
        self._end_deadline = time.monotonic() + RUN_END_GRACE_S
        self.create_timer(0.02, self._exit_when_caught_up,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def publish_kept(self, publisher, stamp: int, message) -> None:
        """Publish a message of a per-sample stream, kept to be sent again on request."""
        publisher.publish(message)
        if self._kept is not None:
            self._sample_writers[publisher.topic_name] = publisher
            self._kept.keep(publisher.topic_name, stamp, message)

    def on_missing(self, msg: String) -> None:
        """Send again what the recorder says it misses, of what this node wrote and kept."""
        try:
            missing = parse_request(msg.data)
        except ifc.ContractError as exc:
            self.get_logger().error(f'{exc}; ignored')
            return
        for topic, stamps in missing.items():
            publisher = self._sample_writers.get(topic)
            found = self._kept.find(topic, stamps) if publisher is not None else []
            for _, message in found:
                publisher.publish(message)
            if found:
                self.get_logger().warning(
                    f'the recorder missed {len(stamps)} samples of {topic}: sent '
                    f'{len(found)} again (t = {found[0][0] / 1e9:.3f} s first)')

    def on_recorder_progress(self, msg: UInt64) -> None:
        self.recorder_progress = int(msg.data)
        self.progress_at = time.monotonic()

    def recorder_has_run(self, samples: int, since: float) -> bool:
        """
        Tell whether this node may exit without taking samples from the log with it.

        A writer destroyed before its readers took what it published takes those samples
        with it, and a recorder short of CPU (several graphs on two cores) is late. Once
        the recorder holds every stream of the run it says so (progress = the run's sample
        count); True then, without wait_for_recorder, or when it has been silent for
        RECORDER_SILENT_S since `since` (steady s) or its last progress (it is gone).
        """
        if self.recorder_progress >= samples or not self.has_parameter('wait_for_recorder') \
                or not self.get_parameter('wait_for_recorder').value:
            return True
        return time.monotonic() - max(since, self.progress_at) >= RECORDER_SILENT_S

    def _exit_when_caught_up(self) -> None:
        # samples still queued when the end arrives (it comes on its own topic) are
        # handled first, so that their outputs reach the recorder
        if self.done or (self.samples_handled is not None
                         and self.samples_handled < self._end_samples
                         and time.monotonic() < self._end_deadline):
            return
        if not self.recorder_has_run(self._end_samples, self._end_deadline - RUN_END_GRACE_S):
            return
        self.get_logger().info(f'the run ended after {self._end_samples} samples: exiting')
        self.done = True

    def shutdown_hook(self) -> None:
        """Close files and report when the node stops (called once)."""

    def deliver_published(self, limit_s: float) -> bool:
        """
        Wait up to limit_s (s) until every reader has acknowledged what this node published.

        A volatile writer that is destroyed takes its unacknowledged samples with it: the
        controller's answer to the last sample, sent just before /fwfr/plant/run_end made it
        exit, was missing from a log in CI. Return False if the limit was reached.
        """
        deadline = time.monotonic() + limit_s
        for pub in list(self.publishers):
            left = max(0.0, deadline - time.monotonic())
            if not pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
                return False
        return True


def _priority_check(value):
    return None if isinstance(value, int) and 0 <= value <= 99 else 'must be 0..99'


_priority_check.bounds = (0, 99)


def apply_realtime_priority(node) -> None:
    """Apply the node's realtime_priority; refused: one warning, the ordinary scheduler."""
    priority = node.get_parameter('realtime_priority').value
    if not priority:
        return
    refused = set_fifo_priority(priority)
    if refused:
        node.get_logger().warning(f'realtime_priority {priority} refused by the OS '
                                  f'({refused}): ordinary scheduler')
    else:
        node.get_logger().info(f'SCHED_FIFO priority {priority}')


class _StopRequest:
    """SIGINT / SIGTERM set a flag that the spin loop reads: nothing else runs in a handler."""

    def __init__(self):
        self.signal = None
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handle)

    def _handle(self, signum, _frame):
        self.signal = signum


def _exit_if_teardown_hangs(name: str, code: int) -> None:
    """
    Exit (status 1, after a traceback on stderr) if the DDS teardown takes over TEARDOWN_LIMIT.

    Deleting the node or the participant has been seen to block for minutes, holding the
    GIL (1 stop in about 50 under load on two cores; once a serial plant in
    destroy_when_not_in_use), so no Python thread could end it: faulthandler's watchdog
    is a C thread. The node's work is saved by then; the line printed first gives its
    real exit code to `fwfr-takeoff run` (tools/launch.py `exit_code`).
    """
    print(f'{ifc.NODE_EXIT_MARK}{code} ({name}); DDS teardown', file=sys.stderr, flush=True)
    sys.stdout.flush()
    faulthandler.dump_traceback_later(TEARDOWN_LIMIT, exit=True)


def run(node_class, args=None) -> int:
    """
    Start a node and spin until it is finished or asked to stop; return its exit code.

    0 on a clean stop (signal or end of run), the node's own code otherwise, 2 when it
    cannot start (the reason on stderr in one line).
    """
    rclpy.init(args=sys.argv if args is None else args,
               signal_handler_options=SignalHandlerOptions.NO)
    stop = _StopRequest()
    node = None
    code = 0
    try:
        node = node_class()
        executor = rclpy.executors.SingleThreadedExecutor()
        executor.add_node(node)
        apply_realtime_priority(node)
        # what start-up allocated is never collected again: a full collection in the loop
        # would walk it (milliseconds); the young generations stay collected as usual
        gc.collect()
        gc.freeze()
        spin = LeanSpin(node, executor)
        while not node.done and stop.signal is None and rclpy.ok():
            spin.spin_once(SPIN_PERIOD)
        code = node.exit_code
    except NodeStartError as exc:
        print(f'[ERROR] {exc}', file=sys.stderr)
        code = 2
    except LogError as exc:
        print(f'[ERROR] {exc}', file=sys.stderr)
        code = 2
    except KeyboardInterrupt:
        code = getattr(node, 'exit_code', 0)
    finally:
        if node is not None:
            node.deliver_published(DELIVERY_LIMIT)
            node.shutdown_hook()   # files closed, results printed: nothing is lost below
            node.write_trace()
        _exit_if_teardown_hangs(getattr(node, 'get_name', lambda: '?')(), code)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        # The node is done: a stop signal from now on (a launch that shuts down while the
        # process exits) must not kill the interpreter mid-exit and change the exit code.
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)
    return code
