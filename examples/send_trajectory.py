r"""Send a trajectory to a running dsmc_controller and wait for its outcome, as a user's code does.

    python examples/send_trajectory.py                       # a small move of the paper's arm
    python examples/send_trajectory.py --file config/trajectories/ur5_pick_place.yaml

The controller must run with `reference_type: joint_trajectory` (docs/trajectories.md). The
script publishes one trajectory_msgs/JointTrajectory on /dsmc_controller/joint_trajectory (a
zero stamp: it starts at the controller's next sample) and prints every event of
/dsmc_controller/trajectory_outcome until the trajectory succeeded, was aborted, failed or was
refused. Exit 0 on success, 1 otherwise. On a ROS 2 machine the same message can be sent with

    ros2 topic pub --once /dsmc_controller/joint_trajectory trajectory_msgs/msg/JointTrajectory \\
      "{joint_names: [joint1, joint2], points: [{positions: [1.1, 0.9],
        velocities: [0.0, 0.0], time_from_start: {sec: 2}}]}"
"""
from __future__ import annotations

import argparse
from collections.abc import Sequence
import sys
import time

from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray
import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

FINAL = ('succeeded', 'aborted', 'failed', 'rejected', 'preempted')
OUTCOME_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)


def message_from_file(path: str) -> JointTrajectory:
    """Read a trajectory file (YAML or CSV, docs/trajectories.md) into a message."""
    from dsmc_ros.params.trajectory_files import read_trajectory_file
    trajectory = read_trajectory_file(path).trajectory
    message = JointTrajectory(joint_names=list(trajectory.joint_names))
    for point in trajectory.points:
        nanoseconds = round(point.time_from_start * 1e9)
        message.points.append(JointTrajectoryPoint(
            positions=list(point.positions), velocities=list(point.velocities),
            accelerations=list(point.accelerations),
            time_from_start=Duration(sec=nanoseconds // 10**9, nanosec=nanoseconds % 10**9)))
    return message


def small_move() -> JointTrajectory:
    """Return a 2 s move of the paper's arm to (1.1, 0.9) rad, at rest there."""
    return JointTrajectory(joint_names=['joint1', 'joint2'], points=[JointTrajectoryPoint(
        positions=[1.1, 0.9], velocities=[0.0, 0.0], time_from_start=Duration(sec=2))])


def main(argv: Sequence[str] | None = None) -> int:
    """Publish the trajectory, print its outcomes; return 0 if it succeeded."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--file', help='trajectory file (YAML or CSV); default: a small move')
    parser.add_argument('--controller', default='dsmc_controller', help='controller node name')
    parser.add_argument('--timeout', type=float, default=60.0, help='wall time to wait [s]')
    args = parser.parse_args(argv)
    message = small_move() if args.file is None else message_from_file(args.file)
    rclpy.init()
    node = rclpy.create_node('send_trajectory')
    events: list[dict[str, str]] = []

    def on_outcome(array: DiagnosticArray) -> None:
        for status in array.status:
            events.append({kv.key: kv.value for kv in status.values} | {'text': status.message})

    node.create_subscription(DiagnosticArray, f'/{args.controller}/trajectory_outcome',
                             on_outcome, OUTCOME_QOS)
    publisher = node.create_publisher(JointTrajectory, f'/{args.controller}/joint_trajectory', 10)
    deadline = time.monotonic() + args.timeout
    try:
        while publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
        if publisher.get_subscription_count() == 0:
            print(f'no {args.controller} takes trajectories (reference_type joint_trajectory?)',
                  file=sys.stderr)
            return 1
        rclpy.spin_once(node, timeout_sec=0.5)  # the history of earlier trajectories
        seen = len(events)
        publisher.publish(message)
        mine: str | None = None
        while time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
            for event in events[seen:]:
                seen += 1
                if mine is None and event['outcome'] in ('accepted', 'rejected'):
                    mine = event['trajectory_id'] or '-'
                if event['trajectory_id'] in (mine, '') or event['outcome'] == 'accepted':
                    print(event['text'])
                if mine is not None and event['trajectory_id'] in (mine, '-', '') and (
                        event['outcome'] in FINAL):
                    return 0 if event['outcome'] == 'succeeded' else 1
        print('no outcome before the timeout', file=sys.stderr)
        return 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
