"""
trajectory: publishes the Bezier reference of joints 3..n on /fwfr/trajectory (latched).

At start it publishes the scenario's trajectory. Setting the parameter `goal_deg` (θ3..θn,
deg) at run time blends from the current reference (position, velocity and acceleration
continuous) to rest at the goal over `blend_duration` seconds, and publishes the new
definition; the controller switches to it at its next sample. The blend starts at the
node's ROS time, so the node needs use_sim_time:=true when the plant runs lockstep.
"""
from __future__ import annotations

import math
import sys

import numpy as np
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from ..core import contract as ifc
from ..core.control.bezier import blend_to_goal
from .common import FwfrNode, qos, run


def _check_blend(value):
    return None if isinstance(value, (int, float)) and math.isfinite(value) and value > 0 \
        else 'must be a finite number > 0 (s)'


# (name, default, description, check, changeable at run time)
PARAMETERS = [
    ('blend_duration', 2.0, 'duration of a blend to a new goal (s)', _check_blend, True),
    ('goal_deg', [0.0], 'set at run time: new rest goal of θ3..θn (deg)', None, True),
]


class TrajectoryNode(FwfrNode):
    def __init__(self, **node_options):
        super().__init__('trajectory', 'trajectory', extra_parameters=PARAMETERS,
                         needs_sim_time='a goal_deg change would be scheduled at a wall-clock '
                                        'time, far from the simulated time of the run',
                         **node_options)
        self.trajectory = self.scenario.trajectory
        self.blend_duration = float(self.node_parameters['blend_duration'])
        self.publisher = self.create_publisher(Float64MultiArray, ifc.TRAJECTORY,
                                               qos(ifc.TRAJECTORY))
        self.publish_trajectory()
        self.get_logger().info(f'published {len(self.trajectory.segments)} Bezier segments for '
                               f'{", ".join(ifc.reference_joint_names(self.n))}')

    def publish_trajectory(self):
        msg = Float64MultiArray()
        label, flat = ifc.pack_trajectory(self.trajectory, self.n)
        msg.layout.dim = [MultiArrayDimension(label=label, size=len(flat), stride=1)]
        msg.data = flat
        self.publisher.publish(msg)

    def live_checks(self):
        def goal(value):
            values = list(value) if value is not None else []
            if len(values) != self.n - 2 or not all(
                    isinstance(v, (int, float)) and math.isfinite(v) for v in values):
                return f'needs {self.n - 2} finite angles θ3..θ{self.n} in deg'
            return None
        return {'goal_deg': goal, 'blend_duration': _check_blend}

    def on_live_parameter(self, name, value):
        if name == 'blend_duration':
            self.blend_duration = float(value)
            return
        now = self.get_clock().now().nanoseconds / 1e9
        self.trajectory = blend_to_goal(self.trajectory, now, np.radians(list(value)),
                                        self.blend_duration)
        self.publish_trajectory()
        self.get_logger().info(f'new goal {list(value)} deg from t = {now:.3f} s')


def main(args=None):
    sys.exit(run(TrajectoryNode, args))


if __name__ == '__main__':
    main()
