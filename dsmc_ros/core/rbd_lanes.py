"""Compiled batch rigid-body kernels (numba): ABA, RNEA, CRBA, RK4 over LANES scenarios at once.

The compiled code behind `batch_rbd_compiled`, all in this one module: numba's disk cache of a
function is invalidated by a change of its own file only. Two choices make it fast:

- Spatial quantities live in the base frame, as in pinocchio's own ABA: each body's inertia is
  moved to the base frame once per evaluation, and articulated inertias, forces and the
  composite inertias of CRBA are then summed into the parent without a 6x6 transform.
- Scenarios run LANES at a time: every scratch array ends in a lane axis, and every operation
  is a loop over the lanes, which LLVM turns into SIMD instructions (all scenarios of a batch
  share one structure, so they take the same branches). The drivers gather a batch into groups
  of LANES in the chain's joint order (the last group padded with copies of the last
  scenario) and scatter the results back into the models' order (n, N).

The algorithms are Featherstone's (Rigid Body Dynamics Algorithms, 2008: ABA Table 7.1, RNEA
Table 5.1, CRBA Table 6.2), in pinocchio's conventions (`rbd_chain`), the same as the NumPy
reference `batch_rbd`. `plant_step_batch` is one sample of RK4, torque held (four ABA per
step, `urdf_batch`). numba is optional: without it `AVAILABLE` is False, nothing is compiled.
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


FASTMATH = frozenset({'contract', 'reassoc', 'nsz', 'arcp'})
"""Fused multiply-adds, reordered sums; values are not assumed finite (NaN and inf propagate)."""


def compile_kernel(function=None, fastmath=FASTMATH):  # noqa: ANN001, ANN202
    """Compile a kernel with numba (cached on disk), or return it as it is without numba."""
    if function is None:
        return lambda function: compile_kernel(function, fastmath)
    if not AVAILABLE:
        return function
    return numba.njit(cache=True, nogil=True, error_model='numpy',
                      fastmath=set(fastmath))(function)


# fdlibm's pi/2 in three parts and its sin and cos kernels on [-pi/4, pi/4] (e_rem_pio2.c,
# k_sin.c, k_cos.c): written out so that LLVM vectorizes them over the lanes, which it cannot do
# with libm's sin and cos.
_PIO2 = (1.57079632673412561417e+00, 6.07710050630396597660e-11,
         2.02226624871116645580e-21 + 8.47842766036889956997e-32)
_SIN = (-1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04,
        2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10)
_COS = (4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05,
        -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11)


@compile_kernel(fastmath={'contract'})  # no reordering: it would undo the reduction
def _cos_sin(q, j, trig):
    """Set trig = (cos q[j], sin q[j]) per lane: reduction by k pi/2, fdlibm's kernels, k mod 4.

    1 ulp for |q| < 1e5 rad (more only in a run that diverged anyway); nan if q is not finite.
    """
    for w in range(LANES):
        x = q[j, w]
        k = np.floor(x * 0.63661977236758134308 + 0.5)  # 2 / pi
        y = ((x - k * _PIO2[0]) - k * _PIO2[1]) - k * _PIO2[2]
        z = y * y
        sine = y + y * z * (_SIN[0] + z * (_SIN[1] + z * (_SIN[2] + z * (
            _SIN[3] + z * (_SIN[4] + z * _SIN[5])))))
        tail = z * z * (_COS[0] + z * (_COS[1] + z * (_COS[2] + z * (
            _COS[3] + z * (_COS[4] + z * _COS[5])))))
        half = 0.5 * z
        one = 1.0 - half
        cosine = one + (((1.0 - one) - half) + tail)
        quadrant = k - 4.0 * np.floor(0.25 * k)
        swap = quadrant == 1.0 or quadrant == 3.0
        c = sine if swap else cosine
        s = cosine if swap else sine
        trig[0, w] = -c if quadrant == 1.0 or quadrant == 2.0 else c
        trig[1, w] = -s if quadrant >= 2.0 else s


@compile_kernel
def _kinematics(prismatic, parents, rotations, translations, inertias, q, dq, world_r,
                world_p, motion, velocity, bias_acceleration, spatial, local, offset, trig):
    """Place the bodies in the base frame: R, p, S, v, c = v x S dq, the 6x6 body inertias.

    Lane arrays (last axis LANES); local, offset and trig are scratch.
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
            _cos_sin(q, j, trig)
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
    """Set body j's spatial inertia in the base frame: m, h_w = R h + m p, I_w.

    About the origin, I_w = R I_o R^T + (2 p.(R h) + m |p|^2) 1 - (R h p^T + p (R h)^T + m p p^T).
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
        spatial[j, 0, 1, w] = spatial[j, 0, 2, w] = spatial[j, 1, 2, w] = spatial[j, 1, 0, w] = 0.0
        spatial[j, 2, 0, w] = spatial[j, 2, 1, w] = spatial[j, 3, 0, w] = spatial[j, 0, 3, w] = 0.0
        spatial[j, 4, 0, w] = spatial[j, 0, 4, w] = hz
        spatial[j, 5, 0, w] = spatial[j, 0, 5, w] = -hy
        spatial[j, 3, 1, w] = spatial[j, 1, 3, w] = -hz
        spatial[j, 5, 1, w] = spatial[j, 1, 5, w] = hx
        spatial[j, 3, 2, w] = spatial[j, 2, 3, w] = hy
        spatial[j, 4, 2, w] = spatial[j, 2, 4, w] = -hx
        spatial[j, 4, 1, w] = spatial[j, 1, 4, w] = spatial[j, 5, 2, w] = spatial[j, 2, 5, w] = 0.0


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
def _lane_scratch(n):
    six = (n, 6, LANES)
    return (np.empty((n, 3, 3, LANES)), np.empty((n, 3, LANES)), np.empty(six), np.empty(six),
            np.empty(six), np.empty((n, 6, 6, LANES)), np.empty(six), np.empty(six),
            np.empty((n, LANES)), np.empty((n, LANES)), np.empty(six), np.empty((3, 3, LANES)),
            np.empty((3, LANES)), np.empty((2, LANES)), np.empty((6, LANES)), np.empty((6, LANES)))


@compile_kernel
def _gather(rows, order, first, count, out, offset):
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
def dynamics_batch(kind, prismatic, parents, rotations, translations, gravity, inertias,
                   order, a, b, c, out):
    """Run ABA (kind 0: a, b, c = q, dq, tau) or RNEA (1: q, dq, ddq) into out (n, N)."""
    n = len(parents)
    count = a.shape[1]
    scratch = _lane_scratch(n)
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
def mass_batch(prismatic, parents, rotations, translations, inertias, order, q, out):
    n = len(parents)
    count = q.shape[1]
    scratch = _lane_scratch(n)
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
def plant_step_batch(prismatic, parents, rotations, translations, gravity, inertias, order,
                     state, tau, step, substeps):
    n = len(parents)
    count = state.shape[1]
    scratch = _lane_scratch(n)
    lane_inertias = np.empty((n, 10, LANES))
    q0, dq0, lane_tau = np.empty((n, LANES)), np.empty((n, LANES)), np.empty((n, LANES))
    qs, dqs = np.empty((n, LANES)), np.empty((n, LANES))
    rates, slopes = np.empty((4, n, LANES)), np.empty((4, n, LANES))
    half, sixth, third = 0.5 * step, step / 6.0, step / 3.0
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
            for j in range(n):  # the weights h/6, h/3, h/3, h/6
                for w in range(LANES):
                    q0[j, w] += sixth * (rates[0, j, w] + rates[3, j, w]) + third * (
                        rates[1, j, w] + rates[2, j, w])
                    dq0[j, w] += sixth * (slopes[0, j, w] + slopes[3, j, w]) + third * (
                        slopes[1, j, w] + slopes[2, j, w])
        _scatter(q0, order, first, count, state, 0)
        _scatter(dq0, order, first, count, state, n)
