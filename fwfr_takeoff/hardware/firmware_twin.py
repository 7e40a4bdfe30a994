"""
The firmware's logic in Python, for machines without a C compiler.

A twin of firmware/src/fwfr_firmware.c written from firmware/PROTOCOL.md ("Behaviour") on
the Python codec: the same interface as `FirmwareCore` (receive, cycle, counters) on the
same `Board`. test/test_bridge_protocol.py feeds both the same random byte streams and
cycles and requires the same bytes out and the same torques, so either can stand in for the
other; the emulator prefers the C core, which is the code meant for the Nucleo.
"""
from __future__ import annotations

from ..core.bridge import protocol as pr
from .firmware_core import COUNTERS, Board

_U16 = 0xFFFF


class FirmwareTwin:
    """One instance of the firmware logic (state in this object); see FirmwareCore."""

    def __init__(self, board: Board, period_us: int = 2000, watchdog_cycles: int = 25,
                 knee_limit: int = 6000, hip_limit: int = 2000, status_every: int = 50):
        self.board = board
        self.period_us, self.watchdog_cycles = period_us, watchdog_cycles
        self.knee_limit, self.hip_limit, self.status_every = knee_limit, hip_limit, status_every
        self.reader = pr.FrameReader()
        self.session = False
        self.sample = 0
        self.state_seq = self.status_seq = self.ack_seq = 0
        self.answer_cycles = 1
        self.pending: list = []    # valid COMMANDs received and not yet due, arrival order
        self.command = None        # the COMMAND applied: the newest that has come due
        self.received = False      # a valid COMMAND arrived in this session
        self.command_age = 0       # cycles since the newest valid COMMAND arrived
        self.watchdog = False
        self.last_angles = (0, 0)
        self.counts = dict.fromkeys(COUNTERS, 0)
        self._set_torques(0, 0, False)

    def _set_torques(self, knee: int, hip: int, enabled: bool) -> None:
        self.board.knee, self.board.hip_torque, self.board.enabled = knee, hip, enabled

    def _count(self, name: str) -> None:
        self.counts[name] = (self.counts[name] + 1) & _U16

    def receive(self, data: bytes) -> None:
        """Bytes from the UART."""
        for item in self.reader.feed(data):
            if isinstance(item, pr.ProtocolError):
                self._count({'crc_errors': 'crc_errors', 'cobs_errors': 'cobs_errors'}.get(
                    item.kind, 'other_errors'))
            elif isinstance(item, pr.Hello):
                self._count('frames_ok')
                accepted = item.version == pr.VERSION and \
                    1 <= item.answer_cycles <= pr.MAX_ANSWER_CYCLES
                self.board.output += pr.encode_frame(pr.HelloAck(
                    self.ack_seq, pr.VERSION, accepted, self.period_us))
                self.ack_seq = (self.ack_seq + 1) & 0xFF
                self.session, self.sample, self.command = accepted, 0, None
                self.answer_cycles, self.received, self.pending = item.answer_cycles, False, []
                self._set_torques(0, 0, False)
            elif isinstance(item, pr.Command) and self.session:
                self._count('frames_ok')
                self.pending = self.pending[1 - pr.MAX_ANSWER_CYCLES:] + [item]
                self.received, self.command_age = True, 0
            else:   # a frame the Nucleo does not take, or not before HELLO
                self._count('other_errors')

    def cycle(self) -> None:
        """One control cycle: read the sensors, apply the command, send STATE."""
        if not self.session:
            return
        b, flags, clamped = self.board, 0, False
        now = b.time_us & 0xFFFFFFFF
        if b.encoder_fault:
            theta1, theta2 = self.last_angles
            flags |= pr.ENCODER_FAULT
        else:
            theta1, theta2 = self.last_angles = (b.theta1, b.theta2)
        hip = b.hip
        if self.received and self.command_age < _U16:
            self.command_age += 1
        due = [i for i, c in enumerate(self.pending)
               if self.answer_cycles <= (self.sample - c.sample) & _U16 < 0x8000]
        if due:   # the newest due command; it and all before it leave the queue
            self.command, self.pending = self.pending[due[-1]], self.pending[due[-1] + 1:]
        if self.received and self.command_age >= self.watchdog_cycles:
            if not self.watchdog:
                self._count('watchdog_trips')
            self.watchdog = True
            self.command, self.pending = None, []   # nothing from before the trip drives again
            flags |= pr.WATCHDOG
        else:
            self.watchdog = False
        if self.command is not None and self.command.enable and not self.watchdog \
                and not b.encoder_fault:
            knee = max(-self.knee_limit, min(self.knee_limit, self.command.knee))
            hip_torque = max(-self.hip_limit, min(self.hip_limit, self.command.hip))
            clamped = (knee, hip_torque) != (self.command.knee, self.command.hip)
            self._set_torques(knee, hip_torque, True)
            flags |= pr.ENABLED | (pr.CLAMPED if clamped else 0)
        else:
            self._set_torques(0, 0, False)
        self.counts['flags'] = flags
        b.output += pr.encode_frame(pr.State(
            self.state_seq, self.sample, now, theta1, theta2, hip,
            self.command.seq if self.command is not None else 0, flags))
        self.state_seq = (self.state_seq + 1) & 0xFF
        if self.status_every and self.sample % self.status_every == 0:
            c = self.counts
            b.output += pr.encode_frame(pr.Status(
                self.status_seq, c['frames_ok'], c['crc_errors'], c['cobs_errors'],
                c['other_errors'], c['watchdog_trips'], pr.VERSION, flags))
            self.status_seq = (self.status_seq + 1) & 0xFF
        self.sample = (self.sample + 1) & _U16

    def counters(self) -> dict:
        return dict(self.counts)
