"""
An independent formulation of the chain's dynamics, and the physical check of a log.

The model in `model.py` works in absolute angles with Christoffel symbols. This one uses
the Jacobians of each link's centre of mass in joint coordinates (Newton's and Euler's laws
for each link projected on the joints): M = Σ m_i J_iᵀ J_i + Σ I_i r_iᵀ r_i,
C q̇ = Σ m_i J_iᵀ (J̇_i q̇), G = Σ m_i g J_iᵀ ŷ, with r_i the row that gives the link's
absolute angular rate. It shares no code with `model.py`, so agreement between the two is
evidence, not tautology.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp


class JacobianChain:
    """
    Rigid-link chain from per-link Jacobians (kg, m, kg·m², m/s²), loops over plain floats.

    com_along / com_across / inertia as in `ChainModel` (default: point masses at the tips).
    """

    def __init__(self, masses, lengths, gravity=9.81, com_along=None, com_across=None,
                 inertia=None):
        self.m = [float(x) for x in masses]
        self.lengths = [float(x) for x in lengths]
        self.n = len(self.m)
        self.along = [float(x) for x in (lengths if com_along is None else com_along)]
        self.across = [float(x) for x in ([0.0] * self.n if com_across is None else com_across)]
        self.inertia = [float(x) for x in ([0.0] * self.n if inertia is None else inertia)]
        self.g = float(gravity)

    def _jacobians(self, q, dq):
        n = self.n
        phi, total = [], 0.0
        for angle in q:
            total += angle
            phi.append(total)
        dphi, rate = [], 0.0
        for velocity in dq:
            rate += velocity
            dphi.append(rate)
        jac, jdot_qdot = [], []
        for i in range(n):
            # ∂p_i/∂φ_j: l_j (-sin φj, cos φj) for j < i, and for j = i the centre of mass
            # offset (a_i, b_i) rotated by φ_i, turned by 90°.
            dp_dphi = []
            for link in range(i):
                dp_dphi.append((-self.lengths[link] * math.sin(phi[link]),
                                self.lengths[link] * math.cos(phi[link])))
            a, b, c, s = self.along[i], self.across[i], math.cos(phi[i]), math.sin(phi[i])
            dp_dphi.append((-a * s - b * c, a * c - b * s))
            j = np.zeros((2, n))
            for k in range(n):   # φ_link = q_1 + ... + q_link, so ∂p_i/∂q_k = Σ_{link ≥ k}
                for link in range(k, i + 1):
                    j[0, k] += dp_dphi[link][0]
                    j[1, k] += dp_dphi[link][1]
            # J̇_i q̇ = d/dt(ṗ_i) minus the q̈ part: every lever arm turned by 90° again
            acc = np.zeros(2)
            for link in range(i):
                acc[0] -= self.lengths[link] * dphi[link] ** 2 * math.cos(phi[link])
                acc[1] -= self.lengths[link] * dphi[link] ** 2 * math.sin(phi[link])
            acc[0] -= (a * c - b * s) * dphi[i] ** 2
            acc[1] -= (a * s + b * c) * dphi[i] ** 2
            jac.append(j)
            jdot_qdot.append(acc)
        return jac, jdot_qdot

    def terms(self, q, dq):
        """(M, C q̇, G) in joint coordinates."""
        jac, jdq = self._jacobians(q, dq)
        m = sum(mi * j.T @ j for mi, j in zip(self.m, jac))
        for i, inertia in enumerate(self.inertia):   # the link turns at φ̇_i = Σ_{k ≤ i} q̇_k
            row = np.array([1.0 if k <= i else 0.0 for k in range(self.n)])
            m = m + inertia * np.outer(row, row)
        coriolis = sum(mi * j.T @ a for mi, j, a in zip(self.m, jac, jdq))
        gravity = sum(mi * self.g * j.T @ np.array([0.0, 1.0]) for mi, j in zip(self.m, jac))
        return m, coriolis, gravity

    def accelerations(self, q, dq, actuated_torque):
        m, coriolis, gravity = self.terms(q, dq)
        u = np.concatenate(([0.0], actuated_torque))
        return np.linalg.solve(m, u - coriolis - gravity)

    def propagate(self, q, dq, actuated_torque, duration):
        """State after `duration` s with the torque held, by DOP853 at tight tolerance."""
        n = self.n

        def rhs(_, x):
            return np.concatenate((x[n:], self.accelerations(x[:n], x[n:], actuated_torque)))
        sol = solve_ivp(rhs, (0.0, duration), np.concatenate((q, dq)), method='DOP853',
                        rtol=1e-12, atol=1e-13)
        return sol.y[:n, -1], sol.y[n:, -1]


def one_step_errors(chain: JacobianChain, series: dict, sample_period: float, every: int = 1):
    """
    Propagate each logged state one sample and compare with the next logged state.

    State k is driven by the torque applied over [t_k, t_k+1] (the effort of sample k+1).
    Returns max |Δq| (rad) and max |Δq̇| (rad/s) per checked sample.
    """
    q, dq, effort = series['q'], series['dq'], series['effort']
    dq_err, dv_err = [], []
    for k in range(0, len(q) - 1, every):
        q1, dq1 = chain.propagate(q[k], dq[k], effort[k + 1][1:], sample_period)
        dq_err.append(np.max(np.abs(q1 - q[k + 1])))
        dv_err.append(np.max(np.abs(dq1 - dq[k + 1])))
    return np.array(dq_err), np.array(dv_err)
