"""`dsmc_analyze BAG --output DIR`: rebuild a run from a rosbag2 bag and write its results.

Reads a bag of either storage (mcap, sqlite3), rebuilds the run sample by sample
(`dsmc_ros.analysis.recorded`, where the mapping of topics onto samples is described) and
writes the same trajectory.csv, metrics.json and figure2.png as `dsmc_sim`, the figure with a
fourth panel: ||sigma|| with the +/- epsilon band and markers at every parameter or mass change.
DIR is created if needed, and these three files are replaced if it has them.

Exit code: 0 done; 1 the results cannot be written (DIR is read-only, the disk is full); 2 bad
arguments or params file, or a bag that cannot be read (no bag, damaged) or holds no run;
3 the bag was not closed (recorder killed, disk full): `dsmc_repair BAG` first. Every error is
one line on stderr: ``dsmc_analyze: error: ...``; a damaged bag never gives a traceback.
"""
from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
import sys

from .common import (
    EXIT_FAILED, EXIT_INCOMPLETE_BAG, EXIT_OK, EXIT_USAGE, os_error_text, OutputError,
    print_error, writable_folder)
from ..analysis.recorded import (
    AnalysisError, build_trajectory, IncompleteRecordingError, read_run, TOPICS)
from ..params import ConfigError, load_scenario
from ..results.outputs import summary_lines, write_outputs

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
    parser.add_argument('--sample-time', type=float, default=None,
                        help='Ts [s] (default: from the bag, the params file, or the stamps)')
    for name, topic in TOPICS.items():
        parser.add_argument(f'--{name.replace("_", "-")}-topic', default=topic,
                            help=f'topic name in the bag (default {topic})')
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of dsmc_analyze."""
    args = build_parser().parse_args(argv)
    topics = {name: getattr(args, f'{name}_topic') for name in TOPICS}
    try:
        if args.sample_time is not None and not 0.0 < args.sample_time < float('inf'):
            raise ConfigError(f'--sample-time must be > 0, got {args.sample_time}')
        if args.params is not None:
            load_scenario(args.params)  # the checks of dsmc_sim and dsmc_bringup
        print(f'{PROG}: reading {args.bag}', file=sys.stderr, flush=True)
        run = read_run(args.bag, topics)
        trajectory = build_trajectory(run, args.params, args.sample_time)
    except IncompleteRecordingError as error:
        print_error(PROG, str(error))
        return EXIT_INCOMPLETE_BAG
    except (AnalysisError, ConfigError) as error:
        print_error(PROG, str(error))
        return EXIT_USAGE
    try:
        writable_folder(args.output)
        metrics = write_outputs(trajectory, args.output, sigma_panel=True,
                                title=f'{args.bag.name}: recorded run')
    except OutputError as error:
        print_error(PROG, str(error))
        return EXIT_FAILED
    except OSError as error:
        print_error(PROG, f'cannot write the results: {os_error_text(error, args.output)}')
        return EXIT_FAILED
    print(f'{PROG}: {len(trajectory.t)} samples from {args.bag}; wrote '
          f'{args.output}/trajectory.csv, metrics.json, figure2.png')
    print('\n'.join(summary_lines(metrics)))
    return EXIT_OK


if __name__ == '__main__':
    sys.exit(main())
