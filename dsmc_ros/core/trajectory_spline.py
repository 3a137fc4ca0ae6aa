"""A validated trajectory as a reference qd(t), dqd(t), ddqd(t): JTC's splines, or steps.

`build_reference` turns a `ValidTrajectory` that starts at sample s0 into a piecewise reference,
as joint_trajectory_controller's Trajectory::sample does (ros2_controllers, jazzy,
src/trajectory.cpp; docs/trajectories.md):

- before the first point: a segment from the reference's state at t_s0 (position, velocity,
  acceleration) to the first point;
- between points: per segment, by what both of its points carry: positions only, linear;
  positions and velocities, cubic; positions, velocities and accelerations, quintic (JTC's
  coefficients of interpolate_between_points);
- from the last point on: the last point, held (its velocities and accelerations as given, 0
  where it has none);
- with interpolation 'none': the state at t_s0 until the first point's time, then during
  [t_i, t_i+1) point i+1, as JTC's "just forward the next waypoint".

Points whose time lies before t_s0 are dropped (the last point always stays): a trajectory
that started in the past is sampled from now, approaching its first future point from the
current state.

Every piece has two evaluations with the same floating-point operations in the same order:
`sample(t)` for one time (pure Python floats, for the controller node) and `evaluate(times)`
for an array (NumPy, for blocks of samples and the offline simulator). They agree to the last
bit (`test_scalar_and_vector_sampling_agree_bit_for_bit`). A segment of degree < 5 is stored
as a quintic with zero high coefficients: Horner's scheme gives exactly the lower-degree value.
"""
from __future__ import annotations

from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .trajectory_points import TrajectoryError, ValidTrajectory

INTERPOLATION_METHODS = ('splines', 'none')
"""JTC's interpolation_method values."""
MIN_LEAD = 1e-9
"""A first point closer than this after t_s0 [s] is at t_s0 (JTC's times are nanoseconds)."""
MAX_MAGNITUDE = 1e300
"""Bound on a segment's Horner partial sums (far below the largest float, 1.8e308)."""

Floats = NDArray[np.float64]
Sampled = tuple[list[float], list[float], list[float]]
"""(qd, dqd, ddqd) at one time, a list of floats each, one per joint."""
Evaluated = tuple[Floats, Floats, Floats]
"""(qd, dqd, ddqd) at N times, arrays of shape (N, joints)."""


class ReferencePiece(Protocol):
    """A reference over a span of time, evaluated at one time or at many."""

    end_time: float

    def sample(self, time: float) -> Sampled:
        """(qd, dqd, ddqd) at `time` [s]."""

    def evaluate(self, times: ArrayLike) -> Evaluated:
        """(qd, dqd, ddqd) at `times` [s], shape (N, joints) each."""


@dataclass(frozen=True)
class ReferenceState:
    """The reference at one time: qd, dqd, ddqd per joint."""

    position: tuple[float, ...]
    velocity: tuple[float, ...]
    acceleration: tuple[float, ...]

    @classmethod
    def of(cls, sampled: Sampled) -> ReferenceState:
        """Wrap a `sample` result."""
        position, velocity, acceleration = sampled
        return cls(tuple(position), tuple(velocity), tuple(acceleration))


class HoldReference:
    """A constant state: JTC's hold (position, zero velocity and acceleration by default)."""

    end_time = float('inf')

    def __init__(self, position: Sequence[float], velocity: Sequence[float] | None = None,
                 acceleration: Sequence[float] | None = None) -> None:
        zeros = [0.0] * len(position)
        self.state = np.array([position, zeros if velocity is None else velocity,
                               zeros if acceleration is None else acceleration],
                              dtype=np.float64)
        if not np.isfinite(self.state).all():
            raise ValueError(f'a held state must be finite, got {self.state.tolist()!r}')
        self._lists = self.state.tolist()

    def sample(self, time: float) -> Sampled:
        """Return the held state."""
        position, velocity, acceleration = self._lists
        return list(position), list(velocity), list(acceleration)

    def evaluate(self, times: ArrayLike) -> Evaluated:
        """Return the held state at every time."""
        count = np.asarray(times).size
        return tuple(np.tile(row, (count, 1)) for row in self.state)  # type: ignore[return-value]


def _coefficients(durations: Floats, start: Sequence[Floats], end: Sequence[Floats],
                  degree: NDArray[np.int64]) -> Floats:
    """Quintic coefficients (M, 6, n) of M segments, by JTC's interpolate_between_points.

    Args:
        durations: (M,) > 0 [s].
        start: Position, velocity, acceleration at each segment's start, (M, n) each.
        end: The same at each segment's end.
        degree: (M,) 1, 3 or 5.

    """
    result = np.zeros((len(durations), 6, start[0].shape[1]))
    result[:, 0] = start[0]
    for order in (1, 3, 5):  # only the degrees present: fewer array operations
        rows = slice(None) if (degree == order).all() else degree == order
        if not np.any(degree == order):
            continue
        p0, v0, a0 = (values[rows] for values in start)
        p1, v1, a1 = (values[rows] for values in end)
        t1 = durations[rows, np.newaxis]
        if order == 1:
            result[rows, 1] = (p1 - p0) / t1
            continue
        t2 = t1 * t1
        t3 = t2 * t1
        result[rows, 1] = v0
        if order == 3:
            result[rows, 2] = (-3.0 * p0 + 3.0 * p1 - 2.0 * v0 * t1 - v1 * t1) / t2
            result[rows, 3] = (2.0 * p0 - 2.0 * p1 + v0 * t1 + v1 * t1) / t3
            continue
        t4 = t3 * t1
        t5 = t4 * t1
        result[rows, 2] = 0.5 * a0
        result[rows, 3] = (-20.0 * p0 + 20.0 * p1 - 3.0 * a0 * t2 + a1 * t2
                           - 12.0 * v0 * t1 - 8.0 * v1 * t1) / (2.0 * t3)
        result[rows, 4] = (30.0 * p0 - 30.0 * p1 + 3.0 * a0 * t2 - 2.0 * a1 * t2
                           + 16.0 * v0 * t1 + 14.0 * v1 * t1) / (2.0 * t4)
        result[rows, 5] = (-12.0 * p0 + 12.0 * p1 - a0 * t2 + a1 * t2
                           - 6.0 * v0 * t1 - 6.0 * v1 * t1) / (2.0 * t5)
    return result


class SplineReference:
    """Polynomial segments between knots, then the last point held.

    Attributes:
        knots: (M,) absolute start time of each segment [s].
        coefficients: (M, 6, n): c0..c5 of p(tau) = sum c_i tau^i, tau = t - knot.
        end_time: Time of the last point [s]; from it on, `final` holds.
        final: (3, n): the last point's position, velocity and acceleration.

    """

    def __init__(self, knots: Floats, coefficients: Floats, end_time: float,
                 final: Floats) -> None:
        self.knots = knots
        self.coefficients = coefficients
        self.end_time = float(end_time)
        self.final = final
        self._knot_list: list[float] = knots.tolist()
        self._final_lists: list[list[float]] = final.tolist()

    def sample(self, time: float) -> Sampled:
        """(qd, dqd, ddqd) at `time` [s]: the same operations as `evaluate`, one time."""
        if time >= self.end_time or not self._knot_list:
            position, velocity, acceleration = self._final_lists
            return list(position), list(velocity), list(acceleration)
        knots = self._knot_list
        index = bisect_right(knots, time) - 1
        if index < 0:
            index = 0
        tau = time - knots[index]
        if tau < 0.0:
            tau = 0.0
        c0, c1, c2, c3, c4, c5 = self.coefficients[index].tolist()
        position = [((((f * tau + e) * tau + d) * tau + c) * tau + b) * tau + a
                    for a, b, c, d, e, f in zip(c0, c1, c2, c3, c4, c5)]
        velocity = [(((5.0 * f * tau + 4.0 * e) * tau + 3.0 * d) * tau + 2.0 * c) * tau + b
                    for b, c, d, e, f in zip(c1, c2, c3, c4, c5)]
        acceleration = [((20.0 * f * tau + 12.0 * e) * tau + 6.0 * d) * tau + 2.0 * c
                        for c, d, e, f in zip(c2, c3, c4, c5)]
        return position, velocity, acceleration

    def evaluate(self, times: ArrayLike) -> Evaluated:
        """(qd, dqd, ddqd) at `times` [s], (N, n) each: the operations of `sample`, per time."""
        times = np.asarray(times, dtype=np.float64).reshape(-1)
        joints = self.final.shape[1]
        position = np.empty((len(times), joints))
        velocity = np.empty((len(times), joints))
        acceleration = np.empty((len(times), joints))
        after = times >= self.end_time
        if not len(self.knots):
            after[:] = True
        position[after], velocity[after], acceleration[after] = self.final
        moving = ~after
        if moving.any():
            local = times[moving]
            index = np.searchsorted(self.knots, local, side='right') - 1
            np.maximum(index, 0, out=index)
            tau = np.maximum(local - self.knots[index], 0.0)[:, np.newaxis]
            c = self.coefficients[index]
            c0, c1, c2, c3, c4, c5 = (c[:, i] for i in range(6))
            p = c5 * tau + c4
            p = p * tau + c3
            p = p * tau + c2
            p = p * tau + c1
            position[moving] = p * tau + c0
            v = 5.0 * c5 * tau + 4.0 * c4
            v = v * tau + 3.0 * c3
            v = v * tau + 2.0 * c2
            velocity[moving] = v * tau + c1
            a = 20.0 * c5 * tau + 12.0 * c4
            a = a * tau + 6.0 * c3
            acceleration[moving] = a * tau + 2.0 * c2
        return position, velocity, acceleration


class StepReference:
    """Constant states from knots on: JTC's interpolation_method 'none'.

    Attributes:
        knots: (M,) absolute time from which each state holds [s].
        states: (M, 3, n): position, velocity, acceleration of each.
        end_time: Time of the last point [s].

    """

    def __init__(self, knots: Floats, states: Floats, end_time: float) -> None:
        self.knots = knots
        self.states = states
        self.end_time = float(end_time)
        self._knot_list: list[float] = knots.tolist()

    def sample(self, time: float) -> Sampled:
        """Return the state in force at `time`."""
        index = max(bisect_right(self._knot_list, time) - 1, 0)
        position, velocity, acceleration = self.states[index].tolist()
        return position, velocity, acceleration

    def evaluate(self, times: ArrayLike) -> Evaluated:
        """Return the states in force at `times`, (N, n) each."""
        times = np.asarray(times, dtype=np.float64).reshape(-1)
        index = np.maximum(np.searchsorted(self.knots, times, side='right') - 1, 0)
        states = self.states[index]
        return states[:, 0], states[:, 1], states[:, 2]


def _check_magnitudes(coefficients: Floats, durations: Floats, first: int,
                      lead: bool) -> None:
    """Refuse segments whose polynomial could overflow in Horner's scheme within them.

    Each partial sum of p, 5 p' and 20 p'' over tau in [0, T] is at most
    20 max(1, T)^5 sum |c_i|: it must stay far below the largest float.
    """
    bound = 20.0 * np.abs(coefficients).sum(axis=1) * np.maximum(1.0, durations)[:, None]**5
    bad = np.flatnonzero(~(bound < MAX_MAGNITUDE).all(axis=1))
    if len(bad):
        segment = int(bad[0])
        point = first + segment - (1 if lead else 0)
        where = 'the current state' if lead and segment == 0 else f'point {point}'
        raise TrajectoryError('degenerate_segment', f'the segment from {where} to point '
                              f'{point + 1} is too short for its values (it would overflow)',
                              point=point + 1)


def point_states(trajectory: ValidTrajectory) -> tuple[Floats, Floats, Floats]:
    """Position, velocity, acceleration of every point, (N, n) each (0 where absent)."""
    zeros = np.zeros_like(trajectory.positions)
    velocities = zeros if trajectory.velocities is None else trajectory.velocities
    accelerations = zeros if trajectory.accelerations is None else trajectory.accelerations
    return trajectory.positions, velocities, accelerations


def build_reference(trajectory: ValidTrajectory, start: ReferenceState, activation_time: float,
                    interpolation: str = 'splines') -> tuple[SplineReference | StepReference,
                                                             int]:
    """Return the reference of a trajectory that takes over at `activation_time` = t_s0.

    Args:
        trajectory: Validated, every joint commanded (`fill_held_joints`).
        start: The reference's state at t_s0 (the one it replaces): the first segment starts
            there, so the reference does not jump unless a kept point lies at t_s0.
        activation_time: t_s0 [s]; the trajectory's start time is its start_time, or t_s0 if
            that is 0.
        interpolation: 'splines' or 'none'.

    Returns:
        The piece, and how many points lay before t_s0 and were dropped.

    """
    if interpolation not in INTERPOLATION_METHODS:
        raise ValueError(f'interpolation must be one of {INTERPOLATION_METHODS}, got '
                         f'{interpolation!r}')
    if not all(trajectory.commanded):
        raise ValueError('fill the joints the trajectory leaves out first (fill_held_joints)')
    origin = trajectory.start_time if trajectory.start_time != 0.0 else activation_time
    times = origin + trajectory.time_from_start
    future = np.flatnonzero(times >= activation_time)
    first = int(future[0]) if len(future) else len(times) - 1
    times = times[first:]
    positions, velocities, accelerations = (values[first:] for values in
                                            point_states(trajectory))
    has_velocities = trajectory.has_velocities[first:]
    has_accelerations = trajectory.has_accelerations[first:]
    end_time = float(times[-1])
    start_state = np.array([start.position, start.velocity, start.acceleration])
    # A segment from the current state, unless the first point is (within 1 ns) at t_s0.
    lead = bool(times[0] - activation_time >= MIN_LEAD)
    if interpolation == 'none':
        knots = np.concatenate(([activation_time] if lead else [], times))
        states = np.stack((positions, velocities, accelerations), axis=1)
        states = np.concatenate((start_state[np.newaxis] if lead else states[:0],
                                 states[1:], states[-1:]))
        return StepReference(knots, states, end_time), first
    # Segment i runs from knot i to the next point; with a lead segment, knot 0 is t_s0.
    skip = 0 if lead else 1
    knots = np.concatenate(([activation_time] if lead else [], times[:-1]))
    durations = np.concatenate(([times[0] - activation_time] if lead else [], np.diff(times)))
    state_from = [np.concatenate((start_state[i:i + 1] if lead else values[:0], values[:-1]))
                  for i, values in enumerate((positions, velocities, accelerations))]
    state_to = [values[skip:] for values in (positions, velocities, accelerations)]
    with_velocity = np.concatenate(([True] if lead else [], has_velocities[:-1])).astype(bool)
    with_velocity &= has_velocities[skip:]
    with_acceleration = np.concatenate(([True] if lead else [],
                                        has_accelerations[:-1])).astype(bool)
    with_acceleration &= has_accelerations[skip:]
    degree = np.where(with_velocity & with_acceleration, 5, np.where(with_velocity, 3, 1))
    with np.errstate(all='ignore'):  # a degenerate segment is refused just below
        coefficients = _coefficients(durations, state_from, state_to, degree)
    _check_magnitudes(coefficients, durations, first, lead)
    final = np.stack((positions[-1], velocities[-1], accelerations[-1]))
    return SplineReference(knots, coefficients, end_time, final), first
