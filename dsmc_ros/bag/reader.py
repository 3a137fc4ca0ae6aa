"""Reading rosbag2 bags of either storage, with the definitions they carry; no rclpy here.

Messages are decoded with the definitions stored in the bag (so bags of other tools and custom
types work). Timestamps: see dsmc_ros.bag.layout; analysis uses the header stamps
(`header_stamp_ns`), never the bag's receive times.

`read_bag(..., views=True)` (what the analysis reads a run with) decodes the loop's two message
types without rosbags: a sensor_msgs/JointState of the layout last seen on its topic is
unpacked with one struct call (dsmc_ros.cdr.joint_state, the nodes' reader), a
std_msgs/Float64MultiArray by dsmc_ros.runkey.cdr. Their views have the same values (the same
8 bytes per double, the same text) under the attributes the analysis and the tags read; any
other message, and one those readers refuse (another layout first, big-endian CDR), is
decoded by rosbags as before. About 45 us per message less: a paper run has 600,000.

`read_bag` and `read_raw` run with Python's cyclic garbage collector paused
(`cyclic_gc_paused`). A bag's messages are millions of objects without reference cycles, and
the full collections their allocations trigger walked all those already read, again and again
as the heap grew (reading a paper run's 600,000 messages: 9.0 s, 4.4 to 5.5 s paused). The
first collections after the reading still walk them, once per generation; a caller that keeps
them to its end can `gc.freeze()` them before (dsmc_analyze does: docs/performance.md).

Damaged input never escapes as a rosbags, SQLite or decoding error: every reading function
raises `BagError` (`IncompleteBagError` for a bag that was not closed) with one line naming
the bag and the cause.
"""
from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager, suppress
import gc
import os
from pathlib import Path
import struct

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Connection
from rosbags.typesys import get_typestore, Stores

from .layout import (
    BagError, BagRecord, error_text, has_mcap_end_magic, IncompleteBagError, METADATA_FILE,
    RawRecord, STORAGE_MCAP, storage_path)
from ..cdr.joint_state import JointStateReader
from ..runkey.cdr import effort_command_from_cdr

JOINT_STATE_TYPE = 'sensor_msgs/msg/JointState'
FLOAT64_MULTI_ARRAY_TYPE = 'std_msgs/msg/Float64MultiArray'
Decoder = Callable[[int, bytes], object]
MAX_LAYOUTS = 16
"""JointState layouts kept per topic by `read_bag(views=True)` (bounded: strangers)."""


@contextmanager
def cyclic_gc_paused() -> Iterator[None]:
    """Pause Python's cyclic garbage collector in the block (nested: the outermost resumes it).

    For blocks that allocate many objects without reference cycles (freed by their reference
    counts all the same), where each collection would walk every object already made.
    """
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


def _damaged(path: Path, error: Exception) -> BagError:
    """Return the BagError for a bag that rosbags (or SQLite, or the decoder) cannot read."""
    if isinstance(error, BagError):
        return error
    return BagError(f'{path} is damaged ({error_text(error)}); dsmc_repair {path} --output DIR '
                    'may recover the intact part')


def _open_reader(path: Path) -> AnyReader:
    """Open a bag (directory or storage file) with the definitions it carries."""
    storage_file, storage = storage_path(path)
    if path.is_dir() and not (path / METADATA_FILE).exists():
        raise IncompleteBagError(
            f'{path} has no {METADATA_FILE} (was the recorder killed?); run dsmc_repair {path}')
    if storage == STORAGE_MCAP and not has_mcap_end_magic(storage_file):
        raise IncompleteBagError(
            f'{storage_file} has no MCAP footer (was the recorder killed?); run dsmc_repair '
            f'{path}')
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY))
        reader.open()
    except Exception as error:
        raise _damaged(path, error) from None
    return reader


def _selected(reader: AnyReader, topics: Iterable[str] | None) -> list[Connection]:
    wanted = None if topics is None else set(topics)
    return [c for c in reader.connections if wanted is None or c.topic in wanted]


@contextmanager
def _messages(
    path: str | os.PathLike[str], topics: Iterable[str] | None,
) -> Iterator[tuple[AnyReader, list[Connection], Iterator[tuple[Connection, int, bytes]]]]:
    """Open a bag; give (reader, selected connections, their messages in timestamp order).

    An error of reading (or of decoding, inside the block) becomes a `BagError`.
    """
    bag_path = Path(path)
    reader = _open_reader(bag_path)
    try:
        connections = _selected(reader, topics)
        yield reader, connections, (reader.messages(connections=connections) if connections
                                    else iter(()))
    except Exception as error:
        raise _damaged(bag_path, error) from None
    finally:
        with suppress(Exception):
            reader.close()


def _decode(reader: AnyReader, connection: Connection, timestamp_ns: int,
            data: bytes | memoryview) -> object:
    """Decode one message; a BagError names the topic and the time if it does not decode."""
    try:
        return reader.deserialize(data, connection.msgtype)
    except Exception as error:
        raise BagError(f'a message on {connection.topic} ({connection.msgtype}, bag time '
                       f'{timestamp_ns} ns) does not decode ({error_text(error)}); dsmc_repair '
                       '--output DIR drops such messages') from None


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
                            _decode(reader, connection, timestamp_ns, data))


def _decoder(reader: AnyReader, connection: Connection, views: bool) -> Decoder:
    """Return the decoder of `read_bag` for one connection's messages."""
    def decode(timestamp_ns: int, data: bytes) -> object:
        return _decode(reader, connection, timestamp_ns, data)

    if not views:
        return decode
    if connection.msgtype == JOINT_STATE_TYPE:
        # the last layout of each message size: a stranger's messages of another layout on
        # the topic, in between the run's, do not send all of these back to rosbags
        readers: dict[int, JointStateReader] = {}

        def joint_state(timestamp_ns: int, data: bytes) -> object:
            joint_states = readers.get(len(data))
            view = None if joint_states is None else joint_states.read(data)
            if view is None:  # a layout not seen yet: rosbags decodes it, and it is learned
                message = decode(timestamp_ns, data)
                if joint_states is None:
                    if len(readers) >= MAX_LAYOUTS:
                        readers.clear()
                    joint_states = readers[len(data)] = JointStateReader()
                joint_states.learn(message)
                view = joint_states.read(data)
                return message if view is None else view
            return view
        return joint_state
    if connection.msgtype == FLOAT64_MULTI_ARRAY_TYPE:
        def effort_command(timestamp_ns: int, data: bytes) -> object:
            view = effort_command_from_cdr(bytes(data))
            if view is None:
                return decode(timestamp_ns, data)
            view.data = struct.unpack(f'<{len(view.data) // 8}d', view.data)  # as a message's
            return view
        return effort_command
    return decode


def read_bag(
    path: str | os.PathLike[str],
    topics: Iterable[str] | None = None,
    views: bool = False,
) -> dict[str, list[tuple[int, object]]]:
    """Return {topic: [(bag timestamp ns, decoded message), ...]} in timestamp order.

    Every selected topic registered in the bag is a key, also one without messages.

    Args:
        path: Bag directory (with metadata.yaml) or a single .mcap / .db3 file.
        topics: Only these fully qualified topic names (default: all).
        views: JointStates and Float64MultiArrays as the views of the module's docstring
            (header, name, position, velocity, effort as tuples; layout.dim[i].label, data),
            not rosbags messages.

    Raises:
        IncompleteBagError: The bag was not closed; `repair` it first.
    """
    with cyclic_gc_paused(), _messages(path, topics) as (reader, connections, messages):
        result: dict[str, list[tuple[int, object]]] = {c.topic: [] for c in connections}
        decoders = {c.id: _decoder(reader, c, views) for c in connections}
        for connection, timestamp_ns, data in messages:
            result[connection.topic].append(
                (timestamp_ns, decoders[connection.id](timestamp_ns, data)))
        return result


def read_raw(
    path: str | os.PathLike[str],
    topics: Iterable[str] | None = None,
) -> dict[str, list[tuple[int, bytes]]]:
    """Return {topic: [(bag timestamp ns, CDR bytes), ...]} in timestamp order."""
    with cyclic_gc_paused(), _messages(path, topics) as (_, connections, messages):
        result: dict[str, list[tuple[int, bytes]]] = {c.topic: [] for c in connections}
        for connection, timestamp_ns, data in messages:
            result[connection.topic].append((timestamp_ns, bytes(data)))
        return result


def topic_types(path: str | os.PathLike[str]) -> dict[str, str]:
    """Return {topic: message type} of every topic registered in the bag."""
    with _messages(path, ()) as (reader, _, _):
        return {c.topic: c.msgtype for c in reader.connections}


def message_counts(path: str | os.PathLike[str]) -> dict[str, int]:
    """Return {topic: number of messages} from the bag's index (no message is decoded)."""
    with _messages(path, ()) as (reader, _, _):
        counts: dict[str, int] = {}
        for connection in reader.connections:
            counts[connection.topic] = counts.get(connection.topic, 0) + connection.msgcount
        return counts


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
