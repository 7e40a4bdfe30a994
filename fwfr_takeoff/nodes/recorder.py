"""
recorder: every topic of the graph into one MCAP file, as rosbag2 would write it.

Messages are recorded exactly as DDS delivers them (raw subscriptions: no re-encoding),
with the node's clock as log time: sim time with use_sim_time (as in every
`fwfr-takeoff run` and the launch file), else the wall-clock receive time (then a warning
says so). Chunks are flushed to the OS as they are written, so after a SIGKILL the file is
readable up to its last complete chunk; SIGINT / SIGTERM close it properly (summary,
statistics, indexes).

Start it before the plant: the streams are volatile, so it records from the first sample
it is matched for. It offers /fwfr/recorder/ready once DDS has matched each of its readers
with a publisher, and a plant with wait_for_recorder starts only then. When the plant
publishes the end of its run (/fwfr/plant/run_end: N samples), the recorder keeps
listening until it holds the N samples of every per-sample stream (a recorder restarted
mid-run: those from its first sample on), or until nothing came for `drain_quiet` seconds
(a node died). It then publishes the run's sample count on /fwfr/recorder/progress (the
nodes with wait_for_recorder exit only then, so that no writer takes samples with it;
during the run it publishes its newest sample every 100, and a lockstep plant holds back
while it lags), closes the file and exits 0: `run` waits for that, so nothing the graph
published is lost to a stop signal.

Restarted during a run (by `run` with a new `output`, by the launch file's respawn with
`segment_after`), it writes the next segment of the log instead of replacing the first.
"""
from __future__ import annotations

import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String, UInt64

from ..core import contract as ifc
from ..core.logs import cdr
from ..core.logs.cdr_fixed import leading_stamp
from ..core.logs.recovery import missing_stamps, request_text, sample_stamp
from ..core.logs.robot_frames import TREES, write_robot_of_messages
from ..core.logs.runlog import PER_SAMPLE_TOPICS, open_run_log, segment_path
from .common import FwfrNode, NodeStartError, qos, run

MESSAGE_CLASSES = {'rosgraph_msgs/msg/Clock': ClockMsg, 'sensor_msgs/msg/JointState': JointState,
                   'std_msgs/msg/Float64MultiArray': Float64MultiArray,
                   'diagnostic_msgs/msg/DiagnosticArray': DiagnosticArray,
                   'std_msgs/msg/UInt64': UInt64, 'std_msgs/msg/String': String}
try:   # the robot's frames (/tf) a log holds: tf2_msgs where the ROS install has it
    from tf2_msgs.msg import TFMessage
    MESSAGE_CLASSES['tf2_msgs/msg/TFMessage'] = TFMessage
except ImportError:   # common_interfaces alone (the PyPI wheels) has no tf2_msgs
    pass


# the robot's frames are written every ROBOT_BATCH samples of a tree (2 s at 500 Hz, about
# 25 ms of the recorder's time), and the rest at the close: what it holds stays bounded
ROBOT_BATCH = 1000
ASK_EVERY_S = 0.5   # s: how often the recorder names what it misses once the run has ended


PARAMETERS = [
    ('output', '', 'MCAP file to write (its folder must exist)',
     lambda v: None if isinstance(v, str) and v else 'must be a file path'),
    ('source', 'graph', 'written into the log metadata (who produced the run)', None),
    ('segment_after', 0.0, 'restarted during a run: if `output` was written at or after this '
     'time (s since the epoch), write the next segment <stem>.<k>.mcap instead of replacing '
     'it (the launch file sets the launch time; 0 = always write `output`)',
     lambda v: None if isinstance(v, (int, float)) and v >= 0 else 'must be a number >= 0'),
    ('drain_quiet', 5.0, 'after the end of the run, with a stream still incomplete: close once '
     'no message came for this long (s; a sample missed is resent on the writer\'s next '
     'heartbeat, every 3 s)',
     lambda v: None if isinstance(v, (int, float)) and v > 0 else 'must be a number > 0'),
]


class RecorderNode(FwfrNode):
    def __init__(self, **node_options):
        super().__init__('recorder', 'recorder', extra_parameters=PARAMETERS,
                         needs_sim_time='log times are wall-clock receive times, so a replay '
                                        'paces the run by them', **node_options)
        path = segment_path(self.node_parameters['output'],
                            self.node_parameters['segment_after'])
        if not path.parent.is_dir():
            raise NodeStartError(f'recorder: output folder {path.parent} does not exist')
        # the log is open before the readers exist: a publisher that starts once it sees them
        # would otherwise fill their history while this node is not yet taking (the
        # schemas from rosbags' type store take 0.15-0.2 s)
        try:
            self.log = open_run_log(path, self.scenario, self.scenario.params['controller.mode'],
                                    self.node_parameters['source'], flush_chunks=True)
        except OSError as exc:
            raise NodeStartError(f'recorder: cannot write {path}: {exc.strerror}') from None
        self.count = 0
        self.per_topic = dict.fromkeys(ifc.TYPES, 0)
        self.expected_samples = None
        self.told_graph = False    # the graph was told that every stream is in
        # a later segment (a restart mid-run) counts the samples from its first one on; the
        # first segment waits for all
        self.later_segment = str(path) != str(self.node_parameters['output'])
        self.first_sample = None   # index of the first /joint_states of a later segment
        self.newest = {ifc.JOINT_STATES: -1, ifc.CLOCK: -1}   # newest stamp held (ns)
        # the stamps held of each per-sample stream: a sample sent again (on
        # /fwfr/recorder/missing) is written once; what is missing at the end is asked for
        self.stamps: dict = {topic: set() for topic in PER_SAMPLE_TOPICS}
        self.asked_at = None   # steady time of the last request (s)
        self.requests = 0
        self.last_message = time.monotonic()
        # the raw /joint_states and true states, with their log times: the robot's frames
        # (/tf) are computed from them in batches and at the close, not on their way
        self.angles: dict = {topic: [] for topic in TREES.values()}
        self.urdf = self.scenario.urdf()
        self.progress_pub = self.create_publisher(UInt64, ifc.RECORDER_PROGRESS,
                                                  qos(ifc.RECORDER_PROGRESS))
        self.missing_pub = self.create_publisher(String, ifc.RECORDER_MISSING,
                                                 qos(ifc.RECORDER_MISSING))
        self.streams = [
            self.create_subscription(MESSAGE_CLASSES[msgtype], topic,
                                     lambda data, topic=topic: self.on_message(topic, data),
                                     qos(topic), raw=True)
            for topic, msgtype in ifc.TYPES.items()]
        self.ready_timer = self.create_timer(0.05, self.announce_when_ready,
                                             clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f'recording {len(ifc.TYPES)} topics to {path}')

    def announce_when_ready(self):
        if not self.unmatched(readers=[(stream, 1) for stream in self.streams]):
            self.ready_pub = self.create_publisher(ClockMsg, ifc.RECORDER_READY, 1)
            self.ready_timer.cancel()
            self.get_logger().info('every topic has a matched publisher: ready')

    def on_message(self, topic: str, data: bytes):
        if topic == ifc.JOINT_STATES and self.first_sample is None and self.later_segment:
            try:
                self.first_sample = round(cdr.decode_joint_state(data)[0]
                                          / self.scenario.sample_period_ns)
            except cdr.CdrError:
                self.first_sample = 0
        if topic in self.stamps:
            stamp = sample_stamp(topic, data)
            if stamp is not None:
                if stamp in self.stamps[topic]:
                    return   # sent again (a lockstep resend, or asked for): held already
                self.stamps[topic].add(stamp)
        if topic in (ifc.JOINT_STATES, ifc.CLOCK):
            stamp = leading_stamp(data)
            if stamp is not None:
                self.newest[topic] = max(self.newest[topic], stamp)
        log_time = self.get_clock().now().nanoseconds
        self.log.write(topic, log_time, data)
        if topic in self.angles:   # for the robot's frames: a reference, no work now
            self.angles[topic].append((log_time, data))
            if len(self.angles[topic]) >= ROBOT_BATCH:
                self._write_robot()
        self.count += 1
        self.per_topic[topic] += 1
        held = self.per_topic[ifc.JOINT_STATES]
        if topic == ifc.JOINT_STATES and held % ifc.PROGRESS_EVERY == 0:
            self.progress_pub.publish(UInt64(data=(self.first_sample or 0) + held - 1))
        self.last_message = time.monotonic()

    def on_run_end(self, msg: UInt64):
        if self.expected_samples is None:
            self.expected_samples = int(msg.data)
            self.create_timer(0.05, self.drain, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def drain(self):
        # a recorder restarted during the run holds the samples from its first one on
        count, wanted = self.per_topic, self.expected_samples - (self.first_sample or 0)
        # /clock is shallow (it may miss some), but its newest is delivered: the log ends with
        # the /clock of its last sample, so that a replay with --clock runs to its end
        states_in = count[ifc.JOINT_STATES] >= wanted and \
            self.newest[ifc.CLOCK] >= self.newest[ifc.JOINT_STATES]
        answers_in = count[ifc.JOINT_COMMANDS] >= wanted and count[ifc.REFERENCE] >= wanted
        true_in = count[ifc.TRUE_STATE] >= wanted or self.count_publishers(ifc.TRUE_STATE) < 1
        # real time: one per period (the simulator never runs the last sample's); lockstep
        # sends none
        acted_in = count[ifc.ACTED] >= wanted - 1 or count[ifc.ACTED] == 0
        every_stream_in = states_in and answers_in and true_in and acted_in and \
            count[ifc.OBSERVER] >= wanted
        if not every_stream_in:
            self._ask_for_missing()
        # a sample a starved recorder missed is repaired on the writer's next heartbeat
        # (Fast DDS: every 3 s), so an incomplete log waits longer than that for it
        closing = every_stream_in or \
            time.monotonic() - self.last_message > self.node_parameters['drain_quiet']
        if (every_stream_in or closing) and not self.told_graph:
            # the graph's nodes wait for this before they exit (FwfrNode.recorder_has_run)
            self.told_graph = True
            self.progress_pub.publish(UInt64(data=self.expected_samples))
        if closing:
            self.done = True

    def _ask_for_missing(self) -> None:
        """Name the samples not held (each per-sample stream) to their writers, every 0.5 s."""
        now = time.monotonic()
        if self.asked_at is not None and now - self.asked_at < ASK_EVERY_S:
            return
        first = self.first_sample or 0
        period = self.scenario.sample_period_ns
        missing = {topic: missing_stamps(held, first, self.expected_samples, period)
                   for topic, held in self.stamps.items()
                   if held or self.count_publishers(topic)}
        if any(missing.values()):
            self.asked_at = now
            self.requests += 1
            self.missing_pub.publish(String(data=request_text(missing)))

    def shutdown_hook(self):
        # what this log holds against what the run published (report and run print it)
        run_samples = None if self.expected_samples is None else \
            self.expected_samples - (self.first_sample or 0)
        self.log.add_metadata({'run_samples': run_samples,
                               'held': dict(self.per_topic)})
        self._write_robot()
        self.log.close()
        print(f'[recorder] closed {self.log.path} with {self.count} messages', flush=True)

    def _write_robot(self) -> None:
        """Write the URDF and the links' frames of the samples held (core/logs/robot_frames)."""
        write_robot_of_messages(self.log, self.urdf, self.scenario.model.lengths, self.angles)
        for held in self.angles.values():
            held.clear()


def main(args=None):
    sys.exit(run(RecorderNode, args))


if __name__ == '__main__':
    main()
