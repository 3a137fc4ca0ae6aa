"""Tests of the dsmc_recorder node: in-process with a private context, and as a process.

The process tests start ``python -m dsmc_ros.nodes.recorder``, publish known messages from this
process, stop the recorder with a signal (or kill it) and compare the bag with what was
published, byte by byte. Every process is killed and reaped in ``finally``.
"""
from __future__ import annotations

from collections.abc import Iterator
import contextlib
import os
from pathlib import Path
import queue
import signal
import subprocess
import sys
import threading
import time
from typing import Any
from xml.etree import ElementTree

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import pytest
import rclpy
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy, HistoryPolicy, qos_profile_parameter_events, QoSProfile, ReliabilityPolicy)
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
import yaml

from dsmc_ros import bag
from dsmc_ros import interface
from dsmc_ros.nodes import process as node_process
from dsmc_ros.nodes import recorder as recorder_node
from dsmc_ros.nodes.recorder import Recorder
import conftest

ROOT = Path(__file__).resolve().parents[1]
MESSAGES_PER_TOPIC = 500
PUBLISHER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                           reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.VOLATILE)
PROCESS_TIMEOUT = 30.0


def joint_state(k: int) -> JointState:
    message = JointState(name=['joint1', 'joint2'], position=[0.001 * k, -0.5],
                         velocity=[float(k), 2.0], effort=[3.0, -float(k)])
    message.header.stamp.sec, message.header.stamp.nanosec = divmod(k * 1_000_000, 10**9)
    return message


def command(k: int) -> Float64MultiArray:
    message = Float64MultiArray(data=[0.25 * k, -0.125 * k])
    message.layout.data_offset = k
    return message


# ---------------------------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------------------------

@contextlib.contextmanager
def ros_context(domain_id: int) -> Iterator[Context]:
    """A private rclpy context on `domain_id`, always shut down."""
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


class RecorderProcess:
    """`python -m dsmc_ros.nodes.recorder` with its output collected by reader threads."""

    def __init__(self, env: dict[str, str], cwd: Path, *ros_args: str) -> None:
        env = dict(env)
        env['PYTHONPATH'] = os.pathsep.join(filter(None, [str(ROOT), env.get('PYTHONPATH')]))
        self.process = subprocess.Popen(
            [sys.executable, '-m', 'dsmc_ros.nodes.recorder', '--ros-args', *ros_args],
            env=env, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.stdout_lines: queue.Queue[str] = queue.Queue()  # consumed by wait_for_line(s)
        self.stdout_history: list[str] = []  # every stdout line, kept
        self.stderr_lines: list[str] = []
        self._threads = [
            threading.Thread(target=self._read, args=(self.process.stdout, self._stdout_line),
                             daemon=True),
            threading.Thread(target=self._read, args=(self.process.stderr,
                                                      self.stderr_lines.append), daemon=True)]
        for thread in self._threads:
            thread.start()

    def _stdout_line(self, line: str) -> None:
        self.stdout_history.append(line)
        self.stdout_lines.put(line)

    @staticmethod
    def _read(stream: Any, sink: Any) -> None:
        for line in stream:
            sink(line.rstrip('\n'))

    def wait_for_line(self, expected: str, timeout: float = PROCESS_TIMEOUT) -> None:
        """Wait for a stdout line starting with `expected`."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                if self.stdout_lines.get(timeout=0.1).startswith(expected):
                    return
            except queue.Empty:
                if self.process.poll() is not None:
                    break
        raise AssertionError(f'no line {expected!r}; stderr: {self.stderr()}')

    def wait_for_lines(self, expected: set[str], timeout: float = PROCESS_TIMEOUT) -> None:
        """Wait until a stdout line starting with each of `expected` has come, in any order."""
        missing = set(expected)
        deadline = time.monotonic() + timeout
        while missing and time.monotonic() < deadline:
            try:
                line = self.stdout_lines.get(timeout=0.1)
            except queue.Empty:
                if self.process.poll() is not None:
                    break
                continue
            missing = {prefix for prefix in missing if not line.startswith(prefix)}
        if missing:
            raise AssertionError(f'no lines {sorted(missing)!r}; stderr: {self.stderr()}')

    def stop(self, signal_number: int, timeout: float = PROCESS_TIMEOUT) -> int:
        self.process.send_signal(signal_number)
        return self.process.wait(timeout=timeout)

    def stderr(self) -> str:
        for thread in self._threads:
            thread.join(timeout=1.0)
        return '\n'.join(self.stderr_lines)

    def close(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
        self.process.wait(timeout=PROCESS_TIMEOUT)
        for stream in (self.process.stdout, self.process.stderr):
            if stream is not None:
                stream.close()


@contextlib.contextmanager
def recorder_process(env: dict[str, str], cwd: Path, *ros_args: str) -> Iterator[RecorderProcess]:
    """A recorder process that is killed and reaped whatever happens."""
    recorder = RecorderProcess(env, cwd, *ros_args)
    try:
        yield recorder
    finally:
        recorder.close()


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


# ---------------------------------------------------------------------------------------------
# Process tests: signals and SIGKILL
# ---------------------------------------------------------------------------------------------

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


def test_unknown_storage_exits_with_code_1(tmp_path: Path, ros_env: dict[str, str]) -> None:
    with recorder_process(ros_env, tmp_path, '-p', f'bag_path:={tmp_path / "x"}',
                          '-p', 'storage:=rosbag1') as recorder:
        assert recorder.process.wait(timeout=PROCESS_TIMEOUT) == 1
        assert 'storage must be one of' in recorder.stderr()
    assert not (tmp_path / 'x').exists()


USER_FASTDDS_PROFILE = """<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="user_profile" is_default_profile="true"><rtps/></participant>
  </profiles>
</dds>
"""


def recorder_start_output(env: dict[str, str], cwd: Path) -> tuple[str, str]:
    """Start a recorder, stop it with SIGINT; return its (stdout, stderr)."""
    with recorder_process(env, cwd, '-p', f'bag_path:={cwd / "bag"}') as recorder:
        recorder.wait_for_line(interface.RECORDER_READY_PREFIX)
        assert recorder.stop(signal.SIGINT) == 0
        stderr = recorder.stderr()  # joins the reader threads
        return '\n'.join(recorder.stdout_history), stderr


def test_recorder_process_loads_its_fastdds_profile_unless_the_user_has_one(
        tmp_path: Path, ros_env: dict[str, str]) -> None:
    """Fast DDS parses the packaged profile without error; a user's profile is used instead.

    (Fast DDS prints XML errors, e.g. an element it does not know, on stdout as XMLPARSER
    errors and goes on with its defaults.)
    """
    for variable in node_process.FASTDDS_USER_VARIABLES:
        ros_env.pop(variable, None)
    (tmp_path / 'ours').mkdir()
    stdout, stderr = recorder_start_output(ros_env, tmp_path / 'ours')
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


def test_fastdds_profile_is_used_by_default_and_parses() -> None:
    profile, note = node_process.fastdds_profile_to_use({}, Path('/nonexistent'))
    assert profile == node_process.FASTDDS_PROFILE and str(profile) in note
    profile, _ = node_process.fastdds_profile_to_use(
        {'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp', 'FASTRTPS_DEFAULT_PROFILES_FILE': ''},
        Path('/nonexistent'))
    assert profile == node_process.FASTDDS_PROFILE  # empty variables count as unset
    root = ElementTree.parse(node_process.FASTDDS_PROFILE).getroot()
    namespace = {'dds': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    types = [element.text for element in root.iterfind('.//dds:transport_descriptor/dds:type',
                                                       namespace)]
    assert sorted(types) == ['SHM', 'UDPv4']  # Fast DDS's built-in set, deeper queues
    capacity = root.find('.//dds:port_queue_capacity', namespace)
    assert capacity is not None and int(capacity.text or '0') >= 2 * MESSAGES_PER_TOPIC


@pytest.mark.parametrize('variable', node_process.FASTDDS_USER_VARIABLES)
def test_fastdds_profile_yields_to_the_users_variables(variable: str) -> None:
    profile, note = node_process.fastdds_profile_to_use({variable: 'x'}, Path('/nonexistent'))
    assert profile is None and variable in note


def test_fastdds_profile_yields_to_a_working_directory_profile(tmp_path: Path) -> None:
    (tmp_path / node_process.FASTDDS_WORKING_DIRECTORY_PROFILE).write_text(USER_FASTDDS_PROFILE)
    profile, note = node_process.fastdds_profile_to_use({}, tmp_path)
    assert profile is None and node_process.FASTDDS_WORKING_DIRECTORY_PROFILE in note


def test_fastdds_profile_only_for_fastdds_and_when_installed(tmp_path: Path) -> None:
    profile, note = node_process.fastdds_profile_to_use(
        {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}, tmp_path)
    assert profile is None and 'rmw_cyclonedds_cpp' in note
    profile, note = node_process.fastdds_profile_to_use(
        {'RMW_IMPLEMENTATION': 'rmw_fastrtps_dynamic_cpp'}, tmp_path)
    assert profile == node_process.FASTDDS_PROFILE
    missing = tmp_path / 'missing.xml'
    profile, note = node_process.fastdds_profile_to_use({}, tmp_path, profile=missing)
    assert profile is None and 'missing' in note


# ---------------------------------------------------------------------------------------------
# In-process tests
# ---------------------------------------------------------------------------------------------

def make_recorder(context: Context, **values: Any) -> Recorder:
    return Recorder(context=context, parameter_overrides=[
        Parameter(name, value=value) for name, value in values.items()])


def record_until(recorder: Recorder, condition: Any, timeout: float = 15.0) -> bool:
    """Run the recorder's loop by hand (take, housekeeping) until condition() holds."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        if not recorder.take_pending():
            time.sleep(0.005)
        recorder.housekeeping()
    return True


def test_in_process_records_known_and_discovered_topics(
        tmp_path: Path, fresh_domain_id: int) -> None:
    with ros_context(fresh_domain_id) as context:
        recorder = make_recorder(context, bag_path=str(tmp_path / 'bag'), storage='sqlite3',
                                 topics=['joint_states', 'extra/notes'])
        publisher_node = Node('publisher', context=context)
        try:
            assert recorder.message_counts == {'/joint_states': 0}  # notes: not in the graph
            notes = publisher_node.create_publisher(String, 'extra/notes', PUBLISHER_QOS)
            states = publisher_node.create_publisher(JointState, 'joint_states', PUBLISHER_QOS)
            # The recorder finds /extra/notes in the graph (type and QoS from the publisher).
            assert record_until(recorder, lambda: notes.get_subscription_count() >= 1
                                and states.get_subscription_count() >= 1)
            for k in range(40):
                states.publish(joint_state(k))
                notes.publish(String(data=f'note {k}'))
            assert record_until(
                recorder, lambda: recorder.message_counts == {'/joint_states': 40,
                                                              '/extra/notes': 40})
        finally:
            recorder.close()
            recorder.destroy_node()
            publisher_node.destroy_node()
    recorded = bag.read_bag(tmp_path / 'bag')
    assert [m.data for _, m in recorded['/extra/notes']] == [f'note {k}' for k in range(40)]
    assert bag.topic_types(tmp_path / 'bag')['/extra/notes'] == 'std_msgs/msg/String'
    assert [list(m.velocity) for _, m in recorded['/joint_states']][:2] == [[0.0, 2.0],
                                                                            [1.0, 2.0]]


def test_late_recorder_gets_the_transient_local_mass_change(
        tmp_path: Path, fresh_domain_id: int) -> None:
    event_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                           reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.TRANSIENT_LOCAL)
    with ros_context(fresh_domain_id) as context:
        plant = Node('dsmc_plant', context=context)
        recorder = None
        try:
            mass_change = plant.create_publisher(DiagnosticArray, '~/mass_change', event_qos)
            event = DiagnosticArray(status=[DiagnosticStatus(
                name='dsmc_plant/payload', values=[KeyValue(key='m2', value='2.5')])])
            event_bytes = serialize_message(event)
            mass_change.publish(event_bytes)  # before the recorder exists
            recorder = make_recorder(context, bag_path=str(tmp_path / 'bag'),
                                     topics=['dsmc_plant/mass_change'])
            assert record_until(
                recorder, lambda: recorder.message_counts['/dsmc_plant/mass_change'] == 1)
        finally:
            if recorder is not None:
                recorder.close()
                recorder.destroy_node()
            plant.destroy_node()
    ((_, data),) = bag.read_raw(tmp_path / 'bag')['/dsmc_plant/mass_change']
    assert data == event_bytes
    info = yaml.safe_load((tmp_path / 'bag' / 'metadata.yaml').read_text())
    (topic,) = info['rosbag2_bagfile_information']['topics_with_message_count']
    assert topic['topic_metadata']['offered_qos_profiles'][0]['durability'] == 'transient_local'


def test_parameters_are_declared_read_only_with_descriptions(
        tmp_path: Path, fresh_domain_id: int) -> None:
    with ros_context(fresh_domain_id) as context:
        recorder = make_recorder(context, bag_path=str(tmp_path / 'bag'))
        try:
            names = ['topics', 'bag_path', 'storage', 'queue_depth', 'flush_period']
            for descriptor in recorder.describe_parameters(names):
                assert descriptor.read_only
                assert len(descriptor.description) > 20
            assert 's]' in recorder.describe_parameter('flush_period').description
            assert recorder.get_parameter('topics').value == list(recorder_node.DEFAULT_TOPICS)
            assert recorder.get_parameter('storage').value == 'mcap'
            (result,) = recorder.set_parameters([Parameter('storage', value='sqlite3')])
            assert not result.successful
            assert set(recorder.message_counts) == {
                recorder.resolve_topic_name(t) for t in recorder_node.DEFAULT_TOPICS}
        finally:
            recorder.close()
            recorder.destroy_node()
    assert (tmp_path / 'bag' / 'bag.mcap').exists()


def test_default_bag_path_is_timestamped() -> None:
    path = recorder_node.default_bag_path()
    assert path.startswith('bags/dsmc_')
    assert time.strptime(path.removeprefix('bags/dsmc_'), '%Y%m%d_%H%M%S')


def test_bag_qos_matches_the_profile() -> None:
    converted = recorder_node.bag_qos(qos_profile_parameter_events)
    assert converted.depth == 1000
    assert converted.reliability.name == 'RELIABLE'
    assert converted.durability.name == 'VOLATILE'
    assert converted.deadline == (9223372036, 854775807)  # infinite, as rosbag2 writes it
