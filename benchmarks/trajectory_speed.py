#!/usr/bin/env python3
"""Cost of the trajectory reference per sample, against a lockstep sample (issue 17).

    python benchmarks/trajectory_speed.py [--points 1000] [--joints 6] [--sample-time 0.001]
                                          [--repeat 3] [--memory]

Builds a quintic trajectory (positions, velocities and accelerations at every point) of
--points points 10 ms apart for --joints joints, takes it with a `TrajectoryManager`, and
samples it over its whole duration on the grid t_k = k Ts as the controller node would: per
sample the reference at k (qd, dqd, ddqd) and qd(k+1), through

- the scalar path: two `TrajectoryManager.sample` calls;
- the block path: two `TrajectoryReferenceTable.at` calls (1,024 samples per evaluation);

the tolerance evaluator's `update` per sample, and a flood: a new one-point trajectory
submitted before every sample. It prints the best of --repeat runs in us
per sample and as a share of a lockstep sample (LOCKSTEP_SAMPLE_US, about what one costs
through ROS today, docs/performance.md); the goal is at most 10 %. --memory also measures
(tracemalloc) the largest trajectory accepted, MAX_TRAJECTORY_POINTS points.
"""
from __future__ import annotations

import argparse
from array import array
from pathlib import Path
import sys
import time
import tracemalloc

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dsmc_ros.core.reference import ReferenceTable, SinusoidReference  # noqa: E402
from dsmc_ros.core.trajectory_manager import (  # noqa: E402
    TrajectoryManager, TrajectoryReferenceTable)
from dsmc_ros.core.trajectory_points import (  # noqa: E402
    JointTrajectory, MAX_TRAJECTORY_POINTS, TrajectoryPoint, TrajectoryRules)
from dsmc_ros.core.trajectory_spline import HoldReference  # noqa: E402
from dsmc_ros.core.trajectory_tolerances import (  # noqa: E402
    ToleranceEvaluator, tolerances_from_constraints)
import numpy as np  # noqa: E402

LOCKSTEP_SAMPLE_US = 400.0
"""A lockstep sample through ROS costs about 300-600 us today (docs/performance.md)."""
GOAL_SHARE = 0.10
"""Issue 17: sampling the trajectory costs at most 10 % of a lockstep sample."""


def quintic_trajectory(points: int, joints: int, spacing: float = 0.01,
                       seed: int = 1) -> JointTrajectory:
    """Smooth random waypoints with velocities and accelerations; the last one at rest."""
    rng = np.random.default_rng(seed)
    times = spacing * np.arange(1, points + 1)
    phases = rng.uniform(0.0, 2.0 * np.pi, joints)
    angle = 2.0 * np.pi * 0.2 * times[:, np.newaxis] + phases
    positions = 0.5 * np.sin(angle)
    velocities = 0.5 * 2.0 * np.pi * 0.2 * np.cos(angle)
    accelerations = -(2.0 * np.pi * 0.2) ** 2 * positions
    velocities[-1] = 0.0
    return JointTrajectory(tuple(f'joint{i + 1}' for i in range(joints)), [
        TrajectoryPoint(float(t), array('d', p), array('d', v), array('d', a))
        for t, p, v, a in zip(times, positions, velocities, accelerations)])


def best(function, repeat: int) -> float:
    """Best wall time of `repeat` calls [s]."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--points', type=int, default=1000)
    parser.add_argument('--joints', type=int, default=6)
    parser.add_argument('--sample-time', type=float, default=0.001)
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument('--memory', action='store_true',
                        help=f'also measure a {MAX_TRAJECTORY_POINTS}-point trajectory')
    args = parser.parse_args(argv)
    trajectory = quintic_trajectory(args.points, args.joints)
    names = tuple(trajectory.joint_names)
    rules = TrajectoryRules(names)
    sample_time = args.sample_time

    def manager() -> TrajectoryManager:
        return TrajectoryManager(rules, sample_time, HoldReference([0.0] * len(names)))

    take = best(lambda: manager().submit(trajectory, 0), args.repeat)
    reference = manager()
    reference.submit(trajectory, 0)
    samples = int(round((trajectory.points[-1].time_from_start + 0.5) / sample_time))

    def scalar() -> None:
        sample = reference.sample
        for k in range(samples):
            sample(k * sample_time)
            sample((k + 1) * sample_time)

    def block() -> None:
        table = TrajectoryReferenceTable(reference)
        at = table.at
        for k in range(samples):
            at(k)
            at(k + 1)

    judge = ToleranceEvaluator(tolerances_from_constraints(names, {
        name: {'trajectory': 0.1, 'goal': 0.01} for name in names}), names, sample_time)
    zeros = [0.0] * len(names)
    active = [reference.active(k) for k in range(samples)]

    def evaluate() -> None:
        judge.__init__(judge.tolerances, names, sample_time)
        update = judge.update
        for k in range(samples):
            update(k, active[k], zeros, zeros)

    def sinusoid() -> None:  # today's reference, for comparison
        table = ReferenceTable(SinusoidReference(), sample_time)
        at = table.at
        for k in range(samples):
            at(k)
            at(k + 1)

    flood = JointTrajectory(names, [TrajectoryPoint(0.5, [0.1] * len(names),
                                                    [0.0] * len(names), [0.0] * len(names))])
    flood_samples = 2000

    def flooded() -> None:  # a new one-point trajectory before every sample
        flooding = manager()
        table = TrajectoryReferenceTable(flooding)
        for k in range(flood_samples):
            flooding.submit(flood, k)
            table.at(k)
            table.at(k + 1)

    rows = []
    for label, function in (('scalar: 2 x TrajectoryManager.sample', scalar),
                            ('block: 2 x TrajectoryReferenceTable.at', block),
                            ('ToleranceEvaluator.update', evaluate),
                            ("today: 2 x ReferenceTable.at (paper's sinusoid)", sinusoid)):
        per_sample = best(function, args.repeat) / samples * 1e6
        rows.append((label, per_sample))
    rows.append(('flood: submit a 1-point trajectory + 2 x at',
                 best(flooded, args.repeat) / flood_samples * 1e6))
    print(f'{args.joints}-joint quintic trajectory, {args.points} points, {samples} samples '
          f'at Ts = {sample_time:g} s (best of {args.repeat})')
    print(f'  submit (validate, build the spline): {take * 1e3:.2f} ms')
    for label, per_sample in rows:
        share = per_sample / LOCKSTEP_SAMPLE_US
        verdict = ('within' if share <= GOAL_SHARE else 'OVER') + ' the 10 % goal'
        if label.startswith('flood'):
            verdict = 'the goal is for sampling; a node takes the newest trajectory per sample'
        print(f'  {label:<48} {per_sample:6.2f} us/sample = {100 * share:5.2f} % of a '
              f'{LOCKSTEP_SAMPLE_US:.0f} us lockstep sample ({verdict})')
    if args.memory:
        big = quintic_trajectory(MAX_TRAJECTORY_POINTS, args.joints, spacing=0.001)
        tracemalloc.start()
        held = manager()
        start = time.perf_counter()
        held.submit(big, 0)
        took = time.perf_counter() - start
        kept, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        print(f'  {MAX_TRAJECTORY_POINTS} points: submit {took:.2f} s, peak {peak / 2**20:.1f} '
              f'MiB while taking it, {kept / 2**20:.1f} MiB kept by the manager (the '
              'message-like input, built before, not counted)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
