"""A closed-loop run as arrays, its CSV and metrics files; shared by `dsmc_sim` and `dsmc_analyze`.

trajectory.csv has the header `t,q1,q2,dq1,dq2,qd1,qd2,tau1,tau2,sigma1,sigma2` and one row per
sample k: the state at t_k, the reference at t_k, the torque held over [t_k, t_k+1) and sigma(k).
Units: s, rad, rad/s, rad, N m, rad.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

CSV_COLUMNS = ('t', 'q1', 'q2', 'dq1', 'dq2', 'qd1', 'qd2', 'tau1', 'tau2', 'sigma1', 'sigma2')
DEFAULT_TRANSIENT_TIME = 1.0
"""Seconds after the start excluded from the max ||sigma|| metric (the reaching phase)."""


@dataclass(frozen=True)
class Event:
    """Something that happened during a run, for plot markers and metrics.json.

    Attributes:
        time: Simulation time [s].
        kind: 'mass' (payload change) or 'parameter' (a live retune).
        description: Human-readable text, e.g. 'epsilon = 0.05'.
        values: Machine-readable details.

    """

    time: float
    kind: str
    description: str
    values: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Trajectory:
    """Per-sample data of a run; arrays of shape (N,) or (N, 2).

    Attributes:
        t: t_k [s].
        q, dq: Joint angles [rad] and velocities [rad/s] at t_k.
        qd: Reference qd(k) [rad].
        tau: Torque held over [t_k, t_k+1) [N m].
        sigma: Sliding surface sigma(k) [rad].
        joints: Joint names.
        sample_time: Ts [s].
        epsilon: Boundary-layer width in force at the end of the run [rad].
        mass_change_time: Simulation time of the scheduled payload change [s], or None.
        events: Mass changes and parameter changes, in time order.

    """

    t: NDArray[np.float64]
    q: NDArray[np.float64]
    dq: NDArray[np.float64]
    qd: NDArray[np.float64]
    tau: NDArray[np.float64]
    sigma: NDArray[np.float64]
    joints: tuple[str, ...] = ('joint1', 'joint2')
    sample_time: float = 1e-4
    epsilon: float = 0.03
    mass_change_time: float | None = None
    events: tuple[Event, ...] = ()

    @property
    def error(self) -> NDArray[np.float64]:
        """Tracking error e(k) = q(k) - qd(k) [rad]."""
        return self.q - self.qd

    def as_columns(self) -> NDArray[np.float64]:
        """The CSV table, shape (N, 11), in CSV_COLUMNS order."""
        return np.column_stack((self.t, self.q, self.dq, self.qd, self.tau, self.sigma))


def write_trajectory_csv(path: str | Path, trajectory: Trajectory) -> None:
    """Write trajectory.csv (repr precision: a float read back is the same float)."""
    table = trajectory.as_columns()
    with open(path, 'w', encoding='utf-8', newline='') as stream:
        stream.write(','.join(CSV_COLUMNS) + '\n')
        stream.writelines(','.join(map(repr, row)) + '\n' for row in table.tolist())


def read_trajectory_csv(path: str | Path) -> NDArray[np.float64]:
    """Read trajectory.csv back into an (N, 11) array; checks the header."""
    with open(path, encoding='utf-8') as stream:
        header = stream.readline().strip()
        if header != ','.join(CSV_COLUMNS):
            raise ValueError(f'{path}: unexpected header {header!r}')
        return np.loadtxt(stream, delimiter=',', ndmin=2)


def _rms(values: NDArray[np.float64]) -> float | None:
    return float(np.sqrt(np.mean(values ** 2))) if values.size else None


def _max_abs(values: NDArray[np.float64]) -> float | None:
    return float(np.max(np.abs(values))) if values.size else None


def compute_metrics(
    trajectory: Trajectory, transient_time: float = DEFAULT_TRANSIENT_TIME,
) -> dict[str, Any]:
    """Tracking, sliding and effort metrics of a run.

    - per joint: RMS and max |e| [rad] before and after the mass change (after = t_k >= the
      change; with no change everything counts as before);
    - max ||sigma|| [rad] after `transient_time` [s]; fraction of all samples with
      ||sigma|| <= epsilon;
    - per joint: total variation sum_k |tau(k+1) - tau(k)| [N m] (a chattering measure), max
      |tau| [N m], control energy sum_k tau(k)^2 Ts [N^2 m^2 s]; and the total energy.
    """
    error = trajectory.error
    change = trajectory.mass_change_time
    after = trajectory.t >= change if change is not None else np.zeros(len(trajectory.t), bool)
    sigma_norm = np.hypot(trajectory.sigma[:, 0], trajectory.sigma[:, 1])
    settled = trajectory.t >= transient_time
    energy = trajectory.tau ** 2 * trajectory.sample_time
    joints: dict[str, Any] = {}
    for index, name in enumerate(trajectory.joints):
        joints[name] = {
            'rms_error_before_change': _rms(error[~after, index]),
            'max_abs_error_before_change': _max_abs(error[~after, index]),
            'rms_error_after_change': _rms(error[after, index]),
            'max_abs_error_after_change': _max_abs(error[after, index]),
            'torque_total_variation': float(np.sum(np.abs(np.diff(trajectory.tau[:, index])))),
            'max_abs_torque': _max_abs(trajectory.tau[:, index]),
            'control_energy': float(np.sum(energy[:, index])),
        }
    return {
        'samples': int(len(trajectory.t)),
        'sample_time': trajectory.sample_time,
        'duration': float(len(trajectory.t) * trajectory.sample_time),
        'mass_change_time': change,
        'epsilon': trajectory.epsilon,
        'transient_time': transient_time,
        'units': {'error': 'rad', 'sigma': 'rad', 'torque': 'N m',
                  'total_variation': 'N m', 'control_energy': 'N^2 m^2 s'},
        'joints': joints,
        'max_sigma_norm_after_transient': _max_abs(sigma_norm[settled]),
        'fraction_sigma_within_epsilon': float(np.mean(sigma_norm <= trajectory.epsilon)),
        'control_energy_total': float(np.sum(energy)),
        'finite': bool(np.all(np.isfinite(trajectory.as_columns()))),
        'events': [{'time': e.time, 'kind': e.kind, 'description': e.description,
                    **{k: v for k, v in e.values.items()}} for e in trajectory.events],
    }


def write_metrics_json(path: str | Path, metrics: Mapping[str, Any]) -> None:
    """Write metrics.json (NaN/inf are written as null: the file stays strict JSON)."""
    def clean(value: Any) -> Any:
        if isinstance(value, float) and not math.isfinite(value):
            return None
        if isinstance(value, Mapping):
            return {k: clean(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [clean(v) for v in value]
        return value
    Path(path).write_text(json.dumps(clean(metrics), indent=2) + '\n', encoding='utf-8')
