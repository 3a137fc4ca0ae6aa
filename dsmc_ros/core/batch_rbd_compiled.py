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
from .rbd_lanes import AVAILABLE, dynamics_batch, mass_batch, plant_step_batch
from .robot_model import FloatArray

if TYPE_CHECKING:
    from .urdf_batch import UrdfBatchDynamics

__all__ = ['AVAILABLE', 'forward_dynamics', 'inverse_dynamics', 'mass_matrix', 'plant_step']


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
    dynamics_batch(0, *_structure(dynamics), dynamics.chain.gravity, dynamics.inertias,
                   dynamics.order, _rows(q, dynamics, 'q'), _rows(dq, dynamics, 'dq'),
                   _rows(tau, dynamics, 'tau'), out)
    return out


def inverse_dynamics(dynamics: UrdfBatchDynamics, q: FloatArray, dq: FloatArray,
                     ddq: FloatArray) -> FloatArray:
    """RNEA over the batch: tau, shape (n, N), the models' joint order."""
    out = np.empty((dynamics.joint_count, dynamics.count))
    dynamics_batch(1, *_structure(dynamics), dynamics.chain.gravity, dynamics.inertias,
                   dynamics.order, _rows(q, dynamics, 'q'), _rows(dq, dynamics, 'dq'),
                   _rows(ddq, dynamics, 'ddq'), out)
    return out


def mass_matrix(dynamics: UrdfBatchDynamics, q: FloatArray) -> FloatArray:
    """CRBA over the batch: M, shape (n, n, N), the models' joint order."""
    n = dynamics.joint_count
    out = np.empty((n, n, dynamics.count))
    mass_batch(*_structure(dynamics), dynamics.inertias, dynamics.order,
               _rows(q, dynamics, 'q'), out)
    return out


def plant_step(dynamics: UrdfBatchDynamics, state: FloatArray, torque: FloatArray,
               sample_time: float, substeps: int) -> None:
    """One sample of RK4 with the torque held, in place on state (2n, N) (module docstring)."""
    n = dynamics.joint_count
    if state.shape != (2 * n, dynamics.count) or state.dtype != np.float64:
        raise ValueError(f'state must be float64 of shape ({2 * n}, {dynamics.count}), got '
                         f'{state.dtype} {state.shape}')
    plant_step_batch(*_structure(dynamics), dynamics.chain.gravity, dynamics.inertias,
                     dynamics.order, state, _rows(torque, dynamics, 'torque'),
                     sample_time / substeps, substeps)
