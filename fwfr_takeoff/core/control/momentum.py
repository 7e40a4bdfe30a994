"""
The momentum flat output, and the observer that measures its second derivative.

What the sampled ADRC regulates on the prototype (docs, "Control on the prototype").

The passive joint turns freely, so the chain's angular momentum about the branch,
p1 = M(q)[0,:] q̇, changes by gravity alone: ṗ1 = -G1(q), exactly (the kinetic energy does
not depend on θ1, the absolute angle of link 1, so ∂T/∂θ1 = 0). Linearized at the
equilibrium q0, the whole chain's flat output y = M(q0)[0,:] qδ has ẏ = p1 and
ÿ = -K[0,:] qδ, K = ∂G/∂q: its second derivative is a function of the angles alone. The
observer therefore measures y and ÿ = -G1(q) (the model's gravity torque at the measured
angles, nonlinear) and differentiates only once for ẏ and once for y⁽³⁾, where the paper's
GPI observer differentiates y = a11 θ1δ + a12 θ2δ four times and turns the encoders' noise
into knee torque. (The paper's y leaves the hip out; its fourth derivative holds the hip's
snap, docs "Deviations", item 5. This one keeps the hip in, as `LegReference` does.)

With the hip's angles r = q3n - q3n0 as an input (they follow their reference), the leg's
linear dynamics give, exactly,

    y⁽⁴⁾ = c_y y + c_s ÿ + c_r · r + Γ2δ / K0 + w,

where K0 is the paper's (eq. 6) and w is what the linear model misses (the hip's
acceleration, a wrong model, the nonlinearity): a random walk for the observer. The
measured ÿ carries a bias b where the model's gravity is wrong (a wrong mass), also a
random walk, slower: without it the two measurements disagree at rest and the leg settles
away from its balance. The observer is the steady-state Kalman filter of that model,
(y, y', y'', y⁽³⁾, w, b), from the two measurements, row by row (run r of a batch is the
run alone, bit for bit: core/batch.py). It reports the paper's quantities,
(ŷ, ŷ', ŷ'', ŷ⁽³⁾, ẑ) with ẑ = y⁽⁴⁾ - Γ2δ/K0 the total disturbance, so the ADRC law is the
paper's, with y* = κ r* the moving equilibrium's (`LegReference`).
"""
from __future__ import annotations

import math

import numpy as np

from ..batch import rowdot
from ..dynamics.model import ChainModel
from ..kernels import kernel_array, kernels
from .linear import steady_kalman_gain, zoh_discretize
from .observer import GainError

STATES = 6   # y, y', y'', y⁽³⁾, w, b
REPORTED = 5   # y, y', y'', y⁽³⁾, z


class MomentumFlatOutput:
    """
    The momentum flat output of a chain at its equilibrium q0 (SI units, module docstring).

    row: M(q0)[0,:], y = row · (q - q0) (kg·m²·rad); gravity_row: K[0,:]; c_y, c_s (1/s⁴,
    1/s²), c_r (kg·m²/s⁴ per rad of r) and input_gain = 1/K0 of y⁽⁴⁾'s model; kappa: the
    moving equilibrium y* = κ · r* (kg·m² per rad).
    """

    kind = 'momentum'

    def __init__(self, model: ChainModel, q0):
        q0 = np.asarray(q0, dtype=float)
        m, k = model.mass_matrix(q0), model.gravity_jacobian(q0)
        self.model, self.q0 = model, q0
        self._moment_along, self._moment_across = (kernel_array(m) for m in
                                                   model.gravity_moments)
        self.row, self.gravity_row = m[0].copy(), k[0].copy()
        inverse_mass = np.linalg.inv(m[:2, :2])
        # q12δ from (y, ÿ, r): [M[0,:2]; -K[0,:2]] q12δ = (y - M[0,2:] r, ÿ + K[0,2:] r)
        from_flat = np.linalg.inv(np.vstack((m[0, :2], -k[0, :2])))
        # y⁽⁴⁾ = -K[0,:2] q̈12 - K[0,2:] r̈, q̈12 = M12⁻¹((0, Γ2δ) - K12 q12 - K1r r - Mc r̈)
        lead = k[0, :2] @ inverse_mass
        self.c_y, self.c_s = (float(c) for c in lead @ k[:2, :2] @ from_flat)
        self.c_r = np.ascontiguousarray(
            lead @ k[:2, :2] @ from_flat @ np.vstack((-m[0, 2:], k[0, 2:])) + lead @ k[:2, 2:])
        self.input_gain = float(-lead[1])
        if not (math.isfinite(self.input_gain) and abs(self.input_gain) > 1e-12):
            raise GainError('the momentum flat output has no relative degree 4 here: choose '
                            'another operating point')
        self.kappa = m[0, 2:] - m[0, 1] * k[0, 2:] / k[0, 1]
        # y*⁽ⁱ⁾ = κ · r*⁽ⁱ⁾ as one affine map of the stacked derivatives (LegReference's way)
        hips = self.kappa.size
        self._reference_map = np.kron(np.eye(REPORTED), self.kappa[None, :])
        self._reference_origin = np.concatenate((q0[2:], np.zeros((REPORTED - 1) * hips)))

    def measure(self, q):
        """(y, ÿ) (kg·m²·rad, N·m) per run from measured angles q (runs, n): ÿ = -G1(q)."""
        q = kernel_array(q)
        y, acceleration = np.empty(q.shape[0]), np.empty(q.shape[0])
        kernels().momentum_measure(q, self.q0, self.row, self._moment_along,
                                   self._moment_across, y, acceleration)
        return y, acceleration

    def reference(self, derivatives) -> np.ndarray:
        """y*, ẏ*, ..., y*⁽⁴⁾ (5,) from the hip's reference derivatives (5, n-2), rad/s^k."""
        out = np.empty(REPORTED)
        kernels().affine_map(self._reference_map, kernel_array(np.reshape(derivatives, -1)),
                             self._reference_origin, out)
        return out

    def model_matrices(self, sample_period: float):
        """
        (Ad, Bd): the ZOH model of (y, y', y'', y⁽³⁾, w, b) over one sample period.

        Inputs, held over the period: Γ2δ (N·m), then r (rad, n-2).
        """
        a = np.zeros((STATES, STATES))
        a[0, 1] = a[1, 2] = a[2, 3] = 1.0
        a[3, 0], a[3, 2], a[3, 4] = self.c_y, self.c_s, 1.0
        b = np.zeros((STATES, 1 + self.c_r.size))
        b[3, 0], b[3, 1:] = self.input_gain, self.c_r
        ad, bd = zoh_discretize(a, b, sample_period)
        return np.ascontiguousarray(ad), np.ascontiguousarray(bd)

    def disturbance(self, states, r) -> np.ndarray:
        """Return z = y⁽⁴⁾ - Γ2δ/K0 = c_y y + c_s ÿ + c_r · r + w per run (states (runs, ≥ 5))."""
        return (self.c_y * states[:, 0] + self.c_s * states[:, 2] + rowdot(r, self.c_r)
                + states[:, 4])

    def unknown_part(self, reported, r) -> np.ndarray:
        """Return w = z - (c_y y + c_s ÿ + c_r · r) per run from (ŷ..ŷ⁽³⁾, ẑ) (runs, 5)."""
        return reported[:, 4] - (self.c_y * reported[:, 0] + self.c_s * reported[:, 2]
                                 + rowdot(r, self.c_r))


class MomentumObserver:
    """
    Steady-state Kalman filter of the momentum flat output's model (module docstring).

    noise_std: the angles' noise (rad, every joint); disturbance_std: w's random walk
    (kg·m²·rad/s⁴ per √s); bias_std: b's (N·m per √s). Batch: `estimate` takes (runs, n)
    angles; it reports (ŷ, ŷ', ŷ'', ŷ⁽³⁾, ẑ) per run, the paper's quantities.
    """

    def __init__(self, flat: MomentumFlatOutput, sample_period: float, noise_std: float,
                 disturbance_std: float, bias_std: float):
        for name, value in (('observer.noise_std_deg', noise_std),
                            ('observer.disturbance_std', disturbance_std),
                            ('observer.bias_std', bias_std)):
            if not (math.isfinite(value) and value > 0):
                raise GainError(f'{name} must be finite and > 0, got {value}')
        self.flat = flat
        self.ad, self.bd = flat.model_matrices(sample_period)
        c = np.zeros((2, STATES))   # y = x0, ÿ + b = x2 + x5 (the kernel's correction)
        c[0, 0] = c[1, 2] = c[1, 5] = 1.0
        w = 1e-24 * np.eye(STATES)
        w[4, 4] += disturbance_std ** 2 * sample_period
        w[5, 5] += bias_std ** 2 * sample_period
        v = np.diag([(noise_std * np.linalg.norm(flat.row)) ** 2,
                     (noise_std * np.linalg.norm(flat.gravity_row)) ** 2])
        self.gain = np.ascontiguousarray(steady_kalman_gain(self.ad, c, w, v))
        self.x = np.zeros((0, STATES))
        self.hip = np.zeros((0, flat.c_r.size))   # r over the period just ended (held input)
        self.initialized = False

    def estimate(self, q_measured, knee_increment, steps: int = 1) -> np.ndarray:
        """
        Process the measured angles q (runs, n) given Γ2δ (N·m, runs,) of the last period.

        steps: the sample periods since the last call (more than 1 where a link lost
        samples; the torque reported is taken as held over them). Returns (ŷ, ŷ', ŷ'',
        ŷ⁽³⁾, ẑ) per run, shape (runs, 5).
        """
        q = kernel_array(q_measured)
        y, acceleration = self.flat.measure(q)
        return self.update(y, acceleration, q[:, 2:] - self.flat.q0[2:], knee_increment, steps)

    def update(self, y, acceleration, hip, knee_increment, steps: int = 1) -> np.ndarray:
        """
        `estimate` from the flat output's measurements: y and ÿ (runs,), r (runs, n-2).

        The first call starts at the measured y and ÿ, at rest, with w = b = 0. One
        compiled call for every run (control/compiled.py `momentum_update`).
        """
        if not (isinstance(steps, int) and steps >= 1):
            raise ValueError(f'steps must be an integer >= 1, got {steps!r}')
        y = kernel_array(y)
        start = not self.initialized
        if start:
            self.x = np.empty((len(y), STATES))
            self.hip = np.empty((len(y), self.flat.c_r.size))
            self.initialized = True
        reported = np.empty((len(y), REPORTED))
        kernels().momentum_update(self.x, self.hip, y, kernel_array(acceleration),
                                  kernel_array(hip), kernel_array(knee_increment), start, steps,
                                  self.ad, self.bd, self.gain, self.flat.c_y, self.flat.c_s,
                                  self.flat.c_r, reported)
        return reported

    @property
    def state(self) -> np.ndarray:
        return np.column_stack((self.x, self.hip))

    @state.setter
    def state(self, value) -> None:
        value = np.asarray(value, dtype=float)
        self.x, self.hip = value[:, :STATES].copy(), value[:, STATES:].copy()
        self.initialized = True
