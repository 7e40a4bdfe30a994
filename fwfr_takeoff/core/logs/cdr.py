"""
CDR (de)serialization and ros2msg schemas of the graph's message types, by `rosbags`.

The bytes are what a DDS raw subscription delivers (little-endian CDR with its 4-byte
encapsulation header, no trailing padding: `rclpy.serialize_message` adds 4 bytes that
strict readers refuse); the schema texts are what rosbag2 writes into an MCAP file. Both
come from rosbags' ROS 2 Jazzy type store, a well-kept library also used to read our logs
in the tests, so this module only adapts its message objects to plain values.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np


@lru_cache(maxsize=None)
def _store():
    """Return rosbags' Jazzy type store, built at its first use (0.1 s; not every node uses it)."""
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def _type(name: str):
    return _store().types[name]


_JOINT_STATE = 'sensor_msgs/msg/JointState'
_ARRAY = 'std_msgs/msg/Float64MultiArray'
_CLOCK = 'rosgraph_msgs/msg/Clock'
_DIAGNOSTICS = 'diagnostic_msgs/msg/DiagnosticArray'
_UINT64 = 'std_msgs/msg/UInt64'
_STRING = 'std_msgs/msg/String'
_TF = 'tf2_msgs/msg/TFMessage'
TYPES = (_JOINT_STATE, _ARRAY, _CLOCK, _DIAGNOSTICS, _UINT64, _STRING, _TF)


class CdrError(ValueError):
    """Bytes that are not a valid message of the expected type."""


@lru_cache(maxsize=None)
def schema(msgtype: str) -> str:
    """Return the ros2msg schema text of a message type, with its dependencies."""
    return _store().generate_msgdef(msgtype, ros_version=2)[0]


def _decode(data: bytes, msgtype: str):
    try:
        return _store().deserialize_cdr(bytes(data), msgtype)
    except Exception as exc:   # rosbags raises several kinds for malformed bytes
        raise CdrError(f'not a valid {msgtype}: {exc}') from None


def _stamp(stamp_ns: int):
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return _type('builtin_interfaces/msg/Time')(sec=sec, nanosec=nanosec)


def _header(stamp_ns: int, frame_id: str = ''):
    return _type('std_msgs/msg/Header')(stamp=_stamp(stamp_ns), frame_id=frame_id)


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def encode_joint_state(stamp_ns, names, position=(), velocity=(), effort=(), frame_id=''):
    msg = _type(_JOINT_STATE)(header=_header(stamp_ns, frame_id), name=list(names),
                              position=np.asarray(position, dtype=np.float64),
                              velocity=np.asarray(velocity, dtype=np.float64),
                              effort=np.asarray(effort, dtype=np.float64))
    return bytes(_store().serialize_cdr(msg, _JOINT_STATE))


def decode_joint_state(data: bytes):
    """-> (stamp_ns, frame_id, names, position, velocity, effort) as lists."""
    msg = _decode(data, _JOINT_STATE)
    return (_ns(msg.header.stamp), msg.header.frame_id, list(msg.name), msg.position.tolist(),
            msg.velocity.tolist(), msg.effort.tolist())


def encode_float64_array(data, dims=(), data_offset=0):
    layout = _type('std_msgs/msg/MultiArrayLayout')(
        dim=[_type('std_msgs/msg/MultiArrayDimension')(label=label, size=size, stride=stride)
             for label, size, stride in dims], data_offset=data_offset)
    msg = _type(_ARRAY)(layout=layout, data=np.asarray(data, dtype=np.float64))
    return bytes(_store().serialize_cdr(msg, _ARRAY))


def decode_float64_array(data: bytes):
    """-> (dims [(label, size, stride)], data_offset, data)."""
    msg = _decode(data, _ARRAY)
    return ([(d.label, d.size, d.stride) for d in msg.layout.dim], msg.layout.data_offset,
            msg.data.tolist())


def encode_clock(stamp_ns):
    return bytes(_store().serialize_cdr(_type(_CLOCK)(clock=_stamp(stamp_ns)), _CLOCK))


def decode_clock(data: bytes) -> int:
    return _ns(_decode(data, _CLOCK).clock)


def encode_uint64(value: int):
    return bytes(_store().serialize_cdr(_type(_UINT64)(data=int(value)), _UINT64))


def decode_uint64(data: bytes) -> int:
    return int(_decode(data, _UINT64).data)


def encode_diagnostic_array(stamp_ns, statuses, frame_id=''):
    """statuses: [(level, name, message, hardware_id, [(key, value), ...]), ...]."""
    status = [_type('diagnostic_msgs/msg/DiagnosticStatus')(
        level=level, name=name, message=message, hardware_id=hardware_id,
        values=[_type('diagnostic_msgs/msg/KeyValue')(key=k, value=v) for k, v in values])
        for level, name, message, hardware_id, values in statuses]
    msg = _type(_DIAGNOSTICS)(header=_header(stamp_ns, frame_id), status=status)
    return bytes(_store().serialize_cdr(msg, _DIAGNOSTICS))


def decode_diagnostic_array(data: bytes):
    """-> (stamp_ns, frame_id, [(level, name, message, hardware_id, [(key, value)])])."""
    msg = _decode(data, _DIAGNOSTICS)
    return (_ns(msg.header.stamp), msg.header.frame_id,
            [(s.level, s.name, s.message, s.hardware_id, [(v.key, v.value) for v in s.values])
             for s in msg.status])


def encode_string(text: str):
    return bytes(_store().serialize_cdr(_type(_STRING)(data=text), _STRING))


def encode_tf(transforms):
    """Encode [(stamp_ns, parent, child, (x, y, z) m, (qx, qy, qz, qw))] as a TFMessage."""
    vector, quaternion = _type('geometry_msgs/msg/Vector3'), _type('geometry_msgs/msg/Quaternion')
    stamped, transform = _type('geometry_msgs/msg/TransformStamped'), \
        _type('geometry_msgs/msg/Transform')
    msg = _type(_TF)(transforms=[stamped(
        header=_header(stamp, parent), child_frame_id=child,
        transform=transform(translation=vector(x=float(t[0]), y=float(t[1]), z=float(t[2])),
                            rotation=quaternion(x=float(r[0]), y=float(r[1]), z=float(r[2]),
                                                w=float(r[3]))))
        for stamp, parent, child, t, r in transforms])
    return bytes(_store().serialize_cdr(msg, _TF))


class TfPacker:
    """
    TFMessages of fixed frames, packed into a template rosbags serialized once.

    A log's /tf holds one message per sample and tree; rosbags took 0.11 ms to serialize
    each (7 s for a minute's two trees at 500 Hz). The bytes of a TFMessage whose frame
    names stay the same differ only in the stamps and the numbers, so the template is made
    with a distinct sentinel in every such field, each found once in its bytes, and every
    message is the template with the fields packed in (the same bytes: tested).
    """

    def __init__(self, frames):
        import struct
        double, uint = struct.Struct('<d'), struct.Struct('<I')
        sentinel = [(1000.0 + 7 * j) for j in range(7 * len(frames))]
        stamps = [(0x7A000000 + j, 0x3B000000 + j) for j in range(len(frames))]
        template = encode_tf([
            (stamps[i][0] * 1_000_000_000 + stamps[i][1], parent, child,
             sentinel[7 * i:7 * i + 3], sentinel[7 * i + 3:7 * i + 7])
            for i, (parent, child) in enumerate(frames)])
        self._template = template

        def offset(packed: bytes) -> int:
            at = template.find(packed)
            if at < 0 or template.find(packed, at + 1) >= 0:
                raise AssertionError('a TFMessage field not found exactly once')
            return at
        numbers = [offset(double.pack(v)) for v in sentinel]
        # the numbers that lie one after the other (a transform's 7): (offset, first, count)
        self._runs = []
        for j, at in enumerate(numbers):
            if self._runs and at == self._runs[-1][0] + 8 * self._runs[-1][2]:
                self._runs[-1][2] += 1
            else:
                self._runs.append([at, j, 1])
        self._stamps = [(offset(uint.pack(sec)), offset(uint.pack(nsec)))
                        for sec, nsec in stamps]

    def pack(self, stamp_ns: int, translations, rotations) -> bytes:
        """Pack translations (frames, 3) m and rotations (frames, 4) at one stamp (ns)."""
        return self.pack_many([stamp_ns], [translations], [rotations])[0]

    def pack_many(self, stamps_ns, translations, rotations) -> list:
        """
        Return pack() of each sample, each field written for every sample at once.

        stamps_ns (samples,), translations (samples, frames, 3) m, rotations (samples,
        frames, 4).

        Measured against packing each sample on its own with struct (3 frames): 32 against
        64 us for the live view's batches of 10, 0.9 against 4.0 ms for the recorder's of
        1000.
        """
        stamps = np.asarray(stamps_ns, dtype=np.int64)
        out = np.tile(np.frombuffer(self._template, np.uint8), (len(stamps), 1))
        sec, nanosec = np.divmod(stamps, 1_000_000_000)
        for sec_at, nsec_at in self._stamps:
            out[:, sec_at:sec_at + 4] = sec.astype('<u4')[:, None].view(np.uint8)
            out[:, nsec_at:nsec_at + 4] = nanosec.astype('<u4')[:, None].view(np.uint8)
        values = np.concatenate((np.asarray(translations, float),
                                 np.asarray(rotations, float)), axis=2)   # (samples, frames, 7)
        values = values.reshape(len(stamps), -1).astype('<f8')
        for at, first, count in self._runs:
            out[:, at:at + 8 * count] = values[:, first:first + count].view(np.uint8)
        return [row.tobytes() for row in out]
