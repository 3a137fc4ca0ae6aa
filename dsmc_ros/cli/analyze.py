"""`dsmc_analyze BAG --output DIR`: rebuild a run from a rosbag2 bag and write its results.

Reads a bag of either storage (mcap, sqlite3), rebuilds the run sample by sample
(`dsmc_ros.analysis.recorded`, where the mapping of topics onto samples is described) and
writes the same trajectory.csv, metrics.json and figure2.png as `dsmc_sim`, the figure with a
fourth panel: ||sigma|| with the +/- epsilon band and markers at every parameter or mass change.
"""
from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
import sys

from ..analysis.recorded import AnalysisError, build_trajectory, read_run, TOPICS
from ..params import ConfigError
from ..results.outputs import summary_lines, write_outputs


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
        print(f'dsmc_analyze: reading {args.bag}', file=sys.stderr, flush=True)
        run = read_run(args.bag, topics)
        trajectory = build_trajectory(run, args.params, args.sample_time)
    except (AnalysisError, ConfigError) as error:
        print(f'dsmc_analyze: error: {error}', file=sys.stderr)
        return 2
    metrics = write_outputs(trajectory, args.output, sigma_panel=True,
                            title=f'{args.bag.name}: recorded run')
    print(f'dsmc_analyze: {len(trajectory.t)} samples from {args.bag}; wrote '
          f'{args.output}/trajectory.csv, metrics.json, figure2.png')
    print('\n'.join(summary_lines(metrics)))
    return 0


if __name__ == '__main__':
    sys.exit(main())
