"""A user's input file (a params file, a study file) read safely, and YAML kept within bounds.

Every entry point reads a params file: dsmc_sim, dsmc_bringup (and each node it starts), the
nodes started by hand, dsmc_analyze --params, the sweep, dsmc_study (its study file and its
base params file). What they read must not hang them, exhaust their memory or end in a
traceback, so `read_input_file`:

- opens the file without blocking (O_NONBLOCK: a FIFO with no writer does not wait) and refuses
  anything but a regular file, naming what it is (a FIFO, a character device such as
  /dev/zero, a directory);
- refuses a file larger than `MAX_INPUT_FILE_BYTES`, 256 KiB (the packaged ones are 2 to
  3 KiB; PyYAML's pure-Python reader, which the messages' wording depends on, takes about 1 s
  for a file at the cap and the node limit below, measured on a shared core);
- decodes it as UTF-8.

`LimitedComposer`, mixed into a PyYAML loader, refuses a document nested deeper than
`MAX_YAML_DEPTH` (PyYAML's composer recurses: 3,000 levels were a RecursionError) and one with
more than `MAX_YAML_NODES` values. Numbers too long for any type are handled where scalars are
typed (`rcl_params.rcl_scalar`). Every refusal is a one-line `InputFileError`.

No rclpy here.
"""
from __future__ import annotations

import os
import stat
from typing import Any, Final

import yaml

from ..interface import escape_text, file_type_name

MAX_INPUT_FILE_BYTES: Final = 256 * 1024
"""The largest params or study file read [bytes] (256 KiB; the packaged ones are < 3 KiB)."""
MAX_YAML_DEPTH: Final = 32
"""The deepest nesting of mappings and lists a YAML document may have.

A params file needs node namespaces, ``ros__parameters``, parameter namespaces (e.g.
``qos_overrides./topic.publisher.depth``): well under ten levels."""
MAX_YAML_NODES: Final = 20_000
"""The most values (scalars, lists, mappings) one file or override may hold."""


class InputFileError(ValueError):
    """An input file that cannot be used; the message is one line naming the file."""


def shown_path(path: str | os.PathLike[str]) -> str:
    """Return `path` as messages show it: control characters escaped."""
    return escape_text(os.fspath(path))


def read_input_file(path: str | os.PathLike[str], what: str = 'params file',
                    limit: int = MAX_INPUT_FILE_BYTES) -> str:
    """Return the text of a regular file of at most `limit` bytes.

    Args:
        path: The file.
        what: What the file is, for messages ('params file', 'study file').
        limit: The largest size accepted [bytes].

    Raises:
        InputFileError: ``cannot read <what> <path>: <why>`` (it does not exist, it is a FIFO,
            a device or a directory, it is larger than `limit`), or it is not UTF-8 text.
    """
    shown = shown_path(path)
    flags = os.O_RDONLY | getattr(os, 'O_NONBLOCK', 0) | getattr(os, 'O_NOCTTY', 0)
    try:
        descriptor = os.open(path, flags | getattr(os, 'O_CLOEXEC', 0))
    except OSError as error:
        raise InputFileError(
            f'cannot read {what} {shown}: {error.strerror or error}') from None
    try:
        # The type of what was opened (not of what the path named a moment before).
        mode = os.fstat(descriptor).st_mode
        if not stat.S_ISREG(mode):
            raise InputFileError(f'cannot read {what} {shown}: it is {file_type_name(mode)}, '
                                 'not a regular file')
        data = _read_at_most(descriptor, limit + 1)
    except OSError as error:
        raise InputFileError(
            f'cannot read {what} {shown}: {error.strerror or error}') from None
    finally:
        os.close(descriptor)
    if len(data) > limit:
        raise InputFileError(
            f'cannot read {what} {shown}: it is larger than {limit // 1024} KiB (a {what} is '
            'a few KiB)')
    try:
        return data.decode('utf-8')
    except UnicodeDecodeError as error:
        raise InputFileError(f'{shown}: not UTF-8 text (byte {error.start})') from None


def _read_at_most(descriptor: int, count: int) -> bytes:
    chunks = []
    remaining = count
    while remaining > 0:
        chunk = os.read(descriptor, min(remaining, 1 << 16))
        if not chunk:
            break
        chunks.append(chunk)
        remaining -= len(chunk)
    return b''.join(chunks)


class YamlLimitError(InputFileError):
    """A YAML document beyond `MAX_YAML_DEPTH` or `MAX_YAML_NODES`.

    Attributes:
        line: The 1-based line where the limit was passed.
    """

    def __init__(self, message: str, line: int) -> None:
        """Keep the message and the line."""
        super().__init__(message)
        self.line = line


class LimitedComposer:
    """A mixin for a PyYAML loader: documents deeper or larger than the limits are refused.

    Put it before the loader class (``class Loader(LimitedComposer, yaml.SafeLoader)``). It
    counts as it composes, so a refused document costs no more than its first
    `MAX_YAML_NODES` values.
    """

    max_depth: int = MAX_YAML_DEPTH
    max_nodes: int = MAX_YAML_NODES

    def compose_node(self, parent: Any, index: Any) -> Any:
        """Compose one node as PyYAML does, within the depth and size limits."""
        depth = getattr(self, '_limited_depth', 0) + 1
        nodes = getattr(self, '_limited_nodes', 0) + 1
        self._limited_nodes = nodes
        if depth > self.max_depth or nodes > self.max_nodes:
            mark = self.peek_event().start_mark  # type: ignore[attr-defined]
            limit = (f'nested deeper than {self.max_depth} levels' if depth > self.max_depth
                     else f'more than {self.max_nodes} values')
            raise YamlLimitError(limit, mark.line + 1)
        self._limited_depth = depth
        try:
            return super().compose_node(parent, index)  # type: ignore[misc]
        finally:
            self._limited_depth = depth - 1


class LimitedSafeLoader(LimitedComposer, yaml.SafeLoader):
    """PyYAML's safe loader within the limits (for study files)."""


def load_limited_yaml(text: str, shown: str) -> Any:
    """Return the one YAML document of `text`, composed within the limits, as safe_load does.

    Raises:
        InputFileError: ``<shown>:<line>: nested deeper than 32 levels`` (or too many values).
        yaml.YAMLError: Not YAML.
        ValueError: A value PyYAML cannot construct (an integer of thousands of digits).
    """
    try:
        return yaml.load(text, Loader=LimitedSafeLoader)  # noqa: S506 (a safe loader)
    except YamlLimitError as error:
        raise InputFileError(f'{shown}:{error.line}: {error}') from None
