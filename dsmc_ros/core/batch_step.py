"""Batch forms of the paper's laws, elementwise over N scenarios, arrays of shape (n, N).

Each function is its scalar form of `dsmc_ros.core.laws` in the same order of floating-point
operations (test/unit/test_batch.py holds them equal at random states):

- `batch_sliding_surface`: sigma of eq. (8);
- `batch_switching_torque`: the boundary-layer switching law of eqs. (17), (27), (28);
- `batch_equivalent_control`: the nominal torque u_eq of eq. (14), one batch inverse-dynamics
  call of the nominal models (`robot_model.BatchDynamics`).

The arm's dynamics come through `BatchDynamics` only: the closed form of eq. (29) has its own
fused batch plant step (`two_link_arm.TwoLinkArmBatchStep`); `BatchRK4Step` is the same RK4
over any `BatchDynamics.forward_dynamics`, for batch rigid-body implementations to plug in.
"""
from __future__ import annotations

import numpy as np

from .integrator import rk4_tableau
from .robot_model import BatchDynamics, FloatArray


def batch_sliding_surface(error: FloatArray, previous_error: FloatArray,
                          lambdas: FloatArray) -> FloatArray:
    """Eq. (8) over a batch: sigma(k) = e(k) + Lambda e(k-1) [rad], shape (n, N).

    Args:
        error: e(k) [rad], shape (n, N).
        previous_error: e(k-1) [rad], shape (n, N).
        lambdas: Diagonal of Lambda per scenario, shape (n, N).

    """
    return error + lambdas * previous_error


def batch_sigma_norm(sigma: FloatArray) -> FloatArray:
    """||sigma(k)|| per scenario, shape (N,): the rows' squares summed in order, as `laws`."""
    squared = sigma * sigma
    count = len(squared)
    if count == 2:  # the paper's arm
        return np.sqrt(squared[0] + squared[1])
    total = squared[0].copy()
    for row in range(1, count):
        total += squared[row]
    return np.sqrt(total)


def batch_switching_torque(sigma: FloatArray, gain: FloatArray,
                           epsilon: FloatArray) -> FloatArray:
    """Boundary-layer switching law of eqs. (17), (27), (28) over a batch [N m], shape (n, N).

    `laws.switching_torque` elementwise: u_i = -phi(k) gain_i sigma_i / max(||sigma||,
    epsilon_i), phi(k) = 1 + ||sigma|| + ||sigma||^2 of eq. (10).

    Args:
        sigma: sigma(k) [rad], shape (n, N).
        gain: eta per scenario [N m], shape (N,), or per joint and scenario, (n, N).
        epsilon: Boundary-layer width per scenario [rad], shape (N,) or (n, N).

    """
    norm = batch_sigma_norm(sigma)
    phi = 1.0 + norm + norm * norm
    return (-phi * gain / np.maximum(norm, epsilon)) * sigma


def batch_equivalent_control(
    q: FloatArray, previous_q: FloatArray, error: FloatArray, previous_error: FloatArray,
    next_reference: FloatArray, lambdas: FloatArray, nominal: BatchDynamics, sample_time: float,
) -> FloatArray:
    """Eq. (14) over a batch: u_eq(k) [N m], shape (n, N); `laws.equivalent_control` elementwise.

    Args:
        q: q(k) [rad], shape (n, N).
        previous_q: q(k-1) [rad], shape (n, N).
        error: e(k) [rad], shape (n, N).
        previous_error: e(k-1) [rad], shape (n, N).
        next_reference: qd(k+1) [rad], shape (n, N) or (n, 1).
        lambdas: Diagonal of Lambda per scenario, shape (n, N).
        nominal: The nominal models, one per scenario.
        sample_time: Ts [s].

    """
    velocity = (q - previous_q) / sample_time
    inverse_ts2 = 1.0 / (sample_time * sample_time)
    target = (next_reference + (1.0 - lambdas) * error + lambdas * previous_error
              - 2.0 * q + previous_q) * inverse_ts2
    return nominal.inverse_dynamics(q, velocity, target)


class BatchRK4Step:
    """Classical RK4 with the torque held over any `BatchDynamics`, in place on (2n, N).

    The scalar plant steps' tableau (`integrator.rk4_tableau`), each stage one batch
    forward-dynamics call at the stage point.

    Args:
        dynamics: The models, one per scenario.
        sample_time: Ts [s], > 0.
        substeps: RK4 steps per sample, >= 1.

    """

    def __init__(self, dynamics: BatchDynamics, sample_time: float, substeps: int = 1) -> None:
        self._tableau = rk4_tableau(sample_time, substeps)
        self.substeps = substeps
        self.set_dynamics(dynamics)

    def set_dynamics(self, dynamics: BatchDynamics) -> None:
        """Use other models per scenario from the next call on (the payload change)."""
        self._dynamics = dynamics

    def __call__(self, state: FloatArray, torque: FloatArray) -> None:
        """Advance state (rows q_1..q_n, dq_1..dq_n, shape (2n, N)) by one sample, in place."""
        n = self._dynamics.joint_count
        forward = self._dynamics.forward_dynamics
        for _ in range(self.substeps):
            start = state.copy()
            stage = start
            total = np.zeros_like(state)
            for advance, weight in self._tableau:
                rates = np.concatenate((stage[n:], forward(stage[:n], stage[n:], torque)))
                total += weight * rates
                stage = start + advance * rates
            state[:] = start + total
