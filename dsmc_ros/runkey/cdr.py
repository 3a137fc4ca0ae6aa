"""The recorder's view of serialized loop messages: the fields a tag covers, read from the CDR.

The recorder receives raw CDR and writes it as it is; to check a tag it needs the stamp, the
names and the arrays, without the cost of a full deserialization (rclpy's takes about 25 us for
a JointState). `JointStateCdrReader` reads them with a few slices once it knows the layout of a
publisher's messages; `effort_command_from_cdr` reads a Float64MultiArray. Their views have the
attributes of the messages, so dsmc_ros.runkey.tags.message_bytes takes them as they are.
"""
from __future__ import annotations

from array import array
import struct
from typing import Any, Final

from .tags import joint_state_layout_bytes
from ..cdr.joint_state import Header, Stamp

_HEADS: Final = {0: (struct.Struct('>iI'), struct.Struct('>I')),
                 1: (struct.Struct('<iI'), struct.Struct('<I'))}
"""The stamp and a count, by the CDR header's endianness bit."""
_LITTLE_STAMP: Final = _HEADS[1][0]


class CdrJointState:
    """The fields of a JointState read from its CDR bytes, as a message has them.

    Arrays are little-endian double bytes, names raw UTF-8 bytes: `message_bytes` takes them
    as they are (no floats are made).
    """

    __slots__ = ('header', 'name', 'position', 'velocity', 'effort')

    def __init__(self, header: Header, name: tuple[bytes, ...], position: bytes,
                 velocity: bytes, effort: bytes) -> None:
        self.header, self.name = header, name
        self.position, self.velocity, self.effort = position, velocity, effort


def _align(offset: int, size: int) -> int:
    """Return `offset` moved to the next multiple of `size` after the 4-byte CDR header."""
    return offset + (-(offset - 4)) % size


def _parse_joint_state(data: bytes) -> tuple[CdrJointState, tuple[Any, ...] | None] | None:
    """Return the fields of a serialized JointState and its layout, or None."""
    try:
        big_endian = not data[1] & 1
        stamp_struct, count_struct = _HEADS[data[1] & 1]
        sec, nanosec = stamp_struct.unpack_from(data, 4)
        frame_length, = count_struct.unpack_from(data, 12)
        if frame_length < 1:
            return None
        frame_id = data[16:15 + frame_length].decode('utf-8')
        names_start = offset = _align(16 + frame_length, 4)
        count, = count_struct.unpack_from(data, offset)
        offset += 4
        names = []
        for _ in range(count):
            offset = _align(offset, 4)
            length, = count_struct.unpack_from(data, offset)
            if length < 1 or offset + 4 + length > len(data):
                return None
            names.append(bytes(data[offset + 4:offset + 3 + length]))
            offset += 4 + length
        arrays = []
        spans = []
        for _ in range(3):
            offset = _align(offset, 4)
            count, = count_struct.unpack_from(data, offset)
            count_at = offset
            offset += 4
            if count:
                offset = _align(offset, 8)
            end = offset + 8 * count
            if end > len(data):
                return None
            chunk = bytes(data[offset:end])
            if big_endian and count:  # the canonical bytes are little-endian
                doubles = array('d', chunk)
                doubles.byteswap()
                chunk = doubles.tobytes()
            arrays.append(chunk)
            spans.append((count_at, bytes(data[count_at:count_at + 4]), offset, end))
            offset = end
    except (IndexError, struct.error, UnicodeDecodeError):
        return None
    view = CdrJointState(Header(Stamp(sec, nanosec), frame_id), tuple(names), *arrays)
    if big_endian:
        return view, None  # (the fast path reads little-endian CDR only)
    (position_at, _, position_start, position_end), velocity_span, effort_span = spans
    counts = (len(arrays[0]) // 8, len(arrays[1]) // 8, len(arrays[2]) // 8)
    layout = (len(data), bytes(data[12:16]), 15 + frame_length, names_start,
              bytes(data[names_start:position_at + 4]), velocity_span[0], velocity_span[1],
              effort_span[0], effort_span[1], (position_start, position_end),
              velocity_span[2:], effort_span[2:], view.name,
              joint_state_layout_bytes(view.name, counts))
    return view, layout


class JointStateCdrReader:
    """Read the fields of serialized sensor_msgs/JointState messages (the recorder's view).

    The recorder receives raw CDR and needs the fields the tag covers without a full
    deserialization (rclpy's: about 25 us). Messages of one publisher have one layout (the
    same names and lengths), so the last layout is kept: a message of that layout is read with
    a few slices, any other is parsed (and its layout kept).
    """

    def __init__(self) -> None:
        self._layout: tuple[Any, ...] | None = None

    def _of_layout(self, data: bytes) -> tuple[Any, ...] | None:
        """Return the layout kept if `data` is a message of it, else None."""
        layout = self._layout
        if layout is not None and len(data) == layout[0]:
            (_, frame_bytes, _, fixed_start, fixed, velocity_count_at, velocity_count,
             effort_count_at, effort_count) = layout[:9]
            if (data[12:16] == frame_bytes and data[fixed_start:fixed_start + len(fixed)] == fixed
                    and data[velocity_count_at:velocity_count_at + 4] == velocity_count
                    and data[effort_count_at:effort_count_at + 4] == effort_count):
                return layout
        return None

    def signed_parts(self, data: bytes) -> tuple[bytes, bytes] | None:
        """Return (frame_id bytes, canonical bytes after the purpose) of a message, or None.

        For a message of the layout kept (the recorder's tag check: no view is made); None
        for any other, which `read` then parses (and keeps its layout). The canonical bytes
        are those of dsmc_ros.runkey.tags.joint_state_bytes: the stamp as little-endian CDR
        has it, the layout's counts and names, the three arrays' doubles.
        """
        layout = self._of_layout(data)
        if layout is None:
            return None
        position, velocity, effort = layout[9:12]
        return data[16:layout[2]], b''.join((
            data[4:12], layout[13], data[position[0]:position[1]],
            data[velocity[0]:velocity[1]], data[effort[0]:effort[1]]))

    def read(self, data: bytes) -> CdrJointState | None:
        """Return the fields of a serialized JointState, or None if it is not one."""
        layout = self._of_layout(data)
        if layout is not None:
            frame_end = layout[2]
            position, velocity, effort, name = layout[9:13]
            try:
                frame_id = data[16:frame_end].decode('utf-8')
            except UnicodeDecodeError:
                return None
            sec, nanosec = _LITTLE_STAMP.unpack_from(data, 4)
            return CdrJointState(Header(Stamp(sec, nanosec), frame_id), name,
                                 data[position[0]:position[1]],
                                 data[velocity[0]:velocity[1]], data[effort[0]:effort[1]])
        parsed = _parse_joint_state(data)
        if parsed is None:
            return None
        view, layout = parsed
        self._layout = layout
        return view


class _Dimension:
    __slots__ = ('label',)

    def __init__(self, label: str) -> None:
        self.label = label


class _Layout:
    __slots__ = ('dim',)

    def __init__(self, dim: list[_Dimension]) -> None:
        self.dim = dim


class CdrEffortCommand:
    """The fields of a Float64MultiArray read from its CDR bytes.

    The dimensions' labels, and the data as little-endian double bytes (`read_bag(views=True)`
    of dsmc_ros.bag replaces them by the floats; `message_bytes` takes either).
    """

    __slots__ = ('layout', 'data')

    def __init__(self, labels: list[str], data: bytes) -> None:
        self.layout = _Layout([_Dimension(label) for label in labels])
        self.data = data


def effort_command_from_cdr(data: bytes) -> CdrEffortCommand | None:
    """Return the fields of a serialized std_msgs/Float64MultiArray, or None."""
    try:
        big_endian = not data[1] & 1
        count_struct = _HEADS[data[1] & 1][1]
        count, = count_struct.unpack_from(data, 4)
        offset = 8
        labels = []
        for _ in range(count):
            length, = count_struct.unpack_from(data, offset)
            if length < 1 or offset + 4 + length > len(data):
                return None
            labels.append(data[offset + 4:offset + 3 + length].decode('utf-8'))
            offset = _align(offset + 4 + length, 4) + 8  # size, stride
        offset += 4  # data_offset
        count, = count_struct.unpack_from(data, offset)
        offset += 4
        if count:
            offset = _align(offset, 8)
        chunk = bytes(data[offset:offset + 8 * count])
        if len(chunk) != 8 * count:
            return None
    except (IndexError, struct.error, UnicodeDecodeError):
        return None
    if big_endian and count:
        doubles = array('d', chunk)
        doubles.byteswap()
        chunk = doubles.tobytes()
    return CdrEffortCommand(labels, chunk)


def joint_state_from_cdr(data: bytes) -> CdrJointState | None:
    """Return the fields of a serialized sensor_msgs/JointState, or None if it is not one."""
    parsed = _parse_joint_state(data)
    return None if parsed is None else parsed[0]
