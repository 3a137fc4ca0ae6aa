"""Batch rigid-body dynamics in NumPy: ABA, RNEA and CRBA over N scenarios at once.

The reference form of the batch dynamics of a URDF arm (`urdf_batch` runs it, or the compiled
kernels of `batch_rbd_compiled` held equal to it). Each function takes one `RigidBodyChain`
(the structure all scenarios share), each scenario's body inertias (`rbd_chain.body_inertias`,
shape (N, n, 10)) and joint-space arrays of shape (N, n) in the chain's joint order, and works
on all scenarios in each array operation, with 6-vectors (N, 6) and 6x6 matrices (N, 6, 6)
(the spatial algebra of R. Featherstone, Rigid Body Dynamics Algorithms, 2008, in
pinocchio's conventions, `rbd_chain`):

- `forward_dynamics`: the articulated-body algorithm (ABA, Featherstone's Table 7.1):
  ddq = M(q)^-1 (tau - n(q, dq)), pinocchio's `aba`;
- `inverse_dynamics`: the recursive Newton-Euler algorithm (RNEA, Table 5.1):
  tau = M(q) ddq + n(q, dq), pinocchio's `rnea`; with ddq = 0 it is n(q, dq) = V dq + G of
  eq. (1), pinocchio's `nonLinearEffects`;
- `mass_matrix`: the composite-rigid-body algorithm (CRBA, Table 6.2), M(q), pinocchio's
  `crba` (both triangles filled).

The base accelerates by -g (gravity enters as a base acceleration, as in pinocchio). Every
joint moves about or along its frame's z axis (`rbd_chain`), so S is a unit 6-vector and S^T x
one component: `axis_index` (5, angular z, for a revolute joint; 2, linear z, prismatic).
test/unit/test_batch_rbd.py holds all three equal to pinocchio at random states, payloads and
robots.
"""
from __future__ import annotations

import numpy as np

from .rbd_chain import PRISMATIC, RigidBodyChain
from .robot_model import FloatArray


def axis_index(chain: RigidBodyChain) -> np.ndarray:
    """Return the component S^T picks per joint: 5 (angular z) or 2 (linear z), shape (n,)."""
    return np.where(chain.kinds == PRISMATIC, 2, 5)


def skew(vectors: FloatArray) -> FloatArray:
    """Return [x]x for vectors (N, 3): (N, 3, 3), [x]x y = x cross y."""
    x, y, z = vectors[:, 0], vectors[:, 1], vectors[:, 2]
    zero = np.zeros_like(x)
    return np.stack((np.stack((zero, -z, y), axis=-1), np.stack((z, zero, -x), axis=-1),
                     np.stack((-y, x, zero), axis=-1)), axis=-2)


def spatial_inertias(inertias: FloatArray) -> FloatArray:
    """Return the 6x6 spatial inertias [[m 1, -[h]x], [[h]x, I_o]], shape (N, n, 6, 6)."""
    count, joints, _ = inertias.shape
    flat = inertias.reshape(count * joints, -1)
    matrices = np.zeros((count * joints, 6, 6))
    mass, h = flat[:, 0], flat[:, 1:4]
    matrices[:, (0, 1, 2), (0, 1, 2)] = mass[:, np.newaxis]
    cross = skew(h)
    matrices[:, :3, 3:] = -cross
    matrices[:, 3:, :3] = cross
    rows, columns = (0, 0, 0, 1, 1, 2), (0, 1, 2, 1, 2, 2)
    matrices[:, 3 + np.array(rows), 3 + np.array(columns)] = flat[:, 4:]
    matrices[:, 3 + np.array(columns), 3 + np.array(rows)] = flat[:, 4:]
    return matrices.reshape(count, joints, 6, 6)


def joint_transforms(chain: RigidBodyChain, q: FloatArray) -> FloatArray:
    """Return each joint's motion transform from its parent's frame, shape (n, N, 6, 6).

    The link's placement is (R, p) = (R_T Rz(q), p_T) for a revolute joint and
    (R_T, p_T + q R_T z) for a prismatic one; a motion goes from the parent's coordinates
    to the child's as [[R^T, -R^T [p]x], [0, R^T]] (pinocchio's SE3.actInv).
    """
    count, joints = q.shape
    transforms = np.zeros((joints, count, 6, 6))
    for j in range(joints):
        angle = q[:, j]
        placement = np.broadcast_to(chain.rotations[j], (count, 3, 3))
        offset = np.broadcast_to(chain.translations[j], (count, 3))
        if chain.kinds[j] == PRISMATIC:
            rotation = placement
            offset = offset + angle[:, np.newaxis] * chain.rotations[j][:, 2]
        else:
            cos, sin = np.cos(angle), np.sin(angle)
            turn = np.zeros((count, 3, 3))
            turn[:, 0, 0], turn[:, 0, 1], turn[:, 1, 0], turn[:, 1, 1] = cos, -sin, sin, cos
            turn[:, 2, 2] = 1.0
            rotation = placement @ turn
        inverse = np.swapaxes(rotation, 1, 2)
        transforms[j, :, :3, :3] = inverse
        transforms[j, :, 3:, 3:] = inverse
        transforms[j, :, :3, 3:] = -inverse @ skew(offset)
    return transforms


def cross_motion(v: FloatArray, m: FloatArray) -> FloatArray:
    """Return v x m for motions (N, 6): (w x m_v + v_v x m_w, w x m_w)."""
    return np.concatenate((np.cross(v[:, 3:], m[:, :3]) + np.cross(v[:, :3], m[:, 3:]),
                           np.cross(v[:, 3:], m[:, 3:])), axis=1)


def cross_force(v: FloatArray, f: FloatArray) -> FloatArray:
    """Return v x* f for a motion and a force (N, 6): (w x f_f, w x f_n + v_v x f_f)."""
    return np.concatenate((np.cross(v[:, 3:], f[:, :3]),
                           np.cross(v[:, 3:], f[:, 3:]) + np.cross(v[:, :3], f[:, :3])),
                          axis=1)


def _apply(matrices: FloatArray, vectors: FloatArray) -> FloatArray:
    return np.einsum('nij,nj->ni', matrices, vectors)


def _apply_transposed(matrices: FloatArray, vectors: FloatArray) -> FloatArray:
    return np.einsum('nji,nj->ni', matrices, vectors)


def _base_acceleration(chain: RigidBodyChain, count: int) -> FloatArray:
    base = np.zeros((count, 6))
    base[:, :3] = -chain.gravity
    return base


def _joint_motion(index: int, rate: FloatArray) -> FloatArray:
    motion = np.zeros((len(rate), 6))
    motion[:, index] = rate
    return motion


def inverse_dynamics(chain: RigidBodyChain, inertias: FloatArray, q: FloatArray,
                     dq: FloatArray, ddq: FloatArray) -> FloatArray:
    """RNEA: tau = M(q) ddq + n(q, dq) per scenario [N m or N], shape (N, n).

    Args:
        chain: The arm's structure.
        inertias: Body inertias per scenario, shape (N, n, 10).
        q: Joint positions [rad or m], shape (N, n), the chain's joint order.
        dq: Joint velocities, shape (N, n).
        ddq: Joint accelerations, shape (N, n).

    """
    count, joints = q.shape
    transforms = joint_transforms(chain, q)
    spatial = spatial_inertias(inertias)
    axes = axis_index(chain)
    velocity = np.zeros((joints, count, 6))
    acceleration = np.zeros((joints, count, 6))
    force = np.zeros((joints, count, 6))
    base = _base_acceleration(chain, count)
    for j in range(joints):
        parent = chain.parents[j]
        carried_v = 0.0 if parent < 0 else _apply(transforms[j], velocity[parent])
        carried_a = _apply(transforms[j], base if parent < 0 else acceleration[parent])
        joint_velocity = _joint_motion(axes[j], dq[:, j])
        velocity[j] = carried_v + joint_velocity
        acceleration[j] = (carried_a + _joint_motion(axes[j], ddq[:, j])
                           + cross_motion(velocity[j], joint_velocity))
        inertia = spatial[:, j]
        force[j] = (_apply(inertia, acceleration[j])
                    + cross_force(velocity[j], _apply(inertia, velocity[j])))
    tau = np.empty((count, joints))
    for j in reversed(range(joints)):
        tau[:, j] = force[j][:, axes[j]]
        parent = chain.parents[j]
        if parent >= 0:
            force[parent] += _apply_transposed(transforms[j], force[j])
    return tau


def bias_forces(chain: RigidBodyChain, inertias: FloatArray, q: FloatArray,
                dq: FloatArray) -> FloatArray:
    """n(q, dq) = V(q, dq) dq + G(q) of eq. (1): RNEA at ddq = 0, shape (N, n)."""
    return inverse_dynamics(chain, inertias, q, dq, np.zeros_like(q))


def mass_matrix(chain: RigidBodyChain, inertias: FloatArray, q: FloatArray) -> FloatArray:
    """CRBA: M(q) per scenario, shape (N, n, n), symmetric (both triangles)."""
    count, joints = q.shape
    transforms = joint_transforms(chain, q)
    composite = spatial_inertias(inertias).swapaxes(0, 1).copy()  # (n, N, 6, 6)
    axes = axis_index(chain)
    mass = np.zeros((count, joints, joints))
    for j in reversed(range(joints)):
        parent = chain.parents[j]
        if parent >= 0:
            composite[parent] += np.swapaxes(transforms[j], 1, 2) @ composite[j] @ transforms[j]
    for j in range(joints):
        column = composite[j][:, :, axes[j]]  # Ic_j S_j, in frame j
        mass[:, j, j] = column[:, axes[j]]
        k = j
        while chain.parents[k] >= 0:
            column = _apply_transposed(transforms[k], column)
            k = chain.parents[k]
            mass[:, k, j] = mass[:, j, k] = column[:, axes[k]]
    return mass


def forward_dynamics(chain: RigidBodyChain, inertias: FloatArray, q: FloatArray,
                     dq: FloatArray, tau: FloatArray) -> FloatArray:
    """ABA: ddq = M(q)^-1 (tau - n(q, dq)) per scenario, shape (N, n).

    Args:
        chain: The arm's structure.
        inertias: Body inertias per scenario, shape (N, n, 10).
        q: Joint positions [rad or m], shape (N, n), the chain's joint order.
        dq: Joint velocities, shape (N, n).
        tau: Joint torques or forces, shape (N, n).

    """
    count, joints = q.shape
    transforms = joint_transforms(chain, q)
    articulated = spatial_inertias(inertias).swapaxes(0, 1).copy()  # IA, (n, N, 6, 6)
    axes = axis_index(chain)
    velocity = np.zeros((joints, count, 6))
    bias_acceleration = np.zeros((joints, count, 6))  # c_j = v_j x S dq_j
    bias = np.zeros((joints, count, 6))  # pA
    for j in range(joints):
        parent = chain.parents[j]
        joint_velocity = _joint_motion(axes[j], dq[:, j])
        velocity[j] = joint_velocity if parent < 0 else (
            _apply(transforms[j], velocity[parent]) + joint_velocity)
        bias_acceleration[j] = cross_motion(velocity[j], joint_velocity)
        bias[j] = cross_force(velocity[j], _apply(articulated[j], velocity[j]))
    column = np.empty((joints, count, 6))  # U = IA S
    pivot = np.empty((joints, count))  # D = S^T U
    torque = np.empty((joints, count))  # u = tau - S^T pA
    for j in reversed(range(joints)):
        column[j] = articulated[j][:, :, axes[j]]
        pivot[j] = column[j][:, axes[j]]
        torque[j] = tau[:, j] - bias[j][:, axes[j]]
        parent = chain.parents[j]
        if parent >= 0:
            gain = column[j] / pivot[j][:, np.newaxis]
            reduced = articulated[j] - gain[:, :, np.newaxis] * column[j][:, np.newaxis, :]
            reduced_bias = (bias[j] + _apply(reduced, bias_acceleration[j])
                            + gain * torque[j][:, np.newaxis])
            transposed = np.swapaxes(transforms[j], 1, 2)
            articulated[parent] += transposed @ reduced @ transforms[j]
            bias[parent] += _apply(transposed, reduced_bias)
    ddq = np.empty((count, joints))
    acceleration = np.empty((joints, count, 6))
    base = _base_acceleration(chain, count)
    for j in range(joints):
        parent = chain.parents[j]
        carried = _apply(transforms[j], base if parent < 0 else acceleration[parent])
        carried += bias_acceleration[j]
        ddq[:, j] = (torque[j] - np.einsum('ni,ni->n', column[j], carried)) / pivot[j]
        acceleration[j] = carried
        acceleration[j][:, axes[j]] += ddq[:, j]
    return ddq
