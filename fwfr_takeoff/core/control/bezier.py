"""
Bezier trajectories with exact derivatives, and piecewise Bezier references.

A segment is a Bezier curve in normalized time s = (t - start) / duration ∈ [0, 1] with one
row of control points per joint (rad). Its k-th time derivative is the Bezier curve of the
k-th forward differences of the control points, scaled by d!/(d-k)! / duration^k. Outside
its interval a segment is clamped: it holds its end value with zero derivatives.

The flat encoding (`PiecewiseBezier.to_flat` / `from_flat`) is the payload of the
/fwfr/trajectory topic, so that every node evaluates exactly the same polynomial.
"""
from __future__ import annotations

import bisect
import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from ..kernels import kernels


class TrajectoryError(ValueError):
    """Raised for an ill-formed trajectory definition."""


MAX_ORDER = 4


@dataclass(frozen=True)
class BezierSegment:
    """Bezier segment: start (s), duration (s) > 0, control_points (joints, degree+1) in rad."""

    start: float
    duration: float
    control_points: np.ndarray
    _tables: np.ndarray = field(init=False, repr=False, compare=False)
    _binomials: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        points = np.atleast_2d(np.asarray(self.control_points, dtype=float))
        if not (math.isfinite(self.start) and math.isfinite(self.duration) and self.duration > 0):
            raise TrajectoryError(
                f'a Bezier segment needs a finite start and a duration > 0, got '
                f'start={self.start}, duration={self.duration}')
        if not np.all(np.isfinite(points)):
            raise TrajectoryError('Bezier control points must be finite')
        object.__setattr__(self, 'control_points', points)
        # Every derivative up to MAX_ORDER as a curve of the segment's own degree (the
        # scaled forward differences, degree-elevated back to d), so that one Bernstein basis
        # per sample gives position, velocity and acceleration in a single product.
        degree = points.shape[1] - 1
        tables = np.zeros((MAX_ORDER + 1,) + points.shape)
        for order in range(min(degree, MAX_ORDER) + 1):
            scale = math.perm(degree, order) / self.duration ** order
            curve = np.diff(points, n=order, axis=1) * scale
            for m in range(degree - order, degree):
                i = np.arange(1, m + 1) / (m + 1)
                curve = np.column_stack((curve[:, :1], i * curve[:, :-1] + (1 - i) * curve[:, 1:],
                                         curve[:, -1:]))
            tables[order] = curve
        object.__setattr__(self, '_tables', tables)
        binomials = np.array([math.comb(degree, i) for i in range(degree + 1)], dtype=float)
        object.__setattr__(self, '_binomials', binomials)

    @property
    def degree(self) -> int:
        return self.control_points.shape[1] - 1

    @property
    def end(self) -> float:
        return self.start + self.duration

    def evaluate(self, t: float, order: int = 0) -> np.ndarray:
        """Evaluate the order-th time derivative (rad/s^order) at t, clamped outside."""
        if not 0 <= order <= MAX_ORDER:
            raise TrajectoryError(f'derivatives are provided for orders 0..{MAX_ORDER}')
        return self.derivatives(t)[order]

    def reference(self, t: float):
        """(q*, q̇*, q̈*) at t in one evaluation."""
        values = self.derivatives(t)
        return values[0], values[1], values[2]

    def derivatives(self, t: float) -> np.ndarray:
        """
        Evaluate every derivative of orders 0..MAX_ORDER at t: (MAX_ORDER + 1, joints).

        The controller's reference at every sample, compiled (control/compiled.py): as
        numpy calls on a basis of eight entries it cost more than the rest of the cascade.
        """
        values = np.empty(self._tables.shape[:2])
        kernels().bezier_derivatives(self._tables, self._binomials, self.start,
                                     self.duration, float(t), values)
        return values


def rest_to_rest(start: float, duration: float, q_from, q_to, degree: int = 7) -> BezierSegment:
    """
    Move from q_from to q_to (rad) with zero derivatives up to order (degree-1)/2 at both ends.

    degree must be odd; degree 7 gives zero velocity, acceleration and jerk at the ends.
    """
    if degree < 1 or degree % 2 == 0:
        raise TrajectoryError(f'a rest-to-rest Bezier needs an odd degree, got {degree}')
    q_from = np.atleast_1d(np.asarray(q_from, dtype=float))
    q_to = np.atleast_1d(np.asarray(q_to, dtype=float))
    half = (degree + 1) // 2
    points = np.hstack((np.repeat(q_from[:, None], half, axis=1),
                        np.repeat(q_to[:, None], half, axis=1)))
    return BezierSegment(start, duration, points)


def quintic_hermite(start: float, duration: float, p0, v0, a0, p1, v1, a1) -> BezierSegment:
    """Quintic segment matching position, velocity and acceleration at both ends."""
    p0, v0, a0, p1, v1, a1 = (np.atleast_1d(np.asarray(x, dtype=float))
                              for x in (p0, v0, a0, p1, v1, a1))
    h = duration
    points = np.stack((p0, p0 + v0 * h / 5.0, p0 + 2.0 * v0 * h / 5.0 + a0 * h * h / 20.0,
                       p1 - 2.0 * v1 * h / 5.0 + a1 * h * h / 20.0, p1 - v1 * h / 5.0, p1), axis=1)
    return BezierSegment(start, duration, points)


class PiecewiseBezier:
    """
    A sequence of non-overlapping Bezier segments for the same joints.

    Before the first segment the reference holds the first segment's start value; in gaps
    and after the last segment it holds the previous segment's end value.
    """

    def __init__(self, segments):
        segments = sorted(segments, key=lambda seg: seg.start)
        if not segments:
            raise TrajectoryError('a trajectory needs at least one segment')
        joints = segments[0].control_points.shape[0]
        for earlier, later in zip(segments[:-1], segments[1:]):
            if later.start < earlier.end - 1e-12:
                raise TrajectoryError(
                    f'Bezier segments overlap: one ends at {earlier.end} s, the next starts at '
                    f'{later.start} s')
        if any(seg.control_points.shape[0] != joints for seg in segments):
            raise TrajectoryError('all Bezier segments must have the same number of joints')
        self.segments = tuple(segments)
        self._starts = [seg.start for seg in segments]
        self._recent: dict = {}   # t -> derivatives(t), the last few times asked for

    @property
    def joints(self) -> int:
        return self.segments[0].control_points.shape[0]

    @property
    def end(self) -> float:
        return self.segments[-1].end

    def segment_at(self, t: float) -> BezierSegment:
        index = bisect.bisect_right(self._starts, t) - 1
        return self.segments[max(index, 0)]

    def evaluate(self, t: float, order: int = 0) -> np.ndarray:
        """order-th time derivative of the reference at t (rad/s^order)."""
        return self.segment_at(t).evaluate(t, order)

    def reference(self, t: float):
        """(q*, q̇*, q̈*) at t."""
        return self.segment_at(t).reference(t)

    _RECENT = 8

    def derivatives(self, t: float) -> np.ndarray:
        """
        Evaluate the derivatives of orders 0..MAX_ORDER at t: (MAX_ORDER + 1, joints).

        A sample asks for a few neighbouring times, most of them asked already by the
        sample before (the cascade at t, the LQG's prediction at t - h and t + delay*h), so
        the last few answers are kept; they are read-only arrays, the same values again.
        """
        values = self._recent.get(t)
        if values is None:
            if len(self._recent) >= self._RECENT:
                self._recent.clear()
            values = self.segment_at(t).derivatives(t)
            values.flags.writeable = False
            self._recent[t] = values
        return values

    def to_flat(self) -> list:
        """[joints, segments, then per segment: start, duration, degree, points row-major]."""
        flat = [float(self.joints), float(len(self.segments))]
        for seg in self.segments:
            flat += [seg.start, seg.duration, float(seg.degree)]
            flat += seg.control_points.reshape(-1).tolist()
        return flat

    @classmethod
    def from_flat(cls, flat) -> 'PiecewiseBezier':
        flat = [float(x) for x in flat]
        try:
            joints, count = int(flat[0]), int(flat[1])
            pos, segments = 2, []
            for _ in range(count):
                start, duration, degree = flat[pos], flat[pos + 1], int(flat[pos + 2])
                size = joints * (degree + 1)
                points = np.array(flat[pos + 3:pos + 3 + size]).reshape(joints, degree + 1)
                if points.size != size:
                    raise IndexError
                segments.append(BezierSegment(start, duration, points))
                pos += 3 + size
        except (IndexError, ValueError) as exc:
            raise TrajectoryError(f'truncated or malformed trajectory array ({exc})') from None
        if pos != len(flat):
            raise TrajectoryError(f'trajectory array has {len(flat) - pos} trailing values')
        return cls(segments)


def waypoint_moves(times, waypoints, degree: int = 7) -> PiecewiseBezier:
    """Rest-to-rest moves through waypoints (rows, rad) reached at increasing times (s)."""
    waypoints = np.atleast_2d(np.asarray(waypoints, dtype=float))
    times = np.asarray(times, dtype=float)
    if times.size != waypoints.shape[0] or times.size < 2:
        raise TrajectoryError(
            f'need one time per waypoint and at least two waypoints, got {times.size} times '
            f'for {waypoints.shape[0]} waypoints')
    if np.any(np.diff(times) <= 0):
        raise TrajectoryError(f'waypoint times must increase strictly, got {times.tolist()}')
    return PiecewiseBezier([rest_to_rest(t0, t1 - t0, w0, w1, degree)
                            for t0, t1, w0, w1 in zip(times[:-1], times[1:],
                                                      waypoints[:-1], waypoints[1:])])


def sinusoid(center, amplitude, frequency: float, duration: float,
             pieces_per_period: int = 8) -> PiecewiseBezier:
    """
    Return center + e(t)·amplitude·sin(2π f t) on [0, duration], then a hold at center.

    e(t) is a raised-cosine envelope that rises from 0 to 1 over the first half period and
    falls back over the last one, so the reference starts and ends at rest with bounded
    derivatives up to the 4th. That matters: the flat output's disturbance contains the
    hip's 4th derivative, and a sine switched on at full velocity (or ramped in fast)
    makes the ADRC spend the knee's whole torque cancelling it. Quintic Hermite pieces
    (pieces_per_period per period) match position, velocity and acceleration at every
    knot. duration must be at least one period.
    """
    center = np.atleast_1d(np.asarray(center, dtype=float))
    amplitude = np.atleast_1d(np.asarray(amplitude, dtype=float))
    if frequency <= 0 or duration < 1.0 / frequency:
        raise TrajectoryError(f'sinusoid needs frequency > 0 and duration >= one period, '
                              f'got {frequency} Hz, {duration} s')
    w = 2.0 * math.pi * frequency
    ramp = 0.5 / frequency
    k = math.pi / ramp

    def raised_cosine(t):
        c, s = math.cos(k * t), math.sin(k * t)
        return 0.5 * (1 - c), 0.5 * k * s, 0.5 * k * k * c
    envelope = _window(raised_cosine, ramp, duration)

    def state(t):
        e, de, dde = envelope(t)
        sn, cs = math.sin(w * t), math.cos(w * t)
        return (center + amplitude * e * sn, amplitude * (de * sn + e * w * cs),
                amplitude * (dde * sn + 2 * de * w * cs - e * w * w * sn))
    return _hermite_pieces(state, duration, duration * frequency * pieces_per_period)


def _window(rise, ramp: float, duration: float):
    """
    Return envelope(t) -> (e, ė, ë) of a window that rises and falls with rise.

    rise(t) over [0, ramp], 1 until duration - ramp, then rise mirrored back to 0 at
    duration (rise(ramp) must be (1, 0, 0)).
    """
    def envelope(t):
        if t < ramp:
            return rise(t)
        if t > duration - ramp:
            e, de, dde = rise(duration - t)
            return e, -de, dde
        return 1.0, 0.0, 0.0
    return envelope


def _hermite_pieces(state, duration: float, pieces: float) -> PiecewiseBezier:
    """Quintic Hermite pieces through state(t) = (q, q̇, q̈) on [0, duration], ceil(pieces)."""
    knots = np.linspace(0.0, duration, max(1, int(math.ceil(pieces))) + 1)
    return PiecewiseBezier([quintic_hermite(t0, t1 - t0, *state(t0), *state(t1))
                            for t0, t1 in zip(knots[:-1], knots[1:])])


MAX_SINES = 12   # lowest_peak_phases tries every sign pattern: 2^11 of them at most


def lowest_peak_phases(frequencies, duration: float) -> np.ndarray:
    """
    Return phases 0 or π (rad) per frequency that give Σ ± sin(2π f t) its lowest peak.

    Over [0, duration], on a grid of 40 points a period of the highest frequency; every
    sign pattern is tried (the first sign is +). Phases of 0 and π keep each sine at zero
    where the envelope starts, so the reference leaves its rest with no jump in its
    acceleration (another phase would make one). The frequencies need not be harmonics,
    where Schroeder's phases lose their advantage.
    """
    frequencies = np.asarray(frequencies, dtype=float).reshape(-1)
    if not 1 <= frequencies.size <= MAX_SINES:
        raise TrajectoryError(f'a sum of sines takes 1 to {MAX_SINES} frequencies, '
                              f'got {frequencies.size}')
    t = np.linspace(0.0, duration, int(duration * frequencies.max() * 40) + 2)
    sines = np.sin(2.0 * math.pi * frequencies[:, None] * t[None, :])
    patterns = np.array(list(itertools.product((1.0, -1.0), repeat=frequencies.size - 1)))
    patterns = np.hstack((np.ones((len(patterns), 1)), patterns.reshape(len(patterns), -1)))
    peaks = np.abs(patterns @ sines).max(axis=1)
    return np.where(patterns[int(np.argmin(peaks))] > 0, 0.0, math.pi)


def sine_sum(center, amplitudes, frequencies, duration: float, phases,
             pieces_per_period: int = 8) -> PiecewiseBezier:
    """
    Return center + e(t) Σ_k a_k sin(2π f_k t + φ_k) on [0, duration], then a hold.

    As Bezier pieces of `windowed_sine_sum` (its arguments), pieces_per_period per period of
    the highest frequency.
    """
    state = windowed_sine_sum(center, amplitudes, frequencies, duration, phases)
    frequencies = np.asarray(frequencies, dtype=float).reshape(-1)
    return _hermite_pieces(state, duration, duration * frequencies.max() * pieces_per_period)


def windowed_sine_sum(center, amplitudes, frequencies, duration: float, phases):
    """
    Return state(t) -> (x, ẋ, ẍ) of center + e(t) Σ_k a_k sin(2π f_k t + φ_k), e = 0 after.

    amplitudes (m, joints), frequencies (m,) Hz, phases (m,) rad. The envelope e(t)
    rises over half a period of the lowest frequency as the quintic 10τ³ - 15τ⁴ + 6τ⁵ and
    falls back the same way at the end: its slope and curvature are zero at both ends of
    each ramp, so the reference leaves and reaches its rest with no jump in acceleration
    whatever the phases and the duration (`sinusoid`'s raised cosine needs a sine at zero
    there). duration must be at least one period of the lowest frequency.
    """
    center = np.atleast_1d(np.asarray(center, dtype=float))
    amplitudes = np.atleast_2d(np.asarray(amplitudes, dtype=float))
    frequencies = np.asarray(frequencies, dtype=float).reshape(-1)
    phases = np.asarray(phases, dtype=float).reshape(-1)
    if (not frequencies.size or np.any(frequencies <= 0)
            or duration < 1.0 / frequencies.min()):
        raise TrajectoryError(f'a sine needs frequencies > 0 and a duration of one period of '
                              f'the lowest or more, got {frequencies.tolist()} Hz, {duration} s')
    if amplitudes.shape[0] != frequencies.size or phases.size != frequencies.size:
        raise TrajectoryError(f'{frequencies.size} frequencies need as many rows of amplitudes '
                              f'and phases, got {amplitudes.shape[0]} and {phases.size}')
    w = 2.0 * math.pi * frequencies
    ramp = 0.5 / frequencies.min()

    def smoothstep(t):
        x = t / ramp
        return (x ** 3 * (10 - 15 * x + 6 * x * x), 30 * x * x * (1 - x) ** 2 / ramp,
                60 * x * (1 - x) * (1 - 2 * x) / ramp ** 2)
    envelope = _window(smoothstep, ramp, duration)

    def state(t):
        position, velocity, acceleration = center.copy(), 0.0 * center, 0.0 * center
        if not 0.0 < t < duration:
            return position, velocity, acceleration
        e, de, dde = envelope(t)
        for a, wk, phase in zip(amplitudes, w, phases):
            sn, cs = math.sin(wk * t + phase), math.cos(wk * t + phase)
            position = position + a * e * sn
            velocity = velocity + a * (de * sn + e * wk * cs)
            acceleration = acceleration + a * (dde * sn + 2 * de * wk * cs - e * wk * wk * sn)
        return position, velocity, acceleration
    return state


def hold(position) -> PiecewiseBezier:
    """Return a reference that stays at `position` (rad) forever (for the linear analyses)."""
    position = np.atleast_1d(np.asarray(position, dtype=float))
    return PiecewiseBezier([BezierSegment(0.0, 1.0, position[:, None])])


def blend_to_goal(trajectory: PiecewiseBezier, now: float, goal,
                  duration: float) -> PiecewiseBezier:
    """
    Leave the current reference at `now` smoothly and come to rest at `goal`.

    Position, velocity and acceleration stay continuous at `now`; the reference reaches
    `goal` (rad) at rest after `duration` (s).
    """
    p0, v0, a0 = trajectory.reference(now)
    goal = np.atleast_1d(np.asarray(goal, dtype=float))
    zero = np.zeros_like(goal)
    kept = [seg for seg in trajectory.segments if seg.end <= now]
    return PiecewiseBezier(kept + [quintic_hermite(now, duration, p0, v0, a0, goal, zero, zero)])
