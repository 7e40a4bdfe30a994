"""
The PC end of the serial protocol (firmware/PROTOCOL.md) over pyserial.

A reader thread blocks on the port (a read timeout of 20 ms, no busy waiting), splits the
bytes into frames and hands each STATE to `on_state(state, steady_time_s)` from that
thread; the caller wakes its own executor. `send_command` writes from the caller's thread
under a lock. The thread owns the link's life: it opens the port, runs the handshake, and
when the port fails or no STATE came for `stale_s` it closes the port and reopens it every
0.2 s, then shakes hands again; once the run has ended (`end_session`) it does not: a
HELLO would start a new session. Counters and the last fault are in `counters()`.
"""
from __future__ import annotations

import threading
import time

import serial

from ..core.bridge import protocol as pr

RETRY_S = 0.2        # between two attempts to reopen the port
HELLO_EVERY_S = 0.1  # between two HELLO frames until a HELLO_ACK
HELLO_SETTLE_S = 0.3  # after a HELLO_ACK, for the answers to the HELLOs still on their way


class LinkError(RuntimeError):
    """The link cannot work at all (no such port at start, a version the Nucleo refuses)."""


class NucleoLink:
    """
    port, baud; handshake_s: start-up limit (s); stale_s: no STATE this long = link down.

    period_us: the cycle the PC runs at; a Nucleo that announces another one is refused.
    answer_cycles: asked for in HELLO: every COMMAND acts exactly this many cycles after
    the sample it answers.
    """

    def __init__(self, port: str, baud: int, on_state, *, period_us: int, answer_cycles: int,
                 handshake_s: float = 2.0, stale_s: float = 0.2, on_event=lambda text: None):
        self.port_name, self.baud = port, baud
        self.period_us, self.answer_cycles = period_us, answer_cycles
        self.on_state, self.on_event = on_state, on_event
        self.handshake_s, self.stale_s = handshake_s, stale_s
        self.port = None
        self.up = False
        self.reader = pr.FrameReader()
        self.write_lock = threading.Lock()
        self.command_seq = 0
        self.hello_seq = 0
        self.last_state_s = None
        self.last_state_seq = None
        self.last_sample = None   # `sample` of the newest STATE of this session
        self.status = None
        self.stopping = threading.Event()
        self.session_ended = False   # the run is over: a link that goes down stays down
        self.counts = {'frames_ok': 0, 'crc_errors': 0, 'cobs_errors': 0,
                       'unknown_frames': 0, 'length_errors': 0, 'lost_frames': 0,
                       'reconnects': 0, 'commands_sent': 0}
        self.last_fault = ''
        self.thread = threading.Thread(target=self._run, name='nucleo-link', daemon=True)

    # --- start and stop ----------------------------------------------------------------
    def open(self) -> None:
        """Open the port (LinkError naming it if it cannot be opened)."""
        self._open()

    def start(self) -> None:
        """Shake hands (LinkError with the reason), then read in the thread."""
        if self.port is None:
            self._open()
        self._handshake()
        self.thread.start()

    def end_session(self, sample: int) -> None:
        """
        End the run: enable 0 answering `sample`, and no new session from now on.

        The node goes on for a while after its run (until the log holds it); a link that
        goes down in that time is not reconnected, since a HELLO would start a session.
        """
        self.session_ended = True
        self.send_command(sample, False, 0, 0)

    def close(self) -> None:
        """Disable the actuators (enable 0, answering the newest STATE) and stop the link."""
        self.stopping.set()
        if self.up and self.last_sample is not None:
            self.send_command(self.last_sample, False, 0, 0)
        if self.thread.is_alive():
            self.thread.join(timeout=1.0)
        if self.port is not None:
            self.port.close()

    def _open(self) -> None:
        try:
            self.port = serial.Serial(self.port_name, self.baud, timeout=0.02,
                                      write_timeout=0.05)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise LinkError(f'cannot open serial port {self.port_name}: {exc}') from None

    def _handshake(self) -> None:
        """
        HELLO every HELLO_EVERY_S until a HELLO_ACK; up at the answer to the last one sent.

        The Nucleo answers every HELLO and each accepted one restarts its session at sample
        0: when an answer took longer than HELLO_EVERY_S (a busy PC), a later HELLO is on
        its way and the session that stands is its. So once an answer came no more HELLOs
        go out, and the link is up at the last one's answer (or HELLO_SETTLE_S after the
        last answer seen, where one was lost on the wire); the STATEs before it belong to
        sessions that HELLO restarted, and are dropped (counted as frames taken).
        """
        deadline = time.monotonic() + self.handshake_s
        next_hello = 0.0
        sent = answered = 0
        settled_at = None   # when the last answer seen stands for the session
        self.port.reset_input_buffer()
        while time.monotonic() < deadline and not self.stopping.is_set():
            if not answered and time.monotonic() >= next_hello:
                self._write(pr.encode_frame(pr.Hello(self.hello_seq % 256, pr.VERSION,
                                                     self.answer_cycles)))
                self.hello_seq += 1
                sent += 1
                next_hello = time.monotonic() + HELLO_EVERY_S
            for item in self.reader.feed(self.port.read(self.port.in_waiting or 1)):
                if isinstance(item, pr.HelloAck):
                    self._check_hello_ack(item)
                    answered += 1
                    settled_at = time.monotonic() + HELLO_SETTLE_S
                elif isinstance(item, (pr.State, pr.Status)):   # a session still streaming
                    self.counts['frames_ok'] += 1
                else:
                    self._count(item)
                if answered >= sent:
                    self._up()
                    return
            if answered and time.monotonic() >= settled_at:
                self._up()
                return
        raise LinkError(f'no answer to HELLO from {self.port_name} within '
                        f'{self.handshake_s:g} s (is the Nucleo connected and flashed with '
                        f'protocol version {pr.VERSION}? a version-1 firmware does not answer)')

    def _check_hello_ack(self, item) -> None:
        """Raise LinkError if the Nucleo speaks another version, refuses, or cycles otherwise."""
        if item.version != pr.VERSION:
            raise LinkError(f'the Nucleo on {self.port_name} speaks protocol '
                            f'version {item.version}; this bridge speaks '
                            f'{pr.VERSION}')
        if not item.accepted:
            raise LinkError(f'the Nucleo on {self.port_name} refused answers '
                            f'{self.answer_cycles} cycles after their sample '
                            f'(it takes 1 to {pr.MAX_ANSWER_CYCLES})')
        if item.period_us != self.period_us:
            raise LinkError(f'the Nucleo on {self.port_name} cycles every '
                            f'{item.period_us} µs, the PC every {self.period_us} '
                            'µs (timing.sample_period): no torque is sent')

    def _up(self) -> None:
        self.up, self.last_state_s = True, time.monotonic()
        self.last_state_seq = self.last_sample = None
        self.on_event(f'link up on {self.port_name} (protocol {pr.VERSION}, '
                      f'{self.period_us} µs cycle, answers act '
                      f'{self.answer_cycles} cycles after their sample)')

    # --- the reader thread ------------------------------------------------------------
    def _run(self) -> None:
        while not self.stopping.is_set():
            if not self.up:
                if self.session_ended:
                    return   # the run is over: no HELLO, no new session
                self._reconnect()
                continue
            try:
                data = self.port.read(self.port.in_waiting or 1)
            except (serial.SerialException, OSError, TypeError) as exc:
                self._down(f'read failed: {exc}')
                continue
            now = time.monotonic()
            for item in self.reader.feed(data):
                if isinstance(item, pr.State):
                    self._on_state(item, now)
                elif isinstance(item, pr.Status):
                    self.status = item
                    self.counts['frames_ok'] += 1
                else:
                    self._count(item)
            if now - self.last_state_s > self.stale_s:
                self._down(f'no STATE for {(now - self.last_state_s) * 1e3:.0f} ms')

    def _on_state(self, state: pr.State, now: float) -> None:
        self.counts['frames_ok'] += 1
        if self.last_state_seq is not None:
            self.counts['lost_frames'] += (state.seq - self.last_state_seq - 1) % 256
        self.last_state_seq, self.last_state_s = state.seq, now
        self.last_sample = state.sample
        self.on_state(state, now)

    def _count(self, item) -> None:
        if isinstance(item, pr.ProtocolError):
            self.counts[item.kind] += 1
        elif not isinstance(item, pr.HelloAck):   # a late HELLO_ACK is harmless
            self.counts['unknown_frames'] += 1

    def _down(self, why: str) -> None:
        self.up = False
        self.last_fault = f'link down: {why}'
        self.on_event(self.last_fault)
        with self.write_lock:
            port, self.port = self.port, None
        if port is not None:
            port.close()

    def _reconnect(self) -> None:
        try:
            self._open()
            self._handshake()
        except LinkError as exc:
            self.last_fault = str(exc)
            if self.port is not None:
                self.port.close()
                self.port = None
            self.stopping.wait(RETRY_S)
            return
        self.reader = pr.FrameReader()
        self.counts['reconnects'] += 1

    # --- commands ---------------------------------------------------------------------
    def send_command(self, sample: int, enable: bool, knee: int, hip: int):
        """Send one COMMAND (torques in counts of 1e-4 N·m); its seq, or None if not sent."""
        seq = self.command_seq % 256
        frame = pr.Command(seq=seq, sample=sample % 65536, enable=enable, knee=knee, hip=hip)
        if not self._write(pr.encode_frame(frame)):
            return None
        self.command_seq += 1
        self.counts['commands_sent'] += 1
        return seq

    def _write(self, data: bytes) -> bool:
        with self.write_lock:
            port = self.port
            if port is None:
                return False
            try:
                port.write(data)
            except (serial.SerialException, OSError, TypeError):
                return False   # the reader thread notices and reconnects
        return True

    def counters(self) -> dict:
        out = dict(self.counts, link='up' if self.up else 'down', last_fault=self.last_fault)
        if self.status is not None:
            out.update(nucleo_crc_errors=self.status.crc_errors,
                       nucleo_cobs_errors=self.status.cobs_errors,
                       nucleo_other_errors=self.status.other_errors,
                       nucleo_watchdog_trips=self.status.watchdog_trips)
        return out
