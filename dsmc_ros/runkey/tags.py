"""Tags: HMAC-SHA256 of a loop message's canonical bytes (the format is in dsmc_ros.runkey).

`message_bytes` makes the canonical bytes of a JointState, a DiagnosticArray or a
Float64MultiArray, from an rclpy message, a rosbags message or a CDR view of
dsmc_ros.runkey.cdr alike: one function for the nodes, the recorder and the analysis.
`Tagger` signs and checks them.
"""
from __future__ import annotations

from array import array
from collections.abc import Sequence
import hashlib
import hmac
import struct
import sys
from typing import Any, Final

TAG_BYTES: Final = 16
"""Length of a tag [bytes]: the first half of the HMAC-SHA256."""
TAG_PREFIX: Final = 'dsmc1:'
"""What every tag text starts with (the format's version)."""

STAMP: Final = struct.Struct('<iI')
"""A stamp's sec and nanosec in the canonical bytes (little-endian CDR has them so too)."""
_COUNTS: Final = struct.Struct('<IIII')
_BLOCK: Final = 64  # SHA-256's block size
_LITTLE_ENDIAN: Final = sys.byteorder == 'little'
_NAME_CACHE_SIZE: Final = 64


def purpose(topic: str, role: str) -> bytes:
    """Return the first bytes of every message of `topic` published by a node of `role`."""
    return b'dsmc1\x00' + topic.encode() + b'\x00' + role.encode() + b'\x00'


_names_cache: dict[Any, bytes] = {}


def _text(value: Any) -> bytes:
    data = value if isinstance(value, bytes) else str(value).encode('utf-8', 'surrogatepass')
    return struct.pack('<I', len(data)) + data


def _names(names: Sequence[Any]) -> bytes:
    """Return the packed names (cached: a peer sends the same names every time)."""
    key = tuple(names)
    packed = _names_cache.get(key)
    if packed is None:
        packed = b''.join(_text(name) for name in key)
        if len(_names_cache) >= _NAME_CACHE_SIZE:  # strangers' names must not grow it
            _names_cache.clear()
        _names_cache[key] = packed
    return packed


def _doubles(values: Any) -> bytes:
    """Return `values` as little-endian doubles (array('d'), a NumPy array, a list, bytes)."""
    kind = type(values)
    if kind is array and values.typecode == 'd' and _LITTLE_ENDIAN:
        return values.tobytes()  # rclpy's float64[] (the nodes' hot path)
    if kind is bytes:
        return values  # already little-endian doubles (a CDR view)
    dtype = getattr(values, 'dtype', None)
    if dtype is not None and dtype.str == '<f8' and getattr(values, 'ndim', 1) == 1:
        return values.tobytes()  # rosbags' float64[]
    doubles = array('d', values)
    if not _LITTLE_ENDIAN:
        doubles.byteswap()
    return doubles.tobytes()


def _count(values: Any) -> int:
    return len(values) // 8 if type(values) is bytes else len(values)


def joint_state_layout_bytes(names: Sequence[Any], counts: tuple[int, int, int]) -> bytes:
    """Return what follows the stamp in a JointState's canonical bytes, up to its doubles.

    The counts of names, position, velocity and effort, then the names: the same for every
    message of one layout (dsmc_ros.runkey.cdr's reader keeps it per layout).
    """
    return _COUNTS.pack(len(names), *counts) + _names(names)


def joint_state_bytes(prefix: bytes, sec: int, nanosec: int, names: Sequence[Any],
                      position: Any, velocity: Any, effort: Any) -> bytes:
    """Return the canonical bytes of a JointState (see the module's docstring)."""
    return b''.join((
        prefix, STAMP.pack(sec, nanosec),
        joint_state_layout_bytes(names, (_count(position), _count(velocity), _count(effort))),
        _doubles(position), _doubles(velocity), _doubles(effort)))


def effort_command_bytes(prefix: bytes, sec: int, nanosec: int, data: Any) -> bytes:
    """Return the canonical bytes of a Float64MultiArray answering the state of that stamp."""
    return b''.join((prefix, struct.pack('<iII', sec, nanosec, _count(data)), _doubles(data)))


def _level(level: Any) -> int:
    """Return a DiagnosticStatus level as an int (rclpy gives bytes, rosbags an int)."""
    return level[0] if isinstance(level, (bytes, bytearray)) else int(level)


def diagnostic_bytes(prefix: bytes, sec: int, nanosec: int, statuses: Sequence[Any]) -> bytes:
    """Return the canonical bytes of a DiagnosticArray (its statuses as messages)."""
    parts = [prefix, struct.pack('<iII', sec, nanosec, len(statuses))]
    for status in statuses:
        parts.append(struct.pack('<BI', _level(status.level), len(status.values)))
        parts += [_text(status.name), _text(status.message), _text(status.hardware_id)]
        for pair in status.values:
            parts += [_text(pair.key), _text(pair.value)]
    return b''.join(parts)


_KINDS: dict[type, str] = {}


def _kind(message: Any) -> str:
    """Return 'diagnostics', 'joint_state' or 'effort' for a message's class (cached)."""
    kind = _KINDS.get(type(message))
    if kind is None:
        kind = ('diagnostics' if hasattr(message, 'status') else
                'joint_state' if hasattr(message, 'position') else 'effort')
        _KINDS[type(message)] = kind
    return kind


def message_bytes(prefix: bytes, message: Any, stamp: tuple[int, int] | None = None) -> bytes:
    """Return the canonical bytes of a JointState, DiagnosticArray or Float64MultiArray.

    Args:
        prefix: `purpose` of the topic and the publisher's role.
        message: An rclpy or rosbags message (or a `CdrJointState`).
        stamp: For a Float64MultiArray: the stamp of the state it answers.

    """
    kind = _kind(message)
    if kind == 'joint_state':
        header = message.header.stamp
        return joint_state_bytes(prefix, header.sec, header.nanosec, message.name,
                                 message.position, message.velocity, message.effort)
    if kind == 'diagnostics':
        header = message.header.stamp
        return diagnostic_bytes(prefix, header.sec, header.nanosec, message.status)
    sec, nanosec = stamp if stamp is not None else (0, 0)
    return effort_command_bytes(prefix, sec, nanosec, message.data)


# --- tags ---------------------------------------------------------------------------------

class Tagger:
    """HMAC-SHA256 tags of one key, truncated to `TAG_BYTES`, as text.

    Equal to ``hmac.digest(key, data, 'sha256')[:TAG_BYTES]``; the inner and outer SHA-256
    states of the key are computed once. Compared with `hmac.compare_digest`.

    Args:
        key: The run key.

    """

    def __init__(self, key: bytes) -> None:
        if len(key) > _BLOCK:
            key = hashlib.sha256(key).digest()
        padded = key.ljust(_BLOCK, b'\x00')
        self._inner = hashlib.sha256(bytes(byte ^ 0x36 for byte in padded))
        self._outer = hashlib.sha256(bytes(byte ^ 0x5C for byte in padded))

    def digest(self, data: bytes) -> bytes:
        """Return the truncated HMAC-SHA256 of `data`."""
        inner = self._inner.copy()
        inner.update(data)
        outer = self._outer.copy()
        outer.update(inner.digest())
        return outer.digest()[:TAG_BYTES]

    def tag(self, data: bytes) -> str:
        """Return the tag text of `data`: 'dsmc1:' + 32 hex digits."""
        return TAG_PREFIX + self.digest(data).hex()

    def check(self, data: bytes, text: str) -> bool:
        """Return True if `text` is the tag of `data` (any text: a stranger's is not ASCII)."""
        return text.isascii() and hmac.compare_digest(self.tag(data), text)

    def check_text_bytes(self, data: bytes, text: bytes) -> bool:
        """Return True if `text`, a tag text's UTF-8 as received, is the tag of `data`.

        The same answer as `check` of its text (a tag is ASCII: other bytes never match).
        """
        return hmac.compare_digest(self.tag(data).encode(), text)

    # -- messages ---------------------------------------------------------------------------

    def sign(self, prefix: bytes, message: Any, stamp: tuple[int, int] | None = None) -> None:
        """Put the tag into `message` (its frame_id; a Float64MultiArray's first dim label).

        A Float64MultiArray needs `stamp` (the state it answers) and a first layout dimension
        to hold the label (the caller makes it once).
        """
        if _kind(message) != 'effort':
            message.header.frame_id = self.tag(message_bytes(prefix, message, stamp))
        else:
            sec, nanosec = stamp if stamp is not None else (0, 0)
            message.layout.dim[0].label = self.effort_label(prefix, sec, nanosec, message.data)

    def effort_label(self, prefix: bytes, sec: int, nanosec: int, data: Any) -> str:
        """Return the label that signs a Float64MultiArray answering the state of that stamp.

        What `sign` puts into its first dimension, for one written as CDR bytes.
        """
        tag = self.tag(effort_command_bytes(prefix, sec, nanosec, data))
        return f'{TAG_PREFIX}{sec}.{nanosec:09d}:{tag[len(TAG_PREFIX):]}'

    def verify(self, prefix: bytes, message: Any) -> bool:
        """Return True if `message` carries the right tag for `prefix` (topic and role)."""
        if _kind(message) != 'effort':
            text = message.header.frame_id
            if not isinstance(text, str) or not text.startswith(TAG_PREFIX):
                return False
            return self.check(message_bytes(prefix, message), text)
        stamp = effort_command_stamp(message)
        if stamp is None:
            return False
        label = message.layout.dim[0].label
        return self.check(message_bytes(prefix, message, stamp),
                          TAG_PREFIX + label.rsplit(':', 1)[1])


def effort_command_stamp(message: Any) -> tuple[int, int] | None:
    """Return the (sec, nanosec) a tagged Float64MultiArray's label names, or None."""
    try:
        label = message.layout.dim[0].label
    except (AttributeError, IndexError):
        return None
    parts = label.split(':') if isinstance(label, str) else ()
    if len(parts) != 3 or parts[0] + ':' != TAG_PREFIX:
        return None
    sec, _, nanosec = parts[1].partition('.')
    if not (sec.isdigit() and nanosec.isdigit() and len(nanosec) == 9 and len(sec) <= 10
            and int(sec) < 2**31):
        return None
    return int(sec), int(nanosec)
