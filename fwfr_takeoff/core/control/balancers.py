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
from .momentum import MomentumFlatOutput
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
    knee torque applied over the previous period (runs,), estimate the observer's (runs, 5)
    or None, target the leg's LegTarget at t (None for a balancer whose `uses_target` is
    False), trajectory the reference of links 3..n (for balancers that look ahead).
    commit(knee) then records the knee torque that was actually sent (after the limit).
    """

    mode = ''
    needs_observer = False
    uses_target = True   # knee_torque reads its target (else it gets None)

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
    uses_target = False

    def knee_torque(self, t, q, dq, effort_knee, estimate, target, trajectory):
        return np.full(q.shape[0], self.knee_torque0)


class SentCommands:
    """
    The knee torques Γ2 (N·m) sent and not yet acting: a ring per run, the oldest at `head`.

    values (runs, delay); a balancer that predicts over the loop's delay propagates its
    estimate with them (the oldest acts over the coming period).
    """

    def __init__(self, delay: int):
        self.delay = delay
        self.values = np.zeros((0, delay))
        self.head = 0

    def reset(self, runs: int, knee_torque) -> None:
        """Start as if `knee_torque` had been sent at every sample of the delay."""
        self.values = np.full((runs, self.delay), knee_torque)
        self.head = 0

    def push(self, knee) -> None:
        """Record this sample's knee torques (runs,): the newest takes the oldest's place."""
        if self.delay:
            self.values[:, self.head] = knee
            self.head = (self.head + 1) % self.delay

    @property
    def oldest_first(self) -> np.ndarray:
        return np.roll(self.values, -self.head, axis=1)

    @oldest_first.setter
    def oldest_first(self, value) -> None:
        value = np.array(value, dtype=float)
        self.values = value.reshape(value.shape[0], self.delay)
        self.head = 0


class AdrcBalancer(Balancer):
    """
    GPI-observer-based ADRC on the flat output (paper, Section 3.1).

    Γ2δ/K0 = y*⁽⁴⁾ - γ3 (ŷ⁽³⁾ - y*⁽³⁾) - γ2 (ŷ'' - ÿ*) - γ1 (ŷ' - ẏ*) - γ0 (ŷ - y*) - ẑ,
    with y* the flat output along the moving equilibrium (`LegReference`).

    flat: None for the paper's flat output y = a11 θ1δ + a12 θ2δ (the paper's law, no
    prediction), or a `MomentumFlatOutput` (`flat_output.kind: momentum`, the sampled ADRC of
    the prototype): then y* = κ r*, and with delay > 0 (samples, `controller.delay_samples`)
    the law acts on the estimate predicted to the sample where this command acts, with the
    knee torques already sent and the hip where it was measured (the flat output's model,
    its unknown disturbance held), and on y* there.
    """

    mode = 'adrc'
    needs_observer = True

    def __init__(self, linearization: LegLinearization, zeta: float, omega: float,
                 sample_period: float = 0.0, delay: int = 0,
                 flat: Optional[MomentumFlatOutput] = None):
        super().__init__(linearization)
        _check_delay(delay)
        self.k0 = linearization.k0
        self.gains = controller_gains(zeta, omega)
        g3, g2, g1, g0 = self.gains
        self._feedback = np.array([g0, g1, g2, g3])
        self.flat = flat
        self.uses_target = flat is None   # the momentum output has its own reference
        self.delay = delay if flat is not None else 0
        self.sample_period = float(sample_period)
        self.sent = SentCommands(self.delay)
        if flat is not None and self.delay:
            ad, bd = flat.model_matrices(sample_period)
            # b (the measured acceleration's bias) does not act on the dynamics
            self._ad, self._bd = np.ascontiguousarray(ad[:5, :5]), np.ascontiguousarray(bd[:5])

    def reset(self, runs: int) -> None:
        super().reset(runs)
        self.sent.reset(runs, self.knee_torque0)

    def knee_torque(self, t, q, dq, effort_knee, estimate, target, trajectory):
        if self.flat is None:
            flat_reference = target.flat
        else:
            flat_reference = self.flat.reference(
                trajectory.derivatives(t + self.delay * self.sample_period))
            if self.delay:
                estimate = self._predicted(estimate, q)
        knee = np.empty(estimate.shape[0])
        kernels().adrc_law(kernel_array(estimate), kernel_array(flat_reference),
                           self._feedback, self.k0, self.knee_torque0, knee)
        return knee

    def _predicted(self, estimate, q) -> np.ndarray:
        """Return the estimate (runs, 5) carried over the delay with the torques already sent."""
        flat = self.flat
        assert flat is not None   # only the momentum flat output predicts
        out = np.empty((q.shape[0], 5))
        kernels().momentum_prediction(kernel_array(estimate),
                                      kernel_array(q[:, 2:] - flat.q0[2:]), self.sent.values,
                                      self.sent.head, self.knee_torque0, self._ad, self._bd,
                                      flat.c_y, flat.c_s, flat.c_r, out)
        return out

    def commit(self, knee) -> None:
        self.sent.push(knee)

    @property
    def state(self):
        return self.sent.oldest_first - self.knee_torque0

    @state.setter
    def state(self, value):
        self.sent.oldest_first = np.asarray(value, dtype=float) + self.knee_torque0


def leg_error(linearization: LegLinearization, q, dq, target: LegTarget) -> np.ndarray:
    """(θ1δ - θ1δ*, θ2δ - θ2δ*, θ̇1 - θ̇1*, θ̇2 - θ̇2*) per run, shape (runs, 4)."""
    error = np.empty((q.shape[0], 4))
    error[:, :2] = q[:, :2] - linearization.q0[:2] - target.q12
    error[:, 2:] = dq[:, :2] - target.dq12
    return error


def _check_delay(delay) -> None:
    if not (isinstance(delay, int) and delay >= 0):
        raise GainError(f'controller.delay_samples must be an integer >= 0, got {delay}')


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
    gain (`controller.lqr_gain`), if given, replaces the design: 4 values K on (θ1δ, θ2δ,
    θ̇1, θ̇2) in SI units, Γ2δ = -K x, no integral action (the paper's experiment gives K =
    [-0.5463, -0.0298, -0.007, 0.0755] in this order and sign: docs), or 5 with the
    integral's gain last.
    """

    mode = 'lqr'

    def __init__(self, linearization: LegLinearization, q_weight: float, r_weight: float,
                 sample_period: float, integral_weight: float = 0.0, gain=()):
        super().__init__(linearization)
        _positive(**{'controller.lqr_q': q_weight, 'controller.lqr_r': r_weight})
        if not (math.isfinite(integral_weight) and integral_weight >= 0):
            raise GainError(f'controller.lqr_qi must be finite and >= 0, got {integral_weight}')
        from scipy.linalg import solve_continuous_are
        a, b = linearization.a, linearization.b
        ad, bd = zoh_discretize(a, b, sample_period)
        r = np.array([[r_weight]])
        self.sample_period = float(sample_period)
        if len(gain):
            gain = np.asarray(gain, dtype=float)
            if gain.shape not in ((4,), (5,)) or not np.all(np.isfinite(gain)):
                raise GainError('controller.lqr_gain needs 4 finite values for (θ1δ, θ2δ, θ̇1, '
                                f'θ̇2), or 5 with the integral of θ1δ last; got {list(gain)}')
            self.integral = gain.size == 5
        else:
            self.integral = integral_weight > 0
            weights = [q_weight] * 4 + ([integral_weight] if self.integral else [])
            ai, bi = _with_integral(ad, bd, sample_period) if self.integral else (ad, bd)
            gain = discrete_lqr(ai, bi, np.diag(weights), r)[0]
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
        _check_delay(delay)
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
        self.sent = SentCommands(delay)   # `state` holds them as Γ2δ
        self._started = False
        self._last_t = None                # time of the last sample (s); None: one step

    def reset(self, runs: int) -> None:
        super().reset(runs)
        self.estimate = np.zeros((runs, 4))
        self.integrator = np.zeros(runs)
        self.sent.reset(runs, self.knee_torque0)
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
            self.knee_torque0, self.sent.values, self.sent.head, inputs[:steps if correct else 0],
            inputs[steps:], self.ad, self.bd, self.kalman_gain, self.gain, later[:4], correct,
            self.integrator, self.integral_gain, steps * h, target.q12[0],
            self.knee_torque0 + later[4], knee)
        return knee

    def commit(self, knee) -> None:
        self.sent.push(knee)

    @property
    def state(self):
        return np.column_stack((self.estimate, self.integrator,
                                self.sent.oldest_first - self.knee_torque0))

    @state.setter
    def state(self, value):
        value = np.asarray(value, dtype=float)
        self.estimate = value[:, :4].copy()
        self.integrator = value[:, 4].copy()
        self.sent.oldest_first = value[:, 5:] + self.knee_torque0
        self._started = True
        self._last_t = None
        self._inputs = None


def make_balancer(mode: str, model: ChainModel, linearization: LegLinearization,
                  reference: LegReference, params: dict, sample_period: float):
    """Build the balancer `mode` with its parameters from the resolved parameter set."""
    p = params
    if mode == 'adrc':
        flat = MomentumFlatOutput(model, linearization.q0) \
            if p['flat_output.kind'] == 'momentum' else None
        return AdrcBalancer(linearization, p['controller.zeta'], p['controller.omega'],
                            sample_period, p['controller.delay_samples'], flat)
    if mode == 'lqr':
        return LqrBalancer(linearization, p['controller.lqr_q'], p['controller.lqr_r'],
                           sample_period, p['controller.lqr_qi'], p['controller.lqr_gain'])
    if mode == 'lqg':
        return LqgBalancer(model, linearization, reference, sample_period,
                           p['controller.lqg_weights'], p['controller.lqg_r'],
                           p['controller.kf_process_std'],
                           math.radians(p['controller.kf_measurement_std_deg']),
                           p['controller.delay_samples'], p['controller.lqg_gain'])
    if mode == 'none':
        return NoBalancer(linearization)
    raise ValueError(f"controller.mode must be one of {', '.join(MODES)}, got {mode!r}")
