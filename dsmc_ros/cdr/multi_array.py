"""std_msgs/Float64MultiArray as CDR bytes: the controller's `effort_controller/commands`.

The controller publishes one per answered state, beside the stamped `joint_commands`. Made
by rclpy, each cost a conversion of the message (its layout's dimensions, its list of
doubles) on publish: some 6 us of the 9 us the message took here, signed. `MultiArrayWriter`
writes the same CDR with one `struct` call, and the controller publishes the bytes.

The layout is XCDR1 little-endian as in dsmc_ros.cdr.joint_state (which says why): the
encapsulation header; `layout.dim`, a sequence of MultiArrayDimension (a label string, then
the uint32 size and stride); the uint32 `layout.data_offset`; `data`, a sequence of doubles,
aligned to 8 when not empty. Padding is written as zeros.
"""
from __future__ import annotations

from collections.abc import Sequence
import struct
from typing import Final

from .joint_state import ENCAPSULATION

MAX_LAYOUTS: Final = 8
"""Label lengths whose struct is kept (a label's length changes with the seconds' digits)."""


def _multi_array_struct(label_length: int | None, count: int) -> struct.Struct:
    """Return the struct of a message with one dimension (label of that length) or none."""
    parts = ['<2s2xI']  # encapsulation, the count of dimensions
    offset = 8
    if label_length is not None:
        parts.append(f'I{label_length + 1}s')  # the label: its length with the null, bytes
        offset += 4 + label_length + 1
        padding = (-(offset - 4)) % 4
        parts.append(f'{padding}xII' if padding else 'II')  # size, stride
        offset += padding + 8
    parts.append('II')  # data_offset, the count of data
    offset += 8
    if count:
        padding = (-(offset - 4)) % 8
        parts.append(f'{padding}x{count}d' if padding else f'{count}d')
    return struct.Struct(''.join(parts))


class MultiArrayWriter:
    """The CDR of Float64MultiArrays of `count` doubles, with one dimension or none.

    Args:
        count: Length of `data`; the dimension's size and stride.
        with_dimension: One dimension (size and stride `count`, the label given to `write`),
            else none.

    """

    def __init__(self, count: int, with_dimension: bool) -> None:
        self.count = count
        self.with_dimension = with_dimension
        self._structs: dict[int | None, struct.Struct] = {}

    def write(self, label: str, data: Sequence[float]) -> bytes:
        """Return the CDR of one message (`label` is ignored without a dimension)."""
        count = self.count
        if len(data) != count:
            raise ValueError(f'{len(data)} doubles for a writer of {count}')
        if not self.with_dimension:
            return self._struct(None).pack(ENCAPSULATION, 0, 0, count, *data)
        text = label.encode('utf-8')
        return self._struct(len(text)).pack(ENCAPSULATION, 1, len(text) + 1, text, count,
                                            count, 0, count, *data)

    def _struct(self, label_length: int | None) -> struct.Struct:
        packer = self._structs.get(label_length)
        if packer is None:
            if len(self._structs) >= MAX_LAYOUTS:
                self._structs.clear()
            packer = self._structs[label_length] = _multi_array_struct(label_length, self.count)
        return packer
