"""`dsmc_analyze BAG --output DIR`: rebuild a run from a rosbag2 bag and write its results.

Reads a bag of either storage (mcap, sqlite3), rebuilds the run sample by sample
(`dsmc_ros.analysis.recorded`, where the mapping of topics onto samples is described) and
writes the same trajectory.csv, metrics.json and figure2.png as `dsmc_sim`, the figure with a
fourth panel: ||sigma|| with the +/- epsilon band and markers at every parameter or mass change.
DIR is created if needed, and these files are replaced if it has them.

The loop (dsmc_ros.analysis.loop): metrics.json gets a `loop` section with the plant's timing
figures (from its final /diagnostics status: deadline misses, answer latency and tick jitter
p50 / p99 / max, overruns, real-time settings), the samples missing from the per-sample topics
(a warning on stderr names them), and the replay check: the largest difference between a
recorded state and one RK4 step of the state before it under the recorded torque (0.0: the
plant did exactly what dsmc_sim's plant does); a URDF plant's model is rebuilt from the bag's
robot_description, checked against the plant's record (dsmc_ros.analysis.robot). Any number
of joints. A bag with the plant's histograms also gets timing.png: the answer latency and tick
jitter histograms. A run with `reference_type: joint_trajectory` also gets tracking.png and
metrics.json's `trajectories` section: the reference rebuilt from the bag
(dsmc_ros.analysis.trajectories), each joint against it with the waypoints, the outcomes. The
options of dsmc_ros.cli.visual add animation.gif, report.html and viewer_bag/ (Foxglove and
RViz), each on by default; viewer_bag/ only where the recorder's viewer bag beside the bag
(`<bag>_viewer`) does not show the run.

Authentication (dsmc_ros.analysis.provenance): with `--key-file` (the run's key, which
dsmc_bringup passes) only the messages the run's nodes signed are used, and what else the bag
holds is counted in metrics.json's `authentication` section and in a warning per topic;
without it the analysis says that the bag cannot be authenticated, and counts the messages
that contradict each other or the params file. A replay check beyond `REPLAY_TOLERANCE` is a
warning too.

Exit code: 0 done; 1 the results cannot be written (DIR is read-only, the disk is full); 2 bad
arguments or params file, or a bag that cannot be read (no bag, damaged) or holds no run;
3 the bag was not closed (recorder killed, disk full): `dsmc_repair BAG` first. Every error is
one line on stderr: ``dsmc_analyze: error: ...``; a damaged bag never gives a traceback.
"""
from __future__ import annotations

import argparse
from collections.abc import Sequence
import gc
from pathlib import Path
import sys
from typing import Any

from . import visual
from .common import (
    EXIT_FAILED, EXIT_INCOMPLETE_BAG, EXIT_USAGE, os_error_text, output_path_problem,
    OutputError, print_error, RESULT_FILES, writable_folder)
from ..analysis.loop import plant_timing, replay_deviation, REPLAY_TOLERANCE, sample_gaps
from ..analysis.recorded import (
    AnalysisError, BagRun, build_trajectory, check_conflicts, IncompleteRecordingError,
    node_values, read_run, TOPICS)
from ..analysis.trajectories import trajectory_section, trajectory_settings
from ..bag import cyclic_gc_paused
from ..core.record import Trajectory
from ..interface import viewer_bag_path
from ..params import ConfigError, load_scenario
from ..results.figures import plot_timing
from ..results.files import write_metrics_json
from ..results.outputs import summary_lines, write_outputs
from ..results.tracking import plot_tracking, Waypoints
from ..runkey import KeyFileError, read_key_file

PROG = 'dsmc_analyze'


def build_parser() -> argparse.ArgumentParser:
    """Command-line interface of dsmc_analyze."""
    parser = argparse.ArgumentParser(
        prog='dsmc_analyze', description='Analyse a recorded dsmc_ros run (rosbag2, mcap or '
        'sqlite3): writes trajectory.csv, metrics.json and figure2.png like dsmc_sim.')
    parser.add_argument('bag', type=Path, help='bag directory (or its .mcap / .db3 file)')
    parser.add_argument('--output', required=True, type=Path, help='output directory')
    parser.add_argument('--params', type=Path, default=None,
                        help='params file for what the bag lacks (reference, Lambda, Ts)')
    parser.add_argument('--key-file', type=Path, default=None,
                        help="the run's key (dsmc_bringup: <output>/run.key): use only the "
                        "messages the run's nodes signed")
    parser.add_argument('--sample-time', type=float, default=None,
                        help='Ts [s] (default: from the bag, the params file, or the stamps)')
    for name, topic in TOPICS.items():
        parser.add_argument(f'--{name.replace("_", "-")}-topic', default=topic,
                            help=f'topic name in the bag (default {topic})')
    visual.add_arguments(parser, animation=True, viewer_bag=True)
    return parser


def loop_section(run: BagRun, trajectory: Trajectory, params: Path | None,
                 output: Path, title: str, topics: dict[str, str] | None = None
                 ) -> dict[str, Any]:
    """Return metrics.json's `loop` section; write timing.png when the bag has histograms."""
    timing, histograms = plant_timing(run)
    plant, _ = node_values(run, params)
    gaps = sample_gaps(run, trajectory.sample_time)
    deviation = replay_deviation(run, trajectory, plant, topics or TOPICS)
    section: dict[str, Any] = {
        'timing': timing,
        'gaps': gaps,
        'replay_max_deviation': deviation,
        'replay_tolerance': REPLAY_TOLERANCE,
        'replay_within_tolerance': (None if deviation is None
                                    else bool(deviation <= REPLAY_TOLERANCE)),
        'units': {'replay_max_deviation': 'rad, rad/s', 'timing': 'us where the key says _us'},
    }
    if histograms:
        plot_timing(histograms, output / 'timing.png', title=title)
    return section


def trajectory_outputs(run: BagRun, trajectory: Trajectory, params: Path | None, output: Path,
                       title: str) -> dict[str, Any] | None:
    """Rebuild a trajectory run's reference; write tracking.png; return its metrics section.

    None for a run of the paper's sinusoid. Parameters that make no controller (its
    trajectory_file is gone) give a section with that note and no figure.
    """
    try:
        settings = trajectory_settings(run, params)
    except (ConfigError, ValueError) as error:
        return {'notes': [f'cannot rebuild the reference: {error}'], 'joints': {},
                'trajectories': [], 'outcomes': []}
    if settings is None:
        return None
    try:
        section, rebuilt = trajectory_section(run, trajectory, settings)
    except (ArithmeticError, AttributeError, IndexError, TypeError, ValueError) as error:
        # messages that decode but make no sense: one warning instead of a traceback
        text = ' '.join(str(error).split()) or type(error).__name__
        return {'notes': [f'cannot rebuild the reference: {text}'], 'joints': {},
                'trajectories': [], 'outcomes': []}
    qd = rebuilt.evaluate(trajectory.t)[0]
    lines = [(t.start_sample * trajectory.sample_time, 'started')
             for t in rebuilt.trajectories]
    lines += [(o.sample * trajectory.sample_time, o.outcome) for o in rebuilt.outcomes
              if o.outcome not in ('accepted', 'rejected')]
    plot_tracking(trajectory.t, trajectory.q, qd, trajectory.joints,
                  [Waypoints(f'trajectory {t.trajectory_id}', t.times, t.positions)
                   for t in rebuilt.trajectories], lines, output / 'tracking.png', title=title,
                  payload_changes=[event.time for event in trajectory.events
                                   if event.kind == 'mass'
                                   and event.values.get('source') != 'initial'])
    return section


def trajectory_lines(section: dict[str, Any]) -> list[str]:
    """Return the summary's lines of a trajectory run."""
    outcomes = ', '.join(f'{o["trajectory_id"] or "-"} {o["outcome"]}'
                         for o in section['outcomes']) or 'none'
    lines = [f'  trajectories: {len(section["trajectories"])} followed; outcomes: {outcomes}']
    if 'rebuilt_vs_reference_max' in section:
        lines.append(f'  reference rebuilt from the bag: max |difference| from the recorded '
                     f'reference {section["rebuilt_vs_reference_max"]}, from the '
                     f'{section["controller_states"]} controller_state messages '
                     f'{section["rebuilt_vs_controller_state_max"]}')
    lines += [f'    {name:<20} max |e| {joint["max_abs_error"]:.4g} rad, rms '
              f'{joint["rms_error"]:.4g} rad' for name, joint in section['joints'].items()]
    return lines


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of dsmc_analyze."""
    frozen_before = gc.get_freeze_count()
    try:
        return _analyze(argv)
    finally:
        if not frozen_before:  # (the caller's own frozen objects would be unfrozen too)
            gc.unfreeze()  # the run's objects, frozen in _analyze, go back to the collector


def _analyze(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    topics = {name: getattr(args, f'{name}_topic') for name in TOPICS}
    problem = output_path_problem(args.output)
    if problem is not None:
        print_error(PROG, problem)
        return EXIT_USAGE
    try:
        if args.sample_time is not None and not 0.0 < args.sample_time < float('inf'):
            raise ConfigError(f'--sample-time must be > 0, got {args.sample_time}')
        if args.params is not None:
            load_scenario(args.params)  # the checks of dsmc_sim and dsmc_bringup
        key = read_key_file(args.key_file) if args.key_file is not None else None
        print(f'{PROG}: reading {args.bag}', file=sys.stderr, flush=True)
        with cyclic_gc_paused():
            run = read_run(args.bag, topics, key)
            # its 600,000 messages live until the end: no collection needs to walk them (three
            # walks, 3.5 s, came with the next allocations; docs/performance.md)
            gc.freeze()
        if key is None:
            check_conflicts(run, args.params, topics)
        trajectory = build_trajectory(run, args.params, args.sample_time)
    except IncompleteRecordingError as error:
        print_error(PROG, str(error))
        return EXIT_INCOMPLETE_BAG
    except (AnalysisError, ConfigError, KeyFileError) as error:
        print_error(PROG, str(error))
        return EXIT_USAGE
    try:
        writable_folder(args.output, RESULT_FILES)
        metrics = write_outputs(trajectory, args.output, sigma_panel=True,
                                title=f'{args.bag.name}: recorded run')
        metrics['loop'] = loop_section(run, trajectory, args.params, args.output,
                                       f'{args.bag.name}: loop timing', topics)
        metrics['authentication'] = run.provenance.to_json()
        trajectories = trajectory_outputs(run, trajectory, args.params, args.output,
                                          f'{args.bag.name}: tracking of the trajectories')
        if trajectories is not None:
            metrics['trajectories'] = trajectories
        write_metrics_json(args.output / 'metrics.json', metrics)
    except OutputError as error:
        print_error(PROG, str(error))
        return EXIT_FAILED
    except OSError as error:
        print_error(PROG, f'cannot write the results: {os_error_text(error, args.output)}')
        return EXIT_FAILED
    print(f'{PROG}: {len(trajectory.t)} samples from {args.bag}; wrote '
          f'{args.output}/trajectory.csv, metrics.json, figure2.png')
    print('\n'.join(summary_lines(metrics)))
    loop = metrics['loop']
    for topic, gap in loop['gaps'].items():
        print(f'{PROG}: warning: {topic} lacks {gap["missing"]} sample(s) '
              f'(first: {", ".join(map(str, gap["first_missing"]))}): the bag has gaps',
              file=sys.stderr)
    for line in run.provenance.warnings():
        print(f'{PROG}: warning: {line}', file=sys.stderr)
    if loop['replay_max_deviation'] is not None:
        print(f'  replay: recorded states = one RK4 step of the state before under the '
              f'recorded torque, to {loop["replay_max_deviation"]:.3g} (rad, rad/s)')
    if loop['replay_within_tolerance'] is False:
        print(f'{PROG}: warning: the replay check deviates by {loop["replay_max_deviation"]:.3g}'
              f' (tolerance {REPLAY_TOLERANCE:g} rad, rad/s): the bag holds states, torques or '
              'masses the plant did not produce', file=sys.stderr)
    if trajectories is not None:
        print('\n'.join(trajectory_lines(trajectories)))
        for note in trajectories['notes']:
            print(f'{PROG}: warning: trajectory rebuild: {note}', file=sys.stderr)
    if loop['timing'] is not None:
        timing = loop['timing']
        print(f'  timing: {timing.get("deadline_misses")} deadline misses, answer latency '
              f'p50/p99/max {timing.get("latency_p50_us")}/{timing.get("latency_p99_us")}/'
              f'{timing.get("latency_max_us")} us ({timing.get("mode")})')
    model, facts = visual.recorded_run(args.bag, run, args.params)
    return visual.write_visuals(PROG, args, args.output, trajectory, model, metrics,
                                f'{args.bag.name}: recorded run', facts,
                                warnings=run.provenance.warnings(),
                                recorder_viewer=(Path(viewer_bag_path(args.bag))
                                                 if _drawn_topics(topics) else None))


def _drawn_topics(topics: dict[str, str]) -> bool:
    """Return True if the run is read from the topics the recorder's viewer bag draws."""
    return all(topics[name] == TOPICS[name]
               for name in ('joint_states', 'reference', 'robot_description'))


if __name__ == '__main__':
    sys.exit(main())
