"""The output of dsmc_bringup and its children: forwarded lines and one status line.

`OutputSink` is shared by the threads that read the children's output and by bringup itself;
the status line (the plant's progress) is redrawn in place on a terminal and kept below the
lines written meanwhile.

Every line and status is shown with its control characters escaped
(`dsmc_ros.interface.escape_text`): what passes through here comes from outside too (a child's
output, a name or host a stranger put into a message that reached an error line, file
names), and an ESC, BEL or carriage return in it must not rewrite the terminal.
"""
from __future__ import annotations

import sys
import threading
from typing import TextIO

from ..interface import escape_text


class OutputSink:
    """Thread-safe output of bringup and its children, with an optional in-place status line.

    The status line (progress) is redrawn in place when stdout is a terminal; otherwise every
    status update is a line of its own.
    """

    def __init__(self, stdout: TextIO | None = None, stderr: TextIO | None = None,
                 in_place: bool | None = None) -> None:
        """Write to `stdout`/`stderr` (default: sys's); `in_place` default: stdout is a tty."""
        self._stdout = stdout or sys.stdout
        self._stderr = stderr or sys.stderr
        if in_place is None:
            in_place = bool(getattr(self._stdout, 'isatty', lambda: False)())
        self._in_place = in_place
        self._status: str | None = None
        self._lock = threading.Lock()

    def line(self, text: str, error: bool = False) -> None:
        """Write one line to stdout (or stderr), keeping the status line below it."""
        text = escape_text(text)
        with self._lock:
            self._clear_status()
            self._write(self._stderr if error else self._stdout, text + '\n')
            self._draw_status()

    def info(self, text: str) -> None:
        """Write a line of bringup's own."""
        self.line(f'[bringup] {text}')

    def warn(self, text: str) -> None:
        """Write a warning of bringup's own to stderr."""
        self.line(f'[bringup] warning: {text}', error=True)

    def status(self, text: str) -> None:
        """Show `text` as the status line."""
        text = escape_text(text)
        with self._lock:
            if self._in_place:
                self._status = text
                self._write(self._stdout, '\r\x1b[K' + text)
            else:
                self._write(self._stdout, f'[bringup] {text}\n')

    def end_status(self) -> None:
        """Leave the status line as it is and continue below it."""
        with self._lock:
            if self._status is not None:
                self._write(self._stdout, '\n')
                self._status = None

    def _clear_status(self) -> None:
        if self._status is not None:
            self._write(self._stdout, '\r\x1b[K')

    def _draw_status(self) -> None:
        if self._status is not None:
            self._write(self._stdout, self._status)

    @staticmethod
    def _write(stream: TextIO, text: str) -> None:
        try:
            stream.write(text)
            stream.flush()
        except (OSError, ValueError):  # closed pipe (bringup | head): keep running anyway
            pass
