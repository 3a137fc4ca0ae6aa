"""A busy machine: processes that keep the cores busy while a test runs beside them.

A test that passes only on a quiet machine hides a defect; the system tests that make claims
about a loaded machine run their nodes next to `busy_loops`.
"""
from __future__ import annotations

from collections.abc import Iterator
import contextlib
import subprocess
import sys


@contextlib.contextmanager
def busy_loops(count: int = 2) -> Iterator[list[subprocess.Popen[bytes]]]:
    """Run `count` processes that spin at 100 % CPU (normal priority); stop them at the end."""
    loops = [subprocess.Popen([sys.executable, '-c', 'while True: pass'],
                              stdin=subprocess.DEVNULL) for _ in range(count)]
    try:
        yield loops
    finally:
        for loop in loops:
            loop.kill()
        for loop in loops:
            loop.wait()
