"""Observer error dynamics, ADRC/LQR/PFL defining properties, leg-only analysis."""
import math
from types import SimpleNamespace

import numpy as np
import pytest

from fwfr_takeoff.core.control.analysis import closed_loop_poles
from fwfr_takeoff.core.control.balancers import AdrcBalancer, LqrBalancer, _with_integral
from fwfr_takeoff.core.control.linear import zoh_discretize
from fwfr_takeoff.core.control.observer import (GainError, GpiObserver, controller_gains,
                                                integrator_chain)
from fwfr_takeoff.core.control.pfl import PartialFeedbackLinearization
from fwfr_takeoff.core.dynamics.linearization import linearize_leg, solve_knee_equilibrium
from fwfr_takeoff.core.dynamics.model import ChainModel
from conftest import PROTOTYPE

pytestmark = pytest.mark.unit

H = 0.002
HANGING = np.radians([-90.0, 0.0, 0.0])
# the equilibrium the paper's simulation point is next to (PAPER-NOTES.md: θ2 = -35.674°),
# solved on the model, not written down
PAPER_EQUILIBRIUM = solve_knee_equilibrium(ChainModel(*PROTOTYPE), math.radians(110.0),
                                           [math.radians(-37.8)], math.radians(-32.5))


def test_discrete_error_poles_are_mapped_continuous_poles():
    obs = GpiObserver(H, 1 / 0.0076, 1.0, 40.0, 40.0)
    poles = np.linalg.eigvals(obs.error_matrix)
    # a 5-fold root is ill-conditioned: compare the characteristic polynomial instead
    assert np.allclose(np.poly(poles), np.poly([math.exp(-40 * H)] * 5), atol=1e-9)


def test_observer_converges_at_design_rate_on_integrator_chain():
    """Simulate y'''' = u/K0 + ξ (ξ constant) exactly; the error decays as t^4 exp(-ω t)."""
    k0, xi, omega = 0.0076, 3.0, 60.0
    obs = GpiObserver(H, 1 / k0, 1.0, omega, omega)
    phi, gamma = integrator_chain(H)
    x = np.array([0.01, 0.2, -1.0, 5.0, xi])   # true (y, y', y'', y''', ξ)
    errors, u_prev = [], 0.0
    for k in range(600):
        est = obs.update(np.array([x[0]]), np.array([u_prev]))[0]
        errors.append(np.abs(est - x))
        u_prev = 0.001 * math.sin(0.05 * k)
        x = phi @ x + gamma * (u_prev / k0)
    errors = np.array(errors)
    t = np.arange(600) * H
    bound = errors[1].max() * 100 * (1 + (omega * t) ** 4) * np.exp(-omega * t)
    assert np.all(errors[1:].max(axis=1) <= bound[1:] + 1e-8)   # + the rounding floor
    assert abs(errors[-1, 4]) < 1e-6 * xi   # the disturbance estimate converged to ξ


def test_observer_starts_at_measured_flat_output():
    obs = GpiObserver(H, 10.0, 1.0, 40.0, 40.0)
    assert np.array_equal(obs.update(np.array([0.3, -0.1]), np.array([123.0, 5.0])),
                          [[0.3, 0, 0, 0, 0], [-0.1, 0, 0, 0, 0]])


@pytest.mark.parametrize('kwargs', [dict(zeta=0.0, omega=40, t_pole=40),
                                    dict(zeta=1, omega=-1, t_pole=40),
                                    dict(zeta=1, omega=40, t_pole=float('nan'))])
def test_non_hurwitz_observer_gains_refused(kwargs):
    with pytest.raises(GainError):
        GpiObserver(H, 1.0, **kwargs)


@pytest.mark.parametrize('integral', [False, True])
def test_feedback_linearization_acts_with_the_limited_knee_torque(chain, rng, integral):
    """Γ3..Γn impose q̈3n = v with the knee torque the plant may apply, not the demanded one."""
    pfl = PartialFeedbackLinearization(chain, 15.0, integral, H)
    pfl.reset(1)
    limits = np.array([0.1] + [1e3] * (chain.n - 2))
    gains = (45.0, 675.0, 3375.0) if integral else (30.0, 225.0, 0.0)
    for _ in range(20):
        q, dq = rng.uniform(-np.pi, np.pi, (1, chain.n)), rng.normal(size=(1, chain.n))
        knee = np.array([rng.choice([-1.0, 1.0]) * rng.uniform(0.2, 1.0)])   # beyond its limit
        reference = rng.normal(size=(3, chain.n - 2))
        integrator = pfl.integrator.copy()
        commanded, limited = pfl.track(q, dq, knee, reference, limits)
        error = q[0, 2:] - reference[0]
        v = reference[2] - gains[0] * (dq[0, 2:] - reference[1]) - gains[1] * error \
            - gains[2] * integrator[0]
        assert commanded[0, 0] == knee[0] and limited[0, 0] == np.sign(knee[0]) * 0.1
        ddq = chain.forward_dynamics(q[0], dq[0], limited[0])
        assert np.allclose(ddq[2:], v, rtol=0, atol=1e-8)
        assert np.allclose(pfl.integrator[0], integrator[0] + (H * error if integral else 0.0))


def test_adrc_law_imposes_the_designed_tracking_error_dynamics(prototype, rng):
    """
    Check the defining property of the law (eq. 9).

    With exact estimates, y(4) = Γ2δ/K0 + ξ under the law gives e(4) = -Σ γ_i e(i): the
    error's characteristic polynomial is p_c(s) = (s² + 2ζω s + ω²)².
    """
    lin = linearize_leg(prototype, HANGING)
    zeta, omega = 0.7, 12.0
    adrc = AdrcBalancer(lin, zeta, omega)
    gains = controller_gains(zeta, omega)[::-1]       # γ0..γ3
    for _ in range(5):
        truth = rng.normal(size=5) * [1e-3, 1e-2, 1e-1, 1.0, 10.0]   # y and 3 rates, ξ
        reference = rng.normal(size=5) * [1e-3, 1e-2, 1e-1, 1.0, 10.0]
        torque = adrc.knee_torque(0.0, None, None, None, truth[None],
                                  SimpleNamespace(flat=reference), None)[0] - adrc.knee_torque0
        y4 = torque / lin.k0 + truth[4]
        error = truth[:4] - reference[:4]
        assert y4 - reference[4] == pytest.approx(-gains @ error, rel=1e-9, abs=1e-12)
    companion = np.zeros((4, 4))
    companion[:3, 1:] = np.eye(3)
    companion[3] = -gains
    assert np.allclose(np.poly(np.linalg.eigvals(companion)),
                       np.convolve([1, 2 * zeta * omega, omega ** 2],
                                   [1, 2 * zeta * omega, omega ** 2]), rtol=1e-8)


def test_lqr_is_stabilizing_discrete_riccati_gain(prototype):
    lin = linearize_leg(prototype, HANGING)
    lqr = LqrBalancer(lin, 0.5, 5.0, H, integral_weight=0.0)
    ad, bd = zoh_discretize(lin.a, lin.b, H)
    assert np.abs(np.linalg.eigvals(ad - bd @ lqr.gain[None, :])).max() < 1

    def cost(gain):   # the gain is the optimum: perturbing it raises the cost
        x, total = np.array([0.05, -0.05, 0, 0]), 0.0
        for _ in range(5000):
            u = -gain @ x
            total += 0.5 * x @ x + 5.0 * u * u
            x = ad @ x + bd[:, 0] * u
        return total
    best = cost(lqr.gain)
    for k in range(4):
        delta = np.zeros(4)
        delta[k] = 0.02 * max(abs(lqr.gain[k]), 0.01)
        assert cost(lqr.gain + delta) > best and cost(lqr.gain - delta) > best


def test_paper_notes_stability_findings(prototype):
    """PAPER-NOTES.md's eigenvalues (its own calculation, to the digits it gives)."""
    inverted = linearize_leg(prototype, PAPER_EQUILIBRIUM)
    paper = closed_loop_poles(inverted, AdrcBalancer(inverted, 1, 25), 0.0, (1, 40, 40))
    assert not paper.stable
    assert paper.slowest.real == pytest.approx(0.94, abs=0.02)
    assert abs(paper.slowest.imag) == pytest.approx(20.6, abs=0.1)
    assert closed_loop_poles(inverted, AdrcBalancer(inverted, 1, 25), 0.0, (1, 50, 50)).stable
    shipped = closed_loop_poles(inverted, AdrcBalancer(inverted, 1, 25), 0.0, (1, 80, 80))
    assert shipped.slowest.real == pytest.approx(-6.5, abs=0.05)
    hanging = linearize_leg(prototype, HANGING)
    barely = closed_loop_poles(hanging, AdrcBalancer(hanging, 1, 5), 0.0, (1, 40, 40))
    assert barely.stable and barely.slowest.real == pytest.approx(-0.26, abs=0.01)


def test_lqr_with_integral_action_is_the_augmented_optimum(prototype):
    lin = linearize_leg(prototype, PAPER_EQUILIBRIUM)
    lqr = LqrBalancer(lin, 0.5, 5.0, H, integral_weight=0.5)
    ai, bi = _with_integral(*zoh_discretize(lin.a, lin.b, H), H)
    gain = np.append(lqr.gain, lqr.integral_gain)
    assert np.abs(np.linalg.eigvals(ai - bi @ gain[None, :])).max() < 1
    q = np.diag([0.5] * 5)
    p = np.eye(5)
    for _ in range(20000):   # value iteration of the Riccati recursion converges to the DARE
        p = q + ai.T @ p @ ai - ai.T @ p @ bi @ np.linalg.solve(
            5.0 + bi.T @ p @ bi, bi.T @ p @ ai)
    assert np.allclose(gain, np.linalg.solve(5.0 + bi.T @ p @ bi, bi.T @ p @ ai)[0], rtol=1e-6)


def test_lqg_sample_equals_its_defining_equations_for_every_run_and_each_alone(rng):
    """
    The compiled LQG sample against the filter's equations written out in numpy.

    Kalman prediction with the applied torque and the hip reference's input, correction by
    the two angles, prediction over the delay with the commands already sent, feedback on
    the predicted state; batch rows equal the same runs alone, bit for bit.
    """
    from fwfr_takeoff.core.sim.scenario import load_scenario
    scenario = load_scenario('paper_sim', profile='prototype')
    trajectory = scenario.trajectory

    def make(runs):
        balancer = scenario.make_controller('lqg').balancer
        balancer.reset(runs)
        return balancer
    batch, runs, h = make(3), 3, scenario.sample_period
    lin = batch.linearization
    singles = [make(1) for _ in range(runs)]
    estimate = None
    sent = np.zeros((runs, batch.delay))
    for k in range(40):
        t = 0.5 + k * h   # within the hip's move: the reference's input is not zero
        q = lin.q0 + rng.normal(scale=0.01, size=(runs, 3))
        effort = lin.knee_torque0 + rng.normal(scale=0.01, size=runs)
        target = batch.reference.target(trajectory.derivatives(t))
        knee = batch.knee_torque(t, q, q * 0, effort, None, target, trajectory)
        for r, single in enumerate(singles):
            alone = single.knee_torque(t, q[r:r + 1], q[r:r + 1] * 0, effort[r:r + 1], None,
                                       target, trajectory)
            assert np.array_equal(alone, knee[r:r + 1])
            single.commit(alone)

        def exogenous(at):
            d = trajectory.derivatives(at)
            return batch.ed @ np.concatenate((d[0] - lin.q0[2:], d[2]))
        measured = q[:, :2] - lin.q0[:2]
        if estimate is None:
            estimate = np.column_stack((measured, np.zeros((runs, 2))))
        else:
            predicted = (estimate @ batch.ad.T + np.outer(effort - lin.knee_torque0, batch.bd)
                         + exogenous(t - h))
            estimate = predicted + (measured - predicted[:, :2]) @ batch.kalman_gain.T
        ahead = estimate
        for j in range(batch.delay):
            ahead = ahead @ batch.ad.T + np.outer(sent[:, j], batch.bd) + exogenous(t + j * h)
        later = batch.reference.target(trajectory.derivatives(t + batch.delay * h))
        error = ahead - np.concatenate((later.q12, later.dq12))
        expected = lin.knee_torque0 + later.knee_torque - error @ batch.gain - \
            batch.integral_gain * (batch.integrator - h * (estimate[:, 0] - target.q12[0]))
        assert np.allclose(batch.estimate, estimate, rtol=0, atol=1e-12)
        assert np.allclose(knee, expected, rtol=1e-12, atol=1e-12), (k, knee, expected)
        batch.commit(knee)
        sent = np.column_stack((sent[:, 1:], knee - lin.knee_torque0))


def test_lqr_takes_the_papers_gain_as_given():
    """controller.lqr_gain: Γ2 = G2(q0) + Γ2δ* - K e with that K, no integral action."""
    from fwfr_takeoff.core.sim.scenario import ScenarioError, load_scenario
    paper_k = [-0.5463, -0.0298, -0.007, 0.0755]
    scenario = load_scenario('paper_experiment', {'controller.lqr_gain': paper_k})
    balancer = scenario.make_controller('lqr').balancer
    balancer.reset(1)
    assert np.array_equal(balancer.gain, paper_k) and not balancer.integral
    target = scenario.leg_reference.target(scenario.trajectory.derivatives(0.3))
    q = (scenario.q0 + np.radians([1.0, -2.0, 0.5]))[None, :]
    dq = np.array([[0.1, -0.2, 0.3]])
    knee = balancer.knee_torque(0.3, q, dq, None, None, target, scenario.trajectory)[0]
    error = np.concatenate((q[0, :2] - scenario.q0[:2] - target.q12, dq[0, :2] - target.dq12))
    expected = balancer.knee_torque0 + target.knee_torque - np.dot(paper_k, error)
    assert knee == pytest.approx(expected, rel=1e-12)
    with pytest.raises(ScenarioError, match='controller.lqr_gain.*needs 0 or 4 or 5'):
        load_scenario('paper_experiment', {'controller.lqr_gain': [1.0, 2.0]})


def test_linear_helpers_agree_with_scipy():
    """The numpy matrix exponential and Riccati solver (no scipy at start-up) are scipy's."""
    import scipy.linalg
    from fwfr_takeoff.core.control.linear import expm, solve_discrete_riccati
    from fwfr_takeoff.core.sim.scenario import load_scenario
    rng = np.random.default_rng(5)
    for scale in (1e-3, 1.0, 30.0):
        a = rng.normal(size=(6, 6)) * scale
        assert np.allclose(expm(a), scipy.linalg.expm(a), rtol=1e-12, atol=1e-14)
    for scenario_name, profile in (('paper_sim', 'prototype'), ('paper_experiment', None)):
        scenario = load_scenario(scenario_name, profile=profile)
        lqg = scenario.make_controller('lqg').balancer
        observer = scenario.make_observer()
        measured = np.zeros((6, 2))   # the momentum observer's: y = x0, ÿ + b = x2 + x5
        measured[0, 0] = measured[2, 1] = measured[5, 1] = 1.0
        designs = [(lqg.ad, lqg.bd[:, None], np.eye(4), np.eye(1)),
                   (observer.ad.T, measured, np.diag([1e-9, 1e-9, 1e-9, 1e-9, 2e-2, 2e-9]),
                    np.diag([1e-12, 1e-8]))]
        for a, b, q, r in designs:
            mine = solve_discrete_riccati(a, b, q, r)
            theirs = scipy.linalg.solve_discrete_are(a, b, q, r)
            assert np.allclose(mine, theirs, rtol=1e-8, atol=1e-12 * np.abs(theirs).max())
