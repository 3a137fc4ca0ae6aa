"""dsmc_bringup: the run plan, the child commands, and main() with dummy nodes (no ROS)."""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import sys
import time
import types

from dsmc_ros import interface
from dsmc_ros.cli import bringup
from dsmc_ros.cli.run_report import where_to_look
from dsmc_ros.runkey import read_key_file
from harness.dummy_children import DUMMY
from harness.paths import PAPER, REALTIME
import pytest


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
    assert bringup.default_params_file() == PAPER
    assert bringup.plant_sample_time(PAPER) == 0.0001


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
    assert plan.params_file == PAPER

    plan = bringup.plan_from_arguments(
        parse(['--output', str(tmp_path / 'r'), '--no-record', '--domain-id', '7']), environ={})
    assert plan.bag is None and not plan.analyze and plan.domain_id == 7
    assert bringup.plan_from_arguments(parse(['--output', str(tmp_path / 'x')]),
                                       environ={}).domain_id == bringup.DEFAULT_DOMAIN_ID

    (tmp_path / 'taken').mkdir()
    with pytest.raises(ValueError, match='exists'):
        bringup.plan_from_arguments(parse(['--bag', str(tmp_path / 'taken'), '--output',
                                           str(tmp_path / 'z')]), environ={})
    with pytest.raises(ValueError, match=f'output folder {tmp_path} exists; choose another '
                       '--output, or give --overwrite'):
        bringup.plan_from_arguments(parse(['--output', str(tmp_path)]), environ={})
    with pytest.raises(ValueError, match='--overwrite needs --output'):
        bringup.plan_from_arguments(parse(['--overwrite']), environ={})
    with pytest.raises(ValueError, match='not an integer'):
        bringup.plan_from_arguments(parse(['--output', str(tmp_path / 'y')]),
                                    environ={'ROS_DOMAIN_ID': 'abc'})
    with pytest.raises(ValueError, match='does not exist'):
        bringup.plan_from_arguments(parse(['--params', str(tmp_path / 'none.yaml')]), {})
    with pytest.raises(SystemExit):
        parse(['--bag', 'b', '--no-record'])


def test_build_child_specs_starts_recorder_controller_plant(tmp_path: Path) -> None:
    plan = bringup.plan_from_arguments(
        parse(['--output', str(tmp_path / 'r'), '--duration', '2', '--storage', 'sqlite3']), {})
    specs, _ = bringup.build_child_specs(plan)
    assert [spec.name for spec in specs] == ['recorder', 'controller', 'plant']
    recorder, controller, plant = (list(spec.command) for spec in specs)
    # every child gets the run's key (bringup writes it into the run folder before they start)
    params = ['--ros-args', '--params-file', str(plan.params_file),
              '-p', f"key_file:='{tmp_path / 'r' / 'run.key'}'"]
    assert recorder[-9:] == params + [
        '-p', f"bag_path:='{tmp_path / 'r' / 'bag'}'", '-p', 'storage:=sqlite3']
    # Each node's command line passes the check that node makes of it.
    bringup.check_inputs(plan, specs)
    assert specs[0].ready_line == interface.RECORDER_READY_PREFIX
    # Overrides after the params file, where rcl lets them win; both wait for the recorder.
    assert controller[-9:] == params + ['-p', 'start_subscribers:=2',
                                        '-p', 'start_recorder:=dsmc_recorder']
    assert plant[-11:] == params + ['-p', 'start_subscribers:=2', '-p',
                                    'start_recorder:=dsmc_recorder', '-p', 'duration:=2.0']

    plan = bringup.plan_from_arguments(
        parse(['--output', str(tmp_path / 's'), '--no-record']), {})
    specs, _ = bringup.build_child_specs(plan)
    assert [spec.name for spec in specs] == ['controller', 'plant']
    assert list(specs[1].command)[-2:] == ['-p', 'start_subscribers:=1']
    assert 'start_recorder' not in ' '.join(specs[0].command)  # no recorder to wait for


def test_a_realtime_plant_gets_a_best_effort_recorder_and_short_writer_histories(
        tmp_path: Path) -> None:
    """Beside a realtime plant the children get their realtime overrides.

    The recorder reliable false, plant and controller publish_history 10, each unless the
    params file sets it; a lockstep file gets none of these.
    """
    lines = REALTIME.read_text().splitlines()
    unset = tmp_path / 'realtime_unset.yaml'
    unset.write_text('\n'.join(line for line in lines if 'publish_history' not in line
                               and 'shared_memory' not in line) + '\n')
    plan = bringup.plan_from_arguments(parse(['--params', str(unset), '--output',
                                              str(tmp_path / 'a')]), {})
    specs, _ = bringup.build_child_specs(plan)
    bringup.check_inputs(plan, specs)
    commands = {spec.name: ' '.join(spec.command) for spec in specs}
    assert '-p reliable:=false' in commands['recorder']
    for name in ('controller', 'plant'):
        assert commands[name].count('-p publish_history:=10') == 1
        assert commands[name].count('-p shared_memory:=false') == 1
    # the file's own values win (realtime.yaml sets both itself)
    plan = bringup.plan_from_arguments(parse(['--params', str(REALTIME), '--output',
                                              str(tmp_path / 'b')]), {})
    specs, _ = bringup.build_child_specs(plan)
    assert all('publish_history:=' not in ' '.join(spec.command)
               and 'shared_memory:=' not in ' '.join(spec.command) for spec in specs)
    plan = bringup.plan_from_arguments(parse(['--output', str(tmp_path / 'c')]), {})
    specs, _ = bringup.build_child_specs(plan)
    assert all('publish_history:=' not in ' '.join(spec.command)
               and 'shared_memory:=' not in ' '.join(spec.command)
               and 'reliable:=' not in ' '.join(spec.command) for spec in specs)


def test_recorder_topics_that_leave_out_a_start_gate_topic_are_refused_before_anything_starts(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A recorder that does not record effort_controller/commands: the loop would never start.

    The controller waits for the recorder to subscribe to each of its answer topics (and the
    plant to each of its state topics), so bringup names what is missing and exits 2 instead.
    Without a recorder (--no-record) the same file runs.
    """
    topics = [topic.name for topic in interface.LOOP_TOPICS
              if topic is not interface.EFFORT_COMMANDS]
    params = tmp_path / 'no_effort.yaml'
    params.write_text(PAPER.read_text() + '\ndsmc_recorder:\n  ros__parameters:\n    topics: ['
                      + ', '.join(f"'{name}'" for name in topics) + ']\n')
    plan = bringup.plan_from_arguments(parse(['--params', str(params), '--output',
                                              str(tmp_path / 'r')]), {})
    with pytest.raises(bringup.ConfigError, match=r'dsmc_recorder\.topics leaves out '
                       r'effort_controller/commands: '):
        bringup.check_inputs(plan, bringup.build_child_specs(plan)[0])
    assert bringup.main(['--params', str(params), '--output', str(tmp_path / 'r')]) == 2
    assert 'leaves out effort_controller/commands' in capsys.readouterr().err
    assert not (tmp_path / 'r').exists()  # nothing created
    plan = bringup.plan_from_arguments(parse(['--params', str(params), '--output',
                                              str(tmp_path / 's'), '--no-record']), {})
    bringup.check_inputs(plan, bringup.build_child_specs(plan)[0])
    # every loop topic, each written with a leading slash, passes
    params.write_text(PAPER.read_text() + '\ndsmc_recorder:\n  ros__parameters:\n    topics: ['
                      + ', '.join(f"'/{topic.name.lstrip('/')}'" for topic in
                                  interface.LOOP_TOPICS) + ']\n')
    plan = bringup.plan_from_arguments(parse(['--params', str(params), '--output',
                                              str(tmp_path / 't')]), {})
    bringup.check_inputs(plan, bringup.build_child_specs(plan)[0])


def test_resolve_node_command_falls_back_to_the_module() -> None:
    command, fallback = bringup.resolve_node_command('no_such_executable_xyz', 'dsmc_ros.cli.sim')
    assert fallback
    assert command[:2] == [sys.executable, '-c']
    assert 'from dsmc_ros.cli.sim import main' in command[2]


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
                               str(PAPER), '--key-file', str(run_directory / 'run.key')]]
    # the run's key: made before the children started, readable by its user only
    assert (run_directory / 'run.key').stat().st_mode & 0o777 == 0o600
    assert len(read_key_file(run_directory / 'run.key')) == 32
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


def test_control_characters_from_children_are_shown_escaped(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    """A forged presence host (ESC, BEL) that reaches a child's error line, and its output."""
    forged = ('dsmc_controller: error another node named /dsmc_controller is running (pid 4242 '
              'on host \x1b]0;owned\x07robot-7\x1b[2J)')
    behaviours = {'recorder_node': ('recorder', 'serve'),
                  'controller_node': ('controller', f'die:0.3:5:{forged}'),
                  'plant_node': ('plant', 'serve')}
    monkeypatch.setattr(bringup, 'resolve_node_command', lambda executable, module: (
        [sys.executable, '-c', DUMMY, *behaviours[executable]], False))
    assert bringup.main(['--output', str(tmp_path / 'run'), '--no-analyze']) == 1
    out, err = capsys.readouterr()
    assert '\x1b' not in out + err and '\x07' not in out + err
    escaped = forged.replace('\x1b', '\\x1b').replace('\x07', '\\x07')
    assert f'[controller] {escaped}' in err
    assert (f'dsmc_bringup: error: controller exited (code 5) before the run was over: '
            f'{escaped}') in err.splitlines()


def test_the_summary_ends_with_the_viewer_bag_the_report_and_the_animation(
        tmp_path: Path) -> None:
    plan = types.SimpleNamespace(bag=tmp_path / 'bag')
    analysis = tmp_path / 'analysis'
    assert where_to_look(plan, analysis) == []  # nothing written (yet)
    (tmp_path / 'bag_viewer').mkdir()
    (tmp_path / 'bag_viewer' / 'metadata.yaml').write_text('')
    analysis.mkdir()
    (analysis / 'report.html').write_text('')
    assert where_to_look(plan, analysis) == [
        f'  viewer bag  {tmp_path / "bag_viewer"} (Foxglove, RViz: docs/visualisation.md)',
        f'  report      {analysis / "report.html"}']
    (analysis / 'animation.gif').write_bytes(b'')
    assert where_to_look(plan, analysis)[-1] == f'  animation   {analysis / "animation.gif"}'
    assert where_to_look(types.SimpleNamespace(bag=None), None) == []
