"""
controller: the cascade (ADRC / LQR / none on the knee, feedback linearization on 3..n).

Subscribes /joint_states, /fwfr/observer (paired by the stamp it carries) and
/fwfr/trajectory; publishes /fwfr/joint_commands (stamped with the sample it answers,
effort = torque reference Γ2..Γn) and /fwfr/reference (q*, q̇* actually used).
Event-driven: it computes when a sample's state (and, for adrc, its estimate) is in. It
offers /fwfr/joint_commands only once it has a trajectory (and, for adrc, an observer to
listen to), so a lockstep plant never starts before the controller can answer.
"""
from __future__ import annotations

import sys

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ..core import contract as ifc
from ..core.logs import cdr
from ..core.sim.loop import ControllerStage
from .common import STEADY, FwfrNode, qos, run


class ControllerNode(FwfrNode):
    def __init__(self, **node_options):
        super().__init__('controller', 'controller', **node_options)
        # the compiled code of its samples (numba, about a second of CPU) is loaded last,
        # while DDS discovers the endpoints created before it in its own threads
        self.stage = ControllerStage(self.scenario, load_kernels=False)
        self.stage.reset(1)
        self.mode = self.stage.controller.mode
        self.actuated = ifc.actuated_joint_names(self.n)
        self.referenced = ifc.reference_joint_names(self.n)
        self.states, self.estimates, self.answers = {}, {}, {}
        self.trajectory_received = False
        self.command_pub = None
        self.samples_handled = 0
        self.reference_pub = self.create_publisher(JointState, ifc.REFERENCE,
                                                   qos(ifc.REFERENCE))
        self.state_layout = ifc.joint_states_layout(self.n)
        self.command_layout = ifc.commands_layout(self.n)
        self.reference_layout = ifc.reference_layout(self.n)
        self.state_sub = self.create_subscription(JointState, ifc.JOINT_STATES,
                                                  self.on_joint_states,
                                                  qos(ifc.JOINT_STATES), raw=True)
        self.create_subscription(Float64MultiArray, ifc.TRAJECTORY, self.on_trajectory,
                                 qos(ifc.TRAJECTORY))
        if self.stage.needs_observer:
            self.create_subscription(Float64MultiArray, ifc.OBSERVER, self.on_observer,
                                     qos(ifc.OBSERVER), raw=True)
        self.ready_timer = self.create_timer(0.05, self.offer_commands, clock=STEADY)
        self.stage.load_kernels()
        self.get_logger().info(f'mode {self.mode}: waiting for {ifc.TRAJECTORY}'
                               + (f' and {ifc.OBSERVER}' if self.stage.needs_observer else ''))

    def offer_commands(self):
        if not self.trajectory_received:
            return
        if self.stage.needs_observer and self.count_publishers(ifc.OBSERVER) < 1:
            return
        # matched by DDS on this side too: a reliable reader drops what a writer it has not
        # yet matched sends, and the plant starts once it sees this node's publisher
        if self.unmatched(readers=[(self.state_sub, 1)]):
            return
        self.command_pub = self.create_publisher(JointState, ifc.JOINT_COMMANDS,
                                                 qos(ifc.JOINT_COMMANDS))
        self.ready_timer.cancel()
        self.get_logger().info(f'ready: answering {ifc.JOINT_STATES} on {ifc.JOINT_COMMANDS}')

    def on_trajectory(self, msg: Float64MultiArray):
        label = msg.layout.dim[0].label if msg.layout.dim else ''
        try:
            self.stage.trajectory = ifc.unpack_trajectory(label, msg.data, self.n)
        except ifc.ContractError as exc:
            self.get_logger().error(f'{exc}; ignored')
            return
        self.trajectory_received = True

    def on_observer(self, data: bytes):
        values = ifc.OBSERVER_WIRE.unpack(data)
        try:
            if values is None:   # not the graph's own layout: decode it in full
                dims, _, values = cdr.decode_float64_array(data)
                label = dims[0][0] if dims else ''
            else:
                label = ifc.OBSERVER_LABEL
            stamp, estimate = ifc.unpack_observer(label, values)
        except (ifc.ContractError, cdr.CdrError) as exc:
            self.get_logger().error(f'{ifc.OBSERVER}: {exc}; ignored')
            return
        self.trace('take_estimate', stamp)
        self.estimates[stamp] = estimate
        self.try_answer(stamp)

    def on_joint_states(self, data: bytes):
        decoded = self.read_joint_state(ifc.JOINT_STATES, data, self.state_layout)
        if decoded is None:
            return
        stamp, names, position, velocity, effort = decoded
        self.trace('take_state', stamp)
        if not self.check_joint_names(ifc.JOINT_STATES, names, self.joint_names):
            return
        if len(position) != self.n or len(velocity) != self.n:
            self.get_logger().error(f'{ifc.JOINT_STATES}: needs {self.n} positions and '
                                    f'velocities; ignored')
            return
        if len(effort) != self.n:
            self.get_logger().error(f'{ifc.JOINT_STATES}: needs {self.n} efforts; ignored')
            return
        self.states[stamp] = (position, velocity, effort[1])
        self.try_answer(stamp)

    def try_answer(self, stamp: int):
        if self.command_pub is None or stamp not in self.states:
            return
        if stamp in self.answers:
            self.publish(stamp, *self.answers[stamp])
            return
        if self.stage.needs_observer and stamp not in self.estimates:
            return
        q, dq, effort_knee = self.states[stamp]
        estimate = self.estimates.get(stamp)
        commanded, _, derivatives = self.stage.process(
            ifc.seconds(stamp), np.array([q]), np.array([dq]), np.array([effort_knee]),
            None if estimate is None else np.array([estimate]))
        self.answers = {stamp: (commanded[0], derivatives[0], derivatives[1])}
        self.samples_handled += 1
        for table in (self.states, self.estimates):
            for old in [s for s in table if s < stamp]:
                del table[old]
        self.publish(stamp, *self.answers[stamp])

    def publish(self, stamp, commanded, q_ref, dq_ref):
        """Publish the command first (the plant waits for it), then the reference used."""
        self.trace('publish', stamp)
        self.publish_kept(self.command_pub, stamp, self.command_layout.pack(stamp, commanded))
        self.publish_kept(self.reference_pub, stamp,
                          self.reference_layout.pack(stamp, q_ref, dq_ref))


def main(args=None):
    sys.exit(run(ControllerNode, args))


if __name__ == '__main__':
    main()
