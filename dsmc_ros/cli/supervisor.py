"""A process supervisor: start children in order, forward their output, stop them in reverse.

Generic (nothing here knows about dsmc): `Supervisor` starts `ChildSpec`s one after the other
(waiting for a ready line where one is given), waits for the main child to exit, and stops the
rest in reverse start order with SIGINT, then SIGTERM, then SIGKILL. Their output is forwarded
through an `OutputSink` with a ``[name]`` prefix, or to a line handler.

Process handling. Every child runs in a session of its own, so a Ctrl-C typed into the
terminal reaches only the supervisor, which then stops the children in order (instead of all
of them at once). On Linux the children also get PR_SET_PDEATHSIG = SIGTERM, so even a SIGKILL
of the supervisor leaves no child behind. Every child is waited for (no zombies).

Causes. A child that fails usually says why on its last lines (``dsmc_recorder: error ...``, a
traceback's last line). Each child keeps its last stderr lines and the last line that holds
its `ChildSpec.error_marker`; a failure names that cause (`ChildProcess.cause`), so the run's
summary says why a child ended, not only its exit code.
"""
from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
import contextlib
from dataclasses import dataclass, field
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time
from types import FrameType
from typing import Final, IO, TextIO

DEFAULT_STOP_TIMEOUT: Final = 5.0
DEFAULT_READY_TIMEOUT: Final = 15.0
POLL_PERIOD: Final = 0.05
#: stderr lines kept per child for the cause of a failure.
KEPT_STDERR_LINES: Final = 5
#: How long to wait for the last output of a child that has exited [s].
FINAL_OUTPUT_TIMEOUT: Final = 1.0
STOP_SIGNALS: Final = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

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


def signal_name(signal_number: int) -> str:
    """Return 'SIGINT' for 2, etc."""
    try:
        return signal.Signals(signal_number).name
    except ValueError:
        return f'signal {signal_number}'


def classify_exit(returncode: int | None, signals_sent: Sequence[int],
                  expected_to_exit: bool) -> tuple[bool, str]:
    """Return (failed, description) of a child's end.

    Args:
        returncode: Popen.returncode (negative: killed by that signal), None if still running.
        signals_sent: The signals bringup sent to the child, in order.
        expected_to_exit: True for the child whose exit ends the run (the plant); the others
            must run until they are stopped.

    """
    sent = ', '.join(signal_name(number) for number in signals_sent)
    if returncode is None:
        return True, 'still running'
    if not signals_sent and not expected_to_exit:
        if returncode < 0:
            return True, f'died by {signal_name(-returncode)} before it was stopped'
        return True, f'exited {returncode} before it was stopped'
    after = f' (after {sent})' if signals_sent else ''
    if returncode == 0:
        return False, f'exited 0{after}'
    if returncode > 0:
        return True, f'exited {returncode}{after}'
    number = -returncode
    if number in signals_sent:
        if number == signal.SIGKILL:
            return False, f'killed by SIGKILL (after {sent}: did not stop in time)'
        return False, f'stopped by {signal_name(number)}{after}'
    return True, f'died by {signal_name(number)}{after}'


# --- output ------------------------------------------------------------------------------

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


# --- child processes ---------------------------------------------------------------------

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


@dataclass(frozen=True)
class ExitStatus:
    """How one child ended."""

    name: str
    pid: int | None
    returncode: int | None
    signals_sent: tuple[int, ...]
    failed: bool
    description: str
    cause: str | None = None
    """For a failed child: why, as it said (`ChildProcess.cause`)."""


@dataclass
class RunResult:
    """Outcome of `Supervisor.run`."""

    statuses: list[ExitStatus] = field(default_factory=list)
    completed: bool = False
    interrupted_by: int | None = None
    failure: str | None = None
    wall_time: float = 0.0
    main_wall_time: float | None = None

    @property
    def failed(self) -> bool:
        """True if a child failed or the run could not start."""
        return self.failure is not None or any(status.failed for status in self.statuses)

    @property
    def exit_code(self) -> int:
        """0 ok, 1 failure, 128 + N after stop signal N."""
        if self.failed:
            return 1
        if self.interrupted_by is not None:
            return 128 + self.interrupted_by
        return 0 if self.completed else 1


class Supervisor:
    """Start children in order, wait for the main one to exit, stop the rest in reverse order.

    The main child (the plant) ends the run by exiting; any other child exiting on its own, or
    the main child exiting non-zero, is a failure that stops the run. `request_stop` (the
    signal handlers of `handle_stop_signals`) stops it early; a request while stopping makes
    the stop skip its waits (SIGKILL).
    """

    def __init__(self, specs: Sequence[ChildSpec], main_child: str,
                 sink: OutputSink | None = None, line_handler: LineHandler | None = None,
                 env: Mapping[str, str] | None = None, cwd: str | Path | None = None) -> None:
        """Prepare the children; nothing starts before `run`."""
        names = [spec.name for spec in specs]
        if main_child not in names or len(set(names)) != len(names):
            raise ValueError(f'main child {main_child!r} must be one of unique names {names}')
        self.specs = list(specs)
        self.main_child = main_child
        self.sink = sink or OutputSink()
        self._line_handler = line_handler
        self._env = env
        self._cwd = cwd
        self.children: list[ChildProcess] = []
        self._stop_requests: list[int] = []
        self._requests_before_stopping: int | None = None

    @property
    def stop_requested(self) -> bool:
        """True once a stop was requested."""
        return bool(self._stop_requests)

    def request_stop(self, signal_number: int = signal.SIGTERM) -> None:
        """Ask the run to stop (async-signal-safe: only appends to a list)."""
        self._stop_requests.append(signal_number)

    @contextlib.contextmanager
    def handle_stop_signals(self, signals: Sequence[int] = STOP_SIGNALS) -> Iterator[None]:
        """Within the block, `signals` request a stop instead of their usual effect."""
        def handler(signal_number: int, frame: FrameType | None) -> None:
            self.request_stop(signal_number)

        previous = {number: signal.signal(number, handler) for number in signals}
        try:
            yield
        finally:
            for number, old_handler in previous.items():
                signal.signal(number, old_handler)

    def run(self) -> RunResult:
        """Run all children to the end; always leaves no child process behind."""
        result = RunResult()
        started = time.monotonic()
        try:
            self._start_all(result)
            if result.failure is None and not self.stop_requested:
                self._wait_for_main_child(result)
        finally:
            self._stop_all()
            result.wall_time = time.monotonic() - started
            if self._stop_requests:
                result.interrupted_by = self._stop_requests[0]
            self._collect(result)
        return result

    def _start_all(self, result: RunResult) -> None:
        for spec in self.specs:
            if self.stop_requested:
                return
            child = ChildProcess(spec, self.sink, self._line_handler, self._env, self._cwd)
            try:
                child.start()
            except OSError as error:
                result.failure = f'cannot start {spec.name} ({spec.command[0]}): {error}'
                return
            self.children.append(child)
            if not self._wait_ready(child, result):
                return

    def _wait_ready(self, child: ChildProcess, result: RunResult) -> bool:
        deadline = time.monotonic() + child.spec.ready_timeout
        while not child.ready.is_set():
            if self.stop_requested:
                return False
            if self._check_others(result, None):
                return False
            if time.monotonic() >= deadline:
                self.sink.warn(f'{child.name} printed no {child.spec.ready_line!r} within '
                               f'{child.spec.ready_timeout:g} s; going on')
                return True
            time.sleep(POLL_PERIOD)
        return not self._check_others(result, None)

    def _check_others(self, result: RunResult, main: ChildProcess | None) -> bool:
        """Return True (and set the failure) if a child other than `main` has exited."""
        for child in self.children:
            if child is not main and child.poll() is not None:
                if result.failure is None:
                    child.join_readers(FINAL_OUTPUT_TIMEOUT)  # its last lines say why
                    cause = child.cause()
                    result.failure = (f'{child.name} exited (code {child.returncode}) '
                                      'before the run was over'
                                      + (f': {cause}' if cause else ''))
                return True
        return False

    def _wait_for_main_child(self, result: RunResult) -> None:
        main = next(child for child in self.children if child.name == self.main_child)
        while not self.stop_requested:
            code = main.poll()
            if code is not None:
                result.completed = code == 0
                if main.started_at is not None and main.ended_at is not None:
                    result.main_wall_time = main.ended_at - main.started_at
                return
            if self._check_others(result, main):
                return
            time.sleep(POLL_PERIOD)

    def _stop_all(self) -> None:
        self._requests_before_stopping = len(self._stop_requests)
        # Reverse start order: plant, controller, recorder last, so it records everything.
        for child in reversed(self.children):
            child.stop(hurry=self._hurry)

    def _hurry(self) -> bool:
        return len(self._stop_requests) > (self._requests_before_stopping or 0)

    def _collect(self, result: RunResult) -> None:
        for child in self.children:
            failed, description = classify_exit(
                child.returncode, child.signals_sent, child.name == self.main_child)
            result.statuses.append(ExitStatus(
                child.name, child.pid, child.returncode, tuple(child.signals_sent), failed,
                description, child.cause() if failed else None))
