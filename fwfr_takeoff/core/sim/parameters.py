"""
The parameter registry: every scenario / node parameter with type, default, unit and check.

Scenario files are ROS 2 parameter YAML (`/**: {ros__parameters: {...}}`, nested keys
flattened with dots). The same registry declares the nodes' parameters (with these
descriptions), validates `--set key=value` overrides, and is what the docs' parameter
reference lists (fwfr_takeoff/tools/reference.py).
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


# the bounds a ROS parameter descriptor can state (its range); the check stays the rule
setattr(_positive, 'bounds', (0.0, math.inf))
setattr(_non_negative, 'bounds', (0.0, math.inf))


def _positive_list(value):
    if value and all(v > 0 for v in value):
        return None
    return 'must be a non-empty list of values > 0'


def _non_negative_list(size):
    def check(value):
        if len(value) == size and all(v >= 0 for v in value):
            return None
        return f'must be a list of {size} values >= 0'
    return check


def _empty_or_all(rule: str, test):
    """Check a list that is empty (the default applies) or whose values are all finite and pass."""
    def check(value):
        if all(math.isfinite(v) and test(v) for v in value):
            return None
        return f'must be empty or finite values {rule}'
    return check


def _gain_list(*sizes):
    def check(value):
        if len(value) in sizes and all(math.isfinite(v) for v in value):
            return None
        return 'needs ' + ' or '.join(str(n) for n in sizes) + ' finite values'
    return check


def _one_of(*choices):
    def check(value):
        return None if value in choices else f"must be one of {', '.join(choices)}"
    return check


def _int_range(low, high):
    def check(value):
        return None if low <= value <= high else f'must be in [{low}, {high}]'
    setattr(check, 'bounds', (low, high))
    return check


REQUIRED = object()

SPECS = [
    ParameterSpec('scenario.name', str, REQUIRED, 'scenario name (written into every log)'),
    ParameterSpec('scenario.description', str, '', 'one line saying what the scenario shows'),
    ParameterSpec('scenario.profile', str, '',
                  'the profile laid over the scenario file (written by --profile); "" = none'),
    ParameterSpec('model.masses', list, REQUIRED, 'point masses m1..mn at the link tips (kg)',
                  _positive_list),
    ParameterSpec('model.lengths', list, REQUIRED, 'link lengths l1..ln (m)', _positive_list),
    ParameterSpec('model.gravity', float, 9.81, 'gravity acceleration along -y (m/s²)', _positive),
    ParameterSpec('model.source', str, '', 'where the model comes from (an identified model '
                  'file says which logs, their hashes and the date); "" = the scenario\'s'),
    ParameterSpec('model.com_along', list, [],
                  'centre of mass of each link along it, from its joint (m); empty = the tip'),
    ParameterSpec('model.com_across', list, [],
                  'centre of mass of each link across it, counter-clockwise (m); empty = 0'),
    ParameterSpec('model.inertia', list, [],
                  'inertia of each link about its centre of mass (kg·m²); empty = 0 (point '
                  'masses)'),
    ParameterSpec('plant.masses', list, [],
                  'the true plant\'s masses m1..mn (kg); empty = model.masses (no model error)'),
    ParameterSpec('plant.lengths', list, [],
                  'the true plant\'s link lengths (m); empty = model.lengths'),
    ParameterSpec('plant.com_along', list, [], 'the true plant\'s centres of mass along the '
                  'links (m); empty = where the model has them, relative to the link length'),
    ParameterSpec('plant.com_across', list, [], 'the true plant\'s centres of mass across the '
                  'links (m); empty = model.com_across'),
    ParameterSpec('plant.inertia', list, [], 'the true plant\'s link inertias (kg·m²); '
                  'empty = model.inertia'),
    ParameterSpec('plant.torque_gain', list, [], 'the true plant\'s torque per commanded '
                  'torque on joints 2..n; empty = 1 (what is commanded acts)',
                  _empty_or_all('> 0', lambda v: v > 0)),
    ParameterSpec('plant.viscous_friction', list, [], 'the true plant\'s viscous friction on '
                  'joints 2..n (N·m·s/rad); empty = 0', _empty_or_all('>= 0', lambda v: v >= 0)),
    ParameterSpec('plant.coulomb_friction', list, [], 'the true plant\'s Coulomb friction on '
                  'joints 2..n (N·m, the sign of the velocity, no sticking); empty = 0',
                  _empty_or_all('>= 0', lambda v: v >= 0)),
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
                  'offset of the initial state from the equilibrium, θ1..θk (deg), the joints '
                  'after the last one given start at it; empty = none'),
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
    ParameterSpec('observer.noise_std_deg', float, 0.03,
                  'momentum observer: the noise of every measured angle it assumes (deg)',
                  _positive),
    ParameterSpec('observer.disturbance_std', float, 1.0,
                  'momentum observer: random walk of the unknown part of y⁽⁴⁾ '
                  '(kg·m²·rad/s⁴ per √s)', _positive),
    ParameterSpec('observer.bias_std', float, 0.001,
                  'momentum observer: random walk of the bias of the measured ÿ = -G1(q) '
                  '(N·m per √s)', _positive),
    ParameterSpec('flat_output.kind', str, 'momentum',
                  'the flat output the observer estimates and the ADRC regulates: paper '
                  '(a11 θ1δ + a12 θ2δ, GPI observer of ζo, ωo, To) or momentum (the whole '
                  "chain's, its ÿ measured as the gravity torque on the passive joint)",
                  _one_of('paper', 'momentum')),
    ParameterSpec('controller.mode', str, 'adrc', 'leg balancer: adrc, lqr, lqg or none',
                  _one_of('adrc', 'lqr', 'lqg', 'none')),
    ParameterSpec('controller.zeta', float, 1.0, 'ADRC damping ζc', _positive),
    ParameterSpec('controller.omega', float, 25.0, 'ADRC natural frequency ωc (rad/s)', _positive),
    ParameterSpec('controller.fl_pole', float, 15.0,
                  'feedback-linearization double pole at -p for links 3..n (rad/s)', _positive),
    ParameterSpec('controller.fl_integral', bool, False,
                  'integral action in the tracking of links 3..n (triple pole at -p instead '
                  'of the paper\'s double pole)'),
    ParameterSpec('controller.fl_torque_gain', list, [],
                  'the torque the actuators of joints 3..n deliver per commanded N·m, relative '
                  'to the knee\'s (identified: `fwfr-takeoff identify`); the feedback '
                  'linearization divides by it; empty = 1',
                  _empty_or_all('> 0', lambda v: v > 0)),
    ParameterSpec('controller.fl_viscous_friction', list, [],
                  'viscous friction of joints 3..n the feedback linearization compensates '
                  '(N·m·s/rad; identified); empty = none',
                  _empty_or_all('>= 0', lambda v: v >= 0)),
    ParameterSpec('controller.fl_coulomb_friction', list, [],
                  'Coulomb friction of joints 3..n the feedback linearization compensates '
                  '(N·m, with the sign of the reference\'s velocity; identified); empty = none',
                  _empty_or_all('>= 0', lambda v: v >= 0)),
    ParameterSpec('controller.knee_dither_torque', float, 0.0,
                  'identification: amplitude of each sine added to the knee torque (N·m); '
                  '0 = none', _non_negative),
    ParameterSpec('controller.knee_dither_frequencies', list, [],
                  'identification: the frequencies of the knee dither\'s sines (Hz, 1 to 12, '
                  'signed for the lowest peak)', _empty_or_all('> 0', lambda v: v > 0)),
    ParameterSpec('controller.knee_dither_duration', float, 0.0,
                  'identification: how long the knee dither lasts from t = 0 (s), within a '
                  'smooth rise and fall', _non_negative),
    ParameterSpec('controller.lqr_q', float, 0.5, 'LQR state weight: Q = lqr_q·I', _positive),
    ParameterSpec('controller.lqr_r', float, 5.0, 'LQR input weight: R = lqr_r', _positive),
    ParameterSpec('controller.lqr_qi', float, 0.5,
                  'LQR weight of the integral of θ1δ (rad²·s²); 0 = no integral action',
                  _non_negative),
    ParameterSpec('controller.lqr_gain', list, [],
                  'LQR gain K on (θ1δ, θ2δ, θ̇1, θ̇2) in SI units, Γ2δ = -K x, no integral action '
                  '(the paper\'s: [-0.5463, -0.0298, -0.007, 0.0755]), or 5 values with the '
                  'integral of θ1δ last; empty = the discrete design of lqr_q, lqr_r, lqr_qi',
                  _gain_list(0, 4, 5)),
    ParameterSpec('controller.lqg_weights', list, [1.0, 1.0, 0.01, 0.01, 10.0],
                  'LQG state weights Q of (θ1δ, θ2δ, θ̇1, θ̇2, ∫θ1δ), SI units',
                  _non_negative_list(5)),
    ParameterSpec('controller.lqg_r', float, 100.0, 'LQG input weight R (1/(N·m)²)', _positive),
    ParameterSpec('controller.lqg_gain', list, [],
                  'LQG feedback gain on (θ1δ, θ2δ, θ̇1, θ̇2, ∫θ1δ) in SI units, as `fwfr-takeoff '
                  'design` computes it; empty = the LQR gain of lqg_weights and lqg_r',
                  _gain_list(0, 5)),
    ParameterSpec('controller.kf_process_std', float, 3.0,
                  'LQG Kalman filter: acceleration disturbance on θ̈1, θ̈2 (rad/s²)', _positive),
    ParameterSpec('controller.kf_measurement_std_deg', float, 0.03,
                  'LQG Kalman filter: noise of the measured angles θ1, θ2 (deg)', _positive),
    ParameterSpec('controller.delay_samples', int, 0,
                  'LQG, and ADRC on the momentum flat output: samples from a measurement to '
                  'the application of its command, compensated by prediction',
                  _int_range(0, 50)),
    ParameterSpec('trajectory.kind', str, 'moves',
                  'moves: rest-to-rest Bezier moves through waypoints; '
                  'sinusoid: a sine, then hold; multisine: a sum of sines, then hold',
                  _one_of('moves', 'sinusoid', 'multisine')),
    ParameterSpec('trajectory.times', list, [], 'moves: time each waypoint is reached (s)'),
    ParameterSpec('trajectory.waypoints_deg', list, [],
                  'moves: waypoints of θ3..θn, row after row (deg)'),
    ParameterSpec('trajectory.degree', int, 7, 'moves: odd Bezier degree of each move',
                  _int_range(1, 31)),
    ParameterSpec('trajectory.amplitude_deg', list, [],
                  'sinusoid, multisine: amplitude per joint θ3..θn of each sine (deg)'),
    ParameterSpec('trajectory.frequency', float, 1.0, 'sinusoid: frequency (Hz)', _positive),
    ParameterSpec('trajectory.frequencies', list, [],
                  'multisine: the frequencies of its sines (Hz, 1 to 12), each with the sign '
                  'that gives the sum its lowest peak'),
    ParameterSpec('trajectory.sine_duration', float, 2.0,
                  'sinusoid, multisine: how long the sines last before the hold (s)',
                  _positive),
    ParameterSpec('sensors.encoder_bits', int, 0,
                  'quantize θ1, θ2 to this many bits per turn (AS5047: 14); 0 = ideal',
                  _int_range(0, 32)),
    ParameterSpec('sensors.hip_bits', int, 0,
                  'quantize θ3..θn to this many bits per turn (hip potentiometer ADC); 0 = ideal',
                  _int_range(0, 32)),
    ParameterSpec('sensors.noise_std_deg', float, 0.0, 'white noise on every angle (deg)',
                  _non_negative),
    ParameterSpec('sensors.delay_samples', int, 0, 'measurement delay (whole samples)',
                  _int_range(0, 1000)),
    ParameterSpec('sensors.velocity', str, 'true',
                  'joint rates reported: true (the simulator\'s) or difference (filtered '
                  'difference of the measured angles, as the bridge computes them)',
                  _one_of('true', 'difference')),
    ParameterSpec('sensors.velocity_cutoff_hz', float, 50.0,
                  'cut-off of the low-pass on the differenced angles (Hz)', _positive),
    ParameterSpec('sensors.seed', int, 0, 'random seed of the sensor noise', _int_range(0, 2**31)),
    ParameterSpec('actuators.delay_samples', int, 0,
                  'samples from a command to its application (prototype: at least 1)',
                  _int_range(0, 1000)),
    ParameterSpec('actuators.knee_rate', float, 0.0,
                  'rate at which the knee\'s torque loop takes a new reference (Hz); 0 = every '
                  'sample', _non_negative),
    ParameterSpec('actuators.hip_backlash_deg', float, 0.0,
                  'clearance of the hip gearbox (deg): no torque while it is crossed',
                  _non_negative),
    ParameterSpec('actuators.hip_backlash_speed_dps', float, 300.0,
                  'speed at which the hip motor crosses the clearance (deg/s)', _positive),
    ParameterSpec('actuators.late_share', float, 0.0,
                  'share of the periods whose answer is late (a busy PC through the Nucleo: '
                  'the torques of the period before act again); 0 = none',
                  lambda v: None if 0.0 <= v <= 0.9 else 'must be within 0 and 0.9'),
    ParameterSpec('actuators.late_cycles', int, 3,
                  'a stall of late answers lasts 1 to this many periods (uniform)',
                  _int_range(1, 50)),
    ParameterSpec('metrics.fall_threshold_deg', float, 30.0,
                  'the robot counts as fallen when |θ1 - θ10| exceeds this (deg)', _positive),
]
SPEC_BY_NAME = {spec.name: spec for spec in SPECS}

# Which parameter groups each stage (and node) of the loop uses: the robot and the run are
# shared; the rest belongs to one stage only, so that no node reads another's settings.
SHARED_GROUPS = ('scenario', 'model', 'operating_point', 'timing', 'limits')
STAGE_GROUPS = {
    'plant': SHARED_GROUPS + ('plant', 'initial', 'sensors', 'actuators', 'metrics'),
    # flat_output: what the observer's estimate means, which the controller must know
    'observer': SHARED_GROUPS + ('observer', 'flat_output'),
    'controller': SHARED_GROUPS + ('controller', 'flat_output'),
    'trajectory': SHARED_GROUPS + ('trajectory',),
    # the live view draws the controllers' model about the operating point
    'foxglove_live': SHARED_GROUPS,
    'recorder': tuple(sorted({spec.name.split('.')[0] for spec in SPECS})),
}


def specs_for(stage: str) -> list:
    """Return the parameter specs a stage (plant, observer, controller, ...) uses."""
    groups = STAGE_GROUPS[stage]
    return [spec for spec in SPECS if spec.name.split('.')[0] in groups]


def suggest(key: str, known) -> str:
    """Return " (did you mean 'x'?)" for the closest known name, or ''."""
    close = difflib.get_close_matches(key, list(known), n=1)
    return f" (did you mean '{close[0]}'?)" if close else ''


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
    return ConfigError(f"unknown parameter '{key}'{suggest(key, known)}")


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
    """
    'key=value' (value in YAML syntax) -> (key, value).

    A single number for a list parameter is a list of one (`initial.offset_deg=2`: θ1 only).
    """
    key, sep, raw = text.partition('=')
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"--set expects key=value, got '{text}'")
    try:
        value = yaml.safe_load(raw)
    except yaml.YAMLError as exc:
        raise ConfigError(f"--set {key}: cannot parse value '{raw}': {exc}") from None
    spec = SPEC_BY_NAME.get(key)
    if spec is not None and spec.kind is list and isinstance(value, (int, float)) \
            and not isinstance(value, bool):
        value = [value]
    return key, value


def resolve(values: dict, overrides: Optional[dict] = None, only: Optional[str] = None) -> dict:
    """
    Return the complete, typed, checked parameter set from file values and overrides.

    only: check just this one parameter (as a node does for a value ROS refused).
    """
    merged = dict(values)
    merged.update(overrides or {})
    for key in merged:
        if key not in SPEC_BY_NAME:
            raise _unknown_key(key, SPEC_BY_NAME)
    resolved = {}
    for spec in SPECS if only is None else [SPEC_BY_NAME[only]]:
        if spec.name in merged:
            resolved[spec.name] = _coerce(spec, merged[spec.name])
        elif spec.default is REQUIRED:
            raise ConfigError(f'missing parameter {spec.name}: {spec.description}')
        else:
            resolved[spec.name] = spec.default
    return resolved
