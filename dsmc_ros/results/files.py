"""trajectory.csv and metrics.json, written by `dsmc_sim` and `dsmc_analyze` alike.

trajectory.csv has the header `t,q1..qn,dq1..dqn,qd1..qdn,tau1..taun,sigma1..sigman` for n
joints (`csv_columns`; for the paper's two `t,q1,q2,dq1,dq2,qd1,qd2,tau1,tau2,sigma1,sigma2`) and
one row per sample k: the state at t_k, the reference at t_k, the torque held over [t_k, t_k+1)
and sigma(k). Units: s, rad, rad/s, rad, N m, rad (m, m/s, N for a prismatic joint). The joint
names, in column order, are metrics.json's `joints`.
"""
from __future__ import annotations

from collections.abc import Mapping
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.record import Trajectory

QUANTITIES = ('q', 'dq', 'qd', 'tau', 'sigma')
"""The per-joint column groups of trajectory.csv, in order."""


def csv_columns(joint_count: int) -> tuple[str, ...]:
    """Return the columns of trajectory.csv for n joints: t, then each quantity's n columns."""
    return ('t', *(f'{quantity}{i}' for quantity in QUANTITIES
                   for i in range(1, joint_count + 1)))


CSV_COLUMNS = csv_columns(2)
"""The columns of the paper's two-joint arm."""


def write_trajectory_csv(path: str | Path, trajectory: Trajectory) -> None:
    """Write trajectory.csv (repr precision: a float read back is the same float)."""
    table = trajectory.as_columns()
    with open(path, 'w', encoding='utf-8', newline='') as stream:
        stream.write(','.join(csv_columns(len(trajectory.joints))) + '\n')
        stream.writelines(','.join(map(repr, row)) + '\n' for row in table.tolist())


def read_trajectory_csv(path: str | Path) -> NDArray[np.float64]:
    """Read trajectory.csv back into an (N, 1 + 5 n) array; checks the header."""
    with open(path, encoding='utf-8') as stream:
        header = stream.readline().strip()
        count = (header.count(',') // len(QUANTITIES)) if header else 0
        if header != ','.join(csv_columns(count)):
            raise ValueError(f'{path}: unexpected header {header!r}')
        return np.loadtxt(stream, delimiter=',', ndmin=2)


def write_strict_json(path: str | Path, data: Mapping[str, Any]) -> None:
    """Write `data` as indented JSON, NaN and inf as null: strict JSON that every parser reads."""
    def clean(value: Any) -> Any:
        if isinstance(value, float) and not math.isfinite(value):
            return None
        if isinstance(value, Mapping):
            return {k: clean(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [clean(v) for v in value]
        return value
    Path(path).write_text(json.dumps(clean(data), indent=2) + '\n', encoding='utf-8')


def write_metrics_json(path: str | Path, metrics: Mapping[str, Any]) -> None:
    """Write metrics.json (NaN/inf are written as null: the file stays strict JSON)."""
    write_strict_json(path, metrics)
