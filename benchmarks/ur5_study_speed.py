#!/usr/bin/env python3
"""The UR5 part of benchmarks/study_speed.py: a batch of URDF arms beside per-scenario loops.

    python benchmarks/ur5_study_speed.py [--ur5-count 1000] [--ur5-samples 1000]
                                         [--ur5-scalar-scenarios 10] [--ur5-laws ...]

The scenarios: the UR5 (config/robots/ur5.urdf) on sinusoids of all six joints with per-joint
gains (benchmarks/robot_model_speed.py's scenario) at Ts = 1 ms, each scenario with its own
payload picked up at tool0 halfway through: 0 to 5 kg with a centre-of-mass offset of up to
5 cm, laws (28) and (16) (the nominal model is the UR5 without payload; u_eq is one RNEA per
sample). For each law, in the same run:

1. `simulate_batch` on --ur5-count scenarios of --ur5-samples samples (the batch rigid-body
   kernels, compiled where numba imports), its set-up (a pinocchio model per payload, their
   body inertias) included;
2. the per-scenario loop the batch replaces: `simulate` (pinocchio's aba in the RK4 plant step,
   rnea for u_eq) on --ur5-scalar-scenarios of them one after another;
3. a bare per-scenario loop of the same pinocchio calls without a controller: per sample an
   RK4 step of four pin.aba with the NumPy stage arithmetic (and one pin.rnea for law (16)),
   the torque held at zero.

It prints scenario-samples/s and their ratios (the issue's target: at least 10 times the
per-scenario loop at 1,000 UR5 scenarios), the batch metrics' largest relative difference from
compute_metrics of the simulate trajectories (must be <= 1e-7), and the peak memory per
scenario of batches of one and two times --ur5-samples (tracemalloc: the metrics are
accumulated while stepping, so it must not grow with the duration). Times are CPU times of
this process (the machine may be shared), best of two runs; numba's compilation is done
before the timing and printed apart. Then the dynamics alone: the batch plant step and batch
RNEA per scenario against one PinocchioModel plant step and one pin.rnea call, for the
compiled and the NumPy kernels. Exit status 1 if the metrics differ.
"""
from __future__ import annotations

import argparse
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
from dsmc_ros.core.robot_model import (  # noqa: E402
    load_urdf_model, MassChange, PointPayload, stack_models)
from dsmc_ros.core.simulation import simulate  # noqa: E402
from dsmc_ros.core.study_metrics import STUDY_METRIC_NAMES  # noqa: E402
from dsmc_ros.core.urdf_batch import (  # noqa: E402
    compiled_kernels_available, KERNELS_VARIABLE, stack_pinocchio_models)
from dsmc_ros.results.metrics import compute_metrics  # noqa: E402
import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402
from robot_model_speed import UR5_REFERENCE, ur5_scenario  # noqa: E402

TARGET_COUNT = 1000
TARGET_SPEEDUP = 10.0
METRIC_TOLERANCE = 1e-7


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add this benchmark's options to a parser."""
    parser.add_argument('--ur5-count', type=int, default=TARGET_COUNT)
    parser.add_argument('--ur5-samples', type=int, default=1000)
    parser.add_argument('--ur5-scalar-scenarios', type=int, default=10)
    parser.add_argument('--ur5-laws', nargs='+', default=[Law.MODEL_FREE_DSMC.value,
                                                          Law.DSMC.value],
                        choices=[law.value for law in Law])


def scenarios(robot, law: Law, samples: int, count: int) -> tuple[list, list]:  # noqa: ANN001
    """Return `count` UR5 scenarios, payloads from 0 to 5 kg at tool0 from half-time."""
    rng = np.random.default_rng(19)
    plants, controllers = [], []
    duration = samples * 1e-3
    for index in range(count):
        plant, controller = ur5_scenario(robot, law, 1e-3, duration)
        mass = 5.0 * index / max(1, count - 1) or 1e-3
        offset = tuple(float(v) for v in rng.uniform(-0.05, 0.05, 3))
        plants.append(type(plant)(**{**plant.__dict__, 'mass_change': MassChange(
            payloads=(PointPayload('tool0', mass, offset),))}))
        controllers.append(controller)
    return plants, controllers


def cpu_time(run) -> float:  # noqa: ANN001
    """Return the least CPU time of two calls of run()."""
    best = math.inf
    for _ in range(2):
        started = time.process_time()
        run()
        best = min(best, time.process_time() - started)
    return best


def bare_loop(robot, samples: int, law: Law) -> float:  # noqa: ANN001
    """Return the CPU time of one scenario's bare loop of pinocchio calls (module docstring)."""
    model = robot.pinocchio_model
    data = model.createData()
    aba, rnea = pin.aba, pin.rnea
    position, velocity, _ = UR5_REFERENCE.evaluate(0.0)
    q, dq, tau = position.copy(), velocity.copy(), np.zeros(6)
    h, half = 1e-3, 0.5e-3
    model_based = law is not Law.MODEL_FREE_DSMC
    started = time.process_time()
    for _ in range(samples):
        if model_based:
            rnea(model, data, q, dq, tau)
        a1 = aba(model, data, q, dq, tau)
        q2, v2 = q + half * dq, dq + half * a1
        a2 = aba(model, data, q2, v2, tau)
        q3, v3 = q + half * v2, dq + half * a2
        a3 = aba(model, data, q3, v3, tau)
        q4, v4 = q + h * v3, dq + h * a3
        a4 = aba(model, data, q4, v4, tau)
        q = q + h / 6.0 * (dq + 2.0 * v2 + 2.0 * v3 + v4)
        dq = dq + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    return time.process_time() - started


def largest_difference(batch, trajectories) -> float:  # noqa: ANN001
    """Return the largest relative difference of batch metrics from compute_metrics."""
    worst = 0.0
    for index, trajectory in enumerate(trajectories):
        expected = compute_metrics(trajectory)['study_metrics']
        for name in STUDY_METRIC_NAMES:
            a = float(batch.metrics[name][index])
            b = math.nan if expected[name] is None else float(expected[name])
            if math.isfinite(b) and b != 0.0:
                worst = max(worst, abs(a - b) / abs(b))
            elif not (a == b or (math.isnan(b) and not math.isfinite(a))):
                worst = math.inf
    return worst


def memory_per_scenario(plants, controllers) -> float:  # noqa: ANN001
    """Return the peak traced memory of one batch run per scenario [KiB]."""
    tracemalloc.start()
    simulate_batch(plants, controllers)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak / len(plants) / 1024


def dynamics_alone(robot, count: int) -> None:  # noqa: ANN001
    """Print the batch plant step and RNEA per scenario beside the scalar pinocchio calls."""
    rng = np.random.default_rng(3)
    models = [robot.with_mass_change(MassChange(payloads=(PointPayload('tool0', m),)))
              for m in rng.uniform(0.1, 5.0, count)]
    q, dq = rng.uniform(-2, 2, (6, count)), rng.uniform(-1, 1, (6, count))
    tau = np.zeros((6, count))
    step = robot.make_plant_step(1e-3)
    flat = [(*q[:, s], *dq[:, s], *tau[:, s]) for s in range(count)]
    scalar_step = cpu_time(lambda: [step(*values) for values in flat]) / count
    model, data = robot.pinocchio_model, robot.pinocchio_model.createData()
    columns = [(np.ascontiguousarray(q[:, s]), np.ascontiguousarray(dq[:, s])) for s in
               range(count)]
    scalar_rnea = cpu_time(lambda: [pin.rnea(model, data, a, b, b) for a, b in columns]) / count
    print(f'dynamics alone, {count:,} scenarios, per scenario: PinocchioModel plant step '
          f'{1e6 * scalar_step:.2f} us, pin.rnea {1e6 * scalar_rnea:.2f} us')
    for compiled in ([True] if compiled_kernels_available() else []) + [False]:
        batch = stack_pinocchio_models(models, compiled=compiled)
        batch_step = batch.make_plant_step(1e-3)
        state = np.vstack((q, dq))
        batch_step(state, tau)
        batch.inverse_dynamics(q, dq, tau)
        repeat = 20 if compiled else 2
        step_time = cpu_time(lambda: [batch_step(state, tau) for _ in range(repeat)])
        rnea_time = cpu_time(lambda: [batch.inverse_dynamics(q, dq, tau)
                                      for _ in range(repeat)])
        step_time, rnea_time = step_time / repeat / count, rnea_time / repeat / count
        print(f'  {"compiled" if compiled else "NumPy"} kernels: batch plant step '
              f'{1e6 * step_time:.3f} us ({scalar_step / step_time:.1f}x), batch RNEA '
              f'{1e6 * rnea_time:.3f} us ({scalar_rnea / rnea_time:.1f}x)')


def run(args: argparse.Namespace) -> int:
    """Run the UR5 benchmark (module docstring) and print its figures."""
    robot = load_urdf_model(ROOT / 'config' / 'robots' / 'ur5.urdf')
    kernels = ('compiled (numba)' if compiled_kernels_available()
               and os.environ.get(KERNELS_VARIABLE, '') != 'numpy' else 'NumPy')
    print(f'UR5 (config/robots/ur5.urdf), {args.ur5_count:,} scenarios of {args.ur5_samples} '
          f'samples at Ts = 1 ms, a payload of 0 to 5 kg at tool0 each from half-time; '
          f'{kernels} batch kernels; load average {os.getloadavg()[0]:.1f}')
    started = time.process_time()
    warm_plants, warm_controllers = scenarios(robot, Law.DSMC, 10, 3)
    simulate_batch(warm_plants, warm_controllers)
    print(f'  warm-up (numba compiles on first use, or loads its disk cache): '
          f'{time.process_time() - started:.1f} s')
    worst_difference = 0.0
    for law in (Law(value) for value in args.ur5_laws):
        plants, controllers = scenarios(robot, law, args.ur5_samples, args.ur5_count)
        few = args.ur5_scalar_scenarios
        chosen = np.linspace(0, args.ur5_count - 1, few).round().astype(int)
        trajectories = []

        def scalar_runs() -> None:
            trajectories[:] = [simulate(plants[i], controllers[i]).trajectory for i in chosen]

        scalar = cpu_time(scalar_runs) / (few * args.ur5_samples)
        bare = min(bare_loop(robot, args.ur5_samples, law) for _ in range(2)) / args.ur5_samples
        batch_time = cpu_time(lambda: simulate_batch(plants, controllers))
        per_sample = batch_time / (args.ur5_count * args.ur5_samples)
        # the batch's set-up: a pinocchio model per payload (with_mass_change) and the stacks
        set_up = cpu_time(lambda: stack_models([p.robot.with_mass_change(p.scheduled_change)
                                                for p in plants]))
        stepping = (batch_time - set_up) / (args.ur5_count * args.ur5_samples)
        check = simulate_batch([plants[i] for i in chosen], [controllers[i] for i in chosen])
        difference = largest_difference(check, trajectories)
        worst_difference = max(worst_difference, difference)
        speedup = scalar / per_sample
        print(f'  law {law.value} eq. {law.equation}:')
        print(f'    simulate, one scenario after another: {1 / scalar:,.0f} scenario-samples/s '
              f'({1e6 * scalar:.1f} us each)')
        print(f'    bare loop of pinocchio calls (4 aba per RK4 step'
              f'{" + 1 rnea" if law is not Law.MODEL_FREE_DSMC else ""}, no controller): '
              f'{1 / bare:,.0f} scenario-samples/s ({1e6 * bare:.1f} us each)')
        print(f'    simulate_batch, {args.ur5_count:,} scenarios: {1 / per_sample:,.0f} '
              f'scenario-samples/s ({1e6 * per_sample:.2f} us each, {batch_time:.2f} s): '
              f'{speedup:.1f}x simulate, {bare / per_sample:.1f}x the bare loop')
        print(f'      of which set-up {set_up:.2f} s ({1e3 * set_up / args.ur5_count:.2f} ms per '
              f'scenario, once per batch); the stepping alone {1 / stepping:,.0f} '
              f'scenario-samples/s, {scalar / stepping:.1f}x simulate')
        print(f'    batch metrics against compute_metrics(simulate), {few} scenarios: largest '
              f'relative difference {difference:.1e}')
        if args.ur5_count == TARGET_COUNT:
            print(f'    issue target, at {TARGET_COUNT:,} scenarios at least {TARGET_SPEEDUP:g}x '
                  f'the per-scenario loop (simulate): '
                  f'{"met" if speedup >= TARGET_SPEEDUP else "not met"} ({speedup:.1f}x)')
    memory = []
    for samples in (args.ur5_samples // 4, args.ur5_samples // 2):
        plants, controllers = scenarios(robot, Law.DSMC, samples, args.ur5_count)
        memory.append((samples, memory_per_scenario(plants, controllers)))
    print('  peak memory per scenario (law dsmc): ' + ', '.join(
        f'{kib:.1f} KiB at {samples} samples' for samples, kib in memory))
    dynamics_alone(robot, args.ur5_count)
    print(f'  load average after: {os.getloadavg()[0]:.1f}')
    return 0 if worst_difference <= METRIC_TOLERANCE else 1


def main() -> int:
    """Run the UR5 part alone."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(parser)
    return run(parser.parse_args())


if __name__ == '__main__':
    sys.exit(main())
