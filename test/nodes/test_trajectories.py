"""The controller with `reference_type: joint_trajectory`, in-process (docs/trajectories.md).

A feeder named like the plant sends joint_states one sample at a time; a commander publishes
trajectory_msgs/JointTrajectory on `dsmc_controller/joint_trajectory`. Each answered sample's
`~/controller_state` gives the reference the law used, which is compared with the core's
`TrajectoryManager` fed the same submissions offline (to the last bit). Each refusal is
counted under its own counter, reported on `~/trajectory_outcome`, and leaves the reference
as it was.
"""
from __future__ import annotations

from collections.abc import Sequence
import math
import subprocess
import sys
import time
from typing import Any

from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray
from dsmc_ros import bag
from dsmc_ros.core.trajectory_manager import TrajectoryManager
from dsmc_ros.core.trajectory_points import TrajectoryRules
from dsmc_ros.core.trajectory_spline import HoldReference
from dsmc_ros.nodes.controller import DsmcController
from dsmc_ros.nodes.glue import seconds_to_stamp, stamp_to_seconds, STATE_QOS
from dsmc_ros.nodes.recorder import Recorder
from dsmc_ros.nodes.trajectory_input import trajectory_from_message
from dsmc_ros.params import check_node_arguments, ConfigError
from harness.paths import ROOT
from harness.ros import EVENT_QOS, Harness, overrides, params_file_args, ros_harness
import pytest
import rclpy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

TS = 1e-4
"""Sample time of config/paper.yaml [s]."""
TIMEOUT = 60.0
"""Longest wait for any one condition [s]: the machine is shared and slow."""
JOINTS = ('joint1', 'joint2')
Q0 = (1.0, 0.8)
TOPIC = 'dsmc_controller/joint_trajectory'


def point(seconds: float, positions: Sequence[float], velocities: Sequence[float] = (),
          accelerations: Sequence[float] = (), effort: Sequence[float] = ()
          ) -> JointTrajectoryPoint:
    nanoseconds = round(seconds * 1e9)
    return JointTrajectoryPoint(
        positions=[float(v) for v in positions], velocities=[float(v) for v in velocities],
        accelerations=[float(v) for v in accelerations], effort=[float(v) for v in effort],
        time_from_start=Duration(sec=nanoseconds // 10**9, nanosec=nanoseconds % 10**9))


def trajectory(names: Sequence[str], points: Sequence[JointTrajectoryPoint],
               start: float = 0.0) -> JointTrajectory:
    message = JointTrajectory(joint_names=list(names), points=list(points))
    message.header.stamp = seconds_to_stamp(start)
    return message


class TrajectoryRig:
    """A running controller following trajectories, a feeder of states, a commander."""

    def __init__(self, harness: Harness, commander: str = 'commander',
                 **parameters: Any) -> None:
        self.harness = harness
        parameters.setdefault('state_timeout', 600.0)
        parameters.setdefault('reference_type', 'joint_trajectory')
        self.node = harness.add(DsmcController(
            context=harness.context, cli_args=params_file_args(),
            parameter_overrides=overrides(**parameters)))
        self.feeder = harness.add(rclpy.create_node('dsmc_plant', context=harness.context))
        self.publisher = self.feeder.create_publisher(JointState, 'joint_states', STATE_QOS)
        self.commander = harness.add(rclpy.create_node(commander, context=harness.context))
        self.trajectories = self.commander.create_publisher(JointTrajectory, TOPIC, 100)
        self.states: list[JointTrajectory] = []
        self.outcomes: list[dict[str, str]] = []
        self.commands: list[list[float]] = []
        harness.subscribe(self.feeder, Float64MultiArray, 'effort_controller/commands',
                          lambda m: self.commands.append(list(m.data)))
        harness.subscribe(self.feeder, JointTrajectory, 'dsmc_controller/controller_state',
                          self.states.append)
        self.feeder.create_subscription(
            DiagnosticArray, 'dsmc_controller/trajectory_outcome',
            lambda m: self.outcomes.extend(
                {kv.key: kv.value for kv in status.values} | {'message': status.message}
                for status in m.status), EVENT_QOS)
        node = self.node
        assert harness.spin_until(
            lambda: node._subscription.get_publisher_count() >= 1
            and node.trajectory.subscription.get_publisher_count() >= 1
            and self.publisher.get_subscription_count() >= 1
            and node.trajectory.state_publisher.get_subscription_count() >= 1
            and node._effort_publisher.get_subscription_count() >= 1, timeout=TIMEOUT)
        self.next_sample = 0
        manager_rules = node.trajectory.settings.rules
        self.offline: TrajectoryManager | None = None
        self.rules: TrajectoryRules = manager_rules

    @property
    def counts(self) -> dict[str, int]:
        return dict(self.node.diagnostics.counts)

    def publish(self, message: JointTrajectory, publisher: Any = None) -> None:
        """Publish a trajectory and wait until the controller has taken it in."""
        taken = self.node.trajectory
        before = len(taken._inbox) + len(taken._pending)
        (publisher or self.trajectories).publish(message)
        assert self.harness.spin_until(
            lambda: len(taken._inbox) + len(taken._pending) > before, timeout=TIMEOUT)

    def state(self, q: Sequence[float] = Q0, dq: Sequence[float] = (0.0, 0.0)
              ) -> JointTrajectory:
        """Send the next sample's state; return its ~/controller_state."""
        sample = self.next_sample
        message = JointState(name=list(JOINTS), position=list(q), velocity=list(dq))
        message.header.stamp = seconds_to_stamp(sample * TS)
        answered = len(self.states)
        self.publisher.publish(message)
        assert self.harness.spin_until(lambda: len(self.states) > answered, timeout=TIMEOUT)
        state = self.states[-1]
        assert round(stamp_to_seconds(state.header.stamp) / TS) == sample
        self.next_sample += 1
        return state

    def expect(self, state: JointTrajectory, sample: int) -> None:
        """Check that `state`'s reference is the offline manager's at `sample`, bit for bit."""
        assert self.offline is not None
        position, velocity, acceleration = self.offline.sample(sample * TS)
        reference = state.points[0]
        assert list(reference.positions) == list(position)
        assert list(reference.velocities) == list(velocity)
        assert list(reference.accelerations) == list(acceleration)


def test_with_no_trajectory_it_holds_the_position_measured_at_start_and_reports_jtc_state():
    with ros_harness() as harness:
        rig = TrajectoryRig(harness)
        first = rig.state(Q0, (0.3, -0.1))
        later = rig.state((1.01, 0.79), (0.1, 0.0))
        for state in (first, later):
            reference, feedback, error, output = state.points
            assert list(state.joint_names) == list(JOINTS)
            assert list(reference.positions) == list(Q0)
            assert list(reference.velocities) == [0.0, 0.0]
            assert list(reference.accelerations) == [0.0, 0.0]
            assert list(error.positions) == [r - q for r, q in zip(reference.positions,
                                                                   feedback.positions)]
        assert list(later.points[1].positions) == [1.01, 0.79]
        assert list(later.points[1].velocities) == [0.1, 0.0]
        assert list(later.points[3].effort) == rig.commands[-1]
        assert all(math.isfinite(v) for v in rig.commands[-1])


def test_the_sinusoid_default_has_no_trajectory_input():
    with ros_harness() as harness:
        node = harness.add(DsmcController(context=harness.context,
                                          cli_args=params_file_args()))
        assert node.trajectory is None
        assert '_answer' not in vars(node) and '_take_all' not in vars(node)  # the plain path
        assert not [name for name in node.diagnostics.counts if 'trajectory' in name]
        assert not node.get_publishers_info_by_topic('/dsmc_controller/controller_state')


def test_an_accepted_trajectory_starts_at_the_next_sample_as_the_core_samples_it():
    with ros_harness() as harness:
        rig = TrajectoryRig(harness)
        rig.state()
        rig.state()
        rig.offline = TrajectoryManager(rig.rules, TS, HoldReference(Q0))
        message = trajectory(('joint2', 'joint1'), [  # joint order is free
            point(0.001, (0.85, 1.05), (0.1, 0.2)), point(0.002, (0.9, 1.1), (0.0, 0.0))])
        rig.publish(message)
        rig.offline.submit(trajectory_from_message(message), 2)
        for sample in range(2, 25):
            rig.expect(rig.state(), sample)
        assert rig.counts['trajectories_accepted'] == 1
        assert [o['outcome'] for o in rig.outcomes][:1] == ['accepted']
        assert rig.outcomes[0]['trajectory_id'] == '1'


def test_a_nonzero_stamp_is_loop_time_and_a_trajectory_that_ended_is_refused():
    with ros_harness() as harness:
        rig = TrajectoryRig(harness)
        for _ in range(5):
            rig.state()
        rig.offline = TrajectoryManager(rig.rules, TS, HoldReference(Q0))
        # starts at t = 0.001 s = sample 10, whenever it arrives before
        later = trajectory(JOINTS, [point(0.0005, (1.05, 0.85))], start=0.001)
        rig.publish(later)
        rig.offline.submit(trajectory_from_message(later), 5)
        for sample in range(5, 20):
            rig.expect(rig.state(), sample)
        before = rig.counts
        ended = trajectory(JOINTS, [point(0.0005, (1.0, 0.8))], start=0.0001)
        rig.publish(ended)
        rig.expect(rig.state(), 20)  # the running trajectory's hold of its last point
        assert rig.counts['joint_trajectory_ended_in_past'] == (
            before['joint_trajectory_ended_in_past'] + 1)
        # the outcome comes on its own topic: wait for it (the success of `later` came first)
        assert harness.spin_until(lambda: rig.outcomes[-1]['outcome'] == 'rejected',
                                  timeout=TIMEOUT), rig.outcomes
        assert 'ended_in_past' in rig.outcomes[-1]['message']


BAD = [
    # JTC checks the joint count first: no names are too few joints (allowed: see below)
    ('partial_joints', trajectory((), [point(0.1, (1.0, 0.8))])),
    ('empty_points', trajectory(JOINTS, [])),
    ('unknown_joint', trajectory(('joint1', 'elbow'), [point(0.1, (1.0, 0.8))])),
    ('partial_joints', trajectory(('joint1',), [point(0.1, (1.0,))])),
    ('duplicate_joint', trajectory(('joint1', 'joint1'), [point(0.1, (1.0, 0.8))])),
    ('not_increasing', trajectory(JOINTS, [point(0.2, (1.0, 0.8)), point(0.2, (1.1, 0.8))])),
    ('size_mismatch', trajectory(JOINTS, [point(0.1, (1.0,))])),
    ('size_mismatch', trajectory(JOINTS, [point(0.1, (1.0, 0.8), (0.0,))])),
    ('non_finite', trajectory(JOINTS, [point(0.1, (1.0, math.nan))])),
    ('non_finite', trajectory(JOINTS, [
        point(0.1, (1.0, 0.8), (0.0, 0.0), (math.inf, 0.0))])),
    ('nonzero_end_velocity', trajectory(JOINTS, [point(0.1, (1.0, 0.8), (0.1, 0.0))])),
    ('effort', trajectory(JOINTS, [point(0.1, (1.0, 0.8), effort=(1.0, 1.0))])),
    ('acceleration_without_velocity',
     trajectory(JOINTS, [point(0.1, (1.0, 0.8), accelerations=(0.0, 0.0))])),
    ('bad_time', trajectory(JOINTS, [point(-0.1, (1.0, 0.8))])),
    ('ended_in_past', trajectory(JOINTS, [point(0.0001, (1.0, 0.8))], start=0.0001)),
]


def test_every_rejection_is_counted_reported_and_leaves_the_running_trajectory():
    with ros_harness() as harness:
        rig = TrajectoryRig(harness)
        for _ in range(3):
            rig.state()
        rig.offline = TrajectoryManager(rig.rules, TS, HoldReference(Q0))
        good = trajectory(JOINTS, [point(0.01, (1.1, 0.9))])
        rig.publish(good)
        rig.offline.submit(trajectory_from_message(good), 3)
        rig.expect(rig.state(), 3)
        for kind, message in BAD:
            before = rig.counts
            outcomes = len(rig.outcomes)
            rig.publish(message)
            sample = rig.next_sample
            rig.expect(rig.state(), sample)  # the running trajectory, untouched
            changed = {key: rig.counts[key] - before.get(key, 0) for key in rig.counts
                       if rig.counts[key] != before.get(key, 0)}
            assert changed == {f'joint_trajectory_{kind}': 1}, kind
            assert harness.spin_until(lambda: len(rig.outcomes) > outcomes, timeout=TIMEOUT)
            assert rig.outcomes[-1]['outcome'] == 'rejected'
            assert rig.outcomes[-1]['trajectory_id'] == ''
            assert kind in rig.outcomes[-1]['message']
        assert rig.counts['trajectories_accepted'] == 1


def test_partial_joints_when_allowed_hold_the_others():
    with ros_harness() as harness:
        rig = TrajectoryRig(harness, allow_partial_joints_goal=True)
        rig.state()
        rig.offline = TrajectoryManager(rig.rules, TS, HoldReference(Q0))
        rig.publish(trajectory((), [point(0.1, ())]))
        rig.expect(rig.state(), 1)
        assert rig.counts['joint_trajectory_empty_joint_names'] == 1
        partial = trajectory(('joint2',), [point(0.001, (0.9,))])
        rig.publish(partial)
        rig.offline.submit(trajectory_from_message(partial), 2)
        for sample in range(2, 15):
            state = rig.state()
            rig.expect(state, sample)
            assert state.points[0].positions[0] == Q0[0]
        assert state.points[0].positions[1] == 0.9


def test_a_strangers_trajectory_is_refused_and_the_commanders_taken():
    with ros_harness() as harness:
        rig = TrajectoryRig(harness, trajectory_publishers=['commander'])
        stranger = harness.add(rclpy.create_node('stranger', context=harness.context))
        forged = stranger.create_publisher(JointTrajectory, TOPIC, 100)
        assert harness.spin_until(
            lambda: rig.node.trajectory.subscription.get_publisher_count() >= 2,
            timeout=TIMEOUT)
        rig.state()
        rig.offline = TrajectoryManager(rig.rules, TS, HoldReference(Q0))
        rig.publish(trajectory(JOINTS, [point(0.001, (0.0, 0.0))]), forged)
        rig.expect(rig.state(), 1)  # still the hold
        assert rig.counts['joint_trajectory_publisher'] == 1
        assert harness.spin_until(  # the outcome comes on its own topic
            lambda: rig.outcomes and 'stranger' in rig.outcomes[-1]['message'],
            timeout=TIMEOUT), rig.outcomes
        good = trajectory(JOINTS, [point(0.001, (1.1, 0.9))])
        rig.publish(good)
        rig.offline.submit(trajectory_from_message(good), 2)
        for sample in range(2, 6):
            rig.expect(rig.state(), sample)
        assert rig.counts['trajectories_accepted'] == 1


def test_a_flood_submits_only_the_newest_valid_trajectory_of_a_sample():
    with ros_harness() as harness:
        rig = TrajectoryRig(harness)
        rig.state()
        rig.offline = TrajectoryManager(rig.rules, TS, HoldReference(Q0))
        flood = [trajectory(JOINTS, [point(0.001, (1.0 + 0.01 * i, 0.8))]) for i in range(5)]
        flood.append(trajectory(JOINTS, [point(0.001, (math.nan, 0.8))]))  # newest: invalid
        for message in flood:
            rig.publish(message)
        rig.offline.submit(trajectory_from_message(flood[4]), 1)
        for sample in range(1, 15):
            rig.expect(rig.state(), sample)
        counts = rig.counts
        assert counts['trajectories_accepted'] == 1
        assert counts['joint_trajectory_superseded'] == 4
        assert counts['joint_trajectory_non_finite'] == 1


@pytest.mark.parametrize('tolerance', [{'constraints.trajectory': 0.05},
                                       {'constraints.joint1.trajectory': 0.05}])  # JTC's
def test_a_path_tolerance_violation_aborts_and_holds_the_measured_position(tolerance):
    with ros_harness() as harness:
        rig = TrajectoryRig(harness, **tolerance)
        for name in ('constraints.joint1.trajectory', 'constraints.joint2.goal'):
            assert rig.node.get_parameter(name).value == tolerance.get(name, 0.0)
            assert rig.node.describe_parameter(name).read_only
        rig.state()
        good = trajectory(JOINTS, [point(0.01, (1.1, 0.9))])
        rig.publish(good)
        rig.state()  # within: the trajectory runs
        far = (1.2, 0.8)  # 0.2 rad off the reference of joint1
        rig.state(far)
        assert harness.spin_until(
            lambda: [o['outcome'] for o in rig.outcomes] == ['accepted', 'aborted'],
            timeout=TIMEOUT), rig.outcomes
        aborted = rig.outcomes[-1]
        assert aborted['trajectory_id'] == '1' and aborted['error_code'] == '-4'
        assert 'joint1' in aborted['message']
        held = rig.state()
        assert list(held.points[0].positions) == list(far)
        assert list(held.points[0].velocities) == [0.0, 0.0]
        assert rig.counts['trajectories_aborted'] == 1


def test_the_goal_is_reported_reached_with_the_trajectorys_id():
    with ros_harness() as harness:
        rig = TrajectoryRig(harness, **{'constraints.goal': 0.01})
        rig.state()
        rig.publish(trajectory(JOINTS, [point(0.0003, (1.001, 0.8))]))
        for _ in range(6):
            rig.state((1.001, 0.8))
        assert harness.spin_until(
            lambda: [o['outcome'] for o in rig.outcomes] == ['accepted', 'succeeded'],
            timeout=TIMEOUT), rig.outcomes
        assert rig.outcomes[-1]['trajectory_id'] == '1'
        assert rig.outcomes[-1]['error_code'] == '0'


def test_the_sinusoids_parameters_are_refused_live_with_a_reason():
    with ros_harness() as harness:
        # the sinusoid's arrays are not used, so their length does not matter (a UR5's
        # params file leaves the paper's two values)
        rig = TrajectoryRig(harness, reference_offset=[1.0])
        result = rig.node.set_parameters([rclpy.parameter.Parameter(
            'reference_amplitude', value=[0.1, 0.1])])[0]
        assert not result.successful
        assert 'reference_type is joint_trajectory' in result.reason
        result = rig.node.set_parameters([rclpy.parameter.Parameter('eta_eq', value=20.0)])[0]
        assert result.successful, result.reason
        assert rig.node.controller.gains.eta_eq == 20.0


@pytest.mark.parametrize('assignment', ['interpolation_method:=cubic',
                                        'constraints.goal_time:=-1.0',
                                        'reference_type:=sine',
                                        'trajectory_file:=/nonexistent/waypoints.csv'])
def test_bad_trajectory_parameters_stop_the_start_with_a_reason(assignment):
    # what the node process checks before rclpy.init (exit 2 with this line)
    name = assignment.split(':=')[0]
    with pytest.raises(ConfigError, match=name.split('.')[-1] if 'file' not in name
                       else 'waypoints.csv'):
        check_node_arguments([*params_file_args(), '-p', 'reference_type:=joint_trajectory',
                              '-p', assignment], 'dsmc_controller')


def test_the_example_script_sends_a_trajectory_and_reports_its_success(tmp_path):
    waypoints = tmp_path / 'move.csv'
    waypoints.write_text('time_from_start,joint1,joint2\n0.0005,1.01,0.81\n0.001,1.02,0.82\n')
    with ros_harness() as harness:
        rig = TrajectoryRig(harness, **{'constraints.goal': 0.001})
        rig.state()
        script = subprocess.Popen(
            [sys.executable, str(ROOT / 'examples' / 'send_trajectory.py'), '--file',
             str(waypoints), '--timeout', '60'], stdout=subprocess.PIPE, text=True)
        try:
            deadline = time.monotonic() + TIMEOUT
            while script.poll() is None and time.monotonic() < deadline:
                reference = rig.states[-1].points[0].positions
                rig.state(list(reference))  # a perfect plant: the goal is reached
                harness.spin_for(0.01)
            output = script.communicate(timeout=TIMEOUT)[0]
        finally:
            if script.poll() is None:
                script.kill()
                script.wait()
        assert script.returncode == 0, output
        assert 'trajectory 1 accepted' in output and 'trajectory 1 succeeded' in output


def test_a_trajectory_of_100000_points_is_taken_and_one_more_is_refused():
    with ros_harness() as harness:
        rig = TrajectoryRig(harness)
        rig.state()
        points = [point(0.001 * (i + 1), (1.0 + 1e-7 * i, 0.8)) for i in range(100_001)]
        rig.publish(trajectory(JOINTS, points))
        rig.state()
        assert rig.counts['joint_trajectory_too_many_points'] == 1
        assert harness.spin_until(lambda: rig.outcomes and 'too_many_points' in rig.outcomes[-1][
            'message'], timeout=TIMEOUT)
        rig.offline = TrajectoryManager(rig.rules, TS, HoldReference(Q0))
        largest = trajectory(JOINTS, points[:100_000])
        rig.publish(largest)
        rig.offline.submit(trajectory_from_message(largest), 2)
        for sample in range(2, 30):
            rig.expect(rig.state(), sample)
        assert rig.counts['trajectories_accepted'] == 1
        taken = rig.node.trajectory
        assert not taken._inbox and taken._inbox_bytes == 0  # nothing kept but the manager's
        assert len(taken.manager._pieces) <= 2


def test_the_recorder_records_the_trajectory_topics_by_default(tmp_path):
    with ros_harness() as harness:
        rig = TrajectoryRig(harness)
        recorder = Recorder(context=harness.context, parameter_overrides=overrides(
            bag_path=str(tmp_path / 'bag')))
        try:
            def serve_until(condition: Any) -> bool:
                deadline = time.monotonic() + TIMEOUT
                while not condition() and time.monotonic() < deadline:
                    recorder.take_pending()
                    recorder.housekeeping()
                    harness.spin_some()
                return condition()

            taken = rig.node.trajectory
            assert serve_until(lambda: taken.subscription.get_publisher_count() >= 1
                               and taken.state_publisher.get_subscription_count() >= 2
                               and rig.trajectories.get_subscription_count() >= 2)
            rig.state()
            message = trajectory(JOINTS, [point(0.001, (1.1, 0.9))])
            rig.publish(message)
            for _ in range(3):
                rig.state()
            counts = {'/dsmc_controller/joint_trajectory': 1,
                      '/dsmc_controller/controller_state': 4,
                      '/dsmc_controller/trajectory_outcome': 1}
            assert serve_until(lambda: all(recorder.message_counts.get(topic) == count
                                           for topic, count in counts.items())), (
                recorder.message_counts)
        finally:
            recorder.close()
            recorder.destroy_node()
    recorded = bag.read_bag(tmp_path / 'bag')
    sent = recorded['/dsmc_controller/joint_trajectory'][0][1]
    assert list(sent.points[0].positions) == [1.1, 0.9]
    states = [m for _, m in recorded['/dsmc_controller/controller_state']]
    assert [list(s.points[0].positions) for s in states] == [
        list(s.points[0].positions) for s in rig.states]
