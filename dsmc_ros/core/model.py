"""The parameters of the paper's two-link arm: point masses m1, m2, link lengths l1, l2, g.

The closed form of eq. (29) over them is `two_link_arm` (its one home); the robot model
interface is `robot_model`.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

STANDARD_GRAVITY = 9.81
"""Gravity of the paper's scenario [m/s^2]."""


@dataclass(frozen=True)
class ArmParameters:
    """Physical parameters of the two-link arm.

    Attributes:
        m1: Point mass at the end of link 1 [kg], > 0.
        m2: Point mass at the end of link 2 [kg], > 0.
        l1: Length of link 1 [m], > 0.
        l2: Length of link 2 [m], > 0.
        g: Gravitational acceleration [m/s^2], >= 0.

    """

    m1: float = 1.0
    m2: float = 1.0
    l1: float = 1.0
    l2: float = 1.0
    g: float = STANDARD_GRAVITY

    def __post_init__(self) -> None:
        for name in ('m1', 'm2', 'l1', 'l2'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'{name} must be finite and > 0, got {value!r}')
        if not (math.isfinite(self.g) and self.g >= 0.0):
            raise ValueError(f'g must be finite and >= 0, got {self.g!r}')

    def with_masses(self, m1: float, m2: float) -> ArmParameters:
        """Return a copy with new point masses [kg] (the paper's payload change at t = 6 s)."""
        return ArmParameters(m1=m1, m2=m2, l1=self.l1, l2=self.l2, g=self.g)
