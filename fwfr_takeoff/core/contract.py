"""
The graph's contract: joint names, topics, message types, QoS and array layouts.

Every node, the offline simulator's log writer and the tests import these; nothing here
imports rclpy (the nodes turn `QOS` entries into rclpy profiles).
"""
from __future__ import annotations

from .control.bezier import PiecewiseBezier, TrajectoryError
from .control.observer import FIELDS as OBSERVER_FIELDS
from .logs.mcap_log import qos_profile_yaml


class ContractError(ValueError):
    """A message that does not follow the contract (layout, size, joints); says what is wrong."""


_ROLE_NAMES = ('ankle', 'knee', 'hip', 'shoulder', 'elbow')


def joint_names(n: int) -> list:
    """Joint names of an n-link chain: ankle (passive), knee, hip, shoulder, elbow, joint6..."""
    return [(_ROLE_NAMES[i] if i < len(_ROLE_NAMES) else f'joint{i + 1}') for i in range(n)]


def actuated_joint_names(n: int) -> list:
    return joint_names(n)[1:]


def reference_joint_names(n: int) -> list:
    """Joints driven by feedback linearization along the Bezier reference (3..n)."""
    return joint_names(n)[2:]


CLOCK = '/clock'
JOINT_STATES = '/joint_states'
JOINT_COMMANDS = '/fwfr/joint_commands'
OBSERVER = '/fwfr/observer'
TRAJECTORY = '/fwfr/trajectory'
REFERENCE = '/fwfr/reference'
DIAGNOSTICS = '/diagnostics'
# the simulated plant's true state (sensor_msgs/JointState: position, velocity and the
# torque that acted over the previous period): what the sensors could not see, for logs,
# metrics and the physical check; a hardware backend has no such topic
TRUE_STATE = '/fwfr/plant/true_state'
# offered by the recorder once it has discovered a publisher on every topic of TYPES (its
# own view of discovery: another node seeing the recorder does not mean the recorder sees
# it); a plant with wait_for_recorder starts only then
RECORDER_READY = '/fwfr/recorder/ready'
# written by `fwfr-takeoff rerun` beside the recorded topics
RERUN_COMMANDS = '/fwfr/rerun/joint_commands'
RERUN_OBSERVER = '/fwfr/rerun/observer'

TYPES = {
    CLOCK: 'rosgraph_msgs/msg/Clock',
    JOINT_STATES: 'sensor_msgs/msg/JointState',
    JOINT_COMMANDS: 'sensor_msgs/msg/JointState',
    OBSERVER: 'std_msgs/msg/Float64MultiArray',
    TRAJECTORY: 'std_msgs/msg/Float64MultiArray',
    REFERENCE: 'sensor_msgs/msg/JointState',
    DIAGNOSTICS: 'diagnostic_msgs/msg/DiagnosticArray',
    TRUE_STATE: 'sensor_msgs/msg/JointState',
}

# Writers' QoS per topic: (depth, reliable, transient_local). Control topics are reliable:
# in lockstep a lost sample would stall the loop. Writers keep a deep transient-local
# history: a reliable keep-last writer drops what a slow reader (the recorder) has not
# acknowledged once its history is full, and discovery can match the recorder only after
# the loop has started (seen with two graphs on two cores); a transient-local reader then
# still receives the history. Control-loop readers stay volatile (see READER_VOLATILE):
# the loop never has more than one sample in flight, and an old sample is of no use to it.
# The trajectory is latched for every reader.
DEPTH = 2000
QOS = {
    CLOCK: (DEPTH, True, True),
    JOINT_STATES: (DEPTH, True, True),
    JOINT_COMMANDS: (DEPTH, True, True),
    OBSERVER: (DEPTH, True, True),
    TRAJECTORY: (1, True, True),
    REFERENCE: (DEPTH, True, True),
    DIAGNOSTICS: (100, True, True),
    TRUE_STATE: (DEPTH, True, True),
}
READER_VOLATILE = frozenset(t for t in QOS if t != TRAJECTORY)
# The plant's last /diagnostics message of a run has one of these as its message.
FINAL_DIAGNOSTICS = ('completed', 'FELL', 'stalled')


def qos_yaml(topic: str) -> str:
    return qos_profile_yaml(*QOS[topic])


# /fwfr/observer: ŷ, ŷ', ŷ'', ŷ''', ẑ, then the stamp of the /joint_states sample the
# estimate belongs to (sec, nanosec as exact float64 integers), so the controller pairs it
# with its sample by stamp, not by arrival order.
OBSERVER_LAYOUT = OBSERVER_FIELDS + ('stamp_sec', 'stamp_nanosec')
OBSERVER_LABEL = ','.join(OBSERVER_LAYOUT)
# /fwfr/trajectory: PiecewiseBezier.to_flat(); the label names the layout and the joints.
TRAJECTORY_LABEL_PREFIX = 'piecewise_bezier:joints,segments,[start,duration,degree,points]:'


def trajectory_label(n: int) -> str:
    return TRAJECTORY_LABEL_PREFIX + ','.join(reference_joint_names(n))


def pack_observer(stamp_ns: int, estimate) -> tuple:
    """(label, data) of /fwfr/observer for the estimate (5 values) of the sample stamp_ns."""
    return OBSERVER_LABEL, [float(x) for x in estimate] + [float(x) for x in
                                                           split_stamp(stamp_ns)]


def unpack_observer(label: str, data) -> tuple:
    """(stamp_ns, estimate) of a /fwfr/observer message; ContractError if it does not fit."""
    data = list(data)
    if label != OBSERVER_LABEL or len(data) != len(OBSERVER_LAYOUT):
        raise ContractError(f'{OBSERVER}: layout "{label}" with {len(data)} values does not '
                            f'match "{OBSERVER_LABEL}"')
    return int(data[5]) * 1_000_000_000 + int(data[6]), data[:5]


def pack_trajectory(trajectory: PiecewiseBezier, n: int) -> tuple:
    """(label, data) of /fwfr/trajectory for the reference of joints 3..n."""
    return trajectory_label(n), trajectory.to_flat()


def unpack_trajectory(label: str, data, n: int) -> PiecewiseBezier:
    """Return the trajectory of a /fwfr/trajectory message; ContractError if it does not fit."""
    if label != trajectory_label(n):
        raise ContractError(f'{TRAJECTORY}: layout "{label}" does not match '
                            f'"{trajectory_label(n)}"')
    try:
        trajectory = PiecewiseBezier.from_flat(data)
    except TrajectoryError as exc:
        raise ContractError(f'{TRAJECTORY}: {exc}') from None
    if trajectory.joints != n - 2:
        raise ContractError(f'{TRAJECTORY}: {trajectory.joints} joints, the chain drives {n - 2}')
    return trajectory


def split_stamp(stamp_ns: int):
    return divmod(int(stamp_ns), 1_000_000_000)


def seconds(stamp_ns: int) -> float:
    """Sample time in s from integer ns: the one conversion every node and the simulator use."""
    return stamp_ns / 1e9
