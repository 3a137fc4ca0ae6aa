"""Tests of dsmc_bringup: pure helpers, the Supervisor with dummy children, and a real run."""
from __future__ import annotations

import argparse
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
import types

import pytest

from dsmc_ros import interface
from dsmc_ros.cli import bringup, supervisor
from dsmc_ros.cli.bringup import ProgressTracker
from dsmc_ros.cli.supervisor import ChildSpec, OutputSink, Supervisor

REPO_ROOT = Path(__file__).resolve().parent.parent
LINUX = sys.platform.startswith('linux')

# A stand-in for the nodes: `python -c DUMMY NAME BEHAVIOUR [LOG] [--ros-args ...]`. It appends
# "<CLOCK_MONOTONIC> <name> <event>" lines to LOG (one clock for all processes), so tests can
# check what happened and in which order. Once its signal handlers are in place it prints
# "dsmc_<name>: ready pid=<pid>" (for the recorder, that contains bringup's ready line).
DUMMY = textwrap.dedent('''\
    import os, signal, sys, time
    name, behaviour = sys.argv[1], sys.argv[2]
    log = sys.argv[3] if len(sys.argv) > 3 and sys.argv[3] != '--ros-args' else None

    def note(event):
        if log:
            with open(log, 'a') as stream:
                stream.write(f'{time.monotonic():.6f} {name} {event}\\n')

    def exit_on(number, frame):
        note('got ' + signal.Signals(number).name)
        sys.exit(0)

    print(f"env ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID')} "
          f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE')}",
          flush=True)
    if behaviour.startswith('exit:'):
        sys.exit(int(behaviour.split(':')[1]))
    signal.signal(signal.SIGINT, signal.SIG_IGN if behaviour.startswith('ignore') else exit_on)
    signal.signal(signal.SIGTERM, signal.SIG_IGN if behaviour == 'ignore-all' else exit_on)
    print(f'dsmc_{name}: ready pid={os.getpid()}', flush=True)
    note('ready')
    if behaviour.startswith('finish:'):  # finish:SECONDS:CODE, printing progress like the plant
        _, seconds, code = behaviour.split(':')
        for step in range(1, 4):
            time.sleep(float(seconds) / 3)
            total = float(seconds)
            print(f'dsmc_plant: progress t={step * total / 3:.4f}/{total:.4f} s '
                  f'samples_per_s=1000.0', flush=True)
        print(f'dsmc_plant: done exit={code} samples=300 wall_s={total:.3f} overruns=0',
              flush=True)
        print('some stderr output', file=sys.stderr, flush=True)
        note('finished')
        sys.exit(int(code))
    while True:
        time.sleep(0.05)
''')


def dummy(name: str, behaviour: str, log: Path | None = None,
          stop_timeout: float = 2.0, ready: bool = True) -> ChildSpec:
    command = [sys.executable, '-c', DUMMY, name, behaviour] + ([str(log)] if log else [])
    return ChildSpec(name, command, ready_line='ready' if ready else None,
                     ready_timeout=10.0, stop_timeout=stop_timeout)


def read_log(log: Path) -> list[tuple[float, str, str]]:
    if not log.exists():
        return []
    entries = []
    for line in log.read_text().splitlines():
        stamp, name, event = line.split(' ', 2)
        entries.append((float(stamp), name, event))
    return entries


def process_running(pid: int) -> bool:
    """True if `pid` exists and is not a zombie (a zombie has exited already)."""
    try:
        stat = Path(f'/proc/{pid}/stat').read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(')', 1)[1].split()[0] != 'Z'


def wait_until_gone(pids: Sequence[int], timeout: float) -> list[int]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        running = [pid for pid in pids if process_running(pid)]
        if not running:
            return []
        time.sleep(0.05)
    return [pid for pid in pids if process_running(pid)]


def capture_sink() -> tuple[OutputSink, io.StringIO, io.StringIO]:
    out, err = io.StringIO(), io.StringIO()
    return OutputSink(out, err, in_place=False), out, err


# --- pure helpers ------------------------------------------------------------------------

def test_parse_progress_line_of_the_plant() -> None:
    progress = interface.parse_progress_line(
        'dsmc_plant: progress t=1.2345/12.0000 s samples_per_s=3100.5')
    assert progress == interface.Progress(1.2345, 12.0, 3100.5)
    assert progress.fraction == pytest.approx(1.2345 / 12.0)
    assert bringup.format_progress(progress) == 't = 1.23 / 12.00 s (10 %), 3100 samples/s'
    assert interface.parse_progress_line('dsmc_plant: started') is None
    assert interface.parse_progress_line('dsmc_plant: progress t=x/12 s samples_per_s=1') is None


def test_parse_done_line_of_the_plant() -> None:
    assert interface.parse_done_line(
        'dsmc_plant: done exit=0 samples=2000 wall_s=0.812 overruns=0') == \
        interface.PlantDone(0, 2000, 0.812)
    assert interface.parse_done_line('dsmc_plant: progress t=1/2 s samples_per_s=3') is None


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


@pytest.mark.parametrize('value', ['/tmp/runs/x/bag', "/tmp/it's: # odd", '123', 'true', ''])
def test_ros_string_argument_is_read_back_by_rcl_as_that_string(value: str) -> None:
    rclpy = pytest.importorskip('rclpy')
    from rclpy.context import Context
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions
    context = Context()
    rclpy.init(args=['--ros-args', '-p', f'p:={bringup.ros_string_argument(value)}'],
               context=context, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = Node('ros_string_argument_test', context=context,
                    automatically_declare_parameters_from_overrides=True)
        try:
            assert node.get_parameter('p').value == value
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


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


def test_child_environment() -> None:
    env = bringup.child_environment({'PYTHONPATH': '/a', 'HOME': '/h'}, 47, '/src')
    assert env['ROS_DOMAIN_ID'] == '47'
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert env['PYTHONUNBUFFERED'] == '1'
    assert env['PYTHONPATH'] == f'/src{os.pathsep}/a'
    assert env['HOME'] == '/h'
    assert bringup.child_environment({}, 0)['ROS_DOMAIN_ID'] == '0'
    assert 'PYTHONPATH' not in bringup.child_environment({}, 0)


def test_new_run_directory_is_timestamped_and_unique(tmp_path: Path) -> None:
    now = time.strptime('2024-05-06 07:08:09', '%Y-%m-%d %H:%M:%S')
    assert bringup.new_run_directory(tmp_path, now) == tmp_path / '20240506_070809'
    (tmp_path / '20240506_070809').mkdir()
    assert bringup.new_run_directory(tmp_path, now) == tmp_path / '20240506_070809_1'


def test_default_params_file_is_the_paper_config() -> None:
    assert bringup.default_params_file() == REPO_ROOT / 'config' / 'paper.yaml'
    assert bringup.plant_sample_time(REPO_ROOT / 'config' / 'paper.yaml') == 0.0001


def parse(argv: list[str]) -> argparse.Namespace:
    return bringup.build_parser().parse_args(argv)


def test_plan_from_arguments(tmp_path: Path) -> None:
    plan = bringup.plan_from_arguments(
        parse(['--output', str(tmp_path / 'run'), '--duration', '0.5']),
        environ={'ROS_DOMAIN_ID': '42'})
    assert plan.domain_id == 42
    assert plan.run_directory == tmp_path / 'run'
    assert plan.bag == tmp_path / 'run' / 'bag'
    assert plan.analyze and plan.storage == 'mcap' and plan.duration == 0.5
    assert plan.params_file == REPO_ROOT / 'config' / 'paper.yaml'

    plan = bringup.plan_from_arguments(
        parse(['--output', str(tmp_path), '--no-record', '--domain-id', '7']), environ={})
    assert plan.bag is None and not plan.analyze and plan.domain_id == 7
    assert bringup.plan_from_arguments(parse(['--output', str(tmp_path / 'x')]),
                                       environ={}).domain_id == bringup.DEFAULT_DOMAIN_ID

    (tmp_path / 'taken').mkdir()
    with pytest.raises(ValueError, match='exists'):
        bringup.plan_from_arguments(parse(['--bag', str(tmp_path / 'taken')]), environ={})
    with pytest.raises(ValueError, match='not an integer'):
        bringup.plan_from_arguments(parse(['--output', str(tmp_path / 'y')]),
                                    environ={'ROS_DOMAIN_ID': 'abc'})
    with pytest.raises(ValueError, match='does not exist'):
        bringup.plan_from_arguments(parse(['--params', str(tmp_path / 'none.yaml')]), {})
    with pytest.raises(SystemExit):
        parse(['--bag', 'b', '--no-record'])


def test_build_child_specs_starts_recorder_controller_plant(tmp_path: Path) -> None:
    plan = bringup.plan_from_arguments(
        parse(['--output', str(tmp_path), '--duration', '2', '--storage', 'sqlite3']), {})
    specs, _ = bringup.build_child_specs(plan)
    assert [spec.name for spec in specs] == ['recorder', 'controller', 'plant']
    recorder, controller, plant = (list(spec.command) for spec in specs)
    params = ['--ros-args', '--params-file', str(plan.params_file)]
    assert recorder[-7:] == params + [
        '-p', f"bag_path:='{tmp_path / 'bag'}'", '-p', 'storage:=sqlite3']
    assert specs[0].ready_line == interface.RECORDER_READY_PREFIX
    # Overrides after the params file, where rcl lets them win; both wait for the recorder.
    assert controller[-5:] == params + ['-p', 'start_subscribers:=2']
    assert plant[-7:] == params + ['-p', 'start_subscribers:=2', '-p', 'duration:=2.0']

    plan = bringup.plan_from_arguments(parse(['--output', str(tmp_path), '--no-record']), {})
    specs, _ = bringup.build_child_specs(plan)
    assert [spec.name for spec in specs] == ['controller', 'plant']
    assert list(specs[1].command)[-2:] == ['-p', 'start_subscribers:=1']


def test_resolve_node_command_falls_back_to_the_module() -> None:
    command, fallback = bringup.resolve_node_command('no_such_executable_xyz', 'dsmc_ros.cli.sim')
    assert fallback
    assert command[:2] == [sys.executable, '-c']
    assert 'from dsmc_ros.cli.sim import main' in command[2]


# --- Supervisor with dummy children ------------------------------------------------------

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


# --- main() with dummy nodes and a stand-in analysis ------------------------------------

@pytest.fixture
def dummy_nodes(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make bringup start dummies instead of the node executables."""
    behaviours = {'recorder_node': ('recorder', 'serve'),
                  'controller_node': ('controller', 'serve'),
                  'plant_node': ('plant', 'finish:0.3:0')}

    def resolve(executable: str, module: str) -> tuple[list[str], bool]:
        return [sys.executable, '-c', DUMMY, *behaviours[executable]], False

    monkeypatch.setattr(bringup, 'resolve_node_command', resolve)


class FakeAnalysis:
    """A stand-in for dsmc_ros.analyze: records its argv, writes analysis/metrics.json."""

    def __init__(self, code: int) -> None:
        self.code = code
        self.calls: list[list[str]] = []

    def main(self, argv: list[str]) -> int:
        self.calls.append(list(argv))
        output = Path(argv[argv.index('--output') + 1])
        output.mkdir(parents=True)
        (output / 'metrics.json').write_text('{}')
        return self.code


def install_analysis(monkeypatch: pytest.MonkeyPatch, analysis: FakeAnalysis | None) -> None:
    module = None
    if analysis is not None:
        module = types.ModuleType('dsmc_ros.cli.analyze')
        module.main = analysis.main
    # None in sys.modules: importing it raises ModuleNotFoundError, like a missing module.
    monkeypatch.setitem(sys.modules, 'dsmc_ros.cli.analyze', module)


def test_main_runs_the_nodes_then_the_analysis(
        tmp_path: Path, dummy_nodes: None, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    analysis = FakeAnalysis(0)
    install_analysis(monkeypatch, analysis)
    run_directory = tmp_path / 'run'

    code = bringup.main(['--output', str(run_directory), '--domain-id', '53'])

    out, err = capsys.readouterr()
    assert code == 0, out + err
    assert analysis.calls == [[str(run_directory / 'bag'), '--output',
                               str(run_directory / 'analysis'), '--params',
                               str(REPO_ROOT / 'config' / 'paper.yaml')]]
    for name in ('recorder', 'controller', 'plant'):
        assert f'[{name}] env ROS_DOMAIN_ID=53 ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST' in out
    assert '[bringup] summary:' in out
    assert '[bringup]   samples     300 in 0.30 s plant wall time, 1000 samples/s' in out
    assert '[bringup]   plant       exited 0\n' in out
    assert '[bringup]   controller  exited 0 (after SIGINT)' in out
    assert '[bringup]   recorder    exited 0 (after SIGINT)' in out
    assert f'[bringup]   bag         {run_directory / "bag"}' in out
    assert f'[bringup]   analysis    {run_directory / "analysis"}' in out


@pytest.mark.parametrize('analysis, note', [
    (FakeAnalysis(2), 'dsmc_analyze exited 2'),
])
def test_main_fails_when_the_analysis_fails(
        tmp_path: Path, dummy_nodes: None, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str], analysis: FakeAnalysis | None, note: str) -> None:
    install_analysis(monkeypatch, analysis)
    code = bringup.main(['--output', str(tmp_path / 'run')])
    out, err = capsys.readouterr()
    assert code == 1, out + err
    assert f'[bringup]   analysis    {note}' in out


def test_main_without_recorder_or_analysis(
        tmp_path: Path, dummy_nodes: None, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    analysis = FakeAnalysis(0)
    install_analysis(monkeypatch, analysis)
    codes = [bringup.main(['--output', str(tmp_path / 'a'), '--no-analyze']),
             bringup.main(['--output', str(tmp_path / 'b'), '--no-record'])]
    out, err = capsys.readouterr()
    assert codes == [0, 0], out + err
    assert analysis.calls == []
    assert '[recorder]' in out.split('[bringup] summary:')[0]  # the first run records
    assert '[bringup]   bag         (not recorded)' in out


# --- Supervisor in a process of its own, stopped by signals ------------------------------

SUPERVISOR_SCRIPT = textwrap.dedent('''\
    import json, sys
    from dsmc_ros.cli.supervisor import ChildSpec, OutputSink, Supervisor
    specs = [ChildSpec(**spec) for spec in json.loads(sys.argv[1])]
    supervisor = Supervisor(specs, main_child=sys.argv[2], sink=OutputSink(in_place=False))
    with supervisor.handle_stop_signals():
        result = supervisor.run()
    print('RESULT ' + json.dumps([[s.name, s.pid, s.returncode, list(s.signals_sent)]
                                  for s in result.statuses]), flush=True)
    sys.exit(result.exit_code)
''')


class SupervisorProcess:
    """`SUPERVISOR_SCRIPT` running the given children, in a session of its own."""

    def __init__(self, specs: Sequence[ChildSpec], main_child: str) -> None:
        spec_json = json.dumps([
            {'name': s.name, 'command': list(s.command), 'ready_line': s.ready_line,
             'ready_timeout': s.ready_timeout, 'stop_timeout': s.stop_timeout}
            for s in specs])
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            [str(REPO_ROOT)] + ([os.environ['PYTHONPATH']] if 'PYTHONPATH' in os.environ
                                else [])), PYTHONUNBUFFERED='1')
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


# --- the real nodes ----------------------------------------------------------------------

def test_bringup_paper_short(tmp_path: Path, ros_env: dict[str, str],
                             fresh_domain_id: int) -> None:
    """The paper scenario for 0.2 s with the real nodes: exit 0, a bag, the analysis."""
    env = dict(ros_env, PYTHONPATH=os.pathsep.join(
        [str(REPO_ROOT)] + ([ros_env['PYTHONPATH']] if ros_env.get('PYTHONPATH') else [])))
    command = [sys.executable, '-m', 'dsmc_ros.cli.bringup', '--duration', '0.2',
               '--domain-id', str(fresh_domain_id), '--output', 'tmp']
    process = subprocess.Popen(command, cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
    try:
        output, _ = process.communicate(timeout=180)
    finally:
        if process.poll() is None:
            process.send_signal(signal.SIGTERM)  # bringup stops its children
            try:
                process.communicate(timeout=30)
            except subprocess.TimeoutExpired:
                process.kill()
                process.communicate()
    assert process.returncode == 0, output
    bag = tmp_path / 'tmp' / 'bag'
    assert bag.is_dir(), output
    assert (bag / 'metadata.yaml').is_file(), output
    assert '[bringup] summary:' in output
    assert 'plant       exited 0' in output
    assert (tmp_path / 'tmp' / 'analysis' / 'metrics.json').is_file(), output
