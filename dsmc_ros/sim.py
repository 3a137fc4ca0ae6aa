"""`dsmc_sim`: run the paper's closed loop offline (no ROS) and write its results.

    dsmc_sim --params config/paper.yaml --output DIR [--duration SECONDS]

writes DIR/trajectory.csv, DIR/metrics.json and DIR/figure2.png (see dsmc_ros.results).
"""
from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
import sys
import time

from .config import ConfigError, load_scenario
from .plotting import plot_figure2
from .results import compute_metrics, Trajectory, write_metrics_json, write_trajectory_csv
from .simulation import simulate


def write_outputs(trajectory: Trajectory, output: Path, title: str,
                  sigma_panel: bool = False) -> dict:
    """Write trajectory.csv, metrics.json and figure2.png into `output`; return the metrics."""
    output.mkdir(parents=True, exist_ok=True)
    write_trajectory_csv(output / 'trajectory.csv', trajectory)
    metrics = compute_metrics(trajectory)
    write_metrics_json(output / 'metrics.json', metrics)
    plot_figure2(trajectory, output / 'figure2.png', sigma_panel=sigma_panel, title=title)
    return metrics


def summary_lines(metrics: dict) -> list[str]:
    """A few lines of the headline metrics, for the terminal."""
    lines = []
    for name, joint in metrics['joints'].items():
        before = joint['rms_error_before_change']
        after = joint['rms_error_after_change']
        lines.append(
            f'  {name}: RMS e before/after mass change '
            f'{before if before is None else f"{before:.3e}"} / '
            f'{after if after is None else f"{after:.3e}"} rad, '
            f'max |tau| {joint["max_abs_torque"]:.2f} N m')
    fraction = metrics['fraction_sigma_within_epsilon']
    lines.append(f'  ||sigma|| <= epsilon in {100.0 * fraction:.1f} % of samples')
    return lines


def _progress(done: int, total: int) -> None:
    sys.stderr.write(f'\r  simulated {done}/{total} samples ({100.0 * done / total:.0f} %)')
    if done == total:
        sys.stderr.write('\n')
    sys.stderr.flush()


def build_parser() -> argparse.ArgumentParser:
    """Command-line interface of dsmc_sim."""
    parser = argparse.ArgumentParser(
        prog='dsmc_sim', description='Offline closed-loop simulation of the DSMC paper '
        '(no ROS): writes trajectory.csv, metrics.json and figure2.png.')
    parser.add_argument('--params', required=True, type=Path,
                        help='ROS 2 params YAML with dsmc_plant and dsmc_controller sections')
    parser.add_argument('--output', required=True, type=Path, help='output directory')
    parser.add_argument('--duration', type=float, default=None,
                        help='simulated time [s] (default: the plant\'s duration parameter)')
    parser.add_argument('--quiet', action='store_true', help='no progress output')
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of dsmc_sim."""
    args = build_parser().parse_args(argv)
    try:
        plant, controller = load_scenario(args.params)
        started = time.perf_counter()
        result = simulate(plant, controller, duration=args.duration,
                          progress=None if args.quiet else _progress)
        elapsed = time.perf_counter() - started
    except (ConfigError, ValueError) as error:
        print(f'dsmc_sim: error: {error}', file=sys.stderr)
        return 2
    trajectory = result.trajectory
    metrics = write_outputs(
        trajectory, args.output,
        title=f'{args.params.name}: law {controller.gains.law.value} '
              f'{controller.gains.law.equation}, offline simulation')
    samples = len(trajectory.t)
    print(f'dsmc_sim: {samples} samples in {elapsed:.3f} s '
          f'({1e6 * elapsed / samples:.2f} us/sample); wrote {args.output}/trajectory.csv, '
          f'metrics.json, figure2.png')
    print('\n'.join(summary_lines(metrics)))
    return 0 if metrics['finite'] else 1


if __name__ == '__main__':
    sys.exit(main())
