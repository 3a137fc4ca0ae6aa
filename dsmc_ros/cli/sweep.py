"""Sweep Lambda of eq. (8) over a params file's scenario and tabulate the metrics and their growth.

    python -m dsmc_ros.cli.sweep --params config/paper.yaml [--values -0.9 -0.5 0 0.5,0.3 ...]
                             [--epsilon E ...] [--duration SECONDS] [--window SECONDS]
                             [--delay D] [--miss-probability P] [--seed S]
                             [--tolerance F] [--jobs N]

The paper gives no Lambda; this is how the params files' Lambda was chosen
(docs/paper-decisions.md shows the commands and their tables). Each value runs the full offline
simulation through the batch simulator (`dsmc_ros.core.batch.simulate_batch`, equal to
`simulate`), with Lambda = diag(value, ..., value) for every joint, or diag(L1, ..., Ln) for a
value `L1,...,Ln` of one per joint, and with each epsilon of `--epsilon` (default: the file's).
A URDF arm runs through the batch rigid-body dynamics (dsmc_ros.core.urdf_batch, equal to
pinocchio to 1e-9); an arm the batch simulator cannot stack runs the same points with
`simulate`, one after another, with the same metrics. `--delay`,
`--miss-probability` and `--seed` set the command delay model of the plant
(dsmc_ros.core.delay) for every run, so a realtime loop can be reproduced offline.

Two Markdown tables are printed, lowest max |e| first. The first has the metrics of the whole
run and the growth of the error: the worst |e| of the first, the middle and the last window of
`--window` seconds, and `growth` = last / middle. A value whose growth is at most
1 + `--tolerance` is bounded: the worst |e| per window has stopped growing. With fewer than
three windows there is no growth. The second table has the worst |e| of every window.
"""
from __future__ import annotations

import argparse
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
import math
import os
from pathlib import Path
import re
import sys
import time

import numpy as np

from .common import print_error
from ..core.batch import simulate_batch
from ..core.delay import DelayModel
from ..core.robot_model import RobotModelError, stack_models
from ..core.scenario import ControllerConfig, PlantConfig
from ..core.simulation import simulate
from ..core.study_metrics import NO_CHANGE, StudyMetricsAccumulator
from ..params import ConfigError, load_scenario

DEFAULT_VALUES = ('-0.99', '-0.98', '-0.95', '-0.9', '-0.8', '-0.7', '-0.6', '-0.5', '-0.4',
                  '-0.3', '-0.2', '-0.1', '0', '0.2', '0.5')
DEFAULT_WINDOW = 6.0
"""Window of the worst |e| per window [s]: the paper's mass change at 6 s starts window 2."""
DEFAULT_TOLERANCE = 0.05
"""Largest growth - 1 (last window over the middle one) of a bounded value."""

NEGATIVE_VALUE = re.compile(r'^-[0-9.][0-9.eE+-]*(,[-+]?[0-9.][0-9.eE+-]*)*$')
"""A command-line word that is a negative Lambda value (L or L1,...,Ln), not an option."""

Lambda = tuple[float, ...]
"""Lambda's diagonal as given: one value (every joint) or one per joint."""


@dataclass(frozen=True)
class SweepPoint:
    """One run of the sweep.

    Attributes:
        lambdas: Diagonal of Lambda of eq. (8): one value for every joint, or one per joint.
        epsilon: Boundary-layer width of eqs. (17), (27), (28) [rad]; None for the file's.

    """

    lambdas: Lambda
    epsilon: float | None = None


@dataclass(frozen=True)
class SweepSettings:
    """What every run of a sweep shares besides its point.

    Attributes:
        params: The params file of the scenario.
        duration: Simulated time [s]; None for the file's.
        window: Width of the windows of the worst |e| per window [s], > 0.
        delay: The command delay model of the plant; None for the file's.

    """

    params: Path
    duration: float | None = None
    window: float = DEFAULT_WINDOW
    delay: DelayModel | None = None


@dataclass(frozen=True)
class SweepRow:
    """The figures of one run (the batch's study metrics, docs/studies.md; nan once diverged).

    Attributes:
        lambdas: Diagonal of Lambda.
        epsilon: Boundary-layer width [rad].
        rms_error: RMS of e over all joints and the whole run [rad].
        max_abs_error: max |e| over all joints and the whole run [rad].
        rms_error_after_change: RMS of e after the mass change [rad].
        fraction_sigma_within_epsilon: Share of the samples with ||sigma|| <= epsilon.
        torque_total_variation: TV of the torque, all joints [N m] (chattering).
        max_abs_torque: max |tau| [N m].
        diverged: True if the run ran away (|e_i| > 10 rad or a non-finite value).
        diverged_time: When it did [s] (nan if not).
        windows: max |e| over all joints per window of the sweep's `--window` [rad].

    """

    lambdas: Lambda
    epsilon: float
    rms_error: float
    max_abs_error: float
    rms_error_after_change: float
    fraction_sigma_within_epsilon: float
    torque_total_variation: float
    max_abs_torque: float
    diverged: bool
    diverged_time: float
    windows: tuple[float, ...]

    def growth(self) -> tuple[float, float, float, float]:
        """Return the worst |e| of the first, middle and last window and last / middle [rad].

        The middle window is window (W - 1) // 2 of W (the one that ends at half the run for
        an even W). With fewer than three windows, or a window without a number, the growth
        (the ratio) is nan.
        """
        windows = self.windows
        first, middle, last = windows[0], windows[(len(windows) - 1) // 2], windows[-1]
        if len(windows) < 3 or not all(math.isfinite(v) for v in windows) or middle <= 0.0:
            return first, middle, last, math.nan
        return first, middle, last, last / middle

    def bounded(self, tolerance: float = DEFAULT_TOLERANCE) -> bool:
        """Return True if the worst |e| per window has stopped growing: growth <= 1 + tol."""
        return not self.diverged and self.growth()[3] <= 1.0 + tolerance

    def sort_key(self) -> tuple[float, float]:
        """Lowest max |e| first, then lowest RMS e; diverged runs last."""
        return (self.max_abs_error if math.isfinite(self.max_abs_error) else math.inf,
                self.rms_error if math.isfinite(self.rms_error) else math.inf)


def parse_lambda(text: str) -> Lambda:
    """Return Lambda's diagonal from `L` (every joint) or `L1,...,Ln` (one per joint).

    Raises:
        argparse.ArgumentTypeError: If the text is not numbers with |L| < 1.

    """
    try:
        values = tuple(float(part) for part in text.split(','))
    except ValueError:
        values = ()
    if not values or not all(math.isfinite(v) and abs(v) < 1.0 for v in values):
        raise argparse.ArgumentTypeError(
            f'{text!r}: a Lambda value is L or L1,...,Ln (one per joint) with each |L| < 1')
    return values


def lambdas_for(lambdas: Lambda, joint_count: int) -> tuple[float, ...]:
    """Return Lambda's diagonal for `joint_count` joints (ValueError for another count)."""
    if len(lambdas) == 1:
        return lambdas * joint_count
    if len(lambdas) != joint_count:
        raise ValueError(f'Lambda value {_lambda_text(lambdas)} has {len(lambdas)} values; the '
                         f'arm has {joint_count} joints (give one value, or one per joint)')
    return lambdas


def window_samples(window: float, sample_time: float) -> int:
    """Return a window [s] in samples of Ts = `sample_time` [s], at least one."""
    return max(1, round(window / sample_time))


def evaluate(settings: SweepSettings, points: Sequence[SweepPoint]) -> list[SweepRow]:
    """Simulate the scenario of `settings` at each point, in one batch; return their rows.

    An arm the batch simulator cannot run (no batch dynamics for it yet) runs point after
    point with `simulate`, its metrics from the same accumulator (`study_metrics`).
    """
    plant, controller = load_scenario(settings.params)
    if settings.duration is not None:
        plant = replace(plant, duration=settings.duration)
    if settings.delay is not None:
        plant = replace(plant, delay=settings.delay)
    joints = plant.model.joint_count
    controllers = []
    for point in points:
        changes: dict[str, object] = {'lambdas': lambdas_for(point.lambdas, joints)}
        if point.epsilon is not None:
            changes['epsilon'] = point.epsilon
        controllers.append(replace(controller, gains=controller.gains.updated(**changes)))
    window = window_samples(settings.window, plant.sample_time)
    try:
        stack_models([plant.model])
    except RobotModelError:
        metrics, windows = _one_by_one(plant, controllers, window)
    else:
        result = simulate_batch([plant] * len(points), controllers, window_samples=window)
        metrics, windows = result.metrics, result.window_max_abs_error
    assert windows is not None
    return [SweepRow(
        lambdas=point.lambdas, epsilon=config.gains.epsilon,
        rms_error=float(metrics['rms_error'][i]),
        max_abs_error=float(metrics['max_abs_error'][i]),
        rms_error_after_change=float(metrics['rms_error_after_change'][i]),
        fraction_sigma_within_epsilon=float(metrics['fraction_sigma_within_epsilon'][i]),
        torque_total_variation=float(metrics['torque_total_variation'][i]),
        max_abs_torque=float(metrics['max_abs_torque'][i]),
        diverged=bool(metrics['diverged'][i]), diverged_time=float(metrics['diverged_time'][i]),
        windows=tuple(float(v) for v in windows[i]),
    ) for i, (point, config) in enumerate(zip(points, controllers))]


def _one_by_one(plant: PlantConfig, controllers: Sequence[ControllerConfig],
                window: int) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Run each controller with `simulate`; return the study metrics and window maxima."""
    rows, windows = [], []
    for controller in controllers:
        trajectory = simulate(plant, controller).trajectory
        count = len(trajectory.t)
        change = trajectory.mass_change_time
        accumulator = StudyMetricsAccumulator(
            plant.sample_time, [trajectory.epsilon], [count],
            [NO_CHANGE if change is None else round(change / plant.sample_time)],
            window_samples=window)
        accumulator.add_runs(trajectory.error.T[:, np.newaxis], trajectory.sigma.T[:, np.newaxis],
                             trajectory.tau.T[:, np.newaxis], np.asarray(trajectory.t))
        rows.append(accumulator.result())
        maxima = accumulator.window_maxima()
        assert maxima is not None
        windows.append(maxima[0])
    metrics = {name: np.concatenate([row[name] for row in rows]) for name in rows[0]}
    return metrics, np.array(windows)


def run_sweep(settings: SweepSettings, points: Sequence[SweepPoint],
              jobs: int = 1) -> list[SweepRow]:
    """Run the sweep in up to `jobs` processes (one batch each); rows lowest max |e| first."""
    parts = np.array_split(np.arange(len(points)), max(1, min(jobs, len(points))))
    chunks = [[points[i] for i in part] for part in parts if len(part)]
    if len(chunks) == 1:
        rows = evaluate(settings, chunks[0])
    else:
        with ProcessPoolExecutor(max_workers=len(chunks)) as pool:
            rows = [row for chunk in pool.map(evaluate, [settings] * len(chunks), chunks)
                    for row in chunk]
    return sorted(rows, key=SweepRow.sort_key)


def _lambda_text(lambdas: Lambda) -> str:
    if all(value == lambdas[0] for value in lambdas):
        return f'{lambdas[0]:g}'
    return ', '.join(f'{value:g}' for value in lambdas)


def _number(value: float, digits: int = 4) -> str:
    return f'{value:.{digits}g}' if math.isfinite(value) else 'nan'


def format_table(rows: Sequence[SweepRow], with_epsilon: bool = False,
                 tolerance: float = DEFAULT_TOLERANCE) -> str:
    """Markdown table of sweep rows: the run's metrics and the growth of the worst |e|."""
    epsilon_head, epsilon_rule = ('epsilon [rad] | ', '---:|') if with_epsilon else ('', '')
    lines = [f'| Lambda | {epsilon_head}RMS e [rad] | max abs e [rad] | '
             'RMS e after change [rad] | share of ‖sigma‖ <= eps | TV(tau) [N m] | '
             'max abs tau [N m] | max abs e first / middle / last window [rad] | growth | '
             'bounded |',
             f'|---:|{epsilon_rule}---:|---:|---:|---:|---:|---:|---:|---:|:---|']
    for row in rows:
        first, middle, last, ratio = row.growth()
        if row.diverged:
            verdict = f'diverged at {row.diverged_time:g} s'
        elif math.isnan(ratio):
            verdict = '-'
        else:
            verdict = 'yes' if row.bounded(tolerance) else 'no'
        epsilon = f'{row.epsilon:g} | ' if with_epsilon else ''
        lines.append(
            f'| {_lambda_text(row.lambdas)} | {epsilon}{_number(row.rms_error)} | '
            f'{_number(row.max_abs_error)} | {_number(row.rms_error_after_change)} | '
            f'{row.fraction_sigma_within_epsilon:.3f} | '
            f'{_number(row.torque_total_variation)} | {_number(row.max_abs_torque)} | '
            f'{_number(first, 3)} / {_number(middle, 3)} / {_number(last, 3)} | '
            f'{_number(ratio, 3)} | {verdict} |')
    return '\n'.join(lines)


def format_windows(rows: Sequence[SweepRow], window: float, with_epsilon: bool = False) -> str:
    """Markdown table of the worst |e| [rad] per window of `window` seconds, one row per run."""
    count = max(len(row.windows) for row in rows)
    heads = [f'{w * window:g}-{(w + 1) * window:g} s' for w in range(count)]
    epsilon_head, epsilon_rule = ('epsilon [rad] | ', '---:|') if with_epsilon else ('', '')
    lines = [f'| Lambda | {epsilon_head}' + ' | '.join(heads) + ' |',
             f'|---:|{epsilon_rule}' + '---:|' * count]
    for row in rows:
        epsilon = f'{row.epsilon:g} | ' if with_epsilon else ''
        cells = ' | '.join(_number(v, 3) for v in row.windows)
        lines.append(f'| {_lambda_text(row.lambdas)} | {epsilon}{cells} |')
    return '\n'.join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: run the sweep and print the tables."""
    parser = argparse.ArgumentParser(prog='python -m dsmc_ros.cli.sweep', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    # A negative per-joint value such as -0.5,-0.6 is a value, not an option (argparse takes
    # only plain negative numbers for values by default).
    parser._negative_number_matcher = NEGATIVE_VALUE
    parser.add_argument('--params', required=True, type=Path)
    parser.add_argument('--values', type=parse_lambda, nargs='+',
                        default=[parse_lambda(v) for v in DEFAULT_VALUES],
                        help='Lambda values: L for every joint or L1,...,Ln one per joint, '
                        '|L| < 1')
    parser.add_argument('--epsilon', type=float, nargs='+', default=None,
                        help="boundary-layer widths [rad], each with every Lambda (the file's)")
    parser.add_argument('--duration', type=float, default=None, help='simulated time [s]')
    parser.add_argument('--window', type=float, default=DEFAULT_WINDOW,
                        help=f'window of the worst |e| per window [s] ({DEFAULT_WINDOW:g})')
    parser.add_argument('--delay', type=int, default=None,
                        help="command_delay of the plant [samples] (the file's)")
    parser.add_argument('--miss-probability', type=float, default=None,
                        help="command_miss_probability of the plant (the file's)")
    parser.add_argument('--seed', type=int, default=None,
                        help="command_miss_seed of the plant (the file's)")
    parser.add_argument('--tolerance', type=float, default=DEFAULT_TOLERANCE,
                        help='a value is bounded if growth <= 1 + tolerance '
                        f'({DEFAULT_TOLERANCE:g})')
    parser.add_argument('--jobs', type=int, default=os.cpu_count() or 1)
    args = parser.parse_args(argv)
    for name in ('duration', 'window'):
        value = getattr(args, name)
        if value is not None and not (math.isfinite(value) and value > 0.0):
            parser.error(f'--{name} must be finite and > 0, got {value!r}')
    if args.epsilon is not None and not all(math.isfinite(e) and e > 0.0 for e in args.epsilon):
        parser.error(f'--epsilon values must be finite and > 0, got {args.epsilon}')
    try:
        plant, _ = load_scenario(args.params)
        delay = None
        if (args.delay, args.miss_probability, args.seed) != (None, None, None):
            current = plant.delay
            delay = DelayModel(
                current.delay if args.delay is None else args.delay,
                current.miss_probability if args.miss_probability is None
                else args.miss_probability,
                current.seed if args.seed is None else args.seed)
        settings = SweepSettings(args.params, args.duration, args.window, delay)
        epsilons = [None] if args.epsilon is None else args.epsilon
        points = [SweepPoint(v, e) for e in epsilons for v in args.values]
        start = time.monotonic()
        rows = run_sweep(settings, points, max(1, args.jobs))
    except (ConfigError, ValueError) as error:
        print_error('sweep', str(error))
        return 2
    model = plant.delay if delay is None else delay
    duration = plant.duration if args.duration is None else args.duration
    print(f'sweep: {len(points)} runs of {duration:g} s at Ts = {plant.sample_time:g} s, '
          f'command_delay {model.delay}, miss probability {model.miss_probability:g} '
          f'(seed {model.seed}), in {time.monotonic() - start:.0f} s', file=sys.stderr)
    with_epsilon = args.epsilon is not None
    print(format_table(rows, with_epsilon, args.tolerance))
    print(f'\nworst |e| per window of {args.window:g} s [rad]:\n')
    print(format_windows(rows, args.window, with_epsilon))
    bounded = [row for row in rows if row.bounded(args.tolerance)]
    best = bounded[0] if bounded else rows[0]
    epsilon = f', epsilon = {best.epsilon:g}' if with_epsilon else ''
    print(f'\nbest: Lambda = {_lambda_text(best.lambdas)}{epsilon} '
          + ('(lowest max |e| over all joints and the whole run among the bounded values)'
             if bounded else '(lowest max |e| over all joints and the whole run; no value '
             'is bounded, or the run has fewer than three windows)'))
    return 0


if __name__ == '__main__':
    sys.exit(main())
