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
``--ros-args --params-file FILE -p key_file:=DIR/run.key``: a run key made for this run
(dsmc_ros.runkey, mode 0600, before any child starts), so the loop accepts only the processes
bringup started, the recorder counts only their messages and the analysis uses only those.
The recorder first (and waits for its ``dsmc_recorder: ready``
line), then the controller, then the plant. Their output is forwarded with a ``[name]`` prefix;
the plant's progress lines become one progress display. When the plant exits (it does at the
end of the simulated duration), the controller and then the recorder are stopped: SIGINT,
then SIGTERM, then SIGKILL, each after `--stop-timeout` seconds. Ctrl-C, SIGTERM and SIGHUP
stop the run the same way, plant first and recorder last so the bag holds everything up to
the stop; a second signal skips the waiting. Afterwards the bag is analyzed
(`dsmc_analyze`) into DIR/analysis, and a summary is printed. One handler takes the stop
signals from the checks to the summary (dsmc_ros.cli.stop_signals): one signal at any moment
is that stop, the analysis included, which it interrupts and removes; the last line says what
was left (dsmc_ros.cli.run_stop).

The command line and the plan it makes: dsmc_ros.cli.run_plan. Process handling (own
sessions, PR_SET_PDEATHSIG, no zombies): dsmc_ros.cli.supervisor. A child that fails is
reported with the cause it printed last (``dsmc_recorder: error No space left on device``), in
the failure line and in the summary (dsmc_ros.cli.run_report, with the progress display).

Exit code: 0 when the plant completed and every child exited cleanly (0, or by the stop signal
bringup sent); 1 when a child failed (non-zero exit, death by another signal, exit before it
was stopped), the analysis failed, or the output folder cannot be written; 2 for bad arguments,
a bad params file or an --output that exists (nothing was started); 128 + N when stopped by
signal N.

No rclpy here: the children do the ROS part.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
import importlib
import os
from pathlib import Path
import shlex
import shutil
import sys
from typing import Any, Final

from .child_process import ChildSpec
from .common import (
    EXIT_FAILED, EXIT_OK, EXIT_USAGE, OutputError, print_error, writable_folder)
from .output_sink import OutputSink
# The names marked F401 are re-exported: the tests use them as dsmc_ros.cli.bringup's.
from .run_plan import BAG_FILE_PATTERNS, build_parser, only_holds, plan_from_arguments, PROG
from .run_plan import DEFAULT_DOMAIN_ID, default_params_file, new_run_directory  # noqa: F401
from .run_plan import RunPlan
from .run_report import bag_shortfall, loop_failures, ProgressTracker, summary_lines
from .run_report import format_progress, plant_sample_time  # noqa: F401
from .run_stop import analyze_unless_stopped, later_analysis, stop_line
from .stop_signals import StopSignals
from .supervisor import signal_name, Supervisor
from ..interface import (
    CONTROLLER_EXECUTABLE, CONTROLLER_NODE, CONTROLLER_SAMPLE_TOPICS, EFFORT_COMMANDS,
    MASS_CHANGE, PACKAGE, PLANT_EXECUTABLE, PLANT_NODE, PLANT_SAMPLE_TOPICS, RECORDER_EXECUTABLE,
    RECORDER_NODE, RECORDER_READY_PREFIX, viewer_bag_path)
from ..params import check_node_arguments, ConfigError, load_params_file, load_scenario
from ..runkey import KeyFileError, write_key_file

PACKAGE_NAME: Final = PACKAGE
#: The node each child runs.
CHILD_NODES: Final = {'recorder': RECORDER_NODE, 'controller': CONTROLLER_NODE,
                      'plant': PLANT_NODE}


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


REALTIME_RECORDER: Final = {'reliable': 'false'}
"""The recorder's overrides beside a realtime plant (docs/realtime.md).

Best effort: a reliable writer resends what a stalled recorder missed, from the loop's own
processes (a paused recorder made the plant miss 47 % of its deadlines). Lockstep keeps it
reliable: a slow recorder slows the loop and loses nothing. (The recorder shares no
shared-memory port with the loop in either mode: parameter `shared_memory`.)
"""


REALTIME_LOOP: Final = {'publish_history': '10', 'shared_memory': 'false'}
"""The plant's and the controller's overrides beside a realtime plant (docs/realtime.md).

UDP, no shared memory: a subscriber frozen while it holds the lock of a shared-memory port
(someone's topic echo suspended with Ctrl-Z) stalled the loop 2 s. A short writer history: a
reliable subscriber that was suspended asks for what it missed once it resumes, and the loop's
writers resend it in the loop's processes; with 10,000 samples that cost 0.97 % deadline
misses, with 10 nothing. In realtime no dsmc subscriber needs older samples.
"""


def realtime_overrides(nodes: Mapping[str, Mapping[str, Any]], node: str,
                       overrides: dict[str, str]) -> list[str]:
    """Return `node`'s `-p` overrides for a realtime plant; the params file's values win.

    Args:
        nodes: The params file's values per node (`load_params_file`).
        node: The node to override.
        overrides: Parameter name -> value as `-p` takes it.

    """
    if nodes.get(PLANT_NODE, {}).get('mode') != 'realtime':
        return []
    own = nodes.get(node, {})
    return [argument for name, value in overrides.items() if name not in own
            for argument in ('-p', f'{name}:={value}')]


def build_child_specs(plan: RunPlan) -> tuple[list[ChildSpec], bool]:
    """Return the children in start order and whether any needs the package on PYTHONPATH."""
    params = ['--ros-args', '--params-file', str(plan.params_file),
              '-p', f'key_file:={ros_string_argument(str(plan.key_file))}']
    try:
        file_values = load_params_file(plan.params_file)
    except ConfigError:  # check_inputs reports it before anything starts
        file_values = {}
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
                '-p', f'storage:={plan.storage}']
            + realtime_overrides(file_values, RECORDER_NODE, REALTIME_RECORDER),
            ready_line=RECORDER_READY_PREFIX, ready_timeout=plan.ready_timeout,
            stop_timeout=plan.stop_timeout, error_marker=f'{RECORDER_NODE}: error'))
    # -p after --params-file: rcl lets the later assignment win. The plant waits for this
    # many joint_states subscribers (controller, recorder) before its first sample, and the
    # controller for this many command subscribers (plant, recorder) before its first answer,
    # so the recorder sees the run from sample 0.
    subscribers = ['-p', f'start_subscribers:={2 if plan.bag is not None else 1}']
    # ... and, by name, for this recorder: a stranger's subscriptions cannot make up the count
    recorder = [] if plan.bag is None else ['-p', f'start_recorder:={RECORDER_NODE}']
    specs.append(ChildSpec(
        'controller',
        command(CONTROLLER_EXECUTABLE, 'dsmc_ros.nodes.controller') + params + subscribers
        + recorder + realtime_overrides(file_values, CONTROLLER_NODE, REALTIME_LOOP),
        stop_timeout=plan.stop_timeout, error_marker=f'{CONTROLLER_NODE}: error'))
    plant_overrides = subscribers + recorder + realtime_overrides(file_values, PLANT_NODE,
                                                                  REALTIME_LOOP)
    if plan.duration is not None:
        plant_overrides += ['-p', f'duration:={float(plan.duration)!r}']
    specs.append(ChildSpec(
        'plant', command(PLANT_EXECUTABLE, 'dsmc_ros.nodes.plant') + params + plant_overrides,
        stop_timeout=plan.stop_timeout, error_marker=f'{PLANT_NODE}: error'))
    return specs, needs_python_path


RECORDER_GATE_TOPICS: Final = (
    *PLANT_SAMPLE_TOPICS, MASS_CHANGE.name, *CONTROLLER_SAMPLE_TOPICS, EFFORT_COMMANDS.name)
"""What the plant and the controller wait for the run's recorder to subscribe before the first
sample (`start_recorder`), so the bag holds the run from sample 0."""


def check_inputs(plan: RunPlan, specs: Sequence[ChildSpec]) -> None:
    """Check the params file as dsmc_sim does, and each child's command line as its node does.

    Raises:
        ConfigError: One line: the loader's message (the one dsmc_sim and the node give), or
            the recorder's `topics` leave out one the loop waits for.
    """
    load_scenario(plan.params_file)
    for spec in specs:
        check_node_arguments(spec.command, CHILD_NODES[spec.name])
    if plan.bag is not None:
        check_recorder_topics(load_params_file(plan.params_file))


def check_recorder_topics(nodes: Mapping[str, Mapping[str, Any]]) -> None:
    """Raise ConfigError if the params file's recorder `topics` lack a topic of the start gate.

    The plant and the controller would wait for the recorder to subscribe it for ever (the
    controller says so every 2 s, and the loop never starts).
    """
    topics = nodes.get(RECORDER_NODE, {}).get('topics')
    if not isinstance(topics, (list, tuple)):
        return  # the default list, or a type error the node's own check reports
    recorded = {str(topic).lstrip('/') for topic in topics}
    missing = [name for name in RECORDER_GATE_TOPICS if name.lstrip('/') not in recorded]
    if missing:
        raise ConfigError(
            f'{RECORDER_NODE}.topics leaves out {", ".join(missing)}: the plant and the '
            'controller wait for the recorder to subscribe to these before the first sample; '
            'add them, or run with --no-record')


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
            viewer = None if plan.bag is None else Path(viewer_bag_path(plan.bag))
            if viewer is not None and viewer.is_dir() and only_holds(viewer, BAG_FILE_PATTERNS):
                shutil.rmtree(viewer)  # the recorder's viewer bag of the earlier run
    except OSError as error:
        raise OutputError(f'cannot delete the earlier run: {error.filename or old}: '
                          f'{error.strerror}') from None
    writable_folder(plan.run_directory)
    if plan.bag is not None:
        writable_folder(plan.bag.parent)
    try:
        if plan.overwrite:  # the key of the earlier run: this run gets a new one
            plan.key_file.unlink(missing_ok=True)
        write_key_file(plan.key_file)
    except (KeyFileError, OSError) as error:
        raise OutputError(str(error)) from None


def run_analysis(bag: Path, output: Path, params: Path | None = None,
                 key_file: Path | None = None) -> tuple[int, str]:
    """Run dsmc_analyze on `bag` into `output`, with the params file and the run key.

    Returns (exit code, note). The params file fills in what the bag may lack (the nodes'
    parameter declarations happen before the recorder has discovered them); with the run's
    key the analysis uses only the messages of the run's nodes.
    """
    analyze = importlib.import_module(f'{PACKAGE_NAME}.cli.analyze')  # lazily: matplotlib
    try:
        code = analyze.main([str(bag), '--output', str(output)]
                            + (['--params', str(params)] if params is not None else [])
                            + (['--key-file', str(key_file)] if key_file is not None else []))
    except SystemExit as exit_request:
        code = exit_request.code
    if code is None:
        code = 0
    if not isinstance(code, int):  # sys.exit('message')
        return 1, str(code)
    return code, '' if code == 0 else f'dsmc_analyze exited {code}'


def run(plan: RunPlan, sink: OutputSink | None = None,
        stops: StopSignals | None = None) -> int:
    """Run the plant, controller and (unless plan.bag is None) recorder; return exit code.

    `stops` takes the stop signals (installed here for the run when it is not given).
    """
    stops = stops or StopSignals()
    with stops.installed():
        return _run(plan, sink or OutputSink(), stops)


def _run(plan: RunPlan, sink: OutputSink, stops: StopSignals) -> int:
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
    stops.forward(supervisor.request_stop)  # also a signal that came before this line
    result = supervisor.run()
    sink.end_status()
    stop_phase = None
    if result.interrupted_by is not None:
        stop_phase = 'after the plant had finished' if result.completed else 'while the nodes ran'

    analysis: Path | None = None
    analysis_note = ''
    analysis_state = 'off'
    code = result.exit_code
    if plan.analyze and plan.bag is not None:
        analysis_state = 'not run'
        if code == 0 and stops.first is None:
            sink.info(f'analyzing {plan.bag}')
            outcome = analyze_unless_stopped(
                lambda bag, output, params: run_analysis(bag, output, params, plan.key_file),
                plan.bag, plan.run_directory / 'analysis', plan.params_file, stops,
                plan.key_file)
            analysis_note = outcome.note
            if outcome.removed:
                stop_phase, analysis_state = 'during the analysis', 'removed'
            elif outcome.code == 0:
                analysis, analysis_state = plan.run_directory / 'analysis', 'written'
            else:
                code = 1
        else:
            why = (f'stopped by {signal_name(stops.first)}' if stops.first is not None
                   else 'run did not complete')
            later = later_analysis(plan.bag, plan.run_directory / 'analysis', plan.key_file)
            analysis_note = f'skipped ({why}); later: {later}'
    failed = [status for status in result.statuses if status.failed]
    loop_failure = ([] if result.failed or result.interrupted_by is not None
                    else loop_failures(tracker.done))
    for line in loop_failure:
        code = EXIT_FAILED
        sink.line(f'{PROG}: error: {line}', error=True)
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
    if stops.first is not None and result.interrupted_by is None:  # after the children
        result.interrupted_by = stops.first
        stop_phase = stop_phase or ('after the analysis' if analysis_state == 'written'
                                    else 'after the nodes had stopped')
    for line in summary_lines(plan, result, tracker, analysis, analysis_note, shortfall):
        sink.info(line)
    if stops.first is not None:
        code = 128 + stops.first if code == EXIT_OK else code  # a failure stays a failure
        sink.line(stop_line(PROG, stops.first, stop_phase or 'while the nodes ran', plan.bag,
                            plan.run_directory / 'analysis', analysis_state, plan.key_file),
                  error=True)
    return code


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of dsmc_bringup; return the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    stops = StopSignals()
    with stops.installed():  # from here to the end: a stop signal is the documented stop
        try:
            plan = plan_from_arguments(args)
            check_inputs(plan, build_child_specs(plan)[0])
        except (ConfigError, ValueError) as error:  # nothing started, nothing created
            print_error(PROG, str(error))
            return EXIT_USAGE
        if stops.first is None:
            try:
                prepare_output(plan)
            except OutputError as error:
                print_error(PROG, str(error))
                return EXIT_FAILED
        if stops.first is not None:
            print(f'{PROG}: stopped by {signal_name(stops.first)} before any node was '
                  'started: nothing was run', file=sys.stderr, flush=True)
            return 128 + stops.first
        return run(plan, stops=stops)


if __name__ == '__main__':
    sys.exit(main())
