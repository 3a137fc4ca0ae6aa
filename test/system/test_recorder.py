"""The dsmc_recorder process: stopped by signals or killed, its bag against what was published.

The tests start ``python -m dsmc_ros.nodes.recorder``, publish known messages from this process,
stop the recorder with a signal (or kill it) and compare the bag with what was published, byte
by byte. Every process is killed and reaped in ``finally``.
"""
from __future__ import annotations

import os
from pathlib import Path
import signal
import time
from typing import Any

import conftest
from dsmc_ros import bag
from dsmc_ros import interface
from dsmc_ros.nodes import process as node_process
from dsmc_ros.nodes import recorder as recorder_node
from harness.processes import MESSAGES_PER_TOPIC, PROCESS_TIMEOUT, recorder_process
from harness.processes import USER_FASTDDS_PROFILE
from harness.ros import command, joint_state, PUBLISHER_QOS, ros_context
import pytest
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
import yaml


def wait_until(condition: Any, timeout: float, step: float = 0.01) -> bool:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(step)
    return True


def publish_known_messages(
    context: Context, after_publishing: Any = lambda: None,
    before_publishing: Any = lambda: None,
) -> dict[str, list[bytes]]:
    """Publish MESSAGES_PER_TOPIC states and commands once the recorder listens.

    Calls ``before_publishing()`` once our publishers see the recorder's subscriptions, and
    ``after_publishing()`` right after the last publish, then waits until every message is
    acknowledged (the publisher stays alive for retransmissions meanwhile).

    The messages are serialized here (rclpy.serialization.serialize_message) and these bytes
    are published (publish_raw), so the test knows every byte on the wire, including the CDR
    alignment padding, which serialize_message does not clear (it holds leftover memory, while
    a typed publish() sends zeros there). A recorder that decoded and re-encoded anything would
    change those bytes.

    Returns the published bytes, per fully qualified topic.
    """
    node = Node('recorder_test_publisher', context=context)
    try:
        states = node.create_publisher(JointState, 'joint_states', PUBLISHER_QOS)
        commands = node.create_publisher(Float64MultiArray, 'effort_controller/commands',
                                         PUBLISHER_QOS)
        assert wait_until(lambda: states.get_subscription_count() >= 1
                          and commands.get_subscription_count() >= 1, PROCESS_TIMEOUT)
        before_publishing()
        published: dict[str, list[bytes]] = {'/joint_states': [],
                                             '/effort_controller/commands': []}
        for k in range(MESSAGES_PER_TOPIC):
            state, torque = serialize_message(joint_state(k)), serialize_message(command(k))
            states.publish(state)
            commands.publish(torque)
            published['/joint_states'].append(state)
            published['/effort_controller/commands'].append(torque)
        after_publishing()
        assert states.wait_for_all_acked(Duration(seconds=PROCESS_TIMEOUT))
        assert commands.wait_for_all_acked(Duration(seconds=PROCESS_TIMEOUT))
        return published
    finally:
        node.destroy_node()


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
@pytest.mark.parametrize('stop_signal', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_signal_stops_cleanly_with_every_published_message_in_the_bag(
        tmp_path: Path, ros_env: dict[str, str], fresh_domain_id: int, storage: str,
        stop_signal: int) -> None:
    bag_path = tmp_path / 'bag'
    start_ns = time.time_ns()
    with recorder_process(ros_env, tmp_path, '-p', f'bag_path:={bag_path}',
                          '-p', f'storage:={storage}') as recorder:
        recorder.wait_for_line(interface.RECORDER_READY_PREFIX)
        with ros_context(fresh_domain_id) as context:
            # Signal right after the last publish: messages still queued or on their way must
            # be taken before the bag is closed. (The burst fits the receive queue of the
            # recorder's Fast DDS profile, and this process's writers resend within 0.1 s
            # (conftest.py): with Fast DDS's defaults a busy recorder dropped part of it, resent
            # 3 s later, after the bag was closed.)
            # Matching is two-sided: wait until the recorder's readers have matched our writers
            # too (a reader drops samples of a writer it has not matched yet).
            published = publish_known_messages(
                context, lambda: recorder.process.send_signal(stop_signal),
                before_publishing=lambda: recorder.wait_for_lines({
                    interface.format_matched_line('/joint_states', 1),
                    interface.format_matched_line('/effort_controller/commands', 1)}))
            assert recorder.process.wait(timeout=PROCESS_TIMEOUT) == 0, recorder.stderr()
    end_ns = time.time_ns()

    info = yaml.safe_load((bag_path / 'metadata.yaml').read_text())
    assert info['rosbag2_bagfile_information']['version'] == 9
    assert info['rosbag2_bagfile_information']['storage_identifier'] == storage
    recorded = bag.read_raw(bag_path)
    # Every default topic is in the bag, fully qualified, also those nobody published.
    assert set(recorded) == {'/' + t.lstrip('/') for t in recorder_node.DEFAULT_TOPICS}
    for topic, messages in published.items():
        assert len(recorded[topic]) == MESSAGES_PER_TOPIC
        assert [data for _, data in recorded[topic]] == messages  # byte-identical, in order
        stamps = [stamp for stamp, _ in recorded[topic]]
        assert stamps == sorted(stamps)
        assert start_ns <= stamps[0] and stamps[-1] <= end_ns  # wall-clock receive time
    assert bag.topic_types(bag_path)['/joint_states'] == 'sensor_msgs/msg/JointState'
    decoded = bag.read_bag(bag_path, topics=['/joint_states', '/effort_controller/commands'])
    assert [list(m.position) for _, m in decoded['/joint_states'][:2]] == [[0.0, -0.5],
                                                                           [0.001, -0.5]]
    assert [m.layout.data_offset for _, m in decoded['/effort_controller/commands']] == list(
        range(MESSAGES_PER_TOPIC))
    assert f'with {sum(bag.message_counts(bag_path).values())} messages' in recorder.stderr()


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_sigkill_after_a_flush_loses_nothing_once_repaired(
        tmp_path: Path, ros_env: dict[str, str], fresh_domain_id: int, storage: str) -> None:
    bag_path = tmp_path / 'killed'
    with recorder_process(ros_env, tmp_path, '-p', f'bag_path:={bag_path}',
                          '-p', f'storage:={storage}', '-p', 'flush_period:=0.1') as recorder:
        recorder.wait_for_line(interface.RECORDER_READY_PREFIX)
        with ros_context(fresh_domain_id) as context:
            published = publish_known_messages(context)
        time.sleep(0.5)  # several flush periods
        assert recorder.stop(signal.SIGKILL) == -signal.SIGKILL
    with pytest.raises(bag.IncompleteBagError):
        bag.read_raw(bag_path)
    report = bag.repair(bag_path)
    recorded = bag.read_raw(bag_path)
    for topic, messages in published.items():
        assert report.message_counts[topic] == MESSAGES_PER_TOPIC
        assert [data for _, data in recorded[topic]] == messages


def test_unknown_storage_is_a_parameter_error_exit_code_2(tmp_path: Path,
                                                          ros_env: dict[str, str]) -> None:
    with recorder_process(ros_env, tmp_path, '-p', f'bag_path:={tmp_path / "x"}',
                          '-p', 'storage:=rosbag1') as recorder:
        assert recorder.process.wait(timeout=PROCESS_TIMEOUT) == 2
        errors = [line for line in recorder.stderr().splitlines() if line.strip()]
        assert errors == ['dsmc_recorder: error -p storage:=rosbag1: dsmc_recorder: storage '
                          "must be one of mcap, sqlite3, got 'rosbag1'"], errors
    assert not (tmp_path / 'x').exists()


def recorder_start_output(env: dict[str, str], cwd: Path, *arguments: str) -> tuple[str, str]:
    """Start a recorder, stop it with SIGINT; return its (stdout, stderr)."""
    with recorder_process(env, cwd, '-p', f'bag_path:={cwd / "bag"}', *arguments) as recorder:
        recorder.wait_for_line(interface.RECORDER_READY_PREFIX)
        assert recorder.stop(signal.SIGINT) == 0
        stderr = recorder.stderr()  # joins the reader threads
        return '\n'.join(recorder.stdout_history), stderr


def test_recorder_process_loads_its_fastdds_profile_unless_the_user_has_one(
        tmp_path: Path, ros_env: dict[str, str]) -> None:
    """Fast DDS parses the packaged profiles without error; a user's profile is used instead.

    The recorder's default is the UDP-only profile (shared_memory false), the nodes' profile
    with shared_memory true.

    (Fast DDS prints XML errors, e.g. an element it does not know, on stdout as XMLPARSER
    errors and goes on with its defaults.)
    """
    for variable in node_process.FASTDDS_USER_VARIABLES:
        ros_env.pop(variable, None)
    (tmp_path / 'udp').mkdir()
    stdout, stderr = recorder_start_output(ros_env, tmp_path / 'udp')
    assert f'Fast DDS profile {node_process.FASTDDS_UDP_PROFILE}: UDP' in stderr
    assert 'XMLPARSER' not in stdout + stderr, stdout
    (tmp_path / 'shm').mkdir()
    stdout, stderr = recorder_start_output(ros_env, tmp_path / 'shm',
                                           '-p', 'shared_memory:=true')
    assert f'Fast DDS profile {node_process.FASTDDS_PROFILE}' in stderr
    assert 'XMLPARSER' not in stdout + stderr, stdout

    user_profile = tmp_path / 'user_profile.xml'
    user_profile.write_text(USER_FASTDDS_PROFILE)
    (tmp_path / 'users').mkdir()
    stdout, stderr = recorder_start_output(
        dict(ros_env, FASTRTPS_DEFAULT_PROFILES_FILE=str(user_profile)), tmp_path / 'users')
    assert 'FASTRTPS_DEFAULT_PROFILES_FILE is set' in stderr
    assert 'XMLPARSER' not in stdout + stderr, stdout


def test_the_test_process_fastdds_profile_parses(tmp_path: Path, ros_env: dict[str, str]) -> None:
    """conftest.py loads test/fastdds_test_process.xml into this process: Fast DDS accepts it."""
    expected, _ = node_process.fastdds_profile_to_use(
        os.environ, Path.cwd(), profile=conftest.TEST_PROCESS_FASTDDS_PROFILE)
    assert conftest.TEST_PROCESS_PROFILE_LOADED == (expected is not None)
    stdout, stderr = recorder_start_output(
        dict(ros_env, FASTRTPS_DEFAULT_PROFILES_FILE=str(conftest.TEST_PROCESS_FASTDDS_PROFILE)),
        tmp_path)
    assert 'XMLPARSER' not in stdout + stderr, stdout
