"""Collocated partial feedback linearization of links 3..n (paper, eqs. 10-12)."""
from __future__ import annotations

import math

import numpy as np

from ..dynamics.model import ChainModel
from ..kernels import kernel_array, kernels
from .limits import saturate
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

    The actuators of links 3..n (the robot's identified ones, core/ident): a joint's net
    torque is g u - b q̇ - c sgn(q̇) for the command u, with torque_gain g (relative to the
    knee's, the unit of the model's torques), viscous_friction b (N·m·s/rad) and
    coulomb_friction c (N·m), n-2 values each (None: 1, 0, 0). The command is the one
    that nets τ3n: u = (τ3n + b q̇ + c sgn(q̇*)) / g, the sign from the reference's velocity
    (the measured one's noise would chatter it at rest); its limit is the command's.
    """

    def __init__(self, model: ChainModel, pole: float, integral: bool = False,
                 sample_period: float = 0.0, torque_gain=None, viscous_friction=None,
                 coulomb_friction=None):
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
        given = (torque_gain, viscous_friction, coulomb_friction)
        # the compensation, or None where the actuators are ideal (then nothing is computed)
        self.actuators = None
        if any(a is not None for a in given):
            self.actuators = [None if a is None else np.asarray(a, dtype=float) for a in given]
            if self.actuators[0] is None:
                self.actuators[0] = np.ones(model.n - 2)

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
        if self.actuators is not None:
            gain, viscous, coulomb = self.actuators
            net = commanded[:, 1:]
            if viscous is not None:
                net = net + viscous * dq[:, 2:]
            if coulomb is not None:
                net = net + coulomb * np.sign(reference[1])
            commanded[:, 1:] = net / gain
            limited[:, 1:] = saturate(commanded[:, 1:], np.asarray(limits)[1:])
        return commanded, limited
