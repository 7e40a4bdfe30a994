"""
The whole-loop analysis: against an independent linear model, and against the nonlinear loop.

The nonlinear probe (core/sim/probe.py): where the clearance makes a linearly stable loop
swing, and where it does not.

`loop_analysis` differentiates the code that runs. Here the same loop is written down by
hand from the model's M(q0) and ∂G/∂q(q0) (plant, feedback linearization, LQR, delay), and
the slowest pole of a small perturbation in the nonlinear simulation is fitted.
"""
import math

import numpy as np
import pytest

from fwfr_takeoff.core.control.bezier import hold
from fwfr_takeoff.core.control.linear import zoh_discretize
from fwfr_takeoff.core.sim.loop_analysis import loop_poles
from fwfr_takeoff.core.sim.probe import probe, probe_scenario, strongest_line
from fwfr_takeoff.core.sim.scenario import load_scenario
from fwfr_takeoff.core.sim.simulator import simulate, simulate_batch

pytestmark = pytest.mark.unit


def hand_built_lqr_loop(scenario, delay: int) -> np.ndarray:
    """
    Poles (rad/s) of plant + PFL + discrete LQR with integral + `delay` samples, by hand.

    Linearized at the equilibrium q0 with the hip held: M δq̈ + K δq = (0, δΓ) with
    M = M(q0), K = ∂G/∂q(q0) (gravity only: velocity terms are of second order). The PFL
    torque linearizes to δτ3n = M̄ δv + (K3 - Mcᵀ M12⁻¹ K12) δq + Mcᵀ M12⁻¹ (0, δΓ2) with
    v = -2p δq̇3 - p² δq3; the knee law is δΓ2 = -K_lqr (δq12, δq̇12) - k_i ι, ι⁺ = ι + h δθ1.
    """
    model, q0, h = scenario.model, scenario.q0, scenario.sample_period
    n = model.n
    m, k = model.mass_matrix(q0), model.gravity_jacobian(q0)
    balancer = scenario.make_controller('lqr').balancer
    p = scenario.params['controller.fl_pole']
    a = np.zeros((2 * n, 2 * n))
    a[:n, n:] = np.eye(n)
    a[n:, :n] = -np.linalg.solve(m, k)
    b = np.zeros((2 * n, n - 1))
    b[n:, :] = np.linalg.solve(m, np.vstack((np.zeros(n - 1), np.eye(n - 1))))
    ad, bd = zoh_discretize(a, b, h)
    m12, mc, m3n = m[:2, :2], m[:2, 2:], m[2:, 2:]
    coupling = mc.T @ np.linalg.inv(m12)
    reduced = m3n - coupling @ mc
    # the command as a linear function of the state z = (δq, δq̇, ι)
    knee = np.concatenate((-balancer.gain[:2], np.zeros(n - 2), -balancer.gain[2:],
                           np.zeros(n - 2), [-balancer.integral_gain]))
    v = np.zeros((n - 2, 2 * n + 1))
    v[:, 2:n] = -p * p * np.eye(n - 2)
    v[:, n + 2:2 * n] = -2.0 * p * np.eye(n - 2)
    rest = reduced @ v
    rest[:, :n] += k[2:, :] - coupling @ k[:2, :]
    rest += np.outer(coupling[:, 1], knee)
    command = np.vstack((knee, rest))                    # (n-1, 2n+1)
    size = 2 * n + 1 + delay * (n - 1)
    loop = np.zeros((size, size))
    if delay:   # the oldest queued command acts; the new one enters the queue
        loop[:2 * n, :2 * n] = ad
        loop[:2 * n, 2 * n + 1 + (delay - 1) * (n - 1):] = bd
        loop[2 * n + 1:2 * n + 1 + (n - 1), :2 * n + 1] = command
        for j in range(1, delay):
            start = 2 * n + 1 + j * (n - 1)
            loop[start:start + n - 1, start - (n - 1):start] = np.eye(n - 1)
    else:
        loop[:2 * n, :2 * n + 1] = np.hstack((ad, np.zeros((2 * n, 1)))) + bd @ command
    loop[2 * n, 0] = h
    loop[2 * n, 2 * n] = 1.0
    z = np.linalg.eigvals(loop)
    z = z[np.abs(z) > 1e-12]
    return np.log(z.astype(complex)) / h


@pytest.mark.parametrize('scenario_name', ['paper_experiment', 'paper_sim'])
@pytest.mark.parametrize('delay', [0, 1, 2])
def test_whole_loop_agrees_with_a_hand_built_model(scenario_name, delay):
    scenario = load_scenario(scenario_name, {'controller.mode': 'lqr',
                                             'actuators.delay_samples': delay})
    expected = hand_built_lqr_loop(scenario, delay)
    analysed = loop_poles(scenario)[0]
    slow = expected[np.argmax(expected.real)]
    assert analysed.slowest.real == pytest.approx(slow.real, rel=1e-5, abs=1e-6)
    assert abs(analysed.slowest.imag) == pytest.approx(abs(slow.imag), rel=1e-5, abs=1e-6)
    # every pole of the hand-built loop is one of the analysis (which has more: the
    # observer runs beside the LQR and its poles are its own)
    for pole in expected:
        assert np.min(np.abs(analysed.poles - pole)) < 1e-4 * max(1.0, abs(pole))


def fitted_decay_rate(scenario, window) -> float:
    """Slope of log|θ1 - θ10| over a time window of a small-perturbation run (1/s)."""
    held = scenario.with_overrides({'initial.offset_deg': [0.01] + [0.0] * (scenario.model.n - 1)})
    held.trajectory = hold(scenario.q0[2:])
    record = simulate(held).record
    t = record.stamps_ns / 1e9
    error = np.abs(record.q[:, 0] - held.q0[0])
    inside = (t >= window[0]) & (t <= window[1])
    return float(np.polyfit(t[inside], np.log(error[inside]), 1)[0])


@pytest.mark.parametrize('scenario_name, overrides, profile, window', [
    ('paper_sim', {'controller.mode': 'lqg'}, None, (2.0, 6.0)),
    ('paper_sim', {'controller.mode': 'adrc', 'flat_output.kind': 'paper'}, None, (3.0, 5.0)),
    # the prototype's ADRC: two real poles close together (-2.83, -3.00 rad/s), so the fit
    # waits for the faster one to fade
    ('paper_sim', {'timing.duration': 8.0}, 'prototype', (4.0, 8.0)),
    ('paper_sim', {'controller.mode': 'lqg'}, 'prototype', (3.0, 8.0)),
])
def test_slowest_pole_matches_nonlinear_simulation(scenario_name, overrides, profile, window):
    """A perturbation of 0.01° decays at the analysed rate (within 5 %)."""
    overrides = dict(overrides, **{'timing.duration': max(8.0, window[1])})
    scenario = load_scenario(scenario_name, overrides, profile=profile)
    if profile:   # quantization and noise would drown a 0.01° perturbation
        scenario = scenario.with_overrides({'sensors.encoder_bits': 0, 'sensors.hip_bits': 0,
                                            'sensors.noise_std_deg': 0.0,
                                            'actuators.hip_backlash_deg': 0.0})
    slowest = loop_poles(scenario)[0].slowest
    assert abs(slowest.imag) < 1e-9   # a real slowest pole: the decay is a straight line
    assert fitted_decay_rate(scenario, window) == pytest.approx(slowest.real, rel=0.05)
    assert math.isfinite(slowest.real)


@pytest.fixture(scope='module')
def papers_lqr_hanging():
    """Return the paper's LQR on the hanging prototype: stable linearized (-0.63 ± 6.48j)."""
    return load_scenario('paper_experiment', {'controller.mode': 'lqr'},
                         profile='prototype,paper_controllers')


def test_the_probe_finds_the_limit_cycle_the_linear_analysis_cannot_see(papers_lqr_hanging):
    """
    At the hanging point the hip's torque keeps crossing its 2° clearance: the loop swings.

    Checked against the simulator apart from the probe: 12 s from the same offset with
    three other noise seeds swing in each of their last 6 seconds as the probe's last one
    (within a factor 2: the swing wanders), and their strongest line is the probe's.
    """
    assert loop_poles(papers_lqr_hanging)[0].stable
    found = probe(papers_lqr_hanging)
    assert found.limit_cycle and not found.holds and found.line_ratio >= 10
    assert found.swing_deg > 10 * found.smooth_swing_deg
    longer = probe_scenario(papers_lqr_hanging).with_overrides({'timing.duration': 12.0})
    h = longer.sample_period
    for result in simulate_batch(longer, 3, seeds=[100, 101, 102]):
        deviation = np.degrees(result.record.q[:, 0] - longer.q0[0])
        assert not result.fell
        seconds = deviation[-round(6 / h):].reshape(6, -1)
        assert np.all(np.abs(seconds).max(axis=1) > 0.5 * found.swing_deg)
        assert np.all(np.abs(seconds).max(axis=1) < 2.0 * found.swing_deg)
        frequency, _, _ = strongest_line(deviation[-round(6 / h):], h)
        assert frequency == pytest.approx(found.frequency_hz, rel=0.05)


def test_without_the_clearance_the_probe_agrees_with_the_linear_analysis(papers_lqr_hanging):
    smooth = papers_lqr_hanging.with_overrides({'actuators.hip_backlash_deg': 0.0})
    assert loop_poles(smooth)[0].stable
    found = probe(smooth)
    assert found.holds and not found.limit_cycle
    assert found.swing_deg < 0.5   # the noise's own response: hundredths of a degree
