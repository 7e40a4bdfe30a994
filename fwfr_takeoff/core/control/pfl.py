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
    """

    def __init__(self, model: ChainModel, pole: float):
        if not (math.isfinite(pole) and pole > 0):
            raise GainError(f'controller.fl_pole must be finite and > 0 (pole at -p), got {pole}')
        self.model = model
        self.pole = float(pole)

    def outer_loop(self, q3n, dq3n, reference) -> np.ndarray:
        """Return v (rad/s²) from the actuated-joint state and the reference (q*, q̇*, q̈*)."""
        q_ref, dq_ref, ddq_ref = reference
        p = self.pole
        return ddq_ref - 2.0 * p * (dq3n - dq_ref) - p * p * (q3n - q_ref)

    def torques(self, q, dq, knee_torque, v) -> np.ndarray:
        """Return Γ3..Γn (N·m, per run) that make q̈3n = v given the knee torque of each run."""
        m, h = self.model.mass_matrix_and_bias(q, dq)
        m12, mc, m3n = m[:, :2, :2], m[:, :2, 2:], m[:, 2:, 2:]
        rhs = np.empty(mc.shape[:2] + (mc.shape[2] + 1,))
        rhs[:, :, :-1] = mc
        rhs[:, 0, -1] = h[:, 0]
        rhs[:, 1, -1] = h[:, 1] - knee_torque
        solved = np.linalg.solve(m12, rhs)
        mc_t = np.swapaxes(mc, 1, 2)
        reduced = m3n - mc_t @ solved[:, :, :-1]
        return ((reduced @ v[:, :, None])[:, :, 0] + h[:, 2:]
                - (mc_t @ solved[:, :, -1:])[:, :, 0])
