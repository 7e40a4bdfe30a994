"""Collocated partial feedback linearization of links 3..n (paper, eqs. 10-12)."""
from __future__ import annotations

import math

import numpy as np

from ..dynamics.model import ChainModel
from .observer import GainError


class PartialFeedbackLinearization:
    """
    Torques of links 3..n that impose their accelerations v, whatever the knee does.

    τ3n = (M3n - Mcᵀ M12⁻¹ Mc) v + h3n - Mcᵀ M12⁻¹ (h12 - τ12), h = C q̇ + G, with the
    outer loop v = q̈* - 2p (q̇ - q̇*) - p² (q - q*) (double pole at -p, p in rad/s).
    Then q̈3n = v exactly, whatever τ12 is. Works on a batch of runs (leading axis).

    With integral action (integral=True, sample period h) the outer loop is
    v = q̈* - 3p ė - 3p² e - p³ ι, ι = h Σ e (triple pole at -p): a model that is wrong
    leaves no steady tracking error (the paper's PD leaves one under gravity).
    """

    def __init__(self, model: ChainModel, pole: float, integral: bool = False,
                 sample_period: float = 0.0):
        if not (math.isfinite(pole) and pole > 0):
            raise GainError(f'controller.fl_pole must be finite and > 0 (pole at -p), got {pole}')
        self.model = model
        self.pole = float(pole)
        self.integral = bool(integral)
        self.sample_period = float(sample_period)
        p = self.pole
        self._gains = (3.0 * p, 3.0 * p * p, p ** 3) if self.integral else (2.0 * p, p * p, 0.0)
        self.integrator = np.zeros((0, model.n - 2))

    def reset(self, runs: int) -> None:
        self.integrator = np.zeros((runs, self.model.n - 2))

    @property
    def state(self) -> np.ndarray:
        """Return the tracking integrators per run (zeros and inert without integral action)."""
        return self.integrator

    @state.setter
    def state(self, value) -> None:
        self.integrator = np.array(value, dtype=float)

    def outer_loop(self, q3n, dq3n, reference) -> np.ndarray:
        """Return v (rad/s²) from the actuated-joint state and the reference (q*, q̇*, q̈*)."""
        q_ref, dq_ref, ddq_ref = reference
        kd, kp, ki = self._gains
        error = q3n - q_ref
        v = ddq_ref - kd * (dq3n - dq_ref) - kp * error
        if self.integral:
            v = v - ki * self.integrator
            self.integrator = self.integrator + self.sample_period * error
        return v

    def torques(self, q, dq, knee_torque, v) -> np.ndarray:
        """Return Γ3..Γn (N·m, per run) that make q̈3n = v given the knee torque of each run."""
        return self.model.collocated_torques(q, dq, knee_torque, v)
