"""`dsmc_sim`: run the paper's closed loop offline (no ROS) and write its results.

    dsmc_sim --params config/paper.yaml --output DIR [--duration SECONDS] [--animation]

writes DIR/trajectory.csv, DIR/metrics.json, DIR/figure2.png and DIR/report.html (see
dsmc_ros.results), with --animation DIR/animation.gif too (dsmc_ros.cli.visual); DIR is created
if needed, and these files are replaced if it has them.

Exit code: 0 done; 1 the results cannot be written (DIR is read-only, the disk is full) or the
animation cannot be made; 2 bad arguments or params file (nothing simulated); 3 the state
diverged (not finite; the files are written). Errors are one line on stderr:
``dsmc_sim: error: ...``.
"""
from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
import sys
import time

from . import visual
from .common import (
    EXIT_DIVERGED, EXIT_FAILED, EXIT_USAGE, os_error_text, output_path_problem,
    OutputError, print_error, RESULT_FILES, writable_folder)
from ..core.simulation import simulate
from ..interface import PLANT_NODE
from ..params import ConfigError, load_scenario, SPECS
from ..results.outputs import summary_lines, write_outputs

PROG = 'dsmc_sim'


def _describe(done: int, total: int) -> str:
    return f'  simulated {done}/{total} samples ({100.0 * done / total:.0f} %)'


def build_parser() -> argparse.ArgumentParser:
    """Command-line interface of dsmc_sim."""
    parser = argparse.ArgumentParser(
        prog='dsmc_sim', description='Offline closed-loop simulation of the DSMC paper '
        '(no ROS): writes trajectory.csv, metrics.json and figure2.png.')
    parser.add_argument('--params', required=True, type=Path,
                        help='ROS 2 params YAML with dsmc_plant and dsmc_controller sections')
    parser.add_argument('--output', required=True, type=Path, help='output directory')
    parser.add_argument('--duration', type=float, default=None,
                        help="simulated time [s] (default: the plant's duration parameter)")
    parser.add_argument('--quiet', action='store_true', help='no progress output')
    visual.add_arguments(parser, animation=False)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of dsmc_sim."""
    args = build_parser().parse_args(argv)
    problem = output_path_problem(args.output)
    if problem is not None:
        print_error(PROG, problem)
        return EXIT_USAGE
    try:
        plant, controller = load_scenario(args.params)
        reason = None if args.duration is None else SPECS[PLANT_NODE]['duration'].check(
            args.duration)
        if reason:
            raise ConfigError(f'--duration: {reason}')
    except ConfigError as error:
        print_error(PROG, str(error))
        return EXIT_USAGE
    try:
        # before simulating: a read-only DIR, or a FIFO where a result goes, fails at once
        writable_folder(args.output, RESULT_FILES)
    except OutputError as error:
        print_error(PROG, str(error))
        return EXIT_FAILED
    try:
        started = time.perf_counter()
        result = simulate(plant, controller, duration=args.duration,
                          progress=None if args.quiet else visual.progress_writer(_describe))
        elapsed = time.perf_counter() - started
    except ValueError as error:
        print_error(PROG, str(error))
        return EXIT_USAGE
    trajectory = result.trajectory
    title = (f'{args.params.name}: law {controller.gains.law.value} '
             f'{controller.gains.law.equation}, offline simulation')
    try:
        metrics = write_outputs(trajectory, args.output, title=title)
    except OSError as error:
        print_error(PROG, f'cannot write the results: {os_error_text(error, args.output)}')
        return EXIT_FAILED
    samples = len(trajectory.t)
    print(f'dsmc_sim: {samples} samples in {elapsed:.3f} s '
          f'({1e6 * elapsed / samples:.2f} us/sample); wrote {args.output}/trajectory.csv, '
          f'metrics.json, figure2.png')
    print('\n'.join(summary_lines(metrics)))
    from ..results.report import scenario_facts
    code = visual.write_visuals(PROG, args, args.output, trajectory, plant.model, metrics, title,
                                scenario_facts(plant, controller, args.params,
                                               'offline simulation (dsmc_sim)'), args.quiet)
    if not metrics['finite']:
        print_error(PROG, 'the state diverged (not finite); the files show where')
        return EXIT_DIVERGED
    return code


if __name__ == '__main__':
    sys.exit(main())
