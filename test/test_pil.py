"""
Firmware in the loop: the NUCLEO-F446RE's own image under QEMU's emulated STM32F4.

`make -C firmware pil` builds the board's firmware with its seams for QEMU (board.c);
`fwfr_takeoff/hardware/pil.py` runs it with the robot's sensors and drives on USART3. The
balance tests run `fwfr-takeoff pil` as a user would, the real bridge on the image's
USART2; the wire tests speak the protocol to the image directly, one rule of
firmware/PROTOCOL.md each, as they can be seen on the wire.
"""
import os
import re
import subprocess
import threading
import time
import tty
from pathlib import Path

import numpy as np
import pytest

from fwfr_takeoff.core import contract as ifc
from fwfr_takeoff.core.bridge import protocol as pr
from fwfr_takeoff.core.logs import cdr
from fwfr_takeoff.core.logs.mcap_log import read_log
from fwfr_takeoff.core.logs.runlog import calibration_of_log, series_from_log
from fwfr_takeoff.core.sim.rerun import replay_robot, rerun_controller
from fwfr_takeoff.core.sim.scenario import build_scenario, load_scenario
from fwfr_takeoff.hardware import pil
from fwfr_takeoff.ros_env import localhost_by_default
from graph_helpers import CLI, REPO, process_running

pytestmark = pytest.mark.graph

WATCHDOG_CYCLES = 25   # fwfr_default_config


@pytest.fixture(scope='module')
def image():
    """Build the PIL image, the toolchain installed where missing (as CI does)."""
    toolchain = subprocess.run(['bash', str(REPO / 'scripts' / 'arm_toolchain.sh')],
                               capture_output=True, text=True, timeout=1200)
    assert toolchain.returncode == 0, toolchain.stdout + toolchain.stderr
    return pil.build_image()


def test_the_plants_drive_constants_are_the_boards(image):
    header = (REPO / 'firmware' / 'boards' / 'nucleo_f446re' / 'board.h').read_text()
    assert f'BOARD_KNEE_FULL_SCALE {pil.KNEE_FULL_SCALE}\n' in header
    assert f'BOARD_HIP_FULL_SCALE {pil.HIP_FULL_SCALE}\n' in header
    assert f'BOARD_PIL_TIMER_HZ {pil.QEMU_TIMER_HZ}u' in header
    drives = (REPO / 'firmware' / 'include' / 'fwfr_drives.h').read_text()
    assert f'FWFR_JRK_SPAN {pil.JRK_SPAN} ' in drives


@pytest.mark.parametrize('scenario', ['paper_sim', 'paper_experiment'])
def test_the_image_holds_the_balance_for_10_s_through_the_real_bridge(image, tmp_path,
                                                                      scenario):
    """
    10 s of the image's cycles, and the same run offline: the same answers on the same cycles.

    Which cycle each answer acted on is the machine's timing (QEMU and the graph share the
    host): the log says it. Given it, the controller re-run gives the recorded commands bit
    for bit, and the robot driven by them through the drives' PWM and frames on the cycles
    the image applied them is the plant's robot bit for bit.
    """
    run = subprocess.run(CLI + ['pil', scenario, '--profile', 'prototype', '--set',
                                'timing.duration=10', '-o', str(tmp_path), '--truth',
                                str(tmp_path / 'truth.npz'), '--no-plots'],
                         capture_output=True, text=True, timeout=900,
                         env=localhost_by_default(dict(os.environ)))
    assert run.returncode == 0, run.stdout + run.stderr
    assert 'the plant: completed upright (exit 0)' in run.stdout
    log = read_log(tmp_path / f'{scenario}.mcap')
    series = series_from_log(log, 3)
    assert not log.truncated and len(series['stamps_ns']) == 5001
    scenario_of_log = build_scenario(log.parameters)
    rerun = rerun_controller(scenario_of_log, series)
    assert np.array_equal(rerun['commanded'], series['commanded'])
    robot = replay_robot(scenario_of_log, series, rerun['commanded'], calibration_of_log(log),
                         pil.Drives().torques)
    truth = np.load(tmp_path / 'truth.npz')
    rows = {int(c): i for i, c in enumerate(truth['cycle'])}
    index = [rows[int(c)] for c in series['nucleo_cycle'][1:]]
    assert np.array_equal(robot['q'][1:], truth['q'][index])
    # the image's own view of the run: the delay HELLO asked for, never earlier, and its
    # counters: every frame it took whole, no watchdog trip while the graph answered
    values = dict(cdr.decode_diagnostic_array(log.messages[ifc.DIAGNOSTICS][-1][1])[2][0][4])
    assert values['answer_cycles'] == '2' and values['reconnects'] == '0', values
    acted = series['acted_ns'] >= 0
    lags = (series['stamps_ns'][acted] - series['acted_ns'][acted]) // 2_000_000
    assert lags.min() == 2
    for counter in ('nucleo_crc_errors', 'nucleo_cobs_errors', 'nucleo_other_errors',
                    'nucleo_watchdog_trips'):
        assert values[counter] == '0', (counter, values)
    # the cycle's cost on the target, counted in instructions (deterministic under icount)
    worst = re.search(r'median (\d+), p99 (\d+), worst (\d+)', run.stdout)
    assert worst, run.stdout
    assert 1000 < int(worst.group(3)) < 84_000   # under 1 ms of the F446's 84 MHz


class PilBoard:
    """The image under QEMU with its plant; this test speaks the protocol on USART2."""

    def __init__(self, folder, scenario='paper_experiment'):
        self.qemu = pil.Qemu(pil.IMAGE, folder)
        self.plant = pil.PilPlant(load_scenario(scenario, profile='prototype'))
        self.stopping = False
        link = self.qemu.connect_plant()
        self.server = threading.Thread(target=self.plant.serve,
                                       args=(link, lambda: self.stopping), daemon=True)
        self.server.start()
        self.fd = os.open(self.qemu.port, os.O_RDWR | os.O_NOCTTY)
        tty.setraw(self.fd)
        os.set_blocking(self.fd, False)
        self.reader = pr.FrameReader()
        self.frames = []   # every frame from the image, in order
        self.seq = 0

    def send(self, frame) -> None:
        os.write(self.fd, pr.encode_frame(frame))

    def command(self, sample, enable=1, knee=0, hip=0) -> int:
        """Send a COMMAND answering `sample`; return its seq."""
        seq, self.seq = self.seq, (self.seq + 1) % 256
        self.send(pr.Command(seq, sample % 65536, bool(enable), knee, hip))
        return seq

    def read(self, seconds, until=lambda: False) -> None:
        """Take the image's frames for `seconds` (host time) or until `until()`."""
        end = time.monotonic() + seconds
        while time.monotonic() < end and not until():
            try:
                data = os.read(self.fd, 4096)
            except BlockingIOError:
                time.sleep(0.0005)
                continue
            self.frames += [f for f in self.reader.feed(data)
                            if not isinstance(f, pr.ProtocolError)]

    def read_states(self, states: int) -> None:
        """
        Take the image's frames until `states` more STATEs have come (60 s at most).

        Counted in the image's cycles, not in host time: under a loaded host QEMU's
        instruction-counted clock runs behind the wall's, and a wait of 0.3 s host time
        was 25 cycles here and fewer in CI.
        """
        wanted = len(self.of(pr.State)) + states
        self.read(60.0, until=lambda: len(self.of(pr.State)) >= wanted)
        assert len(self.of(pr.State)) >= wanted, 'the image stopped sending STATEs'

    def next_status(self) -> pr.Status:
        """Take the image's frames until a STATUS newer than every frame so far; return it."""
        taken = len(self.frames)
        self.read(60.0, until=lambda: any(isinstance(f, pr.Status) for f in self.frames[taken:]))
        newer = [f for f in self.frames[taken:] if isinstance(f, pr.Status)]
        assert newer, 'the image sent no STATUS in 60 s'
        return newer[0]

    def of(self, kind) -> list:
        return [f for f in self.frames if isinstance(f, kind)]

    def hello(self, version=2, answer_cycles=2, raw=None) -> pr.HelloAck:
        """Send HELLO every 0.1 s until a HELLO_ACK (10 s at most); return it."""
        acks = len(self.of(pr.HelloAck))
        for _ in range(100):
            os.write(self.fd, raw or pr.encode_frame(pr.Hello(0, version, answer_cycles)))
            self.read(0.1, until=lambda: len(self.of(pr.HelloAck)) > acks)
            if len(self.of(pr.HelloAck)) > acks:
                return self.of(pr.HelloAck)[-1]
        raise AssertionError('the image did not answer HELLO within 10 s')

    def answer(self, states, **command) -> None:
        """Answer each new STATE with a COMMAND until `states` more have come."""
        wanted, answered = len(self.of(pr.State)) + states, len(self.of(pr.State))
        deadline = time.monotonic() + 60
        while len(self.of(pr.State)) < wanted and time.monotonic() < deadline:
            self.read(0.002)
            for state in self.of(pr.State)[answered:]:
                self.command(state.sample, **command)
            answered = len(self.of(pr.State))
        assert len(self.of(pr.State)) >= wanted, 'the image stopped sending STATEs'

    def close(self) -> None:
        self.stopping = True
        os.close(self.fd)
        self.qemu.stop()


@pytest.fixture
def board(image, tmp_path):
    made = []

    def make(**kwargs):
        made.append(PilBoard(_folder(tmp_path / str(len(made))), **kwargs))
        return made[-1]
    yield make
    for b in made:
        b.close()


def _folder(path):
    path.mkdir(parents=True, exist_ok=True)
    return path


def test_a_silent_pc_trips_the_images_watchdog_and_the_drives_go_off(board):
    """PROTOCOL.md: watchdog_cycles (25) cycles after the last valid COMMAND, torques zero."""
    b = board()
    assert b.hello().accepted
    b.answer(200, knee=500)                     # the knee driven: enabled, on its cycle
    assert b.of(pr.State)[-1].flags & pr.ENABLED
    last = b.of(pr.State)[-1].sample            # its COMMAND is the last one sent
    b.read_states(2 * WATCHDOG_CYCLES)          # the PC goes silent
    states = [s for s in b.of(pr.State) if s.sample > last]
    tripped = next(s for s in states if s.flags & pr.WATCHDOG)
    assert not tripped.flags & pr.ENABLED
    # the last COMMAND reached the image within the cycle after its sample; 25 cycles of
    # age from there, and never before the command's own cycle of effect
    assert last + 2 <= tripped.sample <= last + 1 + WATCHDOG_CYCLES + 1, (last, tripped)
    assert all(s.flags & pr.ENABLED for s in states if s.sample < tripped.sample)
    # and the drives: the ESCON's enable low, no torque on the robot from that cycle on
    drives = {cycle: enabled for cycle, enabled, _, _ in b.plant.drives}
    assert drives[tripped.sample] is False and drives[tripped.sample - 1] is True
    assert b.next_status().watchdog_trips == 1


def _v1_hello() -> bytes:
    """Return a protocol-version-1 HELLO (3 bytes: no answer_cycles), on the wire."""
    payload = bytes([pr.HELLO, 0, 1])
    return pr.cobs_encode(payload + pr.crc16(payload).to_bytes(2, 'little')) + b'\x00'


def test_the_session_starts_at_cycle_0_and_a_status_follows_every_50th_state(board):
    b = board()
    assert b.hello().accepted
    b.read(10.0, until=lambda: len(b.of(pr.State)) > 120)
    states = b.of(pr.State)
    assert states[0].sample == 0 and [s.sample for s in states] == list(range(len(states)))
    # a STATUS comes right after the STATE of samples 0, 50, 100 of the session
    after = [b.frames[i - 1].sample for i, f in enumerate(b.frames)
             if isinstance(f, pr.Status) and i]
    assert after[:3] == [0, 50, 100]


def test_a_refused_hello_ends_the_session_and_counts_as_a_frame_taken(board):
    b = board()
    assert b.hello().accepted
    b.read_states(50)
    refused = b.hello(version=3)                 # another version: refused ...
    assert not refused.accepted and refused.version == 2
    b.read(0.3)
    # ... and the session it ran in is over: no STATE after the refusal on the wire (the
    # image takes a frame and runs a cycle in one loop, so the order is the image's)
    at = next(i for i, f in enumerate(b.frames) if f is refused)
    assert not any(isinstance(f, pr.State) for f in b.frames[at:])
    assert not b.hello(raw=_v1_hello()).accepted   # version 1 (3 bytes): refused too
    assert b.hello().accepted                    # a new session
    status = b.next_status()
    # every HELLO was a valid frame it took, the refused ones too; no error counted
    assert status.frames_ok >= 4 and status.other_errors == status.crc_errors == 0


def test_disabled_commands_keep_the_watchdog_off_and_name_themselves(board):
    b = board()
    assert b.hello().accepted
    b.answer(100, enable=0)
    states = b.of(pr.State)[40:]
    assert not any(s.flags & (pr.ENABLED | pr.WATCHDOG) for s in states)
    # command_seq names the applied command, a disabling one too (ENABLED says which)
    assert states[-1].command_seq != 0 or states[-2].command_seq != 0
    assert b.of(pr.Status)[-1].watchdog_trips == 0
    # an enable byte other than 0 and 1 enables, as a nonzero byte does
    last = b.of(pr.State)[-1].sample
    os.write(b.fd, _command_with_enable(200, last, 2, 300))
    b.read(10.0, until=lambda: any(s.command_seq == 200 for s in b.of(pr.State)))
    applied = next(s for s in b.of(pr.State) if s.command_seq == 200)
    assert applied.flags & pr.ENABLED and applied.sample == last + 2


def _command_with_enable(seq, sample, enable_byte, knee) -> bytes:
    """Return a COMMAND on the wire with any enable byte (the codec writes only 0 or 1)."""
    payload = bytes([pr.COMMAND, seq]) + (sample % 65536).to_bytes(2, 'little') \
        + bytes([enable_byte]) + knee.to_bytes(2, 'little', signed=True) + b'\x00\x00'
    return pr.cobs_encode(payload + pr.crc16(payload).to_bytes(2, 'little')) + b'\x00'


def test_after_a_trip_no_command_from_before_it_drives_again(board):
    b = board()
    assert b.hello().accepted
    b.answer(100, knee=500)
    b.read_states(2 * WATCHDOG_CYCLES)            # silent: the watchdog trips
    tripped = [s for s in b.of(pr.State) if s.flags & pr.WATCHDOG]
    assert tripped and tripped[-1].command_seq == 0 and not tripped[-1].flags & pr.ENABLED
    newest = b.of(pr.State)[-1].sample
    seq = b.command(newest, knee=700)              # one COMMAND after the trip
    b.read(10.0, until=lambda: any(s.command_seq == seq and s.flags & pr.ENABLED
                                   for s in b.of(pr.State)))
    after = [s for s in b.of(pr.State) if s.sample > newest]
    first = next(s for s in after if s.flags & pr.ENABLED)
    assert first.command_seq == seq and first.sample == newest + 2   # its own cycle
    assert not any(s.flags & pr.ENABLED for s in after if s.sample < first.sample)
    assert b.next_status().watchdog_trips >= 1


def test_of_the_due_commands_the_last_to_arrive_applies(board):
    """Take the newest by arrival: a later COMMAND for an older sample wins over an earlier."""
    b = board()
    assert b.hello().accepted
    b.answer(50, knee=100)
    newest = b.of(pr.State)[-1].sample
    first = b.command(newest, knee=200)          # for the newest sample
    second = b.command(newest - 1, knee=300)     # then one for the sample before it
    b.read(10.0, until=lambda: b.of(pr.State)[-1].sample >= newest + 3)
    applied = {s.sample: s.command_seq for s in b.of(pr.State)}
    assert applied[newest + 2] == second and first not in applied.values()


def test_beyond_its_limits_the_image_clamps_and_says_so(board):
    b = board()
    assert b.hello().accepted
    b.answer(60, knee=9000, hip=-5000)           # 0.9 and -0.5 N·m: beyond 0.6 and 0.2
    state = b.of(pr.State)[-1]
    assert state.flags & pr.CLAMPED and state.flags & pr.ENABLED
    knee, hip = b.plant.drives[-1][2:]
    assert knee == pytest.approx(0.6, abs=1e-4) and hip == pytest.approx(-0.2, abs=4e-4)


def test_corrupt_bytes_are_counted_and_the_image_goes_on(board):
    b = board()
    assert b.hello().accepted
    b.answer(50, knee=100)
    rng = np.random.default_rng(5)
    for _ in range(20):                          # garbage, and frames with a flipped bit
        os.write(b.fd, rng.integers(1, 256, 30).astype(np.uint8).tobytes() + b'\x00')
        wire = bytearray(pr.encode_frame(pr.Command(9, 0, True, 0, 0)))
        wire[4] ^= 0x04
        os.write(b.fd, bytes(wire))
        # a burst a cycle, in the image's cycles: the 20 at once, under a loaded host,
        # came in faster than the image drained its 256-byte ring, which then drops bytes
        # (12 errors counted once, the dropped bytes merging frames)
        b.answer(2, knee=100)
    b.answer(60, knee=100)                       # and the session goes on, enabled
    assert b.of(pr.State)[-1].flags & pr.ENABLED
    status = b.next_status()                     # counted after the last burst
    assert status.crc_errors + status.cobs_errors + status.other_errors >= 20, status


def _pil(tmp_path, *args, scenario='paper_experiment', duration=6.0):
    return subprocess.run(CLI + ['pil', scenario, '--profile', 'prototype', '--set',
                                 f'timing.duration={duration}', '-o', str(tmp_path),
                                 '--no-plots', *map(str, args)],
                          capture_output=True, text=True, timeout=600,
                          env=localhost_by_default(dict(os.environ)))


def _pil_killing(out: Path, pid_file: Path, after_s: float, *args: str) -> tuple:
    """
    Run a 20 s pil into out; SIGKILL the process of pid_file once its log passes after_s.

    Return (exit code, stdout, stderr) of the pil command.
    """
    proc = subprocess.Popen(CLI + ['pil', 'paper_experiment', '--profile', 'prototype',
                                   '--set', 'timing.duration=20', '-o', str(out), *args,
                                   '--no-plots'],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=localhost_by_default(dict(os.environ)))
    log = out / 'paper_experiment.mcap'
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
        try:
            clocks = read_log(log).messages.get(ifc.CLOCK, []) if log.is_file() else []
        except Exception:   # the recorder has not written its head yet
            continue
        if pid_file.is_file() and clocks and cdr.decode_clock(clocks[-1][1]) > after_s * 1e9:
            os.kill(int(pid_file.read_text()), 9)
            break
    stdout, stderr = proc.communicate(timeout=300)
    return proc.returncode, stdout, stderr


def test_the_bridge_stopped_mid_run_leaves_the_image_to_zero_the_drives(image, tmp_path):
    """The plant node (the bridge) killed mid-run: within the watchdog, the drives are off."""
    out = tmp_path / 'run'
    log = out / 'paper_experiment.mcap'
    _, stdout, stderr = _pil_killing(out, out / 'nodes' / 'plant.pid', 3.0,
                                     '--truth', str(tmp_path / 'truth.npz'))
    assert 'the plant: did not finish (exit -9)' in stdout, stdout + stderr
    truth = np.load(tmp_path / 'truth.npz')
    enabled = truth['enabled']
    on = np.flatnonzero(enabled)
    assert on.size > 1000                            # it ran, driven, for seconds
    last_on = on[-1]
    assert not enabled[last_on + 1:].any()           # and then off for good
    # the last command the bridge sent answered a sample of before the kill; it acted at
    # its sample + 2 and held for the watchdog's 25 cycles at most
    series = series_from_log(read_log(log), 3)
    last_sent = int(series['nucleo_cycle'][-1])
    assert last_on <= last_sent + 2 + WATCHDOG_CYCLES + 2, (last_on, last_sent)


def test_an_image_that_does_not_start_is_said_and_nothing_drives(image, tmp_path):
    """The board's own image (not the PIL build) hangs in QEMU on its clock's ready bits."""
    board_image = REPO / 'firmware' / 'build' / 'arm' / 'fwfr_nucleo_f446re.elf'
    subprocess.run(['make', '-s', '-C', str(REPO / 'firmware'), 'arm'], check=True,
                   capture_output=True)
    run = _pil(tmp_path, '--image', board_image, '--truth', tmp_path / 'truth.npz')
    assert run.returncode == 2, run.stdout + run.stderr
    assert 'no answer to HELLO' in run.stderr, run.stderr
    assert not np.load(tmp_path / 'truth.npz')['enabled'].any()


def test_a_plant_that_stops_answering_is_said_and_the_torques_go_off(image, tmp_path):
    run = _pil(tmp_path, '--plant-stops-at', '2', '--truth', tmp_path / 'truth.npz')
    assert run.returncode != 0, run.stdout + run.stderr
    lines = [line for line in run.stderr.splitlines() if 'plant stopped answering' in line]
    assert len(lines) == 1 and 'torques off' in lines[0], run.stderr
    log = read_log(tmp_path / 'paper_experiment.mcap')   # the log so far, readable
    flags = [cdr.decode_joint_state(d)[0] for _, d in log.messages[ifc.JOINT_STATES]]
    assert len(flags) > 500
    values = dict(cdr.decode_diagnostic_array(log.messages[ifc.DIAGNOSTICS][-1][1])[2][0][4])
    assert values, values


def test_qemu_gone_mid_run_is_said_and_the_log_is_kept(image, tmp_path):
    """The image's port closes (QEMU killed): one line, the run stops, its log readable."""
    log = tmp_path / 'paper_experiment.mcap'
    returncode, stdout, stderr = _pil_killing(tmp_path, tmp_path / 'qemu.pid', 2.0)
    assert returncode != 0, stdout + stderr
    said = [line for line in stderr.splitlines() if line.startswith('pil: QEMU exited')]
    assert len(said) == 1 and 'its log kept' in said[0], stderr
    assert len(read_log(log).messages[ifc.JOINT_STATES]) > 500


def test_qemu_does_not_outlive_a_pil_killed_outright(image, tmp_path):
    """SIGKILL to `fwfr-takeoff pil`: its QEMU goes too (it would spin a core at 100 %)."""
    proc = subprocess.Popen(CLI + ['pil', 'paper_experiment', '--profile', 'prototype',
                                   '--set', 'timing.duration=30', '-o', str(tmp_path),
                                   '--no-plots'],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env=localhost_by_default(dict(os.environ)))
    pid_file = tmp_path / 'qemu.pid'
    deadline = time.monotonic() + 120
    while not (pid_file.is_file() and (tmp_path / 'nodes' / 'plant.pid').is_file()) and \
            time.monotonic() < deadline:
        time.sleep(0.1)
    qemu = int(pid_file.read_text())
    time.sleep(1.0)
    proc.kill()
    proc.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and process_running(qemu):
        time.sleep(0.1)
    alive = process_running(qemu)
    if alive:
        os.kill(qemu, 9)
    # its `run` and the graph's nodes end with it too (PR_SET_PDEATHSIG: SIGTERM); one left
    # running would meet a later test's graph in its DDS domain
    nodes = [int(p.read_text()) for p in (tmp_path / 'nodes').glob('*.pid')]
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and any(process_running(pid) for pid in nodes):
        time.sleep(0.1)
    left = [pid for pid in nodes if process_running(pid)]
    for pid in left:
        os.kill(pid, 9)
    assert not alive, 'QEMU outlived the pil command that started it'
    assert nodes and not left, f'graph nodes {left} of {nodes} outlived the pil command'
