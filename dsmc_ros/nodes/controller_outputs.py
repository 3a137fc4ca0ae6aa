"""The controller's answer to a state: its four topics, for n joints, signed with the run key.

Per answered state k, each stamped with state k's stamp (dsmc_ros.interface):

- `joint_commands` (sensor_msgs/JointState): effort = tau(k) [N m] by joint name, in `joints`
  order; the stamp names the state it answers;
- `effort_controller/commands` (std_msgs/Float64MultiArray): tau(k) in `joints` order (the
  ros2_control convention; with a run key its first layout dimension, size and stride n,
  carries the answered stamp and the tag);
- `~/reference` (JointState): position qd(k), velocity dqd(k), effort ddqd(k);
- `~/sliding_surface` (JointState): position = sigma(k) per joint.

The command message is made once and written in place (item by item: no conversion of a new
list); the other three are filled only while something subscribes to them. The publishers
exist from the start; the messages once the joints are known (`set_joints`: a controller that
waits for the plant's robot_description learns them from it), so subscribers such as a
recorder have matched them by the time the first state is answered.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from builtin_interfaces.msg import Time
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from .authentication import COMMAND, EFFORT_COMMAND, NodeKey, REFERENCE_OUT, SIGMA_OUT
from .glue import stream_qos
from ..interface import EFFORT_COMMANDS, JOINT_COMMANDS, REFERENCE, SLIDING_SURFACE


class AnswerOutput:
    """The publishers and messages of the controller's answers.

    Args:
        node: The controller.
        history: `publish_history` [samples].
        key: Its run key.
        on_command_matched: Called with rclpy's matched info when the command publisher's
            subscriptions change (a restarted plant's subscription).

    """

    def __init__(self, node: Node, history: int, key: NodeKey,
                 on_command_matched: Callable[[Any], None]) -> None:
        stream = stream_qos(history)
        self.command_publisher = node.create_publisher(
            JointState, JOINT_COMMANDS.name, stream,
            event_callbacks=PublisherEventCallbacks(matched=on_command_matched))
        self.effort_publisher = node.create_publisher(
            Float64MultiArray, EFFORT_COMMANDS.name, stream)
        self.reference_publisher = node.create_publisher(
            JointState, REFERENCE.published_as, stream)
        self.sigma_publisher = node.create_publisher(
            JointState, SLIDING_SURFACE.published_as, stream)
        self._key = key
        self.set_joints(())

    def set_joints(self, joints: Sequence[str]) -> None:
        """Make the messages of these joints (in the order of the controller's math)."""
        count = len(joints)
        key = self._key
        self._count = count
        self.command = JointState(name=list(joints), effort=[0.0] * count)
        self.effort = Float64MultiArray()
        if key.enabled:  # its first dimension's label carries the tag (dsmc_ros.runkey)
            self.effort.layout.dim = [MultiArrayDimension(label='', size=count, stride=count)]
        self._reference = JointState(name=list(joints))
        self._sigma = JointState(name=list(joints))

    @property
    def publishers(self) -> tuple[Any, ...]:
        """Every publisher of the answers (their acknowledgements are awaited at the end)."""
        return (self.command_publisher, self.reference_publisher, self.sigma_publisher,
                self.effort_publisher)

    def matched(self, wanted: int) -> bool:
        """Return True once `wanted` subscribers (the plant, a recorder) have matched."""
        return (self.command_publisher.get_subscription_count()
                + self.effort_publisher.get_subscription_count() >= wanted
                and self.reference_publisher.get_subscription_count() >= wanted - 1
                and self.sigma_publisher.get_subscription_count() >= wanted - 1)

    def publish(self, stamp: Time, answer: Sequence[float], row: Sequence[float]) -> None:
        """Publish the answer (tau, sigma: n each) to the state of `stamp`.

        `row` is the reference at that sample: qd, dqd, ddqd (n each).
        """
        count = self._count
        key = self._key
        command = self.command
        command.header.stamp = stamp
        effort = command.effort
        if count == 2:
            effort[0], effort[1] = answer[0], answer[1]
        else:
            for index in range(count):
                effort[index] = answer[index]
        key.sign(COMMAND, command)
        self.command_publisher.publish(command)
        if self.effort_publisher.get_subscription_count():
            self.effort.data = list(answer[:count])
            key.sign(EFFORT_COMMAND, self.effort, (stamp.sec, stamp.nanosec))
            self.effort_publisher.publish(self.effort)
        # Nobody listening (no recorder, no plot): skip the serialisation of the two topics
        # analysis uses; a volatile late subscriber would not get old samples anyway.
        if self.reference_publisher.get_subscription_count():
            reference = self._reference
            reference.header.stamp = stamp
            reference.position = list(row[:count])
            reference.velocity = list(row[count:2 * count])
            reference.effort = list(row[2 * count:3 * count])
            key.sign(REFERENCE_OUT, reference)
            self.reference_publisher.publish(reference)
        if self.sigma_publisher.get_subscription_count():
            sigma = self._sigma
            sigma.header.stamp = stamp
            sigma.position = list(answer[count:])
            key.sign(SIGMA_OUT, sigma)
            self.sigma_publisher.publish(sigma)

    def resend(self) -> None:
        """Send the last answer's commands again (its state was re-published)."""
        self.command_publisher.publish(self.command)
        if self.effort_publisher.get_subscription_count():
            self.effort_publisher.publish(self.effort)
