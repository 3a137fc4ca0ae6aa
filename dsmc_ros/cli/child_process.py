"""One child process of a supervisor: what to start, and the process with its output.

Process handling. Every child runs in a session of its own, so a Ctrl-C typed into the
terminal reaches only the supervisor, which then stops the children in order (instead of all
of them at once). On Linux the children also get PR_SET_PDEATHSIG = SIGTERM, so even a SIGKILL
of the supervisor leaves no child behind. `ChildProcess.stop` sends SIGINT, then SIGTERM, then
SIGKILL, and always waits for the child (no zombies).

Causes. A child that fails usually says why on its last lines (``dsmc_recorder: error ...``, a
traceback's last line). Each child keeps its last stderr lines and the last line that holds
its `ChildSpec.error_marker`; `ChildProcess.cause` names that cause, so the run's summary says
why a child ended, not only its exit code.
"""
from __future__ import annotations

from collections import deque
from collections.abc import Callable, Mapping, Sequence
import contextlib
from dataclasses import dataclass
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time
from typing import Final, IO

from .output_sink import OutputSink

DEFAULT_STOP_TIMEOUT: Final = 5.0
DEFAULT_READY_TIMEOUT: Final = 15.0
POLL_PERIOD: Final = 0.05
#: stderr lines kept per child for the cause of a failure.
KEPT_STDERR_LINES: Final = 5

# Runs first in each child (Linux): ask the kernel to SIGTERM the child when bringup dies, then
# exec the real command in the same process. The parent check closes the race of bringup dying
# before prctl. Trampoline instead of Popen(preexec_fn=...): preexec_fn is unsafe with threads.
_DIE_WITH_PARENT_CODE: Final = """\
import ctypes, os, signal, sys
try:
    ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PDEATHSIG
except (OSError, AttributeError):
    pass
if os.getppid() != int(sys.argv[1]):
    sys.exit(1)
try:
    os.execvp(sys.argv[2], sys.argv[2:])
except OSError as error:
    sys.stderr.write(f'cannot start {sys.argv[2]}: {error}\\n')
    sys.exit(127)
"""


@dataclass(frozen=True)
class ChildSpec:
    """What to start and how to treat it.

    Attributes:
        name: Short name, used as the output prefix.
        command: argv of the process.
        ready_line: A line (substring) the child prints on stdout or stderr when it is ready;
            None: ready as soon as it is started.
        ready_timeout: How long to wait for `ready_line` before going on with a warning [s].
        stop_timeout: How long each stop signal (SIGINT, then SIGTERM) is given [s].
        die_with_parent: SIGTERM the child when this process dies (Linux only).
        error_marker: A substring of the lines (stdout or stderr) in which the child says why
            it fails, e.g. ``dsmc_recorder: error``; the last such line is the cause of its
            failure (else its last stderr line).

    """

    name: str
    command: Sequence[str]
    ready_line: str | None = None
    ready_timeout: float = DEFAULT_READY_TIMEOUT
    stop_timeout: float = DEFAULT_STOP_TIMEOUT
    die_with_parent: bool = True
    error_marker: str | None = None


LineHandler = Callable[[str, str, str], bool]


class ChildProcess:
    """One child: started in its own session, its output read by two threads."""

    def __init__(self, spec: ChildSpec, sink: OutputSink,
                 line_handler: LineHandler | None = None,
                 env: Mapping[str, str] | None = None, cwd: str | Path | None = None) -> None:
        """Prepare `spec`; `line_handler(name, stream, line)` returns True to not forward."""
        self.spec = spec
        self.name = spec.name
        self._sink = sink
        self._line_handler = line_handler
        self._env = dict(env) if env is not None else None
        self._cwd = cwd
        self.process: subprocess.Popen[bytes] | None = None
        self.signals_sent: list[int] = []
        self.ready = threading.Event()
        self.started_at: float | None = None
        self.ended_at: float | None = None
        self._readers: list[threading.Thread] = []
        self.last_stderr: deque[str] = deque(maxlen=KEPT_STDERR_LINES)
        self.error_line: str | None = None

    def cause(self) -> str | None:
        """Return why the child failed, as it said: its last error line or last stderr line."""
        if self.error_line is not None:
            return self.error_line
        return self.last_stderr[-1] if self.last_stderr else None

    @property
    def pid(self) -> int | None:
        """Process id, None before `start`."""
        return None if self.process is None else self.process.pid

    @property
    def returncode(self) -> int | None:
        """The exit status as Popen has it: None while running or before `start`."""
        return None if self.process is None else self.process.returncode

    def start(self) -> None:
        """Start the process and its output readers.

        Raises:
            OSError: The command cannot be executed.
        """
        command = list(self.spec.command)
        if self.spec.die_with_parent and sys.platform.startswith('linux'):
            command = [sys.executable, '-c', _DIE_WITH_PARENT_CODE, str(os.getpid()), *command]
        self.process = subprocess.Popen(
            command, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            env=self._env, cwd=self._cwd,
            # Own session: a terminal's Ctrl-C (sent to the foreground process group) reaches
            # only bringup, which stops the children in order.
            start_new_session=True)
        self.started_at = time.monotonic()
        if self.spec.ready_line is None:
            self.ready.set()
        for stream_name, pipe in (('stdout', self.process.stdout),
                                  ('stderr', self.process.stderr)):
            reader = threading.Thread(target=self._read, args=(stream_name, pipe),
                                      name=f'{self.name}-{stream_name}', daemon=True)
            reader.start()
            self._readers.append(reader)

    def poll(self) -> int | None:
        """Return the exit code if the process ended (reaping it), else None."""
        if self.process is None:
            return None
        code = self.process.poll()
        if code is not None and self.ended_at is None:
            self.ended_at = time.monotonic()
        return code

    def send_signal(self, signal_number: int) -> bool:
        """Send a signal if the process still runs; return whether it was sent."""
        if self.process is None or self.poll() is not None:
            return False
        self.process.send_signal(signal_number)
        self.signals_sent.append(signal_number)
        return True

    def wait(self, timeout: float, hurry: Callable[[], bool] = lambda: False) -> bool:
        """Wait up to `timeout` (less if `hurry()` becomes true); return whether it ended."""
        deadline = time.monotonic() + timeout
        while self.poll() is None:
            if time.monotonic() >= deadline or hurry():
                return False
            time.sleep(min(POLL_PERIOD / 2.0, max(deadline - time.monotonic(), 0.0)))
        return True

    def stop(self, hurry: Callable[[], bool] = lambda: False) -> None:
        """Stop the process: SIGINT, then SIGTERM, then SIGKILL; reap it in any case."""
        if self.process is None:
            return
        for signal_number in (signal.SIGINT, signal.SIGTERM):
            if hurry() or self.poll() is not None:
                break
            if not self.send_signal(signal_number):
                break
            if self.wait(self.spec.stop_timeout, hurry):
                break
        if self.poll() is None:
            self._sink.warn(f'{self.name} (pid {self.pid}) did not stop: SIGKILL')
            self.send_signal(signal.SIGKILL)
        self.process.wait()
        self.poll()
        self.join_readers()

    def join_readers(self, timeout: float = 2.0) -> None:
        """Wait for the output readers (they end at EOF, i.e. when the process is gone)."""
        deadline = time.monotonic() + timeout
        for reader in self._readers:
            reader.join(max(deadline - time.monotonic(), 0.0))
        if self.process is not None:
            for pipe in (self.process.stdout, self.process.stderr):
                if pipe is not None:
                    with contextlib.suppress(OSError):
                        pipe.close()

    def _read(self, stream_name: str, pipe: IO[bytes]) -> None:
        ready_line = self.spec.ready_line
        error = stream_name == 'stderr'
        try:
            for raw in iter(pipe.readline, b''):
                text = raw.decode('utf-8', errors='replace').rstrip('\r\n')
                if ready_line is not None and ready_line in text:
                    self.ready.set()
                if error and text.strip():
                    self.last_stderr.append(text.strip())
                marker = self.spec.error_marker
                if marker is not None and marker in text:
                    self.error_line = text.strip()
                if self._line_handler is not None and self._line_handler(
                        self.name, stream_name, text):
                    continue
                self._sink.line(f'[{self.name}] {text}', error=error)
        except (OSError, ValueError):  # pipe closed by join_readers after a timeout
            pass
