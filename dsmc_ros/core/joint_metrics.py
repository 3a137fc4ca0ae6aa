"""Per-joint study metrics: the study metrics of each joint of an n-joint arm on its own.

The study metrics (`study_metrics.STUDY_METRICS`) sum or maximise over the joints; a study of a
6-DOF arm also asks which joint fails. `JOINT_METRICS` are those of them that are defined for
one joint, each joint i = 0 .. n-1 (the index of the per-joint parameters, `eta_sm[i]`) a
column `name[i]` of results.csv. `JointMetricsAccumulator` adds them up while the batch
simulator steps its scenarios, fed by `StudyMetricsAccumulator` with its masks (which samples
count, before and after the change), sample after sample, so each scenario's figures do not
depend on its batch. docs/studies.md documents each one.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

JOINT_METRICS: dict[str, tuple[str, str]] = {
    'rms_error': ('rad', 'sqrt(sum_k e_i(k)^2 / N)'),
    'max_abs_error': ('rad', 'max_k |e_i(k)|'),
    'rms_error_before_change': ('rad', 'rms_error[i] over k < k_c'),
    'max_abs_error_before_change': ('rad', 'max_abs_error[i] over k < k_c'),
    'rms_error_after_change': ('rad', 'rms_error[i] over k >= k_c (nan without a change)'),
    'max_abs_error_after_change': ('rad', 'max_abs_error[i] over k >= k_c'),
    'iae': ('rad s', 'Ts sum_k |e_i(k)|'),
    'torque_total_variation': ('N m', 'sum_{k>=1} |u_i(k) - u_i(k-1)|'),
    'control_energy': ('N^2 m^2 s', 'Ts sum_k u_i(k)^2'),
    'max_abs_torque': ('N m', 'max_k |u_i(k)|'),
}
"""name: (unit, definition for joint i) of each per-joint metric."""


def joint_column(name: str, joint: int) -> str:
    """Return the results.csv column of a per-joint metric for joint index `joint`."""
    return f'{name}[{joint}]'


def joint_columns(names: Sequence[str], joint_count: int) -> tuple[str, ...]:
    """Return the columns of per-joint metrics: each name for joint 0 .. n-1, name by name."""
    return tuple(joint_column(name, joint) for name in names for joint in range(joint_count))


class JointMetricsAccumulator:
    """The per-joint metrics of S scenarios of n joints, accumulated sample by sample.

    Args:
        names: The per-joint metrics to report (JOINT_METRICS keys).
        joint_count: n.
        count: S.

    """

    def __init__(self, names: Sequence[str], joint_count: int, count: int) -> None:
        unknown = [name for name in names if name not in JOINT_METRICS]
        if unknown:
            raise ValueError(f'no per-joint metric {unknown[0]!r}; they are '
                             f'{", ".join(JOINT_METRICS)}')
        self.names = tuple(names)
        self.joint_count = joint_count
        shape = (joint_count, count)
        self._squared_before = np.zeros(shape)
        self._squared_after = np.zeros(shape)
        self._max_before = np.full(shape, -np.inf)
        self._max_after = np.full(shape, -np.inf)
        self._absolute = np.zeros(shape)
        self._variation = np.zeros(shape)
        self._energy = np.zeros(shape)
        self._max_torque = np.full(shape, -np.inf)
        self._errors = any('error' in name or name == 'iae' for name in self.names)
        self._torques = any('torque' in name or name == 'control_energy' for name in self.names)

    def add_sample(self, sample: int, error: FloatArray, torque: FloatArray,
                   previous_torque: FloatArray, counted: NDArray[np.bool_],
                   before: NDArray[np.bool_], after: NDArray[np.bool_]) -> None:
        """Add sample k: e(k), u(k), u(k - 1) shape (n, S); which scenarios count, (S,)."""
        if self._errors:
            squared = error * error
            np.add(self._squared_before, squared, out=self._squared_before, where=before)
            np.add(self._squared_after, squared, out=self._squared_after, where=after)
            absolute = np.abs(error)
            np.maximum(self._max_before, absolute, out=self._max_before, where=before)
            np.maximum(self._max_after, absolute, out=self._max_after, where=after)
            np.add(self._absolute, absolute, out=self._absolute, where=counted)
        if self._torques:
            if sample > 0:
                step = np.abs(torque - previous_torque)
                np.add(self._variation, step, out=self._variation, where=counted)
            np.add(self._energy, torque * torque, out=self._energy, where=counted)
            np.maximum(self._max_torque, np.abs(torque), out=self._max_torque, where=counted)

    def result(self, sample_time: float, sample_count: NDArray[np.int64],
               before_count: NDArray[np.int64],
               diverged: NDArray[np.bool_]) -> dict[str, FloatArray]:
        """Return column -> values (S,) of the requested metrics, nan for diverged scenarios."""
        after_count = sample_count - before_count
        squared = self._squared_before + self._squared_after
        with np.errstate(invalid='ignore', divide='ignore'):
            values = {
                'rms_error': np.sqrt(squared / sample_count),
                'max_abs_error': np.maximum(self._max_before, self._max_after),
                'rms_error_before_change': np.where(
                    before_count > 0, np.sqrt(self._squared_before / before_count), np.nan),
                'max_abs_error_before_change': np.where(
                    before_count > 0, self._max_before, np.nan),
                'rms_error_after_change': np.where(
                    after_count > 0, np.sqrt(self._squared_after / after_count), np.nan),
                'max_abs_error_after_change': np.where(after_count > 0, self._max_after, np.nan),
                'iae': self._absolute * sample_time,
                'torque_total_variation': self._variation,
                'control_energy': self._energy * sample_time,
                'max_abs_torque': self._max_torque,
            }
        columns = {}
        for name in self.names:
            for joint in range(self.joint_count):
                column = np.array(np.broadcast_to(values[name], self._energy.shape)[joint])
                column[diverged] = np.nan
                columns[joint_column(name, joint)] = column
        return columns
