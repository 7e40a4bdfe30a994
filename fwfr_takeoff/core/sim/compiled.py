"""
The plant side's per-sample computations, compiled (numba), one run at a time.

* `measured_angles`, `filtered_rates`: the sensors of sensors.py (noise, quantization;
  the low-passed difference of the measured angles);
* `hip_clearance`: the hip gearbox's clearance of actuators.py (the torque that reaches
  the link while the motor side crosses the gap or rests on a flank).

As numpy calls on arrays of a few entries per run they were most of the sensors' and the
actuators' time per sample. Each run of a batch is computed on its own, so run r of a
batch equals the same run alone bit for bit. Loaded through core/kernels.py (compiled
ahead of time, or by numba's JIT: `warm()`).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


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
def hip_clearance(hip, gap, half, step, out):
    """
    Write the hip torque (N·m, runs,) that reaches the link into out; gap updated in place.

    gap: motor side minus link (rad) within ±half, NaN until the first torque (which
    finds the gear on the flank it pushes); it moves towards the flank the torque pushes
    by at most step (rad) per sample, and no torque passes until it touches.
    """
    for r in range(hip.shape[0]):
        torque = hip[r]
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
        touching = math.isnan(gap[r]) or abs(flank - gap[r]) <= 1e-12
        if touching:
            out[r] = torque
        else:
            gap[r] = gap[r] + min(max(flank - gap[r], -step), step)
            out[r] = 0.0


def warm() -> None:
    """Compile (first call on a machine) or load the kernels."""
    hip_clearance(np.ones(1), np.zeros(1), 0.01, 0.001, np.empty(1))
    state = np.zeros((1, 3))
    measured_angles(state, state, 0.1, np.ones(3), np.empty((1, 3)))
    filtered_rates(state, state, np.zeros((1, 3)), 0.5, 0.002)
