"""Trajectory files: YAML with JointTrajectory's field names, or a CSV of waypoints.

Both give the `JointTrajectory` a message gives, validated the same way
(dsmc_ros.core.trajectory_points), with errors naming the file and line. The formats are in
docs/trajectories.md:

- YAML: `joint_names`, `points` (each `positions`, optional `velocities`, `accelerations`,
  an empty `effort`, and `time_from_start` as {sec, nanosec} or seconds), optional
  `header: {stamp: {sec, nanosec}, frame_id}`: what `ros2 topic echo` prints of a
  trajectory_msgs/JointTrajectory, and what `ros2 topic pub` takes;
- CSV: a header `time_from_start,<joint>,...` (a position column per joint, also spelled
  `<joint>/position`), optional `<joint>/velocity` and `<joint>/acceleration` columns (for
  every joint or none), then one row per point, time_from_start in seconds; lines starting
  with `#` are comments.
"""
from __future__ import annotations

from array import array
from collections.abc import Iterator
import csv
from dataclasses import dataclass
from pathlib import Path
import re

import numpy as np
import yaml

from ..core.trajectory_points import (
    JointTrajectory, MAX_TRAJECTORY_POINTS, seconds_from_stamp, TrajectoryError,
    TrajectoryPoint, TrajectoryRules, validate_trajectory, ValidTrajectory)

MAX_FILE_BYTES = {'yaml': 2 * 1024 * 1024, 'csv': 64 * 1024 * 1024}
"""Largest trajectory file read [bytes]: PyYAML needs about 60 times a file's size in memory
and 2 to 4 s per MiB (docs/trajectories.md), so big trajectories come as CSV."""

TRAJECTORY_SUFFIXES = {'.yaml': 'yaml', '.yml': 'yaml', '.csv': 'csv'}
POINT_FIELDS = ('positions', 'velocities', 'accelerations', 'effort', 'time_from_start')
CSV_KINDS = {'position': 'positions', 'velocity': 'velocities', 'acceleration': 'accelerations'}


class TrajectoryFileError(TrajectoryError):
    """A trajectory file refused: 'path:line: reason' (line 0: the file as a whole)."""

    def __init__(self, path: Path, line: int, kind: str, reason: str,
                 point: int | None = None, joint: str | None = None) -> None:
        where = f'{path}:{line}' if line else f'{path}'
        super().__init__(kind, f'{where}: {reason}', point=point, joint=joint)
        self.path = path
        self.line = line


@dataclass(frozen=True)
class TrajectoryFile:
    """A trajectory read from a file, with the line of each point.

    Attributes:
        path: The file.
        trajectory: What it holds (not yet validated).
        point_lines: The line each point starts on.
        names_line: The line that names the joints.

    """

    path: Path
    trajectory: JointTrajectory
    point_lines: tuple[int, ...]
    names_line: int

    def validated(self, rules: TrajectoryRules) -> ValidTrajectory:
        """Validate as a message is validated; errors name this file and the line.

        Raises:
            TrajectoryFileError: The first problem found.

        """
        try:
            return validate_trajectory(self.trajectory, rules)
        except TrajectoryError as error:
            line = self.names_line if error.point is None else self.point_lines[error.point]
            if error.point is None and error.kind in ('too_many_points', 'empty_points'):
                line = 0
            raise TrajectoryFileError(self.path, line, error.kind, error.reason, error.point,
                                      error.joint) from None


def read_trajectory_file(path: str | Path) -> TrajectoryFile:
    """Read a YAML or CSV trajectory file (by its suffix).

    Raises:
        TrajectoryFileError: Unreadable, too big, not the format, or a malformed entry.

    """
    path = Path(path)
    kind = TRAJECTORY_SUFFIXES.get(path.suffix.lower())
    if kind is None:
        raise TrajectoryFileError(path, 0, 'file_format', 'a trajectory file ends in .yaml, '
                                  '.yml or .csv')
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES[kind]:
            hint = ' (a CSV file may be bigger)' if kind == 'yaml' else ''
            raise TrajectoryFileError(path, 0, 'file_too_big', f'{size} bytes, more than the '
                                      f'{MAX_FILE_BYTES[kind]} read{hint}')
        text = path.read_text(encoding='utf-8')
    except (OSError, UnicodeDecodeError) as error:
        raise TrajectoryFileError(path, 0, 'file_unreadable', f'cannot read it: {error}') \
            from None
    return _read_yaml(path, text) if kind == 'yaml' else _read_csv(path, text)


def load_trajectory(path: str | Path, rules: TrajectoryRules) -> tuple[TrajectoryFile,
                                                                       ValidTrajectory]:
    """Read and validate a trajectory file."""
    loaded = read_trajectory_file(path)
    return loaded, loaded.validated(rules)


class _Mapping(dict):  # type: ignore[type-arg]
    """A YAML mapping that remembers its line and each key's line."""

    line = 0
    key_lines: dict[object, int] = {}


class _Loader(getattr(yaml, 'CSafeLoader', yaml.SafeLoader)):  # type: ignore[misc]
    """Safe YAML (libyaml's parser if present) whose mappings know their lines."""


def _construct_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode) -> Iterator[_Mapping]:
    data = _Mapping()
    data.line = node.start_mark.line + 1
    yield data
    data.update(loader.construct_mapping(node))
    data.key_lines = {key.value: key.start_mark.line + 1 for key, _ in node.value}


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
# YAML 1.1 reads 1e-06 (no dot) as a string; take YAML 1.2's numbers as floats too.
_Loader.add_implicit_resolver('tag:yaml.org,2002:float', re.compile(
    r'^[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?$'), list('-+0123456789.'))


def _numbers(path: Path, line: int, value: object, what: str) -> tuple[float, ...]:
    if value is None:
        return ()
    if not isinstance(value, list):
        raise TrajectoryFileError(path, line, 'file_format', f'{what} must be a list of '
                                  f'numbers, got {value!r}')
    for item in value:
        if isinstance(item, bool) or not isinstance(item, (int, float)):
            raise TrajectoryFileError(path, line, 'not_a_number', f'{what}: {item!r} is not a '
                                      'number')
    return tuple(float(item) for item in value)


def _stamp(path: Path, line: int, value: object, what: str) -> float:
    """Seconds of {sec, nanosec} (or a plain number of seconds)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if not isinstance(value, dict) or set(value) - {'sec', 'nanosec'}:
        raise TrajectoryFileError(path, line, 'file_format', f'{what} must be seconds or '
                                  f'{{sec, nanosec}}, got {value!r}')
    sec, nanosec = value.get('sec', 0), value.get('nanosec', 0)
    if (isinstance(sec, bool) or not isinstance(sec, int) or isinstance(nanosec, bool)
            or not isinstance(nanosec, int) or not 0 <= nanosec < 1_000_000_000):
        raise TrajectoryFileError(path, line, 'file_format', f'{what}: sec must be an integer '
                                  'and nanosec an integer in [0, 1e9)')
    return seconds_from_stamp(sec, nanosec)


def _unknown(path: Path, mapping: _Mapping, allowed: tuple[str, ...], what: str) -> None:
    for key in mapping:
        if key not in allowed:
            raise TrajectoryFileError(path, mapping.key_lines.get(key, mapping.line),
                                      'file_format', f'unknown key {key!r} in {what} '
                                      f'(expected {", ".join(allowed)})')


def _read_yaml(path: Path, text: str) -> TrajectoryFile:
    try:
        documents = [document for document in yaml.load_all(text, Loader=_Loader)
                     if document is not None]
    except yaml.YAMLError as error:
        mark = getattr(error, 'problem_mark', None)
        line = mark.line + 1 if mark is not None else 0
        problem = getattr(error, 'problem', None) or str(error).splitlines()[0]
        raise TrajectoryFileError(path, line, 'file_format', f'not YAML: {problem}') from None
    if len(documents) != 1 or not isinstance(documents[0], _Mapping):
        raise TrajectoryFileError(path, 0, 'file_format', 'expected one mapping with '
                                  'joint_names and points')
    document = documents[0]
    _unknown(path, document, ('header', 'joint_names', 'points'), 'the trajectory')
    start_time = 0.0
    header = document.get('header')
    if header is not None:
        if not isinstance(header, _Mapping):
            raise TrajectoryFileError(path, document.key_lines['header'], 'file_format',
                                      'header must be a mapping')
        _unknown(path, header, ('stamp', 'frame_id'), 'header')
        if 'stamp' in header:
            start_time = _stamp(path, header.key_lines['stamp'], header['stamp'],
                                'header.stamp')
    names_line = document.key_lines.get('joint_names', document.line)
    names = document.get('joint_names', [])
    if not isinstance(names, list) or not all(isinstance(name, str) for name in names):
        raise TrajectoryFileError(path, names_line, 'file_format', 'joint_names must be a list '
                                  'of strings')
    points = document.get('points', [])
    if not isinstance(points, list):
        raise TrajectoryFileError(path, document.key_lines.get('points', 0), 'file_format',
                                  'points must be a list')
    if len(points) > MAX_TRAJECTORY_POINTS:
        raise TrajectoryFileError(path, 0, 'too_many_points', f'{len(points)} points: more '
                                  f'than the {MAX_TRAJECTORY_POINTS} accepted')
    parsed, lines = [], []
    for index, point in enumerate(points):
        if not isinstance(point, _Mapping):
            raise TrajectoryFileError(path, document.key_lines.get('points', 0), 'file_format',
                                      f'point {index} is not a mapping')
        _unknown(path, point, POINT_FIELDS, f'point {index}')
        if 'time_from_start' not in point:
            raise TrajectoryFileError(path, point.line, 'file_format', f'point {index}: no '
                                      'time_from_start', point=index)
        fields = {name: _numbers(path, point.key_lines.get(name, point.line), point.get(name),
                                 f'point {index} {name}')
                  for name in POINT_FIELDS[:4]}
        time = _stamp(path, point.key_lines['time_from_start'], point['time_from_start'],
                      f'point {index} time_from_start')
        parsed.append(TrajectoryPoint(time, **fields))
        lines.append(point.line)
    return TrajectoryFile(path, JointTrajectory(tuple(names), tuple(parsed), start_time),
                          tuple(lines), names_line)


def _csv_columns(path: Path, line: int, header: list[str]) -> tuple[list[str],
                                                                    dict[str, list[int]]]:
    """Joint names in column order, and per field the column of each joint."""
    columns: dict[tuple[str, str], int] = {}
    for index, raw in enumerate(header):
        name = raw.strip()
        if name == 'time_from_start':
            key = ('', 'time_from_start')
        else:
            joint, _, kind = name.rpartition('/')
            if kind not in CSV_KINDS:
                joint, kind = name, 'position'
            if not joint:
                raise TrajectoryFileError(path, line, 'file_format', f'column {index + 1}: '
                                          f'{raw!r} names no joint')
            key = (joint, CSV_KINDS[kind])
        if key in columns:
            raise TrajectoryFileError(path, line, 'file_format', f'column {raw!r} appears '
                                      'twice')
        columns[key] = index
    if ('', 'time_from_start') not in columns or columns[('', 'time_from_start')] != 0:
        raise TrajectoryFileError(path, line, 'file_format', 'the first column must be '
                                  'time_from_start')
    joints = [joint for joint, kind in columns if kind == 'positions']
    fields: dict[str, list[int]] = {'positions': [columns[(j, 'positions')] for j in joints]}
    for kind in ('velocities', 'accelerations'):
        have = [joint for joint, field in columns if field == kind]
        stray = [joint for joint in have if joint not in joints]
        if stray:
            raise TrajectoryFileError(path, line, 'file_format', f'{kind} of {stray[0]!r}, '
                                      'which has no position column')
        if have and len(have) != len(joints):
            missing = [joint for joint in joints if joint not in have]
            column = kind[:-3] + 'y'  # velocities: <joint>/velocity
            raise TrajectoryFileError(path, line, 'size_mismatch', f'{column} columns for some '
                                      f'joints only (none for {", ".join(missing)}): give '
                                      'every joint one or none')
        if have:
            fields[kind] = [columns[(joint, kind)] for joint in joints]
    return joints, fields


def _rows(path: Path, numbered: list[tuple[int, str]],
          rows: Iterator[list[str]]) -> Iterator[list[str]]:
    """Yield the rows of a csv.reader; a CSV error names its line."""
    for number, _ in numbered:
        try:
            yield next(rows)
        except csv.Error as error:
            raise TrajectoryFileError(path, number, 'file_format', f'not CSV: {error}') \
                from None


def _read_csv(path: Path, text: str) -> TrajectoryFile:
    numbered = [(number, line) for number, line in enumerate(text.splitlines(), 1)
                if line.strip() and not line.lstrip().startswith('#')]
    rows = csv.reader(line for _, line in numbered)
    try:
        header = next(rows)
    except StopIteration:
        raise TrajectoryFileError(path, 0, 'file_format', 'no header line') from None
    except csv.Error as error:
        raise TrajectoryFileError(path, numbered[0][0], 'file_format', f'not CSV: {error}') \
            from None
    names_line = numbered[0][0]
    joints, fields = _csv_columns(path, names_line, header)
    width = len(header)
    values = array('d')
    lines = []
    for (number, _), row in zip(numbered[1:], _rows(path, numbered[1:], rows)):
        if len(lines) == MAX_TRAJECTORY_POINTS:
            raise TrajectoryFileError(path, number, 'too_many_points', 'more than the '
                                      f'{MAX_TRAJECTORY_POINTS} points accepted')
        if len(row) != width:
            raise TrajectoryFileError(path, number, 'file_format', f'{len(row)} cells, the '
                                      f'header has {width}', point=len(lines))
        for column, cell in enumerate(row):
            try:
                values.append(float(cell))
            except ValueError:
                raise TrajectoryFileError(path, number, 'not_a_number', f'{header[column]}: '
                                          f'{cell!r} is not a number', point=len(lines)) \
                    from None
        lines.append(number)
    table = np.frombuffer(values, dtype=np.float64).reshape(len(lines), width)
    empty: tuple[float, ...] = ()
    views = {name: table[:, columns] for name, columns in fields.items()}
    points = tuple(TrajectoryPoint(
        float(table[i, 0]), views['positions'][i],
        views['velocities'][i] if 'velocities' in views else empty,
        views['accelerations'][i] if 'accelerations' in views else empty)
        for i in range(len(lines)))
    return TrajectoryFile(path, JointTrajectory(tuple(joints), points, 0.0), tuple(lines),
                          names_line)
