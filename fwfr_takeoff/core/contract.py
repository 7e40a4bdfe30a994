"""
The graph's contract: joint names, topics, message types, QoS and array layouts.

Every node, the offline simulator's log writer and the tests import these; nothing here
imports rclpy (the nodes turn `QOS` entries into rclpy profiles).
"""
from __future__ import annotations

from .control.bezier import PiecewiseBezier, TrajectoryError
from .control.observer import FIELDS as OBSERVER_FIELDS
from .logs.cdr_fixed import Float64ArrayLayout, JointStateLayout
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
# real time (the simulated plant's and the serial bridge's): per sample k, which answer acted
# over [t_k, t_k+1] (std_msgs/Float64MultiArray, ACTED_LAYOUT), so that an offline re-run
# applies each command on the period it acted on (core/sim/rerun.py `replay_acted`). In
# lockstep every answer acts over its own sample's period, and the topic is not offered.
ACTED = '/fwfr/plant/acted'
# published (latched) by the plant when its run ends: std_msgs/UInt64, the number of samples
# it published; every node of the graph exits on it (the recorder once it holds them all)
RUN_END = '/fwfr/plant/run_end'
# offered by the recorder once DDS has matched its reader of every topic of TYPES with a
# publisher (its own view of discovery: another node seeing the recorder does not mean the
# recorder sees it); a plant with wait_for_recorder starts only then
RECORDER_READY = '/fwfr/recorder/ready'
# published by the recorder (std_msgs/UInt64) every PROGRESS_EVERY /joint_states samples:
# the index of the newest sample it holds; a lockstep plant that waits for the recorder
# holds its next sample back while the recorder lags (not recorded itself)
RECORDER_PROGRESS = '/fwfr/recorder/progress'
PROGRESS_EVERY = 100
# published by the recorder (std_msgs/String, JSON {topic: [stamp ns, ...]}) once the run
# has ended, while a per-sample stream misses samples: their writers send them again from
# what they kept (core/logs/recovery.py; not recorded itself)
RECORDER_MISSING = '/fwfr/recorder/missing'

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
    ACTED: 'std_msgs/msg/Float64MultiArray',
    RUN_END: 'std_msgs/msg/UInt64',
}

# QoS per topic, writers and readers alike: (depth, reliable, transient_local).
# The streams of the loop are reliable (in lockstep a lost sample would stall it); the
# plant's are volatile, as ROS tools expect: `ros2 topic echo --once` gets the current
# sample, a late reader gets no backlog. Their history is deep because a reliable
# keep-last writer drops what a slow reader (the recorder) has not acknowledged once its
# history is full; the recorder is matched before the first sample (`run` and the launch
# file start it first and the plant waits for it), so it sees every sample from the
# start. /clock keeps the ROS depth of 10: a recorder lagging by more loses /clock samples
# (the time of every sample is in the /joint_states stamp), but with a deep /clock the
# plant's writer, like its other deep writers, took seconds to reach a recorder restarted
# after a SIGKILL (docs, Faults). Latched for a late joiner: the trajectory definition
# and the end of the run.
#
# The streams written by the observer and the controller keep their history for a reader
# that matches late (transient local). DDS matching is per endpoint and not symmetric: the
# recorder announced that each of its readers had matched a writer, but the observer's
# writer matched the recorder's reader only later, and a volatile writer never sends what
# it published before (a lockstep lqr run lost 8 observer estimates that way; the
# controller does not wait for the observer, so nothing held the run). The plant checks its
# own writers' matches before the first sample; nobody checks these writers, so every
# reader of them gets what it missed (a `ros2 topic echo` adapts to it and first prints
# up to its depth of past samples; `--qos-durability volatile` prints live ones only).
DEPTH = 2000
QOS = {
    CLOCK: (10, True, False),
    JOINT_STATES: (DEPTH, True, False),
    JOINT_COMMANDS: (DEPTH, True, True),
    OBSERVER: (DEPTH, True, True),
    TRAJECTORY: (1, True, True),
    REFERENCE: (DEPTH, True, True),
    DIAGNOSTICS: (100, True, False),
    TRUE_STATE: (DEPTH, True, False),
    ACTED: (DEPTH, True, False),
    RUN_END: (1, True, True),
    RECORDER_PROGRESS: (1, True, False),
    RECORDER_MISSING: (10, True, False),
}


def qos_yaml(topic: str) -> str:
    """offered_qos_profiles of the topic's writers, for the log's channel metadata."""
    return qos_profile_yaml(*QOS[topic])


# /fwfr/observer: ŷ, ŷ', ŷ'', ŷ''', ẑ, then the stamp of the /joint_states sample the
# estimate belongs to (sec, nanosec as exact float64 integers), so the controller pairs it
# with its sample by stamp, not by arrival order.
OBSERVER_LAYOUT = OBSERVER_FIELDS + ('stamp_sec', 'stamp_nanosec')
OBSERVER_LABEL = ','.join(OBSERVER_LAYOUT)
# /fwfr/plant/acted: the sample k (its stamp), the stamp of the sample whose answer acted
# over [t_k, t_k+1] (-1, -1: none, zero torque: no answer yet, timed out, disabled), and
# the Nucleo's cycle counter of sample k (its STATE's `sample`, PROTOCOL.md; -1 simulated).
# Stamps as exact float64 integers, as in /fwfr/observer.
ACTED_LAYOUT = ('stamp_sec', 'stamp_nanosec', 'answer_sec', 'answer_nanosec', 'nucleo_cycle')
ACTED_LABEL = ','.join(ACTED_LAYOUT)
NO_ANSWER = -1   # acted answer stamp of a period with zero torque
# /fwfr/trajectory: PiecewiseBezier.to_flat(); the label names the layout and the joints.
TRAJECTORY_LABEL_PREFIX = 'piecewise_bezier:joints,segments,[start,duration,degree,points]:'


def trajectory_label(n: int) -> str:
    return TRAJECTORY_LABEL_PREFIX + ','.join(reference_joint_names(n))


# The wire layouts of the control path (core/logs/cdr_fixed.py): what the nodes publish as
# raw CDR and read first; a message of another layout is decoded in full (core/logs/cdr.py)
OBSERVER_WIRE = Float64ArrayLayout(OBSERVER_LABEL, len(OBSERVER_LAYOUT))
ACTED_WIRE = Float64ArrayLayout(ACTED_LABEL, len(ACTED_LAYOUT))


def joint_states_layout(n: int) -> JointStateLayout:
    """/joint_states and /fwfr/plant/true_state: every joint, position, velocity, effort."""
    return JointStateLayout(joint_names(n), ('position', 'velocity', 'effort'))


def commands_layout(n: int) -> JointStateLayout:
    """/fwfr/joint_commands: the actuated joints, effort only."""
    return JointStateLayout(actuated_joint_names(n), ('effort',))


def reference_layout(n: int) -> JointStateLayout:
    """/fwfr/reference: joints 3..n, position q* and velocity q̇*."""
    return JointStateLayout(reference_joint_names(n), ('position', 'velocity'))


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


def pack_acted(stamp_ns: int, answer_ns: int, nucleo_cycle: int = -1) -> bytes:
    """CDR of /fwfr/plant/acted: over sample stamp_ns's period acted the answer to answer_ns."""
    answer = (NO_ANSWER, NO_ANSWER) if answer_ns == NO_ANSWER else split_stamp(answer_ns)
    return ACTED_WIRE.pack([float(x) for x in (*split_stamp(stamp_ns), *answer, nucleo_cycle)])


def unpack_acted(label: str, data) -> tuple:
    """(stamp_ns, answer_ns or NO_ANSWER, nucleo_cycle) of /fwfr/plant/acted; ContractError."""
    data = [int(x) for x in data]
    if label != ACTED_LABEL or len(data) != len(ACTED_LAYOUT):
        raise ContractError(f'{ACTED}: layout "{label}" with {len(data)} values does not '
                            f'match "{ACTED_LABEL}"')
    answer = NO_ANSWER if data[2] < 0 else data[2] * 1_000_000_000 + data[3]
    return data[0] * 1_000_000_000 + data[1], answer, data[4]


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


# A node prints this and its exit code on stderr before its DDS teardown; if the teardown
# hangs, a watchdog ends the process with status 1 and the launcher reads the code here
NODE_EXIT_MARK = '[fwfr] exit code '
