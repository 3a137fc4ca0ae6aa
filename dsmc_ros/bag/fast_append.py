"""The fast write path: rosbags' MCAP and SQLite 3 writers fed without `Writer.write`.

This is the one module that leans on rosbags internals (the writer's chunk, counts and time
range). `make_appender` uses it only for the rosbags versions it mirrors
(`FAST_APPEND_ROSBAGS_VERSIONS`) and for uncompressed bags; otherwise it falls back to rosbags'
public ``Writer.write``. test_bag checks that both paths write byte-identical files.
"""
from __future__ import annotations

from collections.abc import Callable
from importlib.metadata import version
import struct
from typing import Final

from rosbags.interfaces import Connection
from rosbags.rosbag2 import Writer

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
