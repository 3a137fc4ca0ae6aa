"""Reading and writing rosbag2 bags (MCAP or SQLite 3) with rosbags; no rclpy here.

Bags are rosbag2 directories in format version 9: ``<bag>/metadata.yaml`` plus one storage
file ``<bag>/<bag name>.mcap`` or ``<bag>/<bag name>.db3``. Every topic carries its message
definition (``ros2msg`` text including all nested types) and its ``type_description_hash``
(RIHS01): an MCAP bag is self-contained for Foxglove and PlotJuggler (no message packages
needed), ``ros2 bag info/play`` read either storage, and ``read_bag`` decodes bags written by
other tools with the bag's own definitions.

Timestamps. The timestamp stored with each message (the MCAP log time, the ``timestamp`` column
of the db3, ``timestamp_ns`` below) is the time the recorder *received* the message: wall clock
(system time), nanoseconds since the Unix epoch, as ``ros2 bag record`` stores by default. It
is never simulation time, even when the nodes run on ``/clock``. Analysis uses the simulation
time in the message itself, ``header.stamp``, wherever a message has a header (joint_states,
reference, sliding_surface, mass_change, diagnostics; ``/clock`` carries it in ``clock``);
``header_stamp_ns`` and ``header_stamps_ns`` extract it. Messages without a header
(``effort_controller/commands``, ``/parameter_events``) are placed on the simulation time axis
by the lockstep protocol (the command answers the joint_states that precedes it), not by their
receive time.

Unclean stop. ``BagWriter.flush`` makes everything written so far survive a SIGKILL of the
process (MCAP: closes the pending chunk and writes it to the file; SQLite 3: commits the
transaction). A killed recording lacks ``metadata.yaml`` (and, for MCAP, the summary and
footer), which rosbags refuses to read; ``repair`` restores both from the storage file.
"""
from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from importlib.metadata import version
import os
from pathlib import Path
import shutil
import sqlite3
import struct
import sys
from types import TracebackType
from typing import Final, NamedTuple

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Connection, MessageDefinitionFormat, Nodetype, Qos
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos
from rosbags.typesys import get_types_from_idl, get_types_from_msg, get_typestore, Stores
from rosbags.typesys.store import Typestore
from ruamel.yaml import YAML

BAG_VERSION: Final = 9
STORAGE_MCAP: Final = 'mcap'
STORAGE_SQLITE3: Final = 'sqlite3'
STORAGE_PLUGINS: Final = {
    STORAGE_MCAP: StoragePlugin.MCAP,
    STORAGE_SQLITE3: StoragePlugin.SQLITE3,
}
STORAGE_FILE_SUFFIXES: Final = {STORAGE_MCAP: '.mcap', STORAGE_SQLITE3: '.db3'}
METADATA_FILE: Final = 'metadata.yaml'
TIMESTAMP_KEY: Final = 'dsmc_ros.timestamp'
TIMESTAMP_MEANING: Final = 'receive time, wall clock, ns since epoch'

_MCAP_MAGIC: Final = b'\x89MCAP0\r\n'
_MCAP_OP_FOOTER: Final = 0x02
_MCAP_OP_DATA_END: Final = 0x0F
_IDL_SEPARATOR: Final = '=' * 80 + '\n'


class BagError(Exception):
    """A bag cannot be written, read or repaired."""


class IncompleteBagError(BagError):
    """The bag was not closed (no metadata.yaml or no MCAP footer); see `repair`."""


class RawRecord(NamedTuple):
    """One message as stored: topic, type, bag timestamp [ns] and serialized CDR bytes."""

    topic: str
    msgtype: str
    timestamp_ns: int
    data: bytes


class BagRecord(NamedTuple):
    """One decoded message: topic, type, bag timestamp [ns] and the message object."""

    topic: str
    msgtype: str
    timestamp_ns: int
    message: object


@dataclass(frozen=True)
class RepairReport:
    """What `repair` did to a bag that was not closed.

    Attributes:
        path: The bag directory.
        storage: 'mcap' or 'sqlite3'.
        message_counts: Messages per topic readable after the repair.
        bytes_discarded: Bytes of an incomplete trailing MCAP record that were cut off.
        wrote_metadata: True if metadata.yaml was (re)written.
    """

    path: Path
    storage: str
    message_counts: dict[str, int]
    bytes_discarded: int
    wrote_metadata: bool


# ---------------------------------------------------------------------------------------------
# Type definitions
# ---------------------------------------------------------------------------------------------

def message_search_dirs() -> list[Path]:
    """Return the ``share`` directories that may hold ``<pkg>/msg/<Type>.msg`` files.

    These are ``<prefix>/share`` of the running Python environment (ROS wheels install their
    interface files there) and of every entry of ``AMENT_PREFIX_PATH`` (a sourced ROS install).
    """
    prefixes = [sys.prefix, *os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)]
    dirs: list[Path] = []
    for prefix in prefixes:
        share = Path(prefix) / 'share'
        if prefix and share.is_dir() and share not in dirs:
            dirs.append(share)
    return dirs


def find_message_definition(msgtype: str, search_dirs: Sequence[Path]) -> Path | None:
    """Return the ``.msg`` file of ``msgtype`` ('pkg/msg/Name') in ``search_dirs``, or None."""
    package, _, name = msgtype.partition('/msg/')
    if not package or not name:
        return None
    for share in search_dirs:
        candidate = share / package / 'msg' / f'{name}.msg'
        if candidate.is_file():
            return candidate
    return None


def _referenced_types(typestore: Typestore, msgtype: str) -> set[str]:
    """Return the message types that the fields of ``msgtype`` refer to."""
    referenced: set[str] = set()

    def visit(field_type: tuple[object, ...]) -> None:
        node_type, detail = field_type
        if node_type == Nodetype.NAME:
            referenced.add(str(detail))
        elif node_type in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            visit(detail[0])  # type: ignore[index]

    _, fields = typestore.fielddefs[msgtype]
    for _, field_type in fields:
        visit(field_type)  # type: ignore[arg-type]
    return referenced


def add_message_types(
    typestore: Typestore,
    msgtypes: Iterable[str],
    search_dirs: Sequence[Path] | None = None,
) -> None:
    """Register in ``typestore`` every type of ``msgtypes`` it lacks, and the types they use.

    Definitions are read from ``<share>/<pkg>/msg/<Type>.msg`` in ``search_dirs`` (default:
    `message_search_dirs`).

    Raises:
        BagError: A type is neither in the store nor found as a .msg file.
    """
    dirs = message_search_dirs() if search_dirs is None else list(search_dirs)
    pending = list(msgtypes)
    while pending:
        msgtype = pending.pop()
        if msgtype not in typestore.fielddefs:
            definition_file = find_message_definition(msgtype, dirs)
            if definition_file is None:
                searched = ', '.join(str(x) for x in dirs) or 'nothing'
                raise BagError(f'No definition of {msgtype!r} (searched {searched}).')
            typestore.register(get_types_from_msg(definition_file.read_text(), msgtype))
        pending.extend(
            x for x in _referenced_types(typestore, msgtype) if x not in typestore.fielddefs)


def make_typestore(
    msgtypes: Iterable[str] = (),
    search_dirs: Sequence[Path] | None = None,
) -> Typestore:
    """Return a fresh ROS 2 Jazzy typestore that also knows every type in ``msgtypes``.

    Types missing from rosbags' built-in Jazzy store are loaded as in `add_message_types`.
    """
    typestore = get_typestore(Stores.ROS2_JAZZY)
    add_message_types(typestore, msgtypes, search_dirs)
    return typestore


# ---------------------------------------------------------------------------------------------
# Writing
# ---------------------------------------------------------------------------------------------

#: rosbags versions whose writer internals `McapAppender` and `Sqlite3Appender` mirror.
FAST_APPEND_ROSBAGS_VERSIONS: Final = ('0.11.',)
_MCAP_MESSAGE_HEADER: Final = struct.Struct('<BQHIQQ')  # opcode, length, channel, seq, 2 times
_MCAP_CHUNK_SIZE: Final = 2**20  # rosbags closes a chunk beyond this many bytes
_SQLITE3_INSERT: Final = 'INSERT INTO messages (topic_id, timestamp, data) VALUES(?, ?, ?)'


class McapAppender:
    """Append messages to a rosbags MCAP writer, like ``Writer.write``, with fewer steps.

    rosbags' ``Writer.write`` + ``McapWriter.write`` build each record with about 20 small
    writes (about 7 us per message here); this packs the record header with one struct call
    and keeps the same bookkeeping (chunk index, chunk and file time range, per-channel and
    per-connection counts, writer time range), so ``Writer.close`` writes the same file.
    test_bag.py checks that the output is byte-identical to rosbags' own.
    """

    def __init__(self, writer: Writer) -> None:
        """Wrap an open rosbags writer with MCAP storage and no compression."""
        self._writer = writer
        self._storage = writer.storage

    def __call__(self, connection: Connection, timestamp: int, data: bytes | memoryview) -> None:
        """Write one message (ns timestamp used as log and publish time)."""
        writer = self._writer
        storage = self._storage
        channel = connection.id
        writer.counts[channel] += 1  # KeyError for a connection of another bag
        chunk = storage.chunk  # type: ignore[union-attr]
        stream = chunk.bio
        chunk.msgs[channel].append((timestamp, stream.tell()))
        stream.write(_MCAP_MESSAGE_HEADER.pack(
            0x05, 22 + len(data), channel, 0, timestamp, timestamp))
        stream.write(data)
        storage.channel_stats[channel] += 1  # type: ignore[union-attr]
        if timestamp < chunk.message_start_time:
            chunk.message_start_time = timestamp
        if timestamp > chunk.message_end_time:
            chunk.message_end_time = timestamp
        if timestamp < storage.message_start_time:  # type: ignore[union-attr]
            storage.message_start_time = timestamp  # type: ignore[union-attr]
        if timestamp > storage.message_end_time:  # type: ignore[union-attr]
            storage.message_end_time = timestamp  # type: ignore[union-attr]
        if timestamp < writer.min_timestamp:
            writer.min_timestamp = timestamp
        if timestamp > writer.max_timestamp:
            writer.max_timestamp = timestamp
        if stream.tell() > _MCAP_CHUNK_SIZE:
            storage.close_chunk()  # type: ignore[union-attr]


class Sqlite3Appender:
    """Append messages to a rosbags SQLite 3 writer, like ``Writer.write``, with fewer steps."""

    def __init__(self, writer: Writer) -> None:
        """Wrap an open rosbags writer with SQLite 3 storage and no compression."""
        self._writer = writer
        self._execute = writer.storage.cursor.execute  # type: ignore[union-attr]

    def __call__(self, connection: Connection, timestamp: int, data: bytes | memoryview) -> None:
        """Insert one message row."""
        writer = self._writer
        writer.counts[connection.id] += 1  # KeyError for a connection of another bag
        self._execute(_SQLITE3_INSERT, (connection.id, timestamp, data))
        if timestamp < writer.min_timestamp:
            writer.min_timestamp = timestamp
        if timestamp > writer.max_timestamp:
            writer.max_timestamp = timestamp


def make_appender(writer: Writer) -> Callable[[Connection, int, bytes | memoryview], None]:
    """Return the fastest correct write function for an open rosbags writer.

    `McapAppender` / `Sqlite3Appender` for the rosbags versions they mirror and bags without
    compression, otherwise the writer's own ``write``.
    """
    from rosbags.rosbag2.enums import CompressionMode
    from rosbags.rosbag2.storage_mcap import McapWriter
    from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer

    if (not version('rosbags').startswith(FAST_APPEND_ROSBAGS_VERSIONS)
            or writer.compression_mode != CompressionMode.NONE):
        return writer.write
    if isinstance(writer.storage, McapWriter) and writer.storage.compression == '':
        return McapAppender(writer)
    if isinstance(writer.storage, Sqlite3Writer):
        return Sqlite3Appender(writer)
    return writer.write


class BagWriter:
    """Write raw CDR messages to a new rosbag2 bag (version 9, MCAP or SQLite 3).

    Use as a context manager or call `open` and `close`. Register each topic once with
    `add_topic`, then `write` serialized messages (the bytes exactly as received, starting
    with the 4-byte CDR encapsulation header) with their bag timestamp in ns. Call `flush`
    periodically to make the data written so far survive a crash of the process.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        storage: str = STORAGE_MCAP,
        *,
        search_dirs: Sequence[Path] | None = None,
        custom_data: dict[str, str] | None = None,
        fast: bool = True,
    ) -> None:
        """Prepare a writer; nothing is created until `open`.

        Args:
            path: Bag directory to create; it must not exist.
            storage: 'mcap' or 'sqlite3'.
            search_dirs: Where to look for .msg files of types rosbags does not know
                (default: `message_search_dirs`).
            custom_data: Extra key/value strings for metadata.yaml ``custom_data``; the
                timestamp convention (`TIMESTAMP_KEY`) is always added.
            fast: Use the fast appenders if the installed rosbags supports them (False:
                always rosbags' own ``Writer.write``).

        Raises:
            BagError: Unknown storage or the path exists.
        """
        if storage not in STORAGE_PLUGINS:
            raise BagError(
                f'Unknown storage {storage!r}; expected one of {sorted(STORAGE_PLUGINS)}.')
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f'{self.path} exists already; a bag is never overwritten.')
        self.storage = storage
        self._search_dirs = search_dirs
        self._custom_data = {TIMESTAMP_KEY: TIMESTAMP_MEANING, **(custom_data or {})}
        self._typestore = get_typestore(Stores.ROS2_JAZZY)
        self._writer: Writer | None = None
        self._connections: list[Connection] = []
        self._counts: dict[int, int] = {}
        self._append: Callable[[Connection, int, bytes | memoryview], None] | None = None
        self._fast = fast

    @property
    def is_open(self) -> bool:
        """Return True between `open` and `close`."""
        return self._writer is not None

    @property
    def storage_file(self) -> Path:
        """Return the path of the storage file inside the bag directory."""
        return self.path / f'{self.path.name}{STORAGE_FILE_SUFFIXES[self.storage]}'

    def open(self) -> None:
        """Create the bag directory and the storage file."""
        if self._writer is not None:
            raise BagError(f'{self.path} is open already.')
        writer = Writer(self.path, version=BAG_VERSION,
                        storage_plugin=STORAGE_PLUGINS[self.storage])
        for key, value in self._custom_data.items():
            writer.set_custom_data(key, value)
        writer.open()
        if self.storage == STORAGE_SQLITE3:
            # Commits (see `flush`) without fsync: 0.4 ms instead of 4 ms or more per commit,
            # so the recording loop never stalls on the disk. Committed rows survive a crash
            # of the process (they are in the OS page cache), not a crash of the OS.
            writer.storage.conn.execute('PRAGMA synchronous=OFF')  # type: ignore[union-attr]
        self._writer = writer
        self._counts = writer.counts
        self._append = (make_appender(writer) if self._fast else writer.write)

    def add_topic(
        self,
        topic: str,
        msgtype: str,
        offered_qos_profiles: Sequence[Qos] = (),
    ) -> Connection:
        """Register a topic and return the connection to pass to `write`.

        Args:
            topic: Fully qualified topic name, e.g. '/joint_states'.
            msgtype: Message type, e.g. 'sensor_msgs/msg/JointState'.
            offered_qos_profiles: QoS of the publishers, stored for playback.

        Raises:
            BagError: Bag not open, or the type definition cannot be found.
        """
        writer = self._require_open()
        add_message_types(self._typestore, [msgtype], self._search_dirs)
        connection = writer.add_connection(
            topic, msgtype, typestore=self._typestore,
            offered_qos_profiles=list(offered_qos_profiles))
        self._connections.append(connection)
        return connection

    def write(self, connection: Connection, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Write one serialized message with its bag timestamp (ns since epoch).

        Uses `McapAppender` / `Sqlite3Appender` (same result as rosbags' ``Writer.write``, a
        third of the cost) when the installed rosbags is the version they mirror.
        """
        append = self._append
        if append is None:
            raise BagError(f'{self.path} is not open.')
        append(connection, timestamp_ns, data)

    def flush(self) -> None:
        """Make every message written so far survive a SIGKILL of this process.

        MCAP: closes the pending chunk (schemas, channels and messages) and writes it to the
        file. SQLite 3: commits the open transaction. Without this, rosbags keeps up to 1 MiB
        (MCAP) or everything since `open` (SQLite 3) in memory until `close`. Cost: one chunk
        record or one commit; call it a few times per second, not per message.
        """
        storage = self._require_open().storage
        if self.storage == STORAGE_MCAP:
            if storage.chunk.bio.tell():  # type: ignore[union-attr]
                storage.close_chunk()  # type: ignore[union-attr]
            storage.bio.flush()  # type: ignore[union-attr]
        else:
            storage.conn.commit()  # type: ignore[union-attr]

    @property
    def message_counts(self) -> dict[str, int]:
        """Return the messages written per topic (0 for topics without any), also after close."""
        counts: dict[str, int] = {}
        for connection in self._connections:
            counts[connection.topic] = (
                counts.get(connection.topic, 0) + self._counts.get(connection.id, 0))
        return counts

    def close(self) -> None:
        """Finish the storage file and write metadata.yaml; a second call does nothing."""
        writer, self._writer = self._writer, None
        self._append = None
        if writer is not None:
            writer.close()

    def __enter__(self) -> BagWriter:
        """Open the bag."""
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc_value: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        """Close the bag, also after an exception (what was written is kept)."""
        self.close()

    def _require_open(self) -> Writer:
        if self._writer is None:
            raise BagError(f'{self.path} is not open.')
        return self._writer


# ---------------------------------------------------------------------------------------------
# Reading
# ---------------------------------------------------------------------------------------------

def _storage_path(path: Path) -> tuple[Path, str]:
    """Return (storage file, storage id) of a bag directory or storage file."""
    if path.is_file():
        for storage, suffix in STORAGE_FILE_SUFFIXES.items():
            if path.suffix == suffix:
                return path, storage
        raise BagError(f'{path} is neither a bag directory nor an .mcap or .db3 file.')
    if not path.is_dir():
        raise BagError(f'{path} does not exist.')
    found = [(p, s) for s, suffix in STORAGE_FILE_SUFFIXES.items()
             for p in sorted(path.glob(f'*{suffix}'))]
    if len(found) != 1:
        raise BagError(f'{path}: expected one .mcap or .db3 file, found {len(found)}.')
    return found[0]


def _open_reader(path: Path) -> AnyReader:
    """Open a bag (directory or storage file) with the definitions it carries."""
    storage_file, storage = _storage_path(path)
    if path.is_dir() and not (path / METADATA_FILE).exists():
        raise IncompleteBagError(
            f'{path} has no {METADATA_FILE} (was the recorder killed?); '
            'run dsmc_ros.bag.repair(path) first.')
    if storage == STORAGE_MCAP and not _has_mcap_end_magic(storage_file):
        raise IncompleteBagError(
            f'{storage_file} has no MCAP footer (was the recorder killed?); '
            'run dsmc_ros.bag.repair(path) first.')
    reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY))
    try:
        reader.open()
    except Exception as error:
        raise BagError(f'{path}: {error}') from error
    return reader


def _has_mcap_end_magic(storage_file: Path) -> bool:
    """Return True if the MCAP file ends with its closing magic (it was closed)."""
    with storage_file.open('rb') as stream:
        if stream.seek(0, os.SEEK_END) < 2 * len(_MCAP_MAGIC):
            return False
        stream.seek(-len(_MCAP_MAGIC), os.SEEK_END)
        return stream.read() == _MCAP_MAGIC


def _selected(reader: AnyReader, topics: Iterable[str] | None) -> list[Connection]:
    wanted = None if topics is None else set(topics)
    return [c for c in reader.connections if wanted is None or c.topic in wanted]


@contextmanager
def _messages(
    path: str | os.PathLike[str], topics: Iterable[str] | None,
) -> Iterator[tuple[AnyReader, list[Connection], Iterator[tuple[Connection, int, bytes]]]]:
    """Open a bag; give (reader, selected connections, their messages in timestamp order)."""
    reader = _open_reader(Path(path))
    try:
        connections = _selected(reader, topics)
        yield reader, connections, (reader.messages(connections=connections) if connections
                                    else iter(()))
    finally:
        reader.close()


def iter_raw(
    path: str | os.PathLike[str],
    topics: Iterable[str] | None = None,
) -> Iterator[RawRecord]:
    """Yield the stored messages in bag-timestamp order, without decoding them.

    Args:
        path: Bag directory (with metadata.yaml) or a single .mcap / .db3 file.
        topics: Only these fully qualified topic names (default: all).

    Raises:
        IncompleteBagError: The bag was not closed; `repair` it first.
    """
    with _messages(path, topics) as (_, _, messages):
        for connection, timestamp_ns, data in messages:
            yield RawRecord(connection.topic, connection.msgtype, timestamp_ns, bytes(data))


def iter_bag(
    path: str | os.PathLike[str],
    topics: Iterable[str] | None = None,
) -> Iterator[BagRecord]:
    """Yield decoded messages in bag-timestamp order.

    Messages are decoded with the definitions stored in the bag (so bags of other tools and
    custom types work); bags without definitions fall back to the ROS 2 Jazzy types.

    Args:
        path: Bag directory (with metadata.yaml) or a single .mcap / .db3 file.
        topics: Only these fully qualified topic names (default: all).

    Raises:
        IncompleteBagError: The bag was not closed; `repair` it first.
    """
    with _messages(path, topics) as (reader, _, messages):
        for connection, timestamp_ns, data in messages:
            yield BagRecord(connection.topic, connection.msgtype, timestamp_ns,
                            reader.deserialize(data, connection.msgtype))


def read_bag(
    path: str | os.PathLike[str],
    topics: Iterable[str] | None = None,
) -> dict[str, list[tuple[int, object]]]:
    """Return {topic: [(bag timestamp ns, decoded message), ...]} in timestamp order.

    Every selected topic registered in the bag is a key, also one without messages.

    Raises:
        IncompleteBagError: The bag was not closed; `repair` it first.
    """
    with _messages(path, topics) as (reader, connections, messages):
        result: dict[str, list[tuple[int, object]]] = {c.topic: [] for c in connections}
        deserialize = reader.deserialize
        for connection, timestamp_ns, data in messages:
            result[connection.topic].append((timestamp_ns, deserialize(data, connection.msgtype)))
        return result


def read_raw(
    path: str | os.PathLike[str],
    topics: Iterable[str] | None = None,
) -> dict[str, list[tuple[int, bytes]]]:
    """Return {topic: [(bag timestamp ns, CDR bytes), ...]} in timestamp order."""
    with _messages(path, topics) as (_, connections, messages):
        result: dict[str, list[tuple[int, bytes]]] = {c.topic: [] for c in connections}
        for connection, timestamp_ns, data in messages:
            result[connection.topic].append((timestamp_ns, bytes(data)))
        return result


def topic_types(path: str | os.PathLike[str]) -> dict[str, str]:
    """Return {topic: message type} of every topic registered in the bag."""
    reader = _open_reader(Path(path))
    try:
        return {c.topic: c.msgtype for c in reader.connections}
    finally:
        reader.close()


def message_counts(path: str | os.PathLike[str]) -> dict[str, int]:
    """Return {topic: number of messages} from the bag's index (no message is decoded)."""
    reader = _open_reader(Path(path))
    try:
        counts: dict[str, int] = {}
        for connection in reader.connections:
            counts[connection.topic] = counts.get(connection.topic, 0) + connection.msgcount
        return counts
    finally:
        reader.close()


def header_stamp_ns(message: object) -> int | None:
    """Return ``header.stamp`` (or ``clock`` of rosgraph_msgs/Clock) in ns, None if absent."""
    stamp = getattr(getattr(message, 'header', None), 'stamp', None)
    if stamp is None:
        stamp = getattr(message, 'clock', None)
    if stamp is None:
        return None
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def header_stamps_ns(records: Sequence[tuple[int, object]]) -> np.ndarray:
    """Return the header stamps [ns] of (timestamp, message) pairs as an int64 array.

    Raises:
        BagError: A message has no header stamp.
    """
    stamps = np.empty(len(records), dtype=np.int64)
    for index, (_, message) in enumerate(records):
        stamp = header_stamp_ns(message)
        if stamp is None:
            raise BagError(f'{type(message).__name__} has no header stamp.')
        stamps[index] = stamp
    return stamps


# ---------------------------------------------------------------------------------------------
# Repair of bags that were not closed
# ---------------------------------------------------------------------------------------------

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
            if magic != _MCAP_MAGIC[:len(magic)]:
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
                if opcode in (_MCAP_OP_DATA_END, _MCAP_OP_FOOTER):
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
            for section in definition.split(_IDL_SEPARATOR):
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
    storage_file, storage = _storage_path(bag_dir)
    if storage_file.parent != bag_dir:
        raise BagError(f'{bag_dir} is not a bag directory.')
    has_metadata = (bag_dir / METADATA_FILE).exists()
    if storage == STORAGE_MCAP:
        if not _has_mcap_end_magic(storage_file):
            counts, bytes_discarded = _repair_mcap(bag_dir, storage_file)
            return RepairReport(bag_dir, storage, counts, bytes_discarded, True)
    else:
        _repair_sqlite3(storage_file)
    if has_metadata:
        return RepairReport(bag_dir, storage, message_counts(bag_dir), 0, False)
    counts = _write_metadata(bag_dir, storage_file, storage)
    return RepairReport(bag_dir, storage, counts, 0, True)
