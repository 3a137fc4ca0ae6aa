"""The Supervisor of dsmc_bringup with dummy children: start order, stops, signals, exits."""
from __future__ import annotations

from collections.abc import Iterator, Sequence
import io
import json
import os
from pathlib import Path
import queue
import signal
import subprocess
import sys
import textwrap
import threading
import time

from dsmc_ros import interface
from dsmc_ros.cli import supervisor
from dsmc_ros.cli.bringup import ProgressTracker
from dsmc_ros.cli.supervisor import ChildSpec, OutputSink, Supervisor
from harness.dummy_children import dummy, read_log
from harness.paths import ROOT
from harness.processes import process_running, wait_until_gone
import pytest

LINUX = sys.platform.startswith('linux')


def capture_sink() -> tuple[OutputSink, io.StringIO, io.StringIO]:
    out, err = io.StringIO(), io.StringIO()
    return OutputSink(out, err, in_place=False), out, err


@pytest.mark.parametrize('returncode, sent, main, failed, description', [
    (0, (), True, False, 'exited 0'),
    (3, (), True, True, 'exited 3'),
    (0, (), False, True, 'exited 0 before it was stopped'),
    (-signal.SIGSEGV, (), False, True, 'died by SIGSEGV before it was stopped'),
    (0, (signal.SIGINT,), False, False, 'exited 0 (after SIGINT)'),
    (1, (signal.SIGINT,), False, True, 'exited 1 (after SIGINT)'),
    (-signal.SIGINT, (signal.SIGINT,), False, False, 'stopped by SIGINT (after SIGINT)'),
    (-signal.SIGTERM, (signal.SIGINT, signal.SIGTERM), False, False,
     'stopped by SIGTERM (after SIGINT, SIGTERM)'),
    (-signal.SIGKILL, (signal.SIGINT, signal.SIGTERM, signal.SIGKILL), False, False,
     'killed by SIGKILL (after SIGINT, SIGTERM, SIGKILL: did not stop in time)'),
    (-signal.SIGABRT, (signal.SIGINT,), False, True, 'died by SIGABRT (after SIGINT)'),
    (None, (), False, True, 'still running'),
])
def test_classify_exit(returncode: int | None, sent: tuple[int, ...], main: bool,
                       failed: bool, description: str) -> None:
    assert supervisor.classify_exit(returncode, sent, main) == (failed, description)


def test_output_sink_keeps_the_status_line_below_other_output() -> None:
    out, err = io.StringIO(), io.StringIO()
    sink = OutputSink(out, err, in_place=True)
    sink.status('t = 1')
    sink.line('[plant] hello')
    sink.status('t = 2')
    sink.end_status()
    sink.info('done')
    assert out.getvalue() == ('\r\x1b[Kt = 1' '\r\x1b[K[plant] hello\nt = 1'
                              '\r\x1b[Kt = 2' '\n' '[bringup] done\n')
    assert err.getvalue() == ''

    out = io.StringIO()
    sink = OutputSink(out, io.StringIO(), in_place=False)
    sink.status('t = 1')
    sink.end_status()
    assert out.getvalue() == '[bringup] t = 1\n'


def test_normal_completion_stops_the_others_in_reverse_order(tmp_path: Path) -> None:
    log = tmp_path / 'log'
    sink, out, err = capture_sink()
    tracker = ProgressTracker(sink)
    supervisor = Supervisor(
        [dummy('recorder', 'serve', log), dummy('controller', 'serve', log),
         dummy('plant', 'finish:0.3:0', log)],
        main_child='plant', sink=sink, line_handler=tracker.handle_line)
    result = supervisor.run()

    assert result.exit_code == 0, out.getvalue() + err.getvalue()
    assert result.completed and not result.failed and result.interrupted_by is None
    assert [(s.name, s.returncode, s.failed) for s in result.statuses] == [
        ('recorder', 0, False), ('controller', 0, False), ('plant', 0, False)]
    assert result.statuses[2].description == 'exited 0'
    assert result.statuses[0].signals_sent == (signal.SIGINT,)
    assert result.main_wall_time is not None and result.main_wall_time >= 0.3
    events = [(name, event) for _, name, event in read_log(log)]
    assert events == [('recorder', 'ready'), ('controller', 'ready'), ('plant', 'ready'),
                      ('plant', 'finished'), ('controller', 'got SIGINT'),
                      ('recorder', 'got SIGINT')]
    # Progress lines become status lines; other output is forwarded with the name.
    output = out.getvalue()
    assert '[bringup] t = 0.30 / 0.30 s (100 %), 1000 samples/s' in output
    assert 'dsmc_plant: progress' not in output
    assert '[plant] dsmc_plant: done exit=0 samples=300' in output
    assert '[recorder] dsmc_recorder: ready pid=' in output
    assert '[plant] some stderr output' in err.getvalue()
    assert tracker.done == interface.PlantDone(0, 300, 0.3)
    assert all(not process_running(s.pid) for s in result.statuses)


def test_failing_main_child_gives_a_non_zero_exit_code(tmp_path: Path) -> None:
    sink, _, _ = capture_sink()
    result = Supervisor([dummy('controller', 'serve'), dummy('plant', 'finish:0.1:3')],
                        main_child='plant', sink=sink).run()
    assert result.exit_code == 1
    assert not result.completed
    plant = result.statuses[1]
    assert (plant.returncode, plant.failed, plant.description) == (3, True, 'exited 3')
    assert result.statuses[0].returncode == 0 and not result.statuses[0].failed


def test_child_exiting_early_fails_the_run_and_stops_the_rest(tmp_path: Path) -> None:
    log = tmp_path / 'log'
    sink, _, _ = capture_sink()
    started = time.monotonic()
    result = Supervisor(
        [dummy('recorder', 'serve', log), dummy('controller', 'exit:0', ready=False),
         dummy('plant', 'serve', log)], main_child='plant', sink=sink).run()
    assert result.exit_code == 1
    assert result.failure is not None and result.failure.startswith('controller exited')
    statuses = {s.name: s for s in result.statuses}
    assert statuses['controller'].failed
    assert statuses['controller'].description == 'exited 0 before it was stopped'
    assert not statuses['recorder'].failed
    # The plant may not have been started at all, or be stopped while starting up (before
    # its handlers exist, SIGINT may make it exit 1): all that counts is that it is gone.
    assert 'plant' not in statuses or statuses['plant'].returncode is not None
    assert time.monotonic() - started < 10.0


def test_child_that_cannot_start_fails_the_run() -> None:
    sink, _, _ = capture_sink()
    result = Supervisor([ChildSpec('plant', ['/nonexistent/plant_node'], die_with_parent=False)],
                        main_child='plant', sink=sink).run()
    assert result.exit_code == 1
    assert result.failure is not None and 'cannot start plant' in result.failure


@pytest.mark.skipif(not LINUX, reason='the die-with-parent trampoline is Linux only')
def test_command_not_found_behind_the_trampoline_fails_the_run() -> None:
    sink, _, err = capture_sink()
    result = Supervisor([ChildSpec('plant', ['/nonexistent/plant_node'])],
                        main_child='plant', sink=sink).run()
    assert result.exit_code == 1
    assert result.statuses[0].returncode == 127
    assert 'cannot start /nonexistent/plant_node' in err.getvalue()


def test_child_ignoring_sigint_gets_sigterm_then_sigkill_after_the_timeouts(
        tmp_path: Path) -> None:
    sink, _, err = capture_sink()
    supervisor = Supervisor(
        [dummy('stubborn', 'ignore-int', stop_timeout=0.3),
         dummy('deaf', 'ignore-all', stop_timeout=0.3),
         dummy('plant', 'finish:0.1:0')], main_child='plant', sink=sink)
    started = time.monotonic()
    result = supervisor.run()
    elapsed = time.monotonic() - started
    statuses = {s.name: s for s in result.statuses}
    # stubborn exits 0 on SIGTERM (the dummy's handler).
    assert statuses['stubborn'].returncode == 0
    assert statuses['stubborn'].description == 'exited 0 (after SIGINT, SIGTERM)'
    assert statuses['stubborn'].signals_sent == (signal.SIGINT, signal.SIGTERM)
    assert statuses['deaf'].returncode == -signal.SIGKILL
    assert statuses['deaf'].signals_sent == (signal.SIGINT, signal.SIGTERM, signal.SIGKILL)
    assert 'deaf (pid' in err.getvalue() and 'SIGKILL' in err.getvalue()
    # Killed by the signals we sent: reported, not a failure (the brief's rule).
    assert result.exit_code == 0
    assert statuses['deaf'].description.startswith('killed by SIGKILL')
    # deaf: 2 x 0.3 s, stubborn: 0.3 s.
    assert elapsed >= 0.9
    assert all(not process_running(s.pid) for s in result.statuses)


# --- Supervisor in a process of its own, stopped by signals ------------------------------

SUPERVISOR_SCRIPT = textwrap.dedent("""\
    import json, sys
    from dsmc_ros.cli.supervisor import ChildSpec, OutputSink, Supervisor
    specs = [ChildSpec(**spec) for spec in json.loads(sys.argv[1])]
    supervisor = Supervisor(specs, main_child=sys.argv[2], sink=OutputSink(in_place=False))
    with supervisor.handle_stop_signals():
        result = supervisor.run()
    print('RESULT ' + json.dumps([[s.name, s.pid, s.returncode, list(s.signals_sent)]
                                  for s in result.statuses]), flush=True)
    sys.exit(result.exit_code)
""")


class SupervisorProcess:
    """`SUPERVISOR_SCRIPT` running the given children, in a session of its own."""

    def __init__(self, specs: Sequence[ChildSpec], main_child: str) -> None:
        spec_json = json.dumps([
            {'name': s.name, 'command': list(s.command), 'ready_line': s.ready_line,
             'ready_timeout': s.ready_timeout, 'stop_timeout': s.stop_timeout}
            for s in specs])
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            [str(ROOT)] + ([os.environ['PYTHONPATH']] if 'PYTHONPATH' in os.environ else [])),
            PYTHONUNBUFFERED='1')
        self.process = subprocess.Popen(
            [sys.executable, '-c', SUPERVISOR_SCRIPT, spec_json, main_child],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, start_new_session=True)
        self.output: list[str] = []
        self.child_pids: dict[str, int] = {}
        # A thread reads the output: select() on a buffered pipe misses lines already buffered.
        self._lines: queue.Queue[str | None] = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.process.stdout is not None
        for raw in iter(self.process.stdout.readline, b''):
            self._lines.put(raw.decode())
        self._lines.put(None)

    def read_until(self, predicate, timeout: float) -> bool:
        """Collect output lines until `predicate(line)`; False at EOF or after `timeout`."""
        deadline = time.monotonic() + timeout
        while (remaining := deadline - time.monotonic()) > 0:
            try:
                line = self._lines.get(timeout=remaining)
            except queue.Empty:
                return False
            if line is None:
                self._lines.put(None)  # stay at EOF for the next call
                return False
            self.output.append(line)
            if ': ready pid=' in line:
                name = line.split(']')[0].lstrip('[')
                self.child_pids[name] = int(line.rsplit('=', 1)[1])
            if predicate(line):
                return True
        return False

    def wait_for_children(self, names: Sequence[str], timeout: float = 30.0) -> None:
        assert self.read_until(lambda line: set(names) <= set(self.child_pids), timeout), \
            ''.join(self.output)

    def finish(self, timeout: float = 30.0) -> tuple[int, list]:
        self.read_until(lambda line: False, timeout)
        code = self.process.wait(timeout)
        result_lines = [line for line in self.output if line.startswith('RESULT ')]
        assert result_lines, ''.join(self.output)
        return code, json.loads(result_lines[-1][len('RESULT '):])

    def close(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
        self.process.wait()
        self._reader.join(timeout=5.0)
        if self.process.stdout is not None:
            self.process.stdout.close()


@pytest.fixture
def supervisor_processes() -> Iterator[list[SupervisorProcess]]:
    processes: list[SupervisorProcess] = []
    try:
        yield processes
    finally:
        for process in processes:
            process.close()
            for pid in process.child_pids.values():
                if process_running(pid):  # a failed test must not leave dummies behind
                    os.kill(pid, signal.SIGKILL)


def three_children(log: Path, **kwargs: float) -> list[ChildSpec]:
    return [dummy('recorder', 'serve', log, **kwargs), dummy('controller', 'serve', log),
            dummy('plant', 'serve', log)]


@pytest.mark.parametrize('stop_signal', [signal.SIGTERM, signal.SIGHUP])
def test_stop_signal_to_bringup_stops_all_children_in_order(
        tmp_path: Path, supervisor_processes: list[SupervisorProcess],
        stop_signal: int) -> None:
    log = tmp_path / 'log'
    supervisor = SupervisorProcess(three_children(log), 'plant')
    supervisor_processes.append(supervisor)
    supervisor.wait_for_children(['recorder', 'controller', 'plant'])

    supervisor.process.send_signal(stop_signal)
    code, statuses = supervisor.finish()

    assert code == 128 + stop_signal
    # Every child was waited for (its return code is known) and exited cleanly on SIGINT.
    assert statuses == [[name, supervisor.child_pids[name], 0, [signal.SIGINT]]
                        for name in ('recorder', 'controller', 'plant')]
    stops = [name for _, name, event in read_log(log) if event == 'got SIGINT']
    assert stops == ['plant', 'controller', 'recorder']
    assert wait_until_gone(list(supervisor.child_pids.values()), 5.0) == []


def test_ctrl_c_to_the_process_group_reaches_only_bringup(
        tmp_path: Path, supervisor_processes: list[SupervisorProcess]) -> None:
    log = tmp_path / 'log'
    supervisor = SupervisorProcess(three_children(log), 'plant')
    supervisor_processes.append(supervisor)
    supervisor.wait_for_children(['recorder', 'controller', 'plant'])

    # What a terminal does on Ctrl-C: SIGINT to the whole foreground process group.
    os.killpg(supervisor.process.pid, signal.SIGINT)
    code, statuses = supervisor.finish()

    assert code == 128 + signal.SIGINT
    assert [status[2:] for status in statuses] == [[0, [signal.SIGINT]]] * 3
    # One SIGINT each, sent by bringup in order (not by the terminal to all at once).
    stops = [name for _, name, event in read_log(log) if event == 'got SIGINT']
    assert stops == ['plant', 'controller', 'recorder']
    assert wait_until_gone(list(supervisor.child_pids.values()), 5.0) == []


def test_second_signal_skips_the_stop_timeouts(
        tmp_path: Path, supervisor_processes: list[SupervisorProcess]) -> None:
    supervisor = SupervisorProcess(
        [dummy('deaf', 'ignore-all', stop_timeout=60.0), dummy('plant', 'serve')], 'plant')
    supervisor_processes.append(supervisor)
    supervisor.wait_for_children(['deaf', 'plant'])

    supervisor.process.send_signal(signal.SIGTERM)
    assert supervisor.read_until(lambda line: False, 1.0) is False  # deaf is being waited for
    assert supervisor.process.poll() is None
    started = time.monotonic()
    supervisor.process.send_signal(signal.SIGTERM)
    code, statuses = supervisor.finish(timeout=10.0)

    assert time.monotonic() - started < 5.0
    assert code == 128 + signal.SIGTERM
    deaf = next(status for status in statuses if status[0] == 'deaf')
    assert deaf[2] == -signal.SIGKILL
    assert wait_until_gone(list(supervisor.child_pids.values()), 5.0) == []


@pytest.mark.skipif(not LINUX, reason='PR_SET_PDEATHSIG is Linux only')
def test_children_die_with_a_killed_bringup(
        tmp_path: Path, supervisor_processes: list[SupervisorProcess]) -> None:
    log = tmp_path / 'log'
    supervisor = SupervisorProcess(three_children(log), 'plant')
    supervisor_processes.append(supervisor)
    supervisor.wait_for_children(['recorder', 'controller', 'plant'])

    supervisor.process.kill()  # SIGKILL: no handler of bringup runs
    supervisor.process.wait()

    assert wait_until_gone(list(supervisor.child_pids.values()), 5.0) == []
    # Each got the SIGTERM (a child of a multi-threaded parent may get it more than once:
    # the kernel sends it again at each reparenting as the parent's threads die).
    assert {name for _, name, event in read_log(log) if event == 'got SIGTERM'} == {
        'controller', 'plant', 'recorder'}


# --- causes, and text from outside --------------------------------------------------------

def script(name: str, *statements: str) -> ChildSpec:
    """Return a child running the Python `statements`, with a dsmc node's error marker."""
    return ChildSpec(name, [sys.executable, '-c', '\n'.join(statements)],
                     stop_timeout=2.0, error_marker=f'dsmc_{name}: error')


INFO_LINE = '[INFO] [1700000000.0] [dsmc_controller]: bound to the plant; all is well'
LOG_INFO = f'print({INFO_LINE!r}, file=sys.stderr, flush=True)'
STARTED = 'import os, signal, sys, time; time.sleep(0.3)'


@pytest.mark.parametrize('statements, failure, cause', [
    # kill -9: the last log line is not why it ended
    ((STARTED, LOG_INFO, 'os.kill(os.getpid(), signal.SIGKILL)'),
     'controller died before the run was over: killed by SIGKILL', None),
    # an exit after nothing but log lines: no cause at all
    ((STARTED, LOG_INFO, 'sys.exit(1)'),
     'controller exited (code 1) before the run was over', None),
    # a traceback: its last line, not the log line before it
    ((STARTED, LOG_INFO, "raise RuntimeError('the plant sent nonsense')"),
     'controller exited (code 1) before the run was over: RuntimeError: the plant sent '
     'nonsense', 'RuntimeError: the plant sent nonsense'),
    # the node's own error line wins over the log line after it
    ((STARTED, "print('dsmc_controller: error the file vanished', file=sys.stderr)", LOG_INFO,
      'sys.exit(1)'),
     'controller exited (code 1) before the run was over: dsmc_controller: error the file '
     'vanished', 'dsmc_controller: error the file vanished'),
])
def test_only_an_error_line_or_a_tracebacks_end_is_a_cause(
        statements: tuple[str, ...], failure: str, cause: str | None) -> None:
    sink, _, err = capture_sink()
    result = Supervisor([script('controller', *statements), dummy('plant', 'serve')],
                        main_child='plant', sink=sink).run()
    assert result.exit_code == 1
    assert result.failure == failure, err.getvalue()
    controller = result.statuses[0]
    assert controller.failed and controller.cause == cause
    assert 'all is well' not in result.failure
