"""The bag format dsmc_ros writes and reads: rosbag2 version 9, MCAP or SQLite 3; no rclpy here.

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
footer), which rosbags refuses to read; ``repair`` (``dsmc_repair``) restores both from the
storage file.

Errors are `BagError` (the input: no bag, damaged, not closed: `IncompleteBagError`) or
`BagWriteError` (the output: cannot create or write, e.g. a full disk or a read-only folder);
their messages are one line that names the path and the cause (`error_text`).
"""
from __future__ import annotations

from dataclasses import dataclass
import os
from pathlib import Path
import sqlite3
import stat
from typing import Final, NamedTuple

from rosbags.rosbag2 import StoragePlugin

from ..interface import escape_text, file_type_name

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

BAG_SIDE_FILES: Final = (METADATA_FILE, f'{METADATA_FILE}.tmp')
"""Files in a bag folder that the reader or `repair` open besides the storage file."""
SQLITE_SIDE_SUFFIXES: Final = ('-journal', '-wal', '-shm')
"""Files next to a .db3 that SQLite opens with it (its uncommitted state)."""

MCAP_MAGIC: Final = b'\x89MCAP0\r\n'
MCAP_OP_FOOTER: Final = 0x02
MCAP_OP_DATA_END: Final = 0x0F
IDL_SEPARATOR: Final = '=' * 80 + '\n'


MAX_CAUSE_LENGTH: Final = 240


class BagError(Exception):
    """A bag cannot be written, read or repaired; the message is one line."""


class IncompleteBagError(BagError):
    """The bag was not closed (no metadata.yaml or no MCAP footer); see `repair`."""


class BagWriteError(BagError):
    """A bag (or a repaired copy) cannot be created or written: permissions, a full disk, ..."""


def error_text(error: BaseException) -> str:
    """Return the cause of an error as one short line.

    An OSError gives its strerror (``No space left on device``), with its file name if it has
    one; SQLite errors their message (``database or disk is full``); anything else its type
    and message, whitespace collapsed, at most `MAX_CAUSE_LENGTH` characters.
    """
    if isinstance(error, OSError) and error.strerror:
        text = error.strerror + (f': {error.filename}' if error.filename else '')
    elif isinstance(error, (sqlite3.Error, BagError)):
        text = str(error)
    else:
        text = f'{type(error).__name__}: {error}' if str(error) else type(error).__name__
    text = ' '.join(text.split())
    return text if len(text) <= MAX_CAUSE_LENGTH else text[:MAX_CAUSE_LENGTH - 3] + '...'


def is_write_failure(error: BaseException) -> bool:
    """Return True for an error of writing (OS errors, SQLite full / read-only / I/O)."""
    if isinstance(error, OSError):
        return True
    return isinstance(error, sqlite3.OperationalError) and any(
        word in str(error) for word in ('disk is full', 'readonly', 'read-only', 'disk I/O',
                                        'unable to open'))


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
    """What `repair` did to a bag that was not closed or is damaged.

    Attributes:
        path: The repaired bag directory (the output folder, if one was given).
        storage: 'mcap' or 'sqlite3'.
        message_counts: Messages per topic readable after the repair.
        bytes_discarded: Bytes of an incomplete trailing MCAP record that were cut off.
        wrote_metadata: True if metadata.yaml was (re)written (False: the bag was complete).
        messages_dropped: Messages left out because they do not decode.
        records_skipped: MCAP records (chunks or records in one) left out as unreadable.
    """

    path: Path
    storage: str
    message_counts: dict[str, int]
    bytes_discarded: int
    wrote_metadata: bool
    messages_dropped: int = 0
    records_skipped: int = 0


def _mode(path: Path) -> int | None:
    """Return the st_mode of `path` (links followed), None if it does not exist."""
    try:
        return os.stat(path).st_mode
    except FileNotFoundError:
        return None
    except OSError as error:
        raise BagError(f'cannot read {escape_text(str(path))}: {error_text(error)}') from None


def _refuse_special(path: Path) -> None:
    """Raise BagError if `path` exists and is no regular file (reading a FIFO would hang)."""
    mode = _mode(path)
    if mode is not None and not stat.S_ISREG(mode):
        raise BagError(f'{escape_text(str(path))} is {file_type_name(mode)}, not a regular '
                       'file: a bag holds regular files only')


def storage_path(path: Path) -> tuple[Path, str]:
    """Return (storage file, storage id) of a bag directory or storage file.

    The storage file may have any name (a renamed or copied bag folder keeps its old one).
    Every file a reader or `repair` opens in the bag folder (the storage file, metadata.yaml,
    SQLite's side files) must be a regular file: a FIFO named ``bag.mcap`` would block the
    first read forever, a device never end.

    Raises:
        BagError: No bag there, or one of its files is a FIFO, a device, a folder, ...
    """
    shown = escape_text(str(path))
    mode = _mode(path)
    if mode is None:
        raise BagError(f'{shown} does not exist.')
    if stat.S_ISREG(mode):
        for storage, suffix in STORAGE_FILE_SUFFIXES.items():
            if path.suffix == suffix:
                _check_side_files(path, storage)
                return path, storage
        raise BagError(f'{shown} is neither a bag directory nor an .mcap or .db3 file.')
    if not stat.S_ISDIR(mode):
        raise BagError(f'{shown} is {file_type_name(mode)}, not a bag directory or an .mcap '
                       'or .db3 file')
    found = [(p, s) for s, suffix in STORAGE_FILE_SUFFIXES.items()
             for p in sorted(path.glob(f'*{suffix}'))]
    if len(found) != 1:
        raise BagError(f'{shown}: expected one .mcap or .db3 file, found {len(found)}.')
    storage_file, storage = found[0]
    _refuse_special(storage_file)
    for name in BAG_SIDE_FILES:
        _refuse_special(path / name)
    _check_side_files(storage_file, storage)
    return storage_file, storage


def _check_side_files(storage_file: Path, storage: str) -> None:
    if storage == STORAGE_SQLITE3:
        for suffix in SQLITE_SIDE_SUFFIXES:
            side = storage_file.with_name(storage_file.name + suffix)
            _refuse_special(side)


def has_mcap_end_magic(storage_file: Path) -> bool:
    """Return True if the MCAP file ends with its closing magic (it was closed).

    Raises:
        BagError: The file cannot be read.
    """
    try:
        return _ends_with_magic(storage_file)
    except OSError as error:
        raise BagError(f'cannot read {storage_file}: {error_text(error)}') from None


def _ends_with_magic(storage_file: Path) -> bool:
    with storage_file.open('rb') as stream:
        if stream.seek(0, os.SEEK_END) < 2 * len(MCAP_MAGIC):
            return False
        stream.seek(-len(MCAP_MAGIC), os.SEEK_END)
        return stream.read() == MCAP_MAGIC
