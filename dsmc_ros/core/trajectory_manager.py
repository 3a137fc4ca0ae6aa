"""Which trajectory is in force at sample k: JTC's replacement rules, on the sample grid.

`TrajectoryManager` holds the reference of the controller as pieces on the grid t_k = k Ts:
the initial one (JTC holds the position measured at activation), then each accepted trajectory
from its start sample s0 on. It is pure and deterministic: given the same sequence of
(arrival sample, trajectory) and holds, it answers the same reference for every sample, so the
offline simulator can replay what the controller node did (docs/trajectories.md).

The rules (JTC, jazzy, and its documented trajectory replacement, doc/trajectory.rst):

- a trajectory arriving at sample a (known before the reference of sample a is needed) with a
  zero start time starts at s0 = a; with a non-zero one at the first sample at or after it,
  but not before a: one that started in the past is sampled from now;
- one that ended before now (t_a), with a non-zero start time, is refused (JTC's check);
- it takes over at s0 from the reference's state there (JTC's interpolate_from_desired_state),
  so the reference does not jump; the joints a partial goal leaves out hold their position
  at s0;
- a newer trajectory drops one that has not started yet (only one is deferred, as JTC's
  trajectory replacement keeps one); a hold drops it too.

Queries: `sample` (one time) and `evaluate` (an array of times) agree to the last bit; the
`TrajectoryReferenceTable` serves the controller node block by block, like `ReferenceTable`.
"""
from __future__ import annotations

from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import ArrayLike

from .trajectory_points import (
    fill_held_joints, INVALID_GOAL, JointTrajectory, TrajectoryError, TrajectoryRules,
    validate_trajectory)
from .trajectory_spline import (
    build_reference, Evaluated, HoldReference, INTERPOLATION_METHODS, ReferencePiece,
    ReferenceState, Sampled)
from .trajectory_tolerances import ActiveTrajectory, TrajectoryEvent

MAX_SAMPLE = 2**53
"""Sample indices stay below this: k Ts is then exact in k."""


@dataclass(frozen=True)
class Accepted:
    """What `submit` did with a trajectory.

    Attributes:
        trajectory_id: The id it got.
        start_sample: s0.
        end_time: Absolute time of its last point [s].
        dropped_points: Points before t_s0, skipped.
        events: 'preempted' events of a trajectory that had not started and never will.

    """

    trajectory_id: int
    start_sample: int
    end_time: float
    dropped_points: int
    events: tuple[TrajectoryEvent, ...]


@dataclass(frozen=True)
class _Piece:
    start_sample: int
    start_time: float
    reference: ReferencePiece
    active: ActiveTrajectory | None


class TrajectoryManager:
    """The controller's reference: pieces on the sample grid, replaced as JTC replaces them.

    Args:
        rules: The joints and what is accepted.
        sample_time: Ts [s].
        initial: The reference before any trajectory: a `HoldReference` of the measured
            position (JTC's hold on activation), or any `ReferencePiece`.
        interpolation: JTC's interpolation_method, 'splines' or 'none'.
        keep_history: Keep every piece (offline: evaluate a whole run after the last
            submission). Otherwise pieces no sample >= (last arrival - 1) uses are freed, so a
            flood of trajectories keeps two in memory.

    """

    def __init__(self, rules: TrajectoryRules, sample_time: float, initial: ReferencePiece,
                 interpolation: str = 'splines', keep_history: bool = False) -> None:
        if not (math.isfinite(sample_time) and sample_time > 0.0):
            raise ValueError(f'sample_time must be finite and > 0, got {sample_time!r}')
        if interpolation not in INTERPOLATION_METHODS:
            raise ValueError(f'interpolation must be one of {INTERPOLATION_METHODS}, got '
                             f'{interpolation!r}')
        self.rules = rules
        self.sample_time = float(sample_time)
        self.interpolation = interpolation
        self.keep_history = keep_history
        self.version = 0
        """Counts changes of the pieces: a cached block of an older version is stale."""
        # The initial piece also answers before t = 0 (the controller asks for qd(-1)).
        self._pieces = [_Piece(-MAX_SAMPLE, -math.inf, initial, None)]
        self._starts = [-math.inf]
        self._last_arrival = 0
        self._next_id = 1

    @property
    def joint_count(self) -> int:
        """n."""
        return len(self.rules.joint_names)

    def _arrive(self, arrival_sample: int) -> tuple[TrajectoryEvent, ...]:
        """Check the arrival order; drop the pieces that have not started (s0 >= arrival)."""
        if arrival_sample < self._last_arrival:
            raise ValueError(f'arrival sample {arrival_sample} is before the previous one '
                             f'({self._last_arrival}): arrivals come in order')
        self._last_arrival = arrival_sample
        events = []
        while len(self._pieces) > 1 and self._pieces[-1].start_sample >= arrival_sample:
            dropped = self._pieces.pop()
            self._starts.pop()
            if dropped.active is not None:
                events.append(TrajectoryEvent(
                    dropped.active.trajectory_id, 'preempted', arrival_sample,
                    'replaced before it started', INVALID_GOAL, False))
        return tuple(events)

    def _append(self, start_sample: int, reference: ReferencePiece,
                active: ActiveTrajectory | None) -> None:
        start_time = start_sample * self.sample_time
        self._pieces.append(_Piece(start_sample, start_time, reference, active))
        self._starts.append(start_time)
        if not self.keep_history:
            oldest = self._last_arrival - 1
            while len(self._pieces) > 1 and self._pieces[1].start_sample <= oldest:
                del self._pieces[0], self._starts[0]
        self.version += 1

    def start_sample_of(self, start_time: float, arrival_sample: int) -> int:
        """s0 of a trajectory with `start_time` arriving at `arrival_sample`."""
        if start_time == 0.0:
            return arrival_sample
        if start_time / self.sample_time > MAX_SAMPLE:
            raise TrajectoryError('bad_start_time', f'start time {start_time} s is more than '
                                  f'{MAX_SAMPLE} samples away')
        sample = math.ceil(start_time / self.sample_time)
        while sample * self.sample_time < start_time:
            sample += 1
        while sample > 0 and (sample - 1) * self.sample_time >= start_time:
            sample -= 1
        return max(arrival_sample, sample)

    def submit(self, trajectory: JointTrajectory, arrival_sample: int) -> Accepted:
        """Validate a trajectory that arrived before sample `arrival_sample`, and schedule it.

        Raises:
            TrajectoryError: Refused (validation, or it ended before t_arrival); the
                reference is unchanged.

        """
        valid = validate_trajectory(trajectory, self.rules)
        now = arrival_sample * self.sample_time
        if valid.start_time != 0.0 and valid.start_time + valid.duration < now:
            end = valid.start_time + valid.duration
            raise TrajectoryError('ended_in_past', f'it ended at {end} s, before now ({now} s)')
        if arrival_sample < self._last_arrival:
            raise ValueError(f'arrival sample {arrival_sample} is before the previous one '
                             f'({self._last_arrival}): arrivals come in order')
        start_sample = self.start_sample_of(valid.start_time, arrival_sample)
        activation_time = start_sample * self.sample_time
        # In force at s0 once the pieces that have not started are dropped: the last before.
        base = [piece for piece in self._pieces if piece.start_sample < arrival_sample][-1]
        state = ReferenceState.of(base.reference.sample(activation_time))
        valid = fill_held_joints(valid, state.position)
        reference, dropped = build_reference(valid, state, activation_time, self.interpolation)
        events = self._arrive(arrival_sample)  # nothing changes before this line
        active = ActiveTrajectory(self._next_id, start_sample, reference.end_time)
        self._next_id += 1
        self._append(start_sample, reference, active)
        return Accepted(active.trajectory_id, start_sample, reference.end_time, dropped, events)

    def hold(self, arrival_sample: int, position: Sequence[float]) -> tuple[TrajectoryEvent,
                                                                            ...]:
        """Hold `position` from sample `arrival_sample` on (JTC's set_hold_position).

        Returns:
            'preempted' events of a trajectory that had not started (the hold drops it).

        """
        if len(position) != self.joint_count:
            raise ValueError(f'{len(position)} positions for {self.joint_count} joints')
        events = self._arrive(arrival_sample)
        self._append(arrival_sample, HoldReference(position), None)
        return events

    def _piece_at(self, time: float) -> _Piece:
        index = bisect_right(self._starts, time) - 1
        if index < 0:
            raise ValueError(f'no reference kept for t = {time} s (before the oldest piece)')
        return self._pieces[index]

    def sample(self, time: float) -> Sampled:
        """(qd, dqd, ddqd) at `time` [s], one time (lists of n floats)."""
        return self._piece_at(time).reference.sample(time)

    def evaluate(self, times: ArrayLike) -> Evaluated:
        """(qd, dqd, ddqd) at `times` [s], (N, n) each; bit for bit the values of `sample`."""
        times = np.asarray(times, dtype=np.float64).reshape(-1)
        if len(times) and times.min() < self._starts[0]:
            raise ValueError(f'no reference kept for t = {times.min()} s (before the oldest '
                             'piece)')
        result = tuple(np.empty((len(times), self.joint_count)) for _ in range(3))
        index = np.searchsorted(np.asarray(self._starts), times, side='right') - 1
        for piece_index in np.unique(index):
            rows = index == piece_index
            values = self._pieces[piece_index].reference.evaluate(times[rows])
            for target, value in zip(result, values):
                target[rows] = value
        return result  # type: ignore[return-value]

    def active(self, sample: int) -> ActiveTrajectory | None:
        """Return the trajectory in force at `sample`; None: the initial reference or a hold."""
        return self._piece_at(sample * self.sample_time).active


class TrajectoryReferenceTable:
    """The manager's reference on the sample grid, a block of samples at a time.

    The controller node needs qd(k), dqd(k), ddqd(k) and qd(k+1) once per sample; a block
    of 1,024 samples comes from one `TrajectoryManager.evaluate` call, as `ReferenceTable`
    does for the sinusoid. After the manager changed (a submission or a hold) the next
    QUIET_CALLS rows come from `TrajectoryManager.sample` instead, which gives the same
    values bit for bit, so a flood of trajectories does not cost a block per sample.

    Args:
        manager: The reference.
        block: Samples per evaluation.

    """

    QUIET_CALLS = 32
    """Rows taken one by one after a change before blocks are evaluated again."""

    def __init__(self, manager: TrajectoryManager, block: int = 1024) -> None:
        self.manager = manager
        self.block = block
        self._first = 0
        self._version = -1
        self._quiet = self.QUIET_CALLS
        self._rows: list[tuple[float, ...]] = []

    def at(self, sample: int) -> tuple[float, ...]:
        """(qd_1, .., qd_n, dqd_1, .., dqd_n, ddqd_1, .., ddqd_n) at t = sample Ts."""
        manager = self.manager
        index = sample - self._first
        if self._version == manager.version and 0 <= index < len(self._rows):
            return self._rows[index]
        if self._version != manager.version:
            self._version = manager.version
            self._rows = []
            self._quiet = 0
        if self._quiet < self.QUIET_CALLS:
            self._quiet += 1
            position, velocity, acceleration = manager.sample(sample * manager.sample_time)
            return tuple(position + velocity + acceleration)
        self._first = sample - 1  # the controller also asks for k-1 at a start
        times = np.arange(self._first, self._first + self.block) * manager.sample_time
        position, velocity, acceleration = manager.evaluate(times)
        self._rows = [tuple(row) for row in
                      np.hstack((position, velocity, acceleration)).tolist()]
        return self._rows[sample - self._first]
