"""The shipped scenarios meet their outcomes; logs are physically consistent."""
import types

import numpy as np
import pytest

from fwfr_takeoff.core.dynamics import compiled as dynamics_jit
from fwfr_takeoff.core.dynamics import model as model_module
from fwfr_takeoff.core.kernels import kernels
from fwfr_takeoff.core.logs.mcap_log import read_log
from fwfr_takeoff.core.logs.runlog import series_from_log, write_simulation
from fwfr_takeoff.core.sim.scenario import ScenarioError, load_scenario
from fwfr_takeoff.core.sim.simulator import simulate
from fwfr_takeoff.core.dynamics.verification import JacobianChain, one_step_errors

pytestmark = pytest.mark.unit


@pytest.fixture(scope='module')
def paper_sim():
    return simulate(load_scenario('paper_sim'))


def test_paper_sim_outcome(paper_sim):
    m = paper_sim.metrics()
    assert m['upright']
    assert m['tracking_rms_deg'][0] < 0.1
    assert m['max_passive_excursion_deg'] < 10.0
    limits = paper_sim.scenario.torque_limits
    assert np.all(np.array(m['peak_torque_Nm']) <= limits)
    assert m['saturation_time_s'] == [0.0, 0.0]
    traj = paper_sim.scenario.trajectory   # the move is >= 20 deg in 2 s, 4 s or more in all
    assert np.degrees(abs(traj.evaluate(2.5)[0] - traj.evaluate(0.5)[0])) >= 20 - 1e-9
    assert paper_sim.scenario.params['timing.duration'] >= 4


def test_paper_experiment_every_leg_controller_beats_none():
    """The paper's ordering ADRC < LQR does not hold against a fair LQR (docs, point 6)."""
    scenario = load_scenario('paper_experiment')
    errors = {mode: simulate(scenario, mode).metrics() for mode in ('none', 'lqr', 'lqg',
                                                                    'adrc')}
    tip = {mode: m['tip_error_rms_mm'] for mode, m in errors.items()}
    assert all(m['upright'] for m in errors.values())
    assert max(tip['adrc'], tip['lqr'], tip['lqg']) < 0.6 * tip['none']


def test_bird5_balances():
    result = simulate(load_scenario('bird5'))
    m = result.metrics()
    assert m['upright'] and m['max_passive_excursion_deg'] < 10
    assert max(m['tracking_rms_deg']) < 0.1


def test_log_is_physically_consistent(paper_sim, tmp_path):
    path = tmp_path / 'run.mcap'
    write_simulation(path, paper_sim)
    log = read_log(path)
    assert not log.truncated
    p = log.parameters
    series = series_from_log(log, 3)
    assert len(series['q']) == paper_sim.scenario.steps + 1
    chain = JacobianChain(p['model.masses'], p['model.lengths'], p['model.gravity'])
    dq_err, dv_err = one_step_errors(chain, series, p['timing.sample_period'], every=20)
    assert dq_err.max() < 1e-6 and dv_err.max() < 1e-5
    assert log.metadata['scenario'] == 'paper_sim' and log.metadata['mode'] == 'adrc'


@pytest.mark.parametrize('overrides, message', [
    ({'controller.mode': 'pid'}, 'controller.mode'),
    ({'limits.torque': [0.6]}, 'limits.torque needs 2'),
    ({'operating_point.actuated_deg': [1.0, 2.0]}, 'actuated angles'),
    ({'timing.substeps': 0}, 'timing.substeps'),
    ({'trajectory.waypoints_deg': [1.0, 2.0]}, 'one time per waypoint'),
    ({'trajectory.times': [0.0, 0.0, 1.0]}, 'increase'),
    ({'initial.offset_deg': [1.0, 0.0, 0.0, 2.0]}, 'initial.offset_deg takes at most 3'),
    ({'model.gravity': 'strong'}, 'expected a number'),
    ({'controller.lqr_r': float('inf')}, 'NaN or infinity'),
])
def test_bad_scenario_values(overrides, message):
    with pytest.raises(ScenarioError, match=message):
        load_scenario('paper_sim', overrides)


def test_offset_of_theta1_alone():
    from fwfr_takeoff.core.sim.parameters import parse_override
    assert parse_override('initial.offset_deg=2') == ('initial.offset_deg', [2])
    scenario = load_scenario('paper_sim', {'initial.offset_deg': [2.0]})
    assert np.allclose(np.degrees(scenario.initial_q - scenario.q0), [2.0, 0.0, 0.0])


def test_bad_config_files(tmp_path):
    bad_yaml = tmp_path / 'a.yaml'
    bad_yaml.write_text('/**:\n  ros__parameters: [1, 2\n')
    with pytest.raises(ScenarioError, match='not valid YAML'):
        load_scenario(str(bad_yaml))
    no_section = tmp_path / 'b.yaml'
    no_section.write_text('model:\n  masses: [1, 2, 3]\n')
    with pytest.raises(ScenarioError, match='ros__parameters'):
        load_scenario(str(no_section))
    missing = tmp_path / 'c.yaml'
    missing.write_text('/**:\n  ros__parameters:\n    scenario:\n      name: x\n')
    with pytest.raises(ScenarioError, match='missing parameter model.masses'):
        load_scenario(str(missing))
    with pytest.raises(ScenarioError, match='does not exist'):
        load_scenario(str(tmp_path / 'nothere.yaml'))


def test_the_fall_rule_of_one_state_is_the_batch_rule():
    """has_fallen (a node's per-sample check) agrees with fallen, NaN and inf included."""
    from fwfr_takeoff.core.sim.metrics import fallen, has_fallen
    q0, threshold = np.array([0.3, -0.2, 0.1]), 0.5
    for theta1 in (0.3, 0.8, 0.8000001, -0.2, -0.2000001, np.nan, np.inf, -np.inf, 5.0):
        q = np.array([theta1, 0.0, 0.0])
        assert has_fallen(q, q0, threshold) == bool(fallen(q[None], q0, threshold)[0]), theta1
    assert has_fallen(np.array([np.nan, 0, 0]), q0, threshold)
    assert not has_fallen(q0, q0, threshold)


def test_the_two_tip_errors_are_measured_from_their_own_postures():
    """Each tip error is zero at its own posture: balanced, or at the operating point."""
    from fwfr_takeoff.core.sim.metrics import balanced_posture, tip_error
    scenario = load_scenario('paper_experiment')
    reference = np.array([[scenario.q0[2] + 0.2]])   # the hip moved by 0.2 rad
    at_operating_point = np.concatenate((scenario.q0[:2], reference[0]))[None]
    balanced = np.concatenate((balanced_posture(scenario, reference[0]), reference[0]))[None]
    assert tip_error(scenario, balanced, reference)[0] == pytest.approx(0.0, abs=1e-12)
    # the leg at rest under the moved hip: the plant's passive joint feels no torque there
    assert abs(scenario.plant_model.gravity_vector(balanced[0])[0]) < 1e-15
    linearized = np.concatenate((scenario.leg_reference.balanced_posture(reference[0]),
                                 reference[0]))[None]   # 0.2 rad away: off by a little
    assert 0 < tip_error(scenario, linearized, reference)[0] < 1e-4
    assert tip_error(scenario, at_operating_point, reference,
                     balanced=False)[0] == pytest.approx(0.0, abs=1e-12)
    assert tip_error(scenario, at_operating_point, reference)[0] > 1e-4   # θ2 must move
    metrics = simulate(load_scenario('paper_sim', {'timing.duration': 1.0})).metrics()
    assert metrics['tip_error_operating_point_rms_mm'] > metrics['tip_error_rms_mm'] > 0


def test_excitation_drives_the_hip_through_its_sines_and_stays_safe():
    """Each of its frequencies is in the hip's reference; hanging, bounded, unsaturated."""
    scenario = load_scenario('excitation', profile='prototype')
    result = simulate(scenario)
    m = result.metrics()
    assert m['upright'] and m['max_passive_excursion_deg'] < 10.0
    assert m['saturation_time_s'] == [0.0, 0.0]
    reference = result.record.reference[:, 0] - scenario.q0[2]
    assert np.degrees(np.abs(reference).max()) < 25.0   # within the hip's range
    h = scenario.sample_period
    window = reference[:round(20.0 / h)]
    spectrum = np.abs(np.fft.rfft(window))
    bins = np.fft.rfftfreq(window.size, h)
    for frequency in scenario.params['trajectory.frequencies']:
        near = np.abs(bins - frequency) < 0.06
        assert spectrum[near].max() > 0.2 * spectrum.max(), frequency


def _integrator_without_friction():
    """
    Return the plant's RK4 as it was before joint friction and torque gains: Γ straight into S⁻ᵀU.

    Built from the compiled kernels' own Python source (their `py_func`, interpreted), with
    the one function where friction enters replaced by its frictionless form; the rest of
    the arithmetic is the same IEEE-754 double operations in the same order (no fused
    multiply-add, no fast-math in the kernels: test_kernels.py), so on any machine this and
    the compiled integrator agree bit for bit exactly when friction 0 and gain 1 are neutral.
    """
    def torques_without_friction(torque, friction, dq, out):
        n = out.shape[0]
        previous = 0.0
        for j in range(n):
            here = torque[j] if j < n - 1 else 0.0
            out[j] = previous - here
            previous = here

    namespace = dict(vars(dynamics_jit))
    namespace['_absolute_torques'] = torques_without_friction
    for name in ('_absolute_terms', '_solve_spd'):
        namespace[name] = getattr(dynamics_jit, name).py_func

    def interpreted(kernel):
        return types.FunctionType(kernel.py_func.__code__, namespace, kernel.__name__)
    namespace['_row_accelerations'] = interpreted(dynamics_jit._row_accelerations)
    return interpreted(dynamics_jit.rk4)


@pytest.mark.parametrize('name, profile', [('paper_sim', None), ('paper_sim', 'prototype'),
                                           ('bird5', None)])
def test_friction_0_and_torque_gain_1_change_nothing(name, profile, monkeypatch):
    """
    With the plant's friction terms at their defaults a run is the frictionless run, bit for bit.

    Both sides run here, on this machine: the prototype's quantizers turn a last-bit
    difference into another trajectory, so no recorded trajectory can stand for either.
    """
    scenario = load_scenario(name, {'timing.duration': 3.0}, profile=profile)
    assert np.array_equal(scenario.plant_model.joint_friction[0],
                          [[1.0] * (scenario.model.n - 1), [0.0] * (scenario.model.n - 1),
                           [0.0] * (scenario.model.n - 1)])   # gain 1, no friction
    with_terms = simulate(scenario).record
    compiled = kernels()
    monkeypatch.setattr(model_module, 'kernels', lambda: types.SimpleNamespace(
        rk4=_integrator_without_friction(), accelerations=compiled.accelerations))
    without = simulate(scenario).record
    for field in ('q', 'dq', 'q_measured', 'commanded'):
        assert np.array_equal(getattr(with_terms, field), getattr(without, field)), field
    # and the terms are not idle: a torque gain of 1.01 on the knee moves the run
    monkeypatch.undo()
    gain = scenario.with_overrides({'plant.torque_gain': [1.01] + [1.0] * (scenario.model.n - 2)})
    assert not np.array_equal(simulate(gain).record.q[-1], with_terms.q[-1])
