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
TYPES = (_JOINT_STATE, _ARRAY, _CLOCK, _DIAGNOSTICS, _UINT64)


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
