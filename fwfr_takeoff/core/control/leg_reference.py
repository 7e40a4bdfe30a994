"""
What the leg must do while links 3..n follow their reference: the feedforward of the hip.

Linearized at the equilibrium q0, the leg's two equations with the actuated links as known
inputs r = q3n - q3n0 are

    M12 q̈12δ + Mc r̈ + K12 q12δ + K1r r = (0, Γ2δ).

With the flat output extended by the hip, y = M[0,:2] q12δ + M[0,2:] r, the first row gives
ÿ = -K[0,:2] q12δ - K[0,2:] r, so (y, ÿ, r) fix q12δ. The leg is at rest with θ1 at its
equilibrium value when y = κ r, κ = M[0,2:] - M[0,1] K[0,2:] / K[0,1] (the knee angle that
balances the new hip posture). Choosing y*(t) = κ r*(t) therefore gives a leg trajectory
consistent with the linear dynamics that starts and ends at rest with θ1 = θ10: the moving
equilibrium that the hip reference implies. Its states (q12δ*, q̇12δ*) and its knee torque
Γ2δ* follow linearly from r* and its derivatives up to the 4th, which the Bezier reference
gives exactly. The paper's flat output y = a11 θ1δ + a12 θ2δ leaves the hip out; its
reference is y*_paper = y* - M[0,2:] r*.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..dynamics.model import ChainModel
from ..kernels import kernel_array, kernels

ORDERS = 5   # r, ṙ, r̈, r⁽³⁾, r⁽⁴⁾
# the rows of LegReference.map: θ1δ*, θ2δ*, θ̇1δ*, θ̇2δ*, θ̈1δ*, θ̈2δ*, Γ2δ*, y*_paper⁽⁰⁾..⁽⁴⁾
LEG_STATE_ROWS, KNEE_TORQUE_ROW = slice(0, 4), 6


@dataclass(slots=True)   # not frozen: a frozen dataclass takes 2 µs to build, once a sample
class LegTarget:
    """
    The leg's reference at one instant, as increments from the equilibrium q0 (SI units).

    q12: (θ1δ*, θ2δ*) rad; dq12, ddq12: their rates (rad/s, rad/s²); knee_torque: Γ2δ*
    (N·m); flat: the paper's flat-output reference y*_paper and its derivatives 1..4;
    leg_state: (θ1δ*, θ2δ*, θ̇1δ*, θ̇2δ*), the leg's state vector (the same values).
    """

    q12: np.ndarray
    dq12: np.ndarray
    ddq12: np.ndarray
    knee_torque: float
    flat: np.ndarray
    leg_state: np.ndarray


class LegReference:
    """Maps the reference of links 3..n (and its derivatives) to the leg's LegTarget."""

    def __init__(self, model: ChainModel, q0):
        q0 = np.asarray(q0, dtype=float)
        m, k = model.mass_matrix(q0), model.gravity_jacobian(q0)
        self.q0 = q0
        kappa = m[0, 2:] - m[0, 1] * k[0, 2:] / k[0, 1]
        inverse = np.linalg.inv(np.array([[m[0, 0], m[0, 1]], [-k[0, 0], -k[0, 1]]]))
        r = m.shape[0] - 2
        # One matrix from the stacked derivatives (r⁽⁰⁾..r⁽⁴⁾, each of size n-2) to
        # (θ1δ*, θ2δ*, θ̇1δ*, θ̇2δ*, θ̈1δ*, θ̈2δ*, Γ2δ*, y*_paper⁽⁰⁾..⁽⁴⁾): everything is linear.
        blocks = np.zeros((6 + 1 + ORDERS, ORDERS * r))

        def row(order):   # selects r⁽order⁾ from the stacked vector
            sel = np.zeros((r, ORDERS * r))
            sel[:, order * r:(order + 1) * r] = np.eye(r)
            return sel
        for level in range(3):   # q12⁽level⁾ from (y⁽level⁾, y⁽level+2⁾, r⁽level⁾)
            top = kappa @ row(level) - m[0, 2:] @ row(level)
            bottom = kappa @ row(level + 2) + k[0, 2:] @ row(level)
            blocks[2 * level:2 * level + 2] = inverse @ np.vstack((top, bottom))
        blocks[6] = (m[1, :2] @ blocks[4:6] + m[1, 2:] @ row(2) + k[1, :2] @ blocks[0:2]
                     + k[1, 2:] @ row(0))
        for order in range(ORDERS):
            blocks[7 + order] = (kappa - m[0, 2:]) @ row(order)
        # `target`'s affine map: rows TARGET_ROWS from the stacked derivatives minus origin
        # (q3n0, then zeros: r = q3n - q3n0)
        self.map = blocks
        self.origin = np.concatenate((q0[2:], np.zeros((ORDERS - 1) * r)))
        self._balance_slope = -k[0, 2:] / k[0, 1]

    def balanced_posture(self, q3n) -> np.ndarray:
        """
        Return (θ1, θ2) (rad) at rest with θ1 = θ10 for actuated angles q3n (..., n-2).

        θ2 is the knee angle that balances the passive joint for that hip posture,
        linearized at q0.
        """
        q3n = np.asarray(q3n, dtype=float)
        theta2 = self.q0[1] + (q3n - self.q0[2:]) @ self._balance_slope
        return np.stack((np.full(theta2.shape, self.q0[0]), theta2), axis=-1)

    def target(self, derivatives) -> LegTarget:
        """Return the LegTarget for the actuated links' reference derivatives (5, n-2), rad/s^k."""
        out = np.empty(self.map.shape[0])
        kernels().affine_map(self.map, kernel_array(np.reshape(derivatives, -1)), self.origin,
                             out)
        return LegTarget(out[0:2], out[2:4], out[4:6], float(out[KNEE_TORQUE_ROW]), out[7:],
                         out[LEG_STATE_ROWS])
