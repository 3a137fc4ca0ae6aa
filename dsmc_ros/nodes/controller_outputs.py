"""The controller's answer to a state: its four topics, for n joints, signed with the run key.

Per answered state k, each stamped with state k's stamp (dsmc_ros.interface):

- `joint_commands` (sensor_msgs/JointState): effort = tau(k) [N m] by joint name, in `joints`
  order; the stamp names the state it answers;
- `effort_controller/commands` (std_msgs/Float64MultiArray): tau(k) in `joints` order (the
  ros2_control convention; with a run key its first layout dimension, size and stride n,
  carries the answered stamp and the tag);
- `~/reference` (JointState): position qd(k), velocity dqd(k), effort ddqd(k);
- `~/sliding_surface` (JointState): position = sigma(k) per joint.

The three JointStates and the Float64MultiArray are written as CDR bytes and published as
such (dsmc_ros.cdr: no conversion of a message by rclpy); the reference and the sliding
surface, and the effort command, only while something subscribes to them. The publishers
exist from the start; the writers once the joints are known (`set_joints`: a controller that
waits for the plant's robot_description learns them from it), so subscribers such as a
recorder have matched them by the time the first state is answered.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from .authentication import COMMAND, EFFORT_COMMAND, NodeKey, REFERENCE_OUT, SIGMA_OUT
from .glue import stream_qos, subscribing_nodes
from ..cdr.joint_state import JointStateWriter
from ..cdr.multi_array import MultiArrayWriter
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
        self._node = node
        self.set_joints(())

    def set_joints(self, joints: Sequence[str]) -> None:
        """Make the writers of these joints (in the order of the controller's math)."""
        count = len(joints)
        key = self._key
        self._count = count
        self._names = tuple(joints)
        self._command_writer = JointStateWriter(joints, (0, 0, count))
        self._reference_writer = JointStateWriter(joints, (count, count, count))
        self._sigma_writer = JointStateWriter(joints, (count, 0, 0))
        self.command_effort: tuple[float, ...] = (0.0,) * count
        """The torque of the last answer [N m]."""
        self._command = b''
        # with a key its first dimension (size and stride n) has the tag in its label
        self._effort_writer = MultiArrayWriter(count, with_dimension=key.enabled)
        self._effort = b''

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

    def subscribed_by(self, name: str) -> bool:
        """Return True if a node named `name` subscribes every answer topic (in the graph).

        The counts of `matched` alone are made up by anyone's subscriptions: a plot of the
        reference started before the run let the controller answer before the recorder had
        matched, and the bag would lack those answers.
        """
        return all(subscribing_nodes(self._node, publisher, name) for publisher in self.publishers)

    def publish(self, stamp: Any, answer: Sequence[float], row: Sequence[float]) -> None:
        """Publish the answer (tau, sigma: n each) to the state of `stamp` (sec, nanosec).

        `row` is the reference at that sample: qd, dqd, ddqd (n each).
        """
        count = self._count
        key = self._key
        names = self._names
        sec, nanosec = stamp.sec, stamp.nanosec
        effort = self.command_effort = tuple(answer[:count])
        self._command = self._command_writer.write(
            sec, nanosec, key.joint_state_tag(COMMAND, sec, nanosec, names, (), (), effort),
            (), (), effort)
        self.command_publisher.publish(self._command)
        self._effort = b''  # (a resend sends only this answer's)
        if self.effort_publisher.get_subscription_count():
            self._effort = self._effort_writer.write(
                key.effort_label(EFFORT_COMMAND, sec, nanosec, effort), effort)
            self.effort_publisher.publish(self._effort)
        # Nobody listening (no recorder, no plot): skip the serialisation of the two topics
        # analysis uses; a volatile late subscriber would not get old samples anyway.
        if self.reference_publisher.get_subscription_count():
            position, velocity = row[:count], row[count:2 * count]
            acceleration = row[2 * count:3 * count]
            self.reference_publisher.publish(self._reference_writer.write(
                sec, nanosec, key.joint_state_tag(REFERENCE_OUT, sec, nanosec, names, position,
                                                  velocity, acceleration),
                position, velocity, acceleration))
        if self.sigma_publisher.get_subscription_count():
            sigma = answer[count:]
            self.sigma_publisher.publish(self._sigma_writer.write(
                sec, nanosec, key.joint_state_tag(SIGMA_OUT, sec, nanosec, names, sigma, (),
                                                  ()), sigma, (), ()))

    def resend(self) -> None:
        """Send the last answer's commands again (its state was re-published)."""
        if not self._command:
            return  # nothing answered yet
        self.command_publisher.publish(self._command)
        if self._effort and self.effort_publisher.get_subscription_count():
            self.effort_publisher.publish(self._effort)
