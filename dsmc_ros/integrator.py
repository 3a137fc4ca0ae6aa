"""Plant step: classical RK4 over one sample with the torque held (zero-order hold).

The controller of the paper is discrete: tau(k) is computed at t_k = k Ts and held constant over
[t_k, t_k+1), as a DAC or a ros2_control hardware loop holds it. `make_plant_step` returns the
one function that advances the continuous arm of eq. (29) by one sample; the offline simulator
and the plant node both call it, so a lockstep ROS run reproduces `dsmc_sim` bit for bit.
"""
from __future__ import annotations

from collections.abc import Callable
import math

from .model import ArmParameters, make_joint_accelerations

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

    The RK4 stages are written for the second-order system ddq = f(q, dq) (the classical
    RK4 of the first-order system (q, dq), with the position stages expanded), which saves
    arithmetic on the hot path; the error is O(h^5) per step as usual.
    """
    if not (math.isfinite(sample_time) and sample_time > 0.0):
        raise ValueError(f'sample_time must be finite and > 0, got {sample_time!r}')
    if substeps < 1:
        raise ValueError(f'substeps must be >= 1, got {substeps!r}')
    h = sample_time / substeps
    half_h = 0.5 * h
    quarter_h2 = 0.25 * h * h
    half_h2 = 0.5 * h * h
    sixth_h2 = h * h / 6.0
    sixth_h = h / 6.0
    accelerations = make_joint_accelerations(params)

    def rk4(
        q1: float, q2: float, dq1: float, dq2: float, tau1: float, tau2: float,
    ) -> ArmState:
        a1, a2 = accelerations(q1, q2, dq1, dq2, tau1, tau2)
        p1 = q1 + half_h * dq1
        p2 = q2 + half_h * dq2
        b1, b2 = accelerations(p1, p2, dq1 + half_h * a1, dq2 + half_h * a2, tau1, tau2)
        c1, c2 = accelerations(p1 + quarter_h2 * a1, p2 + quarter_h2 * a2,
                               dq1 + half_h * b1, dq2 + half_h * b2, tau1, tau2)
        d1, d2 = accelerations(q1 + h * dq1 + half_h2 * b1, q2 + h * dq2 + half_h2 * b2,
                               dq1 + h * c1, dq2 + h * c2, tau1, tau2)
        return (
            q1 + h * dq1 + sixth_h2 * (a1 + b1 + c1),
            q2 + h * dq2 + sixth_h2 * (a2 + b2 + c2),
            dq1 + sixth_h * (a1 + 2.0 * (b1 + c1) + d1),
            dq2 + sixth_h * (a2 + 2.0 * (b2 + c2) + d2),
        )

    if substeps == 1:
        return rk4

    def stepped(
        q1: float, q2: float, dq1: float, dq2: float, tau1: float, tau2: float,
    ) -> ArmState:
        for _ in range(substeps):
            q1, q2, dq1, dq2 = rk4(q1, q2, dq1, dq2, tau1, tau2)
        return q1, q2, dq1, dq2

    return stepped
