"""
The chain, its joint friction and its torque gains identified from logged angles and torques.

The equations are the model's own (dynamics/model.py), linear in its base parameters θ:

    Y(q, q̇, q̈) θ = U,   U_1 = 0 (the passive joint),
    U_j = g_j Γ_j - b_j q̇_j - c_j sgn q̇_j on each actuated joint j = 2..n,

with Γ_j the torque that acted (the log's effort), b_j viscous and c_j Coulomb friction and
g_j a torque gain. The unknowns are θ (n² + 2n), b_2..b_n, c_2..c_n and g_3..g_n: the knee's
gain g_2 is 1 by definition, because motion cannot tell the chain's inertia from the scale
of the torques (every term scales together). The model is thus identified in units of the
knee's torque, which is what the knee's controller commands; were the knee's true gain
g_2, every identified parameter would be the true one divided by g_2.

From a log (the Nucleo sends angles only):

* the regressor is evaluated on angles filtered at `differentiation_cutoff_hz` (zero phase:
  Butterworth, 4th order, forward and backward), q̇ and q̈ their central differences; the
  Coulomb column takes the sign of the velocity of a wider filter (`sign_cutoff_hz`), so
  that it changes when the joint turns;
* the torque at sample t_k is the mean of the periods before and after it (the log's
  effort at t_k is the torque that acted over the period that ends there);
* every column of the regressor and the torques then pass the same zero-phase filter F
  (`cutoff_hz`): F(Y) θ = F(Y θ) exactly, the equations hold filtered, and the angles'
  noise twice differentiated is cut to F's band. That matters: noise in the regressor
  shrinks the estimates (errors in the variables), most of all in the passive joint's
  equation, whose torque is zero. Measured on 20 plants within ±10 % under the prototype
  profile, the worst error of a base parameter (inertias, low): 0.5 % with F at 3 Hz (40 s
  runs), 2.2 % at 5 Hz and 16 % at 8 Hz (20 s runs);
* the first and last `edge_s` of every contiguous stretch of samples are dropped (the
  filter's start and end), and one sample in every fs / (2 cutoff) is kept, so that the
  residuals of successive rows are nearly independent and the standard errors mean what
  they say;
* weighted least squares, one weight per joint's equation (1 / the residual's standard
  deviation of the previous pass, three passes from ordinary least squares), on columns
  scaled to unit norm; the condition number is that of the weighted, scaled regressor.

The hip's clearance: the robot reports the torques it set, and while the hip's gear crosses
its clearance after a reversal none of that torque reaches the link (sim/actuators.py). Left
out, this made the hip's friction come out 55 % off and its gain 2.5 % (20 draws, the
prototype). The fit therefore adds, on the hip's equation, the torque the clearance's model
keeps from the link, L3 (`clearance_losses`), with an unknown gain k3 (g3 where the model
holds), and tries the clearances of a grid (`clearance_candidates`, in steps of what the
gear crosses in one sample): the one whose hip equation fits best is taken, 0 (none) unless
another explains 1 % of its residual. The grid's clearances act through whole samples of
lost torque, so the clearance is found to one step (0.6° at the profile's 300°/s).

The knee's torque must carry an excitation of its own (`controller.knee_dither_*`): a knee
torque that is all feedback of the state is correlated with the state's errors, and the
fit is biased (measured on 5 draws without it: condition numbers 56-101, base parameters up
to 6.4 % off; with it 9-18 and 0.5 %). Early in this work, with the filter on the angles
only, the estimates came out 70 % low without it.
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional

import numpy as np

from .. import contract as ifc
from ..dynamics.model import ChainModel, ModelError, base_parameter_names
from ..logs import cdr
from ..logs.mcap_log import read_log


class IdentificationError(ValueError):
    """A log that cannot give an identification, or a fit that must not be trusted."""


@dataclass(frozen=True)
class Settings:
    """How the logs are turned into equations (see the module's docstring)."""

    cutoff_hz: float = 3.0        # F: the regression's zero-phase low-pass
    differentiation_cutoff_hz: float = 25.0   # the angles the regressor is evaluated on
    sign_cutoff_hz: float = 40.0  # the velocity whose sign the Coulomb friction takes
    edge_s: float = 0.6           # dropped at both ends of a contiguous stretch (s)
    min_duration_s: float = 10.0  # of usable samples over all fitted logs (s)
    max_condition: float = 1e3    # above it the regressor is not exciting enough
    max_saturated: float = 0.01   # the share of samples a torque may sit at its limit
    max_passes: int = 3
    clearance_deg: Optional[float] = None   # the hip's clearance; None: the log's profile's


@dataclass
class ExcitationLog:
    """One log's measured angles (rad) and applied torques (N·m) at its samples."""

    path: Path
    sha256: str
    parameters: dict
    names: list
    stamps_ns: np.ndarray
    q: np.ndarray
    effort: np.ndarray
    period: float

    def stretches(self) -> List[slice]:
        """Return the runs of contiguous samples (a lost sample splits them)."""
        step = np.diff(self.stamps_ns) / 1e9
        breaks = np.flatnonzero(np.abs(step - self.period) > 0.25 * self.period) + 1
        bounds = np.concatenate(([0], breaks, [len(self.stamps_ns)]))
        return [slice(a, b) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]

    def tail(self, fraction: float) -> 'ExcitationLog':
        """Return the last `fraction` of the samples as a log of its own (held out)."""
        return self._part(slice(int(len(self.stamps_ns) * (1.0 - fraction)), None))

    def head(self, fraction: float) -> 'ExcitationLog':
        """Return the first 1 - `fraction` of the samples (what the tail leaves)."""
        return self._part(slice(0, int(len(self.stamps_ns) * (1.0 - fraction))))

    def _part(self, part: slice) -> 'ExcitationLog':
        return ExcitationLog(self.path, self.sha256, self.parameters, self.names,
                             self.stamps_ns[part], self.q[part], self.effort[part], self.period)


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, 'rb') as stream:
        for block in iter(lambda: stream.read(1 << 20), b''):
            digest.update(block)
    return digest.hexdigest()


def read_excitation(path) -> ExcitationLog:
    """Read the measured angles and applied torques of /joint_states from a run's log."""
    log = read_log(path)
    messages = log.messages.get(ifc.JOINT_STATES, [])
    if not messages:
        raise IdentificationError(f'{path}: no {ifc.JOINT_STATES} messages')
    rows = {}
    names: list = []
    for _, data in messages:
        stamp, _, joint_names, position, _, effort = cdr.decode_joint_state(data)
        if not names:
            names = joint_names
        if joint_names != names or len(position) != len(names):
            raise IdentificationError(f'{path}: {ifc.JOINT_STATES} changes its joints '
                                      f'({names} then {joint_names})')
        if len(effort) != len(names):
            raise IdentificationError(
                f'{path}: {ifc.JOINT_STATES} carries no applied torques (effort has '
                f'{len(effort)} values for {len(names)} joints): identification needs them')
        rows[stamp] = (position, effort)
    stamps = np.array(sorted(rows))
    parameters = log.parameters
    period = parameters.get('timing.sample_period')
    if not period:
        raise IdentificationError(f'{path}: the log records no timing.sample_period')
    return ExcitationLog(Path(path), _sha256(Path(path)), parameters, list(names), stamps,
                         np.array([rows[s][0] for s in stamps], dtype=float),
                         np.array([rows[s][1] for s in stamps], dtype=float), float(period))


def chain_of(values: dict) -> ChainModel:
    """Return the chain of flat model.* values (a log's parameters, a realized model)."""
    return ChainModel(values['model.masses'], values['model.lengths'],
                      values.get('model.gravity', 9.81),
                      **{key: (values.get(f'model.{key}') or None)
                         for key in ('com_along', 'com_across', 'inertia')})


def nominal_model(log: ExcitationLog) -> ChainModel:
    """Return the model the log's run used (its model.* parameters): the nominal one."""
    try:
        return chain_of(log.parameters)
    except (KeyError, ModelError) as exc:
        raise IdentificationError(f'{log.path}: its model parameters do not describe a '
                                  f'chain ({exc})') from None


def check_logs(logs: List[ExcitationLog], n: int, settings: Settings) -> None:
    """Refuse logs that are another robot's, have no torques, saturate or lack excitation."""
    expected = ifc.joint_names(n)
    for log in logs:
        if log.names != expected:
            raise IdentificationError(f'{log.path}: joints {log.names}, the robot has {expected}'
                                      f' (a log of another robot?)')
        if not np.all(np.isfinite(log.q)) or not np.all(np.isfinite(log.effort)):
            raise IdentificationError(f'{log.path}: angles or torques that are not finite')
        if not np.any(log.effort[:, 1:]):
            raise IdentificationError(f'{log.path}: every applied torque is zero (no torques '
                                      f'recorded, or none applied): nothing to identify from')
        limits = np.asarray(log.parameters.get('limits.torque') or [], dtype=float)
        if limits.size == n - 1:
            at_limit = np.abs(log.effort[:, 1:]) >= 0.999 * limits
            share = at_limit.mean(axis=0)
            worst = int(np.argmax(share))
            if share[worst] > settings.max_saturated:
                raise IdentificationError(
                    f'{log.path}: saturated torques: {ifc.actuated_joint_names(n)[worst]} sits '
                    f'at its limit ±{limits[worst]:g} N·m in {100 * share[worst]:.1f} % of the '
                    f'samples (at most {100 * settings.max_saturated:g} %): lower the '
                    f'excitation')
        if not log.parameters.get('controller.knee_dither_torque'):
            raise IdentificationError(
                f'{log.path}: not exciting enough: the knee torque has no excitation of its '
                f'own (controller.knee_dither_torque is 0), it is all feedback of the state, '
                f'which biases the fit (base parameters up to 6 % off against 0.5 %); '
                f'record config/excitation.yaml')


def parameter_names(n: int, clearance: bool = False) -> list:
    """
    Name every unknown: the base parameters, then b2..bn, c2..cn, g3..gn (and k3).

    k3, where the hip has a clearance: the gain of the torque the clearance's model says
    never reached the link (`clearance_losses`); g3 where the model holds, 0 where there is
    no clearance at all.
    """
    return (base_parameter_names(n) + [f'b{j}' for j in range(2, n + 1)]
            + [f'c{j}' for j in range(2, n + 1)] + [f'g{j}' for j in range(3, n + 1)]
            + (['k3'] if clearance else []))


def parameter_units(name: str) -> str:
    return {'A': 'kg·m²', 'B': 'kg·m²', 's': 'kg·m', 't': 'kg·m', 'b': 'N·m·s/rad',
            'c': 'N·m', 'g': '1', 'k': '1'}[name[0]]


def true_parameters(chain: ChainModel, clearance: bool = False) -> np.ndarray:
    """Return a chain's unknowns in `parameter_names` order, its gains relative to the knee's."""
    gain = chain.torque_gain
    return np.concatenate((chain.base_parameters / gain[0], chain.viscous_friction / gain[0],
                           chain.coulomb_friction / gain[0], gain[1:] / gain[0],
                           gain[1:2] / gain[0] if clearance else []))


def clearance_candidates(logs: List['ExcitationLog'], settings: 'Settings') -> list:
    """
    Return the hip clearances (deg) to try: the one given, or a grid the fit searches.

    The grid steps by what the gear crosses in one sample at the profile's speed
    (`actuators.hip_backlash_speed_dps`): the clearance acts through whole samples of lost
    torque, so a finer step changes nothing. Up to twice the profile's clearance, and 4°.
    """
    if settings.clearance_deg is not None:
        return [float(settings.clearance_deg)]
    log = logs[0]
    speed = float(log.parameters.get('actuators.hip_backlash_speed_dps') or 300.0)
    step = speed * log.period
    stated = float(log.parameters.get('actuators.hip_backlash_deg') or 0.0)
    count = int(math.ceil(max(4.0, 2.0 * stated) / step))
    return [round(k * step, 9) for k in range(count + 1)]


def _zero_phase(signal: np.ndarray, cutoff_hz: float, period: float) -> np.ndarray:
    from scipy.signal import butter, sosfiltfilt
    nyquist = 0.5 / period
    if not 0.0 < cutoff_hz < nyquist:
        raise IdentificationError(f'a filter cutoff of {cutoff_hz} Hz needs 0 < f < '
                                  f'{nyquist:g} Hz (half the sample rate)')
    return sosfiltfilt(butter(4, cutoff_hz, fs=1.0 / period, output='sos'), signal, axis=0)


def _differences(x: np.ndarray, period: float):
    """Return (ẋ, ẍ) by central differences (the end samples, dropped later, are zero)."""
    velocity, acceleration = np.zeros_like(x), np.zeros_like(x)
    velocity[1:-1] = (x[2:] - x[:-2]) / (2.0 * period)
    acceleration[1:-1] = (x[2:] - 2.0 * x[1:-1] + x[:-2]) / period ** 2
    return velocity, acceleration


@dataclass
class Equations:
    """Rows per joint: regressor (rows, unknowns) and right-hand side (rows,)."""

    regressors: list
    targets: list
    losses: dict   # clearance (deg) -> the hip's equation's lost-torque column (rows,)

    @property
    def rows(self) -> int:
        return sum(len(t) for t in self.targets)

    def with_clearance(self, clearance_deg: float) -> list:
        """Return the regressors with the k3 column of this clearance (none for 0)."""
        if not clearance_deg:
            return self.regressors
        return [np.hstack((a, (self.losses[clearance_deg] if j == 2
                               else np.zeros(len(a)))[:, None]))
                for j, a in enumerate(self.regressors)]


def clearance_losses(log: ExcitationLog, effort: np.ndarray,
                     clearance_deg: Optional[float] = None) -> np.ndarray:
    """
    Return the torques (N·m, rows × n) the hip's clearance keeps from the link, by its model.

    The log's profile says the clearance (`actuators.hip_backlash_deg`) and the speed the
    gear crosses it at; the robot reports the torques it set, before the clearance, and
    the simulator's own actuator model (sim/actuators.py) says which of them never
    reached the link. Zero where the log has no clearance.
    """
    from ..sim.actuators import ActuatorModel
    p = log.parameters
    lost = np.zeros_like(effort)
    clearance = math.radians(float(p.get('actuators.hip_backlash_deg') or 0.0)
                             if clearance_deg is None else float(clearance_deg))
    if not clearance or effort.shape[1] < 3:
        return lost
    speed = math.radians(float(p.get('actuators.hip_backlash_speed_dps') or 300.0))
    actuators = ActuatorModel(np.full(effort.shape[1] - 1, np.inf), log.period, 0, 0.0,
                              clearance, speed)
    for k in range(1, len(effort)):   # effort[k]: the period that ends at sample k
        acting = actuators.apply(k, effort[k:k + 1, 1:])
        lost[k, 1:] = effort[k, 1:] - acting[0]
    return lost


def equations(model: ChainModel, logs: List[ExcitationLog], settings: Settings,
              clearances=(0.0,)) -> Equations:
    """
    Return the filtered equations of every contiguous stretch of the logs, joint by joint.

    The unknowns of `parameter_names` without k3; the k3 column of each clearance (deg) of
    `clearances` in `Equations.losses`.
    """
    n = model.n
    unknowns = len(parameter_names(n))
    per_joint: list = [[] for _ in range(n)]
    targets: list = [[] for _ in range(n)]
    losses: dict = {c: [] for c in clearances if c}
    for log in logs:
        period = log.period
        edge = int(math.ceil(settings.edge_s / period))
        keep_every = max(1, int(round(0.5 / (settings.cutoff_hz * period))))
        for part in log.stretches():
            q, effort = log.q[part], log.effort[part]
            if len(q) <= 2 * edge + 2:
                continue
            # the torque at t_k: the mean of the periods before and after it
            torque = np.vstack((0.5 * (effort[:-1] + effort[1:]), effort[-1:]))
            angles = _zero_phase(q, settings.differentiation_cutoff_hz, period)
            rates, accelerations = _differences(angles, period)
            sign_rates, _ = _differences(_zero_phase(q, settings.sign_cutoff_hz, period), period)
            base = n * n + 2 * n
            columns = np.zeros((len(q), n, unknowns))
            columns[..., :base] = model.regressor(angles, rates, accelerations)
            for j in range(1, n):
                columns[:, j, base + j - 1] = rates[:, j]
                columns[:, j, base + n - 1 + j - 1] = np.sign(sign_rates[:, j])
                if j >= 2:
                    columns[:, j, base + 2 * (n - 1) + j - 2] = -torque[:, j]
            # F on every column and on the torque: F(Y) θ = F(Y θ) exactly
            columns = _zero_phase(columns, settings.cutoff_hz, period)
            rows = slice(edge, len(q) - edge, keep_every)
            for clearance_deg, parts in losses.items():   # g3 (Γ3 - κ L3), k3 = g3 κ
                lost = clearance_losses(log, effort, clearance_deg)[:, 2]
                lost = np.concatenate((0.5 * (lost[:-1] + lost[1:]), lost[-1:]))
                parts.append(_zero_phase(lost, settings.cutoff_hz, period)[rows])
            torque = _zero_phase(torque, settings.cutoff_hz, period)
            for j in range(n):
                per_joint[j].append(columns[rows, j, :])
                targets[j].append(torque[rows, j] if j == 1 else np.zeros(len(torque[rows])))
    if not per_joint[0]:
        raise IdentificationError('too short: no stretch of contiguous samples longer than '
                                  f'{2 * settings.edge_s:g} s')
    return Equations([np.vstack(r) for r in per_joint], [np.concatenate(t) for t in targets],
                     {c: np.concatenate(parts) for c, parts in losses.items()})


@dataclass
class Identification:
    """The estimate, its standard errors, the fit's quality and where it came from."""

    names: list
    estimate: np.ndarray
    std_error: np.ndarray
    condition: float
    residual_std: np.ndarray      # per joint's equation (N·m)
    rows: int
    duration_s: float
    logs: list                    # (path, sha256) of the fitted logs
    clearance_deg: float = 0.0    # the hip's clearance (deg) the fit found; k3 if > 0
    clearance_grid: tuple = ()    # ((clearance, the hip equation's residual std), ...)

    @property
    def clearance(self) -> bool:
        return self.clearance_deg > 0.0

    def value(self, name: str) -> float:
        return float(self.estimate[self.names.index(name)])

    def parts(self, n: int):
        """Return (base parameters, viscous, Coulomb, gains g2..gn with g2 = 1)."""
        base = n * n + 2 * n
        e = self.estimate
        return (e[:base], e[base:base + n - 1], e[base + n - 1:base + 2 * (n - 1)],
                np.concatenate(([1.0], e[base + 2 * (n - 1):base + 3 * n - 4])))


def fit(model: ChainModel, logs: List[ExcitationLog],
        settings: Optional[Settings] = None) -> Identification:
    """Identify the unknowns of `parameter_names` from logs of one robot (the module's method)."""
    settings = settings or Settings()
    n = model.n
    check_logs(logs, n, settings)
    duration = sum(max(0.0, (s.stop - s.start) * log.period - 2 * settings.edge_s)
                   for log in logs for s in log.stretches())
    if duration < settings.min_duration_s:
        raise IdentificationError(f'too short: {duration:.1f} s of usable samples, the fit '
                                  f'needs {settings.min_duration_s:g} s or more')
    candidates = clearance_candidates(logs, settings)
    eq = equations(model, logs, settings, candidates)
    grid: list = []
    best = None
    refused: Optional[IdentificationError] = None
    for clearance_deg in candidates:   # the clearance whose hip equation fits best
        try:
            solved = _weighted_fit(eq.with_clearance(clearance_deg), eq.targets,
                                   parameter_names(n, clearance_deg > 0), settings)
        except IdentificationError as exc:
            refused = refused or exc
            continue
        grid.append((clearance_deg, float(solved[3][2])))
        # a clearance must explain 1 % of the hip's residual to be taken for one
        if best is None or solved[3][2] < (0.99 if best[0] == 0.0 else 1.0) * best[1][3][2]:
            best = (clearance_deg, solved)
    if best is None:
        raise refused or IdentificationError('no clearance of the grid gave a fit')
    clearance_deg, (estimate, std_error, condition, residual_std) = best
    return Identification(parameter_names(n, clearance_deg > 0), estimate, std_error,
                          condition, residual_std, eq.rows, duration,
                          [(str(log.path), log.sha256) for log in logs], clearance_deg,
                          tuple(grid))


def _weighted_fit(regressors: list, targets: list, names: list, settings: Settings):
    """Return (estimate, standard errors, condition number, residual std per joint)."""
    weights = np.ones(len(regressors))
    for _ in range(settings.max_passes):
        stacked = np.vstack([w * a for w, a in zip(weights, regressors)])
        rhs = np.concatenate([w * b for w, b in zip(weights, targets)])
        scale = np.linalg.norm(stacked, axis=0)
        if np.any(scale == 0.0):
            dead = [names[i] for i in np.flatnonzero(scale == 0.0)]
            raise IdentificationError(f'not exciting enough: {", ".join(dead)} never enter '
                                      f'the equations of these logs')
        solution, _, rank, singular = np.linalg.lstsq(stacked / scale, rhs, rcond=None)
        estimate = solution / scale
        residual_std = np.array([np.std(a @ estimate - b) for a, b in zip(regressors, targets)])
        if np.any(residual_std == 0.0):
            break
        weights = 1.0 / residual_std
    condition = float(singular[0] / singular[-1]) if singular[-1] > 0 else math.inf
    if rank < len(names) or condition > settings.max_condition:
        _, _, vt = np.linalg.svd(stacked / scale, full_matrices=False)
        weakest = [names[i] for i in np.argsort(-np.abs(vt[-1]))[:3]]
        raise IdentificationError(
            f'not exciting enough: the regressor\'s condition number is {condition:.3g} '
            f'(at most {settings.max_condition:g}); the least determined combination is '
            f'mostly {", ".join(weakest)}')
    dof = max(1, len(rhs) - len(names))
    sigma2 = float(np.sum((stacked @ estimate - rhs) ** 2)) / dof
    unit = stacked / scale
    covariance = sigma2 * np.linalg.inv(unit.T @ unit) / np.outer(scale, scale)
    return estimate, np.sqrt(np.diag(covariance)), condition, residual_std


def predicted_torques(identification: Optional[Identification], model: ChainModel,
                      logs: List[ExcitationLog], settings: Optional[Settings] = None):
    """
    Return (measured, predicted) filtered torques Γ2..Γn (rows, n-1) on the logs' samples.

    The prediction solves each actuated joint's equation for Γ_j with the identified
    parameters (or, identification None, the nominal model: no friction, gains 1).
    """
    settings = settings or Settings()
    n = model.n
    # the nominal model: no friction, gains 1, the clearance as the profile says
    clearance_deg = (identification.clearance_deg if identification is not None
                     else float(logs[0].parameters.get('actuators.hip_backlash_deg') or 0.0))
    eq = equations(model, logs, settings, (clearance_deg,))
    estimate = (identification.estimate if identification is not None
                else np.concatenate((model.base_parameters, np.zeros(2 * (n - 1)),
                                     np.ones(n - 2 + int(clearance_deg > 0)))))
    base = n * n + 2 * n
    gains = np.concatenate(([1.0], estimate[base + 2 * (n - 1):base + 3 * n - 4]))
    measured, predicted = [], []
    for j in range(1, n):
        a = eq.with_clearance(clearance_deg)[j]
        without_torque = a.copy()
        if j >= 2:
            without_torque[:, base + 2 * (n - 1) + j - 2] = 0.0
            torque = -a[:, base + 2 * (n - 1) + j - 2]
        else:
            torque = eq.targets[j]
        measured.append(torque)
        predicted.append(without_torque @ estimate / gains[j - 1])
    return np.column_stack(measured), np.column_stack(predicted)


def prediction_error(identification: Optional[Identification], model: ChainModel,
                     logs: List[ExcitationLog], settings: Optional[Settings] = None):
    """Return per actuated joint (RMS error (N·m), RMS error / RMS torque) of the prediction."""
    measured, predicted = predicted_torques(identification, model, logs, settings)
    error = np.sqrt(np.mean((predicted - measured) ** 2, axis=0))
    return error, error / np.sqrt(np.mean(measured ** 2, axis=0))


def realize(identification: Identification, nominal: ChainModel) -> dict:
    """
    Return model.* of a rigid chain with these dynamics, plant.*, the clearance, controller.fl_*.

    Lengths l_1..l_{n-1} from A_jk = l_j s_k and B_jk = l_j t_k (least squares over k > j);
    l_n does not enter the dynamics (the nominal one is kept). The masses one by one are not
    identifiable: the nominal ones are kept unless a link's inertia would come out negative,
    where the mass that makes it a point mass is taken. The chain then has exactly the
    identified A_kk, s_k and t_k; `rigid_mismatch` says how far the identified A_jk, B_jk
    (j < k) are from the chain's.
    """
    n = nominal.n
    base, viscous, coulomb, gains = identification.parts(n)
    count_upper = n * (n + 1) // 2
    upper, strict = np.triu_indices(n), np.triu_indices(n, 1)
    a = np.zeros((n, n))
    a[upper] = base[:count_upper]
    b = np.zeros((n, n))
    b[strict] = base[count_upper:count_upper + len(strict[0])]
    s = base[count_upper + len(strict[0]):count_upper + len(strict[0]) + n]
    t = base[count_upper + len(strict[0]) + n:]
    lengths = np.array(nominal.lengths, dtype=float).reshape(-1, n)[0].copy()
    for j in range(n - 1):
        out = slice(j + 1, n)
        lengths[j] = (float(a[j, out] @ s[out] + b[j, out] @ t[out])
                      / float(s[out] @ s[out] + t[out] @ t[out]))
    masses = np.array(nominal.masses, dtype=float).reshape(-1, n)[0].copy()
    along, across, inertia = np.zeros(n), np.zeros(n), np.zeros(n)
    beyond = 0.0
    for k in range(n - 1, -1, -1):
        moment = s[k] - lengths[k] * beyond            # m_k a_k
        room = a[k, k] - lengths[k] ** 2 * beyond      # I_k + m_k (a_k² + b_k²)
        if room <= 0.0 or not np.all(np.isfinite((moment, room))):
            raise IdentificationError(
                f'the identified parameters are no rigid chain: link {k + 1} would need a '
                f'negative inertia (A{k + 1}{k + 1} = {a[k, k]:.4g} kg·m²); the fit is not '
                f'to be trusted')
        masses[k] = max(masses[k], (moment ** 2 + t[k] ** 2) / room)
        along[k], across[k] = moment / masses[k], t[k] / masses[k]
        inertia[k] = max(0.0, room - (moment ** 2 + t[k] ** 2) / masses[k])
        beyond += masses[k]
    if np.any(gains <= 0.0):
        raise IdentificationError(f'the identified torque gains {gains.tolist()} are not all '
                                  f'> 0: the fit is not to be trusted')
    # a friction estimated below zero is noise about a friction too small to see: the plant
    # cannot have it, and the file says 0 (the command prints the estimate and its error)
    return {'model.masses': masses.tolist(), 'model.lengths': lengths.tolist(),
            'model.gravity': float(nominal.gravity), 'model.com_along': along.tolist(),
            'model.com_across': across.tolist(), 'model.inertia': inertia.tolist(),
            'plant.torque_gain': gains.tolist(),
            'plant.viscous_friction': np.maximum(viscous, 0.0).tolist(),
            'plant.coulomb_friction': np.maximum(coulomb, 0.0).tolist(),
            'actuators.hip_backlash_deg': float(identification.clearance_deg),
            # what the feedback linearization of links 3..n compensates (the knee's friction
            # is the balancer's disturbance: the ADRC's observer estimates it)
            'controller.fl_torque_gain': gains[1:].tolist(),
            'controller.fl_viscous_friction': np.maximum(viscous[1:], 0.0).tolist(),
            'controller.fl_coulomb_friction': np.maximum(coulomb[1:], 0.0).tolist()}


def model_file_text(values: dict, comments: List[str]) -> str:
    """Return a ROS 2 parameter file ("/**: ros__parameters:") of flat values, comments first."""
    import yaml
    nested: dict = {}
    for key, value in values.items():
        group, name = key.split('.', 1)
        nested.setdefault(group, {})[name] = value
    body = yaml.safe_dump({'/**': {'ros__parameters': nested}}, default_flow_style=None,
                          sort_keys=False, allow_unicode=True, width=99)
    return ''.join(f'# {line}'.rstrip() + '\n' for line in comments) + body


def rigid_mismatch(identification: Identification, realized: ChainModel) -> float:
    """Return max |θ_chain - θ_identified| / max |θ_identified| over the base parameters."""
    n = realized.n
    base = identification.parts(n)[0]
    return float(np.max(np.abs(realized.base_parameters - base)) / np.max(np.abs(base)))
