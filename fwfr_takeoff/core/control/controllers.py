"""
Controllers: the leg balancers (ADRC, LQR, none) and the partial feedback linearization.

Cascade order (paper, Section 3.2): the balancer gives the knee torque Γ2 first, it is
limited, and only then does the partial feedback linearization of links 3..n use the
applied τ12 = (0, Γ2) to compute Γ3..Γn (eq. 10). Every balancer has the same interface,
so the loop does not care which one runs.

The ADRC regulates the flat output to y* ≡ 0 (the equilibrium it was linearized at), so
the reference derivatives of eq. (8) vanish and Γ2δ = K0 (-Σ γ_i ŷ⁽ⁱ⁾ - ẑ).
All balancers add the equilibrium knee torque G2(q0) to their Γ2δ.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm, lapack, solve_continuous_are, solve_discrete_are

from ..dynamics.linearization import LegLinearization
from ..dynamics.model import ChainModel
from .observer import GainError, controller_gains

MODES = ('adrc', 'lqr', 'none')


class AdrcBalancer:
    """GPI-observer-based ADRC on the flat output (needs the observer state)."""

    mode = 'adrc'
    needs_observer = True

    def __init__(self, linearization: LegLinearization, zeta: float, omega: float):
        self.k0 = linearization.k0
        self.gains = controller_gains(zeta, omega)

    def knee_torque_delta(self, q, dq, observer_state) -> float:
        """Γ2δ (N·m) from (ŷ, ŷ', ŷ'', ŷ''', ẑ)."""
        g3, g2, g1, g0 = self.gains
        y, dy, ddy, dddy, z = observer_state
        return self.k0 * (-g3 * dddy - g2 * ddy - g1 * dy - g0 * y - z)


def zoh_discretize(a: np.ndarray, b: np.ndarray, sample_period: float):
    """Exact zero-order-hold discretization (Ad, Bd) of ẋ = a x + b u."""
    n, m = b.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = a
    block[:n, n:] = b
    exp_block = expm(block * sample_period)
    return exp_block[:n, :n], exp_block[:n, n:]


class LqrBalancer:
    """
    LQR on the linearized leg state (θ1δ, θ2δ, θ̇1, θ̇2) with Q = q·I, R = r.

    The gain is the *discrete* LQR of the ZOH model at the sample period, so that it is
    optimal and stabilizing at the rate it runs; `continuous_gain` is the paper's design.
    """

    mode = 'lqr'
    needs_observer = False

    def __init__(self, linearization: LegLinearization, q_weight: float, r_weight: float,
                 sample_period: float):
        for name, value in (('controller.lqr_q', q_weight), ('controller.lqr_r', r_weight)):
            if not (math.isfinite(value) and value > 0):
                raise GainError(f'{name} must be finite and > 0, got {value}')
        self.linearization = linearization
        q = q_weight * np.eye(4)
        r = np.array([[r_weight]])
        a, b = linearization.a, linearization.b
        ad, bd = zoh_discretize(a, b, sample_period)
        p = solve_discrete_are(ad, bd, q, r)
        self.gain = np.linalg.solve(r + bd.T @ p @ bd, bd.T @ p @ ad)[0]
        pc = solve_continuous_are(a, b, q, r)
        self.continuous_gain = np.linalg.solve(r, b.T @ pc)[0]

    def knee_torque_delta(self, q, dq, observer_state) -> float:
        return -float(self.gain @ self.linearization.leg_state(q, dq))


class NoBalancer:
    """No feedback on the leg: the knee holds the equilibrium torque G2(q0) only."""

    mode = 'none'
    needs_observer = False

    def knee_torque_delta(self, q, dq, observer_state) -> float:
        return 0.0


def make_balancer(mode: str, linearization: LegLinearization, *, zeta: float, omega: float,
                  lqr_q: float, lqr_r: float, sample_period: float):
    if mode == 'adrc':
        return AdrcBalancer(linearization, zeta, omega)
    if mode == 'lqr':
        return LqrBalancer(linearization, lqr_q, lqr_r, sample_period)
    if mode == 'none':
        return NoBalancer()
    raise ValueError(f"controller.mode must be one of {', '.join(MODES)}, got {mode!r}")


class PartialFeedbackLinearization:
    """
    Collocated partial feedback linearization of links 3..n (eqs. 10-12).

    τ3n = (M3n - Mcᵀ M12⁻¹ Mc) v + h3n - Mcᵀ M12⁻¹ (h12 - τ12), h = C q̇ + G, with the
    outer loop v = q̈* - 2p (q̇ - q̇*) - p² (q - q*) (double pole at -p, p in rad/s).
    Then q̈3n = v exactly, whatever τ12 is.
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

    def torques(self, q, dq, knee_torque: float, v) -> np.ndarray:
        """Γ3..Γn (N·m) that make q̈3n = v given the applied knee torque Γ2 (N·m)."""
        m, h = self.model.mass_matrix_and_bias(q, dq)
        m12, mc, m3n = m[:2, :2], m[:2, 2:], m[2:, 2:]
        rhs = np.empty((2, mc.shape[1] + 1))
        rhs[:, :-1] = mc
        rhs[0, -1] = h[0]
        rhs[1, -1] = h[1] - knee_torque
        _, solved, info = lapack.dposv(m12, rhs)   # M12 is SPD; cheap solve, every sample
        if info != 0:
            raise np.linalg.LinAlgError(f'M12 not positive definite (dposv info {info})')
        return (m3n - mc.T @ solved[:, :-1]) @ v + h[2:] - mc.T @ solved[:, -1]


class CascadeController:
    """
    Balancer for the knee, then feedback linearization for links 3..n, with torque limits.

    torque_limits: (Γ2max, ..., Γnmax) in N·m, symmetric.
    """

    def __init__(self, model: ChainModel, linearization: LegLinearization, balancer,
                 pfl: PartialFeedbackLinearization, torque_limits):
        self.model = model
        self.linearization = linearization
        self.balancer = balancer
        self.pfl = pfl
        self.torque_limits = np.asarray(torque_limits, dtype=float)

    @property
    def mode(self) -> str:
        return self.balancer.mode

    def torques(self, q, dq, observer_state, reference):
        """
        (commanded, limited) actuated torques Γ2..Γn (N·m) for the measured state.

        reference is (q*, q̇*, q̈*) of links 3..n at this sample.
        """
        limit2 = self.torque_limits[0]
        knee = self.linearization.knee_torque0 + self.balancer.knee_torque_delta(
            q, dq, observer_state)
        knee_limited = min(max(knee, -limit2), limit2)
        v = self.pfl.outer_loop(q[2:], dq[2:], reference)
        rest = self.pfl.torques(q, dq, knee_limited, v)
        commanded = np.empty(rest.size + 1)
        commanded[0] = knee
        commanded[1:] = rest
        limited = np.minimum(np.maximum(commanded, -self.torque_limits), self.torque_limits)
        return commanded, limited
