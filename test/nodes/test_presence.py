"""Presence that cannot kill: forged announcements, in-process against running nodes.

A node gives way to an older instance of its name only during its start-up, and only when the
announcement comes from a node the graph names like it (or carries the run key's tag): one
forged message from a stranger stops nothing, and a running node never exits because of one.
"""
from __future__ import annotations

import time

from dsmc_ros.nodes.controller import DsmcController
from dsmc_ros.nodes.presence import ANNOUNCEMENT_TYPE, Instance, PRESENCE_QOS
from geometry_msgs.msg import PoseWithCovariance
from harness.ros import Harness, params_file_args, ros_harness
from rclpy.node import Node

TIMEOUT = 30.0


def forged(host: str = 'robot-7', started: float = 1.0) -> Instance:
    """Return an announcement of a rival that started long ago (it would take precedence)."""
    return Instance('ab' * 16, 4242, host, started)


def announce(node: Node, topic: str, instance: Instance) -> None:
    publisher = node.create_publisher(ANNOUNCEMENT_TYPE, topic, PRESENCE_QOS)
    publisher.publish(instance.to_message())


def heard_by(harness: Harness, controller: DsmcController, seconds: float = 2.0) -> list:
    """Return what the controller's presence check found over `seconds` (rivals, others)."""
    rivals = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        harness.spin_for(0.1)
        rival = controller.presence.check()
        if rival is not None:
            rivals.append(rival)
    return rivals


class FakeSigner:
    """A run key stand-in: the tag is the payload's first 16 bytes reversed."""

    def tag(self, data: bytes) -> bytes:
        return data[:16][::-1]

    def valid(self, data: bytes, tag: bytes) -> bool:
        return tag == self.tag(data)


def test_announcements_round_trip_in_a_fixed_size_message_and_text_is_shown_escaped():
    instance = Instance('0123456789abcdef' * 2, 31337, 'host-\x1b[2J\x07', 1797776000.25)
    message = instance.to_message()
    assert isinstance(message, PoseWithCovariance)
    assert Instance.from_message(message) == (instance, b'')
    signed = Instance.from_message(instance.to_message(FakeSigner()))
    assert signed is not None and FakeSigner().valid(instance.payload(), signed[1])
    assert 'host host-\\x1b[2J\\x07,' in instance.describe()
    # not an announcement: another magic, a non-integral carrier double
    other = PoseWithCovariance()
    assert Instance.from_message(other) is None
    broken = instance.to_message()
    broken.covariance[3] = 0.5
    assert Instance.from_message(broken) is None


def test_one_forged_announcement_from_a_stranger_stops_no_node():
    with ros_harness() as harness:
        controller = harness.add(DsmcController(context=harness.context,
                                                cli_args=params_file_args()))
        assert controller.presence.starting
        # an older instance's announcement, from a node that is not named dsmc_controller
        announce(harness.node('intruder'), '/dsmc_controller/_presence', forged())
        assert heard_by(harness, controller) == []
        assert controller.presence.others() == []


def test_a_real_older_node_of_the_name_is_a_rival_only_during_start_up():
    with ros_harness() as harness:
        controller = harness.add(DsmcController(context=harness.context,
                                                cli_args=params_file_args()))
        # a node that really is named dsmc_controller, and announces an older start
        twin = harness.node('dsmc_controller')
        announce(twin, '/dsmc_controller/_presence', forged())
        rivals = heard_by(harness, controller)
        assert rivals and rivals[0].pid == 4242
    with ros_harness() as harness:
        controller = harness.add(DsmcController(context=harness.context,
                                                cli_args=params_file_args()))
        controller.presence._since -= 60.0  # running for a minute: past its start-up
        assert not controller.presence.starting
        announce(harness.node('dsmc_controller'), '/dsmc_controller/_presence', forged())
        assert heard_by(harness, controller) == []
        assert [other.pid for other in controller.presence.others()] == [4242]  # seen, logged


def test_an_announcement_with_the_run_keys_tag_counts_from_any_node():
    with ros_harness() as harness:
        controller = harness.add(DsmcController(context=harness.context,
                                                cli_args=params_file_args()))
        signer = FakeSigner()
        controller.presence._signer = signer
        node = harness.node('elsewhere')
        publisher = node.create_publisher(ANNOUNCEMENT_TYPE, '/dsmc_controller/_presence',
                                          PRESENCE_QOS)
        publisher.publish(forged().to_message(signer))
        rivals = heard_by(harness, controller)
        assert rivals and rivals[0].host == 'robot-7'
