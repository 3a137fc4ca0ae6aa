"""A process supervisor: start children in order, forward their output, stop them in reverse.

Generic (nothing here knows about dsmc): `Supervisor` starts `ChildSpec`s one after the other
(waiting for a ready line where one is given), waits for the main child to exit, and stops the
rest in reverse start order with SIGINT, then SIGTERM, then SIGKILL. Their output is forwarded
through an `OutputSink` with a ``[name]`` prefix, or to a line handler.

The children (their own sessions, PR_SET_PDEATHSIG, the causes of their failures) are
`ChildProcess`es of dsmc_ros.cli.child_process; their output goes through an `OutputSink`
(dsmc_ros.cli.output_sink). Every child is waited for (no zombies), and a failure names the
cause the child printed last (`ExitStatus.cause`).
"""
from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
import contextlib
from dataclasses import dataclass, field
from pathlib import Path
import signal
import time
from typing import Final

from .child_process import ChildProcess, ChildSpec, LineHandler, POLL_PERIOD, signal_name
from .child_process import DEFAULT_READY_TIMEOUT, DEFAULT_STOP_TIMEOUT  # noqa: F401 (its API)
from .output_sink import OutputSink
from .stop_signals import STOP_SIGNALS, StopSignals

#: How long to wait for the last output of a child that has exited [s].
FINAL_OUTPUT_TIMEOUT: Final = 1.0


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
    """For a failed child: why, in its own words (`ChildProcess.said`); None if it said nothing
    (the description names a signal that killed it)."""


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
    signal handlers of `handle_stop_signals`) stops it early. The first request is the stop,
    whenever it comes (also while the children are being stopped after the main child's
    exit): every child gets SIGINT and its stop timeout. A second request makes the stop skip
    its waits (SIGINT, then SIGKILL at once).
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
        stops = StopSignals(signals)
        with stops.installed():
            stops.forward(self.request_stop)
            yield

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
                    code = child.returncode
                    cause = child.cause()  # 'killed by SIGKILL' for a signal
                    ended = ('died' if code is not None and code < 0
                             else f'exited (code {code})')
                    result.failure = (f'{child.name} {ended} before the run was over'
                                      + (f': {cause}' if cause else ''))
                return True
        return False

    def _wait_for_main_child(self, result: RunResult) -> None:
        main = next(child for child in self.children if child.name == self.main_child)
        while True:
            code = main.poll()  # first: a stop that comes after its exit finds it completed
            if code is not None:
                result.completed = code == 0
                if main.started_at is not None and main.ended_at is not None:
                    result.main_wall_time = main.ended_at - main.started_at
                return
            if self.stop_requested or self._check_others(result, main):
                return
            time.sleep(POLL_PERIOD)

    def _stop_all(self) -> None:
        # Reverse start order: plant, controller, recorder last, so it records everything.
        for child in reversed(self.children):
            child.stop(hurry=self._hurry)

    def _hurry(self) -> bool:
        # The first request is the stop itself, even one that comes while the children are
        # being stopped already (the main child has exited): only a second one hurries. (It
        # was counted from the start of the stopping, so a single Ctrl-C just after the
        # plant's exit SIGKILLed the recorder and left its bag unclosed.)
        return len(self._stop_requests) >= 2

    def _collect(self, result: RunResult) -> None:
        for child in self.children:
            failed, description = classify_exit(
                child.returncode, child.signals_sent, child.name == self.main_child)
            result.statuses.append(ExitStatus(
                child.name, child.pid, child.returncode, tuple(child.signals_sent), failed,
                description, child.said() if failed else None))
