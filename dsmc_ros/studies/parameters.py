"""The parameters a study file sets: names checked against the parameter table, their values.

`parse_parameter` reads a name of a study file (`node.parameter`, or `node.parameter[i]` for
one element of a list parameter) and refuses anything but a parameter that changes an offline
run (`OFFLINE_PARAMETERS`); `check_value` checks a value against the parameter table,
`apply_value` sets it in the nodes' values (both nodes for `sample_time`), `parse_distribution`
reads a Monte Carlo distribution (`DISTRIBUTIONS`). Every problem is a `StudyError` with one
line naming the file and the key (`study_error`), for the whole study file (dsmc_ros.studies.spec).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
import difflib
import math
from pathlib import Path
import re
from typing import Any

from ..interface import CONTROLLER_NODE, PLANT_NODE
from ..params import SPECS

OFFLINE_PARAMETERS: dict[str, tuple[str, ...]] = {
    PLANT_NODE: ('m1', 'm2', 'l1', 'l2', 'g', 'sample_time', 'substeps', 'initial_position',
                 'initial_velocity', 'duration', 'mass_change_time', 'mass_change_m1',
                 'mass_change_m2', 'command_delay', 'command_miss_probability',
                 'command_miss_seed'),
    CONTROLLER_NODE: ('law', 'eta_eq', 'eta_sm', 'epsilon', 'lambda', 'sample_time',
                      'reference_offset', 'reference_amplitude', 'reference_frequency',
                      'reference_phase', 'nominal_m1', 'nominal_m2', 'nominal_l1',
                      'nominal_l2', 'nominal_g', 'torque_limit'),
}
"""The parameters that change an offline run (the others are about ROS, wall time, names)."""

DISTRIBUTIONS = ('uniform', 'normal', 'loguniform', 'integers', 'choice')
"""uniform [low, high], normal [mean, std], loguniform [low, high], integers [low, high]
(both included), choice [value, ...]."""

_NAME = re.compile(r'^([A-Za-z_]\w*)\.([A-Za-z_]\w*)(?:\[(\d+)\])?$')


class StudyError(ValueError):
    """A study file that cannot be run; the message is one line naming the file and key."""


@dataclass(frozen=True)
class StudyParameter:
    """A parameter a study sets: `node.name` or one element `node.name[index]`.

    Attributes:
        text: As written in the study file, the column name in results.csv.
        node: Node name (dsmc_plant or dsmc_controller).
        name: The node's parameter name.
        index: The list element, or None for the whole parameter.

    """

    text: str
    node: str
    name: str
    index: int | None = None

    def nodes(self) -> tuple[str, ...]:
        """Return the nodes this parameter sets (both for sample_time)."""
        return (PLANT_NODE, CONTROLLER_NODE) if self.name == 'sample_time' else (self.node,)


@dataclass(frozen=True)
class Distribution:
    """A Monte Carlo distribution of one parameter.

    Attributes:
        kind: One of DISTRIBUTIONS.
        arguments: Its arguments as written (two numbers, or the choices).

    """

    kind: str
    arguments: tuple[Any, ...]


def study_error(path: Path, where: str, message: str) -> StudyError:
    """Return the one-line error of a study file: the file, the key, the problem."""
    return StudyError(f'{path}: {where}: {message}')


def did_you_mean(word: str, choices: Sequence[str]) -> str:
    """Return ' (did you mean ...?)' with the choice closest to `word`, or ''."""
    close = difflib.get_close_matches(word, list(choices), n=1)
    return f' (did you mean {close[0]!r}?)' if close else ''


def parse_parameter(text: Any, path: Path, where: str) -> StudyParameter:
    """Return the StudyParameter a name of a study file stands for, checked against the table.

    Raises:
        StudyError: If the name is not `node.parameter` of an offline parameter.

    """
    match = _NAME.match(text) if isinstance(text, str) else None
    if match is None:
        raise study_error(path, where, f'{text!r} is not a parameter name: write node.parameter '
                          f'(e.g. {CONTROLLER_NODE}.epsilon) or node.parameter[index]')
    node, name, index = match.group(1), match.group(2), match.group(3)
    if node not in OFFLINE_PARAMETERS:
        hint = did_you_mean(node, list(OFFLINE_PARAMETERS))
        raise study_error(path, where, f'{text}: no node {node!r} in an offline run; the nodes '
                          f'are {PLANT_NODE} and {CONTROLLER_NODE}{hint}')
    specs = SPECS[node]
    if name not in specs:
        raise study_error(path, where, f'{text}: {node} has no parameter {name!r}'
                          f'{did_you_mean(name, list(specs))}')
    if name not in OFFLINE_PARAMETERS[node]:
        raise study_error(path, where, f'{text} does not change an offline run (it is about ROS '
                          'or wall time), so a study cannot vary it')
    spec = specs[name]
    if index is not None:
        if spec.kind != 'float_list':
            raise study_error(path, where, f'{text}: {node}.{name} is not a list parameter')
        if spec.length is not None and int(index) >= spec.length:
            raise study_error(path, where, f'{text}: {node}.{name} has {spec.length} elements')
    return StudyParameter(text=text, node=node, name=name,
                          index=None if index is None else int(index))


def check_value(parameter: StudyParameter, value: Any, base: Mapping[str, Any]) -> Any:
    """Return `value` as the node holds it (ints widened to floats), or raise ValueError.

    Args:
        parameter: The parameter.
        value: Its value in the study (a number for a whole list sets every element).
        base: The node's values it replaces an element of, for an indexed parameter.

    """
    spec = SPECS[parameter.node][parameter.name]
    if spec.kind == 'float_list':
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f'{parameter.text} must be a number, got {value!r}')
        if parameter.index is None:
            whole = [value] * (spec.length or 2)
        else:
            whole = list(base[parameter.name])
            whole[parameter.index] = value
        reason = spec.check(whole)
        if reason:
            raise ValueError(reason)
        return float(value)
    reason = spec.check(value)
    if reason:
        raise ValueError(reason)
    return float(value) if spec.kind == 'float' else value


def apply_value(values: dict[str, dict[str, Any]], parameter: StudyParameter,
                value: Any) -> None:
    """Set a checked value in {node: {name: value}} (both nodes for sample_time)."""
    for node in parameter.nodes():
        if parameter.index is None and SPECS[node][parameter.name].kind == 'float_list':
            length = SPECS[node][parameter.name].length or 2
            values[node][parameter.name] = [value] * length
        elif parameter.index is None:
            values[node][parameter.name] = value
        else:
            whole = list(values[node][parameter.name])
            whole[parameter.index] = value
            values[node][parameter.name] = whole


def parse_distribution(parameter: StudyParameter, value: Any, path: Path,
                       where: str) -> Distribution:
    """Return the Monte Carlo distribution a study file gives `parameter`, checked."""
    if not isinstance(value, Mapping) or len(value) != 1:
        raise study_error(path, where, 'must be one distribution, e.g. {uniform: [1.0, 2.0]}; '
                          f'the kinds are {", ".join(DISTRIBUTIONS)}')
    (kind, arguments), = value.items()
    if kind not in DISTRIBUTIONS:
        hint = did_you_mean(str(kind), DISTRIBUTIONS)
        raise study_error(path, where, f'unknown distribution {kind!r}{hint}; the kinds are '
                          f'{", ".join(DISTRIBUTIONS)}')
    if not isinstance(arguments, list) or not arguments:
        raise study_error(path, where, f'{kind} needs a list of arguments')
    if kind == 'choice':
        return Distribution(kind, tuple(arguments))
    if len(arguments) != 2 or not all(
            isinstance(a, (int, float)) and not isinstance(a, bool) and math.isfinite(a)
            for a in arguments):
        raise study_error(path, where, f'{kind} needs two finite numbers, got {arguments!r}')
    low, high = arguments
    if kind == 'normal':
        if high < 0:
            raise study_error(path, where,
                              f'normal needs [mean, std] with std >= 0, got {arguments!r}')
    elif high < low:
        raise study_error(path, where,
                          f'{kind} needs [low, high] with low <= high, got {arguments!r}')
    if kind == 'loguniform' and low <= 0:
        raise study_error(path, where, f'loguniform needs low > 0, got {arguments!r}')
    if kind == 'integers' and not all(isinstance(a, int) for a in arguments):
        raise study_error(path, where, f'integers needs two integers, got {arguments!r}')
    return Distribution(kind, (low, high))
