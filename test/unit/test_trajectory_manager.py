"""Trajectory replacement on the sample grid (dsmc_ros.core.trajectory_manager)."""
from dsmc_ros.core.trajectory_manager import TrajectoryManager, TrajectoryReferenceTable
from dsmc_ros.core.trajectory_points import (
    JointTrajectory, OLD_HEADER_TIMESTAMP, TrajectoryError, TrajectoryPoint, TrajectoryRules)
from dsmc_ros.core.trajectory_spline import HoldReference, MIN_LEAD
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

JOINTS = ('j1', 'j2')
RULES = TrajectoryRules(JOINTS)
TS = 0.01


def manager(position=(0.1, -0.2), **kwargs):
    return TrajectoryManager(RULES, TS, HoldReference(position), **kwargs)


def trajectory(*points, start_time=0.0, joints=JOINTS):
    return JointTrajectory(joints, [TrajectoryPoint(*p) for p in points], start_time)


def test_before_any_trajectory_the_initial_position_is_held_also_before_sample_0():
    table = TrajectoryReferenceTable(manager())
    assert table.at(-1) == table.at(0) == table.at(5000) == (0.1, -0.2, 0.0, 0.0, 0.0, 0.0)


def test_a_zero_start_time_starts_at_the_arrival_sample_from_the_current_state():
    reference = manager()
    accepted = reference.submit(trajectory((0.5, (1.0, 1.0))), arrival_sample=30)
    assert (accepted.trajectory_id, accepted.start_sample) == (1, 30)
    assert accepted.end_time == pytest.approx(0.8)
    assert reference.sample(0.29)[0] == reference.sample(0.30)[0] == [0.1, -0.2]
    assert reference.sample(0.8)[0] == [1.0, 1.0]
    assert reference.active(29) is None and reference.active(30).trajectory_id == 1


def test_a_future_start_time_starts_at_the_first_sample_at_or_after_it():
    reference = manager()
    first = reference.submit(trajectory((1.0, (1.0, 1.0))), arrival_sample=0)
    second = reference.submit(trajectory((1.0, (2.0, 2.0)), start_time=0.505),
                              arrival_sample=10)
    assert second.start_sample == 51  # 0.51 s is the first sample time >= 0.505 s
    assert reference.active(50).trajectory_id == first.trajectory_id
    assert reference.active(51).trajectory_id == second.trajectory_id
    assert reference.sample(1.505)[0] == [2.0, 2.0]  # the point is due at start + 1 s
    assert reference.start_sample_of(0.5, 3) == 50 and reference.start_sample_of(0.5, 70) == 70


def test_a_past_start_time_is_sampled_from_now_and_its_past_points_are_dropped():
    reference = manager()
    accepted = reference.submit(trajectory((0.1, (5.0, 5.0)), (0.2, (1.0, 1.0)),
                                           (1.0, (2.0, 2.0)), start_time=0.05),
                                arrival_sample=40)
    assert accepted.start_sample == 40 and accepted.dropped_points == 2
    assert reference.sample(0.40)[0] == [0.1, -0.2]  # no jump to the dropped points
    assert reference.sample(1.05)[0] == [2.0, 2.0]


def test_a_trajectory_that_ended_before_now_is_refused_and_changes_nothing():
    reference = manager()
    version = reference.version
    with pytest.raises(TrajectoryError, match='before now') as caught:
        reference.submit(trajectory((0.1, (1.0, 1.0)), start_time=0.2), arrival_sample=50)
    assert caught.value.kind == 'ended_in_past'
    assert caught.value.error_code == OLD_HEADER_TIMESTAMP
    assert reference.version == version and reference.sample(0.5)[0] == [0.1, -0.2]
    with pytest.raises(TrajectoryError) as caught:
        reference.submit(trajectory((1.0, (1.0,))), arrival_sample=51)
    assert caught.value.kind == 'size_mismatch' and reference.version == version


def test_a_newer_trajectory_or_a_hold_drops_one_that_has_not_started():
    reference = manager()
    deferred = reference.submit(trajectory((1.0, (1.0, 1.0)), start_time=5.0), 0)
    newer = reference.submit(trajectory((1.0, (2.0, 2.0))), 10)
    assert [(e.trajectory_id, e.outcome) for e in newer.events] == [
        (deferred.trajectory_id, 'preempted')]
    assert reference.sample(10.0)[0] == [2.0, 2.0]
    deferred = reference.submit(trajectory((1.0, (3.0, 3.0)), start_time=6.0), 20)
    events = reference.hold(30, (0.5, 0.5))
    assert [(e.trajectory_id, e.outcome) for e in events] == [
        (deferred.trajectory_id, 'preempted')]
    assert reference.sample(10.0)[0] == [0.5, 0.5] and reference.active(600) is None


def test_the_joints_a_partial_goal_leaves_out_hold_their_position_at_the_start():
    rules = TrajectoryRules(JOINTS, allow_partial_joints_goal=True)
    reference = TrajectoryManager(rules, TS, HoldReference((0.1, -0.2)))
    reference.submit(trajectory((1.0, (1.0, 1.0))), 0)
    reference.submit(trajectory((1.0, (3.0,)), joints=('j2',)), 50)
    held = reference.sample(0.5)[0][0]
    assert held == pytest.approx(0.55, abs=1e-12)
    for time in (0.5, 1.0, 1.5, 9.0):
        assert reference.sample(time)[0][0] == held
    assert reference.sample(1.5)[0][1] == 3.0


def test_arrivals_come_in_order_and_a_flood_keeps_memory_bounded():
    reference = manager()
    for arrival in range(1000):
        reference.submit(trajectory((0.5, (arrival * 1e-3, 0.0))), arrival)
    assert len(reference._pieces) == 2  # the one in force at the last arrival - 1, the newest
    with pytest.raises(ValueError, match='no reference kept'):
        reference.sample(0.0)
    with pytest.raises(ValueError, match='in order'):
        reference.submit(trajectory((0.5, (0.0, 0.0))), 10)


@st.composite
def schedules(draw):
    """Submissions at increasing arrival samples, each zero, future or past started."""
    arrivals = sorted(draw(st.lists(st.integers(0, 400), min_size=1, max_size=6)))
    kind = draw(st.sampled_from(('positions', 'velocities', 'accelerations')))
    plan = []
    for arrival in arrivals:
        count = draw(st.integers(1, 5))
        times = np.cumsum(draw(st.lists(st.floats(0.013, 1.5), min_size=count,
                                        max_size=count)))
        values = st.lists(st.floats(-2.0, 2.0, allow_subnormal=False), min_size=2, max_size=2)
        points = []
        for index, time in enumerate(times):
            fields = [float(time), draw(values)]
            if kind != 'positions':
                fields.append([0.0, 0.0] if index == count - 1 else draw(values))
            if kind == 'accelerations':
                fields.append(draw(values))
            points.append(tuple(fields))
        start = draw(st.sampled_from(('zero', 'future', 'past')))
        now = arrival * TS
        start_time = {'zero': 0.0, 'future': now + draw(st.floats(0.001, 1.0)),
                      'past': max(1e-3, now - draw(st.floats(0.0, 1.0)) * times[-1])}[start]
        plan.append((arrival, trajectory(*points, start_time=start_time)))
    return plan, kind


@settings(max_examples=80, deadline=None)
@given(drawn=schedules())
def test_replacement_never_jumps(drawn):
    plan, kind = drawn
    reference = manager(keep_history=True)
    for arrival, submitted in plan:
        try:
            accepted = reference.submit(submitted, arrival)
        except TrajectoryError as error:
            assert error.kind == 'ended_in_past'
            continue
        start = accepted.start_sample * TS
        # The reference in force until then (a deferred one it dropped never was), at t_s0.
        before = reference._piece_at(start - TS).reference.sample(start)
        origin = submitted.start_time or start
        first_kept = origin + submitted.points[accepted.dropped_points].time_from_start
        after = reference.sample(start)
        if first_kept - start >= MIN_LEAD:  # else the point is at t_s0: reached at once
            assert after[0] == before[0]
            if kind != 'positions':
                assert after[1] == before[1]
            if kind == 'accelerations':
                assert after[2] == before[2]


@settings(max_examples=40, deadline=None)
@given(drawn=schedules(), block=st.sampled_from((7, 64, 1024)))
def test_the_node_and_the_offline_replay_see_the_same_reference_bit_for_bit(drawn, block):
    plan, _ = drawn
    total = 600
    node = manager()
    table = TrajectoryReferenceTable(node, block=block)
    arrivals = dict(plan)
    rows, nexts = [], []
    for sample in range(total):  # the node: a submission before the sample it arrived at
        if sample in arrivals:
            try:
                node.submit(arrivals[sample], sample)
            except TrajectoryError:
                pass
        rows.append(table.at(sample))
        nexts.append(table.at(sample + 1)[:2])
        assert list(table.at(sample)[:2]) == node.sample(sample * TS)[0]
    offline = manager(keep_history=True)
    for arrival, submitted in plan:
        try:
            offline.submit(submitted, arrival)
        except TrajectoryError:
            pass
    times = np.arange(-1, total + 1) * TS  # the simulator evaluates a whole run at once
    position, velocity, acceleration = offline.evaluate(times)
    assert np.array_equal(np.hstack((position, velocity, acceleration))[1:total + 1],
                          np.array(rows))
    scalar = [offline.sample(float(time)) for time in times]
    assert np.array_equal(position, np.array([s[0] for s in scalar]))
    # qd(k+1) as the node used it at k: the same, unless a submission at k+1 jumped it.
    jumps = {arrival - 1 for arrival in arrivals}
    for sample, used in enumerate(nexts):
        if sample not in jumps:
            assert np.array_equal(np.array(used), position[sample + 2])


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match='sample_time'):
        TrajectoryManager(RULES, 0.0, HoldReference((0.0, 0.0)))
    with pytest.raises(ValueError, match='interpolation'):
        TrajectoryManager(RULES, TS, HoldReference((0.0, 0.0)), interpolation='cubic')
    with pytest.raises(ValueError, match='2 joints'):
        manager().hold(0, (0.0,))
    fine = TrajectoryManager(RULES, 1e-7, HoldReference((0.0, 0.0)))
    with pytest.raises(TrajectoryError, match='samples away'):
        fine.submit(trajectory((1.0, (0.0, 0.0)), start_time=2e9), 0)
