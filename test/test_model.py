"""Dynamics invariants of the chain model, checked against an independent formulation."""
import numpy as np
import pytest

from fwfr_takeoff.core.control.pfl import PartialFeedbackLinearization
from fwfr_takeoff.core.dynamics.model import ChainModel, ModelError, rk4_step
from fwfr_takeoff.core.dynamics.verification import JacobianChain

pytestmark = pytest.mark.unit


def test_mass_matrix_symmetric_positive_definite(chain, rng):
    for _ in range(50):
        m = chain.mass_matrix(rng.uniform(-np.pi, np.pi, chain.n))
        assert np.allclose(m, m.T, atol=1e-15)
        assert np.linalg.eigvalsh(m).min() > 0


def test_mdot_minus_2c_is_skew_symmetric(chain, rng):
    eps = 1e-6
    for _ in range(20):
        q, dq = rng.uniform(-np.pi, np.pi, chain.n), rng.normal(size=chain.n)
        m_dot = (chain.mass_matrix(q + eps * dq) - chain.mass_matrix(q - eps * dq)) / (2 * eps)
        skew = m_dot - 2 * chain.coriolis_matrix(q, dq)
        assert np.abs(skew + skew.T).max() < 1e-8


def test_terms_match_independent_jacobian_formulation(chain, rng):
    other = JacobianChain(chain.masses, chain.lengths, chain.gravity)
    for _ in range(20):
        q, dq = rng.uniform(-np.pi, np.pi, chain.n), rng.normal(size=chain.n)
        m, cdq, g = other.terms(q, dq)
        assert np.allclose(chain.mass_matrix(q), m, rtol=0, atol=1e-14)
        assert np.allclose(chain.coriolis_matrix(q, dq) @ dq, cdq, rtol=0, atol=1e-13)
        assert np.allclose(chain.gravity_vector(q), g, rtol=0, atol=1e-13)
        tau = rng.normal(size=chain.n - 1) * 0.1
        assert np.allclose(chain.forward_dynamics(q, dq, tau), other.accelerations(q, dq, tau),
                           rtol=1e-10, atol=1e-9)


def test_gravity_is_gradient_of_potential(chain, rng):
    q = rng.uniform(-np.pi, np.pi, chain.n)
    eps = 1e-6
    grad = [(chain.potential_energy(q + eps * e) - chain.potential_energy(q - eps * e)) / (2 * eps)
            for e in np.eye(chain.n)]
    assert np.allclose(chain.gravity_vector(q), grad, atol=1e-9)
    jac = np.array([(chain.gravity_vector(q + eps * e) - chain.gravity_vector(q - eps * e))
                    / (2 * eps) for e in np.eye(chain.n)]).T
    assert np.allclose(chain.gravity_jacobian(q), jac, atol=1e-8)


def test_energy_conserved_without_input(chain, rng):
    q, dq = rng.uniform(-1, 1, chain.n), rng.normal(size=chain.n)
    e0 = chain.total_energy(q, dq)
    zero = np.zeros(chain.n - 1)
    for _ in range(2000):   # 2 s at 1 ms
        q, dq = rk4_step(chain, q, dq, zero, 1e-3, 4)
    assert abs(chain.total_energy(q, dq) - e0) <= 1e-8 * abs(e0)


def test_batched_dynamics_equal_single(chain, rng):
    q = rng.normal(size=(4, chain.n))
    dq = rng.normal(size=(4, chain.n))
    tau = rng.normal(size=(4, chain.n - 1))
    batch = chain.forward_dynamics(q, dq, tau)
    for k in range(4):   # the compiled kernels compute each run on its own: bit for bit
        assert np.array_equal(batch[k], chain.forward_dynamics(q[k], dq[k], tau[k]))
    qb, dqb = rk4_step(chain, q, dq, tau, 0.002, 2)
    q1, dq1 = rk4_step(chain, q[1], dq[1], tau[1], 0.002, 2)
    assert np.array_equal(qb[1], q1) and np.array_equal(dqb[1], dq1)


def test_feedback_linearization_imposes_the_actuated_accelerations(rigid, rng):
    """The compiled tracking torques against the compiled and the independent forward ones."""
    chain, other = ChainModel(**rigid), JacobianChain(**rigid)
    pfl = PartialFeedbackLinearization(chain, 15.0)
    pfl.reset(5)
    q, dq = rng.uniform(-np.pi, np.pi, (5, chain.n)), rng.normal(size=(5, chain.n))
    knee, reference = rng.normal(size=5) * 0.05, rng.normal(size=(3, chain.n - 2))
    limits = np.full(chain.n - 1, 1e3)
    commanded, limited = pfl.track(q, dq, knee, reference, limits)
    wanted = reference[2] - 30.0 * (dq[:, 2:] - reference[1]) - 225.0 * (q[:, 2:] - reference[0])
    assert np.array_equal(commanded, limited) and np.array_equal(commanded[:, 0], knee)
    assert np.allclose(chain.forward_dynamics(q, dq, commanded)[:, 2:], wanted, atol=1e-8)
    for r in range(5):
        got = other.accelerations(q[r], dq[r], commanded[r])[2:]
        assert np.allclose(got, wanted[r], atol=1e-7), (got, wanted[r])
        alone = PartialFeedbackLinearization(chain, 15.0)
        alone.reset(1)
        assert np.array_equal(alone.track(q[r:r + 1], dq[r:r + 1], knee[r:r + 1], reference,
                                          limits)[0][0], commanded[r])


def test_feedback_linearization_nets_the_torque_through_the_actuators_it_is_told(rigid, rng):
    """Given the hip's gain and friction, the plant that has them moves as v says."""
    n = len(rigid['masses'])
    gain, viscous, coulomb = rng.uniform(0.8, 1.2, n - 2), rng.uniform(1e-4, 1e-3, n - 2), \
        rng.uniform(1e-4, 1e-3, n - 2)
    plant = ChainModel(**rigid, torque_gain=np.concatenate(([1.0], gain)),
                       viscous_friction=np.concatenate(([0.0], viscous)),
                       coulomb_friction=np.concatenate(([0.0], coulomb)))
    pfl = PartialFeedbackLinearization(ChainModel(**rigid), 15.0, torque_gain=gain,
                                       viscous_friction=viscous, coulomb_friction=coulomb)
    pfl.reset(5)
    q, dq = rng.uniform(-np.pi, np.pi, (5, n)), rng.normal(size=(5, n))
    knee, reference = rng.normal(size=5) * 0.05, rng.normal(size=(3, n - 2))
    dq[:, 2:] = np.abs(dq[:, 2:]) * np.sign(reference[1])   # moving the way the reference does
    commanded, limited = pfl.track(q, dq, knee, reference, np.full(n - 1, 1e3))
    wanted = reference[2] - 30.0 * (dq[:, 2:] - reference[1]) - 225.0 * (q[:, 2:] - reference[0])
    assert np.array_equal(commanded, limited)
    assert np.allclose(plant.forward_dynamics(q, dq, commanded)[:, 2:], wanted, atol=1e-8)
    # and without being told, the same plant does not (the defaults change nothing)
    ideal = PartialFeedbackLinearization(ChainModel(**rigid), 15.0)
    ideal.reset(5)
    plain = ideal.track(q, dq, knee, reference, np.full(n - 1, 1e3))[0]
    assert not np.allclose(plant.forward_dynamics(q, dq, plain)[:, 2:], wanted, atol=1e-3)
    # the limit is the command's: a command beyond it is clipped after the compensation
    tight = np.concatenate(([1e3], np.abs(commanded[0, 1:]) / 2))
    pfl.reset(5)
    assert np.allclose(np.abs(pfl.track(q, dq, knee, reference, tight)[1][0, 1:]), tight[1:])


def test_kinematics(prototype):
    q = np.radians([90.0, 0.0, 0.0])
    assert np.allclose(prototype.tip_position(q), [0.0, 0.358], atol=1e-15)
    assert np.allclose(prototype.potential_energy(q),
                       9.81 * (0.158 * 0.075 + 0.025 * 0.2 + 0.0285 * 0.358))


@pytest.mark.parametrize('masses, lengths, gravity, message', [
    ([0.1, 0.1], [0.1, 0.1], 9.81, 'n >= 3'),
    ([0.1, -0.1, 0.1], [0.1, 0.1, 0.1], 9.81, 'model.masses'),
    ([0.1, 0.1, 0.1], [0.1, 0.0, 0.1], 9.81, 'model.lengths'),
    ([0.1, float('nan'), 0.1], [0.1, 0.1, 0.1], 9.81, 'model.masses'),
    ([0.1, 0.1, 0.1], [0.1, 0.1], 9.81, 'entries'),
    ([0.1, 0.1, 0.1], [0.1, 0.1, 0.1], 0.0, 'gravity'),
])
def test_bad_models_are_refused(masses, lengths, gravity, message):
    with pytest.raises(ModelError, match=message):
        ChainModel(masses, lengths, gravity)


@pytest.fixture
def rigid(rng):
    """Return a 4-link chain with centres of mass off the tips and the axes, and inertias."""
    lengths = np.array([0.075, 0.125, 0.158, 0.06])
    return dict(masses=[0.158, 0.025, 0.0285, 0.012], lengths=lengths,
                com_along=lengths * rng.uniform(0.3, 0.9, 4),
                com_across=rng.uniform(-0.01, 0.01, 4),
                inertia=rng.uniform(1e-6, 5e-5, 4))


def test_rigid_links_match_independent_formulation(rigid, rng):
    chain, other = ChainModel(**rigid), JacobianChain(**rigid)
    for _ in range(20):
        q, dq = rng.uniform(-np.pi, np.pi, chain.n), rng.normal(size=chain.n)
        m, cdq, g = other.terms(q, dq)
        assert np.allclose(chain.mass_matrix(q), m, rtol=0, atol=1e-14)
        assert np.allclose(chain.coriolis_forces(q, dq), cdq, rtol=0, atol=1e-13)
        assert np.allclose(chain.coriolis_matrix(q, dq) @ dq, cdq, rtol=0, atol=1e-13)
        assert np.allclose(chain.gravity_vector(q), g, rtol=0, atol=1e-13)
        tau = rng.normal(size=chain.n - 1) * 0.01
        assert np.allclose(chain.forward_dynamics(q, dq, tau), other.accelerations(q, dq, tau),
                           rtol=1e-10, atol=1e-8)


def test_rigid_links_invariants(rigid, rng):
    chain = ChainModel(**rigid)
    eps = 1e-6
    q, dq = rng.uniform(-np.pi, np.pi, chain.n), rng.normal(size=chain.n)
    m_dot = (chain.mass_matrix(q + eps * dq) - chain.mass_matrix(q - eps * dq)) / (2 * eps)
    skew = m_dot - 2 * chain.coriolis_matrix(q, dq)
    assert np.abs(skew + skew.T).max() < 1e-8
    grad = [(chain.potential_energy(q + eps * e) - chain.potential_energy(q - eps * e)) / (2 * eps)
            for e in np.eye(chain.n)]
    assert np.allclose(chain.gravity_vector(q), grad, atol=1e-9)
    dq = 0.3 * dq   # slow enough for RK4 at 0.25 ms to conserve energy to 1e-8
    e0 = chain.total_energy(q, dq)
    for _ in range(1000):
        q, dq = rk4_step(chain, q, dq, np.zeros(chain.n - 1), 1e-3, 4)
    assert abs(chain.total_energy(q, dq) - e0) <= 1e-8 * abs(e0)


def test_point_masses_are_the_default_rigid_model(chain, rng):
    explicit = ChainModel(chain.masses, chain.lengths, com_along=chain.lengths,
                          com_across=np.zeros(chain.n), inertia=np.zeros(chain.n))
    assert chain.point_masses and explicit.point_masses
    q, dq = rng.uniform(-np.pi, np.pi, chain.n), rng.normal(size=chain.n)
    tau = rng.normal(size=chain.n - 1)
    assert np.array_equal(chain.forward_dynamics(q, dq, tau),
                          explicit.forward_dynamics(q, dq, tau))


def test_batched_parameters_give_one_chain_per_run(rng):
    masses = np.array([[0.158, 0.025, 0.0285], [0.17, 0.02, 0.03]])
    lengths = np.array([[0.075, 0.125, 0.158], [0.08, 0.12, 0.15]])
    batch = ChainModel(masses, lengths)
    q, dq = rng.normal(size=(2, 3)), rng.normal(size=(2, 3))
    tau = rng.normal(size=(2, 2))
    accelerations = batch.forward_dynamics(q, dq, tau)
    for r in range(2):
        single = ChainModel(masses[r], lengths[r])
        assert np.allclose(accelerations[r], single.forward_dynamics(q[r], dq[r], tau[r]),
                           rtol=1e-13, atol=1e-12)


def test_joint_friction_dissipates_what_it_should(rigid, rng):
    """Without torques, the energy lost equals ∫ (b q̇² + c |q̇|) dt over the actuated joints."""
    viscous, coulomb = np.array([2e-4, 1e-4, 5e-5]), np.array([3e-4, 2e-4, 1e-4])
    chain = ChainModel(**rigid, viscous_friction=viscous, coulomb_friction=coulomb)
    q, dq = rng.uniform(-1, 1, chain.n), rng.normal(size=chain.n) * 3
    e0, lost, h = chain.total_energy(q, dq), 0.0, 1e-4
    zero = np.zeros(chain.n - 1)
    for _ in range(2000):   # 0.2 s; the trapezoid of the loss over each step
        before = viscous * dq[1:] ** 2 + coulomb * np.abs(dq[1:])
        q, dq = rk4_step(chain, q, dq, zero, h)
        lost += 0.5 * h * np.sum(before + viscous * dq[1:] ** 2 + coulomb * np.abs(dq[1:]))
    assert lost > 0.01 * e0 if e0 > 0 else lost > 0
    assert chain.total_energy(q, dq) == pytest.approx(e0 - lost, abs=2e-3 * lost)


def test_torque_gain_scales_the_torque_and_defaults_change_nothing(rigid, rng):
    gain = np.array([1.2, 0.8, 1.05])
    q, dq = rng.uniform(-1, 1, (5, 4)), rng.normal(size=(5, 4))
    torque = rng.normal(size=(5, 3)) * 0.02
    scaled = ChainModel(**rigid, torque_gain=gain)
    plain = ChainModel(**rigid)
    np.testing.assert_allclose(scaled.forward_dynamics(q, dq, torque),
                               plain.forward_dynamics(q, dq, gain * torque), rtol=1e-12)
    explicit = ChainModel(**rigid, torque_gain=np.ones(3), viscous_friction=np.zeros(3),
                          coulomb_friction=np.zeros(3))
    for a, b in zip(rk4_step(explicit, q, dq, torque, 0.002, 2),
                    rk4_step(plain, q, dq, torque, 0.002, 2)):
        assert np.array_equal(a, b)


@pytest.mark.parametrize('key, value, message', [
    ('torque_gain', [1.0, 0.0, 1.0], 'torque_gain must be > 0'),
    ('viscous_friction', [1e-3, -1e-3, 0.0], 'viscous_friction must be >= 0'),
    ('coulomb_friction', [1e-3, 0.0], 'actuated joints'),
])
def test_bad_joint_friction_is_refused(rigid, key, value, message):
    with pytest.raises(ModelError, match=message):
        ChainModel(**rigid, **{key: value})
