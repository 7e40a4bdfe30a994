"""
Equilibria of the chain and the linearized θ1-θ2 (leg) subsystem with its flat output.

With the typos of the paper corrected (PAPER-NOTES.md), the leg subsystem linearized at an
equilibrium q0 with zero velocity is

    M12 q̈12δ + K12 q12δ = (0, Γ2δ),     K12 = ∂g12/∂q12 = [[c1, c2], [c3, c4]],

with q12δ = q12 - q12_0 and Γ2δ = Γ2 - G2(q0). The flat output is y = a11 θ1δ + a12 θ2δ
(the first row of M12 times q12δ); from the first row, ÿ = -c1 θ1δ - c2 θ2δ, and
y⁽⁴⁾ = Γ2δ / K0 + (terms in y, ÿ), K0 = (a21 a12 - a22 a11) / (a11 c2 - a12 c1).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .model import ChainModel


class EquilibriumError(ValueError):
    """Raised when no equilibrium exists near the requested point."""


def passive_joint_residual(model: ChainModel, q) -> float:
    """Torque (N·m) the passive joint would need to hold q still; zero at an equilibrium."""
    return float(model.gravity_vector(np.asarray(q, dtype=float))[0])


def _bisect(function, low: float, high: float, at_low: float) -> float:
    """
    Return the root of function in [low, high], where it changes sign, to the last bit.

    Bisection rather than scipy's brentq: about 55 halvings of a bracket a grid point wide
    cost a millisecond, and every node builds its scenario at start, where importing
    scipy.optimize cost 0.2-0.4 s a process.
    """
    if at_low == 0.0:
        return low
    while True:
        middle = 0.5 * (low + high)
        if not low < middle < high:   # adjacent floats: nothing left to halve
            return middle
        value = function(middle)
        if value == 0.0:
            return middle
        if (value < 0.0) == (at_low < 0.0):
            low, at_low = middle, value
        else:
            high = middle


def solve_knee_equilibrium(model: ChainModel, theta1: float, theta_rest, theta2_guess: float,
                           search_range: float = math.radians(30.0)) -> np.ndarray:
    """
    Solve θ2 (rad) so that the chain is balanced on its passive joint.

    theta1 (rad) and theta_rest = (θ3..θn) (rad) are kept; the root of G1 closest to
    theta2_guess within ±search_range is returned as the full equilibrium q0.
    """
    theta_rest = np.asarray(theta_rest, dtype=float).reshape(-1)
    if theta_rest.size != model.n - 2:
        raise EquilibriumError(
            f'the operating point needs {model.n - 2} actuated angles θ3..θ{model.n}, '
            f'got {theta_rest.size}')

    def residual(theta2):
        return passive_joint_residual(model, np.concatenate(([theta1, theta2], theta_rest)))

    grid = np.linspace(theta2_guess - search_range, theta2_guess + search_range, 241)
    values = np.array([residual(t) for t in grid])
    roots = [_bisect(residual, a, b, fa)
             for a, b, fa, fb in zip(grid[:-1], grid[1:], values[:-1], values[1:])
             if fa == 0.0 or fa * fb < 0.0]
    if not roots:
        guess = np.concatenate(([theta1, theta2_guess], theta_rest))
        raise EquilibriumError(
            f'no equilibrium with θ2 within ±{math.degrees(search_range):.1f}° of '
            f'{math.degrees(theta2_guess):.2f}° (θ1 = {math.degrees(theta1):.2f}°); the passive '
            f'joint residual at the guess is {passive_joint_residual(model, guess):+.6f} N·m')
    theta2 = min(roots, key=lambda r: abs(r - theta2_guess))
    return np.concatenate(([theta1, theta2], theta_rest))


def balanced_knee_angles(model: ChainModel, theta1: float, q3n, guess) -> np.ndarray:
    """
    Return θ2 (rad, shape of guess) balancing the chain at θ1 for each posture q3n (..., n-2).

    The exact balance on the nonlinear model, G1(θ1, θ2, q3..qn) = 0, by Newton's method on
    θ2 from `guess` (the linearized balance is within a fraction of a degree of it, and G1
    is smooth there), every posture at once. EquilibriumError where it does not converge.
    """
    q3n = np.asarray(q3n, dtype=float)
    guess = np.array(np.broadcast_to(guess, q3n.shape[:-1]), dtype=float)
    theta2 = guess.copy()
    first = np.full(theta2.shape + (1,), float(theta1))
    for _ in range(NEWTON_ITERATIONS):
        q = np.concatenate((first, theta2[..., None], q3n), axis=-1)
        residual = model.gravity_vector(q)[..., 0]
        with np.errstate(divide='ignore', invalid='ignore'):   # a flat G1: no step
            step = residual / model.gravity_jacobian(q)[..., 0, 1]   # ∂G1/∂θ2
        if not np.all(np.isfinite(step)):
            break
        theta2 = theta2 - step
        if np.all(np.abs(step) <= 1e-14 * np.maximum(1.0, np.abs(theta2))):
            far = np.abs(theta2 - guess) > BALANCE_RANGE
            if np.any(far):   # another branch of the balance, not the one near the guess
                raise EquilibriumError(
                    f'the balance of θ2 at θ1 = {math.degrees(theta1):.2f}° is '
                    f'{math.degrees(np.abs(theta2 - guess)[far].max()):.1f}° from where the '
                    f'linearized one puts it (more than {math.degrees(BALANCE_RANGE):.0f}°)')
            return theta2
    raise EquilibriumError(f'the balance of θ2 at θ1 = {math.degrees(theta1):.2f}° did not '
                           f'converge in {NEWTON_ITERATIONS} Newton steps (largest step '
                           f'{np.abs(step).max():.2e} rad)')


NEWTON_ITERATIONS = 30
BALANCE_RANGE = math.radians(30.0)   # how far the exact balance may be from its guess


@dataclass(frozen=True)
class LegLinearization:
    """
    Linear model of the θ1-θ2 subsystem at the equilibrium q0 (SI units).

    mass: M12 (kg·m²); stiffness: ∂g12/∂q12 (N·m/rad); knee_torque0: G2(q0), the knee torque
    that holds the equilibrium (N·m); k0: the ADRC input gain of eq. (6) (kg·m²·s⁻⁴ per ...,
    i.e. N·m per unit of y⁽⁴⁾); a, b: continuous state-space model with state
    (θ1δ, θ2δ, θ̇1, θ̇2) and input Γ2δ; c: flat-output row (a11, a12, 0, 0).
    """

    q0: np.ndarray
    mass: np.ndarray
    stiffness: np.ndarray
    knee_torque0: float
    k0: float
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray

    @property
    def flat_output_gain(self) -> np.ndarray:
        """(a11, a12): y = a11 θ1δ + a12 θ2δ (kg·m²·rad)."""
        return self.mass[0]

    def flat_output(self, q) -> float:
        """Flat output y (kg·m²·rad) of a measured configuration q."""
        (a11, a12), (q10, q20) = self.mass[0], self.q0[:2]
        return float(a11 * (q[0] - q10) + a12 * (q[1] - q20))

    def leg_state(self, q, dq) -> np.ndarray:
        """Incremental leg state (θ1δ, θ2δ, θ̇1, θ̇2)."""
        return np.array([q[0] - self.q0[0], q[1] - self.q0[1], dq[0], dq[1]], dtype=float)


def linearize_leg(model: ChainModel, q0) -> LegLinearization:
    """Linearize the leg subsystem at the configuration q0 (meant to be an equilibrium)."""
    q0 = np.asarray(q0, dtype=float)
    mass = model.mass_matrix(q0)[:2, :2]
    stiffness = model.gravity_jacobian(q0)[:2, :2]
    (a11, a12), (a21, a22) = mass
    (c1, c2), _ = stiffness
    flat_denominator = a11 * c2 - a12 * c1
    if abs(flat_denominator) < 1e-12:
        raise EquilibriumError(
            'the flat output has no relative degree 4 here (a11·c2 - a12·c1 = 0): '
            'choose another operating point')
    k0 = (a21 * a12 - a22 * a11) / flat_denominator
    inv_mass = np.linalg.inv(mass)
    a = np.zeros((4, 4))
    a[:2, 2:] = np.eye(2)
    a[2:, :2] = -inv_mass @ stiffness
    b = np.zeros((4, 1))
    b[2:, 0] = inv_mass[:, 1]
    c = np.array([[a11, a12, 0.0, 0.0]])
    return LegLinearization(q0=q0, mass=mass, stiffness=stiffness,
                            knee_torque0=float(model.gravity_vector(q0)[1]), k0=float(k0),
                            a=a, b=b, c=c)
