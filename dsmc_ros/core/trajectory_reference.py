"""A trajectory reference as a configuration: what the controller and `simulate` follow.

`TrajectorySettings` (built from the controller's parameters by
dsmc_ros.params.trajectory_settings) holds the rules, the interpolation, the tolerances and the
trajectory of `trajectory_file`. `manager(initial_position, sample_time)` gives the
`TrajectoryManager` a run starts with: a hold of the position measured at sample 0 (JTC's hold
on activation) and the file's trajectory submitted at sample 0, as the controller node does
at its first state. So `simulate` and a lockstep ROS run follow the same reference, bit for
bit (docs/trajectories.md#offline).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from .trajectory_manager import TrajectoryManager
from .trajectory_points import JointTrajectory, TrajectoryRules
from .trajectory_spline import HoldReference
from .trajectory_tolerances import TrajectoryTolerances


@dataclass(frozen=True)
class TrajectorySettings:
    """What the controller needs to follow trajectories.

    Attributes:
        rules: Joints, limits and JTC's permissions.
        interpolation: 'splines' or 'none'.
        tolerances: Path and goal tolerances, goal_time.
        file_trajectory: The trajectory of `trajectory_file`, submitted at sample 0, or None.

    """

    rules: TrajectoryRules
    interpolation: str
    tolerances: TrajectoryTolerances
    file_trajectory: JointTrajectory | None = None

    @property
    def joint_count(self) -> int:
        """n."""
        return len(self.rules.joint_names)

    @property
    def judges_outcomes(self) -> bool:
        """True if a tolerance can hold the measured position (a path tolerance, goal_time)."""
        tolerances = self.tolerances
        return tolerances.goal_time > 0.0 or any(
            t.position or t.velocity for t in tolerances.path)

    def manager(self, initial_position: Sequence[float], sample_time: float,
                start_sample: int = 0, keep_history: bool = False) -> TrajectoryManager:
        """Return the manager of a run whose first state (at `start_sample`) measured q.

        Raises:
            TrajectoryError: The file's trajectory is refused (it ended before the start).

        """
        manager = TrajectoryManager(self.rules, sample_time,
                                    HoldReference(list(initial_position)), self.interpolation,
                                    keep_history=keep_history)
        if self.file_trajectory is not None:
            manager.submit(self.file_trajectory, start_sample)
        return manager
