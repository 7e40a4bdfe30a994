"""
The parameter registry: every scenario / node parameter with type, default, unit and check.

Scenario files are ROS 2 parameter YAML (`/**: {ros__parameters: {...}}`, nested keys
flattened with dots). The same registry declares the nodes' parameters (with these
descriptions), validates `--set key=value` overrides, and is what the README documents.
"""
from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
from typing import Any, Callable, Optional

import yaml


class ConfigError(ValueError):
    """A user mistake in a configuration file or override (message names the key)."""


@dataclass(frozen=True)
class ParameterSpec:
    name: str
    kind: type            # float, int, str, bool, or list (of float)
    default: Any
    description: str
    check: Optional[Callable[[Any], Optional[str]]] = None


def _positive(value):
    return None if value > 0 else 'must be > 0'


def _non_negative(value):
    return None if value >= 0 else 'must be >= 0'


def _positive_list(value):
    if value and all(v > 0 for v in value):
        return None
    return 'must be a non-empty list of values > 0'


def _one_of(*choices):
    def check(value):
        return None if value in choices else f"must be one of {', '.join(choices)}"
    return check


def _int_range(low, high):
    def check(value):
        return None if low <= value <= high else f'must be in [{low}, {high}]'
    return check


REQUIRED = object()

SPECS = [
    ParameterSpec('scenario.name', str, REQUIRED, 'scenario name (written into every log)'),
    ParameterSpec('scenario.description', str, '', 'one line saying what the scenario shows'),
    ParameterSpec('model.masses', list, REQUIRED, 'point masses m1..mn at the link tips (kg)',
                  _positive_list),
    ParameterSpec('model.lengths', list, REQUIRED, 'link lengths l1..ln (m)', _positive_list),
    ParameterSpec('model.gravity', float, 9.81, 'gravity acceleration along -y (m/s²)', _positive),
    ParameterSpec('operating_point.theta1_deg', float, REQUIRED,
                  'passive joint angle θ1 of the equilibrium, from +x (deg)'),
    ParameterSpec('operating_point.actuated_deg', list, REQUIRED,
                  'θ3..θn of the equilibrium, relative angles (deg)'),
    ParameterSpec('operating_point.theta2_guess_deg', float, REQUIRED,
                  'start value for solving the knee angle θ2 of the equilibrium (deg)'),
    ParameterSpec('operating_point.search_range_deg', float, 30.0,
                  'the equilibrium θ2 must lie within this distance of the guess (deg)',
                  _positive),
    ParameterSpec('initial.offset_deg', list, [],
                  'offset of the initial state from the equilibrium, θ1..θn (deg); empty = none'),
    ParameterSpec('timing.sample_period', float, 0.002, 'control sample period h (s)', _positive),
    ParameterSpec('timing.substeps', int, 1, 'RK4 steps per sample period in the plant',
                  _int_range(1, 1000)),
    ParameterSpec('timing.duration', float, REQUIRED, 'length of the run (s)', _positive),
    ParameterSpec('limits.torque', list, REQUIRED, 'torque limits Γ2..Γn, symmetric (N·m)',
                  _positive_list),
    ParameterSpec('observer.zeta', float, 1.0, 'GPI observer damping ζo', _positive),
    ParameterSpec('observer.omega', float, 80.0, 'GPI observer natural frequency ωo (rad/s)',
                  _positive),
    ParameterSpec('observer.t_pole', float, 80.0, 'GPI observer real pole To (rad/s)', _positive),
    ParameterSpec('controller.mode', str, 'adrc', 'leg balancer: adrc, lqr or none',
                  _one_of('adrc', 'lqr', 'none')),
    ParameterSpec('controller.zeta', float, 1.0, 'ADRC damping ζc', _positive),
    ParameterSpec('controller.omega', float, 25.0, 'ADRC natural frequency ωc (rad/s)', _positive),
    ParameterSpec('controller.fl_pole', float, 15.0,
                  'feedback-linearization double pole at -p for links 3..n (rad/s)', _positive),
    ParameterSpec('controller.lqr_q', float, 0.5, 'LQR state weight: Q = lqr_q·I', _positive),
    ParameterSpec('controller.lqr_r', float, 5.0, 'LQR input weight: R = lqr_r', _positive),
    ParameterSpec('trajectory.kind', str, 'moves',
                  'moves: rest-to-rest Bezier moves through waypoints; '
                  'sinusoid: a sine, then hold',
                  _one_of('moves', 'sinusoid')),
    ParameterSpec('trajectory.times', list, [], 'moves: time each waypoint is reached (s)'),
    ParameterSpec('trajectory.waypoints_deg', list, [],
                  'moves: waypoints of θ3..θn, row after row (deg)'),
    ParameterSpec('trajectory.degree', int, 7, 'moves: odd Bezier degree of each move',
                  _int_range(1, 31)),
    ParameterSpec('trajectory.amplitude_deg', list, [],
                  'sinusoid: amplitude per joint θ3..θn (deg)'),
    ParameterSpec('trajectory.frequency', float, 1.0, 'sinusoid: frequency (Hz)', _positive),
    ParameterSpec('trajectory.sine_duration', float, 2.0,
                  'sinusoid: how long the sine lasts before the hold (s)', _positive),
    ParameterSpec('sensors.encoder_bits', int, 0,
                  'quantize θ1, θ2 to this many bits per turn (AS5047: 14); 0 = ideal',
                  _int_range(0, 32)),
    ParameterSpec('sensors.noise_std_deg', float, 0.0, 'white noise on every angle (deg)',
                  _non_negative),
    ParameterSpec('sensors.delay_samples', int, 0, 'measurement delay (whole samples)',
                  _int_range(0, 1000)),
    ParameterSpec('sensors.seed', int, 0, 'random seed of the sensor noise', _int_range(0, 2**31)),
    ParameterSpec('metrics.fall_threshold_deg', float, 30.0,
                  'the robot counts as fallen when |θ1 - θ10| exceeds this (deg)', _positive),
]
SPEC_BY_NAME = {spec.name: spec for spec in SPECS}


def _coerce(spec: ParameterSpec, value):
    """Convert value to the spec's type or raise ConfigError naming the key."""
    def fail(why):
        raise ConfigError(f'{spec.name}: {why} (got {value!r}); {spec.description}')

    if spec.kind is list:
        if not isinstance(value, (list, tuple)):
            fail('expected a list of numbers')
        out = []
        for item in value:
            if isinstance(item, bool) or not isinstance(item, (int, float)):
                fail('expected a list of numbers')
            if not math.isfinite(float(item)):
                fail('NaN or infinity is not allowed')
            out.append(float(item))
        value = out
    elif spec.kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            fail('expected a number')
        value = float(value)
        if not math.isfinite(value):
            fail('NaN or infinity is not allowed')
    elif spec.kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            fail('expected an integer')
    elif spec.kind is str:
        if not isinstance(value, str):
            fail('expected a string')
    elif spec.kind is bool:
        if not isinstance(value, bool):
            fail('expected true or false')
    if spec.check is not None:
        why = spec.check(value)
        if why:
            fail(why)
    return value


def _unknown_key(key: str, known) -> ConfigError:
    close = difflib.get_close_matches(key, list(known), n=1)
    hint = f" (did you mean '{close[0]}'?)" if close else ''
    return ConfigError(f"unknown parameter '{key}'{hint}")


def flatten(tree: dict, prefix: str = '') -> dict:
    flat = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            flat.update(flatten(value, name + '.'))
        else:
            flat[name] = value
    return flat


def read_parameter_file(path) -> dict:
    """Flat {dotted name: value} from a ROS 2 parameter YAML file (every node section merged)."""
    try:
        with open(path, encoding='utf-8') as stream:
            document = yaml.safe_load(stream)
    except OSError as exc:
        raise ConfigError(f'cannot read {path}: {exc.strerror}') from None
    except yaml.YAMLError as exc:
        raise ConfigError(f'{path} is not valid YAML: {exc}') from None
    if not isinstance(document, dict) or not document:
        raise ConfigError(f'{path}: expected a ROS 2 parameter file ("/**: ros__parameters: ...")')
    flat = {}
    for node, section in document.items():
        if not isinstance(section, dict) or not isinstance(section.get('ros__parameters'), dict):
            raise ConfigError(f"{path}: section '{node}' has no 'ros__parameters' mapping")
        flat.update(flatten(section['ros__parameters']))
    return flat


def parse_override(text: str):
    """'key=value' (value in YAML syntax) -> (key, value)."""
    key, sep, raw = text.partition('=')
    if not sep or not key.strip():
        raise ConfigError(f"--set expects key=value, got '{text}'")
    try:
        value = yaml.safe_load(raw)
    except yaml.YAMLError as exc:
        raise ConfigError(f"--set {key}: cannot parse value '{raw}': {exc}") from None
    return key.strip(), value


def resolve(values: dict, overrides: dict = None) -> dict:
    """Complete, typed, checked parameter set from file values and overrides."""
    merged = dict(values)
    merged.update(overrides or {})
    for key in merged:
        if key not in SPEC_BY_NAME:
            raise _unknown_key(key, SPEC_BY_NAME)
    resolved = {}
    for spec in SPECS:
        if spec.name in merged:
            resolved[spec.name] = _coerce(spec, merged[spec.name])
        elif spec.default is REQUIRED:
            raise ConfigError(f'missing parameter {spec.name}: {spec.description}')
        else:
            resolved[spec.name] = spec.default
    return resolved
