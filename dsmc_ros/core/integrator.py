"""Plant step: classical RK4 over one sample with the torque held (zero-order hold).

The controller of the paper is discrete: tau(k) is computed at t_k = k Ts and held constant over
[t_k, t_k+1), as a DAC or a ros2_control hardware loop holds it. `make_plant_step` returns the
one function that advances the continuous arm of eq. (29) by one sample; the offline simulator
and the plant node both call it, so a lockstep ROS run reproduces `dsmc_sim` bit for bit.
"""
from __future__ import annotations

from collections.abc import Callable
import math

from .model import arm_coefficients, ArmParameters

ArmState = tuple[float, float, float, float]
"""(q1, q2, dq1, dq2): joint angles [rad] and velocities [rad/s]."""

PlantStep = Callable[[float, float, float, float, float, float], ArmState]
"""step(q1, q2, dq1, dq2, tau1, tau2) -> state one sample later."""


def make_plant_step(
    params: ArmParameters, sample_time: float, substeps: int = 1,
) -> PlantStep:
    """Build the one-sample plant step for fixed parameters.

    Args:
        params: Arm parameters (rebuild the step when they change, e.g. at the mass change).
        sample_time: Ts [s], > 0; the torque is held over each sample.
        substeps: RK4 steps per sample (>= 1), each of length Ts / substeps.

    Returns:
        step(q1, q2, dq1, dq2, tau1, tau2) -> (q1, q2, dq1, dq2) at t + Ts.

    Each RK4 step is the classical tableau (nodes 0, h/2, h/2, h; weights 1/6, 1/3, 1/3, 1/6)
    applied to the first-order system (q, dq), with the forward form of eq. (29) of
    `dsmc_ros.model` evaluated inline at each stage point: the paper's scenario has 480,000
    stage evaluations, and a function call for each adds 0.1 s, a tenth of the simulator's
    time (README, Performance). The error is O(h^5) per step, O(h^4) over a run.
    """
    if not (math.isfinite(sample_time) and sample_time > 0.0):
        raise ValueError(f'sample_time must be finite and > 0, got {sample_time!r}')
    if substeps < 1:
        raise ValueError(f'substeps must be >= 1, got {substeps!r}')
    h = sample_time / substeps
    # (distance from the step's start to the next stage point, weight of this stage)
    tableau = ((0.5 * h, h / 6.0), (0.5 * h, h / 3.0), (h, h / 3.0), (0.0, h / 6.0))
    (inertia_distal, coupling, inertia_proximal, gravity_proximal,
     gravity_distal) = arm_coefficients(params)
    determinant_at_c2_zero = inertia_distal * inertia_proximal
    inverse_inertia_distal = 1.0 / inertia_distal
    sin = math.sin
    cos = math.cos

    def rk4(
        q1: float, q2: float, dq1: float, dq2: float, tau1: float, tau2: float,
    ) -> ArmState:
        torque_difference = tau1 - tau2
        stage_q1, stage_q2, stage_dq1, stage_dq2 = q1, q2, dq1, dq2
        sum_q1 = sum_q2 = sum_dq1 = sum_dq2 = 0.0
        for advance, weight in tableau:
            # Eq. (29) solved for ddq at the stage point (forward form, dsmc_ros.model).
            coupling_cos = coupling * cos(stage_q2)
            coupling_sin = coupling * sin(stage_q2)
            absolute_rate = stage_dq1 + stage_dq2  # link 2's rate in the world frame
            # r_d and r_2 of the model docstring: right-hand sides of row 1 - row 2 and row 2
            difference_rhs = (torque_difference - gravity_proximal * sin(stage_q1)
                              + coupling_sin * absolute_rate * absolute_rate)
            distal_rhs = (tau2 - coupling_sin * stage_dq1 * stage_dq1
                          - gravity_distal * sin(stage_q1 + stage_q2))
            ddq1 = ((inertia_distal * difference_rhs - coupling_cos * distal_rhs)
                    / (determinant_at_c2_zero - coupling_cos * coupling_cos))
            ddq2 = (distal_rhs - (inertia_distal + coupling_cos) * ddq1) * inverse_inertia_distal
            sum_q1 += weight * stage_dq1
            sum_q2 += weight * stage_dq2
            sum_dq1 += weight * ddq1
            sum_dq2 += weight * ddq2
            stage_q1 = q1 + advance * stage_dq1
            stage_q2 = q2 + advance * stage_dq2
            stage_dq1 = dq1 + advance * ddq1
            stage_dq2 = dq2 + advance * ddq2
        return q1 + sum_q1, q2 + sum_q2, dq1 + sum_dq1, dq2 + sum_dq2

    if substeps == 1:
        return rk4

    def stepped(
        q1: float, q2: float, dq1: float, dq2: float, tau1: float, tau2: float,
    ) -> ArmState:
        for _ in range(substeps):
            q1, q2, dq1, dq2 = rk4(q1, q2, dq1, dq2, tau1, tau2)
        return q1, q2, dq1, dq2

    return stepped
