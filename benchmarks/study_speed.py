#!/usr/bin/env python3
"""Scenario-samples per second of the batch simulator beside the scalar `simulate`.

    python benchmarks/study_speed.py [--params config/paper.yaml] [--samples 2000]
                                     [--counts 1 100 1000 10000] [--law model_free_dsmc]
                                     [--scalar-scenarios 50] [--repeat 3]
                                     [--robots paper ur5] [--ur5-count 1000]
                                     [--ur5-samples 1000] [--ur5-scalar-scenarios 10]

Both robots in one run (--robots): the paper's arm (the closed form of eq. (29)) first, then
the UR5 from config/robots/ur5.urdf (batch rigid-body dynamics, `urdf_batch`); the UR5 part is
benchmarks/ur5_study_speed.py's `run` (its docstring says what it measures).

The paper's arm: the scenarios are the params file's, each with its own payload after a change
halfway through (mass_change_m1 from 1 to 2.5 kg), `--samples` samples each. For each batch
size N it times `dsmc_ros.core.batch.simulate_batch` on N scenarios (best of --repeat) and, in
the same run, `dsmc_ros.core.simulation.simulate` on --scalar-scenarios of them one after
another, and prints scenario-samples per second of both and their ratio. Memory per scenario is
the peak of the memory NumPy and Python allocate during a batch (tracemalloc, in a separate
untimed run) divided by N. The scalar scenarios' batch metrics must equal compute_metrics of
their simulate trajectories to 1e-9 (relative). Target (issue 13): at 1,000 scenarios at least
10 times the scalar simulator's scenario-samples per second.
"""
from __future__ import annotations

import argparse
from dataclasses import replace
import math
import os
from pathlib import Path
import sys
import time
import tracemalloc

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dsmc_ros.core.batch import simulate_batch  # noqa: E402
from dsmc_ros.core.laws import Law  # noqa: E402
from dsmc_ros.core.simulation import simulate  # noqa: E402
from dsmc_ros.core.study_metrics import STUDY_METRIC_NAMES  # noqa: E402
from dsmc_ros.params import load_scenario  # noqa: E402
from dsmc_ros.results.metrics import compute_metrics  # noqa: E402
import ur5_study_speed  # noqa: E402

TARGET_COUNT = 1000
TARGET_SPEEDUP = 10.0


def scenarios(params: Path, samples: int, count: int, law: str) -> tuple[list, list]:
    """Return `count` plants and controllers: the params file's, payloads spread over a range."""
    plant, controller = load_scenario(params)
    controller = replace(controller, gains=controller.gains.updated(law=Law(law)))
    duration = samples * plant.sample_time
    plants = [replace(plant, duration=duration, mass_change_time=duration / 2,
                      mass_change_m1=1.0 + 1.5 * i / max(1, count - 1)) for i in range(count)]
    return plants, [controller] * count


def main() -> int:
    """Run the benchmark and print its figures."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--params', type=Path, default=ROOT / 'config' / 'paper.yaml')
    parser.add_argument('--samples', type=int, default=2000)
    parser.add_argument('--counts', type=int, nargs='+', default=[1, 100, 1000, 10000])
    parser.add_argument('--law', default=Law.MODEL_FREE_DSMC.value,
                        choices=[law.value for law in Law])
    parser.add_argument('--scalar-scenarios', type=int, default=50)
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument('--robots', nargs='+', default=['paper', 'ur5'], choices=['paper', 'ur5'])
    ur5_study_speed.add_arguments(parser)
    args = parser.parse_args()
    status = 0
    if 'paper' in args.robots:
        status = paper_arm(args)
    if 'ur5' in args.robots:
        print()
        status = max(status, ur5_study_speed.run(args))
    return status


def paper_arm(args: argparse.Namespace) -> int:
    """Run the paper's arm part (module docstring) and print its figures."""
    print(f'load average before: {" ".join(f"{v:.2f}" for v in os.getloadavg())}; '
          f'{args.params.name}, law {args.law}, {args.samples} samples per scenario')

    plants, controllers = scenarios(args.params, args.samples, args.scalar_scenarios, args.law)
    started = time.perf_counter()
    trajectories = [simulate(p, c).trajectory for p, c in zip(plants, controllers)]
    scalar_time = time.perf_counter() - started
    scalar_rate = args.scalar_scenarios * args.samples / scalar_time
    print(f'scalar simulate: {args.scalar_scenarios} scenarios in {scalar_time:.3f} s: '
          f'{scalar_rate:,.0f} scenario-samples/s ({1e6 / scalar_rate:.2f} us each)')
    batch = simulate_batch(plants, controllers)
    worst = 0.0
    for index, trajectory in enumerate(trajectories):
        expected = compute_metrics(trajectory)['study_metrics']
        for name in STUDY_METRIC_NAMES:
            a = float(batch.metrics[name][index])
            b = math.nan if expected[name] is None else float(expected[name])  # None: nan, inf
            if math.isfinite(b) and b != 0.0:
                worst = max(worst, abs(a - b) / abs(b))
            elif not (a == b or (math.isnan(b) and not math.isfinite(a))):
                worst = math.inf
    print(f'batch metrics against compute_metrics(simulate): largest relative difference '
          f'{worst:.1e}')

    print(f'\n| scenarios | best of {args.repeat} [s] | scenario-samples/s | per sample [us] | '
          'vs scalar | memory per scenario [KiB] |')
    print('|---:|---:|---:|---:|---:|---:|')
    speedups = {}
    for count in args.counts:
        plants, controllers = scenarios(args.params, args.samples, count, args.law)
        timings = []
        for _ in range(max(1, args.repeat if count * args.samples <= 2e7 else 1)):
            started = time.perf_counter()
            simulate_batch(plants, controllers)
            timings.append(time.perf_counter() - started)
        best = min(timings)
        rate = count * args.samples / best
        tracemalloc.start()
        simulate_batch(plants, controllers)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        speedups[count] = rate / scalar_rate
        print(f'| {count:,} | {best:.3f} | {rate:,.0f} | {1e6 / rate:.3f} | '
              f'{rate / scalar_rate:.1f}x | {peak / count / 1024:.1f} |')
    print(f'\nload average after: {" ".join(f"{v:.2f}" for v in os.getloadavg())}')
    if TARGET_COUNT in speedups:
        met = speedups[TARGET_COUNT] >= TARGET_SPEEDUP
        print(f'issue target, at {TARGET_COUNT:,} scenarios at least {TARGET_SPEEDUP:g}x the '
              f'scalar scenario-samples/s: {"met" if met else "not met"} '
              f'({speedups[TARGET_COUNT]:.1f}x)')
    return 0 if worst <= 1e-9 else 1


if __name__ == '__main__':
    sys.exit(main())
