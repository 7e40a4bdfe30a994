"""
The chain's forward dynamics, RK4 integrator and collocated inverse dynamics, compiled.

The inverse dynamics (`row_collocated`) is the feedback linearization's, which the
controller's compiled sample calls (control/compiled.py `tracking_sample`).

The formulas are model.py's (absolute angles: M_φ φ̈ = S⁻ᵀ U - C_φ φ̇ - G_φ, q̈ = S⁻¹ φ̈;
M = Sᵀ M_φ S), written as loops over one chain so that numba compiles them to machine code:
the integrator runs four of these per sample and the feedback linearization one, and as
numpy calls on arrays of three entries their call overhead was half of a simulated sample.
model.py keeps its numpy form for the quantities analysed over batches of postures
(M, C q̇, G); test/test_model.py holds both to each other and to the independent
Jacobian formulation. Each run of a batch is computed by the same loop,
on its own, so run r of a batch equals the same run alone bit for bit (no BLAS, whose
summation order depends on the batch size). M_φ is symmetric positive definite: solved by
Cholesky.

Arrays: q, dq (rows, n) rad, rad/s; torque (rows, n-1) the actuated Γ2..Γn (N·m); the chain's
coefficients carry a leading axis of 1 (one chain) or rows (one chain per run), see
`ChainModel.kernel_coefficients`, and so does its joint friction (`ChainModel.joint_friction`:
torque gain, viscous and Coulomb friction per actuated joint), which the integrator and the
forward dynamics apply. Loaded through core/kernels.py: compiled ahead of time
at installation, or by numba's JIT (`warm()`, cached beside this file; where that folder
is read-only numba uses the user's cache directory).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

# numpy's rules for floating point errors (a NaN or inf result, no exception), as the
# numpy code these kernels replaced


@njit(cache=True, error_model='numpy')
def _absolute_terms(q, dq, cos_coeff, sin_coeff, moment_along, moment_across, m_abs, bias,
                    phi, dphi_squared):
    """Fill m_abs = M_φ and bias = C_φ φ̇ + G_φ for one chain (n,) (work arrays given)."""
    n = q.shape[0]
    angle = 0.0
    rate = 0.0
    for i in range(n):
        angle += q[i]
        rate += dq[i]
        phi[i] = angle
        dphi_squared[i] = rate * rate
    for j in range(n):
        m_abs[j, j] = cos_coeff[j, j]
        bias[j] = moment_along[j] * math.cos(phi[j]) - moment_across[j] * math.sin(phi[j])
    for j in range(n):
        for k in range(j + 1, n):
            c = math.cos(phi[j] - phi[k])
            s = math.sin(phi[j] - phi[k])
            # A symmetric, B antisymmetric; Δ_kj = -Δ_jk
            m_abs[j, k] = cos_coeff[j, k] * c + sin_coeff[j, k] * s
            m_abs[k, j] = m_abs[j, k]
            bias[j] += (cos_coeff[j, k] * s - sin_coeff[j, k] * c) * dphi_squared[k]
            bias[k] += (-cos_coeff[k, j] * s - sin_coeff[k, j] * c) * dphi_squared[j]


@njit(cache=True, error_model='numpy')
def _solve_spd(a, b, lower, out):
    """Solve a x = b for SPD a (n, n) by Cholesky into out; False if a is not SPD."""
    n = b.shape[0]
    for j in range(n):
        diagonal = a[j, j]
        for k in range(j):
            diagonal -= lower[j, k] * lower[j, k]
        if diagonal <= 0.0:
            return False
        lower[j, j] = math.sqrt(diagonal)
        for i in range(j + 1, n):
            entry = a[i, j]
            for k in range(j):
                entry -= lower[i, k] * lower[j, k]
            lower[i, j] = entry / lower[j, j]
    for i in range(n):
        entry = b[i]
        for k in range(i):
            entry -= lower[i, k] * out[k]
        out[i] = entry / lower[i, i]
    for i in range(n - 1, -1, -1):
        entry = out[i]
        for k in range(i + 1, n):
            entry -= lower[k, i] * out[k]
        out[i] = entry / lower[i, i]
    return True


@njit(cache=True, error_model='numpy')
def _absolute_torques(torque, friction, dq, out):
    """
    S⁻ᵀ U of one run into out (n,): entries U_j - U_{j+1}, U = (0, U2..Un) the joint torques.

    U_j = g_j Γ_j - b_j q̇_j - c_j sgn q̇_j: friction (3, n-1) holds per actuated joint the
    torque gain g, the viscous b (N·m·s/rad) and the Coulomb c (N·m) friction; with g = 1
    and b = c = 0, U_j is Γ_j bit for bit.
    """
    n = out.shape[0]
    previous = 0.0
    for j in range(n):
        if j < n - 1:
            rate = dq[j + 1]
            sign = 1.0 if rate > 0.0 else (-1.0 if rate < 0.0 else 0.0)
            here = (friction[0, j] * torque[j] - friction[1, j] * rate
                    - friction[2, j] * sign)
        else:
            here = 0.0
        out[j] = previous - here
        previous = here


@njit(cache=True, error_model='numpy')
def _row_accelerations(q, dq, torque, friction, cos_coeff, sin_coeff, moment_along,
                       moment_across, out, matrices, vectors):
    """Joint accelerations of one chain into out; False if M_φ is not positive definite."""
    n = q.shape[0]
    m_abs, lower = matrices[0], matrices[1]
    bias, phi, dphi_squared, ddphi = vectors[0], vectors[1], vectors[2], vectors[3]
    torque_abs = vectors[4]
    _absolute_torques(torque, friction, dq, torque_abs)
    _absolute_terms(q, dq, cos_coeff, sin_coeff, moment_along, moment_across, m_abs, bias,
                    phi, dphi_squared)
    for j in range(n):
        bias[j] = torque_abs[j] - bias[j]
    if not _solve_spd(m_abs, bias, lower, ddphi):
        return False
    out[0] = ddphi[0]
    for i in range(1, n):
        out[i] = ddphi[i] - ddphi[i - 1]
    return True


@njit(cache=True, error_model='numpy')
def accelerations(q, dq, torque, cos_coeff, sin_coeff, moment_along, moment_across, friction,
                  out):
    """q̈ (rows, n) into out; returns -1, or the first run whose M_φ is not SPD."""
    rows, n = q.shape
    matrices, vectors = np.empty((2, n, n)), np.empty((5, n))
    for r in range(rows):
        p = r if cos_coeff.shape[0] > 1 else 0
        f = friction[r if friction.shape[0] > 1 else 0]
        if not _row_accelerations(q[r], dq[r], torque[r], f, cos_coeff[p], sin_coeff[p],
                                  moment_along[p], moment_across[p], out[r], matrices,
                                  vectors):
            return r
    return -1


@njit(cache=True, error_model='numpy')
def rk4(q, dq, torque, h, substeps, cos_coeff, sin_coeff, moment_along, moment_across,
        friction, q_out, dq_out):
    """
    Classical RK4: `substeps` steps of h (s) per run, torques held, into q_out, dq_out.

    friction (chains, 3, n-1): per actuated joint the torque gain and the viscous and
    Coulomb friction of the true plant (`_absolute_torques`), evaluated at each stage.
    """
    rows, n = q.shape
    matrices, vectors = np.empty((2, n, n)), np.empty((5, n))
    stages = np.empty((7, n))
    a1, a2, a3, a4, v2, v3, v4 = (stages[0], stages[1], stages[2], stages[3], stages[4],
                                  stages[5], stages[6])
    probe = np.empty(n)
    half, sixth = 0.5 * h, h / 6.0
    for r in range(rows):
        p = r if cos_coeff.shape[0] > 1 else 0
        cc, sc, ga, gc = cos_coeff[p], sin_coeff[p], moment_along[p], moment_across[p]
        f = friction[r if friction.shape[0] > 1 else 0]
        u = torque[r]
        x, v = q_out[r], dq_out[r]
        x[:] = q[r]
        v[:] = dq[r]
        for _ in range(substeps):
            ok = _row_accelerations(x, v, u, f, cc, sc, ga, gc, a1, matrices, vectors)
            for i in range(n):
                v2[i] = v[i] + half * a1[i]
                probe[i] = x[i] + half * v[i]
            ok = ok and _row_accelerations(probe, v2, u, f, cc, sc, ga, gc, a2, matrices,
                                           vectors)
            for i in range(n):
                v3[i] = v[i] + half * a2[i]
                probe[i] = x[i] + half * v2[i]
            ok = ok and _row_accelerations(probe, v3, u, f, cc, sc, ga, gc, a3, matrices,
                                           vectors)
            for i in range(n):
                v4[i] = v[i] + h * a3[i]
                probe[i] = x[i] + h * v3[i]
            ok = ok and _row_accelerations(probe, v4, u, f, cc, sc, ga, gc, a4, matrices,
                                           vectors)
            if not ok:
                return r
            for i in range(n):
                x[i] = x[i] + sixth * (v[i] + 2.0 * (v2[i] + v3[i]) + v4[i])
                v[i] = v[i] + sixth * (a1[i] + 2.0 * (a2[i] + a3[i]) + a4[i])
    return -1


@njit(cache=True, error_model='numpy')
def _joint_terms(q, dq, cos_coeff, sin_coeff, moment_along, moment_across, m, bias_out,
                 matrices, vectors):
    """M = Sᵀ M_φ S (n, n) and Sᵀ (C_φ φ̇ + G_φ) (n,) of one chain into m, bias_out."""
    n = q.shape[0]
    m_abs, suffix = matrices[0], matrices[1]
    bias, phi, dphi_squared = vectors[0], vectors[1], vectors[2]
    _absolute_terms(q, dq, cos_coeff, sin_coeff, moment_along, moment_across, m_abs, bias,
                    phi, dphi_squared)
    # Sᵀ X S: entry (i, j) sums X over rows >= i and columns >= j; the upper triangle is
    # summed and mirrored, so M is exactly symmetric
    for j in range(n):
        total = 0.0
        for i in range(n - 1, -1, -1):
            total += m_abs[i, j]
            suffix[i, j] = total
    for i in range(n):
        total = 0.0
        for j in range(n - 1, i - 1, -1):
            total += suffix[i, j]
            m[i, j] = total
            m[j, i] = total
    total = 0.0
    for i in range(n - 1, -1, -1):
        total += bias[i]
        bias_out[i] = total


@njit(cache=True, error_model='numpy')
def row_collocated(q, dq, knee_torque, v, cos_coeff, sin_coeff, moment_along, moment_across,
                   out, m, h, matrices, vectors):
    """
    Γ3..Γn (n-2,) of one chain into out that give q̈3n = v whatever the knee torque does.

    τ3n = M3n v + h3n - Mcᵀ z with M12 z = Mc v + h12 - (0, Γ2): the paper's eq. 10,
    (M3n - Mcᵀ M12⁻¹ Mc) v + h3n - Mcᵀ M12⁻¹ (h12 - τ12), with one 2×2 solve. m (n, n), h
    (n,), matrices (2, n, n) and vectors (4, n) are work arrays.
    """
    n = q.shape[0]
    _joint_terms(q, dq, cos_coeff, sin_coeff, moment_along, moment_across, m, h, matrices,
                 vectors)
    b0 = h[0]
    b1 = h[1] - knee_torque
    for k in range(n - 2):
        b0 += m[0, 2 + k] * v[k]
        b1 += m[1, 2 + k] * v[k]
    det = m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]
    z0 = (m[1, 1] * b0 - m[0, 1] * b1) / det
    z1 = (m[0, 0] * b1 - m[1, 0] * b0) / det
    for i in range(n - 2):
        total = h[2 + i] - m[0, 2 + i] * z0 - m[1, 2 + i] * z1
        for k in range(n - 2):
            total += m[2 + i, 2 + k] * v[k]
        out[i] = total


def warm() -> None:
    """Compile (first call on a machine) or load every kernel, on a chain of three links."""
    n, rows = 3, 1
    state = np.zeros((rows, n))
    state[:, 0] = 1.0
    square = np.eye(n)[None]
    cos_coeff, sin_coeff = square + 1.0, square * 0.0
    moments = np.ones((1, n))
    out, torque = np.empty((rows, n)), np.zeros((rows, n - 1))
    friction = np.zeros((1, 3, n - 1))
    friction[:, 0] = 1.0
    accelerations(state, state, torque, cos_coeff, sin_coeff, moments, moments, friction, out)
    rk4(state, state, torque, 1e-3, 1, cos_coeff, sin_coeff, moments, moments, friction, out,
        np.empty((rows, n)))
