"""Writing rosbag2 bags (version 9, MCAP or SQLite 3) from serialized messages; no rclpy here.

`BagWriter` takes the CDR bytes exactly as received (the recorder never decodes a message),
registers each topic with its full definition and type hash, and can `flush` so that a SIGKILL
loses at most what came since the last flush (see dsmc_ros.bag.repair).

A failing disk (full, read-only, gone) raises `BagWriteError` with one line naming the bag and
the cause, from `open`, `write`, `flush` or `close`. After such an error `close` still releases
the files (it finishes the bag if it can); what was flushed before stays readable after
`repair`, which can write its result to another disk.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from contextlib import suppress
import os
from pathlib import Path
from types import TracebackType

from rosbags.interfaces import Connection, Qos
from rosbags.rosbag2 import Writer, WriterError
from rosbags.typesys import get_typestore, Stores

from .fast_append import make_appender
from .layout import (
    BAG_VERSION, BagError, BagWriteError, error_text, is_write_failure, STORAGE_FILE_SUFFIXES,
    STORAGE_MCAP, STORAGE_PLUGINS, STORAGE_SQLITE3, TIMESTAMP_KEY, TIMESTAMP_MEANING)
from .msgtypes import add_message_types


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
        self._failure: BagWriteError | None = None

    @property
    def failure(self) -> BagWriteError | None:
        """The first write error since `open` (the bag is then incomplete), or None."""
        return self._failure

    @property
    def is_open(self) -> bool:
        """Return True between `open` and `close`."""
        return self._writer is not None

    @property
    def storage_file(self) -> Path:
        """Return the path of the storage file inside the bag directory."""
        return self.path / f'{self.path.name}{STORAGE_FILE_SUFFIXES[self.storage]}'

    def open(self) -> None:  # noqa: A003 (public API, as rosbags' Writer.open)
        """Create the bag directory and the storage file.

        Raises:
            BagError: The bag is open already or its path exists now.
            BagWriteError: The directory or file cannot be created (permissions, full disk).
        """
        if self._writer is not None:
            raise BagError(f'{self.path} is open already.')
        writer = Writer(self.path, version=BAG_VERSION,
                        storage_plugin=STORAGE_PLUGINS[self.storage])
        for key, value in self._custom_data.items():
            writer.set_custom_data(key, value)
        try:
            writer.open()
            if self.storage == STORAGE_SQLITE3:
                # Commits (see `flush`) without fsync: 0.4 ms instead of 4 ms or more per
                # commit, so the recording loop never stalls on the disk. Committed rows
                # survive a crash of the process (they are in the OS page cache), not a crash
                # of the OS.
                writer.storage.conn.execute('PRAGMA synchronous=OFF')  # type: ignore[union-attr]
        except WriterError as error:
            raise BagError(f'{self.path} exists already; a bag is never overwritten.') from error
        except Exception as error:
            if not is_write_failure(error):
                raise
            with suppress(Exception):
                writer.abort()
            raise BagWriteError(
                f'cannot create bag {self.path}: {error_text(error)}') from None
        self._failure = None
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
            BagWriteError: The storage cannot be written (SQLite 3 writes the topic at once).
        """
        writer = self._require_open()
        add_message_types(self._typestore, [msgtype], self._search_dirs)
        try:
            connection = writer.add_connection(
                topic, msgtype, typestore=self._typestore,
                offered_qos_profiles=list(offered_qos_profiles))
        except Exception as error:
            raise self._write_failure(error) from None
        self._connections.append(connection)
        return connection

    def write(self, connection: Connection, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Write one serialized message with its bag timestamp (ns since epoch).

        Uses `McapAppender` / `Sqlite3Appender` (same result as rosbags' ``Writer.write``, a
        third of the cost) when the installed rosbags is the version they mirror.

        Raises:
            BagWriteError: The disk refused the data (full, read-only, gone).
        """
        append = self._append
        if append is None:
            raise BagError(f'{self.path} is not open.')
        try:
            append(connection, timestamp_ns, data)
        except Exception as error:
            # try costs nothing until it raises; the appender writes to disk only when a chunk
            # (1 MiB) is full.
            raise self._write_failure(error) from None

    def _write_failure(self, error: Exception) -> Exception:
        """Return the BagWriteError for `error` (remembered), or `error` if it is no I/O error."""
        if not is_write_failure(error):
            return error
        failure = BagWriteError(f'cannot write bag {self.path}: {error_text(error)}')
        if self._failure is None:
            self._failure = failure
        return failure

    def flush(self) -> None:
        """Make every message written so far survive a SIGKILL of this process.

        MCAP: closes the pending chunk (schemas, channels and messages) and writes it to the
        file. SQLite 3: commits the open transaction. Without this, rosbags keeps up to 1 MiB
        (MCAP) or everything since `open` (SQLite 3) in memory until `close`. Cost: one chunk
        record or one commit; call it a few times per second, not per message.

        Raises:
            BagWriteError: The disk refused the data (full, read-only, gone).
        """
        storage = self._require_open().storage
        try:
            if self.storage == STORAGE_MCAP:
                if storage.chunk.bio.tell():  # type: ignore[union-attr]
                    storage.close_chunk()  # type: ignore[union-attr]
                storage.bio.flush()  # type: ignore[union-attr]
            else:
                storage.conn.commit()  # type: ignore[union-attr]
        except Exception as error:
            raise self._write_failure(error) from None

    @property
    def message_counts(self) -> dict[str, int]:
        """Return the messages written per topic (0 for topics without any), also after close."""
        counts: dict[str, int] = {}
        for connection in self._connections:
            counts[connection.topic] = (
                counts.get(connection.topic, 0) + self._counts.get(connection.id, 0))
        return counts

    def close(self) -> None:
        """Finish the storage file and write metadata.yaml; a second call does nothing.

        After a write error (`failure`), or if finishing fails, the files are released without
        index and metadata.yaml instead (the counts would not match what reached the disk):
        the bag is then as a killed recorder leaves it, and `repair` makes it readable.

        Raises:
            BagWriteError: The bag could not be finished; the message names the bag, the cause
                and the repair (``dsmc_repair BAG --output DIR`` if the disk is full).
        """
        writer, self._writer = self._writer, None
        self._append = None
        if writer is None:
            return
        if self._failure is None:
            try:
                writer.close()
                return
            except Exception as error:
                if not is_write_failure(error):
                    with suppress(Exception):
                        writer.abort()
                    raise
                self._failure = BagWriteError(
                    f'cannot close bag {self.path}: {error_text(error)}')
        # MCAP: closes the file (its flush may fail again); SQLite 3: rolls back what was not
        # committed. What `flush` wrote before stays.
        with suppress(Exception):
            writer.abort()
        raise BagWriteError(
            f'{self._failure}; the bag is incomplete: dsmc_repair {self.path} --output DIR '
            'recovers what was flushed (on another disk if this one is full)')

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
