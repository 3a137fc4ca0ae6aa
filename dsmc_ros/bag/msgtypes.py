"""Message type definitions for bags: rosbags' Jazzy type store plus .msg files found on disk.

A bag stores each topic's full message definition, so types that rosbags does not know are read
from ``<share>/<pkg>/msg/<Type>.msg`` of the ROS packages installed here (the Jazzy wheels in
this environment, or a sourced ROS install).
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence
import os
from pathlib import Path
import sys

from rosbags.interfaces import Nodetype
from rosbags.typesys import get_types_from_msg, get_typestore, Stores
from rosbags.typesys.store import Typestore

from .layout import BagError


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
