"""Batch rigid-body kernels on lanes (numba): ABA, RNEA and CRBA for LANES scenarios at once.

The kernels of `batch_rbdcompile_kerneld` (which gathers a batch into groups of LANES scenarios and
runs these on each). Two choices make them fast:

- Spatial quantities live in the base frame, as in pinocchio's own ABA: each body's inertia is
  moved to the base frame once per evaluation, and articulated inertias, forces and the
  composite inertias of CRBA are then summed into the parent without a 6x6 transform.
- Scenarios run LANES at a time: every scratch array ends in a lane axis, and every operation
  is a loop over the lanes, which LLVM turns into SIMD instructions (all scenarios of a batch
  share one structure, so they take the same branches).

The algorithms are Featherstone's (Rigid Body Dynamics Algorithms, 2008: ABA Table 7.1, RNEA
Table 5.1, CRBA Table 6.2), in pinocchio's conventions (`rbd_chain`), the same as the NumPy
reference `batch_rbd`. fastmath is limited to contraction and reassociation: NaN and inf
propagate as in NumPy (a diverging scenario is still seen as one). numba is optional: without
it `AVAILABLE` is False and nothing here is compiled.
"""
from __future__ import annotations

import numpy as np

try:
    import numba
except ImportError:  # the NumPy kernels run instead
    numba = None

AVAILABLE = numba is not None
"""True if numba imports and these kernels can run."""
LANES = 64
"""Scenarios computed together (the lane axis of every scratch array)."""


def compile_kernel(function=None, inline='never'):  # noqa: ANN001, ANN202
    if function is None:
        return lambda function: compile_kernel(function, inline)
    if not AVAILABLE:
        return function
    return numba.njit(cache=True, nogil=True, error_model='numpy', inline=inline,
                      fastmath={'contract', 'reassoc', 'nsz', 'arcp'})(function)


@compile_kernel
def _kinematics(prismatic, parents, rotations, translations, inertias, q, dq, world_r,
                world_p, motion, velocity, bias_acceleration, spatial, local, offset, trig):
    """Place the bodies in the base frame: S, v, c = v x S dq and the 6x6 body inertias.

    Lane arrays (last axis LANES): inertias (n, 10), q and dq (n,); out: world_r (n, 3, 3),
    world_p (n, 3), motion S (n, 6), velocity (n, 6), bias_acceleration c (n, 6), spatial
    (n, 6, 6); local (3, 3), offset (3,) and trig (2,) are scratch.
    """
    n = len(parents)
    for j in range(n):
        parent = parents[j]
        if prismatic[j]:
            for r in range(3):
                a0, a1, a2 = rotations[j, r, 0], rotations[j, r, 1], rotations[j, r, 2]
                t = translations[j, r]
                for w in range(LANES):
                    local[r, 0, w] = a0
                    local[r, 1, w] = a1
                    local[r, 2, w] = a2
                    offset[r, w] = t + a2 * q[j, w]
        else:
            for w in range(LANES):
                trig[0, w] = np.cos(q[j, w])
                trig[1, w] = np.sin(q[j, w])
            for r in range(3):  # R_T Rz(q)
                a0, a1, a2 = rotations[j, r, 0], rotations[j, r, 1], rotations[j, r, 2]
                t = translations[j, r]
                for w in range(LANES):
                    local[r, 0, w] = a0 * trig[0, w] + a1 * trig[1, w]
                    local[r, 1, w] = a1 * trig[0, w] - a0 * trig[1, w]
                    local[r, 2, w] = a2
                    offset[r, w] = t
        if parent < 0:
            for r in range(3):
                for w in range(LANES):
                    world_p[j, r, w] = offset[r, w]
                for c in range(3):
                    for w in range(LANES):
                        world_r[j, r, c, w] = local[r, c, w]
        else:
            for r in range(3):
                for c in range(3):
                    for w in range(LANES):
                        world_r[j, r, c, w] = (world_r[parent, r, 0, w] * local[0, c, w]
                                               + world_r[parent, r, 1, w] * local[1, c, w]
                                               + world_r[parent, r, 2, w] * local[2, c, w])
                for w in range(LANES):
                    world_p[j, r, w] = (world_p[parent, r, w]
                                        + world_r[parent, r, 0, w] * offset[0, w]
                                        + world_r[parent, r, 1, w] * offset[1, w]
                                        + world_r[parent, r, 2, w] * offset[2, w])
        if prismatic[j]:
            for w in range(LANES):
                motion[j, 0, w] = world_r[j, 0, 2, w]
                motion[j, 1, w] = world_r[j, 1, 2, w]
                motion[j, 2, w] = world_r[j, 2, 2, w]
                motion[j, 3, w] = motion[j, 4, w] = motion[j, 5, w] = 0.0
        else:  # a turn about the axis a through p: linear part p x a at the base origin
            for w in range(LANES):
                ax, ay, az = world_r[j, 0, 2, w], world_r[j, 1, 2, w], world_r[j, 2, 2, w]
                px, py, pz = world_p[j, 0, w], world_p[j, 1, w], world_p[j, 2, w]
                motion[j, 0, w] = py * az - pz * ay
                motion[j, 1, w] = pz * ax - px * az
                motion[j, 2, w] = px * ay - py * ax
                motion[j, 3, w], motion[j, 4, w], motion[j, 5, w] = ax, ay, az
        for k in range(6):
            if parent < 0:
                for w in range(LANES):
                    velocity[j, k, w] = motion[j, k, w] * dq[j, w]
            else:
                for w in range(LANES):
                    velocity[j, k, w] = motion[j, k, w] * dq[j, w] + velocity[parent, k, w]
        for w in range(LANES):  # c = v x (S dq): (w x m_v + v_v x m_w, w x m_w)
            rate = dq[j, w]
            mvx, mvy, mvz = motion[j, 0, w] * rate, motion[j, 1, w] * rate, motion[j, 2, w] * rate
            mwx, mwy, mwz = motion[j, 3, w] * rate, motion[j, 4, w] * rate, motion[j, 5, w] * rate
            vx, vy, vz = velocity[j, 0, w], velocity[j, 1, w], velocity[j, 2, w]
            wx, wy, wz = velocity[j, 3, w], velocity[j, 4, w], velocity[j, 5, w]
            bias_acceleration[j, 0, w] = wy * mvz - wz * mvy + vy * mwz - vz * mwy
            bias_acceleration[j, 1, w] = wz * mvx - wx * mvz + vz * mwx - vx * mwz
            bias_acceleration[j, 2, w] = wx * mvy - wy * mvx + vx * mwy - vy * mwx
            bias_acceleration[j, 3, w] = wy * mwz - wz * mwy
            bias_acceleration[j, 4, w] = wz * mwx - wx * mwz
            bias_acceleration[j, 5, w] = wx * mwy - wy * mwx
        _world_inertia(world_r, world_p, inertias, spatial, j, local, offset, trig)


@compile_kernel
def _world_inertia(world_r, world_p, inertias, spatial, j, turned, rh, shift):
    """Spatial inertia of body j in the base frame: m, h_w = R h + m p, I_w about the origin.

    I_w = R I_o R^T + (2 p.(R h) + m |p|^2) 1 - (R h p^T + p (R h)^T + m p p^T); turned
    (3, 3), rh (3,) and shift (>= 1,) are lane scratch.
    """
    for r in range(3):
        for w in range(LANES):
            rh[r, w] = (world_r[j, r, 0, w] * inertias[j, 1, w]
                        + world_r[j, r, 1, w] * inertias[j, 2, w]
                        + world_r[j, r, 2, w] * inertias[j, 3, w])
    for r in range(3):
        for c in range(3):  # R I_o, I_o stored as xx, xy, xz, yy, yz, zz
            k0 = 4 + c  # row 0 of I_o: xx, xy, xz
            k1 = 4 + (1 if c == 0 else 2 + c)  # row 1: xy, yy, yz
            k2 = 4 + (2 if c == 0 else 3 + c)  # row 2: xz, yz, zz
            for w in range(LANES):
                turned[r, c, w] = (world_r[j, r, 0, w] * inertias[j, k0, w]
                                   + world_r[j, r, 1, w] * inertias[j, k1, w]
                                   + world_r[j, r, 2, w] * inertias[j, k2, w])
    for w in range(LANES):
        px, py, pz = world_p[j, 0, w], world_p[j, 1, w], world_p[j, 2, w]
        shift[0, w] = (2.0 * (px * rh[0, w] + py * rh[1, w] + pz * rh[2, w])
                       + inertias[j, 0, w] * (px * px + py * py + pz * pz))
    for r in range(3):
        for c in range(r, 3):
            diagonal = 1.0 if r == c else 0.0
            for w in range(LANES):
                value = (turned[r, 0, w] * world_r[j, c, 0, w]
                         + turned[r, 1, w] * world_r[j, c, 1, w]
                         + turned[r, 2, w] * world_r[j, c, 2, w]
                         - rh[r, w] * world_p[j, c, w] - world_p[j, r, w] * rh[c, w]
                         - inertias[j, 0, w] * world_p[j, r, w] * world_p[j, c, w]
                         + diagonal * shift[0, w])
                spatial[j, 3 + r, 3 + c, w] = value
                spatial[j, 3 + c, 3 + r, w] = value
    for w in range(LANES):  # [[m 1, -[h]x], [[h]x, I]]
        mass = inertias[j, 0, w]
        hx = rh[0, w] + mass * world_p[j, 0, w]
        hy = rh[1, w] + mass * world_p[j, 1, w]
        hz = rh[2, w] + mass * world_p[j, 2, w]
        spatial[j, 0, 0, w] = spatial[j, 1, 1, w] = spatial[j, 2, 2, w] = mass
        spatial[j, 0, 1, w] = spatial[j, 0, 2, w] = spatial[j, 1, 2, w] = 0.0
        spatial[j, 1, 0, w] = spatial[j, 2, 0, w] = spatial[j, 2, 1, w] = 0.0
        spatial[j, 4, 0, w] = spatial[j, 0, 4, w] = hz
        spatial[j, 5, 0, w] = spatial[j, 0, 5, w] = -hy
        spatial[j, 3, 1, w] = spatial[j, 1, 3, w] = -hz
        spatial[j, 5, 1, w] = spatial[j, 1, 5, w] = hx
        spatial[j, 3, 2, w] = spatial[j, 2, 3, w] = hy
        spatial[j, 4, 2, w] = spatial[j, 2, 4, w] = -hx
        spatial[j, 3, 0, w] = spatial[j, 0, 3, w] = 0.0
        spatial[j, 4, 1, w] = spatial[j, 1, 4, w] = 0.0
        spatial[j, 5, 2, w] = spatial[j, 2, 5, w] = 0.0


@compile_kernel
def _bias_force(spatial, velocity, j, out, force):
    """Set out[j] = v x* (I v) for body j, every lane (force: scratch (6, LANES))."""
    for r in range(6):
        for w in range(LANES):
            force[r, w] = (spatial[j, r, 0, w] * velocity[j, 0, w]
                           + spatial[j, r, 1, w] * velocity[j, 1, w]
                           + spatial[j, r, 2, w] * velocity[j, 2, w]
                           + spatial[j, r, 3, w] * velocity[j, 3, w]
                           + spatial[j, r, 4, w] * velocity[j, 4, w]
                           + spatial[j, r, 5, w] * velocity[j, 5, w])
    for w in range(LANES):
        v0, v1, v2 = velocity[j, 0, w], velocity[j, 1, w], velocity[j, 2, w]
        v3, v4, v5 = velocity[j, 3, w], velocity[j, 4, w], velocity[j, 5, w]
        f0, f1, f2 = force[0, w], force[1, w], force[2, w]
        f3, f4, f5 = force[3, w], force[4, w], force[5, w]
        out[j, 0, w] = v4 * f2 - v5 * f1
        out[j, 1, w] = v5 * f0 - v3 * f2
        out[j, 2, w] = v3 * f1 - v4 * f0
        out[j, 3, w] = v4 * f5 - v5 * f4 + v1 * f2 - v2 * f1
        out[j, 4, w] = v5 * f3 - v3 * f5 + v2 * f0 - v0 * f2
        out[j, 5, w] = v3 * f4 - v4 * f3 + v0 * f1 - v1 * f0


@compile_kernel
def aba_lanes(prismatic, parents, rotations, translations, gravity, inertias, q, dq, tau, ddq,
              scratch):
    """ABA for LANES scenarios (lane arrays, the chain's order): ddq from q, dq, tau."""
    (world_r, world_p, motion, velocity, bias_acceleration, spatial, bias, column, pivot,
     torque, acceleration, local, offset, trig, gain, total) = scratch
    n = len(parents)
    _kinematics(prismatic, parents, rotations, translations, inertias, q, dq, world_r,
                world_p, motion, velocity, bias_acceleration, spatial, local, offset, trig)
    for j in range(n):
        _bias_force(spatial, velocity, j, bias, gain)
    for j in range(n - 1, -1, -1):
        for r in range(6):  # U = IA S
            for w in range(LANES):
                column[j, r, w] = (spatial[j, r, 0, w] * motion[j, 0, w]
                                   + spatial[j, r, 1, w] * motion[j, 1, w]
                                   + spatial[j, r, 2, w] * motion[j, 2, w]
                                   + spatial[j, r, 3, w] * motion[j, 3, w]
                                   + spatial[j, r, 4, w] * motion[j, 4, w]
                                   + spatial[j, r, 5, w] * motion[j, 5, w])
        for w in range(LANES):  # D = S^T U, u = tau - S^T pA
            d, u = 0.0, tau[j, w]
            for r in range(6):
                d += motion[j, r, w] * column[j, r, w]
                u -= motion[j, r, w] * bias[j, r, w]
            pivot[j, w] = d
            torque[j, w] = u
        parent = parents[j]
        if parent >= 0:
            for r in range(6):
                for w in range(LANES):
                    gain[r, w] = column[j, r, w] / pivot[j, w]
                    total[r, w] = bias[j, r, w] + gain[r, w] * torque[j, w]
            for r in range(6):  # Ia = IA - U U^T / D into the parent; pa = pA + Ia c + U u / D
                for c in range(6):
                    for w in range(LANES):
                        reduced = spatial[j, r, c, w] - gain[r, w] * column[j, c, w]
                        spatial[parent, r, c, w] += reduced
                        total[r, w] += reduced * bias_acceleration[j, c, w]
            for r in range(6):
                for w in range(LANES):
                    bias[parent, r, w] += total[r, w]
    for j in range(n):
        parent = parents[j]
        for r in range(6):
            if parent < 0:
                base = -gravity[r] if r < 3 else 0.0
                for w in range(LANES):
                    acceleration[j, r, w] = base + bias_acceleration[j, r, w]
            else:
                for w in range(LANES):
                    acceleration[j, r, w] = (acceleration[parent, r, w]
                                             + bias_acceleration[j, r, w])
        for w in range(LANES):
            value = torque[j, w]
            for r in range(6):
                value -= column[j, r, w] * acceleration[j, r, w]
            value /= pivot[j, w]
            ddq[j, w] = value
            for r in range(6):
                acceleration[j, r, w] += motion[j, r, w] * value


@compile_kernel
def rnea_lanes(prismatic, parents, rotations, translations, gravity, inertias, q, dq, ddq, tau,
               scratch):
    """RNEA for LANES scenarios (lane arrays, the chain's order): tau from q, dq, ddq."""
    (world_r, world_p, motion, velocity, bias_acceleration, spatial, force, _, _, _,
     acceleration, local, offset, trig, _, total) = scratch
    n = len(parents)
    _kinematics(prismatic, parents, rotations, translations, inertias, q, dq, world_r,
                world_p, motion, velocity, bias_acceleration, spatial, local, offset, trig)
    for j in range(n):
        parent = parents[j]
        for r in range(6):
            base = -gravity[r] if r < 3 else 0.0
            for w in range(LANES):
                carried = base if parent < 0 else acceleration[parent, r, w]
                acceleration[j, r, w] = (carried + bias_acceleration[j, r, w]
                                         + motion[j, r, w] * ddq[j, w])
        _bias_force(spatial, velocity, j, force, total)
        for r in range(6):
            for w in range(LANES):
                force[j, r, w] += (spatial[j, r, 0, w] * acceleration[j, 0, w]
                                   + spatial[j, r, 1, w] * acceleration[j, 1, w]
                                   + spatial[j, r, 2, w] * acceleration[j, 2, w]
                                   + spatial[j, r, 3, w] * acceleration[j, 3, w]
                                   + spatial[j, r, 4, w] * acceleration[j, 4, w]
                                   + spatial[j, r, 5, w] * acceleration[j, 5, w])
    for j in range(n - 1, -1, -1):
        for w in range(LANES):
            value = 0.0
            for r in range(6):
                value += motion[j, r, w] * force[j, r, w]
            tau[j, w] = value
        parent = parents[j]
        if parent >= 0:
            for r in range(6):
                for w in range(LANES):
                    force[parent, r, w] += force[j, r, w]


@compile_kernel
def crba_lanes(prismatic, parents, rotations, translations, inertias, q, zero, mass, scratch):
    """CRBA for LANES scenarios (lane arrays, the chain's order): M(q) (n, n, LANES)."""
    (world_r, world_p, motion, velocity, bias_acceleration, spatial, _, column, _, _, _,
     local, offset, trig, _, _) = scratch
    n = len(parents)
    _kinematics(prismatic, parents, rotations, translations, inertias, q, zero, world_r,
                world_p, motion, velocity, bias_acceleration, spatial, local, offset, trig)
    for j in range(n - 1, -1, -1):
        parent = parents[j]
        if parent >= 0:
            for r in range(6):
                for c in range(6):
                    for w in range(LANES):
                        spatial[parent, r, c, w] += spatial[j, r, c, w]
    for j in range(n):
        for r in range(6):
            for w in range(LANES):
                value = 0.0
                for c in range(6):
                    value += spatial[j, r, c, w] * motion[j, c, w]
                column[j, r, w] = value
        k = j
        while k >= 0:
            for w in range(LANES):
                value = 0.0
                for r in range(6):
                    value += motion[k, r, w] * column[j, r, w]
                mass[k, j, w] = value
                mass[j, k, w] = value
            k = parents[k]


@compile_kernel
def lane_scratch(n):
    """Return the scratch arrays of the lane kernels for n joints."""
    return (np.empty((n, 3, 3, LANES)), np.empty((n, 3, LANES)), np.empty((n, 6, LANES)),
            np.empty((n, 6, LANES)), np.empty((n, 6, LANES)), np.empty((n, 6, 6, LANES)),
            np.empty((n, 6, LANES)), np.empty((n, 6, LANES)), np.empty((n, LANES)),
            np.empty((n, LANES)), np.empty((n, 6, LANES)), np.empty((3, 3, LANES)),
            np.empty((3, LANES)), np.empty((2, LANES)), np.empty((6, LANES)),
            np.empty((6, LANES)))
