"""The dsmc_recorder node in this process: topics, late joiners, parameters, QoS in the bag."""
from __future__ import annotations

import json
from pathlib import Path
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from dsmc_ros import bag
from dsmc_ros.core.robot_model import load_urdf_model
from dsmc_ros.interface import (
    description_sha256, parse_recorded_line, RecordedTopic, ROBOT_DESCRIPTION_SHA256)
from dsmc_ros.nodes import recorder as recorder_node
from dsmc_ros.nodes.authentication import PLANT_STATUS, STATE
from dsmc_ros.nodes.plant import DsmcPlant
from dsmc_ros.nodes.recorder import Recorder
from dsmc_ros.runkey import Tagger, write_key_file
from harness.ros import (
    joint_state, params_file_args, PUBLISHER_QOS, record_until, ros_context)
import pytest
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy, HistoryPolicy, qos_profile_parameter_events, QoSProfile, ReliabilityPolicy)
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String
import yaml


def make_recorder(context: Context, **values: Any) -> Recorder:
    return Recorder(context=context, parameter_overrides=[
        Parameter(name, value=value) for name, value in values.items()])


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


def test_a_strangers_huge_joint_states_are_counted_and_not_written(
        tmp_path: Path, fresh_domain_id: int) -> None:
    """100,000-joint JointStates (3.2 MB each) do not fill the disk; the arm's states do go in."""
    huge = JointState(name=[f'j{i}' for i in range(100_000)], position=[0.0] * 100_000,
                      velocity=[0.0] * 100_000)
    assert len(serialize_message(huge)) > 1_048_576
    description = String(data='<robot name="big">' + ' ' * 2_000_000 + '</robot>')
    with ros_context(fresh_domain_id) as context:
        recorder = make_recorder(context, bag_path=str(tmp_path / 'bag'), storage='mcap',
                                 topics=['joint_states', 'robot_description'])
        publisher_node = Node('stranger', context=context)
        try:
            states = publisher_node.create_publisher(JointState, 'joint_states', PUBLISHER_QOS)
            texts = publisher_node.create_publisher(String, 'robot_description', QoSProfile(
                depth=1, reliability=ReliabilityPolicy.RELIABLE,
                durability=DurabilityPolicy.TRANSIENT_LOCAL))
            assert record_until(recorder, lambda: states.get_subscription_count() >= 1
                                and texts.get_subscription_count() >= 1)
            for k in range(6):
                states.publish(huge)
                states.publish(joint_state(k))
            texts.publish(description)  # 2 MB: over the default, under the 16 MiB of a URDF
            assert record_until(recorder, lambda: recorder.oversized.get('/joint_states') == 6
                                and recorder.message_counts['/joint_states'] == 6
                                and recorder.message_counts['/robot_description'] == 1)
        finally:
            recorder.close()
            recorder.destroy_node()
            publisher_node.destroy_node()
    recorded = bag.read_bag(tmp_path / 'bag')
    assert [len(m.name) for _, m in recorded['/joint_states']] == [2] * 6
    assert recorded['/robot_description'][0][1].data == description.data
    assert sum(f.stat().st_size for f in (tmp_path / 'bag').iterdir()) < 3_000_000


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


def test_a_late_recorder_records_the_plants_robot_description_by_default(
        tmp_path: Path, fresh_domain_id: int) -> None:
    with ros_context(fresh_domain_id) as context:
        plant = DsmcPlant(context=context, cli_args=params_file_args())  # publishes at once
        recorder = None
        try:
            recorder = make_recorder(context, bag_path=str(tmp_path / 'bag'))
            assert record_until(
                recorder, lambda: recorder.message_counts['/robot_description'] == 1
                and recorder.message_counts['/dsmc_plant/parameter_changes'] == 1)
        finally:
            if recorder is not None:
                recorder.close()
                recorder.destroy_node()
            plant.destroy_node()
    recorded = bag.read_bag(tmp_path / 'bag')
    ((_, description),) = recorded['/robot_description']
    ((_, record),) = recorded['/dsmc_plant/parameter_changes']
    values = {kv.key: kv.value for kv in record.status[0].values}
    assert json.loads(values[ROBOT_DESCRIPTION_SHA256]) == description_sha256(description.data)
    assert load_urdf_model(description.data).joint_names == ('joint1', 'joint2')
    info = yaml.safe_load((tmp_path / 'bag' / 'metadata.yaml').read_text())
    qos = {topic['topic_metadata']['name']: topic['topic_metadata']['offered_qos_profiles'][0]
           for topic in info['rosbag2_bagfile_information']['topics_with_message_count']}
    assert qos['/robot_description']['durability'] == 'transient_local'
    assert qos['/robot_description']['reliability'] == 'reliable'


def test_with_a_key_the_recorder_writes_everything_and_counts_only_signed_messages(
        tmp_path: Path, fresh_domain_id: int, capsys: pytest.CaptureFixture[str]) -> None:
    key_file = tmp_path / 'run.key'
    tagger = Tagger(write_key_file(key_file))
    with ros_context(fresh_domain_id) as context:
        recorder = make_recorder(context, bag_path=str(tmp_path / 'bag'),
                                 topics=['joint_states', '/diagnostics', '/clock'],
                                 key_file=str(key_file))
        plant = Node('dsmc_plant', context=context)
        try:
            states = plant.create_publisher(JointState, 'joint_states', PUBLISHER_QOS)
            statuses = plant.create_publisher(DiagnosticArray, '/diagnostics', PUBLISHER_QOS)
            assert record_until(recorder, lambda: states.get_subscription_count() >= 1
                                and statuses.get_subscription_count() >= 1)
            for k in range(30):
                message = joint_state(k)
                tagger.sign(STATE, message)
                states.publish(message)
                if k % 3 == 0:  # a stranger's state, with a tag it could copy
                    forged = joint_state(k + 1000)
                    forged.header.frame_id = message.header.frame_id
                    states.publish(forged)
            final = DiagnosticArray(status=[DiagnosticStatus(
                name='dsmc_plant', values=[KeyValue(key='states', value='30')])])
            tagger.sign(PLANT_STATUS, final)
            forged = DiagnosticArray(status=[DiagnosticStatus(
                name='dsmc_plant', values=[KeyValue(key='states', value='999999')])])
            statuses.publish(forged)  # would hold the drain and fail the bag check
            statuses.publish(final)
            assert record_until(recorder, lambda: recorder.message_counts['/joint_states'] == 40
                                and recorder.message_counts['/diagnostics'] == 2)
            assert recorder.final_counts['/joint_states'] == 30
            assert recorder.shortfall() == {'/clock': 30}  # (none published here)
        finally:
            recorder.close()
            recorder.destroy_node()
            plant.destroy_node()
    lines = {line.topic: line for line in map(parse_recorded_line,
                                              capsys.readouterr().out.splitlines()) if line}
    assert lines['/joint_states'] == RecordedTopic('/joint_states', 40, 30, 10)
    assert lines['/diagnostics'] == RecordedTopic('/diagnostics', 2, None, 1)
    assert lines['/clock'].unauthenticated is None  # it cannot carry a tag
    assert len(bag.read_raw(tmp_path / 'bag')['/joint_states']) == 40  # all kept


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
