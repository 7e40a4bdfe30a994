"""
The LQG balancer's sample, compiled (numba), one run at a time.

The formulas are balancers.py's `LqgBalancer` (Kalman prediction and correction, the
prediction over the loop's delay with the commands already sent, the feedback with
integral action), written as loops over one run: as some forty numpy calls on arrays of
four entries they were the largest part of the controller's time per sample. Each run of a
batch is computed on its own, so run r of a batch equals the same run alone bit for bit.
numba is imported with this module, which only the LQG balancer imports (at its first
sample: `LqgBalancer.__init__` loads it).
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, error_model='numpy')
def _propagate(x, ad, bd, torque, exogenous, out):
    """Propagate one run's leg state (4,): out = Ad x + Bd torque + exogenous."""
    for i in range(4):
        total = bd[i] * torque + exogenous[i]
        for j in range(4):
            total += ad[i, j] * x[j]
        out[i] = total


@njit(cache=True, error_model='numpy')
def lqg_sample(estimate, measured, applied, sent, exogenous_back, exogenous_ahead, ad, bd,
               kalman, gain, reference_later, correct, knee_out):
    """
    One sample of the LQG for every run; estimate (runs, 4) is updated in place.

    measured (runs, 2): θ1δ, θ2δ (rad); applied (runs,): the knee's Γ2δ that acted over the
    last period(s) (N·m); sent (runs, delay): the Γ2δ already sent, oldest first;
    exogenous_back (steps, 4): the hip reference's input over each period predicted over
    since the last sample, oldest first; exogenous_ahead (delay, 4): over the next delay
    periods; ad, bd, kalman (4, 2), gain (4,): the filter's and the regulator's matrices;
    reference_later (4,): the leg's reference (θδ*, θ̇δ*) when the command acts; correct:
    False at the first sample (the estimate is the measurement at rest, set by the caller).
    knee_out (runs,): -gain · (ahead - reference_later), the feedback term (N·m).
    """
    runs = estimate.shape[0]
    delay = sent.shape[1]
    x = np.empty(4)
    y = np.empty(4)
    for r in range(runs):
        for i in range(4):
            x[i] = estimate[r, i]
        if correct:
            for back in range(exogenous_back.shape[0]):
                _propagate(x, ad, bd, applied[r], exogenous_back[back], y)
                x[:] = y
            innovation0 = measured[r, 0] - x[0]
            innovation1 = measured[r, 1] - x[1]
            for i in range(4):
                x[i] = x[i] + (innovation0 * kalman[i, 0] + innovation1 * kalman[i, 1])
            for i in range(4):
                estimate[r, i] = x[i]
        for j in range(delay):
            _propagate(x, ad, bd, sent[r, j], exogenous_ahead[j], y)
            x[:] = y
        feedback = 0.0
        for i in range(4):
            feedback += (x[i] - reference_later[i]) * gain[i]
        knee_out[r] = -feedback


def warm() -> None:
    """Compile (first call on a machine) or load the kernel."""
    estimate = np.zeros((1, 4))
    lqg_sample(estimate, np.zeros((1, 2)), np.zeros(1), np.zeros((1, 1)), np.zeros((1, 4)),
               np.zeros((1, 4)), np.eye(4), np.zeros(4), np.zeros((4, 2)), np.zeros(4),
               np.zeros(4), True, np.zeros(1))
