"""
The control side's per-sample computations, compiled (numba), one run at a time.

* `tracking_sample`: what the cascade does once the balancer has its knee torque (the
  knee's limit, the outer loop of links 3..n with its integrators, the collocated inverse
  dynamics of pfl.py, the limits of every torque);
* `bezier_derivatives`: the reference's derivatives at a sample (bezier.py);
* `gpi_update`: the GPI observer's sample with the flat output (observer.py);
* `adrc_law`: the ADRC's knee torque (balancers.py);
* `affine_map`: the leg's reference from the hip's (leg_reference.py);
* `lqg_sample`: balancers.py's `LqgBalancer` (Kalman prediction and correction, the
  prediction over the loop's delay with the commands already sent, the feedback with
  integral action);
* `momentum_measure`, `momentum_update`: the momentum flat output's measurements and its
  observer's sample (momentum.py); `momentum_prediction`: the ADRC's estimate carried
  over the delay (balancers.py).

As numpy calls on arrays of two to five entries they were most of the controller's time
per sample. Each run of a batch is computed on its own, so run r of a batch equals the
same run alone bit for bit. Loaded through core/kernels.py (compiled ahead of time, or
by numba's JIT: `warm()`).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..dynamics.compiled import row_collocated


@njit(cache=True, error_model='numpy')
def bezier_derivatives(tables, binomials, start, duration, t, out):
    """
    Every derivative of a Bezier segment at t (s) into out (orders, joints): bezier.py's.

    tables (orders, joints, d+1): the control points of each derivative's curve, degree
    d; binomials (d+1,): C(d, i). Outside [start, start + duration] the segment holds its
    end value: order 0 at the clamped time, the others zero.
    """
    orders, joints, size = tables.shape
    s = (t - start) / duration
    outside = s < 0.0 or s > 1.0
    s = min(max(s, 0.0), 1.0)
    basis = np.empty(size)
    for i in range(size):
        basis[i] = binomials[i] * s ** i * (1.0 - s) ** (size - 1 - i)
    for order in range(orders):
        for j in range(joints):
            total = 0.0
            if order == 0 or not outside:
                for i in range(size):
                    total += tables[order, j, i] * basis[i]
            out[order, j] = total


@njit(cache=True, error_model='numpy')
def gpi_update(state, samples, origin, row, inputs, input_offset, start, phi, input_row,
               gain):
    """
    One sample of observer.py's GpiObserver for every run, state (runs, 5) in place.

    The flat output y = (samples - origin) · row per run (samples (runs, k)), the input
    u = inputs - input_offset (the knee's Γ2δ, N·m, runs,). start: x = (y, 0, 0, 0, 0).
    Else x⁻ = Φ x + Γ u / K0 (input_row = Γ / K0), then x = x⁻ + L (y - x⁻[0]).
    """
    runs, order = state.shape
    predicted = np.empty(order)
    for r in range(runs):
        y = 0.0
        for j in range(samples.shape[1]):
            y += (samples[r, j] - origin[j]) * row[j]
        if start:
            state[r, 0] = y
            for i in range(1, order):
                state[r, i] = 0.0
            continue
        applied = inputs[r] - input_offset
        for i in range(order):
            total = applied * input_row[i]
            for j in range(order):
                total += phi[i, j] * state[r, j]
            predicted[i] = total
        innovation = y - predicted[0]
        for i in range(order):
            state[r, i] = predicted[i] + innovation * gain[i]


@njit(cache=True, error_model='numpy')
def adrc_law(estimate, flat_reference, feedback, k0, knee_torque0, out):
    """
    Write the ADRC's knee torque Γ2 (N·m) per run into out (balancers.py `AdrcBalancer`).

    Γ2 = Γ2(q0) + K0 (y*⁽⁴⁾ - Σ_i feedback_i (ŷ⁽ⁱ⁾ - y*⁽ⁱ⁾) - ẑ): estimate (runs, 5) the
    observer's (ŷ, ŷ', ŷ'', ŷ''', ẑ), flat_reference (5,) y*..y*⁽⁴⁾, feedback (4,)
    (γ0, γ1, γ2, γ3).
    """
    for r in range(estimate.shape[0]):
        total = 0.0
        for i in range(4):
            total += (estimate[r, i] - flat_reference[i]) * feedback[i]
        out[r] = knee_torque0 + k0 * (flat_reference[4] - total - estimate[r, 4])


@njit(cache=True, error_model='numpy')
def affine_map(matrix, x, origin, out):
    """Write matrix (m, k) @ (x - origin) (k,) into out: the leg's reference from the hip's."""
    for i in range(matrix.shape[0]):
        total = 0.0
        for j in range(matrix.shape[1]):
            total += matrix[i, j] * (x[j] - origin[j])
        out[i] = total


@njit(cache=True, error_model='numpy')
def clip_torque(torque, limit):
    """saturate() of limits.py for one value: NaN stays NaN (the actuators refuse it)."""
    if torque > limit:
        return limit
    if torque < -limit:
        return -limit
    return torque


@njit(cache=True, error_model='numpy')
def tracking_sample(q, dq, knee, reference, gains, integral, integrator, sample_period,
                    limits, cos_coeff, sin_coeff, moment_along, moment_across, commanded,
                    limited):
    """
    Γ2..Γn for every run, commanded (runs, n-1) and limited, from the balancer's knee torque.

    q, dq (runs, n): the measured state; knee (runs,): the balancer's Γ2 (N·m); reference
    (3, n-2): q*, q̇*, q̈* of links 3..n; gains: (kd, kp, ki) of the outer loop
    v = q̈* - kd ė - kp e - ki ι (ki = 0 without integral action); integrator (runs, n-2):
    ι, advanced by h e in place when integral; limits (n-1,) N·m. Γ3..Γn impose q̈3n = v
    given the limited knee torque (the one the plant may apply); commanded holds the
    knee's before its limit. The chain's coefficients: `ChainModel.kernel_coefficients`.
    """
    runs, n = q.shape
    actuated = n - 2
    kd, kp, ki = gains[0], gains[1], gains[2]
    matrices, vectors = np.empty((2, n, n)), np.empty((4, n))
    m, h = np.empty((n, n)), np.empty(n)
    v = np.empty(actuated)
    for r in range(runs):
        c = r if cos_coeff.shape[0] > 1 else 0
        for i in range(actuated):
            error = q[r, 2 + i] - reference[0, i]
            v[i] = reference[2, i] - kd * (dq[r, 2 + i] - reference[1, i]) - kp * error
            if integral:
                v[i] = v[i] - ki * integrator[r, i]
                integrator[r, i] = integrator[r, i] + sample_period * error
        row_collocated(q[r], dq[r], clip_torque(knee[r], limits[0]), v, cos_coeff[c], sin_coeff[c],
                       moment_along[c], moment_across[c], commanded[r, 1:], m, h, matrices,
                       vectors)
        commanded[r, 0] = knee[r]
        for j in range(n - 1):
            limited[r, j] = clip_torque(commanded[r, j], limits[j])


@njit(cache=True, error_model='numpy')
def _propagate(x, ad, bd, torque, exogenous, out):
    """Propagate one run's leg state (4,): out = Ad x + Bd torque + exogenous."""
    for i in range(4):
        total = bd[i] * torque + exogenous[i]
        for j in range(4):
            total += ad[i, j] * x[j]
        out[i] = total


@njit(cache=True, error_model='numpy')
def lqg_sample(estimate, q, q012, effort_knee, knee_torque0, sent, sent_head, exogenous_back,
               exogenous_ahead, ad, bd, kalman, gain, reference_later, correct, integrator,
               integral_gain, integral_step, theta1_reference, knee_offset, knee_out):
    """
    One sample of the LQG for every run; estimate (runs, 4) and integrator (runs,) in place.

    q (runs, n): the measured angles (rad), of which θ1δ, θ2δ = q[:, :2] - q012 are used;
    effort_knee (runs,): the knee torque that acted over the last period(s) (N·m), of
    which the filter takes Γ2δ = effort_knee - knee_torque0; sent (runs, delay): the Γ2
    already sent, a ring whose oldest is at index sent_head; exogenous_back (steps, 4): the
    hip reference's input over each period predicted over since the last sample, oldest
    first; exogenous_ahead (delay, 4): over the next delay periods; ad, bd, kalman (4, 2),
    gain (4,): the filter's and the regulator's matrices; reference_later (4,): the leg's
    reference (θδ*, θ̇δ*) when the command acts; correct: False at the first sample, where
    the estimate starts at the measured angles at rest. knee_out (runs,): knee_offset
    (Γ2(q0) + Γ2δ* when the command acts) - gain · (ahead - reference_later) -
    integral_gain ι; then ι += integral_step (θ̂1δ - theta1_reference).
    """
    runs = estimate.shape[0]
    delay = sent.shape[1]
    x = np.empty(4)
    y = np.empty(4)
    for r in range(runs):
        measured0, measured1 = q[r, 0] - q012[0], q[r, 1] - q012[1]
        if correct:
            applied = effort_knee[r] - knee_torque0
            for i in range(4):
                x[i] = estimate[r, i]
            for back in range(exogenous_back.shape[0]):
                _propagate(x, ad, bd, applied, exogenous_back[back], y)
                x[:] = y
            innovation0 = measured0 - x[0]
            innovation1 = measured1 - x[1]
            for i in range(4):
                x[i] = x[i] + (innovation0 * kalman[i, 0] + innovation1 * kalman[i, 1])
        else:
            x[0], x[1], x[2], x[3] = measured0, measured1, 0.0, 0.0
        for i in range(4):
            estimate[r, i] = x[i]
        for j in range(delay):
            _propagate(x, ad, bd, sent[r, (sent_head + j) % delay] - knee_torque0,
                       exogenous_ahead[j], y)
            x[:] = y
        feedback = 0.0
        for i in range(4):
            feedback += (x[i] - reference_later[i]) * gain[i]
        knee_out[r] = knee_offset - feedback - integral_gain * integrator[r]
        integrator[r] = integrator[r] + integral_step * (estimate[r, 0] - theta1_reference)


@njit(cache=True, error_model='numpy')
def momentum_measure(q, q0, row, moment_along, moment_across, y, acceleration):
    """
    Write the momentum flat output's measurements per run (momentum.py `measure`).

    y = row · (q - q0) (kg·m²·rad) and ÿ = -G1(q) = -Σ_i (A_i cos φ_i - B_i sin φ_i)
    (N·m), φ_i = θ1 + ... + θi, A, B the chain's gravity moments (N·m).
    """
    runs, n = q.shape
    for r in range(runs):
        flat, phi, gravity = 0.0, 0.0, 0.0
        for j in range(n):
            flat += row[j] * (q[r, j] - q0[j])
            phi += q[r, j]
            gravity += moment_along[j] * math.cos(phi) - moment_across[j] * math.sin(phi)
        y[r], acceleration[r] = flat, -gravity


@njit(cache=True, error_model='numpy')
def momentum_update(state, hip, y, acceleration, new_hip, knee_increment, start, steps, ad,
                    bd, gain, c_y, c_s, c_r, out):
    """
    One sample of momentum.py's `MomentumObserver` for every run; the report into out.

    state (runs, 6) = (y, y', y'', y⁽³⁾, w, b) and hip (runs, n-2), the hip's angles held
    over the period just ended, in place. start: x = (y, 0, ÿ, 0, 0, 0). Else
    x⁻ = Ad x + Bd (Γ2δ, r), `steps` times (the periods since the last sample: more than one
    where a link lost samples, the inputs held), and x = x⁻ + L ((y, ÿ) - (x⁻0, x⁻2 + x⁻5)).
    Then hip = new_hip and out (runs, 5) = (x0..x3, z), z = c_y x0 + c_s x2 + c_r · r + x4.
    """
    runs, states = state.shape
    hips = hip.shape[1]
    predicted, carried = np.empty(states), np.empty(states)
    for r in range(runs):
        if start:
            for i in range(states):
                state[r, i] = 0.0
            state[r, 0], state[r, 2] = y[r], acceleration[r]
        else:
            for step in range(steps):
                for i in range(states):
                    total = bd[i, 0] * knee_increment[r]
                    for j in range(hips):
                        total += bd[i, 1 + j] * hip[r, j]
                    for j in range(states):
                        total += ad[i, j] * (state[r, j] if step == 0 else carried[j])
                    predicted[i] = total
                for i in range(states):
                    carried[i] = predicted[i]
            error_y = y[r] - predicted[0]
            error_acceleration = acceleration[r] - predicted[2] - predicted[5]
            for i in range(states):
                state[r, i] = predicted[i] + gain[i, 0] * error_y + gain[i, 1] * error_acceleration
        z = c_y * state[r, 0] + c_s * state[r, 2] + state[r, 4]
        for j in range(hips):
            hip[r, j] = new_hip[r, j]
            z += c_r[j] * new_hip[r, j]
        for i in range(4):
            out[r, i] = state[r, i]
        out[r, 4] = z


@njit(cache=True, error_model='numpy')
def momentum_prediction(estimate, hip, sent, sent_head, knee_torque0, ad, bd, c_y, c_s, c_r,
                        out):
    """
    Write the estimates (runs, 5) carried over the delay into out (balancers.py `AdrcBalancer`).

    z of the estimate becomes w = z - c_y y - c_s ÿ - c_r · r; then x⁺ = Ad x + Bd (Γ2δ, r)
    once per knee torque Γ2 already sent (a ring (runs, delay), the oldest at sent_head,
    Γ2δ = Γ2 - knee_torque0), the hip's angles r (runs, n-2) held; then back to z.
    """
    runs, delay = sent.shape
    hips = hip.shape[1]
    x = np.empty(5)
    following = np.empty(5)
    for r in range(runs):
        held = 0.0
        for j in range(hips):
            held += c_r[j] * hip[r, j]
        for i in range(5):
            x[i] = estimate[r, i]
        x[4] -= c_y * x[0] + c_s * x[2] + held
        for step in range(delay):
            knee = sent[r, (sent_head + step) % delay] - knee_torque0
            for i in range(5):
                total = bd[i, 0] * knee
                for j in range(hips):
                    total += bd[i, 1 + j] * hip[r, j]
                for j in range(5):
                    total += ad[i, j] * x[j]
                following[i] = total
            for i in range(5):
                x[i] = following[i]
        for i in range(4):
            out[r, i] = x[i]
        out[r, 4] = x[4] + c_y * x[0] + c_s * x[2] + held


def warm() -> None:
    """Compile (first call on a machine) or load the kernels, on a chain of three links."""
    adrc_law(np.zeros((1, 5)), np.zeros(5), np.ones(4), 1.0, 0.0, np.empty(1))
    affine_map(np.eye(2), np.ones(2), np.zeros(2), np.empty(2))
    bezier_derivatives(np.zeros((5, 1, 8)), np.ones(8), 0.0, 1.0, 0.5, np.empty((5, 1)))
    gpi_update(np.zeros((1, 5)), np.zeros((1, 2)), np.zeros(2), np.ones(2), np.zeros(1), 0.0,
               False, np.eye(5), np.zeros(5), np.zeros(5))
    state, square, moments = np.ones((1, 3)), np.eye(3)[None] + 1.0, np.ones((1, 3))
    tracking_sample(state, state, np.zeros(1), np.zeros((3, 1)), np.zeros(3), True,
                    np.zeros((1, 1)), 1e-3, np.ones(2), square, square * 0.0, moments,
                    moments, np.empty((1, 2)), np.empty((1, 2)))
    estimate = np.zeros((1, 4))
    lqg_sample(estimate, np.zeros((1, 3)), np.zeros(2), np.zeros(1), 0.0, np.zeros((1, 1)), 0,
               np.zeros((1, 4)), np.zeros((1, 4)), np.eye(4), np.zeros(4), np.zeros((4, 2)),
               np.zeros(4), np.zeros(4), True, np.zeros(1), 0.0, 1e-3, 0.0, 0.0, np.zeros(1))
    one, hip = np.zeros(1), np.zeros((1, 1))
    momentum_measure(np.zeros((1, 3)), np.zeros(3), np.ones(3), np.ones(3), np.zeros(3), one,
                     np.zeros(1))
    momentum_update(np.zeros((1, 6)), hip, one, one, hip, one, False, 1, np.eye(6),
                    np.zeros((6, 2)), np.zeros((6, 2)), 0.0, 0.0, np.zeros(1), np.empty((1, 5)))
    momentum_prediction(np.zeros((1, 5)), hip, np.zeros((1, 2)), 0, 0.0, np.eye(5),
                        np.zeros((5, 2)), 0.0, 0.0, np.zeros(1), np.empty((1, 5)))
