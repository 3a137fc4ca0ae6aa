#!/usr/bin/env python3
"""Wall time of the offline paper scenario (120,000 samples), beside a plain NumPy version.

    python benchmarks/sim_speed.py [--params config/paper.yaml] [--repeat 5]
                                   [--numpy-samples 20000]

Times dsmc_ros.core.simulation.simulate (the closed loop dsmc_sim runs: RK4 plant step, eq. (28),
one row stored per sample), best of --repeat runs, and in the same run a straightforward
per-sample NumPy implementation of the same loop (M(q) as a 2x2 array, np.linalg.solve per RK4
stage, vector arithmetic), which must reproduce the same trajectory to 1e-9. It prints the time
per sample and in total for both; the NumPy figure over the full scenario is extrapolated from
--numpy-samples when that is smaller.
"""
from __future__ import annotations

import argparse
from pathlib import Path
import sys
import time

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dsmc_ros.core.model import ArmParameters  # noqa: E402
from dsmc_ros.core.simulation import simulate  # noqa: E402
from dsmc_ros.params import load_scenario  # noqa: E402
import numpy as np  # noqa: E402

TARGET_SECONDS = 1.0
"""Wall time the paper's scenario should take at most (issue 2)."""


def numpy_simulation(plant, controller, samples: int) -> np.ndarray:
    """Run the same closed loop written per sample with NumPy arrays; return q, shape (N, 2)."""
    params: ArmParameters = plant.arm
    ts = plant.sample_time
    gains = controller.gains
    eta = gains.eta_eq + gains.eta_sm
    lam = np.asarray(gains.lambdas)

    def acceleration(q, dq, tau, p):
        c2, s2 = np.cos(q[1]), np.sin(q[1])
        a, b = p.m2 * p.l2 ** 2, p.m2 * p.l1 * p.l2
        mass = np.array([[a + 2 * b * c2 + (p.m1 + p.m2) * p.l1 ** 2, a + b * c2],
                         [a + b * c2, a]])
        velocity = b * s2 * np.array([-(2 * dq[0] * dq[1] + dq[1] ** 2), dq[0] ** 2])
        gravity = p.g * np.array([(p.m1 + p.m2) * p.l1 * np.sin(q[0])
                                  + p.m2 * p.l2 * np.sin(q[0] + q[1]),
                                  p.m2 * p.l2 * np.sin(q[0] + q[1])])
        return np.linalg.solve(mass, tau - velocity - gravity)

    q = np.array(plant.initial_position)
    dq = np.array(plant.initial_velocity)
    times = np.arange(-1, samples + 1) * ts
    reference, _, _ = controller.reference.evaluate(times)
    previous_error = (q - ts * dq) - reference[0]
    change = plant.mass_change_sample
    out = np.empty((samples, 2))
    for k in range(samples):
        if k == change:
            params = params.with_masses(plant.mass_change_m1, plant.mass_change_m2)
        error = q - reference[k + 1]
        sigma = error + lam * previous_error
        norm = np.linalg.norm(sigma)
        tau = -(1 + norm + norm ** 2) * eta * sigma / max(norm, gains.epsilon)
        tau = np.clip(tau, -gains.torque_limit, gains.torque_limit)
        previous_error = error
        out[k] = q
        k1v, k1a = dq, acceleration(q, dq, tau, params)
        k2v = dq + 0.5 * ts * k1a
        k2a = acceleration(q + 0.5 * ts * k1v, k2v, tau, params)
        k3v = dq + 0.5 * ts * k2a
        k3a = acceleration(q + 0.5 * ts * k2v, k3v, tau, params)
        k4v = dq + ts * k3a
        k4a = acceleration(q + ts * k3v, k4v, tau, params)
        q = q + ts / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        dq = dq + ts / 6 * (k1a + 2 * k2a + 2 * k3a + k4a)
    return out


def main() -> int:
    """Run the benchmark and print its figures."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--params', type=Path, default=ROOT / 'config' / 'paper.yaml')
    parser.add_argument('--repeat', type=int, default=5)
    parser.add_argument('--numpy-samples', type=int, default=20_000)
    args = parser.parse_args()
    plant, controller = load_scenario(args.params)
    samples = plant.sample_count
    timings = []
    for _ in range(max(1, args.repeat)):
        started = time.perf_counter()
        result = simulate(plant, controller)
        timings.append(time.perf_counter() - started)
    best, median = min(timings), float(np.median(timings))
    print(f'dsmc_ros.core.simulation.simulate, {args.params.name}: {samples} samples')
    print(f'  best {best:.3f} s ({1e6 * best / samples:.2f} us/sample), median {median:.3f} s '
          f'of {len(timings)} runs: {" ".join(f"{t:.3f}" for t in timings)}')
    numpy_samples = min(samples, args.numpy_samples)
    started = time.perf_counter()
    numpy_q = numpy_simulation(plant, controller, numpy_samples)
    numpy_time = time.perf_counter() - started
    per_sample = numpy_time / numpy_samples
    deviation = float(np.abs(numpy_q - result.trajectory.q[:numpy_samples]).max())
    print(f'plain per-sample NumPy loop: {numpy_samples} samples in {numpy_time:.3f} s '
          f'({1e6 * per_sample:.2f} us/sample; full scenario '
          f'{"measured" if numpy_samples == samples else "extrapolated"}: '
          f'{per_sample * samples:.2f} s); max |q difference| {deviation:.2e} rad')
    print(f'speed-up over the NumPy loop: {per_sample * samples / best:.1f}x')
    print(f'issue target, the scenario in at most {TARGET_SECONDS:g} s: '
          f'{"met" if best <= TARGET_SECONDS else "not met"} (best {best:.3f} s)')
    return 0 if deviation <= 1e-9 else 1


if __name__ == '__main__':
    sys.exit(main())
