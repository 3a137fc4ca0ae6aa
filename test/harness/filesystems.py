"""Small file systems for the output-folder tests: a full disk and a read-only folder.

Root may mount a tmpfs (`tmpfs`); the test unmounts it in a finally. Without root (or where
mounting is not allowed) the tests that need a full disk skip with the reason; a read-only
folder is then a folder without write permission (`read_only_folder`).
"""
from __future__ import annotations

from collections.abc import Iterator
import contextlib
import os
from pathlib import Path
import subprocess

import pytest


@contextlib.contextmanager
def tmpfs(path: Path, size: str = '2m', read_only: bool = False) -> Iterator[Path]:
    """Mount a tmpfs of `size` at `path` (created) for the block; skip if that is impossible."""
    if os.geteuid() != 0:
        pytest.skip('mounting a tmpfs needs root')
    path.mkdir(parents=True, exist_ok=True)
    options = f'size={size}' + (',ro' if read_only else '')
    mounted = subprocess.run(['mount', '-t', 'tmpfs', '-o', options, 'tmpfs', str(path)],
                             capture_output=True, text=True)
    if mounted.returncode != 0:
        pytest.skip(f'cannot mount a tmpfs here: {mounted.stderr.strip()}')
    try:
        yield path
    finally:
        subprocess.run(['umount', '-l', str(path)], check=False)


def fill(folder: Path, keep: int = 0) -> None:
    """Fill the file system of `folder` until at most `keep` bytes are free."""
    filler = folder / '.filler'
    with filler.open('ab') as stream:
        block = b'\0' * 65536
        while True:
            free = os.statvfs(folder).f_bavail * os.statvfs(folder).f_frsize
            if free <= keep:
                return
            try:
                stream.write(block[:max(min(len(block), free - keep), 1)])
                stream.flush()
            except OSError:
                return


@contextlib.contextmanager
def read_only_folder(path: Path) -> Iterator[Path]:
    """Give a folder nothing can be written into: a read-only tmpfs as root, else mode 0555."""
    if os.geteuid() == 0:
        with tmpfs(path, size='1m', read_only=True):
            yield path
        return
    path.mkdir(parents=True, exist_ok=True)
    path.chmod(0o555)
    try:
        yield path
    finally:
        path.chmod(0o755)
