"""The scenarios of a study: every grid point with every Monte Carlo draw, reproducibly.

Scenario s = g D + d is grid point g (the cartesian product of the grid, first key slowest)
with draw d (d = 0..D-1). The draws are made once from the study's seed and shared by all grid
points (common random numbers: a comparison of laws or gains sees the same payloads). They
come from one PCG64 stream, parameter after parameter in the file's order, D values each (a
truncated normal draws D at a time until D fall in [low, high], in stream order).
"""
from __future__ import annotations

from dataclasses import dataclass
import itertools
import math
from typing import Any

import numpy as np

from .spec import apply_value, check_value, Distribution, StudyError, StudySpec, with_fixed
from ..core.scenario import ControllerConfig, PlantConfig
from ..interface import CONTROLLER_NODE, PLANT_NODE
from ..params import ConfigError, controller_config, plant_config


@dataclass(frozen=True)
class Scenario:
    """One run of a study.

    Attributes:
        index: s, its row in results.csv.
        values: The value of each varied parameter (StudySpec.varied order).
        plant: Its plant configuration.
        controller: Its controller configuration.

    """

    index: int
    values: tuple[Any, ...]
    plant: PlantConfig
    controller: ControllerConfig


def _sample(generator: np.random.Generator, distribution: Distribution,
            count: int) -> list[Any]:
    """Draw `count` values of one distribution, as Python numbers."""
    kind, arguments = distribution.kind, distribution.arguments
    if kind == 'uniform':
        return generator.uniform(arguments[0], arguments[1], count).tolist()
    if kind == 'normal' and len(arguments) == 4:  # truncated: drawn again outside [low, high]
        mean, std, low, high = arguments
        kept: list[float] = []
        while len(kept) < count:
            values = generator.normal(mean, std, count)
            kept.extend(values[(values >= low) & (values <= high)].tolist())
        return kept[:count]
    if kind == 'normal':
        return generator.normal(arguments[0], arguments[1], count).tolist()
    if kind == 'loguniform':
        return np.exp(generator.uniform(math.log(arguments[0]), math.log(arguments[1]),
                                        count)).tolist()
    if kind == 'integers':
        return generator.integers(arguments[0], arguments[1], count, endpoint=True).tolist()
    return [arguments[i] for i in generator.integers(0, len(arguments), count).tolist()]


def draws(spec: StudySpec) -> list[tuple[Any, ...]]:
    """Return the Monte Carlo draws, D tuples of values (one per distribution), checked.

    Raises:
        StudyError: If a draw is not a valid value of its parameter.

    """
    if not spec.distributions:
        return [()]
    generator = np.random.Generator(np.random.PCG64(spec.seed))
    base = with_fixed(spec.base_values, spec.fixed)
    columns = []
    for parameter, distribution in spec.distributions.items():
        column = []
        for number, value in enumerate(_sample(generator, distribution, spec.draws)):
            try:
                column.append(check_value(parameter, value, base[parameter.node]))
            except ValueError as error:
                raise StudyError(
                    f'{spec.path}: monte_carlo.parameters.{parameter.text}: draw {number} is '
                    f'{value!r}: {error}') from None
        columns.append(column)
    return list(zip(*columns))


def generate(spec: StudySpec) -> list[Scenario]:
    """Return every scenario of a study, in index order.

    Raises:
        StudyError: If a draw or a combination of values is not a valid scenario.

    """
    start = with_fixed(spec.base_values, spec.fixed)
    varied = spec.varied
    drawn = draws(spec)
    scenarios = []
    for point in itertools.product(*spec.grid.values()):
        for values in drawn:
            row = (*point, *values)
            nodes = {node: dict(node_values) for node, node_values in start.items()}
            for parameter, value in zip(varied, row):
                apply_value(nodes, parameter, value)
            index = len(scenarios)
            try:
                plant = plant_config(nodes[PLANT_NODE])
                controller = controller_config(nodes[CONTROLLER_NODE], plant.model,
                                               dict(plant.locked_joints))
            except (ConfigError, ValueError) as error:
                described = ', '.join(f'{p.text} = {v!r}' for p, v in zip(varied, row))
                raise StudyError(f'{spec.path}: scenario {index} ({described}): '
                                 f'{" ".join(str(error).split())}') from None
            scenarios.append(Scenario(index=index, values=row, plant=plant,
                                      controller=controller))
    return scenarios
