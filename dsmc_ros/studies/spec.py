"""Study files: a base params file, fixed values, grids, Monte Carlo draws, metrics, figures.

A study file is YAML (config/studies/*.yaml, docs/studies.md):

    study: payload_uncertainty            # name, in summary.json and the figure titles
    description: ...                      # optional, one paragraph
    base: ../paper.yaml                   # the params file it starts from (relative to here)
    set: {dsmc_plant.duration: 12.0}      # optional: values for every scenario
    grid:                                 # optional: the cartesian product, first key slowest
      dsmc_controller.lambda: [-0.3, 0.0, 0.5]
    monte_carlo:                          # optional: the same draws at every grid point
      draws: 200
      seed: 2026
      parameters:
        dsmc_plant.mass_change_m1: {uniform: [1.0, 2.0]}
    metrics: [max_abs_error, rms_error]   # optional: the columns of results.csv (default all)
    joint_metrics: [max_abs_error]        # optional: per joint too, columns max_abs_error[i]
    divergence_bound: 10.0                # optional: |e_i| of a diverged run [rad]
    chunk_size: 100                       # optional: scenarios per task
    figures: [{kind: heatmap, metric: max_abs_error, x: ..., y: ...}]

Parameter names are `node.parameter` with the nodes' own parameter names (the table of
dsmc_ros.params), `node.parameter[i]` for one element of a list parameter; a number for a
whole list parameter sets every element. Only parameters that change an offline run can be
varied. `sample_time` is one value for both nodes: either name sets both. Every value is
checked against the parameter table when the file is loaded; each problem is a `StudyError`
with one line naming the file and the key.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
import math
from pathlib import Path
import re
from typing import Any

import yaml

from .base import base_values as load_base, check_applies, check_names
from .parameters import apply_value  # noqa: F401 (re-exported: scenarios imports it from here)
from .parameters import (
    check_value, did_you_mean, Distribution, parse_distribution, parse_parameter, study_error,
    StudyError, StudyParameter, support_bounds, unbounded_support)
from ..core.joint_metrics import joint_columns, JOINT_METRICS
from ..core.study_metrics import DEFAULT_DIVERGENCE_BOUND, STUDY_METRIC_NAMES
from ..interface import PLANT_NODE
from ..params.input_file import InputFileError, load_limited_yaml, read_input_file, shown_path

DEFAULT_CHUNK_SIZE = 250
"""Scenarios per task when the file does not say: big enough for the batch's speed."""
MAX_SCENARIOS = 10_000_000
"""Most scenarios a study may have (grid points x draws)."""

FIGURE_KINDS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    'heatmap': (('metric', 'x', 'y'), ('panels', 'reduce', 'file', 'title')),
    'histogram': (('metric',), ('by', 'file', 'title', 'bins')),
    'boxplot': (('metric', 'by'), ('file', 'title')),
    'scatter': (('metric', 'x'), ('by', 'file', 'title')),
    'joints': (('metric',), ('x', 'file', 'title')),
}
"""kind: (required keys, optional keys). heatmap: `reduce` (max, mean or min) over the
scenarios of a cell; `panels` a third parameter, one map per value. joints: a per-joint
metric (of `joint_metrics`), one box per joint, or with `x` against a varied parameter, one
colour per joint."""
REDUCTIONS = ('max', 'mean', 'min')

_TOP_LEVEL = ('study', 'description', 'base', 'set', 'grid', 'monte_carlo', 'metrics',
              'joint_metrics',
              'divergence_bound', 'chunk_size', 'figures')


@dataclass(frozen=True)
class FigureSpec:
    """One figure of a study: a kind of FIGURE_KINDS and its settings."""

    kind: str
    metric: str
    x: StudyParameter | None = None
    y: StudyParameter | None = None
    by: StudyParameter | None = None
    panels: StudyParameter | None = None
    reduce: str = 'max'
    file: str = ''
    title: str = ''
    bins: int = 30


@dataclass(frozen=True)
class StudySpec:
    """A loaded and checked study file.

    Attributes:
        path: The study file.
        name: `study`.
        description: `description`.
        base: The base params file (resolved).
        base_text: `base` as written.
        base_values: The base file's values of both nodes, over their defaults.
        fixed: `set`: parameter -> value.
        grid: `grid`: parameter -> values, in file order.
        draws: Monte Carlo draws per grid point (1 without monte_carlo).
        seed: Seed of the draws (PCG64), or None.
        distributions: `monte_carlo.parameters`: parameter -> distribution.
        metrics: The metric columns of results.csv: `metrics`, the per-joint columns of
            `joint_metrics`, then `diverged` (if `metrics` does not place it).
        divergence_bound: |e_i| of a diverged run [rad].
        chunk_size: Scenarios per task.
        figures: The figures to draw.
        joint_metrics: `joint_metrics`: the metrics reported per joint too.
        joints: The base arm's joints, in order (joint i of a column name[i]).

    """

    path: Path
    name: str
    description: str
    base: Path
    base_text: str
    base_values: dict[str, dict[str, Any]]
    fixed: dict[StudyParameter, Any]
    grid: dict[StudyParameter, tuple[Any, ...]]
    draws: int
    seed: int | None
    distributions: dict[StudyParameter, Distribution]
    metrics: tuple[str, ...]
    divergence_bound: float
    chunk_size: int
    figures: tuple[FigureSpec, ...]
    joint_metrics: tuple[str, ...] = ()
    joints: tuple[str, ...] = ()

    @property
    def varied(self) -> tuple[StudyParameter, ...]:
        """The parameters with a column in results.csv: grid first, then the draws."""
        return tuple(self.grid) + tuple(self.distributions)

    @property
    def grid_points(self) -> int:
        """Number of grid points (1 without a grid)."""
        return math.prod(len(values) for values in self.grid.values())

    @property
    def scenario_count(self) -> int:
        """Grid points x draws."""
        return self.grid_points * self.draws


def _mapping(document: Mapping[str, Any], key: str, path: Path) -> dict[str, Any]:
    value = document.get(key, {})
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise study_error(path, key,
                          f'must be a mapping of parameter names, got {type(value).__name__}')
    return dict(value)


def _positive_int(value: Any, path: Path, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise study_error(path, where, f'must be an integer >= 1, got {value!r}')
    return value


def _figure(entry: Any, index: int, path: Path, parameters: Mapping[str, StudyParameter],
            grid: Sequence[str], metrics: Sequence[str],
            joint_metrics: Sequence[str] = ()) -> FigureSpec:
    where = f'figures[{index}]'
    if not isinstance(entry, Mapping) or entry.get('kind') not in FIGURE_KINDS:
        kind = entry.get('kind') if isinstance(entry, Mapping) else entry
        raise study_error(path, where, f'needs a kind, one of {", ".join(FIGURE_KINDS)}; got '
                          f'{kind!r}')
    kind = entry['kind']
    required, optional = FIGURE_KINDS[kind]
    for key in entry:
        if key != 'kind' and key not in required + optional:
            raise study_error(path, f'{where}.{key}', f'a {kind} has no setting {key!r}; it takes '
                              f'{", ".join(required + optional)}')
    for key in required:
        if key not in entry:
            raise study_error(path, where, f'a {kind} needs {", ".join(required)}')
    settings: dict[str, Any] = {'kind': kind}
    for key, value in entry.items():
        if key in ('x', 'y', 'by', 'panels'):
            if value not in parameters:
                raise study_error(path, f'{where}.{key}', f'{value!r} is not a parameter the '
                                  f'study varies; those are {", ".join(parameters) or "none"}')
            settings[key] = parameters[value]
        elif key == 'metric' and kind == 'joints':
            if value not in joint_metrics:
                raise study_error(path, f'{where}.metric', f'{value!r} is not in joint_metrics '
                                  f'({", ".join(joint_metrics) or "none"}): a joints figure '
                                  'shows a per-joint metric')
            settings[key] = value
        elif key == 'metric':
            if value not in metrics:
                raise study_error(path, f'{where}.metric', f'{value!r} is not a reported metric'
                                  f'{did_you_mean(str(value), metrics)}')
            settings[key] = value
        elif key == 'reduce':
            if value not in REDUCTIONS:
                raise study_error(path, f'{where}.reduce',
                                  f'must be one of {", ".join(REDUCTIONS)}')
            settings[key] = value
        elif key == 'bins':
            settings[key] = _positive_int(value, path, f'{where}.bins')
        elif key in ('file', 'title'):
            if not isinstance(value, str) or (key == 'file' and not re.fullmatch(
                    r'[\w.-]+\.png', value)):
                raise study_error(path, f'{where}.{key}', 'must be a string' + (
                    ' naming a .png file (no folders)' if key == 'file' else ''))
            settings[key] = value
    figure = FigureSpec(**settings)
    grid_only = ('x', 'y', 'panels', 'by') if kind == 'heatmap' else ('by',)
    for key in grid_only:
        value = getattr(figure, key)
        if value is not None and value.text not in grid:
            raise study_error(path, f'{where}.{key}', f'{value.text} must be a grid parameter (a '
                              f'{kind} groups the scenarios by its values)')
    axes = [p for p in (figure.x, figure.y, figure.panels) if p is not None]
    if len({p.text for p in axes}) != len(axes):
        raise study_error(path, where, 'x, y and panels must be different parameters')
    return figure


def load_study(path: str | Path) -> StudySpec:
    """Read and check a study file.

    Raises:
        StudyError: With one line naming the file, the key and the problem.

    """
    path = Path(path)
    try:
        # a regular file within the size and YAML limits of params files (no FIFO, no bomb)
        document = load_limited_yaml(read_input_file(path, 'study file'), shown_path(path))
    except InputFileError as error:
        raise StudyError(str(error)) from None
    except (yaml.YAMLError, ValueError) as error:  # ValueError: an int of 5,000 digits
        reason = ' '.join(str(error).split())
        raise StudyError(f'{path}: cannot read the study file: {reason}') from None
    if not isinstance(document, Mapping):
        raise StudyError(f'{path}: a study file is a mapping (study, base, grid, ...)')
    for key in document:
        if key not in _TOP_LEVEL:
            raise study_error(path, str(key), f'unknown key{did_you_mean(str(key), _TOP_LEVEL)}; '
                              f'a study file has {", ".join(_TOP_LEVEL)}')
    name = document.get('study')
    if not isinstance(name, str) or not re.fullmatch(r'[\w.-]+', name):
        raise study_error(path, 'study', f'needs a name of letters, digits, _ . -, got {name!r}')
    description = document.get('description') or ''
    if not isinstance(description, str):
        raise study_error(path, 'description', 'must be a string')
    base_text = document.get('base')
    if not isinstance(base_text, str):
        raise study_error(path, 'base', 'needs the params file the study starts from, e.g. '
                          '../paper.yaml (relative to the study file)')
    base = (path.parent / base_text).resolve()
    base_values, model = load_base(base, path)

    seen: dict[str, str] = {}
    parameters: dict[str, StudyParameter] = {}

    def claim(text: Any, where: str) -> StudyParameter:
        parameter = parse_parameter(text, path, where)
        if parameter.text in seen:
            raise study_error(path, where, f'{parameter.text} is also in {seen[parameter.text]}; '
                              'a parameter is set in one place')
        for other in parameters.values():
            if other.name == parameter.name == 'sample_time':
                raise study_error(path, where, f'{parameter.text} and {other.text} are the same '
                                  'value: sample_time is one value for both nodes')
            same_list = (other.node, other.name) == (parameter.node, parameter.name)
            if same_list and (other.index is None or parameter.index is None):
                raise study_error(path, where, f'{parameter.text} overlaps {other.text}')
        seen[parameter.text] = where.split('.')[0].split('[')[0]
        parameters[parameter.text] = parameter
        return parameter

    current = with_fixed(base_values, {})  # with `set` applied as it is read

    def checked(parameter: StudyParameter, value: Any, where: str) -> Any:
        try:
            value = check_value(parameter, value, current[parameter.node])
        except ValueError as error:
            raise study_error(path, where, str(error)) from None
        check_names(path, where, parameter, value, model)
        return value

    fixed = {}
    for text, value in _mapping(document, 'set', path).items():
        parameter = claim(text, f'set.{text}')
        fixed[parameter] = checked(parameter, value, f'set.{text}')
        apply_value(current, parameter, fixed[parameter])
    grid = {}
    for text, values in _mapping(document, 'grid', path).items():
        parameter = claim(text, f'grid.{text}')
        if not isinstance(values, list) or not values:
            raise study_error(path, f'grid.{text}', 'needs a non-empty list of values')
        checked_values = tuple(checked(parameter, v, f'grid.{text}') for v in values)
        if len(set(map(repr, checked_values))) != len(checked_values):
            raise study_error(path, f'grid.{text}', 'repeats a value')
        grid[parameter] = checked_values
    draws, seed, distributions = 1, None, {}
    monte_carlo = document.get('monte_carlo')
    if monte_carlo is not None:
        if not isinstance(monte_carlo, Mapping):
            raise study_error(path, 'monte_carlo',
                              'must be a mapping with draws, seed, parameters')
        for key in monte_carlo:
            if key not in ('draws', 'seed', 'parameters'):
                raise study_error(path, f'monte_carlo.{key}', 'unknown key; monte_carlo has '
                                  'draws, seed, parameters')
        draws = _positive_int(monte_carlo.get('draws'), path, 'monte_carlo.draws')
        seed = monte_carlo.get('seed')
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise study_error(path, 'monte_carlo.seed', f'needs an integer >= 0 (the draws are '
                              f'reproducible from it), got {seed!r}')
        entries = _mapping(monte_carlo, 'parameters', path)
        if not entries:
            raise study_error(path, 'monte_carlo.parameters', 'needs at least one parameter and '
                              'its distribution')
        for text, value in entries.items():
            where = f'monte_carlo.parameters.{text}'
            parameter = claim(text, where)
            distribution = parse_distribution(parameter, value, path, where)
            if distribution.kind == 'choice':
                distribution = Distribution('choice', tuple(
                    checked(parameter, v, where) for v in distribution.arguments))
            else:
                for bound in support_bounds(distribution):
                    checked(parameter, bound, where)
                reason = unbounded_support(parameter, distribution)
                if reason:
                    raise study_error(path, where, reason)
            distributions[parameter] = distribution
    check_applies(path, list(parameters.values()), current)
    count = math.prod(len(v) for v in grid.values()) * draws
    if count > MAX_SCENARIOS:
        raise study_error(path, 'grid', f'{count:,} scenarios, more than {MAX_SCENARIOS:,}')
    joints = tuple(base_values[PLANT_NODE]['joints'])
    metrics, joint_metrics = _metrics(document, path, len(joints))
    bound = document.get('divergence_bound', DEFAULT_DIVERGENCE_BOUND)
    if isinstance(bound, bool) or not isinstance(bound, (int, float)) or not (
            math.isfinite(bound) and bound > 0):
        raise study_error(path, 'divergence_bound', f'must be a number > 0 [rad], got {bound!r}')
    chunk_size = _positive_int(document.get('chunk_size', DEFAULT_CHUNK_SIZE), path,
                               'chunk_size')
    figures_value = document.get('figures') or []
    if not isinstance(figures_value, list):
        raise study_error(path, 'figures', 'must be a list of figures')
    varied = {p.text: p for p in list(grid) + list(distributions)}
    figures = tuple(_figure(entry, index, path, varied, [p.text for p in grid], metrics,
                            joint_metrics)
                    for index, entry in enumerate(figures_value))
    for index, figure in enumerate(figures):
        if figure.kind in ('scatter', 'joints') and figure.x is not None:
            given = grid.get(figure.x) or (distributions[figure.x].arguments
                                           if figure.x in distributions else ())
            if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in given):
                raise study_error(path, f'figures[{index}].x', f'{figure.x.text} has values '
                                  'that are not numbers: a scatter needs a number parameter')
    files = [f.file or default_figure_file(f) for f in figures]
    if len(set(files)) != len(files):
        raise study_error(path, 'figures',
                          'two figures would write the same file; give one a file')
    return StudySpec(
        path=path, name=name, description=' '.join(description.split()), base=base,
        base_text=base_text, base_values=base_values, fixed=fixed, grid=grid, draws=draws,
        seed=seed,
        distributions=distributions, metrics=metrics, divergence_bound=float(bound),
        chunk_size=chunk_size, figures=figures, joint_metrics=joint_metrics, joints=joints)


def _names(document: Mapping[str, Any], key: str, path: Path, known: Sequence[str],
           default: Sequence[str]) -> list[str]:
    """Return a list of metric names of the study file, each known, none twice."""
    value = document.get(key, list(default))
    if not isinstance(value, list) or (key == 'metrics' and not value):
        raise study_error(path, key, 'needs a non-empty list of metric names')
    for metric in value:
        if metric not in known:
            raise study_error(path, key, f'unknown metric {metric!r}'
                              f'{did_you_mean(str(metric), known)}'
                              + (f'; per joint there are {", ".join(known)}'
                                 if key == 'joint_metrics' else ''))
    if len(set(value)) != len(value):
        raise study_error(path, key, 'repeats a metric')
    return value


def _metrics(document: Mapping[str, Any], path: Path,
             joint_count: int) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Return the metric columns of results.csv and the per-joint metrics asked for."""
    listed = _names(document, 'metrics', path, STUDY_METRIC_NAMES, STUDY_METRIC_NAMES)
    per_joint = tuple(_names(document, 'joint_metrics', path, tuple(JOINT_METRICS), ()))
    columns = tuple(listed) + joint_columns(per_joint, joint_count)
    return columns + (() if 'diverged' in listed else ('diverged',)), per_joint


def with_fixed(base: Mapping[str, Mapping[str, Any]],
               fixed: Mapping[StudyParameter, Any]) -> dict[str, dict[str, Any]]:
    """Return the base values with the study's `set` applied."""
    values = {node: dict(node_values) for node, node_values in base.items()}
    for parameter, value in fixed.items():
        apply_value(values, parameter, value)
    return values


def default_figure_file(figure: FigureSpec) -> str:
    """Return the file name of a figure without `file`: kind, metric and axes."""
    parts = [figure.kind, re.sub(r'\W+', '_', figure.metric).strip('_')]  # max_abs_error[1]
    for axis in (figure.x, figure.y, figure.by, figure.panels):
        if axis is not None:
            parts.append(re.sub(r'\W+', '_', axis.text.split('.', 1)[1]).strip('_'))
    return '_'.join(parts) + '.png'
