"""One child process of a supervisor: what to start, and the process with its output.

Process handling. Every child runs in a session of its own, so a Ctrl-C typed into the
terminal reaches only the supervisor, which then stops the children in order (instead of all
of them at once). On Linux the children also get PR_SET_PDEATHSIG = SIGTERM, so even a SIGKILL
of the supervisor leaves no child behind, and they start with SIGINT ignored until they
install a handler of their own (the dsmc nodes do, first thing after their argument check).
`ChildProcess.stop` sends SIGINT once the child takes it (waiting up to the stop timeout for a
child that is still starting), then SIGTERM, then SIGKILL, and always waits for the child (no
zombies).

Causes. A child that fails usually says why (``dsmc_recorder: error ...``, a traceback's last
line). Each child keeps the last line that begins with its `ChildSpec.error_marker` and the
last line of the last traceback it printed; `ChildProcess.said` is that line, and
`ChildProcess.cause` names it, or the signal that killed the child (``killed by SIGKILL``), so
the run's summary says why a child ended, not only its exit code. Nothing else counts as a
cause: a child killed with ``kill -9`` says nothing, and its last log line (INFO, WARN) is not
why it ended.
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
#: stderr lines kept per child (for a look at what it printed last).
KEPT_STDERR_LINES: Final = 5
#: The first line of a Python traceback; the first unindented line after it names the error.
TRACEBACK_HEADER: Final = 'Traceback (most recent call last):'

# Runs first in each child (Linux): ask the kernel to SIGTERM the child when bringup dies, then
# exec the real command in the same process. The parent check closes the race of bringup dying
# before prctl. Trampoline instead of Popen(preexec_fn=...): preexec_fn is unsafe with threads.
# SIGINT is ignored across the exec, so a SIGINT that comes while the child is still starting
# (a Python node imports for a second or two) is no KeyboardInterrupt traceback; the child
# takes SIGINT again once it installs its own handler, and `ChildProcess.stop` waits for that.
_DIE_WITH_PARENT_CODE: Final = """\
import signal; signal.signal(signal.SIGINT, signal.SIG_IGN)
import ctypes, os, sys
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
        error_marker: How the lines (stdout or stderr) begin in which the child says why it
            fails, e.g. ``dsmc_recorder: error``; the last such line is the cause of its
            failure (else the last line of a traceback it printed on stderr).

    """

    name: str
    command: Sequence[str]
    ready_line: str | None = None
    ready_timeout: float = DEFAULT_READY_TIMEOUT
    stop_timeout: float = DEFAULT_STOP_TIMEOUT
    die_with_parent: bool = True
    error_marker: str | None = None


LineHandler = Callable[[str, str, str], bool]


def signal_name(signal_number: int) -> str:
    """Return 'SIGINT' for 2, etc."""
    try:
        return signal.Signals(signal_number).name
    except ValueError:
        return f'signal {signal_number}'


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
        self.traceback_line: str | None = None
        self._in_traceback = False

    def said(self) -> str | None:
        """Return the child's own words on why it failed, or None if it printed none.

        Its last error line (`ChildSpec.error_marker`), else the last line of its last
        traceback.
        """
        return self.error_line if self.error_line is not None else self.traceback_line

    def cause(self) -> str | None:
        """Return why the child ended: killed by a signal, or what it said (`said`), or None.

        A child killed by a signal is ``killed by SIGKILL`` (with what it said before, if it
        said anything): a log line it printed before it was killed is not why it ended.
        """
        said = self.said()
        returncode = self.returncode
        if returncode is not None and returncode < 0:
            killed = f'killed by {signal_name(-returncode)}'
            return killed if said is None else f'{killed}; it had said: {said}'
        return said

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
        """Stop the process: SIGINT, then SIGTERM, then SIGKILL; reap it in any case.

        SIGINT always comes first; `hurry()` (a second stop request) skips the waits and
        SIGTERM, so SIGKILL follows at once.
        """
        if self.process is None:
            return
        for signal_number in (signal.SIGINT, signal.SIGTERM):
            if self.poll() is not None or (signal_number != signal.SIGINT and hurry()):
                break
            if signal_number == signal.SIGINT:
                self._wait_until_it_takes_sigint(self.spec.stop_timeout, hurry)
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

    def takes_sigint(self) -> bool:
        """Return False while the child is still starting: not exec'd, or SIGINT ignored.

        Linux (/proc); elsewhere, and once the process is gone, True.
        """
        if self.pid is None:
            return True
        try:
            status = Path(f'/proc/{self.pid}/status').read_text()
            command_line = Path(f'/proc/{self.pid}/cmdline').read_bytes()
        except OSError:
            return True
        if _DIE_WITH_PARENT_CODE.encode() in command_line:
            return False  # the trampoline, before its exec
        for line in status.splitlines():
            if line.startswith('SigIgn:'):
                return not int(line.split()[1], 16) >> (signal.SIGINT - 1) & 1
        return True

    def _wait_until_it_takes_sigint(self, timeout: float, hurry: Callable[[], bool]) -> None:
        deadline = time.monotonic() + timeout
        while (not self.takes_sigint() and self.poll() is None and not hurry()
               and time.monotonic() < deadline):
            time.sleep(POLL_PERIOD / 2.0)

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

    def _note_traceback(self, text: str, stripped: str) -> None:
        """Keep the line that ends a traceback on stderr (``RuntimeError: ...``)."""
        if stripped == TRACEBACK_HEADER:
            self._in_traceback = True
        elif self._in_traceback and not text[:1].isspace():
            self.traceback_line = stripped
            self._in_traceback = False

    def _read(self, stream_name: str, pipe: IO[bytes]) -> None:
        ready_line = self.spec.ready_line
        error = stream_name == 'stderr'
        try:
            for raw in iter(pipe.readline, b''):
                text = raw.decode('utf-8', errors='replace').rstrip('\r\n')
                if ready_line is not None and ready_line in text:
                    self.ready.set()
                stripped = text.strip()
                if error and stripped:
                    self.last_stderr.append(stripped)
                    self._note_traceback(text, stripped)
                marker = self.spec.error_marker
                if marker is not None and stripped.startswith(marker):
                    self.error_line = stripped
                if self._line_handler is not None and self._line_handler(
                        self.name, stream_name, text):
                    continue
                self._sink.line(f'[{self.name}] {text}', error=error)
        except (OSError, ValueError):  # pipe closed by join_readers after a timeout
            pass
