"""Take a message together with the GID of the publisher that sent it.

rclpy 7.1.6's ``take_message`` returns the message info without the publisher's GID, although
rcl and rmw_fastrtps fill it in (``rmw_message_info_t.publisher_gid``). The plant and the
controller need it to accept commands and states from the one peer they are bound to, and to
reject everything else before paying for its deserialization. So `PublisherTake` calls
``rcl_take_serialized_message`` of the librcl that rclpy itself loaded, through ctypes, with
the subscription's own rcl handle, and returns the CDR bytes and the 16-byte GID; the caller
deserializes with ``rclpy.serialization.deserialize_message``. The GID is the same 16 bytes as
``TopicEndpointInfo.endpoint_gid`` of ``Node.get_publishers_info_by_topic``, which maps it to
the publishing node's name.

Where this cannot work (librcl not found, another ABI), `PublisherTake.create` returns None
and the caller falls back to ``take_message`` without publisher identities (and says so).
"""
from __future__ import annotations

import ctypes
import os
from pathlib import Path
import sys
from typing import Any, Final

GID_SIZE: Final = 16
"""RMW_GID_STORAGE_SIZE of Jazzy."""
RCL_RET_OK: Final = 0
RCL_RET_SUBSCRIPTION_TAKE_FAILED: Final = 401
INITIAL_CAPACITY: Final = 1024
MAX_KEPT_CAPACITY: Final = 1024 * 1024
"""A take buffer grown beyond this [bytes] is freed after the take (a stranger's huge
message)."""


class _Allocator(ctypes.Structure):
    _fields_ = [('allocate', ctypes.c_void_p), ('deallocate', ctypes.c_void_p),
                ('reallocate', ctypes.c_void_p), ('zero_allocate', ctypes.c_void_p),
                ('state', ctypes.c_void_p)]


class _SerializedMessage(ctypes.Structure):
    """rcutils_uint8_array_t (rmw_serialized_message_t)."""

    _fields_ = [('buffer', ctypes.POINTER(ctypes.c_uint8)), ('buffer_length', ctypes.c_size_t),
                ('buffer_capacity', ctypes.c_size_t), ('allocator', _Allocator)]


class _Gid(ctypes.Structure):
    _fields_ = [('implementation_identifier', ctypes.c_char_p),
                ('data', ctypes.c_uint8 * GID_SIZE)]


class _MessageInfo(ctypes.Structure):
    """rmw_message_info_t of Jazzy."""

    _fields_ = [('source_timestamp', ctypes.c_int64), ('received_timestamp', ctypes.c_int64),
                ('publication_sequence_number', ctypes.c_uint64),
                ('reception_sequence_number', ctypes.c_uint64), ('publisher_gid', _Gid),
                ('from_intra_process', ctypes.c_bool)]


def _load_libraries() -> tuple[Any, Any] | None:
    """Return (librcl, librcutils) as loaded by rclpy, or None."""
    candidates = [Path(sys.prefix) / 'lib']
    candidates += [Path(prefix) / 'lib'
                   for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
                   if prefix]
    for directory in candidates:
        rcl_path, rcutils_path = directory / 'librcl.so', directory / 'librcutils.so'
        if rcl_path.is_file() and rcutils_path.is_file():
            try:
                rcl = ctypes.CDLL(str(rcl_path))
                rcutils = ctypes.CDLL(str(rcutils_path))
            except OSError:
                continue
            rcutils.rcutils_get_default_allocator.restype = _Allocator
            rcutils.rcutils_uint8_array_init.argtypes = [
                ctypes.POINTER(_SerializedMessage), ctypes.c_size_t,
                ctypes.POINTER(_Allocator)]
            rcutils.rcutils_uint8_array_init.restype = ctypes.c_int
            rcutils.rcutils_uint8_array_fini.argtypes = [ctypes.POINTER(_SerializedMessage)]
            rcutils.rcutils_uint8_array_fini.restype = ctypes.c_int
            rcl.rcl_take_serialized_message.argtypes = [
                ctypes.c_void_p, ctypes.POINTER(_SerializedMessage),
                ctypes.POINTER(_MessageInfo), ctypes.c_void_p]
            rcl.rcl_take_serialized_message.restype = ctypes.c_int
            return rcl, rcutils
    return None


_LIBRARIES: tuple[Any, Any] | None | bool = False  # False: not tried yet


class PublisherTake:
    """Serialized takes with the publisher's GID from one rclpy subscription.

    Use `create`; call `close` before the subscription is destroyed.
    """

    def __init__(self, subscription: Any, libraries: tuple[Any, Any]) -> None:
        self._subscription = subscription
        self._rcl, self._rcutils = libraries
        self._message = _SerializedMessage()
        self._info = _MessageInfo()
        allocator = self._rcutils.rcutils_get_default_allocator()
        if self._rcutils.rcutils_uint8_array_init(
                ctypes.byref(self._message), INITIAL_CAPACITY, ctypes.byref(allocator)) != 0:
            raise OSError('rcutils_uint8_array_init failed')
        self._open = True
        # made once: a take is on the loop's hot path (the structures stay where they are)
        self._handle = subscription.handle
        self._pointer = self._handle.pointer
        self._message_ref = ctypes.byref(self._message)
        self._info_ref = ctypes.byref(self._info)
        self._take = self._rcl.rcl_take_serialized_message

    @classmethod
    def create(cls, subscription: Any) -> PublisherTake | None:
        """Return a taker for `subscription` (an rclpy Subscription), or None if unsupported."""
        global _LIBRARIES
        if _LIBRARIES is False:
            _LIBRARIES = _load_libraries()
        if _LIBRARIES is None or not hasattr(subscription.handle, 'pointer'):
            return None
        try:
            return cls(subscription, _LIBRARIES)  # type: ignore[arg-type]
        except OSError:
            return None

    def take(self, max_size: int | None = None) -> tuple[bytes | None, bytes] | None:
        """Return (CDR bytes, publisher GID) of the next queued message, or None.

        Args:
            max_size: A message larger than this many bytes is returned as (None, GID):
                not copied into Python, and the buffer it grew is given back.

        Raises:
            RuntimeError: rcl reported an error other than 'nothing to take'.

        """
        if not self._open:
            return None
        with self._handle:  # keeps rclpy from destroying it meanwhile
            result = self._take(self._pointer, self._message_ref, self._info_ref, None)
        if result == RCL_RET_SUBSCRIPTION_TAKE_FAILED:
            return None
        if result != RCL_RET_OK:
            raise RuntimeError(f'rcl_take_serialized_message failed with code {result}')
        gid = bytes(self._info.publisher_gid.data)
        length = self._message.buffer_length
        if max_size is not None and length > max_size:
            data = None
        else:
            data = ctypes.string_at(self._message.buffer, length)
        if self._message.buffer_capacity > MAX_KEPT_CAPACITY:
            self._shrink()
        return data, gid

    def _shrink(self) -> None:
        """Give back a buffer a huge message grew (a stranger's must not keep the memory)."""
        self._rcutils.rcutils_uint8_array_fini(ctypes.byref(self._message))
        allocator = self._rcutils.rcutils_get_default_allocator()
        if self._rcutils.rcutils_uint8_array_init(
                ctypes.byref(self._message), INITIAL_CAPACITY, ctypes.byref(allocator)) != 0:
            self._open = False  # out of memory: later takes return None

    def close(self) -> None:
        """Free the buffer; later takes return None."""
        if self._open:
            self._open = False
            self._rcutils.rcutils_uint8_array_fini(ctypes.byref(self._message))


def gid_text(gid: bytes | None) -> str:
    """Return a GID as hex for logs and /diagnostics ('none' for None)."""
    return 'none' if gid is None else gid.hex('.', 4)
