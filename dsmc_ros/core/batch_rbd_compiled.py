"""Compiled batch rigid-body dynamics (numba): ABA, RNEA, CRBA and the RK4 plant step.

The same algorithms as the NumPy reference `batch_rbd` (held equal to it, and to pinocchio, by
test/unit/test_batch_rbd.py), compiled with numba: a batch is gathered into groups of
`rbd_lanes.LANES` scenarios in the chain's joint order, the lane kernels of `rbd_lanes` run on
each group, and the results are scattered back into the models' order (n, N). A batch whose
size is not a multiple of LANES fills its last group with copies of its last scenario.

`plant_step` is one sample of the RK4 plant step (`urdf_batch.UrdfBatchStep`) in one call: four
ABA evaluations per RK4 step at x + (h/2) k1, x + (h/2) k2, x + h k3, then
x += h/6 k1 + h/3 k2 + h/3 k3 + h/6 k4, the torque held.

numba is optional: without it `AVAILABLE` is False and `urdf_batch` runs the NumPy kernels.
Compiled code is cached on disk (numba's cache=True), so a process compiles it once.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .rbd_chain import PRISMATIC
from .rbd_lanes import (
    aba_lanes, AVAILABLE, compile_kernel, crba_lanes, lane_scratch, LANES, rnea_lanes)
from .robot_model import FloatArray

if TYPE_CHECKING:
    from .urdf_batch import UrdfBatchDynamics

__all__ = ['AVAILABLE', 'forward_dynamics', 'inverse_dynamics', 'mass_matrix', 'plant_step']


@compile_kernel
def _gather(rows, order, first, count, out, offset):
    """Copy scenarios first.. of rows (model order) into lanes (chain order); pad with the last."""
    n = len(order)
    for w in range(LANES):
        s = min(first + w, count - 1)
        for i in range(n):
            out[order[i], w] = rows[offset + i, s]


@compile_kernel
def _gather_inertias(inertias, first, out):
    count, n, fields = inertias.shape
    for w in range(LANES):
        s = min(first + w, count - 1)
        for j in range(n):
            for k in range(fields):
                out[j, k, w] = inertias[s, j, k]


@compile_kernel
def _scatter(lanes, order, first, count, rows, offset):
    n = len(order)
    for w in range(min(LANES, count - first)):
        for i in range(n):
            rows[offset + i, first + w] = lanes[order[i], w]


@compile_kernel
def _dynamics_batch(kind, prismatic, parents, rotations, translations, gravity, inertias,
                    order, a, b, c, out):
    """Run ABA (kind 0: a, b, c = q, dq, tau) or RNEA (1: q, dq, ddq) into out (n, N)."""
    n = len(parents)
    count = a.shape[1]
    scratch = lane_scratch(n)
    lane_inertias = np.empty((n, 10, LANES))
    qa, qb, qc, result = (np.empty((n, LANES)), np.empty((n, LANES)), np.empty((n, LANES)),
                          np.empty((n, LANES)))
    for first in range(0, count, LANES):
        _gather_inertias(inertias, first, lane_inertias)
        _gather(a, order, first, count, qa, 0)
        _gather(b, order, first, count, qb, 0)
        _gather(c, order, first, count, qc, 0)
        if kind == 0:
            aba_lanes(prismatic, parents, rotations, translations, gravity, lane_inertias, qa, qb,
                      qc, result, scratch)
        else:
            rnea_lanes(prismatic, parents, rotations, translations, gravity, lane_inertias, qa, qb,
                       qc, result, scratch)
        _scatter(result, order, first, count, out, 0)


@compile_kernel
def _mass_batch(prismatic, parents, rotations, translations, inertias, order, q, out):
    n = len(parents)
    count = q.shape[1]
    scratch = lane_scratch(n)
    lane_inertias = np.empty((n, 10, LANES))
    # entries of joints on different branches stay zero
    lane_q, zero, mass = np.empty((n, LANES)), np.zeros((n, LANES)), np.zeros((n, n, LANES))
    for first in range(0, count, LANES):
        _gather_inertias(inertias, first, lane_inertias)
        _gather(q, order, first, count, lane_q, 0)
        crba_lanes(prismatic, parents, rotations, translations, lane_inertias, lane_q, zero, mass,
                   scratch)
        for w in range(min(LANES, count - first)):
            for i in range(n):
                for k in range(n):
                    out[i, k, first + w] = mass[order[i], order[k], w]


@compile_kernel
def _plant_step_batch(prismatic, parents, rotations, translations, gravity, inertias, order,
                      state, tau, step, substeps):
    n = len(parents)
    count = state.shape[1]
    scratch = lane_scratch(n)
    lane_inertias = np.empty((n, 10, LANES))
    q0, dq0, lane_tau = np.empty((n, LANES)), np.empty((n, LANES)), np.empty((n, LANES))
    qs, dqs = np.empty((n, LANES)), np.empty((n, LANES))
    rates, slopes = np.empty((4, n, LANES)), np.empty((4, n, LANES))
    half = 0.5 * step
    for first in range(0, count, LANES):
        _gather_inertias(inertias, first, lane_inertias)
        _gather(state, order, first, count, q0, 0)
        _gather(state, order, first, count, dq0, n)
        _gather(tau, order, first, count, lane_tau, 0)
        for _ in range(substeps):
            for j in range(n):
                for w in range(LANES):
                    qs[j, w], dqs[j, w] = q0[j, w], dq0[j, w]
            for stage in range(4):
                for j in range(n):
                    for w in range(LANES):
                        rates[stage, j, w] = dqs[j, w]
                aba_lanes(prismatic, parents, rotations, translations, gravity, lane_inertias, qs,
                          dqs, lane_tau, slopes[stage], scratch)
                if stage < 3:
                    advance = step if stage == 2 else half
                    for j in range(n):
                        for w in range(LANES):
                            qs[j, w] = q0[j, w] + advance * rates[stage, j, w]
                            dqs[j, w] = dq0[j, w] + advance * slopes[stage, j, w]
            for j in range(n):
                for w in range(LANES):
                    q0[j, w] += (step / 6.0 * rates[0, j, w] + step / 3.0 * rates[1, j, w]
                                 + step / 3.0 * rates[2, j, w] + step / 6.0 * rates[3, j, w])
                    dq0[j, w] += (step / 6.0 * slopes[0, j, w] + step / 3.0 * slopes[1, j, w]
                                  + step / 3.0 * slopes[2, j, w]
                                  + step / 6.0 * slopes[3, j, w])
        _scatter(q0, order, first, count, state, 0)
        _scatter(dq0, order, first, count, state, n)


def _structure(dynamics: UrdfBatchDynamics) -> tuple:
    chain = dynamics.chain
    return ((chain.kinds == PRISMATIC), chain.parents, chain.rotations, chain.translations)


def _rows(values: FloatArray, dynamics: UrdfBatchDynamics, name: str) -> FloatArray:
    array = np.asarray(values, dtype=np.float64)
    if array.shape != (dynamics.joint_count, dynamics.count):
        raise ValueError(f'{name} must have shape ({dynamics.joint_count}, {dynamics.count}), '
                         f'got {array.shape}')
    return array


def forward_dynamics(dynamics: UrdfBatchDynamics, q: FloatArray, dq: FloatArray,
                     tau: FloatArray) -> FloatArray:
    """ABA over the batch: ddq, shape (n, N), the models' joint order."""
    out = np.empty((dynamics.joint_count, dynamics.count))
    _dynamics_batch(0, *_structure(dynamics), dynamics.chain.gravity, dynamics.inertias,
                    dynamics.order, _rows(q, dynamics, 'q'), _rows(dq, dynamics, 'dq'),
                    _rows(tau, dynamics, 'tau'), out)
    return out


def inverse_dynamics(dynamics: UrdfBatchDynamics, q: FloatArray, dq: FloatArray,
                     ddq: FloatArray) -> FloatArray:
    """RNEA over the batch: tau, shape (n, N), the models' joint order."""
    out = np.empty((dynamics.joint_count, dynamics.count))
    _dynamics_batch(1, *_structure(dynamics), dynamics.chain.gravity, dynamics.inertias,
                    dynamics.order, _rows(q, dynamics, 'q'), _rows(dq, dynamics, 'dq'),
                    _rows(ddq, dynamics, 'ddq'), out)
    return out


def mass_matrix(dynamics: UrdfBatchDynamics, q: FloatArray) -> FloatArray:
    """CRBA over the batch: M, shape (n, n, N), the models' joint order."""
    n = dynamics.joint_count
    out = np.empty((n, n, dynamics.count))
    _mass_batch(*_structure(dynamics), dynamics.inertias, dynamics.order,
                _rows(q, dynamics, 'q'), out)
    return out


def plant_step(dynamics: UrdfBatchDynamics, state: FloatArray, torque: FloatArray,
               sample_time: float, substeps: int) -> None:
    """One sample of RK4 with the torque held, in place on state (2n, N) (module docstring)."""
    n = dynamics.joint_count
    if state.shape != (2 * n, dynamics.count) or state.dtype != np.float64:
        raise ValueError(f'state must be float64 of shape ({2 * n}, {dynamics.count}), got '
                         f'{state.dtype} {state.shape}')
    _plant_step_batch(*_structure(dynamics), dynamics.chain.gravity, dynamics.inertias,
                      dynamics.order, state, _rows(torque, dynamics, 'torque'),
                      sample_time / substeps, substeps)
