"""The scenario of a closed-loop run: what the plant and the controller are configured with.

The fields are the nodes' parameters (dsmc_ros.params builds these from a params file or from a
node's declared parameters), as plain values and the math's own types. The paper's arm is
given by `arm` (ArmParameters, the closed form of eq. (29)); any other arm by `robot`, a
`RobotModel` (e.g. `load_urdf_model`), which then takes precedence. `PlantConfig.model` and
`ControllerConfig.nominal_model` are the RobotModel either way.
"""
from __future__ import annotations

from dataclasses import dataclass

from .delay import DelayModel
from .laws import ControllerGains
from .reference import SinusoidReference
from .robot_model import as_robot_model, LinkMass, MassChange, RobotModel
from .trajectory_reference import TrajectorySettings
from .two_link_arm import ArmParameters, LINKS


@dataclass(frozen=True)
class PlantConfig:
    """Everything the plant needs: the same fields as the plant node's parameters."""

    joints: tuple[str, ...]
    arm: ArmParameters
    sample_time: float
    substeps: int
    initial_position: tuple[float, ...]
    initial_velocity: tuple[float, ...]
    duration: float
    mode: str
    command_timeout: float
    mass_change_time: float
    mass_change_m1: float
    mass_change_m2: float
    torque_limit: float | tuple[float, ...]
    """Largest |command| per joint [N m or N]: one for every joint, or one per joint."""
    start_subscribers: int = 1
    delay: DelayModel = DelayModel()
    """Which answer the plant applies at each sample (command_delay, misses)."""
    robot: RobotModel | None = None
    """The arm, if not the closed form of `arm` (its joints must be `joints`)."""
    mass_change: MassChange | None = None
    """The scheduled change at mass_change_time; None: link1, link2 = mass_change_m1, _m2."""
    locked_joints: tuple[tuple[str, float], ...] = ()
    """The URDF joints held still, with their positions (they are not in `joints`)."""

    @property
    def sample_count(self) -> int:
        """Number of samples N = round(duration / Ts); states k = 0..N are produced."""
        return max(1, round(self.duration / self.sample_time))

    @property
    def model(self) -> RobotModel:
        """The arm at the start: `robot`, or the closed form of `arm`."""
        return self.robot if self.robot is not None else as_robot_model(self.arm, self.joints)

    @property
    def scheduled_change(self) -> MassChange:
        """The change at mass_change_time (the paper's m1, m2 unless `mass_change` is set)."""
        if self.mass_change is not None:
            return self.mass_change
        return MassChange(links=(LinkMass(LINKS[0], self.mass_change_m1),
                                 LinkMass(LINKS[1], self.mass_change_m2)))

    @property
    def payload(self) -> ArmParameters:
        """The paper's arm parameters after the payload change (closed form only)."""
        return self.arm.with_masses(self.mass_change_m1, self.mass_change_m2)

    @property
    def mass_change_sample(self) -> int | None:
        """First sample k whose interval uses the changed masses, or None if disabled."""
        if self.mass_change_time < 0.0:
            return None
        return round(self.mass_change_time / self.sample_time)


@dataclass(frozen=True)
class ControllerConfig:
    """Everything the controller needs: the same fields as the controller node's parameters."""

    joints: tuple[str, ...]
    gains: ControllerGains
    sample_time: float
    reference: SinusoidReference
    nominal: ArmParameters | RobotModel
    """Nominal model of laws (13), (16): the closed form of ArmParameters, or any model."""
    state_timeout: float
    start_subscribers: int = 1
    trajectory: TrajectorySettings | None = None
    """reference_type joint_trajectory: the trajectory reference (`reference` is then unused)."""

    @property
    def nominal_model(self) -> RobotModel:
        """The nominal model as a RobotModel (the closed form named `joints`)."""
        return as_robot_model(self.nominal, self.joints)
