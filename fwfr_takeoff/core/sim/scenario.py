"""
A scenario: model, operating point, trajectory, timing, gains: everything a run needs.

`load_scenario(name)` finds `config/<name>.yaml` (installed share/ folder, or the source
tree), resolves and checks every parameter, solves the equilibrium and builds the objects.
The same `Scenario` feeds the offline simulator and every node, so both compute alike.
"""
from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import parameters as P
from ..control.bezier import PiecewiseBezier, TrajectoryError, sinusoid, waypoint_moves
from ..control.controllers import CascadeController, PartialFeedbackLinearization, make_balancer
from ..dynamics.linearization import (EquilibriumError, LegLinearization, linearize_leg,
                                      passive_joint_residual, solve_knee_equilibrium)
from ..dynamics.model import ChainModel, ModelError
from ..control.observer import GainError, GpiObserver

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


def available_scenarios() -> list:
    names = set()
    for folder in config_dirs():
        names.update(p.stem for p in folder.glob('*.yaml'))
    return sorted(names)


def scenario_path(name_or_path: str) -> Path:
    candidate = Path(name_or_path)
    if candidate.suffix in ('.yaml', '.yml'):
        if not candidate.is_file():
            raise ScenarioError(f'scenario file {candidate} does not exist')
        return candidate
    for folder in config_dirs():
        path = folder / f'{name_or_path}.yaml'
        if path.is_file():
            return path
    known = ', '.join(available_scenarios()) or 'none found'
    raise ScenarioError(f"unknown scenario '{name_or_path}' (available: {known})")


@dataclass
class Scenario:
    """A resolved scenario. Angles in rad, times in s, torques in N·m."""

    params: dict
    model: ChainModel
    q0: np.ndarray
    linearization: LegLinearization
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

    @property
    def observer_params(self):
        p = self.params
        return p['observer.zeta'], p['observer.omega'], p['observer.t_pole']

    def make_observer(self) -> GpiObserver:
        return GpiObserver(self.sample_period, 1.0 / self.linearization.k0, *self.observer_params)

    def make_controller(self, mode: str = None) -> CascadeController:
        p = self.params
        balancer = make_balancer(mode or p['controller.mode'], self.linearization,
                                 zeta=p['controller.zeta'], omega=p['controller.omega'],
                                 lqr_q=p['controller.lqr_q'], lqr_r=p['controller.lqr_r'],
                                 sample_period=self.sample_period)
        pfl = PartialFeedbackLinearization(self.model, p['controller.fl_pole'])
        return CascadeController(self.model, self.linearization, balancer, pfl,
                                 self.torque_limits)

    def with_overrides(self, overrides: dict) -> 'Scenario':
        return build_scenario({**self.params, **overrides})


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
    return sinusoid(start, amplitude, p['trajectory.frequency'], p['trajectory.sine_duration'])


def build_scenario(values: dict, overrides: dict = None) -> Scenario:
    """Resolve parameters and build the scenario; every user mistake raises ScenarioError."""
    p = P.resolve(values, overrides)
    try:
        model = ChainModel(p['model.masses'], p['model.lengths'], p['model.gravity'])
        n = model.n
        if len(p['limits.torque']) != n - 1:
            raise ScenarioError(f'limits.torque needs {n - 1} values (Γ2..Γ{n}), '
                                f'got {len(p["limits.torque"])}')
        q0 = solve_knee_equilibrium(model, math.radians(p['operating_point.theta1_deg']),
                                    np.radians(p['operating_point.actuated_deg']),
                                    math.radians(p['operating_point.theta2_guess_deg']),
                                    math.radians(p['operating_point.search_range_deg']))
        linearization = linearize_leg(model, q0)
        offset = np.radians(p['initial.offset_deg']) if p['initial.offset_deg'] else np.zeros(n)
        if offset.size != n:
            raise ScenarioError(
                f'initial.offset_deg needs {n} values (θ1..θ{n}), got {offset.size}')
        trajectory = _trajectory(p, n - 2, q0[2:])
        scenario = Scenario(p, model, q0, linearization, trajectory, q0 + offset)
        scenario.make_observer()
        scenario.make_controller()
    except (ModelError, EquilibriumError, GainError, TrajectoryError) as exc:
        raise ScenarioError(str(exc)) from None
    return scenario


def load_scenario(name_or_path: str, overrides: dict = None) -> Scenario:
    return build_scenario(P.read_parameter_file(scenario_path(name_or_path)), overrides)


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
