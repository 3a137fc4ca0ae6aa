"""`dsmc_bringup`: run the plant, the controller and the recorder as processes, then analyze.

    dsmc_bringup [--params FILE] [--duration SECONDS] [--domain-id N]
                 [--bag DIR | --no-record] [--storage mcap|sqlite3] [--no-analyze]
                 [--output DIR [--overwrite]]

Before it starts anything it checks its input, and refuses with one line
(``dsmc_bringup: error: ...``): the params file with the loader of dsmc_sim (`load_scenario`:
the same message for the same file) and each node's command line as that node checks it
(`check_node_arguments`); an --output folder that exists (unless --overwrite: then the bag and
analysis/ of the earlier run in it are deleted first, and only those); an output folder that
cannot be written (read-only, full).

Starts the same executables `ros2 run dsmc_ros ...` starts, each with
``--ros-args --params-file FILE``: the recorder first (and waits for its ``dsmc_recorder: ready``
line), then the controller, then the plant. Their output is forwarded with a ``[name]`` prefix;
the plant's progress lines become one progress display. When the plant exits (it does at the
end of the simulated duration), the controller and then the recorder are stopped: SIGINT,
then SIGTERM, then SIGKILL, each after `--stop-timeout` seconds. Ctrl-C, SIGTERM and SIGHUP
stop the run the same way, plant first and recorder last so the bag holds everything up to
the stop; a second signal skips the waiting. Afterwards the bag is analyzed
(`dsmc_analyze`) into DIR/analysis, and a summary is printed.

Process handling (own sessions, PR_SET_PDEATHSIG, no zombies): dsmc_ros.cli.supervisor. A
child that fails is reported with the cause it printed last (``dsmc_recorder: error No space
left on device``), in the failure line and in the summary.

Exit code: 0 when the plant completed and every child exited cleanly (0, or by the stop signal
bringup sent); 1 when a child failed (non-zero exit, death by another signal, exit before it
was stopped), the analysis failed, or the output folder cannot be written; 2 for bad arguments,
a bad params file or an --output that exists (nothing was started); 128 + N when stopped by
signal N.

No rclpy here: the children do the ROS part.
"""
from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
import importlib
import json
import os
from pathlib import Path
import shlex
import shutil
import signal
import sys
import time
from typing import Final

from .common import (
    EXIT_FAILED, EXIT_USAGE, OutputError, print_error, writable_folder)
from .run_report import bag_shortfall, timing_lines
from .supervisor import (
    ChildSpec, DEFAULT_READY_TIMEOUT, DEFAULT_STOP_TIMEOUT, OutputSink, RunResult, signal_name,
    Supervisor)
from ..interface import (
    CONTROLLER_EXECUTABLE, CONTROLLER_NODE, ControllerDone, PACKAGE,
    parse_controller_done_line, parse_done_line, parse_progress_line, parse_recorded_line,
    PLANT_EXECUTABLE, PLANT_NODE, PlantDone, Progress, RecordedTopic, RECORDER_EXECUTABLE,
    RECORDER_NODE, RECORDER_READY_PREFIX)
from ..params import (
    check_node_arguments, ConfigError, load_params_file, load_scenario, SPECS)

PACKAGE_NAME: Final = PACKAGE
PROG: Final = 'dsmc_bringup'
DEFAULT_DOMAIN_ID: Final = 0
DEFAULT_STORAGE: Final = 'mcap'
#: The node each child runs.
CHILD_NODES: Final = {'recorder': RECORDER_NODE, 'controller': CONTROLLER_NODE,
                      'plant': PLANT_NODE}
#: What a bag folder of an earlier run may hold (--overwrite deletes only such a folder).
BAG_FILE_PATTERNS: Final = ('metadata.yaml', 'metadata.yaml.tmp', '*.mcap', '*.db3',
                            '*.db3-journal', '*.db3-wal', '*.db3-shm', '.dsmc_repair')
#: What an analysis folder of an earlier run may hold.
ANALYSIS_FILES: Final = ('trajectory.csv', 'metrics.json', 'figure2.png', '.dsmc_write_probe')


def format_progress(progress: Progress) -> str:
    """Return e.g. ``t = 1.20 / 12.00 s (10 %), 3100 samples/s``."""
    return (f't = {progress.time:.2f} / {progress.total:.2f} s '
            f'({100.0 * progress.fraction:.0f} %), {progress.samples_per_second:.0f} samples/s')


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
    candidates = [Path(__file__).resolve().parents[2] / 'config' / 'paper.yaml']
    share = _ament_share_directory()
    if share is not None:
        candidates.append(share / 'config' / 'paper.yaml')
    candidates.append(Path(sys.prefix) / 'share' / PACKAGE_NAME / 'config' / 'paper.yaml')
    return next((path for path in candidates if path.is_file()), None)


def plant_sample_time(params_file: Path) -> float | None:
    """Return dsmc_plant's sample_time in a params file (the loader's reading), or None."""
    try:
        value = load_params_file(params_file)[PLANT_NODE].get('sample_time')
    except ConfigError:
        return None
    if isinstance(value, (int, float)) and not isinstance(value, bool) and value > 0:
        return float(value)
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


# --- the dsmc run ------------------------------------------------------------------------

class ProgressTracker:
    """Turn the plant's progress lines into the status line; keep the children's final reports.

    The plant's final line, the controller's and the recorder's one line per recorded topic
    (dsmc_ros.interface) are kept for the run's summary and the bag's completeness check.
    """

    def __init__(self, sink: OutputSink, plant_name: str = 'plant') -> None:
        """Show progress of the child named `plant_name` on `sink`."""
        self._sink = sink
        self._plant_name = plant_name
        self.last: Progress | None = None
        self.done: PlantDone | None = None
        self.controller_done: ControllerDone | None = None
        self.recorded: dict[str, RecordedTopic] = {}

    def handle_line(self, name: str, stream: str, line: str) -> bool:
        """LineHandler: consume progress and recorded-topic lines, forward everything else."""
        if name == 'controller':
            self.controller_done = parse_controller_done_line(line) or self.controller_done
            return False
        if name == 'recorder':
            recorded = parse_recorded_line(line)
            if recorded is not None:
                self.recorded[recorded.topic] = recorded
                return True
            return False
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
    overwrite: bool = False


def recorder_reliability(params_file: Path) -> list[str]:
    """Return the recorder's `reliable` override: best effort for a realtime plant.

    A reliable writer resends what a stalled recorder missed, from the loop's own processes,
    which makes a realtime plant miss its deadlines; lockstep keeps the recorder reliable (a
    slow recorder slows the loop and loses nothing). A value the params file sets wins.
    """
    try:
        nodes = load_params_file(params_file)
    except ConfigError:
        return []
    if 'reliable' in nodes.get(RECORDER_NODE, {}):
        return []
    realtime = nodes.get(PLANT_NODE, {}).get('mode') == 'realtime'
    return ['-p', 'reliable:=false'] if realtime else []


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
            command(RECORDER_EXECUTABLE, 'dsmc_ros.nodes.recorder') + params + [
                '-p', f'bag_path:={ros_string_argument(str(plan.bag))}',
                '-p', f'storage:={plan.storage}'] + recorder_reliability(plan.params_file),
            ready_line=RECORDER_READY_PREFIX, ready_timeout=plan.ready_timeout,
            stop_timeout=plan.stop_timeout, error_marker=f'{RECORDER_NODE}: error'))
    # -p after --params-file: rcl lets the later assignment win. The plant waits for this
    # many joint_states subscribers (controller, recorder) before its first sample, and the
    # controller for this many command subscribers (plant, recorder) before its first answer,
    # so the recorder sees the run from sample 0.
    subscribers = ['-p', f'start_subscribers:={2 if plan.bag is not None else 1}']
    specs.append(ChildSpec(
        'controller',
        command(CONTROLLER_EXECUTABLE, 'dsmc_ros.nodes.controller') + params + subscribers,
        stop_timeout=plan.stop_timeout, error_marker=f'{CONTROLLER_NODE}: error'))
    plant_overrides = list(subscribers)
    if plan.duration is not None:
        plant_overrides += ['-p', f'duration:={float(plan.duration)!r}']
    specs.append(ChildSpec(
        'plant', command(PLANT_EXECUTABLE, 'dsmc_ros.nodes.plant') + params + plant_overrides,
        stop_timeout=plan.stop_timeout, error_marker=f'{PLANT_NODE}: error'))
    return specs, needs_python_path


def check_inputs(plan: RunPlan, specs: Sequence[ChildSpec]) -> None:
    """Check the params file as dsmc_sim does, and each child's command line as its node does.

    Raises:
        ConfigError: One line: the loader's message (the one dsmc_sim and the node give).
    """
    load_scenario(plan.params_file)
    for spec in specs:
        check_node_arguments(spec.command, CHILD_NODES[spec.name])


def _only_holds(folder: Path, patterns: Sequence[str]) -> bool:
    """Return True if every entry of `folder` matches one of `patterns`."""
    return all(any(entry.match(pattern) for pattern in patterns) for entry in folder.iterdir())


def prepare_output(plan: RunPlan) -> None:
    """Create the run folder (with --overwrite: delete the earlier bag and analysis) and check it.

    Raises:
        OutputError: A folder cannot be created or written (one line: the path and why).
    """
    try:
        if plan.overwrite:
            for old in (plan.bag, plan.run_directory / 'analysis'):
                if old is not None and old.is_dir():
                    shutil.rmtree(old)
    except OSError as error:
        raise OutputError(f'cannot delete the earlier run: {error.filename or old}: '
                          f'{error.strerror}') from None
    writable_folder(plan.run_directory)
    if plan.bag is not None:
        writable_folder(plan.bag.parent)


def run_analysis(bag: Path, output: Path, params: Path | None = None) -> tuple[int, str]:
    """Call dsmc_ros.analyze.main([bag, '--output', output, '--params', params]).

    Returns (exit code, note). The params file fills in what the bag may lack (the nodes'
    parameter declarations happen before the recorder has discovered them).
    """
    analyze = importlib.import_module(f'{PACKAGE_NAME}.cli.analyze')  # lazily: matplotlib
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
        from ..results.outputs import summary_lines as metric_lines
        return metric_lines(metrics)
    except (ImportError, KeyError, TypeError, ValueError, AttributeError):
        return [f'  metrics: {path}']


def summary_lines(plan: RunPlan, result: RunResult, tracker: ProgressTracker,
                  analysis: Path | None, analysis_note: str,
                  shortfall: Sequence[str] = ()) -> list[str]:
    """Return the lines of the summary printed at the end of a run."""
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
        cause = f'; last error: {status.cause}' if status.cause else ''
        lines.append(f'  {status.name:<11} {mark}{status.description}{cause}')
    if result.failure:
        lines.append(f'  failure     {result.failure}')
    if result.interrupted_by is not None:
        lines.append(f'  stopped by  {signal_name(result.interrupted_by)}')
    lines.extend(timing_lines(done))
    lines.append(f'  bag         {plan.bag if plan.bag is not None else "(not recorded)"}')
    if plan.bag is not None and tracker.recorded:
        messages = sum(report.messages for report in tracker.recorded.values())
        state = ('INCOMPLETE: ' + '; '.join(shortfall)) if shortfall else (
            'every sample the plant published and the controller answered')
        lines.append(f'  recorded    {messages:,} messages; {state}')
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
    source_root = str(Path(__file__).resolve().parents[2]) if needs_python_path else None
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
            later = f'dsmc_analyze {plan.bag} --output {plan.run_directory / "analysis"}'
            if plan.bag.is_dir() and not (plan.bag / 'metadata.yaml').exists():
                later = f'dsmc_repair {plan.bag}, then {later}'
            analysis_note = f'skipped (run did not complete); later: {later}'
    failed = [status for status in result.statuses if status.failed]
    shortfall = []
    if plan.bag is not None and not result.failed:
        shortfall = bag_shortfall(tracker.done, tracker.controller_done, tracker.recorded)
        if shortfall:
            code = EXIT_FAILED
            sink.line(f'{PROG}: error: the bag {plan.bag} is incomplete: '
                      + '; '.join(shortfall), error=True)
    if result.failure or failed:
        failure = result.failure or (
            f'{failed[0].name} {failed[0].description}'
            + (f': {failed[0].cause}' if failed[0].cause else ''))
        sink.line(f'{PROG}: error: {failure}', error=True)
    for line in summary_lines(plan, result, tracker, analysis, analysis_note, shortfall):
        sink.info(line)
    return code


def build_parser() -> argparse.ArgumentParser:
    """Command-line interface of dsmc_bringup."""
    parser = argparse.ArgumentParser(
        prog=PROG, description='Run the DSMC plant, controller and recorder nodes as '
        'processes, then analyze the bag.')
    parser.add_argument('--params', type=Path, default=None, metavar='FILE',
                        help="ROS 2 params file for all nodes (default: the package's "
                        'config/paper.yaml)')
    parser.add_argument('--duration', type=float, default=None, metavar='SECONDS',
                        help="simulated time (default: the plant's duration parameter)")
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
                        help='run directory for the bag and analysis/, which must not exist '
                        '(default: runs/<YYYYmmdd_HHMMSS>)')
    parser.add_argument('--overwrite', action='store_true',
                        help='use an existing --output: its bag/ (or --bag) and analysis/ of '
                        'an earlier run are deleted first, nothing else')
    parser.add_argument('--stop-timeout', type=float, default=DEFAULT_STOP_TIMEOUT,
                        metavar='SECONDS', help='time each stop signal (SIGINT, SIGTERM) is '
                        'given before the next (default %(default)s)')
    parser.add_argument('--ready-timeout', type=float, default=DEFAULT_READY_TIMEOUT,
                        metavar='SECONDS', help="time to wait for the recorder's ready line "
                        '(default %(default)s)')
    return parser


def plan_from_arguments(args: argparse.Namespace,
                        environ: Mapping[str, str] = os.environ) -> RunPlan:
    """Turn the command line into a RunPlan (creates nothing).

    Raises:
        ValueError: An argument (or $ROS_DOMAIN_ID) is invalid, the --output folder exists
            (without --overwrite), or the bag path exists (with --overwrite: holds more than
            a bag).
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
    reason = None if args.duration is None else SPECS[PLANT_NODE]['duration'].check(
        args.duration)
    if reason:
        raise ValueError(f'--duration: {reason}')
    if args.overwrite and args.output is None:
        raise ValueError('--overwrite needs --output')
    run_directory = (args.output if args.output is not None
                     else new_run_directory(Path('runs'))).resolve()
    if run_directory.exists() and not args.overwrite:
        raise ValueError(f'output folder {run_directory} exists; choose another --output, or '
                         'give --overwrite to replace the bag and analysis in it')
    if run_directory.exists() and not run_directory.is_dir():
        raise ValueError(f'output {run_directory} is not a folder')
    analysis = run_directory / 'analysis'
    if args.overwrite and analysis.exists() and not (
            analysis.is_dir() and _only_holds(analysis, ANALYSIS_FILES)):
        raise ValueError(f'{analysis} holds more than an analysis; --overwrite does not '
                         'delete it')
    bag = None
    if not args.no_record:
        bag = (args.bag if args.bag is not None else run_directory / 'bag').resolve()
        if bag.exists() and not args.overwrite:
            raise ValueError(f'bag path {bag} exists (the recorder creates it); choose '
                             'another --bag or --output')
        if bag.exists() and not (bag.is_dir() and _only_holds(bag, BAG_FILE_PATTERNS)):
            raise ValueError(f'bag path {bag} holds more than a bag; --overwrite does not '
                             'delete it')
    return RunPlan(
        params_file=params_file.resolve(), run_directory=run_directory, bag=bag,
        storage=args.storage, duration=args.duration, domain_id=domain_id,
        analyze=bag is not None and not args.no_analyze, stop_timeout=args.stop_timeout,
        ready_timeout=args.ready_timeout, overwrite=args.overwrite)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of dsmc_bringup; return the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        plan = plan_from_arguments(args)
        check_inputs(plan, build_child_specs(plan)[0])
    except (ConfigError, ValueError) as error:  # nothing started, nothing created
        print_error(PROG, str(error))
        return EXIT_USAGE
    try:
        prepare_output(plan)
    except OutputError as error:
        print_error(PROG, str(error))
        return EXIT_FAILED
    try:
        return run(plan)
    except KeyboardInterrupt:  # Ctrl-C outside the supervised part (e.g. the analysis)
        return 128 + signal.SIGINT


if __name__ == '__main__':
    sys.exit(main())
