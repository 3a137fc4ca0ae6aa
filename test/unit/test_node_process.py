"""dsmc_ros.nodes.process: which Fast DDS profile and transport a node process loads (no ROS)."""
import os
from pathlib import Path
from xml.etree import ElementTree

from dsmc_ros.nodes import process as node_process
from harness.processes import MESSAGES_PER_TOPIC, USER_FASTDDS_PROFILE
import pytest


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


def test_a_node_without_shared_memory_talks_over_loopback_udp_under_localhost() -> None:
    environ = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'ROS_LOCALHOST_ONLY': '1',
               'ROS_STATIC_PEERS': '10.0.0.2'}
    note = node_process.use_transport(environ, Path('/nonexistent'), False)
    profile = node_process.FASTDDS_UDP_PROFILE
    assert environ == {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET',
                       'ROS_STATIC_PEERS': '10.0.0.2;127.0.0.1',
                       'FASTRTPS_DEFAULT_PROFILES_FILE': str(profile)}
    assert 'no shared memory' in note
    root = ElementTree.parse(profile).getroot()
    namespace = {'dds': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    types = [element.text for element in root.iterfind('.//dds:transport_descriptor/dds:type',
                                                       namespace)]
    assert types == ['UDPv4']
    addresses = [element.text for element in root.iterfind(
        './/dds:interfaceWhiteList/dds:address', namespace)]
    assert addresses == ['127.0.0.1']  # LOCALHOST's promise: nothing leaves the host
    # an unset range is Jazzy's default, LOCALHOST
    environ = {}
    node_process.use_transport(environ, Path('/nonexistent'), False)
    assert environ['ROS_STATIC_PEERS'] == '127.0.0.1'


def test_a_node_without_shared_memory_under_subnet_uses_builtin_udp_and_yields() -> None:
    environ = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}
    node_process.use_transport(environ, Path('/nonexistent'), False)
    assert environ == {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET',
                       'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4'}
    environ = {'FASTRTPS_DEFAULT_PROFILES_FILE': '/mine.xml'}
    note = node_process.use_transport(environ, Path('/nonexistent'), False)
    assert environ == {'FASTRTPS_DEFAULT_PROFILES_FILE': '/mine.xml'}
    assert note.startswith('shared_memory is false but not applied')
    environ = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    node_process.use_transport(environ, Path('/nonexistent'), True)
    assert environ['FASTRTPS_DEFAULT_PROFILES_FILE'] == str(node_process.FASTDDS_PROFILE)
    assert environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'


def test_a_node_that_shares_its_process_leaves_scheduling_and_memory_alone() -> None:
    assert not node_process.ProcessOwner.claimed  # only node executables claim the process
    report = node_process.apply_realtime(50, True)
    assert report.scheduling == node_process.NOT_OWN_PROCESS
    assert report.memory == node_process.NOT_OWN_PROCESS
    assert os.sched_getscheduler(0) == os.SCHED_OTHER
    assert node_process.apply_realtime(0, False) == node_process.RealtimeReport('off', 'off')
