"""One stop signal to dsmc_bringup at any moment: the documented stop (no ROS: dummy children).

Every child still running gets SIGINT first, the recorder closes its bag, bringup exits
128 + N and its last line says what was left; the analysis, which runs in bringup's process, is
interrupted and its partial folder removed. The dummies (test/harness/dummy_children.py) log
the signals they get; the dummy recorder writes a real bag and closes it only on SIGINT or
SIGTERM, so a SIGKILL shows as a bag without metadata.yaml.
"""
from __future__ import annotations

from collections.abc import Callable, Iterator
import io
import os
from pathlib import Path
import queue
import random
import re
import signal
import subprocess
import sys
import textwrap
import threading
import time

from dsmc_ros import bag
from dsmc_ros.cli import bringup
from dsmc_ros.cli.child_process import ChildProcess
from dsmc_ros.cli.stop_signals import StopRequested, StopSignals
from dsmc_ros.cli.supervisor import OutputSink, Supervisor
from harness.dummy_children import DUMMY, dummy, read_log
from harness.paths import ROOT
from harness.processes import process_running
import pytest

ANALYSIS_FILES = ('trajectory.csv', 'figure2.png', 'metrics.json')
READY_PID = re.compile(r'^\[\w+\] dsmc_\w+: ready pid=(\d+)$', re.MULTILINE)
"""A dummy's ready line, as bringup forwards it."""


# --- StopSignals -------------------------------------------------------------------------

def test_stop_signals_record_forward_and_raise_once() -> None:
    stops = StopSignals((signal.SIGUSR1, signal.SIGUSR2))
    forwarded: list[int] = []
    previous = signal.getsignal(signal.SIGUSR1)
    with stops.installed():
        os.kill(os.getpid(), signal.SIGUSR1)  # before anyone listens: replayed to a listener
        stops.forward(forwarded.append)
        assert stops.received == forwarded == [signal.SIGUSR1]
        with pytest.raises(StopRequested) as raised:  # one that came before: at once
            with stops.raising():
                pytest.fail('the block must not run')
        assert raised.value.signal_number == signal.SIGUSR1
        with stops.raising():  # raised once only: later signals are recorded, no more
            os.kill(os.getpid(), signal.SIGUSR2)
        assert stops.received == forwarded == [signal.SIGUSR1, signal.SIGUSR2]
        assert stops.first == signal.SIGUSR1
    assert signal.getsignal(signal.SIGUSR1) == previous  # restored


def test_the_first_stop_signal_interrupts_the_work_inside_raising() -> None:
    stops = StopSignals((signal.SIGUSR1,))
    done = []
    with stops.installed(), pytest.raises(StopRequested):
        with stops.raising():
            os.kill(os.getpid(), signal.SIGUSR1)
            for _ in range(1000):  # the handler runs between two bytecodes of this loop
                time.sleep(0.001)
            done.append(True)
    assert not done and stops.received == [signal.SIGUSR1]


# --- the supervisor: a request while the children are stopped already -------------------

def test_one_stop_while_the_children_are_being_stopped_is_the_first_not_a_second(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The race of issue 21: a SIGINT just after the plant's exit, as stopping begins.

    It was counted as a second signal (the requests since stopping began), so the controller
    and the recorder were SIGKILLed without a SIGINT, the bag left unclosed.
    """
    log = tmp_path / 'log'
    sink = OutputSink(io.StringIO(), io.StringIO(), in_place=False)
    supervisor = Supervisor([dummy('recorder', 'serve', log), dummy('controller', 'serve', log),
                             dummy('plant', 'finish:0.2:0', log)], main_child='plant', sink=sink)
    stop = ChildProcess.stop

    def stop_request_then_stop(child: ChildProcess, hurry: Callable[[], bool]) -> None:
        if child.name == 'plant':  # stopping has begun: the plant has exited, first in line
            supervisor.request_stop(signal.SIGINT)  # as the handler would, in this moment
        stop(child, hurry)

    monkeypatch.setattr(ChildProcess, 'stop', stop_request_then_stop)
    result = supervisor.run()

    assert result.completed and result.interrupted_by == signal.SIGINT
    assert result.exit_code == 128 + signal.SIGINT
    statuses = {status.name: status for status in result.statuses}
    for name in ('controller', 'recorder'):
        assert statuses[name].signals_sent == (signal.SIGINT,), statuses[name]
        assert statuses[name].returncode == 0
    assert [(name, event) for _, name, event in read_log(log) if event.startswith('got')] == [
        ('controller', 'got SIGINT'), ('recorder', 'got SIGINT')]


# --- dsmc_bringup in this process, stopped at chosen moments ------------------------------

@pytest.fixture
def dummy_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Make bringup start dummies (the recorder writes a bag); return their log file."""
    log = tmp_path / 'log'
    behaviours = {'recorder_node': ('recorder', 'record'),
                  'controller_node': ('controller', 'serve'),
                  'plant_node': ('plant', 'finish:0.3:0')}

    def resolve(executable: str, module: str) -> tuple[list[str], bool]:
        return [sys.executable, '-c', DUMMY, *behaviours[executable], str(log)], False

    monkeypatch.setattr(bringup, 'resolve_node_command', resolve)
    return log


def install_analysis(monkeypatch: pytest.MonkeyPatch, main) -> None:
    module = type(sys)('dsmc_ros.cli.analyze')
    module.main = main
    monkeypatch.setitem(sys.modules, 'dsmc_ros.cli.analyze', module)


def last_line(err: str) -> str:
    return err.strip().splitlines()[-1]


def test_sigterm_during_the_analysis_removes_it_and_exits_143(
        tmp_path: Path, dummy_run: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    def analysis_stopped_half_way(argv: list[str]) -> int:
        output = Path(argv[argv.index('--output') + 1])
        output.mkdir(parents=True)
        (output / 'trajectory.csv').write_text('t\n')
        os.kill(os.getpid(), signal.SIGTERM)  # arrives here, half way
        for _ in range(1000):
            time.sleep(0.001)
        (output / 'metrics.json').write_text('{}')
        return 0

    install_analysis(monkeypatch, analysis_stopped_half_way)
    run = tmp_path / 'run'
    code = bringup.main(['--output', str(run)])
    out, err = capsys.readouterr()

    assert code == 128 + signal.SIGTERM, out + err
    assert last_line(err) == (
        f'dsmc_bringup: stopped by SIGTERM during the analysis: the bag {run / "bag"} is '
        f'closed; the partial analysis {run / "analysis"} was removed; later: dsmc_analyze '
        f'{run / "bag"} --output {run / "analysis"} --key-file {run / "run.key"}')
    assert not (run / 'analysis').exists()
    assert 'Traceback' not in err and 'error:' not in err
    assert '[bringup]   stopped by  SIGTERM' in out
    assert bag.message_counts(run / 'bag')['/chatter'] > 0  # closed and readable
    assert [event for _, name, event in read_log(dummy_run) if name == 'recorder'][-2:] == [
        'got SIGINT', 'closed']


def test_a_signal_before_any_node_starts_stops_at_once(
        tmp_path: Path, dummy_run: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    check_inputs = bringup.check_inputs

    def interrupted_check(*args: object) -> None:
        os.kill(os.getpid(), signal.SIGINT)
        check_inputs(*args)

    monkeypatch.setattr(bringup, 'check_inputs', interrupted_check)
    code = bringup.main(['--output', str(tmp_path / 'run')])
    _, err = capsys.readouterr()
    assert code == 128 + signal.SIGINT
    assert last_line(err) == ('dsmc_bringup: stopped by SIGINT before any node was started: '
                              'nothing was run')
    assert not dummy_run.exists() and not (tmp_path / 'run').exists()


# --- dsmc_bringup as a process, one signal at random moments ------------------------------

BRINGUP_WITH_DUMMIES = textwrap.dedent("""\
    import sys, time, types
    from pathlib import Path
    from dsmc_ros.cli import bringup
    DUMMY, log = sys.argv[1], sys.argv[2]
    behaviours = {'recorder_node': ('recorder', 'record'),
                  'controller_node': ('controller', 'serve'),
                  'plant_node': ('plant', 'finish:0.6:0')}
    bringup.resolve_node_command = lambda executable, module: (
        [sys.executable, '-c', DUMMY, *behaviours[executable], log], False)

    def slow_analysis(argv):  # writes its three files 0.3 s apart
        output = Path(argv[argv.index('--output') + 1])
        output.mkdir(parents=True)
        for name in ('trajectory.csv', 'figure2.png', 'metrics.json'):
            time.sleep(0.3)
            (output / name).write_text('x')
        return 0

    module = types.ModuleType('dsmc_ros.cli.analyze')
    module.main = slow_analysis
    sys.modules['dsmc_ros.cli.analyze'] = module
    sys.exit(bringup.main(sys.argv[3:]))
""")


class BringupWithDummies:
    """BRINGUP_WITH_DUMMIES in a session of its own, its output read by a thread."""

    def __init__(self, run: Path, log: Path) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED='1', PYTHONPATH=os.pathsep.join(
            [str(ROOT)] + ([os.environ['PYTHONPATH']] if 'PYTHONPATH' in os.environ else [])))
        self.process = subprocess.Popen(
            [sys.executable, '-c', BRINGUP_WITH_DUMMIES, DUMMY, str(log), '--output', str(run)],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, start_new_session=True)
        self.lines: list[str] = []
        self._queue: queue.Queue[str | None] = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.process.stdout is not None
        for raw in iter(self.process.stdout.readline, b''):
            self._queue.put(raw.decode(errors='replace'))
        self._queue.put(None)

    def wait_for(self, text: str, timeout: float = 30.0) -> bool:
        """Collect lines until one contains `text`; False at the end or after `timeout`."""
        deadline = time.monotonic() + timeout
        while any(text in line for line in self.lines) is False:
            try:
                line = self._queue.get(timeout=max(deadline - time.monotonic(), 0.0))
            except queue.Empty:
                return False
            if line is None:
                self._queue.put(None)
                return False
            self.lines.append(line)
        return True

    def wait_for_event(self, log: Path, event: tuple[str, str], timeout: float = 30.0) -> bool:
        """Wait until a dummy has logged `event` (name, event); False after `timeout`."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if event in [(name, what) for _, name, what in read_log(log)]:
                return True
            time.sleep(0.002)
        return False

    def finish(self, timeout: float = 30.0) -> int:
        code = self.process.wait(timeout)
        self.wait_for('\0', timeout=5.0)  # read to the end
        return code

    def close(self) -> None:
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGKILL)
        self.process.wait()
        self._reader.join(timeout=5.0)


@pytest.fixture
def bringups() -> Iterator[list[BringupWithDummies]]:
    started: list[BringupWithDummies] = []
    try:
        yield started
    finally:
        for process in started:
            process.close()


START, PLANT_DONE, STOPPING, ANALYSIS = ('[bringup] ROS_DOMAIN_ID', '[plant] dsmc_plant: done',
                                         'controller got SIGINT', '[bringup] analyzing')
"""What a try waits for before its delay: bringup's first line, the plant's last line, the
controller's SIGINT (bringup saw the plant's exit and is stopping the others: the moment of
the race), the analysis."""


def moments(seed: int = 21) -> list[tuple[str, float, int]]:
    """Return (after what, delay [s], signal) for each try, seeded: reproducible."""
    chosen = random.Random(seed)
    tries = [(START, chosen.uniform(0.0, 2.5)) for _ in range(4)]
    tries += [(PLANT_DONE, chosen.uniform(0.0, 0.05)) for _ in range(2)]
    tries += [(STOPPING, chosen.uniform(0.0, 0.02)) for _ in range(3)]
    tries += [(ANALYSIS, chosen.uniform(0.0, 0.6)) for _ in range(3)]
    return [(after, delay, (signal.SIGINT, signal.SIGTERM)[index % 2])
            for index, (after, delay) in enumerate(tries)]


def test_one_signal_at_random_moments_gives_the_documented_stop(
        tmp_path: Path, bringups: list[BringupWithDummies]) -> None:
    """12 tries: 4 anywhere, 5 around the plant's exit, 3 in the analysis; SIGINT, SIGTERM."""
    stopped = 0
    for index, (after, delay, number) in enumerate(moments()):
        run, log = tmp_path / f'run{index}', tmp_path / f'log{index}'
        process = BringupWithDummies(run, log)
        bringups.append(process)
        if after == STOPPING:
            assert process.wait_for_event(log, ('controller', 'got SIGINT')), log.read_text()
        else:
            assert process.wait_for(after), ''.join(process.lines)
        time.sleep(delay)
        process.process.send_signal(number)
        code = process.finish()
        output = ''.join(process.lines)
        where = f'try {index}: {signal.Signals(number).name} {delay:.3f} s after {after!r}\n'
        assert 'Traceback' not in output and 'error:' not in output, where + output
        events = read_log(log)
        pids = [int(pid) for pid in READY_PID.findall(output)]
        assert not [pid for pid in pids if process_running(pid)], where + output
        if code == 0:  # the signal came after the run had ended: a complete run
            assert after == START, where + output
            assert all((run / 'analysis' / name).is_file() for name in ANALYSIS_FILES)
            continue
        stopped += 1
        name = signal.Signals(number).name
        assert code == 128 + number, where + output
        final = [line for line in output.splitlines() if line.startswith('dsmc_bringup: ')]
        assert final[-1].startswith(f'dsmc_bringup: stopped by {name} '), where + output
        # every child that was started got SIGINT first (unless it had finished), no SIGKILL
        for child in {child for _, child, event in events if event == 'ready'}:
            own = [event for _, who, event in events if who == child]
            got = [event for event in own if event.startswith('got')]
            assert got[:1] == ['got SIGINT'] or 'finished' in own, where + output
        assert 'SIGKILL' not in output, where + output
        if any(child == 'recorder' and event == 'ready' for _, child, event in events):
            assert ('recorder', 'closed') in [(who, event) for _, who, event in events]
            assert f'the bag {run / "bag"} is closed' in final[-1], where + output
            # closed (metadata.yaml: message_counts raises for a bag that was not) and readable
            # to its end (a recorder stopped as soon as it was ready may have written nothing)
            counts = bag.message_counts(run / 'bag')
            assert len(bag.read_raw(run / 'bag').get('/chatter', [])) == counts['/chatter']
        analysis = run / 'analysis'
        if 'the analysis' in final[-1] and 'is complete' in final[-1]:
            assert all((analysis / name).is_file() for name in ANALYSIS_FILES), where + output
        else:
            assert not analysis.exists(), where + output
        if after != START:
            assert f'the bag {run / "bag"} is closed' in final[-1], where + output
        if after == STOPPING:
            assert ' after the plant had finished: ' in final[-1], where + output
        if after == ANALYSIS:
            assert ' during the analysis: ' in final[-1], where + output
    assert stopped >= 10
