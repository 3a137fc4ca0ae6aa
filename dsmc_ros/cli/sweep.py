"""Sweep Lambda of eq. (8) over a params file's scenario and tabulate the metrics.

    python -m dsmc_ros.cli.sweep --params config/paper.yaml [--values -0.9 -0.5 0 ...]
                             [--duration SECONDS] [--jobs N]

The paper gives no Lambda; this is how config/paper.yaml's default was chosen (the README shows
the command and its table). Each value runs the full offline simulation with the same Lambda
on both joints; the table is printed as Markdown, lowest max |e| first.
"""
from __future__ import annotations

import argparse
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
import math
import os
from pathlib import Path
import sys

import numpy as np

from ..core.simulation import simulate
from ..params import ConfigError, load_scenario
from ..results.metrics import compute_metrics

DEFAULT_VALUES = (-0.99, -0.98, -0.95, -0.9, -0.8, -0.7, -0.6, -0.5, -0.4, -0.3, -0.2, -0.1,
                  0.0, 0.2, 0.5)


def evaluate_lambda(params: Path, value: float, duration: float | None) -> dict[str, float]:
    """Simulate the scenario of `params` with Lambda = diag(value, value); return its figures."""
    plant, controller = load_scenario(params)
    controller = replace(controller, gains=controller.gains.updated(lambdas=(value, value)))
    trajectory = simulate(plant, controller, duration=duration).trajectory
    metrics = compute_metrics(trajectory)
    error = trajectory.error
    finite = bool(np.all(np.isfinite(error)))
    joints = list(metrics['joints'].values())
    return {
        'lambda': value,
        'rms_error': float(np.sqrt(np.mean(error ** 2))) if finite else math.inf,
        'max_abs_error': float(np.max(np.abs(error))) if finite else math.inf,
        'rms_error_after_change': float(np.sqrt(np.mean(
            [j['rms_error_after_change'] ** 2 for j in joints]))) if finite and
        joints[0]['rms_error_after_change'] is not None else math.nan,
        'fraction_sigma_within_epsilon': metrics['fraction_sigma_within_epsilon'],
        'torque_total_variation': sum(j['torque_total_variation'] for j in joints),
        'max_abs_torque': max(j['max_abs_torque'] for j in joints),
    }


def format_table(rows: Sequence[dict[str, float]]) -> str:
    """Markdown table of sweep rows."""
    lines = ['| Lambda | RMS e [rad] | max abs e [rad] | RMS e after change [rad] | '
             'share of ||sigma|| <= eps | TV(tau) [N m] | max abs tau [N m] |',
             '|---:|---:|---:|---:|---:|---:|---:|']
    for row in rows:
        lines.append(
            f'| {row["lambda"]:g} | {row["rms_error"]:.4g} | {row["max_abs_error"]:.4g} | '
            f'{row["rms_error_after_change"]:.4g} | '
            f'{row["fraction_sigma_within_epsilon"]:.3f} | '
            f'{row["torque_total_variation"]:.4g} | {row["max_abs_torque"]:.4g} |')
    return '\n'.join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: run the sweep and print the table."""
    parser = argparse.ArgumentParser(prog='python -m dsmc_ros.cli.sweep', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--params', required=True, type=Path)
    parser.add_argument('--values', type=float, nargs='+', default=list(DEFAULT_VALUES),
                        help='Lambda values, each |value| < 1')
    parser.add_argument('--duration', type=float, default=None, help='simulated time [s]')
    parser.add_argument('--jobs', type=int, default=os.cpu_count() or 1)
    args = parser.parse_args(argv)
    try:
        load_scenario(args.params)
        with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            rows = list(pool.map(evaluate_lambda, [args.params] * len(args.values),
                                 args.values, [args.duration] * len(args.values)))
    except (ConfigError, ValueError) as error:
        print(f'sweep: error: {error}', file=sys.stderr)
        return 2
    rows.sort(key=lambda row: (row['max_abs_error'], row['rms_error']))
    print(format_table(rows))
    print(f'\nbest: Lambda = {rows[0]["lambda"]:g} '
          '(lowest max |e| over both joints and the whole run)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
