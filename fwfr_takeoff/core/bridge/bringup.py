"""
The bench's bring-up as computations on STATE frames (tools/commands/bringup.py talks).

What the link delivered, how the encoders read at rest, the zero offsets at a known pose,
the directions from a move, and the calibration file; no I/O here.

Directions from a torque step: from rest at the pose, a torque U on the actuated joints
accelerates the chain by q̈ = M(q)⁻¹ U, whose signs the model gives (M⁻¹'s diagonal is
positive: a joint always starts the way its own torque pushes; the passive joint goes
the way the coupling says). A channel whose counts move against the model's sign is
mounted the other way round. The step is short and small: the robot hangs, and the
response over a tenth of a second is what the first terms of its motion say.
"""
from __future__ import annotations

import math
from typing import List, Sequence

import numpy as np

from .calibration import FULL_SCALE, Calibration
from .protocol import ENCODER_COUNTS, ENCODER_FAULT, State, link_budget


class BringupError(ValueError):
    """A bench step found something that must be fixed before any torque is applied."""


def counts_of(states: Sequence[State]) -> np.ndarray:
    """Return the raw counts (θ1, θ2, hip) of the STATEs, (samples, 3), unwrapped encoders."""
    counts = np.array([(s.theta1, s.theta2, s.hip) for s in states], dtype=float)
    for i in (0, 1):   # a turn's wrap between samples is a step of about a turn
        counts[:, i] = np.unwrap(counts[:, i] * (2 * math.pi / ENCODER_COUNTS)) \
            * (ENCODER_COUNTS / (2 * math.pi))
    return counts


def link_report(states: Sequence[State], seconds: float, period_s: float) -> dict:
    """Return what a link delivered over `seconds`: STATEs, gaps in their samples, rate."""
    samples = np.array([s.sample for s in states], dtype=np.int64)
    gaps = int(np.sum((np.diff(samples) % 65536) - 1)) if len(samples) > 1 else 0
    return {'states': len(states), 'expected': int(round(seconds / period_s)),
            'missing_samples': gaps, 'rate_hz': len(states) / seconds if seconds else 0.0}


def answer_lags(sent: Sequence[tuple], states: Sequence[State]) -> List[int]:
    """
    Return, per answer the Nucleo applied, how many cycles after its sample it acted.

    sent: (seq, sample) of each COMMAND in the order sent; states: the STATEs in order of
    arrival, whose `command_seq` names the COMMAND applied in their cycle (PROTOCOL.md,
    enabling or not). With a session of answer_cycles 1 this is the link's round trip in
    cycles: an answer acts at the first cycle after it arrived, never before its sample + 1.
    The COMMANDs of seq 0 are left out: `command_seq` 0 also means that none was applied.
    """
    latest: dict = {}   # seq -> the sample of the newest COMMAND sent with it (seq wraps)
    pending = list(sent)
    lags, seen = [], set()
    for state in states:
        while pending and (pending[0][1] - state.sample) % 65536 >= 0x8000:
            seq, sample = pending.pop(0)   # sent for a sample before this STATE's
            latest[seq] = sample
        sample = latest.get(state.command_seq) if state.command_seq else None
        if sample is not None and (state.command_seq, sample) not in seen:
            seen.add((state.command_seq, sample))
            lags.append(int((state.sample - sample) % 65536))
    return lags


def answer_cycles_for(lags: Sequence[int], share: float = 0.999, most: int = 4) -> int:
    """Return the smallest answer_cycles that keeps `share` of the answers on their cycle."""
    if not lags:
        raise BringupError('no answer was applied: the round trip cannot be measured')
    lags_array = np.asarray(lags)
    for cycles in range(1, most + 1):
        if np.mean(lags_array <= cycles) >= share:
            return cycles
    return most + 1


LINK_RATES = (230400, 460800, 921600)   # the PC link's rates compared (bit/s, PROTOCOL.md)


def answers_in_time_by_rate(off_wire_ms: Sequence[float], rate_hz: float,
                            rates: Sequence[int] = LINK_RATES, most_cycles: int = 3) -> list:
    """
    Say which link rate and answer_cycles keep answers that took `off_wire_ms` on cycle.

    off_wire_ms: per answer, its time off the UART's wire (ms): the USB's or the port's
    way, the PC's read, the graph, the write. Rows [(baud, answer_cycles, pc_ms, share)]:
    pc_ms what the wire leaves of answer_cycles periods at that baud rate
    (`protocol.link_budget`), share the fraction of the answers that fit in it.
    """
    times = np.asarray(off_wire_ms, dtype=float)
    rows = []
    for baud in rates:
        for cycles in range(1, most_cycles + 1):
            pc_ms = link_budget(baud, rate_hz, cycles)['pc_ms']
            rows.append((baud, cycles, pc_ms, float(np.mean(times <= pc_ms))))
    return rows


def format_rates(rows: list, what: str, share: float = 0.999, whose: str = 'this run\'s') -> str:
    """Print answers_in_time_by_rate's rows; * marks the least answer_cycles keeping share."""
    if not rows:
        return ''
    lines = [f'  {whose} answers in time at each link rate (timed: {what}; in brackets '
             f'the time the wire leaves; * the least answer_cycles keeping {100 * share:g} %):']
    for baud in sorted({row[0] for row in rows}):
        cells = [(cycles, pc_ms, fits) for b, cycles, pc_ms, fits in rows if b == baud]
        first = next((cycles for cycles, _, fits in cells if fits >= share), None)
        lines.append(f'    {baud:>7} bit/s: ' + ', '.join(
            f'answer_cycles {cycles}: {100 * fits:.2f} % ({pc_ms:.2f} ms)'
            + ('*' if cycles == first else '') for cycles, pc_ms, fits in cells))
    lines.append('    (another rate: the firmware built with `make -C firmware arm PC_BAUD=B`, '
                 'the bridge\'s serial.baud B)')
    return '\n'.join(lines)


def encoder_report(states: Sequence[State], calibration: Calibration) -> List[dict]:
    """Per channel at rest: mean and spread of the counts, their noise in degrees, faults."""
    if not states:
        raise BringupError('no STATE frames to judge the encoders by')
    counts = counts_of(states)
    faults = sum(1 for s in states if s.flags & ENCODER_FAULT)
    out = []
    for i, name in enumerate(('theta1', 'theta2', 'hip')):
        column = counts[:, i]
        out.append({'channel': name, 'mean_counts': float(column.mean()),
                    'std_counts': float(column.std()),
                    'noise_deg': math.degrees(float(column.std()) * calibration.scales[i]),
                    'distinct_counts': int(len(np.unique(column))),
                    'fault_flags': faults if i < 2 else 0})
    return out


def check_encoders(report: List[dict], samples: int) -> None:
    """Refuse encoders that flag errors or sit on an ADC rail (no torque before that)."""
    for channel in report[:2]:
        if channel['fault_flags']:
            raise BringupError(
                f"encoder error flag in {channel['fault_flags']} of {samples} STATEs (the "
                f"AS5047's parity or error flag): check its wiring, supply and magnet")
    hip = report[2]['mean_counts']
    if hip < 1 or hip > FULL_SCALE[2] - 2:
        raise BringupError(f'the hip potentiometer reads {hip:.0f} counts, on a rail of the '
                           f'ADC: a broken wire or the end stop')


def step_torque(mass_matrix: np.ndarray, gravity: np.ndarray, size: float,
                noise_rad: Sequence[float]):
    """
    Return (Γ2, Γ3) of magnitude `size` (N·m) and q̈ = M⁻¹ ((0, Γ2, Γ3) - G) from rest.

    Of the knee alone, the hip alone, both alike and both opposed, the one whose smallest
    acceleration, against each channel's noise, is the largest: every joint must move.
    G: gravity's torques at the pose (zero where the robot rests at a balance of its own).
    """
    choices = []
    for torque in ((size, 0.0), (0.0, size), (size, size), (size, -size)):
        acceleration = np.linalg.solve(mass_matrix, np.array([0.0, *torque]) - gravity)
        clarity = float(np.min(np.abs(acceleration) / np.maximum(noise_rad, 1e-6)))
        choices.append((clarity, torque, acceleration))
    _, torque, acceleration = max(choices, key=lambda choice: choice[0])
    return torque, acceleration


def direction(moved: float, expected: float, noise_counts: float, what: str) -> int:
    """
    Return +1 / -1: a channel's move (counts) against the way the joint moved (any scale).

    A move within five times the channel's noise tells nothing: BringupError says so.
    """
    if abs(moved) <= 5.0 * max(noise_counts, 0.5) or expected == 0.0:
        raise BringupError(f'{what} did not move clearly ({moved:+.1f} counts, noise '
                           f'{noise_counts:.1f}): move it further, or a larger --step-torque')
    return 1 if (moved > 0) == (expected > 0) else -1


def offsets_at_pose(mean_counts: Sequence[float], pose_rad: Sequence[float],
                    scales: Sequence[float], directions: Sequence[int]) -> List[float]:
    """Return the counts at θ = 0 of each channel, read at a known pose (rad)."""
    out = []
    for i, (c, q, s, d) in enumerate(zip(mean_counts, pose_rad, scales, directions)):
        offset = c - d * q / s
        if i < 2:
            offset %= ENCODER_COUNTS
        elif not 0 <= offset < FULL_SCALE[2]:
            raise BringupError(f'the hip\'s offset would be {offset:.0f} counts, outside the '
                               f'ADC\'s 0-{FULL_SCALE[2] - 1}: is the pose right?')
        out.append(float(offset))
    return out


def calibration_text(calibration: Calibration, baud: int, comments: List[str]) -> str:
    """Return a --bridge-config file (the plant's serial.* and calibration.*)."""
    lines = [f'# {c}' for c in comments] + [
        '/plant:', '  ros__parameters:', '    serial:', f'      baud: {baud}',
        '    calibration:',
        f'      offsets: {[round(o, 2) for o in calibration.offsets]}',
        f'      scales: {list(calibration.scales)}',
        f'      directions: {[float(d) for d in calibration.directions]}',
        f'      torque_gains: {list(calibration.torque_gains)}']
    return '\n'.join(lines) + '\n'
