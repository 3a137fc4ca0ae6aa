"""Run key files: a new key, written mode 0600 and never over a file, and read back with checks.

A run key is `KEY_BYTES` random bytes (`secrets`), stored as hexadecimal text. See the package
docstring (dsmc_ros.runkey) for what the key is for.
"""
from __future__ import annotations

import os
import secrets
import stat
from typing import Final

KEY_BYTES: Final = 32
"""Length of a run key [bytes]."""
MAX_KEY_FILE_BYTES: Final = 4096
"""A key file longer than this is not a key file."""
KEY_FILE_NAME: Final = 'run.key'
"""The key file dsmc_bringup writes into the run folder."""


class KeyFileError(ValueError):
    """A key file that cannot be used; the message is one line naming the file."""


def generate_key() -> bytes:
    """Return a new run key: `KEY_BYTES` bytes from the OS's cryptographic source."""
    return secrets.token_bytes(KEY_BYTES)


def write_key_file(path: str | os.PathLike[str], key: bytes | None = None) -> bytes:
    """Write `key` (default: a new one) as hex text, mode 0600; refuse to overwrite.

    Returns:
        The key written.

    Raises:
        KeyFileError: The file exists, or cannot be created.

    """
    key = generate_key() if key is None else key
    if len(key) != KEY_BYTES:
        raise KeyFileError(f'a run key has {KEY_BYTES} bytes, got {len(key)}')
    try:
        descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise KeyFileError(f'key file {path} exists: refusing to overwrite it') from None
    except OSError as error:
        raise KeyFileError(f'cannot create key file {path}: {error.strerror}') from None
    try:
        os.fchmod(descriptor, 0o600)  # whatever the umask
        os.write(descriptor, (key.hex() + '\n').encode('ascii'))
    finally:
        os.close(descriptor)
    return key


def read_key_file(path: str | os.PathLike[str]) -> bytes:
    """Return the key in a key file (64 hex digits, optional surrounding white space).

    Refused: a file that does not exist or cannot be read, that is not a regular file (a FIFO
    is not waited on), that group or others may read or write (like ssh, a decision:
    ``chmod 600``), or that does not hold a key.

    Raises:
        KeyFileError: One line naming the file and the cause.

    """
    try:
        descriptor = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except FileNotFoundError:
        raise KeyFileError(f'key file {path} does not exist') from None
    except OSError as error:
        raise KeyFileError(f'key file {path} cannot be read: {error.strerror}') from None
    try:
        status = os.fstat(descriptor)
        if not stat.S_ISREG(status.st_mode):
            raise KeyFileError(f'key file {path} is not a regular file')
        mode = stat.S_IMODE(status.st_mode)
        if mode & 0o077:
            raise KeyFileError(f'key file {path} is open to group or others (mode '
                               f'{mode:04o}): chmod 600 {path}')
        data = os.read(descriptor, MAX_KEY_FILE_BYTES + 1)
    except OSError as error:
        raise KeyFileError(f'key file {path} cannot be read: {error.strerror}') from None
    finally:
        os.close(descriptor)
    text = data.decode('ascii', errors='replace').strip()
    if len(data) > MAX_KEY_FILE_BYTES or len(text) != 2 * KEY_BYTES:
        raise KeyFileError(f'key file {path} holds no run key ({2 * KEY_BYTES} hexadecimal '
                           'digits expected)')
    try:
        return bytes.fromhex(text)
    except ValueError:
        raise KeyFileError(f'key file {path} holds no run key ({2 * KEY_BYTES} hexadecimal '
                           'digits expected)') from None
