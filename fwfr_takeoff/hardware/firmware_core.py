"""
The firmware core of firmware/src, loaded through ctypes, on a board the caller models.

The emulator gives it a `Board` (the sensors' counts in, the torques and UART bytes out);
`FirmwareCore.receive` is the UART receive path and `cycle` the 500 Hz timer interrupt.
"""
from __future__ import annotations

import ctypes
from ctypes import CFUNCTYPE, POINTER, Structure, c_int, c_int16, c_size_t, c_uint8, c_uint16
from ctypes import c_uint32, c_void_p
from dataclasses import dataclass, field

from .firmware import build_library

_READ_ENCODERS = CFUNCTYPE(c_int, c_void_p, POINTER(c_uint16), POINTER(c_uint16))
_READ_HIP = CFUNCTYPE(c_uint16, c_void_p)
_SET_TORQUES = CFUNCTYPE(None, c_void_p, c_int16, c_int16, c_int)
_UART_WRITE = CFUNCTYPE(None, c_void_p, POINTER(c_uint8), c_size_t)
_MICROS = CFUNCTYPE(c_uint32, c_void_p)


class _Hal(Structure):
    _fields_ = [('context', c_void_p), ('read_encoders', _READ_ENCODERS),
                ('read_hip', _READ_HIP), ('set_torques', _SET_TORQUES),
                ('uart_write', _UART_WRITE), ('micros', _MICROS)]


class _Config(Structure):
    _fields_ = [('period_us', c_uint16), ('watchdog_cycles', c_uint16),
                ('knee_limit', c_int16), ('hip_limit', c_int16), ('status_every', c_uint16)]


@dataclass
class Board:
    """What the firmware reads and drives: counts, torque counts, UART output, its clock."""

    theta1: int = 0
    theta2: int = 0
    hip: int = 0
    encoder_fault: bool = False
    knee: int = 0              # torque references applied, units of 1e-4 N·m
    hip_torque: int = 0
    enabled: bool = False
    time_us: int = 0
    output: bytearray = field(default_factory=bytearray)


COUNTERS = ('frames_ok', 'crc_errors', 'cobs_errors', 'other_errors', 'watchdog_trips',
            'flags')


class FirmwareCore:
    """
    One instance of the firmware (its state in a buffer this object owns).

    period_us, watchdog_cycles, knee_limit / hip_limit (1e-4 N·m), status_every: the
    fwfr_config of the Nucleo.
    """

    def __init__(self, board: Board, period_us: int = 2000, watchdog_cycles: int = 25,
                 knee_limit: int = 6000, hip_limit: int = 2000, status_every: int = 50):
        self.lib = ctypes.CDLL(str(build_library()))
        self.lib.fwfr_fw_size.restype = c_size_t
        self.board = board
        self._state = ctypes.create_string_buffer(self.lib.fwfr_fw_size())
        # the callbacks must outlive the C side's pointers to them: kept on self
        self._hal = _Hal(None, _READ_ENCODERS(self._read_encoders), _READ_HIP(self._read_hip),
                         _SET_TORQUES(self._set_torques), _UART_WRITE(self._uart_write),
                         _MICROS(self._micros))
        config = _Config(period_us, watchdog_cycles, knee_limit, hip_limit, status_every)
        self.lib.fwfr_fw_init(self._state, ctypes.byref(self._hal), ctypes.byref(config))

    def receive(self, data: bytes) -> None:
        """Bytes from the UART."""
        if data:
            self.lib.fwfr_fw_receive(self._state, data, c_size_t(len(data)))

    def cycle(self) -> None:
        """One control cycle: read the sensors, apply the command, send STATE."""
        self.lib.fwfr_fw_cycle(self._state)

    def counters(self) -> dict:
        out = (c_uint16 * 6)()
        self.lib.fwfr_fw_counters(self._state, out)
        return dict(zip(COUNTERS, out))

    # --- the HAL ---------------------------------------------------------------------
    def _read_encoders(self, _context, theta1, theta2):
        theta1[0], theta2[0] = self.board.theta1, self.board.theta2
        return int(self.board.encoder_fault)

    def _read_hip(self, _context):
        return self.board.hip

    def _set_torques(self, _context, knee, hip, enabled):
        self.board.knee, self.board.hip_torque, self.board.enabled = knee, hip, bool(enabled)

    def _uart_write(self, _context, data, n):
        self.board.output += ctypes.string_at(data, n)

    def _micros(self, _context):
        return self.board.time_us & 0xFFFFFFFF
