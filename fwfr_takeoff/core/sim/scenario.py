"""
A scenario: everything a run needs.

Model, true plant, operating point, trajectory, timing, sensing, actuation and gains.

`load_scenario(name, overrides, profile)` finds `config/<name>.yaml` (installed share/
folder, or the source tree), lays the profile `config/profiles/<profile>.yaml` over it (the
conditions of a robot: its sensors, delays, actuators and the controller that suits them),
then the overrides, resolves and checks every parameter, solves the equilibrium and builds
the objects. The same `Scenario` feeds the offline simulator and every node, so both
compute alike. The controller's model (`model.*`) and the true plant (`plant.*`, default
the model) are kept apart: only the plant's stages see the plant.
"""
from __future__ import annotations

from typing import Optional

import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import parameters as P
from ..control.balancers import make_balancer
from ..control.bezier import (PiecewiseBezier, TrajectoryError, lowest_peak_phases,
                              sine_sum, sinusoid, waypoint_moves, windowed_sine_sum)
from ..control.cascade import CascadeController
from ..control.leg_reference import LegReference
from ..control.momentum import MomentumFlatOutput, MomentumObserver
from ..control.observer import GainError, GpiObserver
from ..control.pfl import PartialFeedbackLinearization
from ..dynamics.linearization import (EquilibriumError, LegLinearization, linearize_leg,
                                      passive_joint_residual, solve_knee_equilibrium)
from ..dynamics.model import ChainModel, ModelError
from .actuators import ActuatorModel
from .sensors import SensorModel

PACKAGE = 'fwfr_takeoff'
ScenarioError = P.ConfigError


def config_dirs() -> list:
    """Where scenario files are looked up, in order."""
    dirs = []
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / 'share' / PACKAGE / 'config')
    dirs.append(Path(sys.prefix) / 'share' / PACKAGE / 'config')
    dirs.append(Path(__file__).resolve().parents[3] / 'config')
    return [d for d in dirs if d.is_dir()]


def _available(subfolder: str) -> list:
    """Return the names of the YAML files in <config>/<subfolder> of every config folder."""
    names: set = set()
    for folder in config_dirs():
        names.update(p.stem for p in (folder / subfolder).glob('*.yaml'))
    return sorted(names)


def _config_file(kind: str, subfolder: str, name_or_path: str) -> Path:
    """Return a YAML path as given, or the file `name` of `kind` in the config folders."""
    candidate = Path(name_or_path)
    if candidate.suffix in ('.yaml', '.yml'):
        if not candidate.is_file():
            raise ScenarioError(f'{kind} file {candidate} does not exist')
        return candidate
    for folder in config_dirs():
        path = folder / subfolder / f'{name_or_path}.yaml'
        if path.is_file():
            return path
    known = ', '.join(_available(subfolder)) or 'none found'
    raise ScenarioError(f"unknown {kind} '{name_or_path}' (available: {known})")


def available_profiles() -> list:
    return _available('profiles')


def profile_path(name_or_path: str) -> Path:
    return _config_file('profile', 'profiles', name_or_path)


def available_scenarios() -> list:
    return _available('.')


def scenario_path(name_or_path: str) -> Path:
    return _config_file('scenario', '.', name_or_path)


def hardware_config_path(name_or_path: str) -> Path:
    """Return a serial bridge's configuration file: config/hardware/<name>.yaml or a path."""
    return _config_file('hardware configuration', 'hardware', name_or_path)


@dataclass
class Scenario:
    """A resolved scenario. Angles in rad, times in s, torques in N·m."""

    params: dict
    model: ChainModel
    plant_model: ChainModel
    q0: np.ndarray
    linearization: LegLinearization
    leg_reference: LegReference
    trajectory: PiecewiseBezier
    initial_q: np.ndarray

    @property
    def name(self) -> str:
        return self.params['scenario.name']

    @property
    def sample_period(self) -> float:
        return self.params['timing.sample_period']

    @property
    def sample_period_ns(self) -> int:
        return int(round(self.sample_period * 1e9))

    @property
    def steps(self) -> int:
        return int(round(self.params['timing.duration'] / self.sample_period))

    @property
    def torque_limits(self) -> np.ndarray:
        return np.array(self.params['limits.torque'])

    def urdf(self, plant: bool = False) -> str:
        """Return the URDF of the controllers' model, or of the simulated plant's (plant)."""
        from ..contract import joint_names
        from ..dynamics.urdf import urdf_text
        model = self.plant_model if plant else self.model
        profile = self.params.get('scenario.profile') or ''
        source = (f'scenario {self.name}' + (f', profile {profile}' if profile else '')
                  + (', the simulated plant' if plant else ', the controllers\' model')
                  + (f", model from {self.params['model.source']}"
                     if self.params.get('model.source') else ''))
        return urdf_text(model, f'fwfr_{self.name}', joint_names(model.n),
                         list(self.torque_limits), source)

    @property
    def fall_threshold(self) -> float:
        """|θ1 - θ10| beyond which the robot counts as fallen (rad)."""
        return math.radians(self.params['metrics.fall_threshold_deg'])

    @property
    def observer_params(self):
        p = self.params
        return p['observer.zeta'], p['observer.omega'], p['observer.t_pole']

    def make_observer(self):
        """Build the observer of the flat output `flat_output.kind` (GPI, or momentum)."""
        p = self.params
        if p['flat_output.kind'] == 'momentum':
            return MomentumObserver(MomentumFlatOutput(self.model, self.q0), self.sample_period,
                                    math.radians(p['observer.noise_std_deg']),
                                    p['observer.disturbance_std'], p['observer.bias_std'])
        return GpiObserver(self.sample_period, 1.0 / self.linearization.k0, *self.observer_params)

    def make_controller(self, mode: Optional[str] = None, trajectory=None) -> CascadeController:
        p = self.params
        balancer = make_balancer(mode or p['controller.mode'], self.model, self.linearization,
                                 self.leg_reference, p, self.sample_period)
        pfl = PartialFeedbackLinearization(
            self.model, p['controller.fl_pole'], p['controller.fl_integral'], self.sample_period,
            **{key: _per_joint(p, f'controller.fl_{key}', self.model.n - 2, 3)
               for key in ('torque_gain', 'viscous_friction', 'coulomb_friction')})
        return CascadeController(self.linearization, self.leg_reference, balancer, pfl,
                                 self.torque_limits,
                                 self.trajectory if trajectory is None else trajectory,
                                 _knee_dither(p))

    def make_sensors(self, seeds=None) -> SensorModel:
        """Build the sensors of the plant; seeds: one per run (default: sensors.seed)."""
        p = self.params
        return SensorModel(self.model.n, self.sample_period, p['sensors.encoder_bits'],
                           p['sensors.hip_bits'], math.radians(p['sensors.noise_std_deg']),
                           p['sensors.delay_samples'], p['sensors.velocity'],
                           p['sensors.velocity_cutoff_hz'],
                           [p['sensors.seed']] if seeds is None else seeds)

    def make_actuators(self, seeds=None) -> ActuatorModel:
        """Build the actuators; seeds: one per run for their late answers (sensors.seed)."""
        p = self.params
        return ActuatorModel(self.torque_limits, self.sample_period,
                             p['actuators.delay_samples'], p['actuators.knee_rate'],
                             math.radians(p['actuators.hip_backlash_deg']),
                             math.radians(p['actuators.hip_backlash_speed_dps']),
                             p['actuators.late_share'], p['actuators.late_cycles'],
                             [p['sensors.seed']] if seeds is None else seeds)

    def with_overrides(self, overrides: dict) -> 'Scenario':
        return build_scenario({**self.params, **overrides})


def _knee_dither(p: dict):
    """Return dither(t) -> knee torque (N·m) of controller.knee_dither_*, or None (off)."""
    amplitude = p['controller.knee_dither_torque']
    frequencies = p['controller.knee_dither_frequencies']
    if not amplitude:
        return None
    duration = p['controller.knee_dither_duration']
    try:
        state = windowed_sine_sum(0.0, np.full((len(frequencies), 1), amplitude), frequencies,
                                  duration, lowest_peak_phases(frequencies, duration))
    except TrajectoryError as exc:
        raise ScenarioError(f'controller.knee_dither_*: {exc}') from None

    def dither(t: float) -> float:
        return float(state(t)[0][0])
    return dither


def _trajectory(p: dict, n_actuated: int, start: np.ndarray) -> PiecewiseBezier:
    if p['trajectory.kind'] == 'moves':
        points = np.radians(p['trajectory.waypoints_deg'])
        if points.size == 0 or points.size % n_actuated:
            raise ScenarioError(
                f'trajectory.waypoints_deg needs rows of {n_actuated} angles (θ3..θn), '
                f'got {points.size} values')
        return waypoint_moves(p['trajectory.times'], points.reshape(-1, n_actuated),
                              p['trajectory.degree'])
    amplitude = np.radians(p['trajectory.amplitude_deg'])
    if amplitude.size != n_actuated:
        raise ScenarioError(f'trajectory.amplitude_deg needs {n_actuated} values (θ3..θn), '
                            f'got {amplitude.size}')
    if p['trajectory.kind'] == 'multisine':
        frequencies = p['trajectory.frequencies']
        if not frequencies:
            raise ScenarioError('trajectory.frequencies: a multisine needs at least one')
        duration = p['trajectory.sine_duration']
        return sine_sum(start, np.tile(amplitude, (len(frequencies), 1)), frequencies, duration,
                        lowest_peak_phases(frequencies, duration))
    return sinusoid(start, amplitude, p['trajectory.frequency'], p['trajectory.sine_duration'])


def _per_link(p: dict, key: str, n: int, fallback):
    """Return the list p[key] (n values), or fallback when empty; a wrong length is an error."""
    values = p[key]
    if not values:
        return fallback
    if len(values) != n:
        raise ScenarioError(f'{key} needs {n} values (one per link), got {len(values)}')
    return np.array(values)


def _per_joint(p: dict, key: str, count: int, first: int = 2):
    """Return the list p[key] for joints first..first+count-1, or None when empty."""
    values = p[key]
    if values and len(values) != count:
        raise ScenarioError(f'{key} needs {count} values (joints {first}..'
                            f'{first + count - 1}), got {len(values)}')
    return np.array(values) if values else None


def chain_models(p: dict):
    """(model, plant): the controller's chain (model.*) and the true plant's (plant.*)."""
    masses, lengths = np.array(p['model.masses']), np.array(p['model.lengths'])
    n = masses.size
    if lengths.size != n:
        raise ScenarioError(f'model.masses has {n} entries but model.lengths has {lengths.size}')
    rigid = {key: _per_link(p, f'model.{key}', n, None)
             for key in ('com_along', 'com_across', 'inertia')}
    model = ChainModel(masses, lengths, p['model.gravity'], **rigid)
    try:
        lengths = _per_link(p, 'plant.lengths', n, model.lengths)
        # unless given, a plant's centres of mass sit where the model's do relative to the link
        defaults = {'com_along': model.com_along / model.lengths * lengths,
                    'com_across': model.com_across, 'inertia': model.inertia}
        actuation = {key: _per_joint(p, f'plant.{key}', n - 1)
                     for key in ('torque_gain', 'viscous_friction', 'coulomb_friction')}
        plant = ChainModel(_per_link(p, 'plant.masses', n, model.masses), lengths,
                           p['model.gravity'],
                           **{key: _per_link(p, f'plant.{key}', n, defaults[key])
                              for key in rigid}, **actuation)
    except ModelError as exc:   # the chain's checks name model.*; these values are plant.*
        raise ScenarioError(str(exc).replace('model.', 'plant.')) from None
    return model, plant


def build_scenario(values: dict, overrides: Optional[dict] = None,
                   check_controller: bool = True) -> Scenario:
    """
    Resolve parameters and build the scenario; every user mistake raises ScenarioError.

    check_controller=False skips building the controller (its design: scipy's Riccati
    solvers, 0.15 s to import): for the nodes that never run it, whose start-up it would
    lengthen; the command line and the controller node check it.
    """
    p = P.resolve(values, overrides)
    try:
        model, plant = chain_models(p)
        n = model.n
        if len(p['limits.torque']) != n - 1:
            raise ScenarioError(f'limits.torque needs {n - 1} values (Γ2..Γ{n}), '
                                f'got {len(p["limits.torque"])}')
        q0 = solve_knee_equilibrium(model, math.radians(p['operating_point.theta1_deg']),
                                    np.radians(p['operating_point.actuated_deg']),
                                    math.radians(p['operating_point.theta2_guess_deg']),
                                    math.radians(p['operating_point.search_range_deg']))
        linearization = linearize_leg(model, q0)
        offset = np.zeros(n)
        given = np.radians(p['initial.offset_deg'])
        if given.size > n:
            raise ScenarioError(
                f'initial.offset_deg takes at most {n} values (θ1..θ{n}), got {given.size}')
        offset[:given.size] = given
        trajectory = _trajectory(p, n - 2, q0[2:])
        scenario = Scenario(p, model, plant, q0, linearization, LegReference(model, q0),
                            trajectory, q0 + offset)
        scenario.make_observer()
        if check_controller:
            scenario.make_controller()
    except (ModelError, EquilibriumError, GainError, TrajectoryError) as exc:
        raise ScenarioError(str(exc)) from None
    return scenario


def profile_values(profile: str) -> dict:
    """
    Flat parameter values of a profile: names or YAML files, comma-separated, laid in order.

    `prototype,knee200` is the prototype with the knee's torque reference refreshed at
    200 Hz: an overlay file says only what differs from the profile before it.
    """
    values: dict = {}
    for name in profile.split(','):
        if not name.strip():
            raise ScenarioError(f"profile '{profile}': an empty name between commas")
        values.update(P.read_parameter_file(profile_path(name.strip())))
    return values


def profile_label(profile: str) -> str:
    """
    Return the profile as a log records it and the nodes find it again.

    An installed profile by its name, a file (an identified model, say) by its absolute
    path: a node started from another folder reads the same file.
    """
    parts = []
    for name in profile.split(','):
        name = name.strip()
        path = Path(name)
        parts.append(str(path.resolve()) if path.suffix in ('.yaml', '.yml') else name)
    return ','.join(parts)


def scenario_values(name_or_path: str, profile: Optional[str] = None) -> dict:
    """Flat parameter values of a scenario file with a profile laid over it."""
    values = P.read_parameter_file(scenario_path(name_or_path))
    if profile:
        values.update(profile_values(profile))
        values['scenario.profile'] = profile_label(profile)
    return values


def load_scenario(name_or_path: str, overrides: Optional[dict] = None,
                  profile: Optional[str] = None) -> Scenario:
    return build_scenario(scenario_values(name_or_path, profile), overrides)


def operating_point_report(scenario: Scenario) -> dict:
    """Report the equilibrium used and the residual of the point the user wrote down."""
    p = scenario.params
    given = np.radians([p['operating_point.theta1_deg'], p['operating_point.theta2_guess_deg'],
                        *p['operating_point.actuated_deg']])
    return {'equilibrium_deg': np.degrees(scenario.q0).tolist(),
            'given_deg': np.degrees(given).tolist(),
            'given_residual_Nm': passive_joint_residual(scenario.model, given),
            'equilibrium_residual_Nm': passive_joint_residual(scenario.model, scenario.q0),
            'knee_torque0_Nm': scenario.linearization.knee_torque0,
            'k0': scenario.linearization.k0}
