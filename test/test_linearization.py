"""The numbers of PAPER-NOTES.md, the equilibrium solver and the flat output."""
import math

import numpy as np
import pytest

from fwfr_takeoff.core.dynamics.linearization import (EquilibriumError, balanced_knee_angles,
                                                      linearize_leg, passive_joint_residual,
                                                      solve_knee_equilibrium)
from fwfr_takeoff.core.control.observer import controller_gains, observer_gains

pytestmark = pytest.mark.unit

PAPER_POINT = np.radians([110.0, -32.5, -37.8])
HANGING = np.radians([-90.0, 0.0, 0.0])


# The expected numbers are PAPER-NOTES.md's (a point-mass calculation of its own), to the
# digits it gives: the tolerances are half a unit of their last digit.


def test_paper_point_numbers(prototype):
    lin = linearize_leg(prototype, PAPER_POINT)
    assert np.allclose(lin.mass, [[0.0047003, 0.0029738], [0.0029738, 0.0024369]], atol=5e-8)
    assert np.allclose(lin.stiffness, [[-0.238493, -0.092266], [-0.092266, -0.092266]],
                       atol=5e-7)
    assert np.allclose(prototype.gravity_vector(PAPER_POINT), [-0.005035, 0.048187, 0.033988],
                       atol=5e-7)
    assert lin.k0 == pytest.approx(-0.0094757, abs=5e-8)


def test_hanging_point_numbers(prototype):
    lin = linearize_leg(prototype, HANGING)
    assert np.allclose(lin.mass, [[0.005541, 0.003512], [0.003512, 0.002673]], atol=5e-7)
    assert np.allclose(lin.stiffness, [[0.26539, 0.109779], [0.109779, 0.109779]], atol=5e-6)
    assert np.allclose(prototype.gravity_vector(HANGING), 0, atol=1e-15)
    assert lin.k0 == pytest.approx(0.0076453, abs=5e-8)


def test_paper_point_is_not_an_equilibrium_and_solver_finds_one(prototype):
    assert passive_joint_residual(prototype, PAPER_POINT) == pytest.approx(-5.035e-3, abs=1e-6)
    q0 = solve_knee_equilibrium(prototype, math.radians(110), [math.radians(-37.8)],
                                math.radians(-32.5))
    assert math.degrees(q0[1]) == pytest.approx(-35.674, abs=5e-4)
    assert abs(passive_joint_residual(prototype, q0)) < 1e-15


def test_no_equilibrium_nearby_is_reported(prototype):
    with pytest.raises(EquilibriumError, match='no equilibrium'):
        solve_knee_equilibrium(prototype, math.radians(10), [0.0], 0.0)


@pytest.mark.parametrize('point', [PAPER_POINT, HANGING])
def test_inverse_k0_is_first_markov_parameter(prototype, point):
    lin = linearize_leg(prototype, point)
    markov = (lin.c @ np.linalg.matrix_power(lin.a, 3) @ lin.b)[0, 0]
    assert 1.0 / lin.k0 == pytest.approx(markov, rel=1e-12)
    for k in range(3):   # relative degree 4: the earlier Markov parameters vanish
        assert abs((lin.c @ np.linalg.matrix_power(lin.a, k) @ lin.b)[0, 0]) < 1e-12


def test_flat_output_second_derivative_is_gravity_row(prototype):
    lin = linearize_leg(prototype, HANGING)
    x = np.array([0.01, -0.02, 0.0, 0.0])
    ddy = (lin.c @ lin.a @ lin.a @ x)[0]
    assert ddy == pytest.approx(-(lin.stiffness[0] @ x[:2]), rel=1e-12)


def test_paper_gains():
    assert np.allclose(observer_gains(1, 40, 40), [200, 1.6e4, 6.4e5, 1.28e7, 1.024e8])
    assert np.allclose(controller_gains(1, 25), [100, 3750, 62500, 390625])


def test_the_exact_balance_zeroes_the_passive_joint_along_the_inverted_hip_move(prototype):
    """The knee angle of the leg at rest under each hip posture of paper_sim's 20° move."""
    theta1 = math.radians(110.0)
    hips = np.radians(np.linspace(-37.8, -17.8, 21))[:, None]
    guess = np.full(21, math.radians(-35.7))
    theta2 = balanced_knee_angles(prototype, theta1, hips, guess)
    postures = np.column_stack((np.full(21, theta1), theta2, hips[:, 0]))
    assert np.abs(prototype.gravity_vector(postures)[:, 0]).max() < 1e-15
    for hip, knee in zip(hips[::5, 0], theta2[::5]):   # the bisection of the operating point
        exact = solve_knee_equilibrium(prototype, theta1, [hip], -0.6)
        assert knee == pytest.approx(exact[1], abs=1e-12)
    # the linearized balance drifts from it along the move: that is why metrics solve it
    slope = np.diff(theta2) / np.diff(hips[:, 0])
    assert np.ptp(slope) > 0.01 * np.abs(slope).mean()


def test_a_balance_that_does_not_exist_is_said(prototype):
    with pytest.raises(EquilibriumError, match='did not converge'):
        balanced_knee_angles(prototype, math.radians(110.0), np.radians([[170.0]]), [0.0])
