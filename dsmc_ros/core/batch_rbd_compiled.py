"""Compiled batch rigid-body kernels (numba): ABA, RNEA, CRBA and the RK4 plant step.

The same algorithms as the NumPy reference `batch_rbd` (held equal to it, and to pinocchio, by
test/unit/test_batch_rbd.py), compiled with numba and run scenario after scenario, each
scenario in registers and small scratch arrays. Where `batch_rbd` carries spatial quantities
joint frame to joint frame with 6x6 transforms, these carry them in the base frame, as
pinocchio's own ABA does: body inertias are moved to the base frame once per evaluation, and
articulated inertias, forces and the composite inertias of CRBA are then summed to the parent
without a transform. The algorithms are Featherstone's (Rigid Body Dynamics Algorithms, 2008:
ABA Table 7.1, RNEA Table 5.1, CRBA Table 6.2), in pinocchio's conventions (`rbd_chain`).

`plant_step` is a whole sample of the RK4 plant step (`urdf_batch.UrdfBatchStep`) in one call:
four ABA evaluations per RK4 step at the stage points x + (h/2) k1, x + (h/2) k2, x + h k3, x
advanced by h/6 k1 + h/3 k2 + h/3 k3 + h/6 k4, the torque held.

numba is optional: without it `AVAILABLE` is False and `urdf_batch` runs the NumPy kernels.
Compiled code is cached on disk (numba's cache=True), so a process compiles it once.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .rbd_chain import PRISMATIC
from .robot_model import FloatArray

if TYPE_CHECKING:
    from .urdf_batch import UrdfBatchDynamics

try:
    import numba
except ImportError:  # the NumPy kernels run instead
    numba = None

AVAILABLE = numba is not None
"""True if numba imports and these kernels can run."""


def _compile(function):  # noqa: ANN001, ANN202
    if not AVAILABLE:
        return function
    return numba.njit(cache=True, nogil=True, fastmath={'contract'})(function)


@_compile
def _kinematics(prismatic, parents, rotations, translations, inertias, q, dq, world_r,
                world_p, motion, velocity, bias_acceleration, spatial, work, vectors):
    """Place the bodies in the base frame: S, v, c = v x S dq and the 6x6 body inertias.

    work (3, 3, 3) and vectors (>= 2, 6) are scratch space (no allocation per call).
    """
    n = len(parents)
    local, body, turned = work[0], work[1], work[2]
    offset, rh = vectors[0], vectors[1]
    for j in range(n):
        angle = q[j]
        if prismatic[j]:
            for r in range(3):
                for c in range(3):
                    local[r, c] = rotations[j, r, c]
        else:
            cos, sin = np.cos(angle), np.sin(angle)
            for r in range(3):
                local[r, 0] = rotations[j, r, 0] * cos + rotations[j, r, 1] * sin
                local[r, 1] = rotations[j, r, 1] * cos - rotations[j, r, 0] * sin
                local[r, 2] = rotations[j, r, 2]
        for r in range(3):
            offset[r] = translations[j, r]
            if prismatic[j]:
                offset[r] += rotations[j, r, 2] * angle
        parent = parents[j]
        for r in range(3):
            if parent < 0:
                world_p[j, r] = offset[r]
                for c in range(3):
                    world_r[j, r, c] = local[r, c]
            else:
                world_p[j, r] = world_p[parent, r] + (world_r[parent, r, 0] * offset[0]
                                                      + world_r[parent, r, 1] * offset[1]
                                                      + world_r[parent, r, 2] * offset[2])
                for c in range(3):
                    world_r[j, r, c] = (world_r[parent, r, 0] * local[0, c]
                                        + world_r[parent, r, 1] * local[1, c]
                                        + world_r[parent, r, 2] * local[2, c])
        ax, ay, az = world_r[j, 0, 2], world_r[j, 1, 2], world_r[j, 2, 2]
        px, py, pz = world_p[j, 0], world_p[j, 1], world_p[j, 2]
        if prismatic[j]:
            motion[j, 0], motion[j, 1], motion[j, 2] = ax, ay, az
            motion[j, 3] = motion[j, 4] = motion[j, 5] = 0.0
        else:  # a turn about the axis through p: linear part p x a at the base origin
            motion[j, 0] = py * az - pz * ay
            motion[j, 1] = pz * ax - px * az
            motion[j, 2] = px * ay - py * ax
            motion[j, 3], motion[j, 4], motion[j, 5] = ax, ay, az
        rate = dq[j]
        for k in range(6):
            velocity[j, k] = motion[j, k] * rate + (0.0 if parent < 0 else velocity[parent, k])
        # c = v x (S dq): (w x m_v + v_v x m_w, w x m_w)
        mvx, mvy, mvz = motion[j, 0] * rate, motion[j, 1] * rate, motion[j, 2] * rate
        mwx, mwy, mwz = motion[j, 3] * rate, motion[j, 4] * rate, motion[j, 5] * rate
        vx, vy, vz = velocity[j, 0], velocity[j, 1], velocity[j, 2]
        wx, wy, wz = velocity[j, 3], velocity[j, 4], velocity[j, 5]
        bias_acceleration[j, 0] = wy * mvz - wz * mvy + vy * mwz - vz * mwy
        bias_acceleration[j, 1] = wz * mvx - wx * mvz + vz * mwx - vx * mwz
        bias_acceleration[j, 2] = wx * mvy - wy * mvx + vx * mwy - vy * mwx
        bias_acceleration[j, 3] = wy * mwz - wz * mwy
        bias_acceleration[j, 4] = wz * mwx - wx * mwz
        bias_acceleration[j, 5] = wx * mwy - wy * mwx
        # the body inertia in the base frame: m, h_w = R h + m p, I_w about the base origin
        mass = inertias[j, 0]
        for r in range(3):
            rh[r] = (world_r[j, r, 0] * inertias[j, 1] + world_r[j, r, 1] * inertias[j, 2]
                     + world_r[j, r, 2] * inertias[j, 3])
        body[0, 0], body[0, 1], body[0, 2] = inertias[j, 4], inertias[j, 5], inertias[j, 6]
        body[1, 0], body[1, 1], body[1, 2] = inertias[j, 5], inertias[j, 7], inertias[j, 8]
        body[2, 0], body[2, 1], body[2, 2] = inertias[j, 6], inertias[j, 8], inertias[j, 9]
        # turned = R I_o
        for r in range(3):
            for c in range(3):
                turned[r, c] = (world_r[j, r, 0] * body[0, c] + world_r[j, r, 1] * body[1, c]
                                + world_r[j, r, 2] * body[2, c])
        p = (px, py, pz)
        shift = (2.0 * (px * rh[0] + py * rh[1] + pz * rh[2])
                 + mass * (px * px + py * py + pz * pz))
        for k in range(6):
            for i in range(6):
                spatial[j, k, i] = 0.0
        for r in range(3):
            for c in range(r, 3):
                value = (turned[r, 0] * world_r[j, c, 0] + turned[r, 1] * world_r[j, c, 1]
                         + turned[r, 2] * world_r[j, c, 2])
                value -= rh[r] * p[c] + p[r] * rh[c] + mass * p[r] * p[c]
                if r == c:
                    value += shift
                spatial[j, 3 + r, 3 + c] = spatial[j, 3 + c, 3 + r] = value
            spatial[j, r, r] = mass
        hx = rh[0] + mass * px
        hy = rh[1] + mass * py
        hz = rh[2] + mass * pz
        # [[m 1, -[h]x], [[h]x, I]]
        spatial[j, 4, 0], spatial[j, 5, 0], spatial[j, 3, 1] = hz, -hy, -hz
        spatial[j, 5, 1], spatial[j, 3, 2], spatial[j, 4, 2] = hx, hy, -hx
        for r in range(3):
            for c in range(3):
                spatial[j, c, 3 + r] = spatial[j, 3 + r, c]


@_compile
def _inertia_force(spatial, j, vector, out, force):
    """Set out = vector x* (spatial[j] vector), a body's bias force (force: scratch, 6)."""
    for r in range(6):
        total = 0.0
        for c in range(6):
            total += spatial[j, r, c] * vector[c]
        force[r] = total
    vx, vy, vz, wx, wy, wz = vector[0], vector[1], vector[2], vector[3], vector[4], vector[5]
    out[0] = wy * force[2] - wz * force[1]
    out[1] = wz * force[0] - wx * force[2]
    out[2] = wx * force[1] - wy * force[0]
    out[3] = wy * force[5] - wz * force[4] + vy * force[2] - vz * force[1]
    out[4] = wz * force[3] - wx * force[5] + vz * force[0] - vx * force[2]
    out[5] = wx * force[4] - wy * force[3] + vx * force[1] - vy * force[0]


@_compile
def _aba_one(prismatic, parents, rotations, translations, gravity, inertias, q, dq, tau,
             ddq, world_r, world_p, motion, velocity, bias_acceleration, spatial, bias,
             column, pivot, torque, acceleration, work, vectors):
    """ABA for one scenario, in the chain's order: ddq from q, dq, tau."""
    n = len(parents)
    _kinematics(prismatic, parents, rotations, translations, inertias, q, dq, world_r,
                world_p, motion, velocity, bias_acceleration, spatial, work, vectors)
    gain = vectors[3]
    for j in range(n):
        _inertia_force(spatial, j, velocity[j], bias[j], vectors[2])
    for j in range(n - 1, -1, -1):
        for r in range(6):
            total = 0.0
            for c in range(6):
                total += spatial[j, r, c] * motion[j, c]
            column[j, r] = total
        d = 0.0
        u = tau[j]
        for r in range(6):
            d += motion[j, r] * column[j, r]
            u -= motion[j, r] * bias[j, r]
        pivot[j] = d
        torque[j] = u
        parent = parents[j]
        if parent >= 0:
            for r in range(6):
                gain[r] = column[j, r] / d
            for r in range(6):
                total = bias[j, r] + gain[r] * u
                for c in range(6):
                    reduced = spatial[j, r, c] - gain[r] * column[j, c]
                    spatial[parent, r, c] += reduced
                    total += reduced * bias_acceleration[j, c]
                bias[parent, r] += total
    for j in range(n):
        parent = parents[j]
        for r in range(6):
            base = (-gravity[r] if r < 3 else 0.0) if parent < 0 else acceleration[parent, r]
            acceleration[j, r] = base + bias_acceleration[j, r]
        total = torque[j]
        for r in range(6):
            total -= column[j, r] * acceleration[j, r]
        value = total / pivot[j]
        ddq[j] = value
        for r in range(6):
            acceleration[j, r] += motion[j, r] * value


@_compile
def _rnea_one(prismatic, parents, rotations, translations, gravity, inertias, q, dq, ddq,
              tau, world_r, world_p, motion, velocity, bias_acceleration, spatial, force,
              acceleration, work, vectors):
    """RNEA for one scenario, in the chain's order: tau from q, dq, ddq."""
    n = len(parents)
    _kinematics(prismatic, parents, rotations, translations, inertias, q, dq, world_r,
                world_p, motion, velocity, bias_acceleration, spatial, work, vectors)
    for j in range(n):
        parent = parents[j]
        for r in range(6):
            base = (-gravity[r] if r < 3 else 0.0) if parent < 0 else acceleration[parent, r]
            acceleration[j, r] = base + bias_acceleration[j, r] + motion[j, r] * ddq[j]
        _inertia_force(spatial, j, velocity[j], force[j], vectors[2])
        for r in range(6):
            total = 0.0
            for c in range(6):
                total += spatial[j, r, c] * acceleration[j, c]
            force[j, r] += total
    for j in range(n - 1, -1, -1):
        total = 0.0
        for r in range(6):
            total += motion[j, r] * force[j, r]
        tau[j] = total
        parent = parents[j]
        if parent >= 0:
            for r in range(6):
                force[parent, r] += force[j, r]


@_compile
def _crba_one(prismatic, parents, rotations, translations, inertias, q, mass, world_r,
              world_p, motion, velocity, bias_acceleration, spatial, zero, work, vectors):
    """CRBA for one scenario, in the chain's order: M(q) (both triangles)."""
    n = len(parents)
    _kinematics(prismatic, parents, rotations, translations, inertias, q, zero, world_r,
                world_p, motion, velocity, bias_acceleration, spatial, work, vectors)
    for j in range(n - 1, -1, -1):
        parent = parents[j]
        if parent >= 0:
            for r in range(6):
                for c in range(6):
                    spatial[parent, r, c] += spatial[j, r, c]
    column = vectors[2]
    for j in range(n):
        for r in range(6):
            total = 0.0
            for c in range(6):
                total += spatial[j, r, c] * motion[j, c]
            column[r] = total
        k = j
        while k >= 0:
            total = 0.0
            for r in range(6):
                total += motion[k, r] * column[r]
            mass[k, j] = mass[j, k] = total
            k = parents[k]


@_compile
def _forward_batch(prismatic, parents, rotations, translations, gravity, inertias, order, q,
                   dq, tau, out):
    n = len(parents)
    count = q.shape[1]
    world_r, world_p = np.empty((n, 3, 3)), np.empty((n, 3))
    motion, velocity, bias_acceleration = np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 6))
    spatial, bias, column = np.empty((n, 6, 6)), np.empty((n, 6)), np.empty((n, 6))
    pivot, torque, acceleration = np.empty(n), np.empty(n), np.empty((n, 6))
    qc, dqc, tauc, ddqc = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    work, vectors = np.empty((3, 3, 3)), np.empty((4, 6))
    for s in range(count):
        for i in range(n):
            qc[order[i]], dqc[order[i]], tauc[order[i]] = q[i, s], dq[i, s], tau[i, s]
        _aba_one(prismatic, parents, rotations, translations, gravity, inertias[s], qc, dqc,
                 tauc, ddqc, world_r, world_p, motion, velocity, bias_acceleration, spatial,
                 bias, column, pivot, torque, acceleration, work, vectors)
        for i in range(n):
            out[i, s] = ddqc[order[i]]


@_compile
def _inverse_batch(prismatic, parents, rotations, translations, gravity, inertias, order, q,
                   dq, ddq, out):
    n = len(parents)
    count = q.shape[1]
    world_r, world_p = np.empty((n, 3, 3)), np.empty((n, 3))
    motion, velocity, bias_acceleration = np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 6))
    spatial, force, acceleration = np.empty((n, 6, 6)), np.empty((n, 6)), np.empty((n, 6))
    qc, dqc, ddqc, tauc = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    work, vectors = np.empty((3, 3, 3)), np.empty((4, 6))
    for s in range(count):
        for i in range(n):
            qc[order[i]], dqc[order[i]], ddqc[order[i]] = q[i, s], dq[i, s], ddq[i, s]
        _rnea_one(prismatic, parents, rotations, translations, gravity, inertias[s], qc, dqc,
                  ddqc, tauc, world_r, world_p, motion, velocity, bias_acceleration, spatial,
                  force, acceleration, work, vectors)
        for i in range(n):
            out[i, s] = tauc[order[i]]


@_compile
def _mass_batch(prismatic, parents, rotations, translations, inertias, order, q, out):
    n = len(parents)
    count = q.shape[1]
    world_r, world_p = np.empty((n, 3, 3)), np.empty((n, 3))
    motion, velocity, bias_acceleration = np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 6))
    spatial, mass = np.empty((n, 6, 6)), np.empty((n, n))
    qc, zero = np.empty(n), np.zeros(n)
    work, vectors = np.empty((3, 3, 3)), np.empty((4, 6))
    for s in range(count):
        for i in range(n):
            qc[order[i]] = q[i, s]
        _crba_one(prismatic, parents, rotations, translations, inertias[s], qc, mass, world_r,
                  world_p, motion, velocity, bias_acceleration, spatial, zero, work, vectors)
        for i in range(n):
            for k in range(n):
                out[i, k, s] = mass[order[i], order[k]]


@_compile
def _plant_step_batch(prismatic, parents, rotations, translations, gravity, inertias, order,
                      state, tau, step, substeps):
    n = len(parents)
    count = state.shape[1]
    world_r, world_p = np.empty((n, 3, 3)), np.empty((n, 3))
    motion, velocity, bias_acceleration = np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 6))
    spatial, bias, column = np.empty((n, 6, 6)), np.empty((n, 6)), np.empty((n, 6))
    pivot, torque, acceleration = np.empty(n), np.empty(n), np.empty((n, 6))
    q0, dq0, tauc = np.empty(n), np.empty(n), np.empty(n)
    qs, dqs = np.empty(n), np.empty(n)
    slopes = np.empty((4, n))  # ddq of each stage; the stage velocities are dq of each stage
    rates = np.empty((4, n))
    work, vectors = np.empty((3, 3, 3)), np.empty((4, 6))
    half = 0.5 * step
    for s in range(count):
        for i in range(n):
            q0[order[i]], dq0[order[i]], tauc[order[i]] = state[i, s], state[n + i, s], tau[i, s]
        for _ in range(substeps):
            for j in range(n):
                qs[j], dqs[j] = q0[j], dq0[j]
            for stage in range(4):
                for j in range(n):
                    rates[stage, j] = dqs[j]
                _aba_one(prismatic, parents, rotations, translations, gravity, inertias[s],
                         qs, dqs, tauc, slopes[stage], world_r, world_p, motion, velocity,
                         bias_acceleration, spatial, bias, column, pivot, torque, acceleration,
                         work, vectors)
                if stage < 3:
                    advance = step if stage == 2 else half
                    for j in range(n):
                        qs[j] = q0[j] + advance * rates[stage, j]
                        dqs[j] = dq0[j] + advance * slopes[stage, j]
            for j in range(n):
                q0[j] += (step / 6.0 * rates[0, j] + step / 3.0 * rates[1, j]
                          + step / 3.0 * rates[2, j] + step / 6.0 * rates[3, j])
                dq0[j] += (step / 6.0 * slopes[0, j] + step / 3.0 * slopes[1, j]
                           + step / 3.0 * slopes[2, j] + step / 6.0 * slopes[3, j])
        for i in range(n):
            state[i, s], state[n + i, s] = q0[order[i]], dq0[order[i]]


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
    _forward_batch(*_structure(dynamics), dynamics.chain.gravity, dynamics.inertias,
                   dynamics.order, _rows(q, dynamics, 'q'), _rows(dq, dynamics, 'dq'),
                   _rows(tau, dynamics, 'tau'), out)
    return out


def inverse_dynamics(dynamics: UrdfBatchDynamics, q: FloatArray, dq: FloatArray,
                     ddq: FloatArray) -> FloatArray:
    """RNEA over the batch: tau, shape (n, N), the models' joint order."""
    out = np.empty((dynamics.joint_count, dynamics.count))
    _inverse_batch(*_structure(dynamics), dynamics.chain.gravity, dynamics.inertias,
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
