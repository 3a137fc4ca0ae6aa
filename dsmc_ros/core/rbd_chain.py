"""A fixed-base arm as the batch rigid-body algorithms see it: joints, placements, inertias.

`chain_from_pinocchio` reads a pinocchio model (`pin.Model`, duck-typed: this module does not
import pinocchio) into a `RigidBodyChain`, the structure every scenario of a batch shares, and
`body_inertias` reads each scenario's body inertias into one array. The URDF is parsed and
checked once, by `urdf.read_urdf` and pinocchio's parser (`pinocchio_model`); fixed joints are
already merged into their parent bodies there, and locked joints removed.

Conventions are pinocchio's: a motion is (linear v, angular w), a force (linear f, moment n),
a placement (R, p) maps child coordinates to parent ones (x_parent = R x_child + p), and the
base accelerates by -g (`gravity` is pinocchio's model.gravity, linear part).

Decision: each joint's frame is turned so that its axis is the local z axis. A joint of axis a
moves by A Rz(q) A^T (or A Tz(q) A^T), with A a fixed rotation taking z to a; A is folded into
the joint's placement, its body's inertia and its children's placements. Joint-space results
(ddq, M, tau) do not depend on the frames, so they equal pinocchio's, and every joint motion
is a rotation about z or a translation along z: the motion subspace S is a unit vector, and
S^T x is one component of x.

Continuous joints are revolute here: the batch integrates the angle (pinocchio's (cos, sin)
pair is never formed). Every joint is one coordinate (nq = 1 or a continuous joint's 2, nv = 1).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .robot_model import FloatArray, RobotModelError

REVOLUTE, PRISMATIC = 0, 1
"""Joint kinds of `RigidBodyChain.kinds`."""

_KINDS = {
    **{f'JointModel{name}': REVOLUTE for name in (
        'RX', 'RY', 'RZ', 'RevoluteUnaligned', 'RUBX', 'RUBY', 'RUBZ',
        'RevoluteUnboundedUnaligned')},
    **{f'JointModel{name}': PRISMATIC for name in ('PX', 'PY', 'PZ', 'PrismaticUnaligned')},
}
"""pinocchio's joint models that are one revolute or prismatic coordinate."""

INERTIA_FIELDS = 10
"""A body inertia in `body_inertias`: m, h = m c (3), the rotational inertia about the
body frame's origin I_o (xx, xy, xz, yy, yz, zz)."""


@dataclass(frozen=True, eq=False)
class RigidBodyChain:
    """The structure of a fixed-base arm, in pinocchio's joint order (parents first).

    Attributes:
        parents: Parent joint of each joint, -1 for the base, shape (n,).
        kinds: REVOLUTE or PRISMATIC per joint, shape (n,).
        rotations: Placement rotation of each joint in its parent's (turned) frame, (n, 3, 3).
        translations: Placement translation, shape (n, 3).
        axes: The turn A of each joint's frame (A z = the joint's axis), shape (n, 3, 3).
        gravity: The gravitational acceleration in the base frame [m/s^2], shape (3,).
        names: The joints' names, in this order.

    """

    parents: np.ndarray
    kinds: np.ndarray
    rotations: FloatArray
    translations: FloatArray
    axes: FloatArray
    gravity: FloatArray
    names: tuple[str, ...]

    @property
    def joint_count(self) -> int:
        """n."""
        return len(self.parents)

    def same_structure(self, other: RigidBodyChain) -> bool:
        """Return True if `other` has the same joints, placements and gravity."""
        return self is other or (
            self.names == other.names and np.array_equal(self.parents, other.parents)
            and np.array_equal(self.kinds, other.kinds)
            and np.array_equal(self.rotations, other.rotations)
            and np.array_equal(self.translations, other.translations)
            and np.array_equal(self.gravity, other.gravity))


def axis_turn(axis: FloatArray) -> FloatArray:
    """Return a rotation A with A (0, 0, 1) = axis (a unit vector); exact for the unit axes."""
    axis = np.asarray(axis, dtype=np.float64)
    for index in range(3):
        for sign in (1.0, -1.0):
            if np.array_equal(axis, sign * np.eye(3)[index]):
                return _UNIT_TURNS[(index, sign)].copy()
    z = axis / np.linalg.norm(axis)
    helper = np.eye(3)[int(np.argmin(np.abs(z)))]
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack((x, np.cross(z, x), z))


_UNIT_TURNS = {
    (0, 1.0): np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]),  # Ry(pi/2)
    (0, -1.0): np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]),
    (1, 1.0): np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]),  # Rx(-pi/2)
    (1, -1.0): np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
    (2, 1.0): np.eye(3),
    (2, -1.0): np.diag([1.0, -1.0, -1.0]),  # Rx(pi)
}


def _joint_axis(joint: Any, nq: int) -> tuple[int, FloatArray]:
    """Return a pinocchio joint's kind and unit axis, from its motion subspace S."""
    kind = _KINDS.get(joint.shortname())
    if kind is None or joint.nv != 1:
        raise RobotModelError(f'a {joint.shortname()} is not a revolute or prismatic joint: the '
                              'batch dynamics take fixed-base serial arms of those')
    data = joint.createData()
    q = np.zeros(nq)
    if joint.nq == 2:
        q[joint.idx_q] = 1.0  # cos 0 (a continuous joint's (cos, sin) pair)
    joint.calc(data, q)
    subspace = np.asarray(data.S, dtype=np.float64).reshape(6)
    axis, other = (subspace[3:], subspace[:3]) if kind == REVOLUTE else (subspace[:3],
                                                                         subspace[3:])
    if np.any(other != 0.0) or not np.isclose(np.linalg.norm(axis), 1.0, rtol=0, atol=1e-12):
        raise RobotModelError(f'the {joint.shortname()} has the motion subspace {subspace}, '
                              'not a unit axis')
    return kind, axis


def chain_from_pinocchio(model: Any) -> RigidBodyChain:
    """Read a pinocchio model's joints, placements and gravity into a `RigidBodyChain`.

    Args:
        model: A `pinocchio.Model` of a fixed-base arm (reduced by its locked joints).

    Raises:
        RobotModelError: A joint that is not one revolute or prismatic coordinate.

    """
    count = model.njoints - 1
    parents = np.array([model.parents[j] - 1 for j in range(1, count + 1)], dtype=np.int64)
    kinds = np.empty(count, dtype=np.int64)
    axes = np.empty((count, 3, 3))
    rotations = np.empty((count, 3, 3))
    translations = np.empty((count, 3))
    for index in range(count):
        joint = model.joints[index + 1]
        if joint.idx_v != index:
            raise RobotModelError(f'joint {model.names[index + 1]} has velocity index '
                                  f'{joint.idx_v}, not {index}')
        kinds[index], axis = _joint_axis(joint, model.nq)
        axes[index] = axis_turn(axis)
        placement = model.jointPlacements[index + 1]
        parent_turn = np.eye(3) if parents[index] < 0 else axes[parents[index]]
        # The turned frames: T' = A_parent^T T A (module docstring).
        rotations[index] = parent_turn.T @ np.asarray(placement.rotation) @ axes[index]
        translations[index] = parent_turn.T @ np.asarray(placement.translation)
    if np.any(np.asarray(model.gravity.angular) != 0.0):
        raise RobotModelError('the gravity of the model has an angular part: the batch dynamics '
                              'take a linear gravitational acceleration')
    return RigidBodyChain(parents, kinds, rotations, translations, axes,
                          np.array(model.gravity.linear, dtype=np.float64),
                          tuple(model.names[1:]))


def body_inertias(chain: RigidBodyChain, models: Sequence[Any]) -> FloatArray:
    """Return the body inertias of N pinocchio models of the chain, shape (N, n, 10).

    Each body's inertia in its joint's turned frame: mass m, h = m c and the rotational
    inertia about the frame's origin, I_o = I_c + m (|c|^2 1 - c c^T) (INERTIA_FIELDS).
    """
    count = chain.joint_count
    result = np.empty((len(models), count, INERTIA_FIELDS))
    for index in range(count):
        inertias = [model.inertias[index + 1] for model in models]
        mass = np.array([inertia.mass for inertia in inertias], dtype=np.float64)
        lever = np.array([inertia.lever for inertia in inertias], dtype=np.float64)
        rotational = np.array([inertia.inertia for inertia in inertias], dtype=np.float64)
        turn = chain.axes[index]
        center = lever @ turn  # A^T c, row by row
        rotational = turn.T @ rotational @ turn
        squared = np.einsum('ni,ni->n', center, center)
        about_origin = rotational + mass[:, np.newaxis, np.newaxis] * (
            squared[:, np.newaxis, np.newaxis] * np.eye(3)
            - center[:, :, np.newaxis] * center[:, np.newaxis, :])
        result[:, index, 0] = mass
        result[:, index, 1:4] = mass[:, np.newaxis] * center
        result[:, index, 4:] = about_origin[:, (0, 0, 0, 1, 1, 2), (0, 1, 2, 1, 2, 2)]
    return result
