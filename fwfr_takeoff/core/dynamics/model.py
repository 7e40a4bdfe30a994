"""
Planar n-link chain with a passive first joint: rigid links, point masses at the tips by default.

Conventions (they fit the paper's numbers best, see PAPER-NOTES.md):

* q = (θ1, θ2, ..., θn) in rad. θ1 is the absolute angle of link 1 from the +x axis
  (counter-clockwise positive); θ2..θn are relative joint angles.
* The absolute link angles are φ = S q with S the lower-triangular matrix of ones.
* Link i has length l_i (m), mass m_i (kg) with its centre of mass at a_i along the link
  and b_i across it (m, counter-clockwise of the link axis), and inertia I_i about that
  centre (kg·m²). The paper's model is the default: a_i = l_i, b_i = 0, I_i = 0 (a point
  mass at the tip). Gravity g (m/s²) acts along -y.
* Joint 1 is passive (the claw on the branch); joints 2..n carry the torques Γ2..Γn (N·m).

The dynamics are M(q) q̈ + C(q, q̇) q̇ + G(q) = U with U = (0, U2, ..., Un) and, on each
actuated joint, U_j = g_j Γ_j - b_j q̇_j - c_j sgn q̇_j: a torque gain g_j (1 by default)
and viscous b_j (N·m·s/rad) and Coulomb c_j (N·m) friction (0 by default: the paper's
model). The true plant of a simulation may carry them (`plant.*`); the controllers' model
does not (the balancers command Γ as if U = Γ; the feedback linearization of joints 3..n
compensates the gains and friction given as `controller.fl_*`, control/pfl.py). Coulomb
friction is the sign of the velocity, with no sticking: a documented simplification, which
RK4 integrates with a chatter of the velocity about zero of c_j h / (the joint's inertia)
at most.
They are written in absolute angles, where they are compact, and mapped to q by the
constant S: M = Sᵀ M_φ S, C q̇ = Sᵀ C_φ φ̇, G = Sᵀ G_φ. With Δ_jk = φj - φk,

    M_φ[j,k] = A_jk cos Δ_jk + B_jk sin Δ_jk,
    (C_φ φ̇)_j = Σ_k (A_jk sin Δ_jk - B_jk cos Δ_jk) φ̇k²,
    G_φ[j] = g (s_j cos φj - t_j sin φj),

where s_k = m_k a_k + l_k Σ_{i>k} m_i and t_k = m_k b_k are the first moments of everything
outboard of joint k, A_jk = l_j s_k and B_jk = l_j t_k for j < k (A symmetric, B
antisymmetric), and A_kk = I_k + m_k (a_k² + b_k²) + l_k² Σ_{i>k} m_i. The Coriolis form
follows from M_φ depending on angle differences only; Ṁ - 2C is skew-symmetric.

These equations are linear in the constants A_jk (j <= k), B_jk (j < k), s_k and t_k: the
chain's base parameters (`base_parameters`, named by `base_parameter_names`), n² + 2n of
them. `regressor` gives the matrix Y(q, q̇, q̈) with Y θ = M q̈ + C q̇ + G, each column the
same inverse dynamics evaluated with one base parameter 1 and the others 0, so that the
identification (core/ident) fits exactly these equations. Masses, lengths and centres of
mass enter only through them (the masses are not identifiable one by one).

Every function accepts a batch: arrays of shape (..., n) give results of shape (..., n) or
(..., n, n). The parameters may be batched too (masses of shape (runs, n), ...): then
run r of a batch of states uses chain r, which is how a Monte-Carlo study integrates many
different plants at once.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from ..batch import rows
from ..kernels import kernel_array, kernels

MIN_LINKS = 3


class ModelError(ValueError):
    """Raised for a physically meaningless chain description."""


def _parameter(name: str, values, shape, positive: bool, per: str = 'links') -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.shape[-1:] != shape[-1:]:
        raise ModelError(f'{name} has {array.shape[-1] if array.ndim else 1} entries, '
                         f'the chain has {shape[-1]} {per}')
    bad = ~np.isfinite(array) | ((array <= 0.0) if positive else np.zeros(array.shape, bool))
    if np.any(bad):
        rule = 'finite and > 0' if positive else 'finite'
        raise ModelError(f'{name} must be {rule}, got {array.tolist()}')
    return array


@dataclass(frozen=True)
class ChainModel:
    """
    Rigid n-link chain. masses (kg), lengths (m), gravity (m/s², positive).

    com_along / com_across: centre of mass of each link along / across it (m); default the
    tip (lengths) and 0. inertia: each link's inertia about its centre of mass (kg·m²),
    default 0. torque_gain, viscous_friction (N·m·s/rad), coulomb_friction (N·m): per
    actuated joint 2..n (n-1 values), default 1, 0, 0. Any parameter may carry a leading
    batch axis (one chain per run).
    """

    masses: np.ndarray
    lengths: np.ndarray
    gravity: float = 9.81
    # None means the default; after construction every parameter is an array
    com_along: Any = None
    com_across: Any = None
    inertia: Any = None
    torque_gain: Any = None
    viscous_friction: Any = None
    coulomb_friction: Any = None
    _cos_coeff: np.ndarray = field(init=False, repr=False, compare=False)
    _sin_coeff: np.ndarray = field(init=False, repr=False, compare=False)
    _moment_along: np.ndarray = field(init=False, repr=False, compare=False)
    _moment_across: np.ndarray = field(init=False, repr=False, compare=False)
    _selector: np.ndarray = field(init=False, repr=False, compare=False)
    kernel_coefficients: tuple = field(init=False, repr=False, compare=False)
    joint_friction: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        masses = np.asarray(self.masses, dtype=float)
        lengths = np.asarray(self.lengths, dtype=float)
        if masses.shape[-1:] != lengths.shape[-1:]:
            raise ModelError(f'model.masses has {masses.shape[-1]} entries but model.lengths '
                             f'has {lengths.shape[-1]}')
        n = masses.shape[-1] if masses.ndim else 1
        if n < MIN_LINKS:
            raise ModelError(f'the chain needs n >= {MIN_LINKS} links, got n = {n}')
        masses = _parameter('model.masses', masses, (n,), True)
        lengths = _parameter('model.lengths', lengths, (n,), True)
        along = _parameter('model.com_along', lengths if self.com_along is None
                           else self.com_along, (n,), False)
        across = _parameter('model.com_across', np.zeros(n) if self.com_across is None
                            else self.com_across, (n,), False)
        inertia = _parameter('model.inertia', np.zeros(n) if self.inertia is None
                             else self.inertia, (n,), False)
        if np.any(inertia < 0.0):
            raise ModelError(f'model.inertia must be >= 0, got {inertia.tolist()}')
        actuation = [_parameter(f'model.{name}', default if value is None else value,
                                (n - 1,), False, 'actuated joints')
                     for name, value, default in (
                         ('torque_gain', self.torque_gain, np.ones(n - 1)),
                         ('viscous_friction', self.viscous_friction, np.zeros(n - 1)),
                         ('coulomb_friction', self.coulomb_friction, np.zeros(n - 1)))]
        for name, values, lowest in zip(('torque_gain', 'viscous_friction', 'coulomb_friction'),
                                        actuation, (None, 0.0, 0.0)):
            if np.any(values <= 0.0) if lowest is None else np.any(values < lowest):
                rule = '> 0' if lowest is None else '>= 0'
                raise ModelError(f'model.{name} must be {rule}, got {values.tolist()}')
        if not (math.isfinite(self.gravity) and self.gravity > 0.0):
            raise ModelError(f'model.gravity must be finite and > 0, got {self.gravity}')
        batch = np.broadcast_shapes(*(a.shape[:-1] for a in (masses, lengths, along, across,
                                                             inertia, *actuation)))
        masses, lengths, along, across, inertia = (
            np.array(np.broadcast_to(a, batch + (n,)))
            for a in (masses, lengths, along, across, inertia))
        actuation = [np.array(np.broadcast_to(a, batch + (n - 1,))) for a in actuation]
        beyond = np.cumsum(masses[..., ::-1], axis=-1)[..., ::-1] - masses   # Σ_{i>k} m_i
        moment_along = masses * along + lengths * beyond
        moment_across = masses * across
        upper = np.triu(np.ones((n, n)), 1)
        cos_coeff = upper * lengths[..., :, None] * moment_along[..., None, :]
        cos_coeff = cos_coeff + np.swapaxes(cos_coeff, -1, -2)
        diagonal = inertia + masses * (along ** 2 + across ** 2) + lengths ** 2 * beyond
        cos_coeff = cos_coeff + diagonal[..., :, None] * np.eye(n)
        sin_coeff = upper * lengths[..., :, None] * moment_across[..., None, :]
        sin_coeff = sin_coeff - np.swapaxes(sin_coeff, -1, -2)
        selector = np.tril(np.ones((n, n)))
        for name, value in (('masses', masses), ('lengths', lengths), ('com_along', along),
                            ('com_across', across), ('inertia', inertia),
                            ('gravity', float(self.gravity)), ('_cos_coeff', cos_coeff),
                            ('_sin_coeff', sin_coeff),
                            ('_moment_along', self.gravity * moment_along),
                            ('_moment_across', self.gravity * moment_across),
                            ('_selector', selector), ('torque_gain', actuation[0]),
                            ('viscous_friction', actuation[1]),
                            ('coulomb_friction', actuation[2])):
            object.__setattr__(self, name, value)
        # the compiled kernels' coefficients: a leading axis of one chain, or one per run
        object.__setattr__(self, 'kernel_coefficients', tuple(
            np.ascontiguousarray(c).reshape((-1,) + c.shape[c.ndim - tail:])
            for c, tail in ((cos_coeff, 2), (sin_coeff, 2), (self._moment_along, 1),
                            (self._moment_across, 1))))
        table = np.stack(actuation, axis=-2)   # (..., 3, n-1)
        object.__setattr__(self, 'joint_friction',
                           np.ascontiguousarray(table).reshape((-1, 3, n - 1)))

    @property
    def n(self) -> int:
        """Return the number of links (and joints)."""
        return self.masses.shape[-1]

    @property
    def point_masses(self) -> bool:
        """Tell whether every link is a point mass at its tip (the paper's model)."""
        return bool(np.all(self.com_along == self.lengths) and not np.any(self.com_across)
                    and not np.any(self.inertia))

    # --- kinematics -------------------------------------------------------------------
    def absolute_angles(self, q):
        """Absolute link angles φ = S q (rad)."""
        return rows(np.asarray(q, dtype=float), self._selector.T)

    def _outboard_sum(self, x):
        """Sᵀ x: entry i is Σ_{j ≥ i} x_j (maps absolute-angle torques to joint torques)."""
        return rows(x, self._selector)

    def joint_positions(self, q):
        """Positions of the link tips (joints 2..n and the tip), shape (..., n, 2), in m."""
        phi = self.absolute_angles(np.asarray(q, dtype=float))
        steps = self.lengths[..., :, None] * np.stack((np.cos(phi), np.sin(phi)), axis=-1)
        return np.cumsum(steps, axis=-2)

    def tip_position(self, q):
        """Position of the chain's tip (the end of the last link), shape (..., 2), in m."""
        return self.joint_positions(q)[..., -1, :]

    def com_positions(self, q):
        """Centre of mass of every link, shape (..., n, 2), in m, origin at the passive joint."""
        phi = self.absolute_angles(np.asarray(q, dtype=float))
        joints = self.joint_positions(q)
        base = np.concatenate((np.zeros(joints.shape[:-2] + (1, 2)), joints[..., :-1, :]),
                              axis=-2)
        along, across = self.com_along[..., :, None], self.com_across[..., :, None]
        axis = np.stack((np.cos(phi), np.sin(phi)), axis=-1)
        normal = np.stack((-np.sin(phi), np.cos(phi)), axis=-1)
        return base + along * axis + across * normal

    # --- dynamics in absolute angles (numpy: batches of postures, analysis) ---------------
    @property
    def base_parameters(self) -> np.ndarray:
        """
        Return θ (..., n² + 2n): A_jk (j <= k, kg·m²), B_jk (j < k, kg·m²), s_k, t_k (kg·m).

        In the order of `base_parameter_names`; `regressor` @ θ is the inverse dynamics.
        """
        upper, strict = np.triu_indices(self.n), np.triu_indices(self.n, 1)
        return np.concatenate((self._cos_coeff[..., upper[0], upper[1]],
                               self._sin_coeff[..., strict[0], strict[1]],
                               self._moment_along / self.gravity,
                               self._moment_across / self.gravity), axis=-1)

    def inverse_dynamics(self, q, dq, ddq):
        """Joint torques M q̈ + C q̇ + G (N·m) that give the accelerations q̈ (rad/s²)."""
        return _inverse_dynamics(self._cos_coeff, self._sin_coeff, self._moment_along,
                                 self._moment_across, self._selector, q, dq, ddq)

    def regressor(self, q, dq, ddq):
        """
        Y(q, q̇, q̈) (..., n, n² + 2n): Y @ base_parameters = inverse_dynamics (N·m).

        Column i is `inverse_dynamics` with base parameter i equal to 1 and the others 0.
        """
        n, count = self.n, self.n * self.n + 2 * self.n
        cos_unit, sin_unit = np.zeros((count, n, n)), np.zeros((count, n, n))
        along_unit, across_unit = np.zeros((count, n)), np.zeros((count, n))
        upper, strict = np.triu_indices(n), np.triu_indices(n, 1)
        column = 0
        for j, k in zip(*upper):   # A symmetric
            cos_unit[column, j, k] = cos_unit[column, k, j] = 1.0
            column += 1
        for j, k in zip(*strict):  # B antisymmetric
            sin_unit[column, j, k], sin_unit[column, k, j] = 1.0, -1.0
            column += 1
        for k in range(n):
            along_unit[column + k, k] = self.gravity
            across_unit[column + n + k, k] = self.gravity
        add = (Ellipsis, None, slice(None))   # the columns' axis, before the joints'
        columns = _inverse_dynamics(cos_unit, sin_unit, along_unit, across_unit, self._selector,
                                    *(np.asarray(x, dtype=float)[add] for x in (q, dq, ddq)))
        return np.swapaxes(columns, -1, -2)

    def _absolute_terms(self, q, dq):
        """M_φ, C_φ φ̇ and G_φ of the absolute-angle form (written for few numpy calls)."""
        phi = rows(q, self._selector.T)
        dphi = rows(dq, self._selector.T)
        diff = phi[..., :, None] - phi[..., None, :]
        cos_diff, sin_diff = np.cos(diff), np.sin(diff)
        m_abs = self._cos_coeff * cos_diff + self._sin_coeff * sin_diff
        velocity_table = self._cos_coeff * sin_diff - self._sin_coeff * cos_diff
        gravity_abs = self._moment_along * np.cos(phi) - self._moment_across * np.sin(phi)
        coriolis_abs = (velocity_table @ (dphi * dphi)[..., None])[..., 0]
        return m_abs, coriolis_abs, gravity_abs

    def mass_matrix(self, q):
        """Inertia matrix M(q) (kg·m²), symmetric positive definite."""
        m_abs, _, _ = self._absolute_terms(np.asarray(q, dtype=float), np.zeros(self.n))
        return self._selector.T @ m_abs @ self._selector

    def coriolis_forces(self, q, dq):
        """Coriolis and centrifugal torques C(q, q̇) q̇ (N·m)."""
        _, coriolis_abs, _ = self._absolute_terms(np.asarray(q, dtype=float),
                                                  np.asarray(dq, dtype=float))
        return self._outboard_sum(coriolis_abs)

    def coriolis_matrix(self, q, dq):
        """
        Return a Coriolis matrix C(q, q̇) (kg·m²/s): C q̇ = coriolis_forces, Ṁ - 2C skew.

        In absolute angles C_φ[j,k] = (A_jk sin Δ_jk - B_jk cos Δ_jk) φ̇k (Christoffel
        symbols of the first kind); C = Sᵀ C_φ S.
        """
        phi = self.absolute_angles(q)
        dphi = self.absolute_angles(dq)
        diff = phi[..., :, None] - phi[..., None, :]
        table = self._cos_coeff * np.sin(diff) - self._sin_coeff * np.cos(diff)
        return self._selector.T @ (table * dphi[..., None, :]) @ self._selector

    @property
    def gravity_moments(self):
        """Return (A, B) (N·m, n): gravity's torque on absolute angle φi is A cos φi - B sin φi."""
        return self._moment_along, self._moment_across

    def gravity_vector(self, q):
        """Gravity torques G(q) = ∂V/∂q (N·m): the torques that hold the chain still at q."""
        _, _, gravity_abs = self._absolute_terms(np.asarray(q, dtype=float), np.zeros(self.n))
        return self._outboard_sum(gravity_abs)

    def gravity_jacobian(self, q):
        """∂G/∂q (N·m/rad): the linearized gravity stiffness."""
        phi = self.absolute_angles(q)
        diag = -self._moment_along * np.sin(phi) - self._moment_across * np.cos(phi)
        return self._selector.T @ (diag[..., :, None] * self._selector)

    # --- the integrator's dynamics (compiled.py, once per sample) -----------------------
    # The same equations as loops that numba compiles: as numpy calls on arrays of n
    # entries their overhead was half of a simulated sample. They load at their first
    # call (core/kernels.py): the nodes that never integrate nor linearize by feedback
    # (observer, trajectory, recorder) start without them. The feedback linearization's
    # inverse dynamics is compiled with the controller's sample (control/compiled.py).
    def _rows(self, *arrays):
        """
        (batch shape, arrays as contiguous (rows, width), chain coefficients per row).

        The coefficients are `kernel_coefficients` followed by `joint_friction`.

        The batch shape is None where the arrays are (rows, width) already.

        The kernels take writable C-contiguous float arrays only: numba compiles another
        version for each other layout (seconds, at the first call of a run).
        """
        arrays = [kernel_array(a) for a in arrays]
        chain_shape = self.masses.shape[:-1]
        # the simulator's case, once per sample: (runs, width) arrays of one chain or of
        # one chain per run, kept as they are (batch shape None); the general case below
        # costs ten times the kernel's call
        runs = arrays[0].shape[0] if arrays[0].ndim == 2 else -1
        if runs >= 0 and chain_shape in ((), (runs,)) and all(
                a.ndim == 2 and a.shape[0] == runs for a in arrays):
            friction_rows = self.joint_friction.shape[0]
            if friction_rows in (1, runs):
                return None, arrays, self.kernel_coefficients + (self.joint_friction,)
        shape = np.broadcast_shapes(chain_shape, *(a.shape[:-1] for a in arrays))
        flat = [np.array(np.broadcast_to(a, shape + a.shape[-1:])).reshape(-1, a.shape[-1])
                for a in arrays]
        kernel = self.kernel_coefficients + (self.joint_friction,)
        if chain_shape and chain_shape != shape:   # one chain per run, spread over the batch
            kernel = tuple(np.array(np.broadcast_to(c.reshape(chain_shape + c.shape[1:]),
                                                    shape + c.shape[1:]))
                           .reshape((-1,) + c.shape[1:]) for c in kernel)
        return shape, flat, kernel

    def forward_dynamics(self, q, dq, actuated_torque):
        """
        Joint accelerations q̈ (rad/s²) under the actuated torques Γ2..Γn (N·m).

        Solved in absolute angles: M_φ φ̈ = S⁻ᵀ U - C_φ φ̇ - G_φ, then q̈ = S⁻¹ φ̈
        (S⁻ᵀ U has entries U_j - U_{j+1}; S⁻¹ takes successive differences).
        """
        shape, (q, dq, torque), kernel = self._rows(q, dq, actuated_torque)
        ddq = np.empty_like(q)
        _check_spd(kernels().accelerations(q, dq, torque, *kernel, ddq))
        return ddq if shape is None else ddq.reshape(shape + (self.n,))

    # --- energy ----------------------------------------------------------------------
    def kinetic_energy(self, q, dq):
        """Kinetic energy ½ q̇ᵀ M q̇ (J)."""
        m = self.mass_matrix(q)
        dq = np.asarray(dq, dtype=float)
        return 0.5 * np.einsum('...i,...ij,...j->...', dq, m, dq)

    def potential_energy(self, q):
        """Gravitational potential energy Σ m_i g y_i (J), zero at the passive joint's height."""
        heights = self.com_positions(q)[..., 1]
        return self.gravity * np.sum(self.masses * heights, axis=-1)

    def total_energy(self, q, dq):
        """Kinetic plus potential energy (J)."""
        return self.kinetic_energy(q, dq) + self.potential_energy(q)


def base_parameter_names(n: int) -> list:
    """Name the base parameters of an n-link chain, in the order of `base_parameters`."""
    upper, strict = np.triu_indices(n), np.triu_indices(n, 1)
    return ([f'A{j + 1}{k + 1}' for j, k in zip(*upper)]
            + [f'B{j + 1}{k + 1}' for j, k in zip(*strict)]
            + [f's{k + 1}' for k in range(n)] + [f't{k + 1}' for k in range(n)])


def _inverse_dynamics(cos_coeff, sin_coeff, moment_along, moment_across, selector, q, dq, ddq):
    """Sᵀ (M_φ φ̈ + C_φ φ̇ + G_φ) for coefficients and states that broadcast together."""
    q, dq, ddq = (np.asarray(x, dtype=float) for x in (q, dq, ddq))
    phi, dphi, ddphi = (rows(x, selector.T) for x in (q, dq, ddq))
    diff = phi[..., :, None] - phi[..., None, :]
    cos_diff, sin_diff = np.cos(diff), np.sin(diff)
    m_abs = cos_coeff * cos_diff + sin_coeff * sin_diff
    velocity_table = cos_coeff * sin_diff - sin_coeff * cos_diff
    torque = (np.sum(m_abs * ddphi[..., None, :], axis=-1)
              + np.sum(velocity_table * (dphi * dphi)[..., None, :], axis=-1)
              + moment_along * np.cos(phi) - moment_across * np.sin(phi))
    return np.cumsum(torque[..., ::-1], axis=-1)[..., ::-1]   # Sᵀ: Σ_{j >= i}


def _check_spd(failed_run: int) -> None:
    if failed_run >= 0:
        raise np.linalg.LinAlgError(f'mass matrix not positive definite (run {failed_run})')


def rk4_step(model: ChainModel, q, dq, actuated_torque, dt: float, substeps: int = 1):
    """Advance (q, q̇) by dt (s) with the torques held, using `substeps` classical RK4 steps."""
    shape, (q, dq, torque), kernel = model._rows(q, dq, actuated_torque)
    q_next, dq_next = np.empty_like(q), np.empty_like(dq)
    _check_spd(kernels().rk4(q, dq, torque, dt / substeps, int(substeps), *kernel, q_next,
                             dq_next))
    if shape is None:
        return q_next, dq_next
    return q_next.reshape(shape + (model.n,)), dq_next.reshape(shape + (model.n,))
