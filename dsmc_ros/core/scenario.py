"""The scenario of a closed-loop run: what the plant and the controller are configured with.

The fields are the nodes' parameters (dsmc_ros.params builds these from a params file or from a
node's declared parameters), as plain values and the math's own types.
"""
from __future__ import annotations

from dataclasses import dataclass

from .delay import DelayModel
from .laws import ControllerGains
from .model import ArmParameters
from .reference import SinusoidReference


@dataclass(frozen=True)
class PlantConfig:
    """Everything the plant needs: the same fields as the plant node's parameters."""

    joints: tuple[str, str]
    arm: ArmParameters
    sample_time: float
    substeps: int
    initial_position: tuple[float, float]
    initial_velocity: tuple[float, float]
    duration: float
    mode: str
    command_timeout: float
    mass_change_time: float
    mass_change_m1: float
    mass_change_m2: float
    torque_limit: float
    start_subscribers: int = 1
    delay: DelayModel = DelayModel()
    """Which answer the plant applies at each sample (command_delay, misses)."""

    @property
    def sample_count(self) -> int:
        """Number of samples N = round(duration / Ts); states k = 0..N are produced."""
        return max(1, round(self.duration / self.sample_time))

    @property
    def payload(self) -> ArmParameters:
        """Arm parameters after the payload change."""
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

    joints: tuple[str, str]
    gains: ControllerGains
    sample_time: float
    reference: SinusoidReference
    nominal: ArmParameters
    state_timeout: float
    start_subscribers: int = 1
