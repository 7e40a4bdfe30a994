"""
The plant side's per-sample computations, compiled (numba), one run at a time.

* `measured_angles`, `filtered_rates`: the sensors of sensors.py (noise, quantization;
  the low-passed difference of the measured angles);
* `actuate`: actuators.py's sample: a command that is not finite refused, the delay, the
  limits, the knee's torque loop holding its reference, and the hip gearbox's clearance
  (the torque that reaches the link while the motor side crosses the gap or rests on a
  flank).

As numpy calls on arrays of a few entries per run they were most of the sensors' and the
actuators' time per sample. Each run of a batch is computed on its own, so run r of a
batch equals the same run alone bit for bit. Loaded through core/kernels.py (compiled
ahead of time, or by numba's JIT: `warm()`).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..control.compiled import clip_torque


@njit(cache=True, error_model='numpy')
def measured_angles(q, noise, noise_std, step, out):
    """
    Write the angles (rad, runs × n) the sensors report for the true q into out.

    noise (runs, n): N(0, 1) draws, scaled by noise_std (rad; 0 = none, noise unread);
    step (n,): each sensor's quantization step (rad; 0 = ideal), rounding half to even.
    """
    runs, n = q.shape
    for r in range(runs):
        for i in range(n):
            angle = q[r, i]
            if noise_std != 0.0:
                angle = angle + noise_std * noise[r, i]
            if step[i] > 0.0:
                angle = np.rint(angle / step[i]) * step[i]
            out[r, i] = angle


@njit(cache=True, error_model='numpy')
def filtered_rates(angles, previous, rates, smoothing, span):
    """
    Low-pass the backward difference of the angles over span (s) into rates, in place.

    rates = smoothing rates + (1 - smoothing) (angles - previous) / span, per entry.
    """
    runs, n = angles.shape
    for r in range(runs):
        for i in range(n):
            rates[r, i] = (smoothing * rates[r, i]
                           + (1.0 - smoothing) * (angles[r, i] - previous[r, i]) / span)


@njit(cache=True, error_model='numpy')
def _through_clearance(torque, gap, r, half, step):
    """
    Return the hip torque (N·m) of run r that reaches the link; gap (runs,) in place.

    gap: motor side minus link (rad) within ±half, NaN until the first torque (which
    finds the gear on the flank it pushes); it moves towards the flank the torque pushes
    by at most step (rad) per sample, and no torque passes until it touches.
    """
    if torque > 0.0:
        flank = half
    elif torque < 0.0:
        flank = -half
    else:
        flank = math.nan   # no torque: the gear stays where it is
    if math.isnan(gap[r]):
        gap[r] = flank
    if math.isnan(flank):
        flank = gap[r]
    if math.isnan(gap[r]) or abs(flank - gap[r]) <= 1e-12:   # touching
        return torque
    gap[r] = gap[r] + min(max(flank - gap[r], -step), step)
    return 0.0


@njit(cache=True, error_model='numpy')
def actuate(command, queue, head, limits, take_knee, knee_held, refused, half_clearance,
            clearance_step, gap, held, sent, out):
    """
    Write the torques (N·m, runs × m) acting over this period for the command into out.

    sent (runs, m), in and out: the torques set over the last period before the hip's
    clearance (the set values the Nucleo gives its drives, all a robot can report of its
    torques), replaced by this period's. held (runs,): this period's answer is late, and
    the torques set over the last period act again (the Nucleo holds the applied command;
    the command due now leaves the ring unapplied: when answers come again, the newest due
    one acts, as on the Nucleo).

    command (runs, m): this sample's Γ2..Γn; a run's command with an entry that is not
    finite is refused (refused[r] += 1) and zero takes its place. queue (delay, runs, m):
    the commands still waiting, a ring whose oldest, at index head, acts now and is
    replaced by this one (delay 0: this one acts now). Then the limits (m,), and the knee's
    torque loop: take_knee, it takes the limited knee torque into knee_held (runs,), which
    acts either way. half_clearance > 0 (rad): the hip's torque goes through the clearance
    (`_through_clearance`, moving by clearance_step rad a sample; gap (runs,) in place).
    """
    runs, m = command.shape
    delay = queue.shape[0]
    for r in range(runs):
        finite = True
        for j in range(m):
            if not math.isfinite(command[r, j]):
                finite = False
        if not finite:
            refused[r] += 1
        for j in range(m):
            value = command[r, j] if finite else 0.0
            if delay:
                value, queue[head, r, j] = queue[head, r, j], value
            if held[r]:
                value = sent[r, j]
            out[r, j] = clip_torque(value, limits[j])
        if take_knee:
            knee_held[r] = out[r, 0]
        out[r, 0] = knee_held[r]
        for j in range(m):
            sent[r, j] = out[r, j]
        if half_clearance > 0.0 and m > 1:
            out[r, 1] = _through_clearance(out[r, 1], gap, r, half_clearance, clearance_step)


def warm() -> None:
    """Compile (first call on a machine) or load the kernels."""
    actuate(np.ones((1, 2)), np.zeros((1, 1, 2)), 0, np.ones(2), True, np.zeros(1),
            np.zeros(1, dtype=np.int64), 0.01, 0.001, np.zeros(1), np.zeros(1, dtype=np.bool_),
            np.zeros((1, 2)), np.empty((1, 2)))
    state = np.zeros((1, 3))
    measured_angles(state, state, 0.1, np.ones(3), np.empty((1, 3)))
    filtered_rates(state, state, np.zeros((1, 3)), 0.5, 0.002)
