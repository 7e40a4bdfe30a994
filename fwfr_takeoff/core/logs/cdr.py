"""
Plain-Python CDR (XCDR1, little endian) for the few message types the project logs.

The bytes equal what a DDS `raw=True` subscription delivers (a test checks it against
rclpy), so that logs written offline and logs recorded from the graph are the same
format, and strict readers (rosbags) accept them. Alignment is relative to the end of the
4-byte encapsulation header; a float64 sequence is aligned to 8 only when it is non-empty.

Messages are plain dicts / tuples here, so that the core never imports rclpy:
  JointState:        (stamp_ns, frame_id, names, position, velocity, effort)
  Float64MultiArray: (dims [(label, size, stride)], data_offset, data)
  Clock:             stamp_ns
  DiagnosticArray:   (stamp_ns, frame_id, [(level, name, message, hardware_id, [(k, v)])])
"""
from __future__ import annotations

import struct

ENCAPSULATION = b'\x00\x01\x00\x00'


class CdrError(ValueError):
    """Raised for bytes that are not a valid message of the expected type."""


class _Writer:
    def __init__(self):
        self.buf = bytearray()

    def align(self, n):
        self.buf += b'\x00' * (-len(self.buf) % n)

    def u8(self, v):
        self.buf += struct.pack('<B', v)

    def i32(self, v):
        self.align(4)
        self.buf += struct.pack('<i', v)

    def u32(self, v):
        self.align(4)
        self.buf += struct.pack('<I', v)

    def string(self, s):
        data = s.encode('utf-8') + b'\x00'
        self.u32(len(data))
        self.buf += data

    def doubles(self, values):
        values = [float(v) for v in values]
        self.u32(len(values))
        if values:
            self.align(8)
            self.buf += struct.pack(f'<{len(values)}d', *values)

    def stamp(self, stamp_ns):
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        self.i32(sec)
        self.u32(nanosec)

    def header(self, stamp_ns, frame_id):
        self.stamp(stamp_ns)
        self.string(frame_id)

    def bytes(self):
        return ENCAPSULATION + bytes(self.buf)


class _Reader:
    def __init__(self, data: bytes):
        if len(data) < 4 or data[:2] != b'\x00\x01':
            raise CdrError('not little-endian XCDR1 data (bad encapsulation header)')
        self.data = memoryview(data)[4:]
        self.pos = 0

    def align(self, n):
        self.pos += -self.pos % n

    def _take(self, fmt, size, align):
        self.align(align)
        end = self.pos + size
        if end > len(self.data):
            raise CdrError('message is truncated')
        value = struct.unpack_from(fmt, self.data, self.pos)
        self.pos = end
        return value

    def u8(self):
        return self._take('<B', 1, 1)[0]

    def i32(self):
        return self._take('<i', 4, 4)[0]

    def u32(self):
        return self._take('<I', 4, 4)[0]

    def string(self):
        size = self.u32()
        end = self.pos + size
        if size == 0 or end > len(self.data):
            raise CdrError('bad string length')
        text = bytes(self.data[self.pos:end - 1]).decode('utf-8')
        self.pos = end
        return text

    def doubles(self):
        count = self.u32()
        if count == 0:
            return []
        if count > len(self.data):
            raise CdrError('bad sequence length')
        return list(self._take(f'<{count}d', 8 * count, 8))

    def stamp(self):
        sec = self.i32()
        return sec * 1_000_000_000 + self.u32()


def encode_joint_state(stamp_ns, names, position=(), velocity=(), effort=(), frame_id=''):
    w = _Writer()
    w.header(stamp_ns, frame_id)
    w.u32(len(names))
    for name in names:
        w.string(name)
    w.doubles(position)
    w.doubles(velocity)
    w.doubles(effort)
    return w.bytes()


def decode_joint_state(data: bytes):
    """-> (stamp_ns, frame_id, names, position, velocity, effort)."""
    r = _Reader(data)
    stamp = r.stamp()
    frame_id = r.string()
    count = r.u32()
    if count > len(r.data):
        raise CdrError('bad name count')
    names = [r.string() for _ in range(count)]
    return stamp, frame_id, names, r.doubles(), r.doubles(), r.doubles()


def encode_float64_array(data, dims=(), data_offset=0):
    w = _Writer()
    w.u32(len(dims))
    for label, size, stride in dims:
        w.string(label)
        w.u32(size)
        w.u32(stride)
    w.u32(data_offset)
    w.doubles(data)
    return w.bytes()


def decode_float64_array(data: bytes):
    """-> (dims [(label, size, stride)], data_offset, data)."""
    r = _Reader(data)
    count = r.u32()
    if count > len(r.data):
        raise CdrError('bad dimension count')
    dims = [(r.string(), r.u32(), r.u32()) for _ in range(count)]
    return dims, r.u32(), r.doubles()


def encode_clock(stamp_ns):
    w = _Writer()
    w.stamp(stamp_ns)
    return w.bytes()


def decode_clock(data: bytes):
    return _Reader(data).stamp()


def encode_diagnostic_array(stamp_ns, statuses, frame_id=''):
    w = _Writer()
    w.header(stamp_ns, frame_id)
    w.u32(len(statuses))
    for level, name, message, hardware_id, values in statuses:
        w.u8(level)
        w.string(name)
        w.string(message)
        w.string(hardware_id)
        w.u32(len(values))
        for key, value in values:
            w.string(key)
            w.string(value)
    return w.bytes()


def decode_diagnostic_array(data: bytes):
    r = _Reader(data)
    stamp = r.stamp()
    frame_id = r.string()
    statuses = []
    for _ in range(r.u32()):
        level = r.u8()
        name, message, hardware_id = r.string(), r.string(), r.string()
        values = [(r.string(), r.string()) for _ in range(r.u32())]
        statuses.append((level, name, message, hardware_id, values))
    return stamp, frame_id, statuses


# ros2msg schema texts as rosbag2 writes them: the type, then each dependency after a
# line of 80 '=' and 'MSG: pkg/Name'.
_SEP = '=' * 80 + '\n'
_TIME = 'int32 sec\nuint32 nanosec\n'
_HEADER = 'builtin_interfaces/Time stamp\nstring frame_id\n'
SCHEMAS = {
    'sensor_msgs/msg/JointState': (
        'std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n'
        'float64[] effort\n' + _SEP + 'MSG: std_msgs/Header\n' + _HEADER + _SEP
        + 'MSG: builtin_interfaces/Time\n' + _TIME),
    'std_msgs/msg/Float64MultiArray': (
        'std_msgs/MultiArrayLayout layout\nfloat64[] data\n' + _SEP
        + 'MSG: std_msgs/MultiArrayLayout\nstd_msgs/MultiArrayDimension[] dim\n'
        'uint32 data_offset\n' + _SEP + 'MSG: std_msgs/MultiArrayDimension\nstring label\n'
        'uint32 size\nuint32 stride\n'),
    'rosgraph_msgs/msg/Clock': (
        'builtin_interfaces/Time clock\n' + _SEP + 'MSG: builtin_interfaces/Time\n' + _TIME),
    'diagnostic_msgs/msg/DiagnosticArray': (
        'std_msgs/Header header\ndiagnostic_msgs/DiagnosticStatus[] status\n' + _SEP
        + 'MSG: std_msgs/Header\n' + _HEADER + _SEP + 'MSG: builtin_interfaces/Time\n' + _TIME
        + _SEP + 'MSG: diagnostic_msgs/DiagnosticStatus\nbyte OK=0\nbyte WARN=1\nbyte ERROR=2\n'
        'byte STALE=3\nbyte level\nstring name\nstring message\nstring hardware_id\n'
        'diagnostic_msgs/KeyValue[] values\n' + _SEP + 'MSG: diagnostic_msgs/KeyValue\n'
        'string key\nstring value\n'),
}
