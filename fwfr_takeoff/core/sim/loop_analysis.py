"""
Linear analysis of the loop that actually runs: the whole chain, every stage, every delay.

The sampled closed loop is linearized by differentiating the very code that runs it:
`ClosedLoop` (true plant of all n links integrated by RK4, the sensors' delay line and
rate filter, the GPI observer, the leg balancer with its estimator and prediction, the
partial feedback linearization of links 3..n, the actuators' delay and the knee's torque
loop) is advanced from its equilibrium with every state perturbed in both directions at
once (one batch run per perturbation), which gives the Jacobian of one period of the
loop by central differences. The knee's torque loop makes the loop periodic with period
P samples (5 at 200 Hz and 500 Hz); the map over P samples (its monodromy matrix) decides
stability, and its eigenvalues z give poles s = ln(z) / (P h).

Not in the linear model, by their nature: quantization and noise (they are not smooth;
the Monte-Carlo study covers them), the hip's clearance (a dead zone: its linearization
at rest is no torque change at all), the joints' Coulomb friction (a sign: at rest, its
derivative is infinite; the viscous friction is kept), saturation
(`LoopPoles.equilibrium_torque` says
whether the equilibrium itself needs more than the limits). The equilibrium is found by Newton's
method on the loop map, so a plant that differs from the controller's model (`mismatch`)
is analysed at its own balance point, with the integrators where they settle.
"""
from __future__ import annotations

from typing import Optional

from dataclasses import dataclass, replace
from fractions import Fraction
from itertools import product

import numpy as np

from ..control.bezier import hold
from ..dynamics.linearization import EquilibriumError, solve_knee_equilibrium
from ..dynamics.model import ChainModel
from .loop import ClosedLoop
from .scenario import Scenario

# Parameters the linear analysis sets: the smooth part of the sensing and the actuation.
NONSMOOTH_OFF = {'sensors.encoder_bits': 0, 'sensors.hip_bits': 0, 'sensors.noise_std_deg': 0.0,
                 'actuators.hip_backlash_deg': 0.0, 'plant.coulomb_friction': [],
                 'actuators.late_share': 0.0}
STEP = 1e-6   # finite-difference step: STEP · max(1, |x|) (rounding and truncation balanced)
WARM_UP = 40         # periods run with the plant held at rest before the state is read


@dataclass(frozen=True)
class LoopPoles:
    """Poles of the sampled closed loop (continuous equivalents s, rad/s)."""

    poles: np.ndarray
    period_samples: int
    sample_period: float
    equilibrium_residual: float

    @property
    def slowest(self) -> complex:
        """Return the pole with the largest real part (it decides stability)."""
        return complex(self.poles[np.argmax(self.poles.real)]) if self.poles.size else 0j

    @property
    def stable(self) -> bool:
        return bool(self.poles.size == 0 or np.all(self.poles.real < -1e-9))


def pattern_period(scenario: Scenario) -> int:
    """Return the samples after which the knee's torque-loop pattern repeats (1: none)."""
    rate = scenario.params['actuators.knee_rate']
    if not rate:
        return 1
    return Fraction(scenario.sample_period * rate).limit_denominator(1000).denominator


def _analysis_scenario(scenario: Scenario, hip=None) -> Scenario:
    # no saturation either: at a first guess far from the equilibrium a saturated torque
    # would hide the direction Newton's method needs (the limits are checked afterwards)
    unlimited = {'limits.torque': [1e6] * len(scenario.params['limits.torque'])}
    smooth = scenario.with_overrides({**NONSMOOTH_OFF, **unlimited})
    smooth.trajectory = hold(scenario.q0[2:] if hip is None else hip)
    return smooth


def _start_states(scenario: Scenario, plants: ChainModel, hip) -> np.ndarray:
    """Return the start angles per plant: its balance point at θ10, the hip held at `hip`."""
    starts = []
    masses = np.atleast_2d(plants.masses)
    for r in range(masses.shape[0]):
        one = ChainModel(np.atleast_2d(plants.masses)[r], np.atleast_2d(plants.lengths)[r],
                         plants.gravity, np.atleast_2d(plants.com_along)[r],
                         np.atleast_2d(plants.com_across)[r], np.atleast_2d(plants.inertia)[r])
        try:
            starts.append(solve_knee_equilibrium(one, scenario.q0[0], hip, scenario.q0[1]))
        except EquilibriumError:
            starts.append(np.concatenate((scenario.q0[:2], hip)))
    return np.array(starts)


def _repeat(model: ChainModel, times: int) -> ChainModel:
    """Return a batched chain with every plant of `model` repeated `times` times in a row."""
    def rep(values):
        return np.repeat(np.atleast_2d(values), times, axis=0)
    return replace(model, **{key: rep(getattr(model, key)) for key in (
        'masses', 'lengths', 'com_along', 'com_across', 'inertia', 'torque_gain',
        'viscous_friction', 'coulomb_friction')})


class _PeriodMap:
    """One period of the loop from given states, for a batch of plants (the map F)."""

    def __init__(self, base: Scenario, mode, plants: ChainModel, k0: int, tick: int,
                 period: int):
        self.base, self.mode, self.plants = base, mode, plants
        self.k0, self.tick, self.period = k0, tick, period
        self.count = np.atleast_2d(plants.masses).shape[0]

    def __call__(self, states: np.ndarray) -> np.ndarray:
        """Map states (count, rows, size) to the states one period later, same shape."""
        count, rows, size = states.shape
        flat = states.reshape(-1, size)
        loop = ClosedLoop(self.base, count * rows, self.mode,
                          plant_model=_repeat(self.plants, rows),
                          initial_q=flat[:, :self.base.model.n], seeds=[0] * (count * rows))
        loop.state = flat
        loop.actuators.last_tick = self.tick
        with np.errstate(all='ignore'):   # a trial point far out may overflow: it is refused
            for k in range(self.k0, self.k0 + self.period):
                loop.advance(k, loop.sample(k).commanded)
        return loop.state.reshape(count, rows, size)


def loop_poles(scenario: Scenario, plants: Optional[ChainModel] = None, mode: Optional[str] = None,
               hip=None, iterations: int = 30) -> list:
    """
    Analyse the whole loop for each plant of `plants` (default: the scenario's plant).

    plants may carry a leading batch axis (one plant per variation); mode overrides the
    balancer; hip: the held reference of links 3..n (default the operating point's).
    """
    hip = scenario.q0[2:] if hip is None else np.asarray(hip, dtype=float)
    base = _analysis_scenario(scenario, hip)
    plants = base.plant_model if plants is None else plants
    count = np.atleast_2d(plants.masses).shape[0]
    period = pattern_period(base)
    starts = _start_states(base, plants, hip)
    # A first guess of the equilibrium: every stage runs while the plant is held at its
    # balance point with the gravity torques acting (filters, observers and delay lines
    # settle on consistent inputs); damped Newton steps on the loop map then find the
    # true fixed point.
    warm = ClosedLoop(base, count, mode, plant_model=plants, initial_q=starts,
                      seeds=[0] * count)
    holding = np.column_stack((np.zeros(count), plants.gravity_vector(starts)[:, 1:]))
    for k in range(WARM_UP * period):
        warm.actuators.apply(k, warm.sample(k).commanded)
        warm.plant.q, warm.plant.dq = starts.copy(), np.zeros_like(starts)
        warm.plant.effort = warm.plant.reported = holding.copy()
    loop_map = _PeriodMap(base, mode, plants, WARM_UP * period, warm.actuators.last_tick,
                          period)
    x = warm.state
    size = x.shape[1]
    eye = np.eye(size)
    scale = np.maximum(np.abs(x), 1.0) * STEP
    residual = loop_map(x[:, None])[:, 0] - x
    for _ in range(iterations):
        batch = np.repeat(x[:, None], 2 * size, axis=1)
        batch[:, :size] += eye * scale[:, None, :]
        batch[:, size:] -= eye * scale[:, None, :]
        after = loop_map(batch)
        jacobians = ((after[:, :size] - after[:, size:])
                     / (2 * scale[:, :, None])).transpose(0, 2, 1)
        if np.max(np.abs(residual)) < 1e-13:
            break
        steps = np.array([np.linalg.lstsq(jacobians[r] - eye, residual[r], rcond=None)[0]
                          for r in range(count)])
        improved = np.zeros(count, dtype=bool)
        for damping in (1.0, 0.5, 0.25, 0.125, 0.0625):   # keep a step only if it helps
            trial = x - damping * steps
            trial_residual = loop_map(trial[:, None])[:, 0] - trial
            better = ~improved & (np.max(np.abs(trial_residual), axis=1)
                                  < np.max(np.abs(residual), axis=1))
            x[better], residual[better] = trial[better], trial_residual[better]
            improved |= better
            if np.all(improved):
                break
        if not np.any(improved):
            break
    results = []
    for r in range(count):
        jac = jacobians[r]
        inert = [i for i in range(size)
                 if abs(jac[i, i] - 1.0) < 1e-9 and np.all(np.abs(np.delete(jac[i], i)) < 1e-12)
                 and np.all(np.abs(np.delete(jac[:, i], i)) < 1e-12)]
        keep = [i for i in range(size) if i not in inert]
        z = np.linalg.eigvals(jac[np.ix_(keep, keep)])
        z = z[np.abs(z) > 1e-12]   # states that are overwritten each sample: no dynamics
        poles = np.log(z.astype(complex)) / (period * base.sample_period)
        results.append(LoopPoles(np.sort_complex(poles), period, base.sample_period,
                                 float(np.max(np.abs(residual[r])))))
    return results


def path_postures(scenario: Scenario, samples: int = 9) -> np.ndarray:
    """Return postures of links 3..n along the reference: `samples` instants over the run."""
    times = np.linspace(0.0, scenario.params['timing.duration'], samples)
    return np.array([scenario.trajectory.derivatives(t)[0] for t in times])


def along_path(scenario: Scenario, mode: Optional[str] = None, samples: int = 9) -> list:
    """
    Return (posture, LoopPoles) with the actuated links held at postures along the reference.

    A moving hip moves the balance point away from the one the controller was designed at;
    the loop must stay stable at every posture it passes through.
    """
    return [(posture, loop_poles(scenario, mode=mode, hip=posture)[0])
            for posture in path_postures(scenario, samples)]


def mismatch_plants(scenario: Scenario, fraction: float, draws: int = 50,
                    seed: int = 0) -> ChainModel:
    """
    Return plant variations within ±fraction of every mass and length of the model.

    All corners (for n ≤ 4; for larger n the one-at-a-time extremes and 64 random corners)
    and `draws` uniform random draws, reproducible from `seed`, as one batched ChainModel.
    """
    model = scenario.model
    n = model.n
    rng = np.random.default_rng(seed)
    if 2 * n <= 8:
        corners = np.array(list(product((-1.0, 1.0), repeat=2 * n)))
    else:
        single = np.vstack((np.eye(2 * n), -np.eye(2 * n)))
        corners = np.vstack((single, rng.choice((-1.0, 1.0), size=(64, 2 * n))))
    factors = np.vstack((corners, rng.uniform(-1.0, 1.0, size=(draws, 2 * n)))) * fraction
    masses = model.masses * (1.0 + factors[:, :n])
    lengths = model.lengths * (1.0 + factors[:, n:])
    along = model.com_along / model.lengths * lengths   # same relative centre of mass
    return ChainModel(masses, lengths, model.gravity, along,
                      np.tile(model.com_across, (len(factors), 1)),
                      np.tile(model.inertia, (len(factors), 1)))


def summary(poles: LoopPoles) -> dict:
    slowest = poles.slowest
    return {'slowest_pole_real': slowest.real, 'slowest_pole_imag': abs(slowest.imag),
            'stable': poles.stable, 'period_samples': poles.period_samples,
            'equilibrium_residual': poles.equilibrium_residual,
            'damping': (-slowest.real / abs(slowest)) if abs(slowest) > 0 else 1.0,
            'poles': [[p.real, p.imag] for p in poles.poles]}


def worst(results: list) -> int:
    """Index of the least stable result (largest slowest real part)."""
    return int(np.argmax([r.slowest.real for r in results]))
