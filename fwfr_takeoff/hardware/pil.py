"""
Firmware in the loop: the board's own image under QEMU, the robot's plant on its USART3.

`make -C firmware pil` builds the NUCLEO-F446RE's firmware for QEMU's netduinoplus2 (an
STM32F405: the same USARTs, timers and interrupts), differing only in board.c's seams.
QEMU runs it with its USART2 (the ST-LINK's virtual COM port on the board) on a
pseudo-terminal, for the serial bridge exactly as a board's port, and its USART3 on a Unix
socket to `PilPlant`, which stands for the robot's sensors and drives
(firmware/pil/pil_link.h: the messages):

- the two AS5047 encoders answer their SPI frames as the parts do (the answer to a frame is
  the result of the command before it: READ ANGLE, then NOP clocks the angle out, with
  even parity in bit 15 and the error flag in bit 14);
- the hip's potentiometer answers the ADC with its 12-bit count;
- the ESCON's PWM set value and enable, and the hip drive's Jrk G2 frames, are decoded back
  into torques by the inverse of the firmware's own formulas (fwfr_drives.c), so their
  resolution is the robot's;
- the robot is `HeldRobot` (the Nucleo emulator's: the profile's chain and actuators, held
  by the claw until the torques are first enabled), read through the profile's sensor
  noise and the calibration's mounting, one sample period per cycle of the image: the
  θ1 encoder's READ ANGLE frame starts a cycle, and the torques the image set in the cycle
  before act over the period that ends there. The plant keeps the image's cycle, not the
  host's clock.

QEMU runs with -icount shift=0 (one instruction a nanosecond of virtual time while the CPU
runs; while it sleeps in WFI, virtual time follows the host's), so the image's cycle
counter (SysTick at QEMU's 168 MHz CPU clock) counts instructions, and each 'C' message
gives a cycle's cost less its waits for the plant's answers.
"""
from __future__ import annotations

import ctypes
import math
import os
import re
import selectors
import shutil
import socket
import struct
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..children import ends_with_parent
from ..core.bridge.calibration import Calibration
from ..core.sim.held_robot import HeldRobot
from ..core.sim.scenario import Scenario
from .firmware import FIRMWARE, FirmwareBuildError

# board.h: the drives' full scales (1e-4 N·m); test_pil.py holds them to the header
KNEE_FULL_SCALE = 6000
HIP_FULL_SCALE = 2000
TORQUE_UNIT = 1e-4          # N·m per unit of the firmware's torques
JRK_SPAN = 600              # fwfr_drives.h FWFR_JRK_SPAN
JRK_STOP = 0xFF
AS5047_READ_ANGLE = 0xFFFF
QEMU_CPU_HZ = 168_000_000   # netduinoplus2's system clock: SysTick's
QEMU_TIMER_HZ = 1_000_000_000   # board.h BOARD_PIL_TIMER_HZ: QEMU's STM32 timers
PWM_PERIOD_TICKS = QEMU_TIMER_HZ // 5000   # TIM3's period for the ESCON (BOARD_PWM_HZ)
# built where the user's cache is (the firmware's folder may be an installed, read-only one)
BUILD = Path(os.environ.get('XDG_CACHE_HOME', Path.home() / '.cache')) / 'fwfr_takeoff' / \
    'firmware-build'
IMAGE = BUILD / 'pil' / 'fwfr_nucleo_f446re_pil.elf'
QEMU = 'qemu-system-arm'
# message lengths after the type byte
_LENGTHS = {ord('S'): 3, ord('A'): 0, ord('E'): 9, ord('C'): 10}


class PilError(RuntimeError):
    """What keeps a firmware-in-the-loop run from starting or going on (one line)."""


def parity_frame(value: int) -> int:
    """Return an AS5047 answer frame: 15 bits of value, bit 15 the even parity over all 16."""
    value &= 0x7FFF
    return value | (0x8000 if bin(value).count('1') % 2 else 0)


def escon_torque(compare: int, period: int) -> float:
    """Return the knee torque (N·m) of the ESCON's PWM: 10 % of the period -full scale, 90 % +."""
    if period <= 0:
        return 0.0
    return (compare / period - 0.5) / 0.4 * KNEE_FULL_SCALE * TORQUE_UNIT


class Drives:
    """
    The robot's torques for the image's set_torques(knee, hip, enabled): its own drive code.

    The firmware's fwfr_escon_compare and fwfr_jrk_command (firmware/src/fwfr_drives.c, the
    host build through ctypes) turn the torque counts into the ESCON's PWM compare (TIM3's
    period at QEMU's timer clock) and the Jrk's frame, and `escon_torque` and `jrk_torque`
    read them back as the plant does: so an offline re-run gives the robot the torques of
    the drives' resolution, as the image did.
    """

    def __init__(self):
        from .firmware import build_library
        self.lib = ctypes.CDLL(str(build_library()))
        self.lib.fwfr_escon_compare.restype = ctypes.c_uint32
        self.lib.fwfr_escon_compare.argtypes = (ctypes.c_int16, ctypes.c_int16, ctypes.c_uint32)
        self.lib.fwfr_jrk_command.restype = ctypes.c_size_t
        self.lib.fwfr_jrk_command.argtypes = (ctypes.c_int16, ctypes.c_int16, ctypes.c_int,
                                              ctypes.c_char_p)

    def torques(self, knee: int, hip: int) -> np.ndarray:
        """Return the enabled drives' torque (N·m) for the counts (1e-4 N·m, clamped)."""
        compare = self.lib.fwfr_escon_compare(knee, KNEE_FULL_SCALE, PWM_PERIOD_TICKS)
        frame = ctypes.create_string_buffer(2)
        length = self.lib.fwfr_jrk_command(hip, HIP_FULL_SCALE, 1, frame)
        return np.array([escon_torque(compare, PWM_PERIOD_TICKS),
                         jrk_torque(frame.raw[:length]) or 0.0])


def jrk_torque(frame: bytes) -> float | None:
    """Return the hip torque (N·m) of a Jrk G2 frame; None for "motor off" (or no valid frame)."""
    if len(frame) == 2 and frame[0] & 0xE0 == 0xC0:
        target = (frame[0] & 0x1F) | (frame[1] << 5)
        return (target - 2048) / JRK_SPAN * HIP_FULL_SCALE * TORQUE_UNIT
    return None


@dataclass
class PilPlant:
    """The robot behind the image's sensors and drives; `serve` answers its messages."""

    scenario: Scenario
    calibration: Calibration = field(default_factory=Calibration)
    seed: int = 0
    stops_at_cycle: int | None = None   # fault injection: no answer from this cycle on

    def __post_init__(self):
        self.robot = HeldRobot(self.scenario)
        self.rng = np.random.default_rng(self.seed)
        self.noise_std = math.radians(self.scenario.params['sensors.noise_std_deg'])
        self.counts = self.calibration.counts(self.robot.q)
        self.pending = [0, 0]        # each encoder's answer to its next frame
        self.knee = 0.0              # N·m, the ESCON's set value
        self.hip = None              # N·m, the Jrk's target; None: motor off
        self.enabled = False         # the ESCON's enable line
        self.cycles = 0              # cycles of the image that read the sensors
        self.costs: list = []        # (cycle ticks, of them waiting), per cycle that read
        self.read_since_cost = False   # a cycle of a session reads; one before it does not
        self.truth: list = []        # (cycle, q, dq) the sensors read, per cycle
        # cycle -> its sample in the image's session: a HELLO (one the bridge sent again
        # while the first one's answer was on its way, on a busy PC) restarts the session,
        # so a count of cycles here is not the sample the image's STATEs name
        self.samples: dict = {}
        self.drives: list = []       # (cycle, enabled, knee, hip N·m) acting over it
        self.messages = 0

    # --- one message ----------------------------------------------------------------
    def _start_cycle(self) -> None:
        if self.cycles:   # the torques of the cycle before act over the period now ending
            torque = None if not self.enabled else np.array([self.knee, self.hip or 0.0])
            self.drives.append((self.cycles - 1, self.enabled, self.knee, self.hip or 0.0))
            self.robot.cycle(torque)
        q = self.robot.q + (self.noise_std * self.rng.standard_normal(3)
                            if self.noise_std else 0.0)
        self.counts = self.calibration.counts(q)
        self.truth.append((self.cycles, *self.robot.q, *self.robot.dq))
        self.cycles += 1

    def answer(self, kind: int, payload: bytes) -> bytes:
        """Take one message of the image; return the bytes it waits for (or none)."""
        self.messages += 1
        if kind == ord('S'):
            encoder, frame = payload[0], struct.unpack('<H', payload[1:3])[0]
            if encoder > 1:
                raise PilError(f'the image asked for encoder {encoder}; it has two')
            if encoder == 0 and frame == AS5047_READ_ANGLE:
                if self.stops_at_cycle is not None and self.cycles >= self.stops_at_cycle:
                    raise PilError(f'stopped answering at cycle {self.cycles} (asked to)')
                self._start_cycle()
                self.read_since_cost = True
            reply = self.pending[encoder]
            self.pending[encoder] = parity_frame(self.counts[encoder]) \
                if frame == AS5047_READ_ANGLE else parity_frame(0)
            return struct.pack('<H', reply)
        if kind == ord('A'):
            return struct.pack('<H', self.counts[2])
        if kind == ord('E'):
            compare, period, enable = struct.unpack('<IIB', payload)
            self.knee, self.enabled = escon_torque(compare, period), bool(enable)
        elif kind == ord('H'):
            self.hip = jrk_torque(payload)
        elif kind == ord('C'):
            if self.read_since_cost:   # a cycle of a session, not the idle one before it
                ticks, waited, sample = struct.unpack('<IIH', payload)
                self.costs.append((ticks, waited))
                self.samples[self.cycles - 1] = sample
            self.read_since_cost = False
        return b''

    def take(self, buffer: bytearray) -> bytes:
        """Answer every whole message at the front of buffer (consumed); the answers."""
        out = bytearray()
        while buffer:
            kind = buffer[0]
            if kind == ord('H'):   # a length byte, then that many
                if len(buffer) < 2 or len(buffer) < 2 + buffer[1]:
                    break
                total, payload = 2 + buffer[1], bytes(buffer[2:2 + buffer[1]])
            elif kind in _LENGTHS:
                total = 1 + _LENGTHS[kind]
                if len(buffer) < total:
                    break
                payload = bytes(buffer[1:total])
            else:
                raise PilError(f'the image sent a message of unknown type {kind:#04x} on '
                               'its plant link')
            del buffer[:total]
            out += self.answer(kind, payload)
        return bytes(out)

    # --- the link ---------------------------------------------------------------------
    def serve(self, link: socket.socket, stop=lambda: False) -> None:
        """Answer the image on `link` until it closes or stop() (checked every 0.1 s)."""
        link.setblocking(False)
        selector = selectors.DefaultSelector()
        selector.register(link, selectors.EVENT_READ)
        buffer = bytearray()
        try:
            while not stop():
                if not selector.select(0.1):
                    continue
                data = link.recv(65536)
                if not data:
                    return
                buffer += data
                reply = self.take(buffer)
                if reply:
                    link.sendall(reply)
        except (BrokenPipeError, ConnectionResetError):
            return   # QEMU went away mid-answer: the link closed, as recv's b'' says
        finally:
            selector.close()

    # --- what it measured -------------------------------------------------------------
    def cost_instructions(self) -> np.ndarray:
        """Each cycle's cost in instructions, less the waits for the plant (-icount shift=0)."""
        if not self.costs:
            return np.zeros(0)
        ticks = np.array(self.costs, dtype=float)
        return (ticks[:, 0] - ticks[:, 1]) * 1e9 / QEMU_CPU_HZ

    def true_states(self) -> dict:
        """
        Return the truth per cycle: cycle, q, dq; and the drives.

        cycle: its sample in the image's session, as its STATE names it (-1 for a cycle the
        image reported none of). drive_cycle, enabled, torque (N·m): what acted over each
        cycle's period (cycle as above). A session the bridge restarted at its start leaves
        earlier cycles of the same samples: the last of a sample's cycles is the one the
        log holds.
        """
        table = np.array(self.truth or [], dtype=float).reshape(-1, 7)
        drives = np.array(self.drives or [], dtype=float).reshape(-1, 4)

        def samples(cycles):
            return np.array([self.samples.get(int(c), -1) for c in cycles], dtype=int)
        return {'cycle': samples(table[:, 0]), 'q': table[:, 1:4], 'dq': table[:, 4:7],
                'drive_cycle': samples(drives[:, 0]), 'enabled': drives[:, 1].astype(bool),
                'torque': drives[:, 2:4]}


def qemu_command(image: Path, plant_socket: Path, icount: bool = True) -> list:
    """Return the QEMU command line: USART1 unused, USART2 a pty (the PC), USART3 the plant."""
    return [QEMU, '-M', 'netduinoplus2', '-nographic', '-monitor', 'none',
            '-serial', 'null', '-serial', 'pty',
            '-serial', f'unix:{plant_socket},server=on,wait=on',
            *(['-icount', 'shift=0,align=off,sleep=on'] if icount else []),
            '-kernel', str(image)]


def build_image() -> Path:
    """Build the PIL image with make into BUILD (current if its sources did not change)."""
    for tool in ('make', 'arm-none-eabi-gcc', QEMU):
        if shutil.which(tool) is None:
            raise FirmwareBuildError(f'{tool} is not on PATH (scripts/arm_toolchain.sh installs '
                                     'the Cortex-M toolchain and QEMU)')
    result = subprocess.run(['make', '-s', '-C', str(FIRMWARE), 'pil', f'BUILD={BUILD}'],
                            capture_output=True, text=True)
    if result.returncode != 0 or not IMAGE.is_file():
        raise FirmwareBuildError('make -C firmware pil failed:\n' + result.stdout
                                 + result.stderr)
    return IMAGE


class Qemu:
    """QEMU running the image: its PC port (a pty) once the plant is connected."""

    STARTUP_S = 10.0

    def __init__(self, image: Path, folder: Path, icount: bool = True):
        self.socket_path = folder / 'plant.sock'
        self.socket_path.unlink(missing_ok=True)
        self.log_path = folder / 'qemu.log'
        self.log = open(self.log_path, 'w')
        self.process = subprocess.Popen(qemu_command(image, self.socket_path, icount),
                                        stdout=self.log, stderr=subprocess.STDOUT,
                                        stdin=subprocess.DEVNULL,
                                        preexec_fn=ends_with_parent())
        (folder / 'qemu.pid').write_text(str(self.process.pid))   # as the nodes' pid files
        self.port = ''

    def connect_plant(self) -> socket.socket:
        """Connect to USART3 (QEMU waits for it before it starts the image)."""
        deadline = time.monotonic() + self.STARTUP_S
        link = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        while True:
            self.check('its plant socket')
            try:
                link.connect(str(self.socket_path))
                break
            except (FileNotFoundError, ConnectionRefusedError):
                if time.monotonic() > deadline:
                    raise PilError(f'QEMU did not offer its plant socket within '
                                   f'{self.STARTUP_S:g} s ({self.log_path})') from None
                time.sleep(0.02)
        while not self.port:
            self.check('its PC port')
            found = re.search(r'(/dev/pts/\d+) \(label serial1\)', self.log_path.read_text())
            if found:
                self.port = found.group(1)
            elif time.monotonic() > deadline:
                raise PilError(f'QEMU did not say where USART2 is ({self.log_path})')
            else:
                time.sleep(0.02)
        return link

    def check(self, waiting_for: str) -> None:
        """Raise PilError if QEMU has exited (while the run waited for `waiting_for`)."""
        code = self.process.poll()
        if code is not None:
            said = self.log_path.read_text().strip().splitlines()
            raise PilError(f'QEMU exited (code {code}) before {waiting_for}'
                           + (f': {said[-1]}' if said else ''))

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self.log.close()
        self.socket_path.unlink(missing_ok=True)


def link_port(port: str, link: Path) -> None:
    """Point `link` at the pty atomically (as the emulator does)."""
    temporary = link.with_name(link.name + '.new')
    temporary.unlink(missing_ok=True)
    os.symlink(port, temporary)
    temporary.replace(link)
