"""Trajectory validation (dsmc_ros.core.trajectory_points): JTC's refusals and ours."""
from array import array
import math

from dsmc_ros.core.trajectory_points import (
    check_point_count, fill_held_joints, INVALID_GOAL, INVALID_JOINTS, JointTrajectory,
    MAX_TRAJECTORY_POINTS, seconds_from_stamp, TrajectoryError, TrajectoryPoint,
    TrajectoryRules, validate_trajectory)
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

JOINTS = ('shoulder', 'elbow', 'wrist')
RULES = TrajectoryRules(JOINTS, ((-3.0, 3.0), (-2.0, 2.0), (-math.inf, math.inf)))


def point(time, positions=(0.0, 0.0, 0.0), velocities=(), accelerations=(), effort=()):
    return TrajectoryPoint(time, positions, velocities, accelerations, effort)


def refusal(trajectory, rules=RULES):
    with pytest.raises(TrajectoryError) as caught:
        validate_trajectory(trajectory, rules)
    assert '\n' not in str(caught.value)
    return caught.value


def test_a_valid_trajectory_is_mapped_into_the_controller_order_by_name():
    trajectory = JointTrajectory(('wrist', 'shoulder', 'elbow'), [
        point(0.5, (3.0, 1.0, 2.0 - 0.5), (0.3, 0.1, 0.2), (0.03, 0.01, 0.02)),
        point(1.5, (6.0, 2.0, 1.0), (0.0, 0.0, 0.0))], start_time=12.25)
    valid = validate_trajectory(trajectory, RULES)
    assert valid.joint_names == JOINTS and valid.commanded == (True, True, True)
    assert valid.start_time == 12.25 and valid.duration == 1.5 and valid.point_count == 2
    assert valid.positions.tolist() == [[1.0, 1.5, 3.0], [2.0, 1.0, 6.0]]
    assert valid.velocities.tolist() == [[0.1, 0.2, 0.3], [0.0, 0.0, 0.0]]
    assert valid.accelerations.tolist() == [[0.01, 0.02, 0.03], [0.0, 0.0, 0.0]]
    assert valid.has_velocities.tolist() == [True, True]
    assert valid.has_accelerations.tolist() == [True, False]


def test_message_sequences_are_taken_as_they_are():
    points = [TrajectoryPoint(1.0, array('d', [0.1, 0.2, 0.3]), array('d', [0.0] * 3))]
    valid = validate_trajectory(JointTrajectory(list(JOINTS), points), RULES)
    assert valid.positions.tolist() == [[0.1, 0.2, 0.3]] and valid.accelerations is None


@pytest.mark.parametrize('trajectory, kind, words', [
    (JointTrajectory((), [point(1.0)]), 'partial_joints', '0 joints'),
    (JointTrajectory(JOINTS, []), 'empty_points', 'no points'),
    (JointTrajectory(('shoulder', 'elbow', 'ankle'), [point(1.0)]), 'unknown_joint', "'ankle'"),
    (JointTrajectory(('shoulder', 'elbow', 'elbow'), [point(1.0)]), 'duplicate_joint',
     "'elbow'"),
    (JointTrajectory(JOINTS, [point(1.0), point(1.0)]), 'not_increasing', 'point 1'),
    (JointTrajectory(JOINTS, [point(1.0), point(0.5)]), 'not_increasing', 'point 1'),
    (JointTrajectory(JOINTS, [point(-0.1)]), 'bad_time', 'point 0'),
    (JointTrajectory(JOINTS, [point(math.nan)]), 'bad_time', 'point 0'),
    (JointTrajectory(JOINTS, [point(3e9)]), 'bad_time', 'point 0'),
    (JointTrajectory(JOINTS, [point(1.0), point(2.0, (0.0, 0.0))]), 'size_mismatch',
     'point 1: 2 positions for 3 joints'),
    (JointTrajectory(JOINTS, [point(1.0, velocities=(0.0,))]), 'size_mismatch',
     '1 velocities'),
    (JointTrajectory(JOINTS, [point(1.0, velocities=(0.0,) * 3, accelerations=(0.0,) * 4)]),
     'size_mismatch', '4 accelerations'),
    (JointTrajectory(JOINTS, [point(1.0, effort=(1.0, 1.0, 1.0))]), 'effort', 'effort'),
    (JointTrajectory(JOINTS, [point(1.0, accelerations=(0.0,) * 3)]),
     'acceleration_without_velocity', 'point 0'),
    (JointTrajectory(JOINTS, [point(1.0, (0.0, math.nan, 0.0))]), 'non_finite',
     "point 0, joint 'elbow'"),
    (JointTrajectory(JOINTS, [point(1.0), point(2.0, velocities=(0.0, 0.0, math.inf))]),
     'non_finite', "point 1, joint 'wrist'"),
    (JointTrajectory(JOINTS, [point(1.0, velocities=(0.0, 0.0, 0.0),
                                    accelerations=(-math.inf, 0.0, 0.0))]),
     'non_finite', "joint 'shoulder'"),
    (JointTrajectory(JOINTS, [point(1.0, velocities=(0.0, 0.001, 0.0))]),
     'nonzero_end_velocity', "joint 'elbow'"),
    (JointTrajectory(JOINTS, [point(1.0, (3.5, 0.0, 0.0))]), 'beyond_limits',
     "point 0, joint 'shoulder': position 3.5 above the upper limit 3.0"),
    (JointTrajectory(JOINTS, [point(1.0), point(2.0, (0.0, -2.25, 1e9))]), 'beyond_limits',
     "point 1, joint 'elbow': position -2.25 below the lower limit -2.0"),
    (JointTrajectory(JOINTS, [point(1.0, ('a', 0.0, 0.0))]), 'not_a_number', 'point 0'),
    (JointTrajectory(JOINTS, [point(1.0)], start_time=-1.0), 'bad_start_time', '-1.0'),
    (JointTrajectory(JOINTS, [point(1.0)], start_time=math.inf), 'bad_start_time', 'inf'),
])
def test_each_refusal_has_its_kind_and_a_reason_naming_the_point_and_joint(trajectory, kind,
                                                                           words):
    error = refusal(trajectory)
    assert error.kind == kind
    assert words in str(error)


def test_fewer_joints_are_refused_unless_partial_goals_are_allowed():
    partial = JointTrajectory(('elbow',), [point(1.0, (0.5,)), point(2.0, (1.0,))])
    assert refusal(partial).kind == 'partial_joints'
    assert refusal(partial).error_code == INVALID_JOINTS
    rules = TrajectoryRules(JOINTS, RULES.position_limits, allow_partial_joints_goal=True)
    valid = validate_trajectory(partial, rules)
    assert valid.commanded == (False, True, False)
    filled = fill_held_joints(valid, (0.25, 99.0, -0.75))
    assert filled.commanded == (True, True, True)
    assert filled.positions.tolist() == [[0.25, 0.5, -0.75], [0.25, 1.0, -0.75]]
    assert refusal(JointTrajectory((), [point(1.0)]), rules).kind == 'empty_joint_names'


def test_a_moving_end_is_refused_unless_allowed_and_float_epsilon_counts_as_zero():
    tiny = JointTrajectory(JOINTS, [point(1.0, velocities=(1e-7, 0.0, -1e-7))])
    validate_trajectory(tiny, RULES)  # below float's epsilon: JTC calls it zero
    moving = JointTrajectory(JOINTS, [point(1.0, velocities=(0.0, 0.0, 0.5))])
    assert refusal(moving).kind == 'nonzero_end_velocity'
    assert refusal(moving).error_code == INVALID_GOAL
    rules = TrajectoryRules(JOINTS, allow_nonzero_velocity_at_trajectory_end=True)
    assert validate_trajectory(moving, rules).velocities[-1, 2] == 0.5


def test_the_first_failing_point_is_reported_and_at_a_point_jtc_order_decides():
    trajectory = JointTrajectory(JOINTS, [
        point(1.0), point(2.0, (0.0,)), point(1.5, effort=(1.0,))])
    error = refusal(trajectory)
    assert (error.kind, error.point) == ('size_mismatch', 1)
    trajectory = JointTrajectory(JOINTS, [point(1.0), point(0.5, (0.0,))])
    assert refusal(trajectory).kind == 'not_increasing'  # time before sizes, at point 1


def test_too_many_points_are_refused_before_anything_is_converted():
    with pytest.raises(TrajectoryError, match='100001 points') as caught:
        check_point_count(MAX_TRAJECTORY_POINTS + 1, RULES)
    assert caught.value.kind == 'too_many_points'
    check_point_count(MAX_TRAJECTORY_POINTS, RULES)
    rules = TrajectoryRules(JOINTS, max_points=2)
    assert refusal(JointTrajectory(JOINTS, [point(t) for t in (1.0, 2.0, 3.0)]),
                   rules).kind == 'too_many_points'


def test_the_largest_accepted_trajectory_is_accepted():
    count = MAX_TRAJECTORY_POINTS
    positions = np.linspace(-1.0, 1.0, count * 3).reshape(count, 3)
    points = [TrajectoryPoint(0.001 * (i + 1), positions[i]) for i in range(count)]
    valid = validate_trajectory(JointTrajectory(JOINTS, points), RULES)
    assert np.array_equal(valid.positions, positions)


@pytest.mark.parametrize('rules_kwargs, message', [
    ({'joint_names': ()}, 'unique'),
    ({'joint_names': ('a', 'a')}, 'unique'),
    ({'joint_names': ('a',), 'position_limits': ((1.0, 0.0),)}, "joint 'a'"),
    ({'joint_names': ('a',), 'position_limits': ((math.nan, 0.0),)}, "joint 'a'"),
    ({'joint_names': ('a',), 'position_limits': ()}, 'one (lower, upper) per joint'),
    ({'joint_names': ('a',), 'max_points': 0}, 'max_points'),
    ({'joint_names': ('a',), 'max_points': MAX_TRAJECTORY_POINTS + 1}, 'max_points'),
])
def test_bad_rules_are_refused(rules_kwargs, message):
    with pytest.raises(ValueError, match=message.replace('(', r'\(').replace(')', r'\)')):
        TrajectoryRules(**rules_kwargs)


@settings(max_examples=50, deadline=None)
@given(sec=st.integers(0, 2**31 - 1), nanosec=st.integers(0, 999_999_999))
def test_stamps_become_seconds_with_one_rounding(sec, nanosec):
    seconds = seconds_from_stamp(sec, nanosec)
    assert seconds == (sec * 10**9 + nanosec) / 1e9
    assert abs(seconds - (sec + nanosec * 1e-9)) <= 1e-15 * max(1.0, seconds) + 1e-18


@settings(max_examples=40, deadline=None)
@given(order=st.permutations(JOINTS), rows=st.lists(
    st.lists(st.floats(-1.5, 1.5), min_size=3, max_size=3), min_size=1, max_size=8))
def test_any_joint_order_gives_the_same_validated_trajectory(order, rows):
    canonical = [TrajectoryPoint(i + 1.0, row) for i, row in enumerate(rows)]
    column = [JOINTS.index(name) for name in order]
    shuffled = [TrajectoryPoint(i + 1.0, [row[c] for c in column]) for i, row in enumerate(rows)]
    first = validate_trajectory(JointTrajectory(JOINTS, canonical), RULES)
    second = validate_trajectory(JointTrajectory(order, shuffled), RULES)
    assert np.array_equal(first.positions, second.positions)
