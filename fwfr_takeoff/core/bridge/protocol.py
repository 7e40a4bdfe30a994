"""
The PC side of the serial protocol to the Nucleo (firmware/PROTOCOL.md), as pure functions.

Framing: COBS(payload ‖ CRC-16/CCITT-FALSE little-endian) then 0x00. The CRC is the
standard library's `binascii.crc_hqx` with initial value 0xFFFF (CRC-16/CCITT-FALSE, check
0x29B1); COBS is written here (twenty lines, tested against firmware/test/vectors.txt and the C
codec) because the PyPI `cobs` package ships no wheel for this Python and needs a compiler.
"""
from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass
from typing import Union

VERSION = 2
MAX_ANSWER_CYCLES = 4   # the longest fixed answer delay a HELLO may ask for (cycles)
MAX_FRAME = 64          # bytes between delimiters a receiver collects before giving up
TORQUE_UNIT = 1e-4      # N·m per count of a COMMAND torque
TORQUE_FIELD_MAX = 32767   # |counts| a COMMAND torque may carry (±3.2767 N·m)
ENCODER_COUNTS = 1 << 14   # AS5047, counts per turn
HIP_COUNTS = 1 << 12       # 12-bit ADC

HELLO, COMMAND = 0x01, 0x02
HELLO_ACK, STATE, STATUS = 0x81, 0x82, 0x83

# STATE / STATUS flags
ENABLED, WATCHDOG, ENCODER_FAULT, CLAMPED = 0x01, 0x02, 0x04, 0x08


class ProtocolError(ValueError):
    """A frame that is not valid; `kind` is the counter it goes to."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


@dataclass(frozen=True)
class Hello:
    """answer_cycles: every COMMAND acts exactly this many cycles after its sample."""

    seq: int
    version: int = VERSION
    answer_cycles: int = 1


@dataclass(frozen=True)
class HelloAck:
    seq: int
    version: int
    accepted: bool
    period_us: int


@dataclass(frozen=True)
class State:
    """One cycle of the Nucleo: raw counts (PROTOCOL.md, STATE)."""

    seq: int
    sample: int
    time_us: int
    theta1: int
    theta2: int
    hip: int
    command_seq: int
    flags: int


@dataclass(frozen=True)
class Command:
    """Torque references for the STATE `sample` answers, in counts of TORQUE_UNIT."""

    seq: int
    sample: int
    enable: bool
    knee: int
    hip: int


@dataclass(frozen=True)
class Status:
    seq: int
    frames_ok: int
    crc_errors: int
    cobs_errors: int
    other_errors: int
    watchdog_trips: int
    version: int
    flags: int


Frame = Union[Hello, HelloAck, State, Command, Status]

# type -> (class, struct layout after the type byte); the one table of field widths
_LAYOUT = {
    HELLO: (Hello, struct.Struct('<BBB')),
    HELLO_ACK: (HelloAck, struct.Struct('<BBBH')),
    STATE: (State, struct.Struct('<BHIHHHBB')),
    COMMAND: (Command, struct.Struct('<BHBhh')),
    STATUS: (Status, struct.Struct('<BHHHHHBB')),
}
_TYPE_OF = {cls: frame_type for frame_type, (cls, _) in _LAYOUT.items()}


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0)."""
    return binascii.crc_hqx(data, 0xFFFF)


def cobs_encode(data: bytes) -> bytes:
    """COBS-encode data (no 0x00 in the result; the delimiter is not added)."""
    out, block = bytearray(), bytearray()
    full = False   # the last block was 254 bytes long: no zero follows it
    for byte in data:
        if byte:
            block.append(byte)
            full = len(block) == 254
            if full:
                out += bytes([255]) + block
                block.clear()
        else:
            out += bytes([len(block) + 1]) + block
            block.clear()
            full = False
    if block or not full:
        out += bytes([len(block) + 1]) + block
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Invert cobs_encode; ProtocolError('cobs_errors') on a zero byte or an overrun block."""
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        end = i + code
        if code == 0 or end > n:
            raise ProtocolError('cobs_errors', f'COBS code {code} at byte {i} of {n}')
        block = data[i + 1:end]
        if 0 in block:
            raise ProtocolError('cobs_errors', 'zero byte inside a COBS frame')
        out += block
        i = end
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)


def encode_frame(frame: Frame) -> bytes:
    """Return the wire bytes of one frame: COBS(payload ‖ crc16 LE) + 0x00."""
    frame_type = _TYPE_OF[type(frame)]
    values = [int(v) for v in vars(frame).values()]
    payload = bytes([frame_type]) + _LAYOUT[frame_type][1].pack(*values)
    return cobs_encode(payload + struct.pack('<H', crc16(payload))) + b'\x00'


def decode_frame(encoded: bytes) -> Frame:
    """Decode the bytes between two delimiters (without them); ProtocolError if invalid."""
    if len(encoded) > MAX_FRAME:
        raise ProtocolError('cobs_errors', f'{len(encoded)} bytes without a delimiter')
    raw = cobs_decode(encoded)
    if len(raw) < 3:
        raise ProtocolError('length_errors', f'frame of {len(raw)} bytes is too short')
    payload, (crc,) = raw[:-2], struct.unpack('<H', raw[-2:])
    if crc16(payload) != crc:
        raise ProtocolError('crc_errors', f'CRC {crc:#06x} != {crc16(payload):#06x}')
    layout = _LAYOUT.get(payload[0])
    if layout is None:
        raise ProtocolError('unknown_frames', f'unknown frame type {payload[0]:#04x}')
    cls, fields = layout
    if cls is Hello and len(payload) == 3:   # version 1 (no answer_cycles): to be refused
        return Hello(payload[1], payload[2], 0)
    if len(payload) != 1 + fields.size:
        raise ProtocolError('length_errors', f'{cls.__name__} of {len(payload)} bytes, '
                                             f'expected {1 + fields.size}')
    values = fields.unpack(payload[1:])
    if cls in (HelloAck, Command):   # the u8 booleans
        names = list(cls.__dataclass_fields__)
        flag = names.index('accepted' if cls is HelloAck else 'enable')
        values = values[:flag] + (bool(values[flag]),) + values[flag + 1:]
    return cls(*values)


def wire_length(frame_type: int) -> int:
    """Bytes on the wire of a frame of this type (payload + CRC + COBS + delimiter)."""
    return 1 + _LAYOUT[frame_type][1].size + 4


class FrameReader:
    """
    Split a byte stream into frames: feed() what the port gave, get frames and errors back.

    Bytes before the first delimiter may be the tail of a frame cut by a reconnect: they
    fail their checks and are counted like any bad frame. More than MAX_FRAME bytes
    without a delimiter are dropped, up to the next delimiter, as one COBS error.
    """

    def __init__(self):
        self._pending = b''
        self._overflow = False

    def feed(self, data: bytes) -> list:
        """Return a list of Frame or ProtocolError, in stream order."""
        out: list = []
        *chunks, tail = (self._pending + bytes(data)).split(b'\x00')
        for chunk in chunks:
            if self._overflow:   # the rest of an overlong frame, counted already
                self._overflow = False
            elif chunk:          # an empty frame only resynchronises
                try:
                    out.append(decode_frame(chunk))
                except ProtocolError as exc:
                    out.append(exc)
        if len(tail) > MAX_FRAME:
            if not self._overflow:
                out.append(ProtocolError('cobs_errors', f'no delimiter within {MAX_FRAME} '
                                                        'bytes'))
            self._overflow, tail = True, b''
        self._pending = tail
        return out


STATUS_EVERY = 50   # cycles between two STATUS frames (10 Hz at 500 Hz)


def link_budget(baud: int, rate_hz: float, answer_cycles: int = 1) -> dict:
    """
    Share of the UART (8N1: 10 bits a byte) each direction uses at this cycle rate, and time.

    state_ms / command_ms: a STATE's and a COMMAND's time on the wire; pc_ms: what is left
    to the PC (its USB, its read, the graph, its write) for an answer to act
    `answer_cycles` cycles after its sample: answer_cycles periods minus both frames' wire
    time (the STATE leaves at the start of its cycle; the COMMAND must be in before the
    cycle that applies it starts). STATUS, sent behind a STATE, is left out.
    """
    bytes_per_s = baud / 10
    up = rate_hz * wire_length(STATE) + rate_hz / STATUS_EVERY * wire_length(STATUS)
    down = rate_hz * wire_length(COMMAND)
    state_ms = 1e3 * wire_length(STATE) / bytes_per_s
    command_ms = 1e3 * wire_length(COMMAND) / bytes_per_s
    return {'bytes_per_s': bytes_per_s, 'nucleo_to_pc_bytes': up, 'pc_to_nucleo_bytes': down,
            'nucleo_to_pc': up / bytes_per_s, 'pc_to_nucleo': down / bytes_per_s,
            'state_ms': state_ms, 'command_ms': command_ms,
            'pc_ms': 1e3 * answer_cycles / rate_hz - state_ms - command_ms}
