"""
Leg balancers: the knee torque Γ2 that keeps the passive joint upright.

Every balancer has the same interface, so the cascade, the simulator and the controller
node do not care which one runs. They all work on a batch of runs (arrays of shape
(runs, ...)); a node is a batch of one. All follow the leg's moving equilibrium that the
reference of links 3..n implies (`LegReference`), and add the equilibrium knee torque
G2(q0) of the model to their increment Γ2δ.

* `adrc`: the paper's GPI-observer ADRC on the flat output, with the y* terms of its law.
* `lqr`: the baseline, discrete LQR on the measured leg state with integral action on θ1.
* `lqg`: the prototype's balancer: a Kalman filter on the measured angles only (no
  velocities needed), a prediction over the known loop delay with the commands already
  sent, discrete LQR with integral action on θ1, and the hip feedforward.
* `none`: the knee holds G2(q0) and nothing else.
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np

from ..batch import rowdot
from ..dynamics.linearization import LegLinearization
from ..dynamics.model import ChainModel
from ..kernels import kernel_array, kernels
from .leg_reference import KNEE_TORQUE_ROW, LEG_STATE_ROWS, ORDERS, LegReference, LegTarget
from .linear import discrete_lqr, steady_kalman_gain, zoh_discretize
from .observer import GainError, controller_gains

MODES = ('adrc', 'lqr', 'lqg', 'none')


def _positive(**values):
    for name, value in values.items():
        if not (math.isfinite(value) and value > 0):
            raise GainError(f'{name} must be finite and > 0, got {value}')


class Balancer:
    """
    The interface. State lives in arrays with a leading run axis (see `state`).

    knee_torque(t, q, dq, effort_knee, estimate, target, trajectory) -> Γ2 (N·m, shape
    (runs,)): t the sample time (s), q and dq the measured state (runs, n), effort_knee the
    knee torque applied over the previous period (runs,), estimate the GPI observer's
    (runs, 5) or None, target the leg's LegTarget at t, trajectory the reference of links
    3..n (for balancers that look ahead). commit(knee) then records the knee torque that
    was actually sent (after the limit).
    """

    mode = ''
    needs_observer = False

    def __init__(self, linearization: LegLinearization):
        self.linearization = linearization
        self.knee_torque0 = linearization.knee_torque0
        self.runs = 0

    def reset(self, runs: int) -> None:
        """Start a batch of `runs` runs from rest (subclasses add their own state)."""
        self.runs = runs

    def commit(self, knee) -> None:
        """Record the limited knee torque sent for this sample (N·m, shape (runs,))."""

    @property
    def state(self) -> np.ndarray:
        """Return the internal state, shape (runs, m) (m = 0 for a static law)."""
        return np.zeros((self.runs, 0))

    @state.setter
    def state(self, value) -> None:
        pass


class NoBalancer(Balancer):
    """No feedback on the leg: the knee holds the equilibrium torque G2(q0) only."""

    mode = 'none'

    def knee_torque(self, t, q, dq, effort_knee, estimate, target, trajectory):
        return np.full(q.shape[0], self.knee_torque0)


class AdrcBalancer(Balancer):
    """
    GPI-observer-based ADRC on the flat output (paper, Section 3.1).

    Γ2δ/K0 = y*⁽⁴⁾ - γ3 (ŷ⁽³⁾ - y*⁽³⁾) - γ2 (ŷ'' - ÿ*) - γ1 (ŷ' - ẏ*) - γ0 (ŷ - y*) - ẑ,
    with y* the paper's flat output along the moving equilibrium (`LegReference`).
    """

    mode = 'adrc'
    needs_observer = True

    def __init__(self, linearization: LegLinearization, zeta: float, omega: float):
        super().__init__(linearization)
        self.k0 = linearization.k0
        self.gains = controller_gains(zeta, omega)
        g3, g2, g1, g0 = self.gains
        self._feedback = np.array([g0, g1, g2, g3])

    def knee_torque(self, t, q, dq, effort_knee, estimate, target, trajectory):
        knee = np.empty(estimate.shape[0])
        kernels().adrc_law(kernel_array(estimate), kernel_array(target.flat), self._feedback,
                           self.k0, self.knee_torque0, knee)
        return knee


def leg_error(linearization: LegLinearization, q, dq, target: LegTarget) -> np.ndarray:
    """(θ1δ - θ1δ*, θ2δ - θ2δ*, θ̇1 - θ̇1*, θ̇2 - θ̇2*) per run, shape (runs, 4)."""
    error = np.empty((q.shape[0], 4))
    error[:, :2] = q[:, :2] - linearization.q0[:2] - target.q12
    error[:, 2:] = dq[:, :2] - target.dq12
    return error


def _with_integral(ad, bd, sample_period):
    """Augment (Ad, Bd) of the leg with ι⁺ = ι + h θ1δ (integral action on the passive joint)."""
    n = ad.shape[0]
    a = np.zeros((n + 1, n + 1))
    a[:n, :n] = ad
    a[n, 0] = sample_period
    a[n, n] = 1.0
    return a, np.vstack((bd, [[0.0]]))


class LqrBalancer(Balancer):
    """
    LQR on the measured leg state (θ1δ, θ2δ, θ̇1, θ̇2) about the moving equilibrium.

    The gain is the discrete LQR of the ZOH model at the sample period (Q = q·I, R = r), so
    that it is optimal and stabilizing at the rate it runs; `continuous_gain` is the
    paper's design. With integral_weight > 0 the state is extended by ι = h Σ (θ1δ - θ1δ*)
    with that weight, which removes the steady lean a wrong model or a moved hip leaves.
    """

    mode = 'lqr'

    def __init__(self, linearization: LegLinearization, q_weight: float, r_weight: float,
                 sample_period: float, integral_weight: float = 0.0):
        super().__init__(linearization)
        _positive(**{'controller.lqr_q': q_weight, 'controller.lqr_r': r_weight})
        if not (math.isfinite(integral_weight) and integral_weight >= 0):
            raise GainError(f'controller.lqr_qi must be finite and >= 0, got {integral_weight}')
        from scipy.linalg import solve_continuous_are
        a, b = linearization.a, linearization.b
        ad, bd = zoh_discretize(a, b, sample_period)
        r = np.array([[r_weight]])
        self.sample_period = float(sample_period)
        self.integral = integral_weight > 0
        if self.integral:
            ai, bi = _with_integral(ad, bd, sample_period)
            gain = discrete_lqr(ai, bi, np.diag([q_weight] * 4 + [integral_weight]), r)[0]
        else:
            gain = discrete_lqr(ad, bd, q_weight * np.eye(4), r)[0]
        self.gain, self.integral_gain = gain[:4], (gain[4] if self.integral else 0.0)
        pc = solve_continuous_are(a, b, q_weight * np.eye(4), r)
        self.continuous_gain = np.linalg.solve(r, b.T @ pc)[0]
        self.integrator = np.zeros(0)

    def reset(self, runs: int) -> None:
        super().reset(runs)
        self.integrator = np.zeros(runs)

    def knee_torque(self, t, q, dq, effort_knee, estimate, target, trajectory):
        error = leg_error(self.linearization, q, dq, target)
        knee = (self.knee_torque0 + target.knee_torque - rowdot(error, self.gain)
                - self.integral_gain * self.integrator)
        if self.integral:
            self.integrator = self.integrator + self.sample_period * error[:, 0]
        return knee

    @property
    def state(self):
        return self.integrator[:, None]

    @state.setter
    def state(self, value):
        self.integrator = np.array(value[:, 0], dtype=float)


class LqgBalancer(Balancer):
    """
    Delay-aware LQG with integral action: what the prototype needs.

    * Estimator: a steady-state Kalman filter on the ZOH leg model driven by the knee torque
      that was applied (the `effort` the plant reports) and by the hip's reference (its
      angle and acceleration enter the leg as known inputs), corrected by the two measured
      encoder angles only. No velocity measurement is used: the prototype has none.
    * Prediction: the command computed now acts `delay` samples later (serial link,
      torque loop); the estimate is propagated over those samples with the commands
      already sent, so that the feedback acts on the state the command will meet.
    * Regulator: discrete LQR of the leg about the moving equilibrium, extended by the
      integral of θ1δ - θ1δ*, plus the feedforward knee torque Γ2δ* of the hip reference.

    weights: Q diagonal (θ1δ, θ2δ, θ̇1, θ̇2, ι) in SI units; r_weight: R (1/(N·m)²);
    process_std: acceleration disturbance of the filter's model (rad/s², on θ̈1 and θ̈2);
    measurement_std: angle noise of the filter's model (rad); delay: whole samples.
    """

    mode = 'lqg'

    def __init__(self, model: ChainModel, linearization: LegLinearization,
                 reference: LegReference, sample_period: float, weights, r_weight: float,
                 process_std: float, measurement_std: float, delay: int, gain=()):
        super().__init__(linearization)
        weights = [float(w) for w in weights]
        if len(weights) != 5 or not all(math.isfinite(w) and w >= 0 for w in weights) \
                or weights[4] <= 0:
            raise GainError('controller.lqg_weights needs 5 finite weights >= 0 for (θ1δ, θ2δ, '
                            f'θ̇1, θ̇2, ∫θ1δ), the last > 0; got {weights}')
        _positive(**{'controller.lqg_r': r_weight, 'controller.kf_process_std': process_std,
                     'controller.kf_measurement_std_deg': measurement_std})
        if not (isinstance(delay, int) and delay >= 0):
            raise GainError(f'controller.delay_samples must be an integer >= 0, got {delay}')
        q0 = linearization.q0
        m, k = model.mass_matrix(q0), model.gravity_jacobian(q0)
        m12_inv = np.linalg.inv(m[:2, :2])
        exogenous = np.zeros((4, 2 * (model.n - 2)))   # inputs (r, r̈) of the actuated links
        exogenous[2:, :model.n - 2] = -m12_inv @ k[:2, 2:]
        exogenous[2:, model.n - 2:] = -m12_inv @ m[:2, 2:]
        inputs = np.hstack((linearization.b, exogenous))
        ad, bd_all = zoh_discretize(linearization.a, inputs, sample_period)
        self.ad, self.bd, self.ed = (np.ascontiguousarray(ad), np.ascontiguousarray(bd_all[:, 0]),
                                     bd_all[:, 1:])
        # one affine map from the reference's stacked derivatives (LegReference's layout)
        # at the time a command acts: the leg's state there (θδ*, θ̇δ*, 4), Γ2δ* there,
        # and Ed (r, r̈) over the period from there (4: the next sample's newest input)
        r = model.n - 2
        exogenous_map = np.zeros((4, ORDERS * r))
        exogenous_map[:, :r], exogenous_map[:, 2 * r:3 * r] = self.ed[:, :r], self.ed[:, r:]
        self._later_map = np.vstack((reference.map[LEG_STATE_ROWS],
                                     reference.map[KNEE_TORQUE_ROW], exogenous_map))
        self.sample_period = float(sample_period)
        self.delay = delay
        self.reference = reference
        if len(gain):
            gain = np.asarray(gain, dtype=float)
            if gain.shape != (5,) or not np.all(np.isfinite(gain)):
                raise GainError(f'controller.lqg_gain needs 5 finite values, got {list(gain)}')
        else:
            ai, bi = _with_integral(ad, bd_all[:, :1], sample_period)
            gain = discrete_lqr(ai, bi, np.diag(weights), np.array([[r_weight]]))[0]
        self.gain, self.integral_gain = np.ascontiguousarray(gain[:4]), gain[4]
        c = np.zeros((2, 4))
        c[0, 0] = c[1, 1] = 1.0
        disturbance = np.zeros((4, 2))
        disturbance[2:] = np.eye(2) * sample_period
        w = disturbance @ disturbance.T * process_std ** 2 + 1e-18 * np.eye(4)
        self.kalman_gain = np.ascontiguousarray(
            steady_kalman_gain(ad, c, w, np.eye(2) * measurement_std ** 2))
        self._q012 = np.ascontiguousarray(linearization.q0[:2])
        # the hip reference's inputs of the last sample (_inputs_over), None before the first
        self._inputs: Optional[np.ndarray] = None
        self._inputs_of = None    # the trajectory they were computed from
        self._window = np.empty((delay + 1, 4))   # their buffer between consecutive samples
        self._newest = np.zeros(4)   # the input over the period after the last one they hold
        self.estimate = np.zeros((0, 4))
        self.integrator = np.zeros(0)
        # the knee torques Γ2 already sent: a ring, the oldest at sent_head (`state` holds
        # them as Γ2δ)
        self.sent = np.zeros((0, delay))
        self.sent_head = 0
        self._started = False
        self._last_t = None                # time of the last sample (s); None: one step

    def reset(self, runs: int) -> None:
        super().reset(runs)
        self.estimate = np.zeros((runs, 4))
        self.integrator = np.zeros(runs)
        self.sent = np.full((runs, self.delay), self.knee_torque0)
        self.sent_head = 0
        self._started = False
        self._last_t = None
        self._inputs = None

    def _at(self, trajectory, t: float) -> np.ndarray:
        """(θδ*, θ̇δ*, Γ2δ*, Ed (r, r̈) over the period from t) at t (s), as _later_map."""
        values = np.empty(9)
        kernels().affine_map(self._later_map, kernel_array(np.reshape(
            trajectory.derivatives(t), -1)), self.reference.origin, values)
        return values

    def _inputs_over(self, trajectory, t: float, steps: int, next_sample: bool) -> np.ndarray:
        """
        Return the hip reference's inputs over the periods from t - steps h to t + (delay-1) h.

        (steps + delay, 4), oldest first: the periods predicted over since the last sample,
        then those the command waits for. From one sample to the next (next_sample: t is
        one period after the last call's) only the newest is new, and the last sample
        computed it (with its reference for when its command acts), so the window shifts.
        """
        h, delay = self.sample_period, self.delay
        if next_sample and self._inputs is not None and trajectory is self._inputs_of:
            window = self._window
            window[:delay] = self._inputs[len(self._inputs) - delay:]
            window[delay] = self._newest
        else:
            window = np.array([self._at(trajectory, t + j * h)[5:]
                               for j in range(-steps, delay)])
        self._inputs, self._inputs_of = window, trajectory
        return window

    def knee_torque(self, t, q, dq, effort_knee, estimate, target, trajectory):
        h = self.sample_period
        correct = self._started   # else start at the measured angles, at rest
        # samples lost on a link (a bridge's dropped frames) are predicted over, with the
        # torque reported as acting; without losses this is one step
        gap = round((t - self._last_t) / h) if correct and self._last_t is not None else 0
        steps = max(1, gap)
        self._started, self._last_t = True, t
        inputs = self._inputs_over(trajectory, t, steps, gap == 1)
        later = self._at(trajectory, t + self.delay * h)   # when this command acts
        self._newest = later[5:]
        knee = np.empty(q.shape[0])
        kernels().lqg_sample(
            self.estimate, kernel_array(q), self._q012, kernel_array(effort_knee),
            self.knee_torque0, self.sent, self.sent_head, inputs[:steps if correct else 0],
            inputs[steps:], self.ad, self.bd, self.kalman_gain, self.gain, later[:4], correct,
            self.integrator, self.integral_gain, steps * h, target.q12[0],
            self.knee_torque0 + later[4], knee)
        return knee

    def commit(self, knee) -> None:
        if self.delay:   # the newest takes the oldest's place in the ring
            self.sent[:, self.sent_head] = knee
            self.sent_head = (self.sent_head + 1) % self.delay

    @property
    def state(self):
        oldest_first = np.roll(self.sent, -self.sent_head, axis=1) - self.knee_torque0
        return np.column_stack((self.estimate, self.integrator, oldest_first))

    @state.setter
    def state(self, value):
        value = np.asarray(value, dtype=float)
        self.estimate = value[:, :4].copy()
        self.integrator = value[:, 4].copy()
        self.sent = value[:, 5:] + self.knee_torque0
        self.sent_head = 0
        self._started = True
        self._last_t = None
        self._inputs = None


def make_balancer(mode: str, model: ChainModel, linearization: LegLinearization,
                  reference: LegReference, params: dict, sample_period: float):
    """Build the balancer `mode` with its parameters from the resolved parameter set."""
    p = params
    if mode == 'adrc':
        return AdrcBalancer(linearization, p['controller.zeta'], p['controller.omega'])
    if mode == 'lqr':
        return LqrBalancer(linearization, p['controller.lqr_q'], p['controller.lqr_r'],
                           sample_period, p['controller.lqr_qi'])
    if mode == 'lqg':
        return LqgBalancer(model, linearization, reference, sample_period,
                           p['controller.lqg_weights'], p['controller.lqg_r'],
                           p['controller.kf_process_std'],
                           math.radians(p['controller.kf_measurement_std_deg']),
                           p['controller.delay_samples'], p['controller.lqg_gain'])
    if mode == 'none':
        return NoBalancer(linearization)
    raise ValueError(f"controller.mode must be one of {', '.join(MODES)}, got {mode!r}")
