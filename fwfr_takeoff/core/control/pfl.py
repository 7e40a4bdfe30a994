"""Collocated partial feedback linearization of links 3..n (paper, eqs. 10-12)."""
from __future__ import annotations

import math

import numpy as np

from ..dynamics.model import ChainModel
from ..kernels import kernel_array, kernels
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
        self._gains = np.array((3.0 * p, 3.0 * p * p, p ** 3) if self.integral
                               else (2.0 * p, p * p, 0.0))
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

    def track(self, q, dq, knee, reference, limits):
        """
        (commanded, limited) Γ2..Γn (N·m, (runs, n-1)) for the balancer's knee torques.

        q, dq: the measured state (runs, n); knee: Γ2 (runs,); reference: (q*, q̇*, q̈*) of
        links 3..n, shape (3, n-2); limits: (n-1,) N·m. The knee's torque is limited
        first; Γ3..Γn then impose q̈3n = v (the outer loop) given that limited torque, so
        they act with the torque the plant may apply; limited is every torque within its
        limit. With integral action the tracking integrators advance by one sample.
        """
        runs = q.shape[0]
        commanded = np.empty((runs, self.model.n - 1))
        limited = np.empty_like(commanded)
        kernels().tracking_sample(
            kernel_array(q), kernel_array(dq), kernel_array(knee), kernel_array(reference),
            self._gains, self.integral, self.integrator, self.sample_period,
            kernel_array(limits), *self.model.kernel_coefficients, commanded, limited)
        return commanded, limited
