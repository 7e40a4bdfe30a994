"""Bezier trajectories: exact derivatives, clamping, encodings, blends."""
import math

import numpy as np
import pytest

from fwfr_takeoff.core.control.bezier import (BezierSegment, PiecewiseBezier, TrajectoryError,
                                              blend_to_goal, quintic_hermite, rest_to_rest,
                                              lowest_peak_phases, sine_sum, sinusoid,
                                              waypoint_moves)

pytestmark = pytest.mark.unit


@pytest.mark.parametrize('degree', [1, 3, 5, 7, 9, 12])
def test_derivatives_match_finite_differences(degree, rng):
    seg = BezierSegment(0.3, 1.7, rng.normal(size=(2, degree + 1)))
    h = 1e-5
    for t in rng.uniform(0.31, 1.99, 5):
        for order in range(4):
            fd = (seg.evaluate(t + h, order) - seg.evaluate(t - h, order)) / (2 * h)
            scale = max(1.0, np.abs(seg.evaluate(t, order + 1)).max())
            assert np.allclose(seg.evaluate(t, order + 1), fd, atol=1e-6 * scale)


def test_clamped_outside_and_reference(rng):
    seg = BezierSegment(1.0, 2.0, rng.normal(size=(1, 6)))
    assert np.allclose(seg.evaluate(0.0), seg.control_points[:, 0])
    assert np.allclose(seg.evaluate(5.0), seg.control_points[:, -1])
    assert np.allclose(seg.evaluate(5.0, 1), 0) and np.allclose(seg.evaluate(-1, 2), 0)
    p, v, a = seg.reference(1.7)
    assert np.allclose([p, v, a], [seg.evaluate(1.7, k) for k in range(3)], atol=1e-12)


def test_rest_to_rest_ends_at_rest():
    seg = rest_to_rest(0.5, 2.0, [0.0, 1.0], [1.0, -1.0], degree=7)
    for t in (0.5, 2.5):
        for order in (1, 2, 3):
            assert np.allclose(seg.evaluate(t, order), 0, atol=1e-9)
    assert np.allclose(seg.evaluate(2.5), [1.0, -1.0])
    with pytest.raises(TrajectoryError):
        rest_to_rest(0, 1, [0], [1], degree=6)


def test_quintic_hermite_matches_boundary_states():
    seg = quintic_hermite(1.0, 0.5, [1.0], [2.0], [3.0], [4.0], [5.0], [6.0])
    assert np.allclose([seg.evaluate(1.0, k)[0] for k in range(3)], [1, 2, 3])
    assert np.allclose([seg.evaluate(1.5, k)[0] for k in range(3)], [4, 5, 6])


def test_piecewise_holds_and_flat_roundtrip():
    traj = waypoint_moves([0.5, 2.5, 4.5], np.radians([[-37.8], [-17.8], [-37.8]]))
    assert np.allclose(traj.evaluate(0.0), math.radians(-37.8))
    assert np.allclose(traj.evaluate(2.5), math.radians(-17.8))
    assert np.allclose(traj.evaluate(9.0), math.radians(-37.8))
    again = PiecewiseBezier.from_flat(traj.to_flat())
    for t in np.linspace(0, 5, 37):
        assert np.array_equal(again.evaluate(t, 1), traj.evaluate(t, 1))
    with pytest.raises(TrajectoryError, match='truncated'):
        PiecewiseBezier.from_flat(traj.to_flat()[:-3])
    with pytest.raises(TrajectoryError, match='trailing'):
        PiecewiseBezier.from_flat(traj.to_flat() + [1.0])


def test_sinusoid_is_a_smooth_windowed_sine():
    traj = sinusoid([0.0], [0.35], 1.0, 2.0)
    for t in np.linspace(0.55, 1.45, 11):   # full amplitude between the envelope ramps
        assert traj.evaluate(t)[0] == pytest.approx(0.35 * math.sin(2 * math.pi * t), abs=1e-4)
    for t in (0.0, 2.0):
        assert np.allclose([traj.evaluate(t, k)[0] for k in range(3)], 0, atol=1e-9)
    knots = [seg.start for seg in traj.segments[1:]]
    for t in knots:   # continuous up to the acceleration at every knot
        for order in range(3):
            assert traj.segment_at(t - 1e-12).evaluate(t, order) == pytest.approx(
                traj.segment_at(t).evaluate(t, order), abs=1e-8)


def test_sine_sum_is_the_windowed_sum_of_its_sines():
    """Between the ramps the pieces are the sum (within 1e-4 rad); at rest at both ends."""
    frequencies, amplitude = [0.5, 1.3, 2.2], 0.07
    phases = lowest_peak_phases(frequencies, 6.0)
    assert set(phases) <= {0.0, math.pi}
    traj = sine_sum([0.2], [[amplitude]] * 3, frequencies, 6.0, phases)
    for t in np.linspace(1.05, 4.95, 23):
        exact = 0.2 + sum(amplitude * math.sin(2 * math.pi * f * t + p)
                          for f, p in zip(frequencies, phases))
        assert traj.evaluate(t)[0] == pytest.approx(exact, abs=1e-4)
    for t in (0.0, 6.0):
        assert traj.evaluate(t)[0] == pytest.approx(0.2, abs=1e-12)
        assert np.allclose([traj.evaluate(t, k)[0] for k in (1, 2)], 0, atol=1e-9)
    with pytest.raises(TrajectoryError, match='as many rows'):
        sine_sum([0.0], [[0.1]], [1.0, 2.0], 3.0, [0.0, 0.0])
    with pytest.raises(TrajectoryError, match='one period'):
        sine_sum([0.0], [[0.1]], [0.2], 3.0, [0.0])
    with pytest.raises(TrajectoryError, match='1 to 12'):
        lowest_peak_phases(np.arange(1.0, 14.0), 3.0)


def test_blend_to_goal_is_smooth():
    traj = waypoint_moves([0.0, 2.0], [[0.0], [1.0]])
    blended = blend_to_goal(traj, 1.0, [2.0], 1.5)
    for order in range(3):
        assert blended.evaluate(1.0, order) == pytest.approx(traj.evaluate(1.0, order), abs=1e-9)
    assert blended.evaluate(2.5)[0] == pytest.approx(2.0)
    assert blended.evaluate(2.5, 1)[0] == pytest.approx(0.0, abs=1e-9)
