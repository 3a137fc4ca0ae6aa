"""A streaming reader of the complete records of an MCAP file that was cut off or is damaged.

rosbags reads an MCAP file through its summary and footer, which a killed recording lacks;
`McapScan` reads the records themselves, front to back, the way `dsmc_ros.bag.repair` needs
them to rebuild the bag: the messages (also those inside chunks, uncompressed, zstd or lz4)
with the schemas and channels they refer to, up to the first record that is cut off, skipping
a record that cannot be read.
"""
from __future__ import annotations

from collections.abc import Iterator
from contextlib import suppress
from pathlib import Path
from typing import Any

from rosbags.interfaces import Qos
from rosbags.rosbag2.metadata import parse_qos

from .layout import BagError, error_text, MCAP_MAGIC, MCAP_OP_DATA_END, MCAP_OP_FOOTER

_MCAP_CHUNK = 0x06
_MCAP_SCHEMA, _MCAP_CHANNEL, _MCAP_MESSAGE = 0x03, 0x04, 0x05


class McapScan:
    """Streaming reader of the complete records of a possibly truncated or damaged MCAP file.

    `messages` yields the messages of the message records (also those inside chunks) in file
    order, with the schemas and channels it meets on the way (and, where a closed file's
    summary still has them, those of the summary: a damaged schema in the data keeps its
    copy there). It stops at the first record that is cut off (or at DataEnd / Footer) and
    skips a record it cannot read; in a chunk whose inner lengths are damaged it keeps the
    records before the damage. Afterwards `end_of_complete_records` is the offset where the
    cut-off part begins and `records_skipped` counts what was skipped.
    """

    def __init__(self, storage_file: Path) -> None:
        """Prepare to scan ``storage_file``."""
        self.storage_file = storage_file
        self.end_of_complete_records = 0
        self.records_skipped = 0
        self.schemas: dict[int, tuple[str, str, str]] = {}  # id -> (type, encoding, text)
        self.channels: dict[int, tuple[str, int, str, list[Qos]]] = {}  # id -> topic, ...

    def messages(self) -> Iterator[tuple[int, int, bytes]]:
        """Yield (channel id, log time ns, data) of every complete message record.

        Raises:
            BagError: The file is not an MCAP file, or cannot be read.
        """
        try:
            size = self.storage_file.stat().st_size
            with self.storage_file.open('rb') as stream:
                self._read_summary(stream, size)
                stream.seek(0)
                yield from self._records(stream, size)
        except OSError as error:
            raise BagError(f'cannot read {self.storage_file}: {error_text(error)}') from None

    def _read_summary(self, stream: Any, size: int) -> None:
        """Collect the schemas and channels of the summary section, if the footer is intact."""
        footer_start = size - len(MCAP_MAGIC) - 9 - 20
        if footer_start < len(MCAP_MAGIC):
            return
        stream.seek(footer_start)
        footer = stream.read(9 + 20)
        if (footer[0] != MCAP_OP_FOOTER or int.from_bytes(footer[1:9], 'little') != 20
                or stream.read() != MCAP_MAGIC):
            return
        summary_start = int.from_bytes(footer[9:17], 'little')
        if not len(MCAP_MAGIC) <= summary_start < footer_start:
            return
        stream.seek(summary_start)
        summary = memoryview(stream.read(footer_start - summary_start))
        for _ in self._parse(summary, messages=False):
            pass

    def _records(self, stream: Any, size: int) -> Iterator[tuple[int, int, bytes]]:
        magic = stream.read(8)
        if magic != MCAP_MAGIC[:len(magic)]:
            raise BagError(f'{self.storage_file} is not an MCAP file')
        if len(magic) < 8:  # killed before the first bytes reached the file
            return
        self.end_of_complete_records = 8
        while True:
            header = stream.read(9)
            if len(header) < 9:
                return
            opcode = header[0]
            length = int.from_bytes(header[1:9], 'little')
            if length > size - stream.tell():  # cut off, or a damaged length
                return
            record = stream.read(length)
            if opcode in (MCAP_OP_DATA_END, MCAP_OP_FOOTER):
                return
            self.end_of_complete_records = stream.tell()
            if opcode == _MCAP_CHUNK:
                try:
                    body = _decompress_mcap_chunk(memoryview(record))
                except Exception:  # damaged bytes: keep what comes after the chunk
                    self.records_skipped += 1
                    continue
                yield from list(self._parse(body))
            elif opcode in (_MCAP_SCHEMA, _MCAP_CHANNEL, _MCAP_MESSAGE):
                yield from list(self._parse(memoryview(header + record)))

    def _parse(self, body: memoryview,
               messages: bool = True) -> Iterator[tuple[int, int, bytes]]:
        """Collect schemas and channels and yield the messages of a sequence of records.

        A record that cannot be read is skipped (counted); a length that runs past the end
        ends the sequence, as nothing after it can be found again.
        """
        offset = 0
        while offset + 9 <= len(body):
            opcode = body[offset]
            length = int.from_bytes(body[offset + 1:offset + 9], 'little')
            if offset + 9 + length > len(body):
                self.records_skipped += 1
                return
            record = body[offset + 9:offset + 9 + length]
            offset += 9 + length
            try:
                found = self._record(opcode, record)
            except Exception:  # damaged bytes inside the record
                self.records_skipped += 1
                continue
            if found is not None and messages:
                yield found

    def _record(self, opcode: int, record: memoryview) -> tuple[int, int, bytes] | None:
        """Collect a schema or channel record; return a message record's message."""
        if opcode == _MCAP_SCHEMA:
            schema_id = int.from_bytes(record[0:2], 'little')
            name, position = _read_mcap_string(record, 2)
            encoding, position = _read_mcap_string(record, position)
            definition, _ = _read_mcap_string(record, position)
            # The summary's copy (read first) wins: it is what rosbags reads too.
            self.schemas.setdefault(schema_id, (name, encoding, definition))
        elif opcode == _MCAP_CHANNEL:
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
            self.channels.setdefault(channel_id, (topic, schema_id, encoding, qos))
        elif opcode == _MCAP_MESSAGE:
            if len(record) < 22:
                raise ValueError('a message record is too short')
            channel_id = int.from_bytes(record[0:2], 'little')
            log_time = int.from_bytes(record[6:14], 'little')
            return channel_id, log_time, bytes(record[22:])
        return None


def _read_mcap_string(body: memoryview, offset: int) -> tuple[str, int]:
    """Return the length-prefixed string at ``offset`` and the offset after it."""
    length = int.from_bytes(body[offset:offset + 4], 'little')
    end = offset + 4 + length
    if end > len(body):
        raise ValueError('a string runs past the end of its record')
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
