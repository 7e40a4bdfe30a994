"""
gpi_observer: /joint_states -> /fwfr/observer (ŷ, ŷ', ŷ'', ŷ''', ẑ, stamp of the sample).

Event-driven: one estimate per /joint_states sample, using that sample's effort (the knee
torque applied over the previous period). A repeated stamp gets the cached answer again
(the lockstep plant re-sends a sample when its command is overdue); an older stamp is
ignored.
"""
from __future__ import annotations

import sys

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ..core import contract as ifc
from ..core.sim.loop import ObserverStage
from .common import FwfrNode, qos, run


class GpiObserverNode(FwfrNode):
    def __init__(self, **node_options):
        super().__init__('gpi_observer', 'observer', **node_options)
        self.stage = ObserverStage(self.scenario)
        self.publisher = self.create_publisher(Float64MultiArray, ifc.OBSERVER,
                                               qos(ifc.OBSERVER))
        self.create_subscription(JointState, ifc.JOINT_STATES, self.on_joint_states,
                                 qos(ifc.JOINT_STATES), raw=True)
        self.state_layout = ifc.joint_states_layout(self.n)
        self.last_stamp = -1
        self.period_ns = self.scenario.sample_period_ns
        self.last_message = None
        self.samples_handled = 0
        self.get_logger().info(f'waiting for {ifc.JOINT_STATES} ({self.scenario.name}, '
                               f'K0 = {self.scenario.linearization.k0:+.6g})')

    def on_joint_states(self, data: bytes):
        decoded = self.read_joint_state(ifc.JOINT_STATES, data, self.state_layout)
        if decoded is None:
            return
        stamp, names, position, _, effort = decoded
        self.trace('take', stamp)
        if stamp == self.last_stamp:
            self.publisher.publish(self.last_message)
            return
        if stamp < self.last_stamp:
            return
        if not self.check_joint_names(ifc.JOINT_STATES, names, self.joint_names):
            return
        if len(position) != self.n or len(effort) != self.n:
            self.get_logger().error(f'{ifc.JOINT_STATES}: {len(position)} positions and '
                                    f'{len(effort)} efforts for {self.n} joints; ignored')
            return
        # samples lost on the way (a bridge's dropped frames) are predicted over
        steps = 1 if self.last_stamp < 0 else max(1, round((stamp - self.last_stamp)
                                                           / self.period_ns))
        state = self.stage.process(np.array([position]), np.array([effort[1]]), steps)[0]
        out = ifc.OBSERVER_WIRE.pack(ifc.pack_observer(stamp, state)[1])
        self.last_stamp, self.last_message = stamp, out
        self.trace('publish', stamp)
        self.publish_kept(self.publisher, stamp, out)
        self.samples_handled += 1


def main(args=None):
    sys.exit(run(GpiObserverNode, args))


if __name__ == '__main__':
    main()
