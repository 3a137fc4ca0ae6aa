"""Plant step: classical RK4 over one sample with the torque held (zero-order hold).

The controller of the paper is discrete: tau(k) is computed at t_k = k Ts and held constant over
[t_k, t_k+1), as a DAC or a ros2_control hardware loop holds it. Every robot model builds its
one-sample step (`RobotModel.make_plant_step`) from the tableau here; the offline simulator and
the plant node both call that step, so a lockstep ROS run reproduces `dsmc_sim` bit for bit.

Each RK4 step is the classical tableau (nodes 0, h/2, h/2, h; weights 1/6, 1/3, 1/3, 1/6)
applied to the first-order system (q, dq), dq' = ddq = forward dynamics at the stage point.
The error is O(h^5) per step, O(h^4) over a run.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

from .robot_model import as_robot_model, PlantStep, RobotModel

if TYPE_CHECKING:
    from .two_link_arm import ArmParameters

ArmState = tuple[float, ...]
"""(q_1..q_n, dq_1..dq_n): joint positions [rad] and velocities [rad/s]."""

Tableau = tuple[tuple[float, float], ...]
"""Per RK4 stage: (distance from the step's start to the next stage point, weight)."""


def rk4_tableau(sample_time: float, substeps: int) -> Tableau:
    """Return the classical RK4 tableau for steps of Ts / substeps (both checked).

    Raises:
        ValueError: If sample_time is not finite and > 0 or substeps < 1.

    """
    if not (math.isfinite(sample_time) and sample_time > 0.0):
        raise ValueError(f'sample_time must be finite and > 0, got {sample_time!r}')
    if substeps < 1:
        raise ValueError(f'substeps must be >= 1, got {substeps!r}')
    h = sample_time / substeps
    return ((0.5 * h, h / 6.0), (0.5 * h, h / 3.0), (h, h / 3.0), (0.0, h / 6.0))


def make_plant_step(model: RobotModel | ArmParameters, sample_time: float,
                    substeps: int = 1) -> PlantStep:
    """Build the one-sample plant step of a model (ArmParameters: the closed form of eq. (29)).

    Args:
        model: The arm (rebuild the step when it changes, e.g. at the mass change).
        sample_time: Ts [s], > 0; the torque is held over each sample.
        substeps: RK4 steps per sample (>= 1), each of length Ts / substeps.

    Returns:
        step(*q, *dq, *tau) -> (*q, *dq) at t + Ts; for the paper's arm
        step(q1, q2, dq1, dq2, tau1, tau2) -> (q1, q2, dq1, dq2).

    """
    return as_robot_model(model).make_plant_step(sample_time, substeps)
