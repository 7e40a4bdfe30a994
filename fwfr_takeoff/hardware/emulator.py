"""
A Nucleo on a pseudo-terminal: the firmware core (C, via ctypes) on a simulated robot.

Where no C compiler is present, the Python twin of the firmware logic (firmware_twin.py,
tested byte for byte against the C core) runs instead, and the emulator says so.

Each 2 ms cycle, on a steady clock: the bytes the PC wrote reach the firmware's UART
receive path; the firmware reads the sensors (the true plant's angles, with the profile's
noise, as counts through the calibration's mounting), applies its command (watchdog,
limits, enable) and writes STATE (and STATUS); the torques it applies act on the plant
through the profile's actuators (the ESCON's 200 Hz loop, the hip's clearance) over the
cycle. The wire is charged: at the configured baud rate (230400 by default, 10 bits a byte
in 8N1) a frame reaches the other side when its last byte has crossed, one frame after the
other each way, so a STATE (20 bytes) arrives 0.87 ms after its cycle began and a COMMAND
(13 bytes) 0.56 ms after the PC wrote it; the firmware takes it at its next cycle. The PC's
bytes are read as they come (not once a cycle), so their arrival time is the wire's. The
USB of the ST-LINK's virtual COM port adds latency on the real board that is not modelled
here (`--latency-ms` adds some). The claw holds the robot at the scenario's initial pose
until the firmware first applies torques (an enabled command): the graph's first answers
can take tens of ms while its endpoints warm up, and a robot released before would start
to fall unheld. The
delay of the real link is the link's own: the profile's modelled delays are not added.

Faults (for the bridge's tests and rehearsals): corrupt bytes either way, dropped frames
from the Nucleo, added latency, a freeze of the link (no bytes either way while the
firmware runs on, so its watchdog acts), and the port closed and reopened (a new
pseudo-terminal; `link` always points at the current one).
"""
from __future__ import annotations

import gc
import math
import os
import select
import termios
import time
import tty
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.bridge.calibration import Calibration
from ..core.bridge.protocol import (COMMAND, TORQUE_UNIT, Command, FrameReader, Hello, State,
                                    decode_frame, wire_length)
from ..core.sim.actuators import LateAnswers
from ..core.sim.held_robot import HeldRobot
from ..core.sim.scenario import Scenario
from .firmware import FirmwareBuildError
from .firmware_core import Board, FirmwareCore
from .firmware_twin import FirmwareTwin


WATCHDOG_S = 0.05   # the firmware's watchdog_ms (PROTOCOL.md), in cycles of the scenario
BAUD = 230400       # the link's speed (PROTOCOL.md)
BITS_PER_BYTE = 10  # 8N1: a start bit, 8 data bits, a stop bit


class LinkTrace:
    """
    The board's side of `run --trace`, per sample.

    When the Nucleo's cycle was due and when it ran, when the STATE's last byte was written
    to the port, when the COMMAND answering it was read off the port, and by when that
    COMMAND had to be read to act on its cycle.

    Samples are the STATEs' 16-bit counters; `rows()` turns them into the graph's stamps:
    the first enabled COMMAND answers the run's sample 0 (the bridge's start), so stamp =
    ((sample - its sample) mod 2**16) * period. The first session only (a reconnect starts
    the counter again).
    """

    def __init__(self, period_s: float, command_wire_s: float):
        self.period_ns = round(period_s * 1e9)
        self.command_wire_ns = round(command_wire_s * 1e9)
        self.events: list = []   # (sample, event, monotonic ns)
        self.start_sample = None
        self.answer_cycles = None
        self.reader = FrameReader()

    def cycle(self, sample: int, due_s: float, ran_s: float) -> None:
        self.events += [(sample, 'tick', round(due_s * 1e9)),
                        (sample, 'cycle', round(ran_s * 1e9))]

    def state_out(self, sample: int, at_s: float) -> None:
        self.events.append((sample, 'state_out', round(at_s * 1e9)))

    def from_pc(self, data: bytes, at_s: float) -> None:
        """Note the PC's bytes, as read off the port at at_s (s)."""
        for frame in self.reader.feed(data):
            if isinstance(frame, Hello) and self.answer_cycles is None:
                self.answer_cycles = frame.answer_cycles
            elif isinstance(frame, Command):
                if self.start_sample is None and frame.enable:
                    self.start_sample = frame.sample
                self.events.append((frame.sample, 'command_in', round(at_s * 1e9)))

    def rows(self) -> list:
        """[(event, stamp_ns, monotonic_ns)], with 'deadline': the last read on time."""
        if self.start_sample is None or self.answer_cycles is None:
            return []
        rows, cycles = [], {}
        for sample, event, at_ns in self.events:
            k = (sample - self.start_sample) % 65536
            if k >= 32768:   # before the run's sample 0
                continue
            rows.append((event, k * self.period_ns, at_ns))
            if event == 'cycle':
                cycles.setdefault(k, at_ns)
        # the COMMAND's bytes must have crossed the wire before the cycle that applies it
        rows += [('deadline', k * self.period_ns,
                  cycles[k + self.answer_cycles] - self.command_wire_ns)
                 for k in cycles if k + self.answer_cycles in cycles]
        return rows

    def write(self, path: Path) -> None:
        with open(path, 'w') as out:
            out.write('node,event,stamp_ns,monotonic_ns\n')
            out.writelines(f'nucleo,{e},{s},{t}\n' for e, s, t in self.rows())


@dataclass
class Faults:
    """Fault injection; rates are probabilities, times in s, durations in ms."""

    corrupt_rate: float = 0.0     # per byte, either way
    drop_rate: float = 0.0        # per frame sent by the Nucleo
    latency_ms: float = 0.0       # added to each direction
    freeze_at: float = -1.0       # the link stops at this time (s after the first HELLO)
    freeze_ms: float = 0.0
    reopen_at: float = -1.0       # the port closes at this time and reopens 0.3 s later
    encoder_fault_rate: float = 0.0   # per cycle: the encoders answer with an error
    late_share: float = 0.0       # share of the cycles in which the PC's bytes are held back

    def __post_init__(self):
        for name in ('corrupt_rate', 'drop_rate', 'encoder_fault_rate'):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f'{name} must be within 0..1, got {getattr(self, name)}')
        if self.latency_ms < 0 or self.freeze_ms < 0:
            raise ValueError('latency and freeze durations must be >= 0 ms')
        if not 0.0 <= self.late_share <= 0.9:
            raise ValueError(f'late_share must be within 0..0.9, got {self.late_share}')


class NucleoEmulator:
    """The emulated board; `run()` serves the port until stopped."""

    REOPEN_AFTER_S = 0.3

    def __init__(self, scenario: Scenario, calibration: Calibration = Calibration(),
                 faults: Faults = Faults(), link: Path | None = None, seed: int = 0,
                 report=print, firmware: str = 'auto', baud: int = BAUD,
                 record_truth: bool = False, record_trace: bool = False):
        if scenario.model.n != 3:
            raise ValueError(f'the prototype has 3 joints; scenario {scenario.name} has '
                             f'{scenario.model.n}')
        self.calibration = calibration
        self.faults = faults
        if baud < 0:
            raise ValueError(f'baud must be > 0 (or 0: bytes cross at once), got {baud}')
        self.byte_s = BITS_PER_BYTE / baud if baud else 0.0   # s per byte on the wire
        self.wire_free = {'up': 0.0, 'down': 0.0}   # when each direction's wire is idle (s)
        self.link_up = True
        self.link = link
        self.report = report
        self.rng = np.random.default_rng(seed)
        self.noise_std = math.radians(scenario.params['sensors.noise_std_deg'])
        self.period = scenario.sample_period
        limits = [round(limit / TORQUE_UNIT) for limit in scenario.torque_limits]
        self.board = Board()
        config = dict(period_us=round(self.period * 1e6),
                      watchdog_cycles=max(1, round(WATCHDOG_S / self.period)),
                      knee_limit=limits[0], hip_limit=limits[1])
        self.core = self._firmware(firmware, config)
        self.robot = HeldRobot(scenario)
        # stalls of 1-3 cycles of a busy PC (the actuators' model of them, on the link)
        self.late = LateAnswers(faults.late_share, 3, [seed])
        # (the STATE's cycle counter, q, dq) of every cycle that sent a STATE, if recording
        self.truth: list | None = [] if record_truth else None
        self.trace = (LinkTrace(self.period, wire_length(COMMAND) * self.byte_s)
                      if record_trace else None)
        self.due = 0.0   # steady time (s) the current cycle was due at
        self.master = -1
        self.path = ''
        self.to_nucleo: deque = deque()    # (due time, bytes) with the added latency
        self.to_pc: deque = deque()
        self.started_at = None             # steady time of the first byte from the PC
        self.frozen_since = None
        self.cycles_run = 0                # cycles of the board since it started
        self.frozen_at_cycle = 0
        self.zeroed_after_freeze = None    # board cycles from the freeze to zero torque
        self.closed_since = None
        self.events: list = []
        self.open_port()

    def _firmware(self, choice: str, config: dict):
        """Build the C core (`c`), its Python twin (`python`), or the C core if it can (`auto`)."""
        if choice not in ('auto', 'c', 'python'):
            raise ValueError(f'firmware must be auto, c or python, got {choice!r}')
        if choice != 'python':
            try:
                return FirmwareCore(self.board, **config)
            except FirmwareBuildError as exc:
                if choice == 'c':
                    raise
                self.report(f'nucleo-emulator: the C core does not build here ({exc}); '
                            'the Python twin of the firmware runs instead')
        return FirmwareTwin(self.board, **config)

    # --- the port --------------------------------------------------------------------
    def open_port(self) -> None:
        """Open a new pseudo-terminal in raw mode and point `link` at it atomically."""
        master, slave = os.openpty()
        tty.setraw(slave, termios.TCSANOW)
        os.set_blocking(master, False)
        self.master, self.path = master, os.ttyname(slave)
        # edge-triggered: a wait reports the PC's bytes once the tty layer has them, and
        # never asks the port whether any came (see _pc_bytes_waiting)
        self.poller = select.epoll()
        self.poller.register(master, select.EPOLLIN | select.EPOLLET)
        self._slave = slave   # held open so the master never sees a hang-up between users
        if self.link:
            temporary = self.link.with_name(self.link.name + '.new')
            temporary.unlink(missing_ok=True)
            temporary.symlink_to(self.path)
            temporary.replace(self.link)
        self.report(f'nucleo-emulator: serial port {self.path}'
                    + (f' (link {self.link})' if self.link else ''))

    def close_port(self) -> None:
        if self.master >= 0:
            self.poller.close()
        for fd in (self.master, self._slave):
            if fd >= 0:
                os.close(fd)
        self.master = self._slave = -1

    # --- one cycle -------------------------------------------------------------------
    def _corrupt(self, data: bytes) -> bytes:
        rate = self.faults.corrupt_rate
        if not rate or not data:
            return data
        hits = self.rng.random(len(data)) < rate
        if not hits.any():
            return data
        out = np.frombuffer(data, dtype=np.uint8).copy()
        out[hits] ^= self.rng.integers(1, 256, hits.sum()).astype(np.uint8)
        return out.tobytes()

    def _drop_frames(self, data: bytes) -> bytes:
        if not self.faults.drop_rate or not data:
            return data
        frames = data.split(b'\x00')[:-1]
        kept = [f for f in frames if self.rng.random() >= self.faults.drop_rate]
        return b''.join(f + b'\x00' for f in kept)

    def _on_wire(self, direction: str, now: float, size: int) -> float:
        """Return when the last of `size` bytes sent at `now` (s) has crossed the wire."""
        start = max(now, self.wire_free[direction])
        self.wire_free[direction] = start + size * self.byte_s
        return self.wire_free[direction] + self.faults.latency_ms / 1e3

    def _pc_bytes_waiting(self, timeout_s: float) -> bool:
        """
        Wait up to timeout_s (s) for bytes from the PC; tell whether some came.

        Why epoll, edge-triggered, and one read per report: a pseudo-terminal's bytes reach
        its reader through a kernel worker on the ordinary scheduler, and both a poll that
        finds no input (select's, on its timeout) and a read that finds none (the last of
        a read-until-empty loop) wait for that worker to finish (the tty layer's
        tty_buffer_flush_work). Beside a CPU-bound process the worker waits for a core, and
        the emulator, which stands for a board whose cycle nothing delays, lost 0.5-4 ms at
        its ticks (traced: 57 of 143 late answers in 20 s beside a hog). An edge-triggered
        epoll reports only bytes the tty layer already has, and its timeout never polls.
        The wait itself is select's on the epoll (epoll's own timeout counts in whole ms).
        """
        if self.master < 0:
            return False
        if timeout_s > 0:
            select.select([self.poller], [], [], timeout_s)
        return bool(self.poller.poll(0))

    def _read_pc(self, now: float) -> None:
        """Take the PC's bytes that were reported (one read each: see _pc_bytes_waiting)."""
        chunk = 65536
        while self.master >= 0:
            try:
                data = os.read(self.master, chunk)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:   # nobody has the port open: nothing to read
                break
            if not data:
                break
            if self.started_at is None:
                self.started_at = now
            if self.trace is not None:
                self.trace.from_pc(data, now)
            if self.link_up:   # bytes written into a frozen link are lost, not delayed
                self.to_nucleo.append((self._on_wire('down', now, len(data)), data))
            if len(data) < chunk:   # all the port had: a read more would wait (see above)
                break

    def _deliver(self, now: float) -> None:
        if self.late.next()[0]:   # the PC stalls: its answers reach the firmware later
            return
        while self.to_nucleo and self.to_nucleo[0][0] <= now:
            self.core.receive(self._corrupt(self.to_nucleo.popleft()[1]))

    def _flush(self, now: float) -> None:
        while self.to_pc and self.to_pc[0][0] <= now and self.master >= 0:
            due, data, sample = self.to_pc[0]
            try:
                written = os.write(self.master, data)
            except OSError:     # the PC is not reading and its buffer is full, or the
                self.to_pc.clear()  # port is gone: a UART's bytes are lost, not queued
                break
            if written < len(data):
                self.to_pc[0] = (due, data[written:], sample)
                break
            self.to_pc.popleft()
            if self.trace is not None and sample is not None:
                self.trace.state_out(sample, time.monotonic())

    def _sense(self) -> None:
        q = self.robot.q + (self.noise_std * self.rng.standard_normal(3)
                            if self.noise_std else 0.0)
        self.board.theta1, self.board.theta2, self.board.hip = self.calibration.counts(q)
        rate = self.faults.encoder_fault_rate
        self.board.encoder_fault = bool(rate) and bool(self.rng.random() < rate)

    def _faults_at(self, now: float) -> bool:
        """Apply the timed faults; return True while the link carries bytes."""
        if self.started_at is None:
            return True
        t = now - self.started_at
        f = self.faults
        if f.reopen_at >= 0 and self.closed_since is None and t >= f.reopen_at:
            self.closed_since = now
            self.close_port()
            self.to_pc.clear()
            self.to_nucleo.clear()
            self.event(f'port closed at t = {t:.3f} s')
            f.reopen_at = -1.0
        if self.closed_since is not None:
            if now - self.closed_since < self.REOPEN_AFTER_S:
                return False
            self.closed_since = None
            self.open_port()
            self.event(f'port reopened at t = {t:.3f} s')
        if f.freeze_at >= 0 and t >= f.freeze_at:
            if self.frozen_since is None:
                self.frozen_since, self.frozen_at_cycle = now, self.cycles_run
                self.event(f'link frozen at t = {t:.3f} s for {f.freeze_ms:g} ms')
            if self.zeroed_after_freeze is None and not self.board.enabled:
                # in the board's own time (its cycles), which a stalled PC does not stretch
                self.zeroed_after_freeze = self.cycles_run - self.frozen_at_cycle
                self.event(f'torques zero {self.zeroed_after_freeze * self.period * 1e3:.1f} '
                           'ms of the board\'s cycles after the '
                           'freeze (watchdog)')
            if now - self.frozen_since < f.freeze_ms / 1e3:
                return False
            f.freeze_at = -1.0
            self.event(f'link back at t = {t:.3f} s')
        return True

    def event(self, text: str) -> None:
        self.events.append(text)
        self.report(f'nucleo-emulator: {text}')

    def step(self, now: float) -> None:
        """One 2 ms cycle of the board at steady time `now` (s)."""
        self.cycles_run += 1
        self.board.time_us = int(now * 1e6)
        self.link_up = self._faults_at(now)
        if self._pc_bytes_waiting(0.0):
            self._read_pc(now)
        if not self.link_up:
            self.to_nucleo.clear()
        self._deliver(now)
        self._sense()
        self.core.cycle()
        output = bytes(self.board.output)   # HELLO_ACK from receive(), STATE from cycle()
        self.board.output.clear()
        states = self._states(output)
        if self.truth is not None:
            self.truth += [(state.sample, *self.robot.q, *self.robot.dq) for state in states]
        if self.trace is not None and states:
            self.trace.cycle(states[0].sample, self.due, now)
        if self.link_up and output:
            # frame by frame: the PC can use a frame once its last byte is in; a STATE's
            # sample goes with it for the trace (None: another frame, or one corrupted)
            for frame in self._corrupt(self._drop_frames(output)).split(b'\x00')[:-1]:
                state = self._states(frame + b'\x00') if self.trace is not None else []
                self.to_pc.append((self._on_wire('up', now, len(frame) + 1), frame + b'\x00',
                                   state[0].sample if state else None))
        # the UART sends STATE in the cycle it was read, before the emulated physics of the
        # period (on the robot they run beside each other, not one after the other)
        self._flush(now)
        self.robot.cycle(np.array([self.board.knee, self.board.hip_torque]) * TORQUE_UNIT
                         if self.board.enabled else None)

    def _states(self, output: bytes) -> list:
        """Return the STATE frames of the firmware's output of a cycle (a bad frame: none)."""
        if self.truth is None and self.trace is None:
            return []
        states = []
        for encoded in output.split(b'\x00')[:-1]:
            try:
                frame = decode_frame(encoded)
            except ValueError:   # corrupted on purpose on its way to the PC
                continue
            if isinstance(frame, State):
                states.append(frame)
        return states

    def true_states(self) -> dict:
        """Return the recorded truth: cycle (the STATEs' counter), q, dq (rad, rad/s) per STATE."""
        table = np.array(self.truth or [], dtype=float).reshape(-1, 7)
        return {'cycle': table[:, 0].astype(int), 'q': table[:, 1:4], 'dq': table[:, 4:7]}

    def run(self, duration: float | None = None, stop=lambda: False) -> dict:
        """Serve the port at the cycle rate until `duration` (s) or stop(); return counters."""
        # what start-up allocated (numpy, the firmware, the robot) is never collected
        # again: a full collection walked it in 7-9 ms, four cycles of the board
        gc.collect()
        gc.freeze()
        start = time.monotonic()
        next_tick = start
        try:
            while not stop() and (duration is None or time.monotonic() - start < duration):
                now = time.monotonic()
                if now >= next_tick:
                    self.due = next_tick
                    self.step(now)
                    next_tick += self.period
                    if now - next_tick > 0.1:   # far behind (a stalled machine): do not race
                        next_tick = now
                    continue
                # between cycles: frames reach the PC when the wire has carried them, and
                # the PC's bytes are taken as they come (their time on the wire starts then)
                self._flush(now)
                wake = min(next_tick, self.to_pc[0][0]) if self.to_pc else next_tick
                if self.master >= 0:
                    if self._pc_bytes_waiting(wake - now):
                        self._read_pc(time.monotonic())
                else:
                    time.sleep(max(0.0, wake - now))
        finally:
            self.close_port()
            if self.link and self.link.is_symlink() and os.readlink(self.link) == self.path:
                self.link.unlink()   # only our own: another emulator may have taken the name
        return self.summary()

    def summary(self) -> dict:
        out = dict(self.core.counters(), cycles=self.robot.cycles, events=list(self.events),
                   theta_deg=[round(math.degrees(v), 3) for v in self.robot.q])
        if self.zeroed_after_freeze is not None:
            out['zeroed_after_freeze_ms'] = round(self.zeroed_after_freeze * self.period * 1e3,
                                                  1)
        return out
