"""Tests of dsmc_ros.bag: writing, reading, metadata, fast appenders and repair (no ROS)."""
from __future__ import annotations

import filecmp
import gc
import os
from pathlib import Path
import signal
import sqlite3
import subprocess
import sys
import textwrap

from dsmc_ros import bag
from harness.cdr import command_cdr, FLOAT64_ARRAY, JOINT_STATE, joint_state_cdr, TYPESTORE
from harness.paths import ROOT
import numpy as np
import pytest
from rosbags.interfaces import (
    Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime)
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import get_types_from_msg, get_typestore, Stores
import yaml

STORAGES = ('mcap', 'sqlite3')
RELIABLE_DEPTH_1000 = Qos(
    QosHistory.KEEP_LAST, 1000, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL,
    QosTime(9223372036, 854775807), QosTime(9223372036, 854775807), QosLiveliness.AUTOMATIC,
    QosTime(9223372036, 854775807), False)


def write_sample_bag(path: Path, storage: str, count: int, fast: bool = True) -> None:
    """Write `count` JointState and `count` Float64MultiArray messages with our BagWriter."""
    with bag.BagWriter(path, storage, fast=fast) as writer:
        states = writer.add_topic('/joint_states', JOINT_STATE, [RELIABLE_DEPTH_1000])
        commands = writer.add_topic('/effort_controller/commands', FLOAT64_ARRAY)
        for k in range(count):
            writer.write(states, 1_000_000 + 2 * k, joint_state_cdr(k))
            writer.write(commands, 1_000_000 + 2 * k + 1, command_cdr(k))


@pytest.mark.parametrize('storage', STORAGES)
def test_round_trip_keeps_bytes_timestamps_and_values(tmp_path: Path, storage: str) -> None:
    path = tmp_path / 'round_trip'
    write_sample_bag(path, storage, 300)

    raw = bag.read_raw(path)
    assert raw['/joint_states'] == [(1_000_000 + 2 * k, joint_state_cdr(k)) for k in range(300)]
    assert raw['/effort_controller/commands'] == [
        (1_000_000 + 2 * k + 1, command_cdr(k)) for k in range(300)]
    assert [r.topic for r in bag.iter_raw(path)][:4] == [
        '/joint_states', '/effort_controller/commands'] * 2

    decoded = bag.read_bag(path)
    stamp, state = decoded['/joint_states'][123]
    assert stamp == 1_000_000 + 246
    assert list(state.name) == ['joint1', 'joint2']
    np.testing.assert_array_equal(state.position, [0.123, -0.246])
    assert bag.header_stamp_ns(state) == 123 * 10**6
    np.testing.assert_array_equal(
        bag.header_stamps_ns(decoded['/joint_states'][:3]), [0, 10**6, 2 * 10**6])
    _, command = decoded['/effort_controller/commands'][7]
    np.testing.assert_array_equal(command.data, [3.5, -1.75])
    assert command.layout.data_offset == 7
    assert bag.message_counts(path) == {'/joint_states': 300, '/effort_controller/commands': 300}
    assert bag.topic_types(path) == {
        '/joint_states': JOINT_STATE, '/effort_controller/commands': FLOAT64_ARRAY}
    assert bag.read_bag(path, topics=['/joint_states']).keys() == {'/joint_states'}


@pytest.mark.parametrize('storage', STORAGES)
def test_metadata_is_version_9_with_hashes_qos_and_definitions(
        tmp_path: Path, storage: str) -> None:
    path = tmp_path / 'meta'
    write_sample_bag(path, storage, 5)
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9
    assert info['storage_identifier'] == storage
    assert info['relative_file_paths'] == [f'meta{bag.STORAGE_FILE_SUFFIXES[storage]}']
    assert info['message_count'] == 10
    assert info['custom_data'][bag.TIMESTAMP_KEY] == bag.TIMESTAMP_MEANING
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    states = topics['/joint_states']['topic_metadata']
    assert states['type'] == JOINT_STATE
    assert states['type_description_hash'] == TYPESTORE.hash_rihs01(JOINT_STATE)
    # The hash ROS itself computes for sensor_msgs/msg/JointState (Jazzy).
    assert states['type_description_hash'] == (
        'RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e')
    assert states['offered_qos_profiles'][0]['reliability'] == 'reliable'
    assert states['offered_qos_profiles'][0]['durability'] == 'transient_local'
    assert states['offered_qos_profiles'][0]['depth'] == 1000
    assert topics['/joint_states']['message_count'] == 5

    # The storage file carries the full message definition (nested types included).
    with Reader(path / info['relative_file_paths'][0]) as reader:
        definitions = {c.topic: c.msgdef.data for c in reader.connections}
    assert 'MSG: std_msgs/Header' in definitions['/joint_states']
    assert 'float64[] position' in definitions['/joint_states']
    assert 'MSG: std_msgs/MultiArrayLayout' in definitions['/effort_controller/commands']


@pytest.mark.parametrize('storage', STORAGES)
def test_reads_a_bag_written_directly_by_rosbags_with_a_custom_type(
        tmp_path: Path, storage: str) -> None:
    """Decoding uses the definitions in the bag, also for types no typestore of ours has."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    typestore.register(get_types_from_msg(
        'std_msgs/Header header\nfloat64[2] torque\nstring label\n', 'other_pkg/msg/Sample'))
    sample = typestore.types['other_pkg/msg/Sample']
    path = tmp_path / 'foreign'
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        connection = writer.add_connection('/sample', 'other_pkg/msg/Sample', typestore=typestore)
        states = writer.add_connection('/joint_states', JOINT_STATE, typestore=typestore)
        for k in range(20):
            message = sample(
                header=typestore.types['std_msgs/msg/Header'](
                    stamp=typestore.types['builtin_interfaces/msg/Time'](sec=k, nanosec=5),
                    frame_id='f'),
                torque=np.array([k, -k], dtype=np.float64), label=f'k={k}')
            writer.write(connection, 100 + k, typestore.serialize_cdr(message, connection.msgtype))
            writer.write(states, 100 + k, joint_state_cdr(k))
    decoded = bag.read_bag(path)
    assert len(decoded['/sample']) == 20
    stamp, message = decoded['/sample'][11]
    assert stamp == 111
    assert message.label == 'k=11'
    np.testing.assert_array_equal(message.torque, [11.0, -11.0])
    assert bag.header_stamp_ns(message) == 11 * 10**9 + 5
    np.testing.assert_array_equal(decoded['/joint_states'][4][1].position, [0.004, -0.008])


@pytest.mark.parametrize('storage', STORAGES)
def test_fast_appender_writes_exactly_what_rosbags_writes(tmp_path: Path, storage: str) -> None:
    # Enough data for several automatic 1 MiB MCAP chunks, timestamps not in order.
    for directory, fast in (('fast', True), ('rosbags', False)):
        with bag.BagWriter(tmp_path / directory / 'bag', storage, fast=fast) as writer:
            states = writer.add_topic('/joint_states', JOINT_STATE)
            commands = writer.add_topic('/effort_controller/commands', FLOAT64_ARRAY)
            for k in range(12000):
                writer.write(states, 5000 + 3 * k - k % 4, joint_state_cdr(k))
                if k % 3 == 0:
                    writer.write(commands, 5000 + 3 * k + 1, command_cdr(k))
                if k % 5000 == 4999:
                    writer.flush()
    fast_dir, rosbags_dir = tmp_path / 'fast' / 'bag', tmp_path / 'rosbags' / 'bag'
    assert filecmp.cmp(fast_dir / 'metadata.yaml', rosbags_dir / 'metadata.yaml', shallow=False)
    if storage == 'mcap':
        assert filecmp.cmp(fast_dir / 'bag.mcap', rosbags_dir / 'bag.mcap', shallow=False)
    else:
        query = 'SELECT id, topic_id, timestamp, data FROM messages ORDER BY id'
        rows = [sqlite3.connect(d / 'bag.db3').execute(query).fetchall()
                for d in (fast_dir, rosbags_dir)]
        assert len(rows[0]) == 16000
        assert rows[0] == rows[1]
    assert bag.read_raw(fast_dir) == bag.read_raw(rosbags_dir)


def test_missing_type_is_loaded_from_a_msg_file(tmp_path: Path) -> None:
    share = tmp_path / 'share'
    (share / 'demo_msgs' / 'msg').mkdir(parents=True)
    (share / 'demo_msgs' / 'msg' / 'Reading.msg').write_text(
        '# A test type that is in no typestore.\nstd_msgs/Header header\nPoint2 corner\n')
    (share / 'demo_msgs' / 'msg' / 'Point2.msg').write_text('float64 x\nfloat64 y\n')
    typestore = bag.make_typestore(['demo_msgs/msg/Reading'], [share])
    types = typestore.types
    message = types['demo_msgs/msg/Reading'](
        header=types['std_msgs/msg/Header'](
            stamp=types['builtin_interfaces/msg/Time'](sec=3, nanosec=4), frame_id=''),
        corner=types['demo_msgs/msg/Point2'](x=1.5, y=-2.5))
    path = tmp_path / 'custom'
    with bag.BagWriter(path, 'mcap', search_dirs=[share]) as writer:
        connection = writer.add_topic('/reading', 'demo_msgs/msg/Reading')
        writer.write(connection, 7, bytes(typestore.serialize_cdr(message, connection.msgtype)))
    ((stamp, decoded),) = bag.read_bag(path)['/reading']
    assert stamp == 7
    assert (decoded.corner.x, decoded.corner.y) == (1.5, -2.5)
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    (topic,) = info['topics_with_message_count']
    assert topic['topic_metadata']['type_description_hash'] == typestore.hash_rihs01(
        'demo_msgs/msg/Reading')

    with bag.BagWriter(tmp_path / 'unknown', 'mcap', search_dirs=[share]) as writer:
        with pytest.raises(bag.BagError, match='No definition'):
            writer.add_topic('/x', 'demo_msgs/msg/DoesNotExist')


def test_message_search_dirs_include_the_ros_wheels_share() -> None:
    dirs = bag.message_search_dirs()
    assert bag.find_message_definition('diagnostic_msgs/msg/DiagnosticArray', dirs) is not None


def test_writer_refuses_existing_path_and_unknown_storage(tmp_path: Path) -> None:
    (tmp_path / 'exists').mkdir()
    with pytest.raises(bag.BagError, match='exists'):
        bag.BagWriter(tmp_path / 'exists')
    with pytest.raises(bag.BagError, match='Unknown storage'):
        bag.BagWriter(tmp_path / 'new', 'rosbag1')
    writer = bag.BagWriter(tmp_path / 'closed')
    with pytest.raises(bag.BagError, match='not open'):
        writer.add_topic('/a', JOINT_STATE)


KILLED_WRITER = textwrap.dedent("""
    import os, signal, sys
    sys.path.insert(0, {root!r})
    sys.path.insert(0, {test_dir!r})
    from dsmc_ros import bag
    from harness.cdr import command_cdr, joint_state_cdr
    writer = bag.BagWriter({path!r}, {storage!r})
    writer.open()
    states = writer.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
    commands = writer.add_topic('/effort_controller/commands', 'std_msgs/msg/Float64MultiArray')
    for k in range({total}):
        writer.write(states, 10**9 + k, joint_state_cdr(k))
        writer.write(commands, 10**9 + k, command_cdr(k))
        if k + 1 == {flushed}:
            writer.flush()
    os.kill(os.getpid(), signal.SIGKILL)
""")


@pytest.mark.parametrize('storage', STORAGES)
def test_sigkill_loses_only_what_was_not_flushed_and_repair_restores_the_rest(
        tmp_path: Path, storage: str) -> None:
    path = tmp_path / 'killed'
    script = KILLED_WRITER.format(root=str(ROOT), test_dir=str(ROOT / 'test'), path=str(path),
                                  storage=storage, total=3000, flushed=2500)
    process = subprocess.run([sys.executable, '-c', script], timeout=120)
    assert process.returncode == -signal.SIGKILL
    assert not (path / 'metadata.yaml').exists()
    with pytest.raises(bag.IncompleteBagError):
        bag.read_raw(path)

    report = bag.repair(path)
    assert report.wrote_metadata
    assert report.message_counts == {'/joint_states': 2500, '/effort_controller/commands': 2500}
    raw = bag.read_raw(path)
    assert raw['/joint_states'] == [(10**9 + k, joint_state_cdr(k)) for k in range(2500)]
    assert raw['/effort_controller/commands'][-1] == (10**9 + 2499, command_cdr(2499))
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9
    assert info['message_count'] == 5000
    hashes = {t['topic_metadata']['name']: t['topic_metadata']['type_description_hash']
              for t in info['topics_with_message_count']}
    assert hashes['/joint_states'] == TYPESTORE.hash_rihs01(JOINT_STATE)
    assert list(tmp_path.iterdir()) == [path]  # no repair leftovers

    # A second repair finds a complete bag and changes nothing.
    before = {p.name: p.read_bytes() for p in path.iterdir()}
    again = bag.repair(path)
    assert not again.wrote_metadata
    assert {p.name: p.read_bytes() for p in path.iterdir()} == before


def test_repair_cuts_a_truncated_mcap_record(tmp_path: Path) -> None:
    path = tmp_path / 'cut'
    write_sample_bag(path, 'mcap', 50)
    (path / 'metadata.yaml').unlink()
    storage_file = path / 'cut.mcap'
    data = storage_file.read_bytes()
    # Keep magic, Header record and the (only) Chunk record, then 5 bytes of the next record.
    chunk_start = 8 + 9 + int.from_bytes(data[9:17], 'little')
    assert data[chunk_start] == 0x06
    chunk_end = chunk_start + 9 + int.from_bytes(data[chunk_start + 1:chunk_start + 9], 'little')
    assert data[chunk_end] == 0x07  # a MessageIndex record follows
    storage_file.write_bytes(data[:chunk_end + 5])
    report = bag.repair(path)
    assert report.bytes_discarded == 5
    assert report.message_counts == {'/joint_states': 50, '/effort_controller/commands': 50}
    assert bag.read_raw(path)['/joint_states'][-1][1] == joint_state_cdr(49)


def test_repair_of_an_empty_mcap_file_gives_an_empty_bag(tmp_path: Path) -> None:
    path = tmp_path / 'empty'
    path.mkdir()
    (path / 'empty.mcap').write_bytes(b'')
    report = bag.repair(path)
    assert report.message_counts == {}
    assert bag.read_bag(path) == {}


def test_read_of_a_missing_path_raises(tmp_path: Path) -> None:
    with pytest.raises(bag.BagError):
        bag.read_bag(tmp_path / 'nothing')
    assert os.listdir(tmp_path) == []


def test_cyclic_gc_paused_resumes_the_collector_only_as_it_found_it() -> None:
    assert gc.isenabled()
    with bag.cyclic_gc_paused():
        assert not gc.isenabled()
        with bag.cyclic_gc_paused():
            assert not gc.isenabled()
        assert not gc.isenabled()  # the inner block leaves it to the outer one
    assert gc.isenabled()
    with pytest.raises(ValueError), bag.cyclic_gc_paused():
        raise ValueError('a bag that cannot be read')
    assert gc.isenabled()
    gc.disable()
    try:
        with bag.cyclic_gc_paused():
            pass
        assert not gc.isenabled()  # paused by someone else before: stays so
    finally:
        gc.enable()


@pytest.mark.parametrize('read', [bag.read_bag, bag.read_raw])
def test_reading_a_bag_runs_no_garbage_collection_on_its_way(tmp_path: Path, read) -> None:
    """A bag's messages are acyclic: no collection walks them while they are read (the docs).

    At most one comes at the end: the first allocation after the reading, in gen 0 (it walks
    what was read once). Collected every 700 allocations, 10,000 messages took some dozens.
    """
    path = tmp_path / 'many'
    write_sample_bag(path, 'mcap', 5000)
    collections: list[int] = []

    def count(phase: str, info: dict) -> None:
        if phase == 'start':
            collections.append(info['generation'])
    gc.callbacks.append(count)
    try:
        kept = []
        for _ in range(2):  # 20,000 messages kept alive
            # every generation's count from zero: what came before (other tests) must not
            # decide which generation the one collection at the end is
            gc.collect()
            collections.clear()
            kept.append(read(path))
            assert collections in ([], [0]) and gc.isenabled()
        collections.clear()
        [[] for _ in range(2000)]
        assert collections  # the callback does see the collections outside the reading
    finally:
        gc.callbacks.remove(count)
    assert len(kept[1]['/joint_states']) == 5000
