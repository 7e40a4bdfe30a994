"""
recorder: every topic of the graph into one MCAP file, as rosbag2 would write it.

Messages are recorded exactly as DDS delivers them (raw subscriptions: no re-encoding),
with the node's clock as log time (sim time when `use_sim_time` is set, as in every
`fwfr-takeoff run`). Chunks are flushed to the OS as they are written, so after a SIGKILL
the file is readable up to its last complete chunk; SIGINT / SIGTERM close it properly
(summary, statistics, indexes).

When the plant's final /diagnostics arrives (it carries the last sample index k), the
recorder keeps listening until it holds the k+1 samples of /clock and /joint_states and
their k+1 commands and references; where commands are missing (real time), until nothing
came for `drain_quiet` seconds. It then closes the file and exits 0: `fwfr-takeoff run`
waits for that, so nothing the graph published is lost to a stop signal. (A wall-clock
quiet period alone is not enough: a starved process can wake up and see its timer before
the messages that queued meanwhile.)
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import rclpy

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ..core import contract as ifc
from ..core.logs import cdr
from ..core.logs.runlog import open_run_log
from .common import FwfrNode, NodeStartError, qos, run

MESSAGE_CLASSES = {'rosgraph_msgs/msg/Clock': ClockMsg, 'sensor_msgs/msg/JointState': JointState,
                   'std_msgs/msg/Float64MultiArray': Float64MultiArray,
                   'diagnostic_msgs/msg/DiagnosticArray': DiagnosticArray}


PARAMETERS = [
    ('output', '', 'MCAP file to write (its folder must exist)',
     lambda v: None if isinstance(v, str) and v else 'must be a file path'),
    ('source', 'graph', 'written into the log metadata (who produced the run)', None),
    ('drain_quiet', 0.5, 'after the plant\'s final diagnostics: close once no message came '
     'for this long (s)', lambda v: None if isinstance(v, (int, float)) and v > 0
     else 'must be a number > 0'),
]


class RecorderNode(FwfrNode):
    def __init__(self, **node_options):
        super().__init__('recorder', extra_parameters=PARAMETERS, **node_options)
        path = Path(self.node_parameters['output'])
        if not path.parent.is_dir():
            raise NodeStartError(f'recorder: output folder {path.parent} does not exist')
        try:
            self.log = open_run_log(path, self.scenario, self.scenario.params['controller.mode'],
                                    self.node_parameters['source'], flush_chunks=True)
        except OSError as exc:
            raise NodeStartError(f'recorder: cannot write {path}: {exc.strerror}') from None
        self.count = 0
        self.per_topic = dict.fromkeys(ifc.TYPES, 0)
        self.expected_samples = None
        self.last_message = time.monotonic()
        self.draining = False
        for topic, msgtype in ifc.TYPES.items():
            depth, reliable, latched = ifc.QOS[topic]
            self.create_subscription(MESSAGE_CLASSES[msgtype], topic,
                                     lambda data, topic=topic: self.on_message(topic, data),
                                     qos(topic), raw=True)
        self.ready_timer = self.create_timer(0.05, self.announce_when_ready,
                                             clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f'recording {len(ifc.TYPES)} topics to {path}')

    def announce_when_ready(self):
        if all(self.count_publishers(topic) >= 1 for topic in ifc.TYPES):
            self.ready_pub = self.create_publisher(ClockMsg, ifc.RECORDER_READY, 1)
            self.ready_timer.cancel()
            self.get_logger().info('every topic has a publisher: ready')

    def on_message(self, topic: str, data: bytes):
        self.log.write(topic, self.get_clock().now().nanoseconds, data)
        self.count += 1
        self.per_topic[topic] += 1
        self.last_message = time.monotonic()
        if topic == ifc.DIAGNOSTICS and not self.draining:
            for _, _, message, _, values in cdr.decode_diagnostic_array(data)[2]:
                if message in ifc.FINAL_DIAGNOSTICS:
                    self.draining = True
                    self.expected_samples = int(dict(values).get('sample', -1)) + 1
                    self.create_timer(0.05, self.drain,
                                      clock=Clock(clock_type=ClockType.STEADY_TIME))

    def drain(self):
        count, wanted = self.per_topic, self.expected_samples
        states_in = count[ifc.JOINT_STATES] >= wanted and count[ifc.CLOCK] >= wanted
        answers_in = count[ifc.JOINT_COMMANDS] >= wanted and count[ifc.REFERENCE] >= wanted
        quiet = time.monotonic() - self.last_message >= self.node_parameters['drain_quiet']
        if states_in and (answers_in or quiet):
            rclpy.try_shutdown()

    def shutdown_hook(self):
        self.log.close()
        print(f'[recorder] closed {self.log.path} with {self.count} messages', flush=True)


def main(args=None):
    sys.exit(run(RecorderNode, args))


if __name__ == '__main__':
    main()
