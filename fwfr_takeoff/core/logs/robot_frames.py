"""
The robot in a log: its URDF on /robot_description and its links' frames on /tf.

Written once a run's states are in (the recorder at its close, the offline simulator, and
`fwfr-takeoff repair` for a log without them), from the angles the log holds, so the
control path carries nothing more. Two frame trees hang from the URDF's `base_link` (the
branch): `measured/link1...` from /joint_states and `true/link1...` from the simulated
plant's true state, so that a viewer shows both side by side (a URDF layer per tree, its
frame prefix `measured/` or `true/`). The fixed `tip` frame of each tree is on /tf_static.

Frames as in dynamics/urdf.py: the model's plane is the URDF's x-z plane, joint i turns
its link by θi about -y, each link's child joint sits at its length along x.
"""
from __future__ import annotations

import numpy as np

from .. import contract as ifc
from . import cdr
from .cdr_fixed import JointStateLayout
from .mcap_log import qos_profile_yaml

ROBOT_DESCRIPTION = '/robot_description'
TF = '/tf'
TF_STATIC = '/tf_static'
TREES = {'measured/': ifc.JOINT_STATES, 'true/': ifc.TRUE_STATE}   # prefix: the angles' topic


def joint_transforms(lengths, q, prefix: str) -> list:
    """
    Return [(parent, child, translations (samples, 3), quaternions (samples, 4))].

    lengths (n,) m; q (samples, n) rad: each joint's frame from its parent's, the rotation
    about -y by θi as a quaternion (x, y, z, w).
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    samples, n = q.shape
    out = []
    for i in range(n):
        translation = np.zeros((samples, 3))
        if i:
            translation[:, 0] = lengths[i - 1]
        rotation = np.zeros((samples, 4))
        rotation[:, 1] = -np.sin(q[:, i] / 2)
        rotation[:, 3] = np.cos(q[:, i] / 2)
        out.append(('base_link' if i == 0 else f'{prefix}link{i}', f'{prefix}link{i + 1}',
                    translation, rotation))
    return out


def tip_transform(lengths, prefix: str) -> tuple:
    """Return the fixed (parent, child, translation, quaternion) of the tip frame."""
    n = len(lengths)
    return f'{prefix}link{n}', f'{prefix}tip', (float(lengths[-1]), 0.0, 0.0), (0, 0, 0, 1.0)


def write_robot(log, urdf: str, lengths, trees: dict, first_ns: int) -> int:
    """
    Write /robot_description, /tf_static and /tf into an open LogWriter; return /tf count.

    trees: {prefix: (stamps_ns (samples,), log_times_ns (samples,), q (samples, n))}; each
    sample's transforms go at its log time, the description and the static frames at
    first_ns (latched: a viewer that opens the log anywhere has them) by the first call
    only: a long run is written in batches.
    """
    if not log.has_topic(ROBOT_DESCRIPTION):
        log.add_topic(ROBOT_DESCRIPTION, 'std_msgs/msg/String',
                      qos_profile_yaml(depth=1, transient_local=True))
        log.add_topic(TF_STATIC, 'tf2_msgs/msg/TFMessage',
                      qos_profile_yaml(depth=1, transient_local=True))
        log.add_topic(TF, 'tf2_msgs/msg/TFMessage', qos_profile_yaml(depth=100))
        log.write(ROBOT_DESCRIPTION, first_ns, cdr.encode_string(urdf))
        statics = [tip_transform(lengths, prefix) for prefix in trees]
        log.write(TF_STATIC, first_ns,
                  cdr.encode_tf([(first_ns, *static) for static in statics]))
    written = 0
    for prefix, (stamps, log_times, q) in trees.items():
        frames = joint_transforms(lengths, q, prefix)
        packer = cdr.TfPacker([(parent, child) for parent, child, _, _ in frames])
        translations = np.stack([t for _, _, t, _ in frames], axis=1)   # (samples, n, 3)
        rotations = np.stack([r for _, _, _, r in frames], axis=1)
        for log_time, data in zip(log_times, packer.pack_many(stamps, translations, rotations)):
            log.write(TF, int(log_time), data)
            written += 1
    return written


def write_robot_of_messages(log, urdf: str, lengths, held: dict) -> int:
    """
    Write the robot (write_robot) from the raw messages of its trees' topics.

    held: {topic: [(log_time_ns, CDR bytes)]} with /joint_states and the true state, as
    the recorder received them or a log holds them; a message of another layout than the
    graph's (not its joints) is left out. Return the /tf count (0: no angles, nothing
    written).
    """
    layout = JointStateLayout(ifc.joint_names(len(lengths)), ('position', 'velocity', 'effort'))
    trees: dict = {}
    for prefix, topic in TREES.items():
        log_times, stamps, angles = [], [], []
        for log_time, data in held.get(topic, ()):
            unpacked = layout.unpack(data)
            if unpacked is not None:
                log_times.append(log_time)
                stamps.append(unpacked[0])
                angles.append(unpacked[1][0])
        if stamps:
            trees[prefix] = (np.array(stamps, dtype=np.int64),
                             np.array(log_times, dtype=np.int64), np.array(angles))
    if not trees:
        return 0
    first = min(int(log_times[0]) for _, log_times, _ in trees.values())
    return write_robot(log, urdf, lengths, trees, first)
