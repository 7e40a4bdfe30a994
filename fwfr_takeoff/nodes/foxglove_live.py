"""
foxglove_live: the running graph on Foxglove's WebSocket protocol (127.0.0.1 by default).

Its own process beside the graph. It takes the graph's samples while a viewer is
subscribed to them or to what they feed (with nobody watching it reads nothing), from the
recorder's log as it grows when `log` names it (`run` and the launch file do: then no
writer of the graph delivers to the view, and a sample comes once its chunk is written,
0.14 s of a real-time run), else from best-effort DDS readers (a slow viewer drops
samples; it never holds a writer back). It takes what came `view_rate_hz` times a second
and sends at most `max_rate_hz` samples a second of each topic: a real-time run at 500 Hz
goes out whole.
A lockstep run (`pace`, which `run` and the launch file set; "auto": its stamps go faster
than the steady clock) is thinned evenly to
`lockstep_rate_hz`, sent `lockstep_view_rate_hz` times a second (the log has every
sample): lockstep goes as fast as the CPU lets it
(its processes took 1.4 of the 2 cores here over a run, start-up included), so what the
view and its viewer take slows it (a viewer of the robot at 500 samples a second took 16 %
of a core here and its Python client 6 %; at 100 a second, the figures in the docs, Logs).
It follows no clock: under use_sim_time rclpy would follow /clock, which a lockstep plant
publishes each sample (9 % of a core with nobody watching). What it costs is measured by
`fwfr-takeoff bench --viewer` (docs: Performance). Each topic goes out as the CDR bytes
it came in, with the ros2msg schema rosbag2 writes, so Foxglove decodes them as it
decodes a log. Beside them, computed here from the angles:
- /robot_description (std_msgs/String: the run's URDF), sent again every second so that a
  viewer that connects later has it;
- /tf (tf2_msgs/TFMessage): one message per sample sent, with the links' frames of the
  measured (`measured/...`) and the true (`true/...`) chain, the frames the log holds
  (core/logs/robot_frames; the log has a message per tree: here one per sample halves what
  a viewer decodes), and
  /tf_static with each tree's tip frame, sent again with the description;
- /fwfr/view/signals (JSON, per command sent): θ1 − θ10 (deg) of the sample the command
  answered, the knee's and the hip's torques with their limits, and the plant's late
  commands from /diagnostics.
Open Foxglove on ws://127.0.0.1:PORT, or load config/foxglove_layout.json.
"""
from __future__ import annotations

import json
import math
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import rclpy
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ..core import contract as ifc
from ..core.logs import cdr
from ..core.logs.cdr_fixed import JointStateLayout, leading_stamp
from ..core.logs.tail import LogTail
from ..core.logs.mcap_log import LogError
from ..core.logs.robot_frames import (ROBOT_DESCRIPTION, TF, TF_STATIC, TREES,
                                      joint_transforms, tip_transform)
from ..scheduling import set_nice
from .common import FwfrNode, NodeStartError, run

SIGNALS = '/fwfr/view/signals'
PACES = ('auto', 'lockstep', 'real_time')
VIEWER_NICE = 10   # below the graph and the recorder, still given a share of a busy core
VIEWED = {ifc.JOINT_STATES: JointState, ifc.TRUE_STATE: JointState,
          ifc.JOINT_COMMANDS: JointState, ifc.REFERENCE: JointState,
          ifc.OBSERVER: Float64MultiArray, ifc.DIAGNOSTICS: DiagnosticArray}
# the graph topics whose CDR starts with the sample's stamp (a std_msgs/Header)
STAMPED = (ifc.JOINT_STATES, ifc.TRUE_STATE, ifc.JOINT_COMMANDS, ifc.REFERENCE)
# what each graph topic is read for: its own channel, and the channels computed from it
FEEDS = {ifc.JOINT_STATES: (TF, SIGNALS), ifc.TRUE_STATE: (TF,),
         ifc.JOINT_COMMANDS: (SIGNALS,), ifc.DIAGNOSTICS: (SIGNALS,)}
# the view follows no clock: its timers are steady, its stamps the messages' own. Under
# use_sim_time (what a shared parameter file gives every node) rclpy follows /clock, which
# a lockstep plant publishes each sample: that took 9 % of a core here with nobody watching
NO_SIM_TIME = [Parameter('use_sim_time', Parameter.Type.BOOL, False)]
# what a reader keeps between two batches: a lockstep batch (3000 samples a second in a
# quiet minute here, 20 batches a second) whole, so that it is thinned evenly; a real-time
# one has 10 (500 Hz, 50 batches a second). More: the oldest go first, best effort
READER_DEPTH = 200
BEST_EFFORT = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=READER_DEPTH,
                         reliability=ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.VOLATILE)


def _port(value):
    return None if isinstance(value, int) and 0 <= value <= 65535 else \
        'must be a TCP port 0..65535 (0: any free one)'


PARAMETERS = [
    ('host', '127.0.0.1', 'address the WebSocket server listens on (127.0.0.1: this machine '
     'only)', lambda v: None if isinstance(v, str) and v else 'must be a host name or address'),
    ('port', 8765, 'TCP port of the WebSocket server (Foxglove\'s default 8765)', _port),
    ('log', '', 'the MCAP file the run\'s recorder writes: the view takes the graph\'s samples '
     'from it as it grows (then no writer of the graph delivers to the view; `run` and the '
     'launch file set it); "" = read the topics from DDS',
     lambda v: None if isinstance(v, str) else 'must be a file path or ""'),
    ('view_rate_hz', 50.0, 'how often the view takes what arrived from the graph and sends '
     'it (Hz)', lambda v: None if math.isfinite(v) and 1.0 <= v <= 500.0
     else 'must be 1..500 Hz'),
    ('max_rate_hz', 500.0, 'at most this many samples a second of each topic go out (and '
     'of each chain\'s frames): a real-time run at 500 Hz whole',
     lambda v: None if math.isfinite(v) and 1.0 <= v <= 10000.0 else 'must be 1..10000 Hz'),
    ('lockstep_rate_hz', 100.0, 'at most this many samples a second of each topic while '
     'the run goes faster than real time (lockstep, its stamps ahead of the clock): lockstep '
     'takes all the CPU there is, so what a viewer takes slows it',
     lambda v: None if math.isfinite(v) and 1.0 <= v <= 10000.0 else 'must be 1..10000 Hz'),
    ('lockstep_view_rate_hz', 20.0, 'how often the view sends while the run goes faster than '
     'real time (Hz): each batch wakes the view, the SDK\'s sender and every viewer, which '
     'lockstep pays for',
     lambda v: None if math.isfinite(v) and 1.0 <= v <= 500.0 else 'must be 1..500 Hz'),
    ('pace', 'auto', 'how the run goes: "lockstep" or "real_time" (`run` and the launch '
     'file say which), "auto" = from its stamps against the steady clock (a log\'s samples '
     'come a block at a time when the recorder lags: its stamps then jump, and a busy '
     'lockstep run read from one was taken for real time)',
     lambda v: None if v in PACES else f'must be one of {", ".join(PACES)}'),
]
# a run is taken for lockstep when its stamps go this much faster than the steady clock
# (real time: 1, within the newest sample's delivery delay; lockstep on 2 cores: 3-6 in a
# quiet minute, 1.3-1.8 in a busy one, when a threshold of 1.5 sent it at 500 a second
# now and then, which slowed it further)
FASTER_THAN_REAL_TIME = 1.25
PACE_WINDOW_S = 0.5   # s of the steady clock over which the run's pace is measured
# windows in a row that must be faster: in real time a batch that found only a stale
# sample (the view starved of CPU for 0.15 s, its samples late) makes the next window look
# faster, the one after that not
FASTER_WINDOWS = 2
# what a batch may send beyond its rate, of what earlier batches left (s of the rate): a
# chunk of the log that comes at once, 0.14 s of a real-time run
BURST_S = 0.25
# what the log's reader holds of a topic ahead of the others: the recorder wrote 1.6 s of
# a lockstep run's /joint_states before their true states here (800 samples)
HELD_SAMPLES = 2000
# s without growth of the log after which the samples held for the other topics go out
RELEASE_S = 0.3


class Watchers:
    """
    The channels viewers are subscribed to (the SDK's server listener; its own thread).

    on_change() is called on each subscription and unsubscription (from the SDK's thread:
    the node's guard condition, so that the view follows them without polling).
    """

    def __init__(self, on_change=lambda: None):
        self.lock = threading.Lock()
        self.count: dict = {}   # topic -> subscribed clients
        self.on_change = on_change

    def on_subscribe(self, client, channel) -> None:
        with self.lock:
            self.count[channel.topic] = self.count.get(channel.topic, 0) + 1
        self.on_change()

    def on_unsubscribe(self, client, channel) -> None:
        with self.lock:
            self.count[channel.topic] = max(0, self.count.get(channel.topic, 0) - 1)
        self.on_change()

    def watched(self) -> set:
        with self.lock:
            return {topic for topic, n in self.count.items() if n > 0}


class FoxgloveLiveNode(FwfrNode):
    def __init__(self, **node_options):
        overrides = [*(node_options.pop('parameter_overrides', None) or ()), *NO_SIM_TIME]
        super().__init__('foxglove_live', 'foxglove_live', extra_parameters=PARAMETERS,
                         parameter_overrides=overrides, **node_options)
        import foxglove   # only this node needs the SDK
        self.foxglove = foxglove
        # a viewer's subscription wakes the spin loop (a guard condition: no polling timer)
        self.viewers_changed = self.create_guard_condition(self.follow_viewers)
        self.watchers = Watchers(on_change=self.viewers_changed.trigger)
        # the channels before the server: a viewer that connected while they were being made
        # was now and then refused its subscription to the first ("unknown channel")
        self.channels = {topic: self._cdr_channel(topic, ifc.TYPES[topic]) for topic in VIEWED}
        self.description = self._cdr_channel(ROBOT_DESCRIPTION, 'std_msgs/msg/String')
        self.transforms = self._cdr_channel(TF, 'tf2_msgs/msg/TFMessage')
        self.static_transforms = self._cdr_channel(TF_STATIC, 'tf2_msgs/msg/TFMessage')
        self.signals = foxglove.Channel(SIGNALS, message_encoding='json')
        try:
            self.server = foxglove.start_server(name='fwfr_takeoff',
                                                host=self.node_parameters['host'],
                                                port=self.node_parameters['port'],
                                                server_listener=self.watchers)
        except Exception as exc:   # the SDK raises its own kinds (a port in use)
            raise NodeStartError(f"foxglove_live: cannot serve on "
                                 f"{self.node_parameters['host']}:{self.node_parameters['port']}"
                                 f': {exc}') from None
        model = self.scenario.model
        self.lengths, self.q0 = model.lengths, self.scenario.q0
        self.limits = [float(v) for v in self.scenario.torque_limits]
        self.urdf = cdr.encode_string(self.scenario.urdf())
        # a sample's /tf: the frames of the trees it has, in one message (as
        # robot_state_publisher sends a sample's frames): one packer per set of trees
        self.packers = {trees: cdr.TfPacker([
            (parent, child) for prefix in trees
            for parent, child, _, _ in joint_transforms(self.lengths, [self.q0], prefix)])
            for trees in (('measured/', 'true/'), ('measured/',), ('true/',))}
        self.states = JointStateLayout(ifc.joint_names(self.n), ('position', 'velocity',
                                                                 'effort'))
        self.commands = JointStateLayout(ifc.actuated_joint_names(self.n), ('effort',))
        self.late = 0
        self.theta1_offset = 0.0   # θ1 - θ10 of the newest /joint_states (deg)
        # the graph's topics are read only while a viewer takes them or what they feed: with
        # nobody watching, reading every sample took CPU from the graph on 2 cores
        self.source = LogSource(self.node_parameters['log']) if self.node_parameters['log'] \
            else DdsSource(self.context)
        self.watched: set = set()
        self.budget = RateBudget(self.node_parameters['max_rate_hz'], time.monotonic())
        self.pace = RunPace()
        # the batches are LeanSpin's deadlines on the steady clock, and only while a viewer
        # watches: rclpy's timers went through its executor (about 0.3 ms a wake-up), and
        # with nobody watching the view's three took 4 % of a core here
        self.period_ns = int(1e9 / self.node_parameters['view_rate_hz'])
        self.deadline_ns = None
        self.described_ns = 0   # steady time of the last description sent (ns)
        refused = set_nice(VIEWER_NICE)   # the graph's and the recorder's CPU first
        if refused:
            self.get_logger().warning(f'niceness {VIEWER_NICE} refused by the OS ({refused})')
        self.get_logger().info(f'serving the graph to Foxglove on ws://'
                               f"{self.node_parameters['host']}:{self.server.port}")

    def follow_viewers(self) -> None:
        """
        Read the graph topics that a viewer's channels need; stop reading the others.

        Batches run while anything is watched; a new viewer gets the robot at once.
        """
        self.watched = self.watchers.watched()
        self.source.follow(self.needed())
        # from the log, the run's last samples come after its end (the recorder's lag and
        # its chunk): the view exits once it has handed out the last (within 1 s)
        following_log = isinstance(self.source, LogSource) and ifc.JOINT_STATES in self.needed()
        self.samples_handled = (self.samples_handled or 0) if following_log else None
        if not self.watched:
            self.deadline_ns = None
            return
        self.send_description()
        if self.deadline_ns is None:
            self.deadline_ns = time.monotonic_ns() + self.period_ns

    def needed(self) -> set:
        """Return the graph topics that the watched channels are or are computed from."""
        return {topic for topic in VIEWED if topic in self.watched or any(
            channel in self.watched for channel in FEEDS.get(topic, ()))}

    def on_deadline(self) -> None:
        """Send a batch (LeanSpin calls this at self.deadline_ns), the robot every second."""
        now = time.monotonic_ns()
        self.deadline_ns += self.period_ns
        if now >= self.deadline_ns:   # a period late (the core was busy): no burst after
            self.deadline_ns = now + self.period_ns
        self.take_batch()
        if now - self.described_ns >= 1_000_000_000:
            self.send_description()

    def take_batch(self) -> None:
        """Send what each reader holds, its frames and signals (one batch)."""
        now = time.monotonic()
        try:
            arrived = self.source.take()
        except LogError as exc:   # a log this view cannot follow: the topics from DDS then
            self.get_logger().error(f'{exc}: reading the topics from DDS instead')
            self.source.close()
            self.source = DdsSource(self.context)
            self.follow_viewers()   # its readers, and no waiting for the log at the end
            return
        # the run's pace from one topic's stamps (each topic's own go forward)
        paced = next((arrived[topic] for topic in STAMPED if topic in arrived), [])
        pace = self.node_parameters['pace']
        lockstep = pace == 'lockstep' or pace == 'auto' and self.pace.faster(
            leading_stamp(paced[-1]) if paced else None, now)
        self.budget.rate_hz = self.node_parameters[
            'lockstep_rate_hz' if lockstep else 'max_rate_hz']
        self.period_ns = int(1e9 / self.node_parameters[
            'lockstep_view_rate_hz' if lockstep else 'view_rate_hz'])
        keep = self.budget.due(now)
        taken = {topic: thin(samples, keep) for topic, samples in arrived.items()}
        self.budget.spend(max((len(taken[topic]) for topic in STAMPED if topic in taken),
                              default=0))
        for topic, samples in taken.items():
            channel = self.channels[topic]
            for data in samples:
                channel.log(data)
        if self.samples_handled is not None and arrived.get(ifc.JOINT_STATES):
            self.samples_handled = 1 + round(leading_stamp(arrived[ifc.JOINT_STATES][-1])
                                             / self.scenario.sample_period_ns)
        if ifc.DIAGNOSTICS in taken:
            self.count_late(taken[ifc.DIAGNOSTICS])
        offsets = self.theta1_offsets(taken.get(ifc.JOINT_STATES, []))
        if TF in self.watched:
            self.draw(taken.get(ifc.JOINT_STATES, []), arrived.get(ifc.TRUE_STATE, []), keep)
        if SIGNALS in self.watched:
            self.send_signals(taken.get(ifc.JOINT_COMMANDS, []), offsets)

    def theta1_offsets(self, states: list) -> dict:
        """Return θ1 − θ10 (deg) of each /joint_states sample, by stamp (ns); the newest kept."""
        offsets = {}
        for data in states:
            unpacked = self.states.unpack(data)
            if unpacked is not None:
                stamp, (position, _, _) = unpacked
                offsets[stamp] = math.degrees(position[0] - self.q0[0])
                self.theta1_offset = offsets[stamp]
        return offsets

    def draw(self, measured: list, true: list, keep: int) -> None:
        """
        Send one /tf per sample sent: its measured chain, and its true one where it came.

        measured: the /joint_states samples this batch sends; true: every true state that
        arrived, of which those of the same stamps are drawn (where no /joint_states came,
        `keep` of them, thinned as a topic's samples are).
        """
        angles = {tree: {} for tree in TREES}   # tree: {stamp ns: positions}
        for unpacked in map(self.states.unpack, measured):
            if unpacked is not None:
                angles['measured/'][unpacked[0]] = unpacked[1][0]
        if angles['measured/']:   # only the true states of those stamps are unpacked
            true = [data for data in true if leading_stamp(data) in angles['measured/']]
        for unpacked in map(self.states.unpack, true if angles['measured/'] else
                            thin(true, keep)):
            if unpacked is not None:
                angles['true/'][unpacked[0]] = unpacked[1][0]
        stamps = list(angles['measured/'] or angles['true/'])
        groups: dict = {}   # the trees a sample has: its stamps
        for stamp in stamps:
            trees = tuple(tree for tree in TREES if stamp in angles[tree])
            groups.setdefault(trees, []).append(stamp)
        messages = []
        for trees, group in groups.items():
            translations, rotations = [], []
            for tree in trees:
                frames = joint_transforms(self.lengths, [angles[tree][s] for s in group], tree)
                translations += [t for _, _, t, _ in frames]
                rotations += [r for _, _, _, r in frames]
            messages += zip(group, self.packers[trees].pack_many(
                group, np.stack(translations, axis=1), np.stack(rotations, axis=1)))
        for _, data in sorted(messages, key=lambda m: m[0]):
            self.transforms.log(data)

    def send_signals(self, commands: list, offsets: dict) -> None:
        """One JSON message per command: its torques, limits and its sample's θ1 − θ10."""
        for data in commands:
            unpacked = self.commands.unpack(data)
            if unpacked is None:
                continue
            stamp, (effort,) = unpacked
            self.signals.log(json.dumps({
                'stamp_s': stamp / 1e9,
                'theta1_minus_theta10_deg': offsets.get(stamp, self.theta1_offset),
                'knee_torque': effort[0], 'knee_limit': self.limits[0],
                'hip_torque': effort[1] if len(effort) > 1 else 0.0,
                'hip_limit': self.limits[1] if len(self.limits) > 1 else 0.0,
                'late_commands': self.late}))

    def count_late(self, diagnostics: list) -> None:
        """Keep the plant's late commands, from the newest /diagnostics that say them."""
        for data in diagnostics:
            try:
                statuses = cdr.decode_diagnostic_array(data)[2]
            except cdr.CdrError:
                continue
            for _, name, _, _, values in statuses:
                if name.endswith('plant'):
                    self.late = int(dict(values).get('late_commands', self.late))

    def _cdr_channel(self, topic: str, msgtype: str):
        schema = self.foxglove.Schema(name=msgtype, encoding='ros2msg',
                                      data=cdr.schema(msgtype).encode())
        return self.foxglove.Channel(topic, schema=schema, message_encoding='cdr')

    def send_description(self):
        """Send the URDF and the tip frames (what a viewer that connects later needs)."""
        self.described_ns = time.monotonic_ns()
        self.description.log(self.urdf)
        self.static_transforms.log(cdr.encode_tf(
            [(0, *tip_transform(self.lengths, prefix)) for prefix in TREES]))

    def shutdown_hook(self):
        self.server.stop()
        self.source.close()


class RateBudget:
    """
    How many samples of each topic a batch may send.

    `rate_hz` a second of the time since the previous batch, not a fixed share of the batch
    timer's period (a timer that ran late on a busy core, 10 a batch at 50 Hz, gave 370-410
    samples a second in lockstep), and what earlier batches left unsent, up to BURST_S of
    it: samples that come a chunk of the log at a time (0.14 s of a real-time run) go out
    whole with the batch that finds them.
    """

    def __init__(self, rate_hz: float, now_s: float):
        self.rate_hz, self.last_s, self.owed = rate_hz, now_s, 0.0

    def due(self, now_s: float) -> int:
        """Return the samples due at steady time now_s (s), at least 1 (spend: those sent)."""
        self.owed = min(self.owed + self.rate_hz * (now_s - self.last_s),
                        self.rate_hz * BURST_S)
        self.last_s = now_s
        return max(1, math.ceil(self.owed))   # 69.99... of a chunk of 70 at 500 Hz: 70

    def spend(self, sent: int) -> None:
        """Take the samples a batch sent (of its fullest topic) from what is due."""
        self.owed = max(-1.0, self.owed - sent)


class RunPace:
    """Whether the run goes faster than real time: its stamps against the steady clock."""

    def __init__(self):
        self.since = None          # (steady s, stamp ns) where the window began
        self.faster_windows = 0    # windows in a row faster than real time
        self.ahead = False

    def faster(self, stamp_ns, now_s: float) -> bool:
        """Take the newest sample's stamp (ns) at steady time now_s (s); say if lockstep."""
        if stamp_ns is None:
            return self.ahead
        if self.since is None or stamp_ns < self.since[1]:   # the first, or a new run
            self.since = (now_s, stamp_ns)
        elif now_s - self.since[0] >= PACE_WINDOW_S:
            pace = (stamp_ns - self.since[1]) / 1e9 / (now_s - self.since[0])
            self.faster_windows = self.faster_windows + 1 if pace > FASTER_THAN_REAL_TIME else 0
            self.ahead = self.faster_windows >= FASTER_WINDOWS
            self.since = (now_s, stamp_ns)
        return self.ahead


def thin(samples: list, keep: int) -> list:
    """Return at most `keep` of samples, evenly spread, oldest first, the newest always."""
    if len(samples) <= keep:
        return samples
    step = len(samples) / keep
    return [samples[len(samples) - 1 - int(i * step)] for i in reversed(range(keep))]


class DdsSource:
    """
    The graph's topics from DDS: a best-effort reader of each topic a viewer needs.

    The readers live on a node no executor spins, so a sample wakes nobody: each batch
    takes what they hold (the newest READER_DEPTH).
    """

    def __init__(self, context):
        self.node = rclpy.create_node('foxglove_live_readers', context=context,
                                      start_parameter_services=False,
                                      parameter_overrides=NO_SIM_TIME)
        self.readers: dict = {}

    def follow(self, topics: set) -> None:
        """Read these topics from now on (best effort); stop reading the others."""
        for topic in VIEWED:
            if topic in topics and topic not in self.readers:
                self.readers[topic] = self.node.create_subscription(
                    VIEWED[topic], topic, lambda data: None, BEST_EFFORT, raw=True)
            elif topic not in topics and topic in self.readers:
                self.node.destroy_subscription(self.readers.pop(topic))

    def take(self) -> dict:
        """{topic: [CDR bytes]} of what arrived since the last take, oldest first."""
        return {topic: _take_all(reader) for topic, reader in self.readers.items()}

    def close(self) -> None:
        self.node.destroy_node()


class LogSource:
    """
    The graph's topics from the recorder's log as it grows (core/logs/tail).

    No writer of the graph delivers a sample to the view: on 2 cores a viewer of the robot
    cost lockstep 1.04x [1.03-1.06] with the view reading DDS, 0.99x [0.98-1.00] with it
    reading the log (docs: Logs). A sample comes once its chunk is written (0.14 s of a
    real-time run at 500 Hz). The recorder writes what it takes of one topic, then of the
    next (in lockstep up to 800 of each), so the stamped topics are handed out up to the
    newest stamp that each of them has reached: a sample's measured and true state go in
    the same batch. What grew while nobody watched is stale; a batch hands out at most
    READER_DEPTH of a topic, the newest, as a reader keeps them.
    """

    def __init__(self, path: str):
        self.tail = LogTail(path)
        self.held: dict = {}     # stamped topic -> [(stamp ns, CDR)] not handed out yet
        self.newest: dict = {}   # stamped topic -> its newest stamp read (ns)
        self.grown_s = 0.0       # steady time the log last grew (s)
        self.stale = False       # the log's growth up to now is not to be handed out

    def follow(self, topics: set) -> None:
        """Take these topics from the log's growth from now on."""
        if topics and not self.tail.topics:   # what grew while nobody watched is stale
            self.stale = True
            self.held, self.newest = {}, {}
        self.tail.topics = set(topics)
        self.held = {topic: self.held.get(topic, []) for topic in STAMPED if topic in topics}

    def take(self) -> dict:
        """{topic: [CDR bytes]} of the log's growth since the last take, oldest first."""
        arrived: dict = {topic: [] for topic in self.tail.topics}
        now = time.monotonic()
        if self.stale:
            self.tail.read()
            self.stale = False
        for topic, _, data in self.tail.read():
            self.grown_s = now
            if topic in self.held:
                stamp = leading_stamp(data)
                if stamp is None:   # too short to hold a stamp: no sample
                    continue
                self.held[topic].append((stamp, data))
                self.newest[topic] = stamp
            else:
                arrived[topic].append(data)
        # up to the stamp that every stamped topic read so far has reached; all of them once
        # the log has stopped growing (the run's end, or a topic that stopped)
        until = min((self.newest[topic] for topic in self.held if topic in self.newest),
                    default=None) if now - self.grown_s < RELEASE_S and not self.tail.ended \
            else None
        for topic, samples in self.held.items():
            cut = len(samples) if until is None else next(
                (k for k, (stamp, _) in enumerate(samples) if stamp > until), len(samples))
            cut = max(cut, len(samples) - HELD_SAMPLES)
            arrived[topic] = [data for _, data in samples[:cut]]
            del samples[:cut]
        return {topic: samples[-READER_DEPTH:] for topic, samples in arrived.items()}

    def close(self) -> None:
        self.tail.close()


def _take_all(reader) -> list:
    """Every sample a reader holds, oldest first, as bytes (rclpy's take, as its executor)."""
    samples = []
    with reader.handle:
        while True:
            taken = reader.handle.take_message(reader.msg_type, reader.raw)
            if taken is None:
                return samples
            samples.append(bytes(taken[0]))


def main(args=None):
    sys.exit(run(FoxgloveLiveNode, args))


if __name__ == '__main__':
    main()
