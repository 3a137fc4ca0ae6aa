#!/usr/bin/env python3
"""Per-sample cost of a URDF arm's closed loop (pinocchio) beside a bare RK4 loop of pin.aba.

    python benchmarks/robot_model_speed.py [--duration 12] [--sample-time 1e-3] [--repeat 3]
                                           [--paper-urdf-duration 12] [--paper-repeat 3]

1. The UR5 (config/robots/ur5.urdf) offline, `simulate` as dsmc_sim runs it: a sinusoidal
   reference for all six joints, per-joint gains, a 2 kg payload picked up at tool0 at half
   the duration (t = 6 s by default), laws model_free_dsmc (28) and dsmc (16) (the nominal
   model: the UR5 without the payload, u_eq one rnea per sample). Best of --repeat runs.
Times are CPU times of this process (the machine is shared), least of --repeat runs.

2. In the same run, the bare loop: the same number of RK4 steps, four pin.aba calls each and
   the stage arithmetic on NumPy arrays, nothing else (no controller, no recording, a
   constant torque). The issue's target: the closed loop at most 1.5 times the bare loop.
3. Where the time goes: the plant step alone and the controller's update alone over the
   same samples (replayed from the recorded run); the rest is the loop (reference rows,
   recording, tuples).
4. The paper's arm: the closed form (`simulate` of config/paper.yaml, as
   benchmarks/sim_speed.py) and the same arm from config/robots/paper_arm.urdf under
   pinocchio, --paper-urdf-duration seconds of the paper's scenario (default the full 12 s,
   120,000 samples, payload change at 6 s included), with the largest difference of the two
   runs' q (the issue: at most 1e-9 rad).

Exit status 1 if the two paper runs differ by more than 1e-9 rad.
"""
from __future__ import annotations

import argparse
from dataclasses import replace
import math
import os
from pathlib import Path
import sys
import time

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dsmc_ros.core.laws import ControllerGains, Law  # noqa: E402
from dsmc_ros.core.model import ArmParameters  # noqa: E402
from dsmc_ros.core.reference import SinusoidReference  # noqa: E402
from dsmc_ros.core.robot_model import (  # noqa: E402
    load_urdf_model, MassChange, PointPayload, RobotModel)
from dsmc_ros.core.scenario import ControllerConfig, PlantConfig  # noqa: E402
from dsmc_ros.core.simulation import make_controller, simulate  # noqa: E402
from dsmc_ros.params import load_scenario  # noqa: E402
import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

TARGET_RATIO = 1.5
"""The closed loop's cost per sample at most this times the bare RK4 loop's (issue 16)."""
PAPER_TOLERANCE = 1e-9
"""Largest |q| difference of the paper's scenario, pinocchio against the closed form [rad]."""
UR5_REFERENCE = SinusoidReference(
    offset=(0.0, -1.2, 1.2, -1.5, -1.57, 0.0), amplitude=(0.3,) * 6,
    frequency=(0.5, 0.4, 0.5, 0.6, 0.5, 0.7), phase=(0.0, 1.0, 2.0, 3.0, 4.0, 5.0))
"""All six joints on sinusoids around a bent pose [rad, Hz]."""
UR5_ETA = (30.0, 60.0, 30.0, 4.0, 2.5, 0.25)
"""eta_eq = eta_sm per joint [N m]: the wrists are light, the shoulder carries the arm."""


def ur5_scenario(robot: RobotModel, law: Law, sample_time: float,
                 duration: float) -> tuple[PlantConfig, ControllerConfig]:
    """Return the UR5 benchmark scenario (module docstring) for one law."""
    position, velocity, _ = UR5_REFERENCE.evaluate(0.0)
    plant = PlantConfig(
        joints=robot.joint_names, arm=ArmParameters(), sample_time=sample_time, substeps=1,
        initial_position=tuple(position.tolist()), initial_velocity=tuple(velocity.tolist()),
        duration=duration, mode='lockstep', command_timeout=1.0,
        mass_change_time=duration / 2, mass_change_m1=1.0, mass_change_m2=1.0,
        torque_limit=math.inf, robot=robot,
        mass_change=MassChange(payloads=(PointPayload('tool0', 2.0),)))
    gains = ControllerGains(law=law, eta_eq=UR5_ETA, eta_sm=UR5_ETA, epsilon=(0.01,) * 6,
                            lambdas=(-0.7,) * 6, torque_limit=robot.effort_limits)
    controller = ControllerConfig(joints=robot.joint_names, gains=gains,
                                  sample_time=sample_time, reference=UR5_REFERENCE,
                                  nominal=robot, state_timeout=1.0)
    return plant, controller


def best_of(repeat: int, run) -> tuple[float, object]:  # noqa: ANN001
    """Return the least CPU time of `repeat` calls of run() and the last result.

    CPU time of this process (time.process_time), not wall time: the machine is shared, and
    a busy neighbour stretches wall time but not the work done.
    """
    best, result = math.inf, None
    for _ in range(max(1, repeat)):
        started = time.process_time()
        result = run()
        best = min(best, time.process_time() - started)
    return best, result


def bare_rk4(robot: RobotModel, sample_time: float, samples: int) -> float:
    """Run `samples` RK4 steps of four pin.aba calls each on NumPy arrays; return CPU time."""
    model = robot.pinocchio_model  # type: ignore[attr-defined]
    data = model.createData()
    aba = pin.aba
    position, velocity, _ = UR5_REFERENCE.evaluate(0.0)
    q, dq, tau = position.copy(), velocity.copy(), np.zeros(6)
    h, half = sample_time, 0.5 * sample_time
    started = time.process_time()
    for _ in range(samples):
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


def parts(plant: PlantConfig, controller_config: ControllerConfig, trajectory,  # noqa: ANN001
          repeat: int) -> tuple[float, float]:
    """Time the plant step and the controller alone over a recorded run's samples (best of)."""
    step = plant.model.make_plant_step(plant.sample_time, plant.substeps)
    states = np.column_stack((trajectory.q, trajectory.dq)).tolist()
    torques = trajectory.tau.tolist()

    def steps() -> None:
        for state, torque in zip(states, torques):
            step(*state, *torque)

    count = plant.model.joint_count
    rows = np.column_stack((trajectory.q, trajectory.qd, np.vstack(
        (trajectory.qd[1:], trajectory.qd[-1:])))).tolist()

    def updates() -> None:
        controller = make_controller(controller_config)
        controller.start(states[0][:count], states[0][count:], trajectory.qd[0].tolist())
        update = controller.update
        for row in rows:
            update(*row)

    return best_of(repeat, steps)[0], best_of(repeat, updates)[0]


def main() -> int:
    """Run the benchmark and print its figures."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--duration', type=float, default=12.0)
    parser.add_argument('--sample-time', type=float, default=1e-3)
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument('--paper-urdf-duration', type=float, default=12.0)
    parser.add_argument('--paper-repeat', type=int, default=3)
    args = parser.parse_args()
    robot = load_urdf_model(ROOT / 'config' / 'robots' / 'ur5.urdf')
    samples = round(args.duration / args.sample_time)
    print(f'UR5 (pinocchio {pin.__version__}), {samples} samples at Ts = {args.sample_time:g} s, '
          '2 kg at tool0 from half-time; bare loop and closed loop alternate, least CPU time '
          f'of {args.repeat} runs each; load average {os.getloadavg()[0]:.1f}')
    for law in (Law.MODEL_FREE_DSMC, Law.DSMC):
        plant, controller = ur5_scenario(robot, law, args.sample_time, args.duration)
        bare = cpu = math.inf
        for _ in range(max(1, args.repeat)):
            bare = min(bare, bare_rk4(robot, args.sample_time, samples))
            elapsed, result = best_of(1, lambda: simulate(plant, controller))
            cpu = min(cpu, elapsed)
        trajectory = result.trajectory  # type: ignore[attr-defined]
        print(f'  bare RK4 loop, 4 pin.aba per step: {1e6 * bare / samples:.1f} us/sample (CPU)')
        error = np.abs(trajectory.q - trajectory.qd).max(axis=0)
        step_time, update_time = parts(plant, controller, trajectory, args.repeat)
        per = 1e6 / samples
        ratio = cpu / bare
        print(f'  closed loop, law {law.value} eq. {law.equation}: {per * cpu:.1f} us/sample, '
              f'{ratio:.2f} x the bare loop (target <= {TARGET_RATIO:g}: '
              f'{"met" if ratio <= TARGET_RATIO else "not met"})')
        print(f'    plant step {per * step_time:.1f} us, controller update '
              f'{per * update_time:.1f} us, the rest (loop, reference, recording) '
              f'{per * max(cpu - step_time - update_time, 0.0):.1f} us per sample')
        print('    max |e| per joint [rad]: ' + ', '.join(f'{v:.4f}' for v in error))
    paper_plant, paper_controller = load_scenario(ROOT / 'config' / 'paper.yaml')
    cpu, _ = best_of(args.paper_repeat, lambda: simulate(paper_plant, paper_controller))
    paper_samples = paper_plant.sample_count
    print(f'paper arm, closed form of eq. (29), config/paper.yaml: {paper_samples} samples in '
          f'{cpu:.3f} s of CPU ({1e6 * cpu / paper_samples:.2f} us/sample, best of '
          f'{args.paper_repeat})')
    deviation = 0.0
    if args.paper_urdf_duration > 0.0:
        urdf = load_urdf_model(ROOT / 'config' / 'robots' / 'paper_arm.urdf')
        plant = replace(paper_plant, duration=args.paper_urdf_duration)
        started = time.process_time()
        closed = simulate(plant, paper_controller).trajectory
        closed_time = time.process_time() - started
        started = time.process_time()
        pinned = simulate(replace(plant, robot=urdf), paper_controller).trajectory
        urdf_time = time.process_time() - started
        deviation = float(np.abs(closed.q - pinned.q).max())
        count = len(closed.t)
        print(f'paper arm from config/robots/paper_arm.urdf (pinocchio), {count} samples: '
              f'{urdf_time:.2f} s ({1e6 * urdf_time / count:.1f} us/sample; closed form '
              f'{closed_time:.2f} s); max |q difference| {deviation:.2e} rad, '
              f'max |tau difference| {float(np.abs(closed.tau - pinned.tau).max()):.2e} N m '
              f'(target <= {PAPER_TOLERANCE:g} rad: '
              f'{"met" if deviation <= PAPER_TOLERANCE else "not met"})')
    return 0 if deviation <= PAPER_TOLERANCE else 1


if __name__ == '__main__':
    sys.exit(main())
