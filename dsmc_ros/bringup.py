"""`dsmc_bringup`: run the plant, the controller and the recorder as processes, then analyze.

    dsmc_bringup [--params FILE] [--duration SECONDS] [--domain-id N]
                 [--bag DIR | --no-record] [--storage mcap|sqlite3] [--no-analyze]
                 [--output DIR]

Starts the same executables `ros2 run dsmc_ros ...` starts, each with
``--ros-args --params-file FILE``: the recorder first (and waits for its ``dsmc_recorder: ready``
line), then the controller, then the plant. Their output is forwarded with a ``[name]`` prefix;
the plant's progress lines become one progress display. When the plant exits (it does at the
end of the simulated duration), the controller and then the recorder are stopped: SIGINT,
then SIGTERM, then SIGKILL, each after `--stop-timeout` seconds. Ctrl-C, SIGTERM and SIGHUP
stop the run the same way, plant first and recorder last so the bag holds everything up to
the stop; a second signal skips the waiting. Afterwards the bag is analyzed
(`dsmc_ros.analyze`) into DIR/analysis, and a summary is printed.

Process handling. Every child runs in a session of its own, so a Ctrl-C typed into the
terminal reaches only bringup, which then stops the children in order (instead of all of them
at once). On Linux the children also get PR_SET_PDEATHSIG = SIGTERM, so even a SIGKILL of
bringup leaves no node behind. Every child is waited for (no zombies).

Exit code: 0 when the plant completed and every child exited cleanly (0, or by the stop signal
bringup sent), 1 when a child failed (non-zero exit, death by another signal, exit before it
was stopped) or the analysis failed, 2 for usage errors, 128 + N when stopped by signal N.

No rclpy here: the children do the ROS part.
"""
from __future__ import annotations

import argparse
from collections.abc import Callable, Iterator, Mapping, Sequence
import contextlib
from dataclasses import dataclass, field
import importlib
import json
import os
from pathlib import Path
import re
import shlex
import signal
import subprocess
import sys
import threading
import time
from types import FrameType
from typing import Final, IO, TextIO

import yaml

PACKAGE_NAME: Final = 'dsmc_ros'
PROG: Final = 'dsmc_bringup'

#: Line the recorder prints on stdout once its subscriptions exist.
RECORDER_READY_LINE: Final = 'dsmc_recorder: ready'
#: Lines the plant prints on stdout: about once per wall second, and once at its end.
PROGRESS_PATTERN: Final = re.compile(
    r'dsmc_plant: progress t=(?P<time>\S+)/(?P<total>\S+) s samples_per_s=(?P<rate>\S+)')
DONE_PATTERN: Final = re.compile(
    r'dsmc_plant: done exit=(?P<exit>-?\d+) samples=(?P<samples>\d+) wall_s=(?P<wall>\S+)')

DEFAULT_DOMAIN_ID: Final = 0
DEFAULT_STORAGE: Final = 'mcap'
DEFAULT_STOP_TIMEOUT: Final = 5.0
DEFAULT_READY_TIMEOUT: Final = 15.0
POLL_PERIOD: Final = 0.05
STOP_SIGNALS: Final = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

# Runs first in each child (Linux): ask the kernel to SIGTERM the child when bringup dies, then
# exec the real command in the same process. The parent check closes the race of bringup dying
# before prctl. Trampoline instead of Popen(preexec_fn=...): preexec_fn is unsafe with threads.
_DIE_WITH_PARENT_CODE: Final = '''\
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
'''


# --- pure helpers ------------------------------------------------------------------------

def signal_name(signal_number: int) -> str:
    """Return 'SIGINT' for 2, etc."""
    try:
        return signal.Signals(signal_number).name
    except ValueError:
        return f'signal {signal_number}'


@dataclass(frozen=True)
class Progress:
    """One progress report of the plant."""

    time: float
    total: float
    samples_per_second: float

    @property
    def fraction(self) -> float:
        """Simulated fraction of the duration, 0..1."""
        return min(max(self.time / self.total, 0.0), 1.0) if self.total > 0.0 else 0.0


@dataclass(frozen=True)
class PlantDone:
    """The plant's final report."""

    exit_code: int
    samples: int
    wall_time: float


def parse_progress_line(line: str) -> Progress | None:
    """Return the progress in a plant line ``dsmc_plant: progress t=T/TOTAL s samples_per_s=R``."""
    match = PROGRESS_PATTERN.search(line)
    if match is None:
        return None
    try:
        return Progress(float(match['time']), float(match['total']), float(match['rate']))
    except ValueError:
        return None


def parse_done_line(line: str) -> PlantDone | None:
    """Return the final report in ``dsmc_plant: done exit=C samples=N wall_s=W ...``."""
    match = DONE_PATTERN.search(line)
    if match is None:
        return None
    try:
        return PlantDone(int(match['exit']), int(match['samples']), float(match['wall']))
    except ValueError:
        return None


def format_progress(progress: Progress) -> str:
    """Return e.g. ``t = 1.20 / 12.00 s (10 %), 3100 samples/s``."""
    return (f't = {progress.time:.2f} / {progress.total:.2f} s '
            f'({100.0 * progress.fraction:.0f} %), {progress.samples_per_second:.0f} samples/s')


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


def ros_string_argument(value: str) -> str:
    """Quote `value` for ``-p name:=VALUE`` so rcl reads it as a string whatever it contains."""
    return "'" + value.replace("'", "''") + "'"


def child_environment(base: Mapping[str, str], domain_id: int,
                      python_path: str | None = None) -> dict[str, str]:
    """Return the environment of the children: localhost-only DDS on `domain_id`."""
    env = dict(base)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'  # their lines must reach us as they are printed
    if python_path:
        env['PYTHONPATH'] = os.pathsep.join(
            [python_path] + ([base['PYTHONPATH']] if base.get('PYTHONPATH') else []))
    return env


def _ament_package_prefix() -> Path | None:
    try:
        from ament_index_python.packages import get_package_prefix
        return Path(get_package_prefix(PACKAGE_NAME))
    except (ImportError, LookupError, OSError, ValueError):
        return None


def _ament_share_directory() -> Path | None:
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory(PACKAGE_NAME))
    except (ImportError, LookupError, OSError, ValueError):
        return None


def _is_executable_file(path: Path) -> bool:
    return path.is_file() and os.access(path, os.X_OK)


def resolve_node_command(executable: str, module: str) -> tuple[list[str], bool]:
    """Return (command, is_module_fallback) that starts a node like ``ros2 run`` would.

    Looks for the console script `executable` next to the Python interpreter (a venv's bin/),
    then in ``<prefix>/lib/dsmc_ros`` of the ament index (colcon install); else runs
    `module`'s main() with this interpreter (a source checkout; the caller must make the
    package importable for the child).
    """
    beside_python = Path(sys.executable).parent / executable
    if _is_executable_file(beside_python):
        return [str(beside_python)], False
    prefix = _ament_package_prefix()
    if prefix is not None:
        installed = prefix / 'lib' / PACKAGE_NAME / executable
        if _is_executable_file(installed):
            return [str(installed)], False
    # -c instead of -m: works whether or not the module has a __main__ guard.
    return [sys.executable, '-c',
            f'import sys; from {module} import main; sys.exit(main())'], True


def default_params_file() -> Path | None:
    """Return config/paper.yaml of this package: source checkout, ament share or sys.prefix."""
    candidates = [Path(__file__).resolve().parent.parent / 'config' / 'paper.yaml']
    share = _ament_share_directory()
    if share is not None:
        candidates.append(share / 'config' / 'paper.yaml')
    candidates.append(Path(sys.prefix) / 'share' / PACKAGE_NAME / 'config' / 'paper.yaml')
    return next((path for path in candidates if path.is_file()), None)


def plant_sample_time(params_file: Path) -> float | None:
    """Return dsmc_plant's sample_time in a params file, or None when it cannot be read."""
    try:
        document = yaml.safe_load(params_file.read_text(encoding='utf-8'))
        for key in ('dsmc_plant', '/dsmc_plant', '/**'):
            value = document.get(key, {}).get('ros__parameters', {}).get('sample_time')
            if isinstance(value, (int, float)) and value > 0:
                return float(value)
    except (OSError, yaml.YAMLError, AttributeError):
        pass
    return None


def new_run_directory(root: Path, now: time.struct_time | None = None) -> Path:
    """Return ``root/<YYYYmmdd_HHMMSS>`` (with _1, _2, ... if taken); does not create it."""
    stamp = time.strftime('%Y%m%d_%H%M%S', now or time.localtime())
    candidate = root / stamp
    number = 0
    while candidate.exists():
        number += 1
        candidate = root / f'{stamp}_{number}'
    return candidate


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

    """

    name: str
    command: Sequence[str]
    ready_line: str | None = None
    ready_timeout: float = DEFAULT_READY_TIMEOUT
    stop_timeout: float = DEFAULT_STOP_TIMEOUT
    die_with_parent: bool = True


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

    @property
    def pid(self) -> int | None:
        """Process id, None before `start`."""
        return None if self.process is None else self.process.pid

    @property
    def returncode(self) -> int | None:
        """Popen.returncode (None while running or before `start`)."""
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
        for reader in self._readers:
            reader.join(timeout)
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
                    result.failure = (f'{child.name} exited (code {child.returncode}) '
                                      'before the run was over')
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
                description))


# --- the dsmc run ------------------------------------------------------------------------

class ProgressTracker:
    """Turns the plant's progress lines into the status line; keeps its final report."""

    def __init__(self, sink: OutputSink, plant_name: str = 'plant') -> None:
        """Show progress of the child named `plant_name` on `sink`."""
        self._sink = sink
        self._plant_name = plant_name
        self.last: Progress | None = None
        self.done: PlantDone | None = None

    def handle_line(self, name: str, stream: str, line: str) -> bool:
        """LineHandler: consume progress lines of the plant, forward everything else."""
        if name != self._plant_name:
            return False
        progress = parse_progress_line(line)
        if progress is not None:
            self.last = progress
            self._sink.status(format_progress(progress))
            return True
        done = parse_done_line(line)
        if done is not None:
            self.done = done
        return False


@dataclass(frozen=True)
class RunPlan:
    """Everything one bringup run uses."""

    params_file: Path
    run_directory: Path
    bag: Path | None
    storage: str
    duration: float | None
    domain_id: int
    analyze: bool
    stop_timeout: float
    ready_timeout: float


def build_child_specs(plan: RunPlan) -> tuple[list[ChildSpec], bool]:
    """Return the children in start order and whether any needs the package on PYTHONPATH."""
    params = ['--ros-args', '--params-file', str(plan.params_file)]
    specs = []
    needs_python_path = False

    def command(executable: str, module: str) -> list[str]:
        nonlocal needs_python_path
        resolved, fallback = resolve_node_command(executable, module)
        needs_python_path |= fallback
        return resolved

    if plan.bag is not None:
        specs.append(ChildSpec(
            'recorder',
            command('recorder_node', 'dsmc_ros.recorder_node') + params + [
                '-p', f'bag_path:={ros_string_argument(str(plan.bag))}',
                '-p', f'storage:={plan.storage}'],
            ready_line=RECORDER_READY_LINE, ready_timeout=plan.ready_timeout,
            stop_timeout=plan.stop_timeout))
    # -p after --params-file: rcl lets the later assignment win. The plant waits for this
    # many joint_states subscribers (controller, recorder) before its first sample, and the
    # controller for this many command subscribers (plant, recorder) before its first answer,
    # so the recorder sees the run from sample 0.
    subscribers = ['-p', f'start_subscribers:={2 if plan.bag is not None else 1}']
    specs.append(ChildSpec(
        'controller',
        command('controller_node', 'dsmc_ros.controller_node') + params + subscribers,
        stop_timeout=plan.stop_timeout))
    plant_overrides = list(subscribers)
    if plan.duration is not None:
        plant_overrides += ['-p', f'duration:={float(plan.duration)!r}']
    specs.append(ChildSpec(
        'plant', command('plant_node', 'dsmc_ros.plant_node') + params + plant_overrides,
        stop_timeout=plan.stop_timeout))
    return specs, needs_python_path


def run_analysis(bag: Path, output: Path, params: Path | None = None) -> tuple[int, str]:
    """Call dsmc_ros.analyze.main([bag, '--output', output, '--params', params]).

    Returns (exit code, note). The params file fills in what the bag may lack (the nodes'
    parameter declarations happen before the recorder has discovered them).
    """
    analyze = importlib.import_module(f'{PACKAGE_NAME}.analyze')  # lazily: matplotlib
    try:
        code = analyze.main([str(bag), '--output', str(output)]
                            + (['--params', str(params)] if params is not None else []))
    except SystemExit as exit_request:
        code = exit_request.code
    if code is None:
        code = 0
    if not isinstance(code, int):  # sys.exit('message')
        return 1, str(code)
    return code, '' if code == 0 else f'dsmc_analyze exited {code}'


def headline_metrics(analysis: Path) -> list[str]:
    """Return a few summary lines from analysis/metrics.json, if it is there and readable."""
    path = analysis / 'metrics.json'
    try:
        metrics = json.loads(path.read_text(encoding='utf-8'))
    except (OSError, ValueError):
        return []
    try:
        from .sim import summary_lines
        return summary_lines(metrics)
    except (ImportError, KeyError, TypeError, ValueError, AttributeError):
        return [f'  metrics: {path}']


def summary_lines(plan: RunPlan, result: RunResult, tracker: ProgressTracker,
                  analysis: Path | None, analysis_note: str) -> list[str]:
    """The summary printed at the end of a run."""
    lines = ['summary:', f'  wall time   {result.wall_time:.2f} s']
    done = tracker.done
    if done is not None:
        rate = done.samples / done.wall_time if done.wall_time > 0 else float('nan')
        lines.append(f'  samples     {done.samples} in {done.wall_time:.2f} s plant wall time, '
                     f'{rate:.0f} samples/s')
    elif tracker.last is not None:
        sample_time = plant_sample_time(plan.params_file)
        estimate = (f', about {round(tracker.last.time / sample_time)} samples'
                    if sample_time else '')
        lines.append(f'  simulated   t = {tracker.last.time:.4f} / {tracker.last.total:.4f} s'
                     f'{estimate}, {tracker.last.samples_per_second:.0f} samples/s (last)')
    for status in result.statuses:
        mark = 'FAILED: ' if status.failed else ''
        lines.append(f'  {status.name:<11} {mark}{status.description}')
    if result.failure:
        lines.append(f'  failure     {result.failure}')
    if result.interrupted_by is not None:
        lines.append(f'  stopped by  {signal_name(result.interrupted_by)}')
    lines.append(f'  bag         {plan.bag if plan.bag is not None else "(not recorded)"}')
    if analysis is not None:
        lines.append(f'  analysis    {analysis}')
        lines.extend(headline_metrics(analysis))
    if analysis_note:
        lines.append(f'  analysis    {analysis_note}')
    return lines


def run(plan: RunPlan, sink: OutputSink | None = None) -> int:
    """Run the plant, controller and (unless plan.bag is None) recorder; return exit code."""
    sink = sink or OutputSink()
    specs, needs_python_path = build_child_specs(plan)
    source_root = str(Path(__file__).resolve().parent.parent) if needs_python_path else None
    env = child_environment(os.environ, plan.domain_id, source_root)
    tracker = ProgressTracker(sink)
    supervisor = Supervisor(specs, main_child='plant', sink=sink,
                            line_handler=tracker.handle_line, env=env)
    sink.info(f'ROS_DOMAIN_ID={plan.domain_id}, params {plan.params_file}, '
              f'output {plan.run_directory}')
    for spec in specs:
        sink.info(f'{spec.name}: {shlex.join(spec.command)}')
    with supervisor.handle_stop_signals():
        result = supervisor.run()
    sink.end_status()

    analysis: Path | None = None
    analysis_note = ''
    code = result.exit_code
    if plan.analyze and plan.bag is not None:
        if code == 0:
            sink.info(f'analyzing {plan.bag}')
            analysis_code, analysis_note = run_analysis(
                plan.bag, plan.run_directory / 'analysis', plan.params_file)
            if analysis_code == 0:
                analysis = plan.run_directory / 'analysis'
            else:
                code = 1
        else:
            analysis_note = (f'skipped (run did not complete); later: dsmc_analyze {plan.bag} '
                             f'--output {plan.run_directory / "analysis"}')
    for line in summary_lines(plan, result, tracker, analysis, analysis_note):
        sink.info(line)
    return code


def build_parser() -> argparse.ArgumentParser:
    """Command-line interface of dsmc_bringup."""
    parser = argparse.ArgumentParser(
        prog=PROG, description='Run the DSMC plant, controller and recorder nodes as '
        'processes, then analyze the bag.')
    parser.add_argument('--params', type=Path, default=None, metavar='FILE',
                        help='ROS 2 params file for all nodes (default: the package\'s '
                        'config/paper.yaml)')
    parser.add_argument('--duration', type=float, default=None, metavar='SECONDS',
                        help='simulated time (default: the plant\'s duration parameter)')
    parser.add_argument('--domain-id', type=int, default=None, metavar='N',
                        help='ROS_DOMAIN_ID of the nodes (default: $ROS_DOMAIN_ID, else 0)')
    record = parser.add_mutually_exclusive_group()
    record.add_argument('--bag', type=Path, default=None, metavar='DIR',
                        help='bag directory to create (default: OUTPUT/bag)')
    record.add_argument('--no-record', action='store_true',
                        help='no recorder (and so no analysis)')
    parser.add_argument('--storage', choices=('mcap', 'sqlite3'), default=DEFAULT_STORAGE,
                        help='bag storage plugin (default %(default)s)')
    parser.add_argument('--no-analyze', action='store_true', help='do not analyze the bag')
    parser.add_argument('--output', type=Path, default=None, metavar='DIR',
                        help='run directory for the bag and analysis/ '
                        '(default: runs/<YYYYmmdd_HHMMSS>)')
    parser.add_argument('--stop-timeout', type=float, default=DEFAULT_STOP_TIMEOUT,
                        metavar='SECONDS', help='time each stop signal (SIGINT, SIGTERM) is '
                        'given before the next (default %(default)s)')
    parser.add_argument('--ready-timeout', type=float, default=DEFAULT_READY_TIMEOUT,
                        metavar='SECONDS', help='time to wait for the recorder\'s ready line '
                        '(default %(default)s)')
    return parser


def plan_from_arguments(args: argparse.Namespace,
                        environ: Mapping[str, str] = os.environ) -> RunPlan:
    """Turn the command line into a RunPlan (creates nothing).

    Raises:
        ValueError: An argument (or $ROS_DOMAIN_ID) is invalid, or the bag path exists.
    """
    params_file = args.params if args.params is not None else default_params_file()
    if params_file is None:
        raise ValueError('no config/paper.yaml found; give --params FILE')
    if not params_file.is_file():
        raise ValueError(f'params file {params_file} does not exist')
    if args.domain_id is not None:
        domain_id = args.domain_id
    else:
        text = environ.get('ROS_DOMAIN_ID', '').strip()
        try:
            domain_id = int(text) if text else DEFAULT_DOMAIN_ID
        except ValueError:
            raise ValueError(f'ROS_DOMAIN_ID={text!r} is not an integer') from None
    if not 0 <= domain_id <= 232:
        raise ValueError(f'domain id {domain_id} is outside 0..232')
    if args.duration is not None and not args.duration > 0.0:
        raise ValueError(f'--duration must be > 0, got {args.duration}')
    run_directory = (args.output if args.output is not None
                     else new_run_directory(Path('runs'))).resolve()
    bag = None
    if not args.no_record:
        bag = (args.bag if args.bag is not None else run_directory / 'bag').resolve()
        if bag.exists():
            raise ValueError(f'bag path {bag} exists (the recorder creates it); choose '
                             'another --bag or --output')
    return RunPlan(
        params_file=params_file.resolve(), run_directory=run_directory, bag=bag,
        storage=args.storage, duration=args.duration, domain_id=domain_id,
        analyze=bag is not None and not args.no_analyze, stop_timeout=args.stop_timeout,
        ready_timeout=args.ready_timeout)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of dsmc_bringup; return the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        plan = plan_from_arguments(args)
    except ValueError as error:
        parser.error(str(error))
    plan.run_directory.mkdir(parents=True, exist_ok=True)
    if plan.bag is not None:
        plan.bag.parent.mkdir(parents=True, exist_ok=True)
    try:
        return run(plan)
    except KeyboardInterrupt:  # Ctrl-C outside the supervised part (e.g. the analysis)
        return 128 + signal.SIGINT


if __name__ == '__main__':
    sys.exit(main())
