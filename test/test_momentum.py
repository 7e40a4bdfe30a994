"""
The momentum flat output, its observer and the ADRC on it: each by its defining property.

The physics it rests on (ṗ1 = -G1 along the nonlinear chain), its linear model against the
linearized leg, the observer's convergence to the paper's quantities, the law, the
prediction over the delay; then the outcomes the docs state, on the ideal scenarios
and under the prototype profile.
"""
import math

import numpy as np
import pytest

from fwfr_takeoff.core.control.balancers import AdrcBalancer
from fwfr_takeoff.core.control.linear import zoh_discretize
from fwfr_takeoff.core.control.momentum import MomentumFlatOutput, MomentumObserver
from fwfr_takeoff.core.control.observer import GainError, controller_gains
from fwfr_takeoff.core.dynamics.model import ChainModel, rk4_step
from fwfr_takeoff.core.sim.montecarlo import MonteCarloStudy, run_study, summarize
from fwfr_takeoff.core.sim.scenario import ScenarioError, load_scenario
from fwfr_takeoff.core.sim.simulator import simulate

H = 0.002


@pytest.fixture(scope='module')
def inverted():
    scenario = load_scenario('paper_sim')
    return scenario, MomentumFlatOutput(scenario.model, scenario.q0)


def test_angular_momentum_about_the_branch_changes_by_gravity_alone():
    """d/dt (M(q) q̇)[0] = -G1(q) along the nonlinear chain, whatever the actuated torques."""
    chain = ChainModel(masses=[0.158, 0.025, 0.0285], lengths=[0.075, 0.125, 0.158],
                       gravity=9.81, com_along=[0.05, 0.1, 0.12], com_across=[0.0, 0.01, 0.0],
                       inertia=[2e-5, 1e-5, 3e-5])
    q, dq = np.radians([100.0, -30.0, -20.0]), np.array([0.5, -1.0, 2.0])
    dt = 1e-5

    def momentum(q, dq):
        return float((chain.mass_matrix(q) @ dq)[0])
    for k in range(5):
        torque = np.array([0.05 * math.sin(k), -0.03])
        after = rk4_step(chain, q, dq, torque, dt)
        before = rk4_step(chain, q, dq, torque, -dt)
        rate = (momentum(*after) - momentum(*before)) / (2 * dt)
        assert rate == pytest.approx(-chain.gravity_vector(q)[0], rel=1e-6, abs=1e-9)
        q, dq = rk4_step(chain, q, dq, torque, 0.01)


def test_flat_model_is_the_linearized_leg_with_the_hip_as_input(inverted):
    """The linear leg's y = M[0,:] qδ and ÿ = -K[0,:] qδ are the flat model's, at every sample."""
    scenario, flat = inverted
    m, k = scenario.model.mass_matrix(scenario.q0), scenario.model.gravity_jacobian(scenario.q0)
    inverse = np.linalg.inv(m[:2, :2])
    a = np.zeros((4, 4))
    a[:2, 2:] = np.eye(2)
    a[2:, :2] = -inverse @ k[:2, :2]
    b = np.zeros((4, 2))   # inputs Γ2δ and r (held: r̈ = 0)
    b[2:, 0] = inverse[:, 1]
    b[2:, 1] = -inverse @ k[:2, 2]
    leg_ad, leg_bd = zoh_discretize(a, b, H)
    ad, bd = flat.model_matrices(H)
    leg, r = np.array([0.002, -0.001, 0.01, 0.0]), 0.03

    def outputs(leg):
        qd = np.concatenate((leg[:2], [r]))
        return m[0] @ qd, -k[0] @ qd
    y0, s0 = outputs(leg)
    # the flat state at the start from the leg's: y, ẏ = M[0,:2] q̇12, ÿ, y⁽³⁾ = -K[0,:2] q̇12
    x = np.array([y0, m[0, :2] @ leg[2:], s0, -k[0, :2] @ leg[2:], 0.0, 0.0])
    for step in range(200):
        knee = 0.01 * math.sin(0.1 * step)
        leg = leg_ad @ leg + leg_bd @ [knee, r]
        x = ad @ x + bd @ [knee, r]
        y, s = outputs(leg)
        assert x[0] == pytest.approx(y, rel=1e-9, abs=1e-15)
        assert x[2] == pytest.approx(s, rel=1e-9, abs=1e-13)
    assert flat.input_gain * scenario.linearization.k0 == pytest.approx(1.0, rel=1e-12)


def test_observer_finds_the_unknown_disturbance_and_the_bias():
    """With w and a bias on the measured ÿ it converges to the true state and the true z."""
    scenario = load_scenario('paper_experiment')   # hanging: the true model stays bounded
    flat = MomentumFlatOutput(scenario.model, scenario.q0)
    observer = MomentumObserver(flat, H, math.radians(0.03), 3.0, 0.001)
    ad, bd = flat.model_matrices(H)
    truth = np.array([1e-4, 0.0, 0.0, 0.0, 0.2, 0.0])   # w = 0.2 kg·m²·rad/s⁴
    bias, hip = 0.003, np.array([[0.02]])
    applied = 0.0   # Γ2δ over the period that just ended
    for step in range(3000):
        estimate = observer.update(truth[None, 0], truth[None, 2] + bias, hip,
                                   np.array([applied]))[0]
        measured = truth.copy()
        applied = 0.005 * math.sin(0.01 * step)
        truth = ad @ truth + bd @ np.concatenate(([applied], hip[0]))
    assert estimate[:4] == pytest.approx(measured[:4], rel=1e-3, abs=1e-9)
    assert estimate[4] == pytest.approx(flat.disturbance(measured[None, :], hip)[0], rel=1e-3)
    assert observer.x[0, 5] == pytest.approx(bias, rel=1e-3)


def test_adrc_law_and_prediction_are_their_definitions(inverted):
    """Γ2δ/K0 = y*⁽⁴⁾ - Σγ e - ẑ on the estimate carried over the delay with the sent torques."""
    scenario, flat = inverted
    lin, delay = scenario.linearization, 2
    balancer = AdrcBalancer(lin, 1.0, 6.0, H, delay, flat)
    balancer.reset(1)
    sent = [lin.knee_torque0 + 0.01, lin.knee_torque0 - 0.02]
    for knee in sent:
        balancer.commit(np.array([knee]))
    rng = np.random.default_rng(3)
    estimate = rng.normal(scale=1e-3, size=(1, 5))
    q = (scenario.q0 + rng.normal(scale=0.01, size=3))[None, :]
    t = 0.7
    trajectory = scenario.trajectory
    knee = balancer.knee_torque(t, q, None, None, estimate, None, trajectory)[0]
    hip = q[:, 2:] - scenario.q0[2:]
    ad, bd = flat.model_matrices(H)
    x = np.append(estimate[0], 0.0)
    x[4] = flat.unknown_part(estimate, hip)[0]
    for torque in sent:
        x = ad @ x + bd @ np.concatenate(([torque - lin.knee_torque0], hip[0]))
    z = flat.disturbance(x[None, :], hip)[0]
    reference = flat.reference(trajectory.derivatives(t + delay * H))
    g3, g2, g1, g0 = controller_gains(1.0, 6.0)
    error = x[:4] - reference[:4]
    law = reference[4] - (g0 * error[0] + g1 * error[1] + g2 * error[2] + g3 * error[3]) - z
    assert knee - lin.knee_torque0 == pytest.approx(lin.k0 * law, rel=1e-9)


def test_bad_momentum_observer_settings_are_refused():
    scenario = load_scenario('paper_sim')
    flat = MomentumFlatOutput(scenario.model, scenario.q0)
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(GainError):
            MomentumObserver(flat, H, bad, 1.0, 0.001)
    with pytest.raises(ScenarioError, match='observer.bias_std'):
        load_scenario('paper_sim', {'observer.bias_std': 0.0})


@pytest.mark.parametrize('overrides', [
    {'initial.offset_deg': [2.0]}, {'initial.offset_deg': [-2.0]},
    {'sensors.noise_std_deg': 0.03}, {'sensors.encoder_bits': 14}])
def test_shipped_adrc_balances_the_ideal_paper_sim_off_the_ideal(overrides):
    m = simulate(load_scenario('paper_sim', overrides)).metrics()
    assert m['mode'] == 'adrc' and m['upright'] and m['max_passive_excursion_deg'] < 10.0


def test_no_single_5_percent_error_makes_the_hanging_robot_fall():
    scenario = load_scenario('paper_experiment')
    none = simulate(scenario, 'none').metrics()['tip_error_rms_mm']
    for key in ('masses', 'lengths'):
        for i in range(scenario.model.n):
            for factor in (0.95, 1.05):
                values = list(scenario.params[f'model.{key}'])
                values[i] *= factor
                m = simulate(load_scenario('paper_experiment', {f'plant.{key}': values})).metrics()
                assert m['upright'] and m['tip_error_rms_mm'] < none, (key, i, factor)


def test_prototype_adrc_stays_upright_in_95_percent_of_200_draws_at_5_percent():
    scenario = load_scenario('paper_sim', profile='prototype')
    study = MonteCarloStudy(scenario, 200, 7, {'masses': 0.05, 'lengths': 0.05})
    summary = summarize(run_study(study), 12.0)
    assert scenario.params['controller.mode'] == 'adrc'
    assert summary['upright_rate'] >= 0.95 and summary['success_rate'] >= 0.9


def test_profiles_lay_over_one_another_in_order():
    scenario = load_scenario('paper_sim', profile='prototype,knee200')
    assert scenario.params['actuators.knee_rate'] == 200.0
    assert scenario.params['actuators.delay_samples'] == 2   # from prototype
    assert scenario.params['scenario.profile'] == 'prototype,knee200'
    with pytest.raises(ScenarioError, match='empty name'):
        load_scenario('paper_sim', profile='prototype,')
    with pytest.raises(ScenarioError, match="unknown profile 'nope'"):
        load_scenario('paper_sim', profile='prototype,nope')


def test_observer_predicts_over_lost_samples():
    """update(..., steps=k): the model's prediction k times (inputs held), then one correction."""
    scenario = load_scenario('paper_experiment')
    flat = MomentumFlatOutput(scenario.model, scenario.q0)
    observer = MomentumObserver(flat, H, math.radians(0.03), 3.0, 0.001)
    hip = np.array([[0.01]])
    observer.update(np.array([1e-4]), np.array([2e-3]), hip, np.array([0.0]))
    start = observer.x.copy()
    knee, y, acceleration = 0.004, 3e-4, -1e-3
    observer.update(np.array([y]), np.array([acceleration]), hip, np.array([knee]), steps=3)
    inputs = np.concatenate(([knee], hip[0]))
    x = start[0]
    for _ in range(3):
        x = observer.ad @ x + observer.bd @ inputs
    x = x + observer.gain @ np.array([y - x[0], acceleration - x[2] - x[5]])
    assert observer.x[0] == pytest.approx(x, rel=1e-12, abs=1e-18)
    with pytest.raises(ValueError, match='steps'):
        observer.update(np.array([y]), np.array([acceleration]), hip, np.array([knee]), steps=0)
