"""Repair of bags whose recorder was killed (SIGKILL, crash): every flushed message is kept.

A killed recording lacks ``metadata.yaml`` (and, for MCAP, the summary and footer), which
rosbags refuses to read; `repair` restores both from the storage file.
"""
from __future__ import annotations

from contextlib import suppress
import os
from pathlib import Path
import shutil
import sqlite3
from typing import Iterator

from rosbags.interfaces import Connection, MessageDefinitionFormat, Qos
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos
from rosbags.typesys import get_types_from_idl, get_types_from_msg, get_typestore, Stores
from ruamel.yaml import YAML

from .fast_append import make_appender
from .layout import (
    BAG_VERSION, BagError, has_mcap_end_magic, IDL_SEPARATOR, MCAP_MAGIC, MCAP_OP_DATA_END,
    MCAP_OP_FOOTER, METADATA_FILE, RepairReport, STORAGE_MCAP, storage_path, TIMESTAMP_KEY,
    TIMESTAMP_MEANING)
from .reader import message_counts


class _McapScan:
    """Streaming reader of the complete records of a possibly truncated MCAP file.

    `records` yields the schema, channel and message records (also those inside chunks) in
    file order and stops at the first record that is cut off (or at DataEnd / Footer);
    afterwards `end_of_complete_records` is the file offset where the cut-off part begins.
    """

    def __init__(self, storage_file: Path) -> None:
        """Prepare to scan ``storage_file``."""
        self.storage_file = storage_file
        self.end_of_complete_records = 0
        self.schemas: dict[int, tuple[str, str, str]] = {}  # id -> (type, encoding, text)
        self.channels: dict[int, tuple[str, int, str, list[Qos]]] = {}  # id -> topic, ...

    def messages(self) -> Iterator[tuple[int, int, bytes]]:
        """Yield (channel id, log time ns, data) of every complete message record.

        Schemas and channels are collected into `schemas` and `channels` on the way; a
        message always comes after its channel in a file rosbags (or rosbag2) wrote.
        """
        with self.storage_file.open('rb') as stream:
            magic = stream.read(8)
            if magic != MCAP_MAGIC[:len(magic)]:
                raise BagError(f'{self.storage_file} is not an MCAP file.')
            if len(magic) < 8:  # killed before the first bytes reached the file
                return
            self.end_of_complete_records = 8
            while True:
                header = stream.read(9)
                if len(header) < 9:
                    return
                opcode = header[0]
                length = int.from_bytes(header[1:9], 'little')
                record = stream.read(length)
                if len(record) < length:
                    return
                if opcode in (MCAP_OP_DATA_END, MCAP_OP_FOOTER):
                    return
                self.end_of_complete_records = stream.tell()
                if opcode == 0x06:
                    yield from self._parse(_decompress_mcap_chunk(memoryview(record)))
                elif opcode in (0x03, 0x04, 0x05):
                    yield from self._parse(memoryview(header + record))

    def _parse(self, body: memoryview) -> Iterator[tuple[int, int, bytes]]:
        """Collect schemas and channels and yield the messages of a sequence of records."""
        offset = 0
        while offset + 9 <= len(body):
            opcode = body[offset]
            length = int.from_bytes(body[offset + 1:offset + 9], 'little')
            record = body[offset + 9:offset + 9 + length]
            offset += 9 + length
            if opcode == 0x03:
                schema_id = int.from_bytes(record[0:2], 'little')
                name, position = _read_mcap_string(record, 2)
                encoding, position = _read_mcap_string(record, position)
                definition, _ = _read_mcap_string(record, position)
                self.schemas[schema_id] = (name, encoding, definition)
            elif opcode == 0x04:
                channel_id = int.from_bytes(record[0:2], 'little')
                schema_id = int.from_bytes(record[2:4], 'little')
                topic, position = _read_mcap_string(record, 4)
                encoding, position = _read_mcap_string(record, position)
                metadata_end = (
                    position + 4 + int.from_bytes(record[position:position + 4], 'little'))
                position += 4
                qos: list[Qos] = []
                while position < metadata_end:
                    key, position = _read_mcap_string(record, position)
                    value, position = _read_mcap_string(record, position)
                    if key == 'offered_qos_profiles':
                        with suppress(Exception):
                            qos = parse_qos(value)
                self.channels[channel_id] = (topic, schema_id, encoding, qos)
            elif opcode == 0x05:
                channel_id = int.from_bytes(record[0:2], 'little')
                log_time = int.from_bytes(record[6:14], 'little')
                yield channel_id, log_time, bytes(record[22:])


def _read_mcap_string(body: memoryview, offset: int) -> tuple[str, int]:
    """Return the length-prefixed string at ``offset`` and the offset after it."""
    length = int.from_bytes(body[offset:offset + 4], 'little')
    end = offset + 4 + length
    return bytes(body[offset + 4:end]).decode(), end


def _decompress_mcap_chunk(record: memoryview) -> memoryview:
    """Return the records of a Chunk record body (uncompressed, zstd or lz4)."""
    uncompressed_size = int.from_bytes(record[16:24], 'little')
    compression, position = _read_mcap_string(record, 28)
    size = int.from_bytes(record[position:position + 8], 'little')
    data = record[position + 8:position + 8 + size]
    if compression == '':
        return data
    if compression == 'zstd':
        from backports import zstd
        return memoryview(zstd.decompress(data))[:uncompressed_size]
    if compression == 'lz4':
        from lz4.frame import decompress
        return memoryview(decompress(data))[:uncompressed_size]
    raise BagError(f'Unsupported MCAP chunk compression {compression!r}.')


def _rihs01(msgtype: str, definition: str, encoding: str) -> str:
    """Return the RIHS01 hash of a type from its stored definition ('' if it cannot be)."""
    with suppress(Exception):
        typestore = get_typestore(Stores.EMPTY)
        if encoding == 'ros2msg':
            typestore.register(get_types_from_msg(definition, msgtype))
        else:
            for section in definition.split(IDL_SEPARATOR):
                if section.startswith('IDL: '):
                    section = section.split('\n', 1)[1]
                if section.strip():
                    typestore.register(get_types_from_idl(section))
        return typestore.hash_rihs01(msgtype)
    with suppress(Exception):
        return get_typestore(Stores.ROS2_JAZZY).hash_rihs01(msgtype)
    return ''


def _repair_mcap(bag_dir: Path, storage_file: Path) -> tuple[dict[str, int], int]:
    """Rewrite a truncated MCAP file from its complete records; return (counts, bytes cut).

    The new file (written by rosbags, with summary, index and metadata.yaml) replaces the old
    one only once it is complete, so an interrupted repair loses nothing.
    """
    scan = _McapScan(storage_file)
    work_dir = bag_dir.parent / f'.{bag_dir.name}.repair'
    if work_dir.exists():
        shutil.rmtree(work_dir)
    new_bag = work_dir / bag_dir.name
    writer = Writer(new_bag, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
    writer.set_custom_data(TIMESTAMP_KEY, TIMESTAMP_MEANING)
    writer.set_custom_data('dsmc_ros.repaired', 'true')
    writer.open()
    try:
        append = make_appender(writer)
        connections: dict[int, Connection | None] = {}
        for channel_id, log_time, data in scan.messages():
            if channel_id not in connections:
                connections[channel_id] = _repaired_connection(writer, scan, channel_id)
            connection = connections[channel_id]
            if connection is not None:
                append(connection, log_time, data)
        for channel_id in scan.channels.keys() - connections.keys():
            connections[channel_id] = _repaired_connection(writer, scan, channel_id)
        counts = {c.topic: writer.counts[c.id] for c in connections.values() if c is not None}
        writer.close()
    except BaseException:
        writer.abort()
        shutil.rmtree(work_dir, ignore_errors=True)
        raise
    bytes_discarded = storage_file.stat().st_size - scan.end_of_complete_records
    os.replace(new_bag / storage_file.name, storage_file)
    os.replace(new_bag / METADATA_FILE, bag_dir / METADATA_FILE)
    shutil.rmtree(work_dir, ignore_errors=True)
    return counts, bytes_discarded


def _repaired_connection(writer: Writer, scan: _McapScan, channel_id: int) -> Connection | None:
    """Register a scanned channel in the new bag; None if it cannot be decoded (skipped)."""
    if channel_id not in scan.channels:
        return None
    topic, schema_id, encoding, qos = scan.channels[channel_id]
    if schema_id not in scan.schemas or encoding != 'cdr':
        return None
    msgtype, schema_encoding, definition = scan.schemas[schema_id]
    rihs01 = _rihs01(msgtype, definition, schema_encoding)
    if not rihs01 or not definition:
        return None
    return writer.add_connection(
        topic, msgtype, msgdef=definition, rihs01=rihs01, offered_qos_profiles=qos)


def _repair_sqlite3(storage_file: Path) -> None:
    """Roll back an interrupted transaction (hot journal) so committed rows read consistently."""
    connection = sqlite3.connect(storage_file)
    try:
        connection.execute('SELECT count(*) FROM messages').fetchone()
        (status,) = connection.execute('PRAGMA quick_check').fetchone()
        if status != 'ok':
            raise BagError(f'{storage_file} is damaged: {status}')
    finally:
        connection.close()


def _write_metadata(bag_dir: Path, storage_file: Path, storage: str) -> dict[str, int]:
    """Write metadata.yaml (version 9) describing ``storage_file``; return counts per topic."""
    with Reader(storage_file) as reader:
        connections = list(reader.connections)
        start_ns = reader.start_time if reader.message_count else 0
        duration_ns = max(0, reader.end_time - 1 - start_ns) if reader.message_count else 0
        total = reader.message_count
    counts: dict[str, int] = {}
    topics = []
    for connection in connections:
        counts[connection.topic] = counts.get(connection.topic, 0) + connection.msgcount
        digest = connection.digest or _rihs01(
            connection.msgtype, connection.msgdef.data,
            'ros2msg' if connection.msgdef.format == MessageDefinitionFormat.MSG else 'ros2idl')
        topics.append({
            'topic_metadata': {
                'name': connection.topic,
                'type': connection.msgtype,
                'serialization_format': 'cdr',
                'offered_qos_profiles': dump_qos_v9(
                    list(connection.ext.offered_qos_profiles)),  # type: ignore[union-attr]
                'type_description_hash': digest,
            },
            'message_count': connection.msgcount,
        })
    metadata = {'rosbag2_bagfile_information': {
        'version': BAG_VERSION,
        'storage_identifier': storage,
        'relative_file_paths': [storage_file.name],
        'duration': {'nanoseconds': duration_ns},
        'starting_time': {'nanoseconds_since_epoch': start_ns},
        'message_count': total,
        'topics_with_message_count': topics,
        'compression_format': '',
        'compression_mode': '',
        'files': [{
            'path': storage_file.name,
            'starting_time': {'nanoseconds_since_epoch': start_ns},
            'duration': {'nanoseconds': duration_ns},
            'message_count': total,
        }],
        'custom_data': {TIMESTAMP_KEY: TIMESTAMP_MEANING, 'dsmc_ros.repaired': 'true'},
        'ros_distro': 'rosbags',
    }}
    yaml = YAML(typ='safe')
    yaml.default_flow_style = False
    temporary = bag_dir / f'{METADATA_FILE}.tmp'
    with temporary.open('w', encoding='utf8') as stream:
        yaml.dump(metadata, stream)
    temporary.replace(bag_dir / METADATA_FILE)
    return counts


def repair(path: str | os.PathLike[str]) -> RepairReport:
    """Make a bag whose recorder was killed (SIGKILL, crash) readable again, in place.

    MCAP: the file of a killed writer has no summary and no footer and ends inside the chunk
    being written. Every complete record (all chunks flushed before the kill) is read and
    rewritten by rosbags into a complete, indexed file that replaces the old one, together
    with metadata.yaml. SQLite 3: the db3 is opened read-write, so SQLite rolls back the
    interrupted transaction (committed rows are kept), then metadata.yaml is written from it.
    A bag that is already complete is left as it is.

    Returns:
        What was done and the messages per topic that can now be read.

    Raises:
        BagError: The path holds no repairable bag.
    """
    bag_dir = Path(path)
    storage_file, storage = storage_path(bag_dir)
    if storage_file.parent != bag_dir:
        raise BagError(f'{bag_dir} is not a bag directory.')
    has_metadata = (bag_dir / METADATA_FILE).exists()
    if storage == STORAGE_MCAP:
        if not has_mcap_end_magic(storage_file):
            counts, bytes_discarded = _repair_mcap(bag_dir, storage_file)
            return RepairReport(bag_dir, storage, counts, bytes_discarded, True)
    else:
        _repair_sqlite3(storage_file)
    if has_metadata:
        return RepairReport(bag_dir, storage, message_counts(bag_dir), 0, False)
    counts = _write_metadata(bag_dir, storage_file, storage)
    return RepairReport(bag_dir, storage, counts, 0, True)
