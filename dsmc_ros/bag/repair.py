"""Repair of bags that were not closed (SIGKILL, crash, full disk) or are damaged.

A killed recording lacks ``metadata.yaml`` (and, for MCAP, the summary and footer), which
rosbags refuses to read; `repair` restores both from the storage file, in place or into a new
folder (``output``), which is how a bag on a full disk is repaired: onto another one.

What is kept: every message the storage file holds completely and that decodes with its
definition. MCAP: the complete records up to the first cut-off one; a record that cannot be
read (damaged bytes) is skipped and the scan goes on after it (`dsmc_ros.bag.mcap_scan`).
SQLite 3: the committed rows (an interrupted transaction is rolled back). Messages that do not
decode are dropped. The storage file may have any name (a renamed or copied bag folder keeps
its old one).

Errors: `BagError` for input that holds no repairable bag, `BagWriteError` when the result
cannot be written (a full disk, a read-only folder); both with one line naming the path.
"""
from __future__ import annotations

from contextlib import suppress
import os
from pathlib import Path
import shutil
import sqlite3

from rosbags.interfaces import Connection, MessageDefinitionFormat
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.typesys import get_types_from_idl, get_types_from_msg, get_typestore, Stores
from rosbags.typesys.store import Typestore
from ruamel.yaml import YAML

from .fast_append import make_appender
from .layout import (
    BAG_VERSION, BagError, BagWriteError, error_text, has_mcap_end_magic, IDL_SEPARATOR,
    is_write_failure, METADATA_FILE, RepairReport, SQLITE_SIDE_SUFFIXES, STORAGE_FILE_SUFFIXES,
    STORAGE_MCAP, storage_path, TIMESTAMP_KEY, TIMESTAMP_MEANING)
from .mcap_scan import McapScan
from .reader import iter_raw, message_counts

WORK_DIR = '.dsmc_repair'
"""Folder inside the bag where an in-place repair writes the new storage file first."""
SQLITE_SIDE_FILES = SQLITE_SIDE_SUFFIXES
"""Files next to a .db3 that hold its uncommitted state (copied with it)."""


def _typestore(msgtype: str, definition: str, encoding: str) -> Typestore | None:
    """Return a type store that knows `msgtype` from its stored definition (None if none)."""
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
        if msgtype in typestore.fielddefs:
            return typestore
    with suppress(Exception):
        typestore = get_typestore(Stores.ROS2_JAZZY)
        if msgtype in typestore.fielddefs:
            return typestore
    return None


def _rihs01(msgtype: str, definition: str, encoding: str) -> str:
    """Return the RIHS01 hash of a type from its stored definition ('' if it cannot be)."""
    typestore = _typestore(msgtype, definition, encoding)
    with suppress(Exception):
        if typestore is not None:
            return typestore.hash_rihs01(msgtype)
    return ''


def _decodes(typestore: Typestore | None, msgtype: str, data: bytes) -> bool:
    """Return True if `data` decodes as `msgtype` (or the type is unknown: nothing to check)."""
    if typestore is None:
        return True
    try:
        typestore.deserialize_cdr(data, msgtype)
    except Exception:
        return False
    return True


def _write_failure(error: Exception, target: Path, source: Path, in_place: bool) -> Exception:
    """Return the error to raise for a failure while writing the repaired bag at `target`."""
    if not is_write_failure(error):
        return error
    advice = (f'; repair it onto another disk: dsmc_repair {source} --output DIR' if in_place
              else '')
    return BagWriteError(f'cannot write the repaired bag {target}: {error_text(error)}{advice}')


def _mcap_rebuild(storage_file: Path, target: Path) -> tuple[McapScan, dict[str, int], int]:
    """Write the intact messages of an MCAP file as a new bag `target` (must not exist).

    Returns:
        The scan (cut-off offset, skipped records), the messages per topic written and the
        number of messages dropped because they do not decode.
    """
    scan = McapScan(storage_file)
    writer = Writer(target, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
    writer.set_custom_data(TIMESTAMP_KEY, TIMESTAMP_MEANING)
    writer.set_custom_data('dsmc_ros.repaired', 'true')
    writer.open()
    dropped = 0
    try:
        append = make_appender(writer)
        connections: dict[int, tuple[Connection, Typestore | None] | None] = {}
        for channel_id, log_time, data in scan.messages():
            if channel_id not in connections:
                connections[channel_id] = _repaired_connection(writer, scan, channel_id)
            entry = connections[channel_id]
            if entry is None:
                continue
            connection, typestore = entry
            if not _decodes(typestore, connection.msgtype, data):
                dropped += 1
                continue
            append(connection, log_time, data)
        for channel_id in scan.channels.keys() - connections.keys():
            connections[channel_id] = _repaired_connection(writer, scan, channel_id)
        counts = {entry[0].topic: writer.counts[entry[0].id]
                  for entry in connections.values() if entry is not None}
        writer.close()
    except BaseException:
        with suppress(Exception):
            writer.abort()
        raise
    return scan, counts, dropped


def _repaired_connection(writer: Writer, scan: McapScan,
                         channel_id: int) -> tuple[Connection, Typestore | None] | None:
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
    connection = writer.add_connection(
        topic, msgtype, msgdef=definition, rihs01=rihs01, offered_qos_profiles=qos)
    return connection, _typestore(msgtype, definition, schema_encoding)


def _sqlite_check(storage_file: Path, shown: Path) -> int:
    """Roll back an interrupted transaction and drop rows that do not decode; return how many.

    Opening the db3 read-write makes SQLite roll back a hot journal (committed rows stay).
    Messages name `shown` (the original, when `storage_file` is its copy).

    Raises:
        BagError: The file is no SQLite database, or it is damaged.
        sqlite3.OperationalError: It cannot be written (the caller reports it).
    """
    try:
        connection = sqlite3.connect(storage_file)
    except sqlite3.Error as error:
        raise BagError(f'cannot open {shown}: {error_text(error)}') from None
    try:
        try:
            connection.execute('SELECT count(*) FROM messages').fetchone()
            (status,) = connection.execute('PRAGMA quick_check').fetchone()
        except sqlite3.DatabaseError as error:
            if is_write_failure(error):
                raise
            raise BagError(f'{shown} is damaged: {error_text(error)}') from None
        if status != 'ok':
            raise BagError(f'{shown} is damaged: {error_text(BagError(status))}')
        bad = _undecodable_rows(connection)
        if bad:
            connection.executemany('DELETE FROM messages WHERE id = ?', [(i,) for i in bad])
            connection.commit()
        return len(bad)
    finally:
        connection.close()


def _undecodable_rows(connection: sqlite3.Connection) -> list[int]:
    """Return the ids of message rows that do not decode with their type's definition."""
    definitions: dict[str, tuple[str, str]] = {}
    with suppress(sqlite3.Error):
        for msgtype, encoding, text in connection.execute(
                'SELECT topic_type, encoding, encoded_message_definition '
                'FROM message_definitions'):
            definitions[msgtype] = (text, encoding)
    stores: dict[int, tuple[str, Typestore | None]] = {}
    try:
        for topic_id, msgtype in connection.execute('SELECT id, type FROM topics'):
            text, encoding = definitions.get(msgtype, ('', 'ros2msg'))
            stores[topic_id] = (msgtype, _typestore(msgtype, text, encoding))
        bad = []
        for row_id, topic_id, data in connection.execute(
                'SELECT id, topic_id, data FROM messages'):
            msgtype, typestore = stores.get(topic_id, ('', None))
            if topic_id not in stores or not isinstance(data, bytes) or not _decodes(
                    typestore, msgtype, data):
                bad.append(row_id)
    except sqlite3.DatabaseError as error:
        raise BagError(f'the messages cannot be read: {error_text(error)}') from None
    return bad


def _write_metadata(bag_dir: Path, storage_file: Path, storage: str) -> dict[str, int]:
    """Write metadata.yaml (version 9) describing ``storage_file``; return counts per topic."""
    try:
        with Reader(storage_file) as reader:
            connections = list(reader.connections)
            start_ns = reader.start_time if reader.message_count else 0
            duration_ns = max(0, reader.end_time - 1 - start_ns) if reader.message_count else 0
            total = reader.message_count
    except Exception as error:
        raise BagError(f'{storage_file} cannot be read after the repair: '
                       f'{error_text(error)}') from None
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
    try:
        with temporary.open('w', encoding='utf8') as stream:
            yaml.dump(metadata, stream)
        temporary.replace(bag_dir / METADATA_FILE)
    except BaseException:
        with suppress(OSError):
            temporary.unlink()
        raise
    return counts


def _is_healthy(bag_dir: Path, storage_file: Path, storage: str) -> bool:
    """Return True if the bag reads completely: metadata, footer, every message decodes."""
    if not (bag_dir / METADATA_FILE).exists():
        return False
    if storage == STORAGE_MCAP and not has_mcap_end_magic(storage_file):
        return False
    try:
        expected = sum(message_counts(bag_dir).values())
        found = sum(1 for _ in iter_raw(bag_dir))
        if found != expected:
            return False
        if storage == STORAGE_MCAP:
            scan = McapScan(storage_file)
            # The intact file gives the same messages to the scan, and each decodes.
            stores: dict[int, Typestore | None] = {}
            for channel_id, _, data in scan.messages():
                if channel_id not in stores:
                    stores[channel_id] = _scan_typestore(scan, channel_id)
                msgtype = _scan_msgtype(scan, channel_id)
                if not _decodes(stores[channel_id], msgtype, data):
                    return False
            return scan.records_skipped == 0
        connection = sqlite3.connect(f'{storage_file.resolve().as_uri()}?mode=ro', uri=True)
        try:
            return not _undecodable_rows(connection)
        finally:
            connection.close()
    except (BagError, sqlite3.Error):
        return False


def _remove_work_dir(work: Path) -> None:
    """Remove what an interrupted repair left at `work` (a folder, or anything put there)."""
    with suppress(OSError):
        if work.is_dir() and not work.is_symlink():
            shutil.rmtree(work)
        elif work.exists() or work.is_symlink():
            work.unlink()


def _scan_msgtype(scan: McapScan, channel_id: int) -> str:
    channel = scan.channels.get(channel_id)
    schema = scan.schemas.get(channel[1]) if channel is not None else None
    return schema[0] if schema is not None else ''


def _scan_typestore(scan: McapScan, channel_id: int) -> Typestore | None:
    channel = scan.channels.get(channel_id)
    schema = scan.schemas.get(channel[1]) if channel is not None else None
    return None if schema is None else _typestore(schema[0], schema[2], schema[1])


def _repair_mcap(bag_dir: Path, storage_file: Path, target: Path | None,
                 source: Path) -> RepairReport:
    """Rebuild an MCAP bag: into `target`, or in place (through WORK_DIR inside the bag)."""
    work = target if target is not None else bag_dir / WORK_DIR
    if target is None:
        _remove_work_dir(work)
    try:
        scan, counts, dropped = _mcap_rebuild(storage_file, work)
    except Exception as error:
        shutil.rmtree(work, ignore_errors=True)
        raise _write_failure(error, work if target is not None else bag_dir, source,
                             target is None) from None
    discarded = storage_file.stat().st_size - scan.end_of_complete_records
    if target is not None:
        return RepairReport(target, STORAGE_MCAP, counts, discarded, True, dropped,
                            scan.records_skipped)
    try:
        os.replace(work / f'{work.name}{STORAGE_FILE_SUFFIXES[STORAGE_MCAP]}', storage_file)
        _write_metadata(bag_dir, storage_file, STORAGE_MCAP)
    except Exception as error:
        raise _write_failure(error, bag_dir, source, True) from None
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return RepairReport(bag_dir, STORAGE_MCAP, counts, discarded, True, dropped,
                        scan.records_skipped)


def _repair_sqlite3(bag_dir: Path, storage_file: Path, target: Path | None,
                    source: Path) -> RepairReport:
    """Repair a SQLite 3 bag: in place, or a copy into `target`."""
    destination_dir = target if target is not None else bag_dir
    destination = storage_file
    if target is not None:
        destination = target / f'{target.name}{STORAGE_FILE_SUFFIXES["sqlite3"]}'
        try:
            target.mkdir(parents=True)
            shutil.copyfile(storage_file, destination)
            for suffix in SQLITE_SIDE_FILES:
                side = storage_file.with_name(storage_file.name + suffix)
                if side.exists():
                    shutil.copyfile(side, destination.with_name(destination.name + suffix))
        except Exception as error:
            shutil.rmtree(target, ignore_errors=True)
            raise _write_failure(error, target, source, False) from None
    try:
        dropped = _sqlite_check(destination, storage_file)
        counts = _write_metadata(destination_dir, destination, 'sqlite3')
    except Exception as error:
        if target is not None:
            shutil.rmtree(target, ignore_errors=True)
        raise _write_failure(error, destination_dir, source, target is None) from None
    return RepairReport(destination_dir, 'sqlite3', counts, 0, True, dropped, 0)


def repair(path: str | os.PathLike[str],
           output: str | os.PathLike[str] | None = None) -> RepairReport:
    """Make a bag that was not closed (killed, crashed, full disk) or is damaged readable.

    MCAP: every complete record is read and rewritten by rosbags into a complete, indexed file
    with metadata.yaml; the new file replaces the old one only once it is complete, so an
    interrupted repair loses nothing. SQLite 3: the db3 is opened read-write, so SQLite rolls
    back an interrupted transaction (committed rows are kept), then metadata.yaml is written
    from it. Messages that do not decode are dropped. In place, a bag that reads completely
    is left as it is.

    Args:
        path: The bag folder (any name; its storage file may be named after another folder),
            or with `output` also its .mcap / .db3 file alone.
        output: Write the repaired bag here instead (a folder that must not exist; the storage
            file is named after it); the original stays untouched. For a bag on a full disk.

    Returns:
        What was done and the messages per topic that can now be read.

    Raises:
        BagError: The path holds no repairable bag (one line: the path and why).
        BagWriteError: The repaired bag cannot be written (a full disk, a read-only folder).
    """
    source = Path(path)
    storage_file, storage = storage_path(source)
    bag_dir = storage_file.parent
    target = None if output is None else Path(output)
    if target is None and source.is_file():
        raise BagError(f'{source} is a storage file: repair its bag folder, or give --output')
    if target is not None:
        if target.exists():
            raise BagError(f'{target} exists already; the repaired bag goes into a new folder')
        if not target.parent.is_dir():
            raise BagError(f'{target.parent} is not a folder')
    else:
        _remove_work_dir(bag_dir / WORK_DIR)  # left by an interrupted repair
        if _is_healthy(bag_dir, storage_file, storage):
            return RepairReport(bag_dir, storage, message_counts(bag_dir), 0, False)
    if storage == STORAGE_MCAP:
        return _repair_mcap(bag_dir, storage_file, target, source)
    return _repair_sqlite3(bag_dir, storage_file, target, source)
