"""
Planar n-link chain with point masses at the link tips and a passive first joint.

Conventions (they fit the paper's numbers best, see PAPER-NOTES.md):

* q = (θ1, θ2, ..., θn) in rad. θ1 is the absolute angle of link 1 from the +x axis
  (counter-clockwise positive); θ2..θn are relative joint angles.
* The absolute link angles are φ = S q with S the lower-triangular matrix of ones.
* Mass m_i (kg) sits at the tip of link i of length l_i (m); gravity g (m/s²) acts along -y.
* Joint 1 is passive (the claw on the branch); joints 2..n carry the torques Γ2..Γn (N·m).

The dynamics are M(q) q̈ + C(q, q̇) q̇ + G(q) = U with U = (0, Γ2, ..., Γn).
They are written in absolute angles, where they are compact (M_φ[j,k] = a_jk cos(φj - φk),
a_jk = l_j l_k Σ_{i ≥ max(j,k)} m_i), and mapped to q by the constant S:
M = Sᵀ M_φ S, C = Sᵀ C_φ S, G = Sᵀ G_φ. C_φ is the matrix of Christoffel symbols of the
first kind, C_φ[j,k] = a_jk sin(φj - φk) φ̇k, so Ṁ - 2C is skew-symmetric.

Every function accepts a batch: arrays of shape (..., n) give results of shape (..., n) or
(..., n, n), so that Monte-Carlo runs can integrate many chains at once.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import lapack

MIN_LINKS = 3


class ModelError(ValueError):
    """Raised for a physically meaningless chain description."""


@dataclass(frozen=True)
class ChainModel:
    """Point-mass n-link chain. masses in kg, lengths in m, gravity in m/s² (positive)."""

    masses: np.ndarray
    lengths: np.ndarray
    gravity: float = 9.81
    _outboard_mass: np.ndarray = field(init=False, repr=False, compare=False)
    _inertia_coeff: np.ndarray = field(init=False, repr=False, compare=False)
    _selector: np.ndarray = field(init=False, repr=False, compare=False)
    _gravity_coeff: np.ndarray = field(init=False, repr=False, compare=False)
    _torque_map: np.ndarray = field(init=False, repr=False, compare=False)
    _differencer: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        masses = np.asarray(self.masses, dtype=float).reshape(-1)
        lengths = np.asarray(self.lengths, dtype=float).reshape(-1)
        if masses.size != lengths.size:
            raise ModelError(
                f'model.masses has {masses.size} entries but model.lengths has {lengths.size}')
        if masses.size < MIN_LINKS:
            raise ModelError(f'the chain needs n >= {MIN_LINKS} links, got n = {masses.size}')
        for name, values in (('model.masses', masses), ('model.lengths', lengths)):
            if not np.all(np.isfinite(values)) or np.any(values <= 0.0):
                raise ModelError(f'{name} must be finite and > 0, got {values.tolist()}')
        if not (math.isfinite(self.gravity) and self.gravity > 0.0):
            raise ModelError(f'model.gravity must be finite and > 0, got {self.gravity}')
        outboard = np.cumsum(masses[::-1])[::-1]
        n = masses.size
        idx = np.arange(n)
        outer = outboard[np.maximum.outer(idx, idx)]
        object.__setattr__(self, 'masses', masses)
        object.__setattr__(self, 'lengths', lengths)
        object.__setattr__(self, 'gravity', float(self.gravity))
        object.__setattr__(self, '_outboard_mass', outboard)
        object.__setattr__(self, '_inertia_coeff', outer * np.outer(lengths, lengths))
        object.__setattr__(self, '_selector', np.tril(np.ones((n, n))))
        object.__setattr__(self, '_gravity_coeff', self.gravity * lengths * outboard)
        # Row vector maps: (Γ2..Γn) -> S⁻ᵀ U, and φ̈ -> q̈ = S⁻¹ φ̈.
        inverse = np.linalg.inv(self._selector)
        object.__setattr__(self, '_torque_map', inverse[1:, :])
        object.__setattr__(self, '_differencer', inverse.T)

    @property
    def n(self) -> int:
        """Return the number of links (and joints)."""
        return self.masses.size

    # --- kinematics -------------------------------------------------------------------
    def absolute_angles(self, q):
        """Absolute link angles φ = S q (rad)."""
        return np.asarray(q, dtype=float) @ self._selector.T

    def _outboard_sum(self, x):
        """Sᵀ x: entry i is Σ_{j ≥ i} x_j (maps absolute-angle torques to joint torques)."""
        return x @ self._selector

    def mass_positions(self, q):
        """Positions of the point masses, shape (..., n, 2), in m, origin at the passive joint."""
        phi = self.absolute_angles(np.asarray(q, dtype=float))
        steps = self.lengths * np.stack((np.cos(phi), np.sin(phi)), axis=-1).swapaxes(-1, -2)
        return np.cumsum(steps, axis=-1).swapaxes(-1, -2)

    def tip_position(self, q):
        """Position of the last mass (the chain's tip), shape (..., 2), in m."""
        return self.mass_positions(q)[..., -1, :]

    def center_of_mass(self, q):
        """Centre of mass of the chain, shape (..., 2), in m."""
        return np.einsum('i,...ij->...j', self.masses, self.mass_positions(q)) / self.masses.sum()

    # --- dynamics in absolute angles -------------------------------------------------
    def _absolute_terms(self, q, dq):
        """M_φ, C_φ φ̇ and G_φ of the absolute-angle form (written for few numpy calls)."""
        phi = q @ self._selector.T
        dphi = dq @ self._selector.T
        diff = phi[..., :, None] - phi[..., None, :]
        m_abs = self._inertia_coeff * np.cos(diff)
        sin_table = self._inertia_coeff * np.sin(diff)
        if phi.ndim == 1:
            coriolis_abs = sin_table @ (dphi * dphi)
        else:
            coriolis_abs = (sin_table @ (dphi * dphi)[..., None])[..., 0]
        return m_abs, coriolis_abs, self._gravity_coeff * np.cos(phi)

    # --- dynamics in joint coordinates ----------------------------------------------
    def mass_matrix(self, q):
        """Inertia matrix M(q) (kg·m²), symmetric positive definite."""
        phi = self.absolute_angles(q)
        m_abs = self._inertia_coeff * np.cos(phi[..., :, None] - phi[..., None, :])
        return self._selector.T @ m_abs @ self._selector

    def coriolis_matrix(self, q, dq):
        """Coriolis/centrifugal matrix C(q, q̇) (kg·m²/s) built from the Christoffel symbols."""
        phi = self.absolute_angles(q)
        dphi = self.absolute_angles(dq)
        sin_diff = np.sin(phi[..., :, None] - phi[..., None, :])
        c_abs = self._inertia_coeff * sin_diff * dphi[..., None, :]
        return self._selector.T @ c_abs @ self._selector

    def gravity_vector(self, q):
        """Gravity torques G(q) = ∂V/∂q (N·m): the torques that hold the chain still at q."""
        return self._outboard_sum(self._gravity_coeff * np.cos(self.absolute_angles(q)))

    def gravity_jacobian(self, q):
        """∂G/∂q (N·m/rad): the linearized gravity stiffness."""
        diag = -self._gravity_coeff * np.sin(self.absolute_angles(q))
        return self._selector.T @ (diag[..., :, None] * self._selector)

    def mass_matrix_and_bias(self, q, dq):
        """(M(q), C(q, q̇) q̇ + G(q)) from one evaluation of the trigonometric terms."""
        m_abs, coriolis_abs, gravity_abs = self._absolute_terms(q, dq)
        return (self._selector.T @ m_abs @ self._selector,
                self._outboard_sum(coriolis_abs + gravity_abs))

    def forward_dynamics(self, q, dq, actuated_torque):
        """
        Joint accelerations q̈ (rad/s²) under the actuated torques Γ2..Γn (N·m).

        Solved in absolute angles: M_φ φ̈ = S⁻ᵀ U - C_φ φ̇ - G_φ, then q̈ = S⁻¹ φ̈
        (S⁻ᵀ U has entries U_j - U_{j+1}; S⁻¹ takes successive differences).
        """
        return self._accelerations(q, dq, np.asarray(actuated_torque, dtype=float)
                                   @ self._torque_map)

    def _accelerations(self, q, dq, torque_abs):
        """q̈ for S⁻ᵀU = torque_abs already mapped (the integrator maps it once per step)."""
        m_abs, coriolis_abs, gravity_abs = self._absolute_terms(q, dq)
        rhs = torque_abs - coriolis_abs - gravity_abs
        if rhs.ndim == 1:
            # M_φ is SPD; LAPACK's Cholesky solve costs far less call overhead than
            # np.linalg.solve for one small system, and this runs 2000 times per second.
            _, ddphi, info = lapack.dposv(m_abs, rhs)
            if info != 0:
                raise np.linalg.LinAlgError(
                    f'mass matrix not positive definite (dposv info {info})')
        else:
            ddphi = np.linalg.solve(m_abs, rhs[..., None])[..., 0]
        return ddphi @ self._differencer

    # --- energy ----------------------------------------------------------------------
    def kinetic_energy(self, q, dq):
        """Kinetic energy ½ q̇ᵀ M q̇ (J)."""
        m = self.mass_matrix(q)
        dq = np.asarray(dq, dtype=float)
        return 0.5 * np.einsum('...i,...ij,...j->...', dq, m, dq)

    def potential_energy(self, q):
        """Gravitational potential energy Σ m_i g y_i (J), zero at the passive joint's height."""
        heights = self.mass_positions(q)[..., 1]
        return self.gravity * np.einsum('i,...i->...', self.masses, heights)

    def total_energy(self, q, dq):
        """Kinetic plus potential energy (J)."""
        return self.kinetic_energy(q, dq) + self.potential_energy(q)


def rk4_step(model: ChainModel, q, dq, actuated_torque, dt: float, substeps: int = 1):
    """Advance (q, q̇) by dt (s) with the torques held, using `substeps` classical RK4 steps."""
    h = dt / substeps
    half, sixth = 0.5 * h, h / 6.0
    accel = model._accelerations
    torque = np.asarray(actuated_torque, dtype=float) @ model._torque_map
    for _ in range(substeps):
        a1 = accel(q, dq, torque)
        v2 = dq + half * a1
        a2 = accel(q + half * dq, v2, torque)
        v3 = dq + half * a2
        a3 = accel(q + half * v2, v3, torque)
        v4 = dq + h * a3
        a4 = accel(q + h * v3, v4, torque)
        q = q + sixth * (dq + 2.0 * (v2 + v3) + v4)
        dq = dq + sixth * (a1 + 2.0 * (a2 + a3) + a4)
    return q, dq
