"""One node parameter as a table entry: its default, unit, range and whether it can change live.

`ParameterSpec.check` is the one validation of a value, used by the nodes' on-set callbacks,
by the params-file loader and by the offline tools alike. No rclpy here.

Two kinds of parameters depend on the robot's joint count n, which the spec alone does not
know; the loader (dsmc_ros.params.configs) and the nodes check their length against it:

- `per_joint`: a double for every joint, or a double array of one value per joint (gains,
  torque limits). The nodes declare it with dynamic typing. `kind` stays the default's type
  ('float' for eta_sm, 'float_list' for lambda), so code that types a parameter by its
  default keeps working.
- `joint_vector`: an array of one value per joint (joints, the initial state, the reference).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math
from typing import Any, Final

SHOWN_VALUE_LENGTH: Final = 60
"""The longest value a refusal quotes (longer ones are cut, with their length)."""


def shown_value(value: Any) -> str:
    """Return repr(value) for a message, cut to `SHOWN_VALUE_LENGTH` characters."""
    if isinstance(value, int) and value.bit_length() > 10_000:
        return f'an integer of {value.bit_length()} bits'  # repr refuses over 4,300 digits
    text = repr(value)
    if len(text) <= SHOWN_VALUE_LENGTH:
        return text
    return f'{text[:SHOWN_VALUE_LENGTH - 3]}... ({len(text)} characters)'


@dataclass(frozen=True)
class ParameterSpec:
    """One node parameter: its default (whose type is the parameter's type) and its limits.

    Attributes:
        name: ROS parameter name.
        default: Default value: float, int, str, or a list of float/str.
        description: What it is, with its unit.
        minimum, maximum: Inclusive range for numbers (each element of a list), or None.
        exclusive_minimum: True if the minimum itself is not allowed (e.g. epsilon > 0).
        exclusive_maximum: True if the maximum itself is not allowed (e.g. |lambda| < 1).
        read_only: True where the value cannot change while the node runs.
        choices: Allowed strings, for string parameters.
        length: Required list length, or None.
        per_joint: A double (every joint) or a double array of one value per joint.
        joint_vector: An array of one value per joint (its length is the joint count).
        element: The element kind of a list whose default is empty: 'str' or 'float'.

    """

    name: str
    default: Any
    description: str
    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: bool = False
    exclusive_maximum: bool = False
    read_only: bool = False
    choices: tuple[str, ...] = ()
    length: int | None = None
    per_joint: bool = False
    joint_vector: bool = False
    element: str = 'float'

    @property
    def kind(self) -> str:
        """'bool', 'float', 'int', 'str', 'float_list' or 'str_list' (the default's type)."""
        if isinstance(self.default, bool):
            return 'bool'
        if isinstance(self.default, float):
            return 'float'
        if isinstance(self.default, int):
            return 'int'
        if isinstance(self.default, str):
            return 'str'
        first = self.default[0] if self.default else ('' if self.element == 'str' else 0.0)
        if isinstance(first, str):
            return 'str_list'
        return 'float_list'

    def range_text(self) -> str:
        """Human-readable range for the README and descriptors."""
        if self.choices:
            return ' | '.join(self.choices)
        low = '' if self.minimum is None else (
            f'{self.minimum:g} <' if self.exclusive_minimum else f'{self.minimum:g} <=')
        high = '' if self.maximum is None else (
            f'< {self.maximum:g}' if self.exclusive_maximum else f'<= {self.maximum:g}')
        return f'{low} x {high}'.strip() if (low or high) else 'any'

    def type_text(self) -> str:
        """Return the parameter's type as the docs show it, e.g. 'double or double[n]'."""
        if self.per_joint:
            return 'double or double[n]'
        names = {'bool': 'bool', 'float': 'double', 'int': 'integer', 'str': 'string',
                 'float_list': 'double[]', 'str_list': 'string[]'}
        text = names[self.kind]
        if self.joint_vector:
            return text.replace('[]', '[n]')
        return text if self.length is None else text.replace('[]', f'[{self.length}]')

    def check(self, value: Any) -> str | None:
        """Return why `value` is not acceptable for this parameter, or None if it is.

        A `per_joint` parameter takes a number or a non-empty list of numbers; the length of
        a list (the joint count) is checked by the loader and the nodes.
        """
        kind = self.kind
        if self.per_joint:
            if isinstance(value, bool) or not isinstance(value, (int, float, Sequence)) or (
                    isinstance(value, (str, bytes))):
                return (f'{self.name} must be a number (every joint) or a list of numbers (one '
                        f'per joint), got {shown_value(value)}')
            if isinstance(value, (int, float)):
                return self._check_number(value)
            if not value:
                return f'{self.name} needs at least one value'
            kind = 'float_list'
        if kind == 'bool':
            if not isinstance(value, bool):
                return f'{self.name} must be true or false, got {shown_value(value)}'
            return None
        if kind in ('float', 'int'):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                return f'{self.name} must be a number, got {shown_value(value)}'
            if kind == 'int' and not isinstance(value, int):
                return f'{self.name} must be an integer, got {shown_value(value)}'
            return self._check_number(value)
        if kind == 'str':
            if not isinstance(value, str):
                return f'{self.name} must be a string, got {shown_value(value)}'
            if self.choices and value not in self.choices:
                return (f'{self.name} must be one of {", ".join(self.choices)}, '
                        f'got {shown_value(value)}')
            return None
        if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
            return f'{self.name} must be a list, got {shown_value(value)}'
        if self.length is not None and len(value) != self.length:
            return f'{self.name} needs {self.length} values, got {len(value)}'
        if kind == 'str_list':
            if not all(isinstance(v, str) and v for v in value):
                return f'{self.name} must be a list of non-empty strings'
            if len(set(value)) != len(value):
                return f'{self.name} must not repeat names'
            return None
        for element in value:
            if isinstance(element, bool) or not isinstance(element, (int, float)):
                return f'{self.name} must be a list of numbers, got {shown_value(list(value))}'
            reason = self._check_number(element)
            if reason:
                return reason
        return None

    def _check_number(self, value: float) -> str | None:
        # the value as given, so that a refused integer is reported as the user wrote it
        if not math.isfinite(value):
            return f'{self.name} must be finite, got {shown_value(value)}'
        if self.minimum is not None and (
                value < self.minimum or (self.exclusive_minimum and value == self.minimum)):
            return f'{self.name} must be {self.range_text()}, got {shown_value(value)}'
        if self.maximum is not None and (
                value > self.maximum or (self.exclusive_maximum and value == self.maximum)):
            return f'{self.name} must be {self.range_text()}, got {shown_value(value)}'
        return None
