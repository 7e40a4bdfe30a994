"""
replay: republish the topics of an MCAP log with their recorded timing.

The bytes go out as they were recorded (serialized publishing, no re-encoding), on
publishers whose QoS is the recorded `offered_qos_profiles` (reliability, durability,
depth). `rate` scales time (2 = twice as fast), `start_offset` skips the first seconds,
`loop` starts over at the end, `topics` selects topics (empty: all), `publish_clock`
adds /clock with the log time when the log has no /clock of its own (or it is not
selected). Publishing runs on its own loop with precise sleeps: it needs no executor.
"""
from __future__ import annotations

import math
import signal
import sys
import time

import rclpy
import yaml
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg

from ..core import contract as ifc
from ..core.logs.mcap_log import LogError, read_log
from .common import NodeStartError, to_time
from .recorder import MESSAGE_CLASSES


def recorded_qos(text: str) -> QoSProfile:
    """Return the QoS of the first offered profile in rosbag2 YAML (names or integers)."""
    try:
        profile = (yaml.safe_load(text) or [{}])[0]
    except (yaml.YAMLError, IndexError, TypeError):
        profile = {}
    reliability = profile.get('reliability', 'reliable')
    durability = profile.get('durability', 'volatile')
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=max(int(profile.get('depth', 10) or 10), 1),
        reliability=ReliabilityPolicy.BEST_EFFORT if reliability in ('best_effort', 2)
        else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if durability in ('transient_local', 1)
        else DurabilityPolicy.VOLATILE)


class ReplayNode(Node):
    def __init__(self, **node_options):
        super().__init__('replay', **node_options)

        def declare(name, default, text):
            return self.declare_parameter(
                name, default, ParameterDescriptor(description=text, dynamic_typing=True)).value
        path = declare('log', '', 'MCAP log to replay')
        self.rate = declare('rate', 1.0, 'time scale: 2.0 plays twice as fast')
        self.start_offset = declare('start_offset', 0.0, 'skip this many seconds of the log')
        self.loop = declare('loop', False, 'start over at the end')
        topics = declare('topics', [''], 'topics to replay (empty: all)')
        self.publish_clock = declare('publish_clock', False, 'publish /clock from the log time')
        self.wait_subscribers = declare('wait_for_subscribers', 0,
                                        'wait until a replayed topic has this many subscribers')
        if not isinstance(self.rate, (int, float)) or not self.rate > 0 \
                or not math.isfinite(self.rate):
            raise NodeStartError(f'replay: parameter rate must be > 0, got {self.rate!r}')
        if not isinstance(self.start_offset, (int, float)) or self.start_offset < 0:
            raise NodeStartError(f'replay: start_offset must be >= 0 s, got {self.start_offset!r}')
        if not path:
            raise NodeStartError('replay: parameter log (an MCAP file) is required')
        try:
            log = read_log(path)
        except LogError as exc:
            raise NodeStartError(f'replay: {exc}') from None
        chosen = [t for t in (topics or []) if t]
        selected = chosen or list(log.messages)
        unknown = [t for t in selected if t not in log.messages]
        if unknown:
            raise NodeStartError(f"replay: {path} has no topic {', '.join(unknown)} "
                                 f"(it has {', '.join(log.messages)})")
        without_class = [t for t in selected if log.types[t] not in MESSAGE_CLASSES]
        if chosen and without_class:
            raise NodeStartError(f'replay: no message class for {log.types[without_class[0]]} '
                                 f'({without_class[0]}) in this ROS install')
        if without_class:   # /tf: tf2_msgs is not in common_interfaces
            self.get_logger().warning(
                'not replayed (no message class in this ROS install): ' + ', '.join(
                    f'{t} ({log.types[t]})' for t in without_class))
            selected = [t for t in selected if t not in without_class]
        self.publishers_ = {}
        for topic in selected:
            cls = MESSAGE_CLASSES[log.types[topic]]
            self.publishers_[topic] = self.create_publisher(cls, topic,
                                                            recorded_qos(log.qos.get(topic)))
        self.clock_pub = None
        if self.publish_clock and ifc.CLOCK not in self.publishers_:
            self.clock_pub = self.create_publisher(ClockMsg, ifc.CLOCK, 10)
        self.messages = sorted((t, topic, data) for topic in selected
                               for t, data in log.messages[topic])
        if not self.messages:
            raise NodeStartError(f'replay: {path} has no messages on the selected topics')
        first = self.messages[0][0] + int(self.start_offset * 1e9)
        self.messages = [m for m in self.messages if m[0] >= first]
        self.truncated = log.truncated
        self.get_logger().info(
            f'replaying {len(self.messages)} messages on {len(selected)} topics from {path} '
            f'at rate {self.rate}' + (' (truncated log: up to its end)' if log.truncated else ''))

    def wait(self):
        if self.wait_subscribers <= 0:
            return
        deadline = time.monotonic() + 30
        while rclpy.ok() and time.monotonic() < deadline and max(
                p.get_subscription_count() for p in self.publishers_.values()) \
                < self.wait_subscribers:
            time.sleep(0.01)
        time.sleep(0.5)   # a writer can see a reader before the reader has matched it

    def play(self) -> int:
        self.wait()
        while rclpy.ok():
            start_wall = time.monotonic()
            start_log = self.messages[0][0]
            for log_time, topic, data in self.messages:
                due = start_wall + (log_time - start_log) / 1e9 / self.rate
                while True:
                    remaining = due - time.monotonic()
                    if remaining <= 0 or not rclpy.ok():
                        break
                    time.sleep(min(remaining, 0.05) if remaining > 0.002 else 0)
                if not rclpy.ok():
                    return 0
                if self.clock_pub is not None:
                    self.clock_pub.publish(ClockMsg(clock=to_time(log_time)))
                self.publishers_[topic].publish(data)
            if not self.loop:
                return 0
        return 0


def main(args=None):
    rclpy.init(args=sys.argv if args is None else args)
    signal.signal(signal.SIGTERM, lambda *_: rclpy.try_shutdown())
    code, node = 0, None
    try:
        node = ReplayNode()
        code = node.play()
        time.sleep(0.2)   # let reliable writers deliver the last messages
    except NodeStartError as exc:
        print(f'[ERROR] {exc}', file=sys.stderr)
        code = 2
    except KeyboardInterrupt:
        code = 0
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    sys.exit(code)


if __name__ == '__main__':
    main()
