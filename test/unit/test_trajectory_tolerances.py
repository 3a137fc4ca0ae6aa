"""Path and goal tolerances and each trajectory's outcome (dsmc_ros.core.trajectory_tolerances)."""
from dsmc_ros.core.trajectory_manager import TrajectoryManager
from dsmc_ros.core.trajectory_points import (
    GOAL_TOLERANCE_VIOLATED, JointTrajectory, PATH_TOLERANCE_VIOLATED, SUCCESSFUL,
    TrajectoryPoint, TrajectoryRules)
from dsmc_ros.core.trajectory_spline import HoldReference
from dsmc_ros.core.trajectory_tolerances import (
    ActiveTrajectory, StateTolerance, ToleranceEvaluator, tolerances_from_constraints,
    TrajectoryTolerances)
import pytest

JOINTS = ('j1', 'j2')
TS = 0.01
RUNNING = ActiveTrajectory(7, start_sample=10, end_time=1.0)  # samples 10..99 run, 100 ends


def evaluator(constraints):
    return ToleranceEvaluator(tolerances_from_constraints(JOINTS, constraints), JOINTS, TS)


def run(judge, errors, active=RUNNING, first=10):
    """Feed (e, de) per sample from `first` on; return the events with their sample."""
    events = []
    for sample, (error, velocity) in enumerate(errors, first):
        events += judge.update(sample, active, error, velocity)
    return events


def test_constraints_read_as_jtc_reads_them_with_its_defaults():
    tolerances = tolerances_from_constraints(JOINTS, {
        'goal_time': 0.5, 'j2': {'trajectory': 0.1, 'goal': 0.02}})
    assert tolerances.path == (StateTolerance(0.0, 0.0), StateTolerance(0.1, 0.0))
    assert tolerances.goal == (StateTolerance(0.0, 0.01), StateTolerance(0.02, 0.01))
    assert tolerances.goal_time == 0.5
    defaults = tolerances_from_constraints(JOINTS, {})
    assert defaults.goal_time == 0.0 and defaults.goal[0] == StateTolerance(0.0, 0.01)


@pytest.mark.parametrize('constraints, message', [
    ({'j3': {'goal': 0.1}}, "unknown 'j3'"),
    ({'j1': {'goal': 0.1, 'path': 0.2}}, 'constraints.j1'),
    ({'j1': {'goal': -0.1}}, 'constraints.j1.goal'),
    ({'goal_time': float('nan')}, 'constraints.goal_time'),
    ({'stopped_velocity_tolerance': True}, 'a number'),
])
def test_bad_constraints_are_refused(constraints, message):
    with pytest.raises(ValueError, match=message):
        tolerances_from_constraints(JOINTS, constraints)


def test_within_the_goal_tolerance_at_the_end_it_succeeds():
    judge = evaluator({'j1': {'trajectory': 0.1, 'goal': 0.01}})
    errors = [((0.05, 0.0), (0.0, 0.0))] * 90 + [((0.005, 0.0), (0.0, 0.005))]
    events = run(judge, errors)
    assert [(e.trajectory_id, e.outcome, e.sample, e.error_code, e.hold) for e in events] == [
        (7, 'succeeded', 100, SUCCESSFUL, False)]
    assert run(judge, errors, first=101) == []  # decided once


def test_a_path_tolerance_violated_while_running_aborts_and_holds():
    judge = evaluator({'j2': {'trajectory': 0.1}})
    errors = [((0.0, 0.05), (0.0, 0.0))] * 20 + [((0.0, -0.15), (0.0, 0.0))] * 5
    events = run(judge, errors)
    assert [(e.outcome, e.sample, e.error_code, e.hold) for e in events] == [
        ('aborted', 30, PATH_TOLERANCE_VIOLATED, True)]
    assert "joint 'j2': position error -0.15 beyond 0.1" in events[0].reason


def test_path_tolerances_are_not_checked_after_the_end_but_on_the_first_sample_they_are():
    judge = evaluator({'j1': {'trajectory': 0.1, 'goal': 1.0}})
    late = ActiveTrajectory(8, start_sample=200, end_time=1.0)  # started after its end
    events = run(judge, [((0.5, 0.0), (0.0, 0.0))], active=late, first=200)
    assert [e.outcome for e in events] == ['aborted']
    judge = evaluator({'j1': {'trajectory': 0.1, 'goal': 1.0}})
    errors = [((0.0, 0.0), (0.0, 0.0))] * 90 + [((0.5, 0.0), (0.0, 0.0))]
    assert [e.outcome for e in run(judge, errors)] == ['succeeded']


def test_outside_the_goal_for_longer_than_goal_time_it_fails_and_holds():
    judge = evaluator({'goal_time': 0.2, 'j1': {'goal': 0.01}})
    errors = [((0.0, 0.0), (0.0, 0.0))] * 90 + [((0.02, 0.0), (0.0, 0.0))] * 40
    events = run(judge, errors)
    assert [(e.outcome, e.sample, e.error_code, e.hold) for e in events] == [
        ('failed', 121, GOAL_TOLERANCE_VIOLATED, True)]  # 0.21 s after the end > 0.2 s
    assert 'goal_time 0.2 s' in events[0].reason


def test_a_moving_arm_is_not_stopped_and_a_goal_time_of_zero_waits_without_limit():
    judge = evaluator({'j1': {'goal': 0.01}})
    errors = [((0.0, 0.0), (0.0, 0.0))] * 90 + [((0.0, 0.0), (0.02, 0.0))] * 1000
    assert run(judge, errors) == []
    assert [e.outcome for e in judge.update(1100, RUNNING, (0.0, 0.0), (0.0, 0.0))] == [
        'succeeded']


def test_a_trajectory_replaced_before_its_outcome_is_preempted():
    judge = evaluator({})
    assert judge.update(10, RUNNING, (0.0, 0.0), (0.0, 0.0)) == ()
    newer = ActiveTrajectory(8, start_sample=11, end_time=2.0)
    events = judge.update(11, newer, (0.0, 0.0), (0.0, 0.0))
    assert [(e.trajectory_id, e.outcome, e.hold) for e in events] == [(7, 'preempted', False)]
    events = judge.update(12, None, (0.0, 0.0), (0.0, 0.0))
    assert [(e.trajectory_id, e.reason) for e in events] == [(8, 'replaced by a hold')]
    assert judge.update(13, None, (9.0, 9.0), (9.0, 9.0)) == ()  # a hold is not judged


def test_an_abort_holds_the_measured_position_through_the_manager():
    rules = TrajectoryRules(JOINTS)
    reference = TrajectoryManager(rules, TS, HoldReference((0.0, 0.0)))
    reference.submit(JointTrajectory(JOINTS, [TrajectoryPoint(1.0, (1.0, 1.0))]), 0)
    judge = evaluator({'j1': {'trajectory': 0.05}})
    measured = None
    for sample in range(100):
        qd = reference.sample(sample * TS)[0]
        q = (qd[0] * 0.5, qd[1])  # j1 lags behind
        events = judge.update(sample, reference.active(sample), (q[0] - qd[0], 0.0), (0, 0))
        if events and events[0].hold:
            measured = q
            reference.hold(sample + 1, q)
            break
    assert events[0].outcome == 'aborted' and measured is not None
    assert reference.sample((sample + 1) * TS)[0] == list(measured)
    assert reference.active(sample + 1) is None


def test_mismatched_tolerances_are_refused():
    with pytest.raises(ValueError, match='one entry per joint'):
        TrajectoryTolerances((StateTolerance(),), ())
    with pytest.raises(ValueError, match='1 tolerances for 2 joints'):
        ToleranceEvaluator(TrajectoryTolerances((StateTolerance(),), (StateTolerance(),)),
                           JOINTS, TS)
