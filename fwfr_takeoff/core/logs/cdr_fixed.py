"""
CDR of the control path's messages, packed and unpacked with one precompiled struct each.

On the loop's hot path every sample crosses four topics. rclpy's conversion of a message
object to C and back, and rosbags' general codec, cost tens of microseconds a message;
the layouts here are fixed per graph (joint names, which arrays are filled, the observer's
label and size), so each message is one `struct.pack` of its numbers between constant
byte strings, and reading one is a length check, a comparison of those constants and one
`struct.unpack_from`. The bytes are the little-endian CDR (XCDR1, with its 4-byte
encapsulation header and no trailing padding) that DDS delivers to a raw subscription
and that rosbags reads: `test_logs.py` checks them against rosbags' serializer and rclpy's.

A message that does not fit the layout (another robot's joints, a missing array, an
ordinary node's frame_id) is not an error here: `unpack` returns None and the caller
decodes it with `cdr` (rosbags), which says what is wrong or reads it all the same.
"""
from __future__ import annotations

import struct
from typing import Optional, Sequence

ENCAPSULATION = b'\x00\x01\x00\x00'   # CDR little endian, no options
_STAMP = 'stamp'


class _Layout:
    """
    A fixed CDR layout: constant byte strings, an optional leading stamp, blocks of doubles.

    Alignment is relative to the CDR body (after the encapsulation header); a block of
    doubles is aligned to 8 only when it is not empty, as Fast CDR does.
    """

    def __init__(self):
        self._items = []          # in order: bytes (a constant), _STAMP, or int (doubles)
        self._offset = 0
        self._pending = b''

    def _raw(self, data: bytes) -> None:
        self._pending += data
        self._offset += len(data)

    def _align(self, size: int) -> None:
        self._raw(b'\x00' * ((-self._offset) % size))

    def _flush(self) -> None:
        if self._pending:
            self._items.append(self._pending)
            self._pending = b''

    def uint32(self, value: int) -> None:
        self._align(4)
        self._raw(struct.pack('<I', value))

    def string(self, text: str) -> None:
        data = text.encode() + b'\x00'
        self.uint32(len(data))
        self._raw(data)

    def stamp(self) -> None:
        """builtin_interfaces/Time (int32 sec, uint32 nanosec), at the start of the body."""
        assert self._offset == 0
        self._items.append(_STAMP)
        self._offset = 8

    def doubles(self, count: int) -> None:
        if count:
            self._align(8)
            self._flush()
            self._items.append(count)
            self._offset += 8 * count

    def finish(self) -> None:
        self._flush()
        fmt, at = '<4s', 1
        self._constant_at, self._block_at, self._stamp_at = [], [], None
        for item in self._items:
            if item == _STAMP:
                fmt += 'iI'
                self._stamp_at = at
                at += 2
            elif isinstance(item, bytes):
                fmt += f'{len(item)}s'
                self._constant_at.append((at, item))
                at += 1
            else:
                fmt += f'{item}d'
                self._block_at.append((at, at + item))
                at += item
        self._struct = struct.Struct(fmt)
        self.size = self._struct.size

    def pack_values(self, stamp_ns: Optional[int], blocks) -> bytes:
        values: list = [ENCAPSULATION]
        blocks = iter(blocks)
        for item in self._items:
            if item == _STAMP:
                values.extend(divmod(int(stamp_ns or 0), 1_000_000_000))
            elif isinstance(item, bytes):
                values.append(item)
            else:
                values.extend(next(blocks))
        return self._struct.pack(*values)

    def unpack_values(self, data: bytes) -> Optional[tuple]:
        """(stamp_ns or None, [tuple per block]) if data has exactly this layout, else None."""
        if len(data) != self.size:
            return None
        values = self._struct.unpack_from(data)
        if values[0] != ENCAPSULATION:
            return None
        for at, constant in self._constant_at:
            if values[at] != constant:
                return None
        stamp = None if self._stamp_at is None else \
            values[self._stamp_at] * 1_000_000_000 + values[self._stamp_at + 1]
        return stamp, [values[a:b] for a, b in self._block_at]


class JointStateLayout:
    """sensor_msgs/JointState with fixed names, an empty frame_id and the named arrays filled."""

    FIELDS = ('position', 'velocity', 'effort')

    def __init__(self, names: Sequence[str], fields: Sequence[str]):
        unknown = set(fields) - set(self.FIELDS)
        if unknown:
            raise ValueError(f'JointState has no array {sorted(unknown)}')
        self.names = list(names)
        self.fields = tuple(f for f in self.FIELDS if f in fields)
        layout = _Layout()
        layout.stamp()
        layout.string('')                          # header.frame_id
        layout.uint32(len(self.names))
        for name in self.names:
            layout.string(name)
        for field in self.FIELDS:
            count = len(self.names) if field in self.fields else 0
            layout.uint32(count)
            layout.doubles(count)
        layout.finish()
        self._layout = layout
        self.size = layout.size

    def pack(self, stamp_ns: int, *arrays) -> bytes:
        """CDR at stamp_ns (int ns), one array of len(names) floats per field, in FIELDS order."""
        return self._layout.pack_values(stamp_ns, arrays)

    def unpack(self, data: bytes) -> Optional[tuple]:
        """(stamp_ns, [tuple per field]) if data has exactly this layout, else None."""
        return self._layout.unpack_values(data)


class Float64ArrayLayout:
    """std_msgs/Float64MultiArray: one dimension of fixed label and size, stride 1, offset 0."""

    def __init__(self, label: str, size: int):
        layout = _Layout()
        layout.uint32(1)                           # layout.dim: one dimension
        layout.string(label)
        layout.uint32(size)
        layout.uint32(1)                           # stride
        layout.uint32(0)                           # data_offset
        layout.uint32(size)
        layout.doubles(size)
        layout.finish()
        self._layout = layout
        self.size = layout.size

    def pack(self, data) -> bytes:
        return self._layout.pack_values(None, (data,))

    def unpack(self, data: bytes) -> Optional[tuple]:
        """Return the values if data has exactly this layout, else None."""
        values = self._layout.unpack_values(data)
        return None if values is None else values[1][0]


_CLOCK = struct.Struct('<4siI')


def pack_clock(stamp_ns: int) -> bytes:
    """CDR of rosgraph_msgs/Clock at stamp_ns (int ns)."""
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return _CLOCK.pack(ENCAPSULATION, sec, nanosec)


def leading_stamp(data: bytes) -> Optional[int]:
    """
    Return the time (int ns) a message's CDR starts with, or None if it is too short.

    A rosgraph_msgs/Clock, and every message that starts with a std_msgs/Header
    (sensor_msgs/JointState, diagnostic_msgs/DiagnosticArray): their first field is a time.
    """
    if len(data) < _CLOCK.size:
        return None
    _, sec, nanosec = _CLOCK.unpack_from(data)
    return sec * 1_000_000_000 + nanosec


def unpack_clock(data: bytes) -> Optional[int]:
    """Return the time (int ns) of a rosgraph_msgs/Clock, or None if data is not one."""
    if len(data) != _CLOCK.size:
        return None
    head, sec, nanosec = _CLOCK.unpack(data)
    return sec * 1_000_000_000 + nanosec if head == ENCAPSULATION else None
