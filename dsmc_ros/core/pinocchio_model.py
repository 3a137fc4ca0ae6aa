"""Any fixed-base arm from its URDF, with pinocchio: the `RobotModel` beyond eq. (29).

This is the only module that imports pinocchio (`robot_model.load_urdf_model` imports it on
first use, so the paper's closed-form path never loads it). The URDF is read and checked by
`urdf.read_urdf` first, then built by pinocchio's own parser (fixed joints merged into their
parent bodies), with locked joints removed by `pin.buildReducedModel`.

- Joints: the URDF's moving joints in file order, minus the locked ones, each mapped to
  pinocchio's velocity index by name (pinocchio orders them depth-first; the two orders
  differ for some files).
- Continuous joints: pinocchio stores one as (cos, sin), nq = 2, nv = 1. The model's
  coordinate is the angle: the plant integrates angles, and pinocchio's configuration is
  built from them at each use (every RK4 stage).
- Dynamics: `aba` (forward), `rnea` (inverse, u_eq of eq. (14)), `crba` and
  `nonLinearEffects` (M and n apart), `computeMechanicalEnergy`. URDF <dynamics damping> and
  friction are ignored, as pinocchio's algorithms ignore them.
- Mass changes: a joint's body inertia is rebuilt from the URDF inertials of the links merged
  into it (each at its body frame's placement), with the new link masses and the payloads, in
  a copy of pinocchio's model; the model it was called on stays as it was.
- Pickling (a study's chunk sent to a process or a Dask worker): a model pickles as what it
  was built from, the URDF text, locked joints, gravity and its mass changes, and is rebuilt
  from them where it is unpickled (`rebuild_model`, each base model built once per process),
  the same model to the last bit. No pinocchio object is pickled: they would tie the worker to
  this pinocchio build, and pinocchio's Data alone is 190 KB for the UR5.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from functools import cached_property, lru_cache
import math

import numpy as np
from numpy.typing import ArrayLike
import pinocchio as pin

from .integrator import rk4_tableau
from .robot_model import (
    BatchDynamics, FloatArray, InverseDynamics, LinkMass, MassChange, PlantStep, RobotModel,
    RobotModelError)
from .urdf import read_urdf, Urdf


def _first_line(error: BaseException) -> str:
    text = str(error).strip()
    return text.splitlines()[0] if text else type(error).__name__


def _urdf_inertia(urdf: Urdf, link: str) -> pin.Inertia:
    """Return a link's spatial inertia in its own frame, as the URDF gives it (zero if none)."""
    inertial = urdf.inertials[link]
    if inertial is None:
        return pin.Inertia.Zero()
    return pin.Inertia(inertial.mass, np.array(inertial.center_of_mass), inertial.in_link_axes())


def _changed_inertia(inertia: pin.Inertia, change: LinkMass) -> pin.Inertia:
    """Apply a LinkMass: the rotational inertia about the centre of mass scales with the mass."""
    mass, center, rotational = inertia.mass, inertia.lever.copy(), inertia.inertia.copy()
    if change.mass is not None:
        rotational = rotational * (change.mass / mass) if mass > 0.0 else np.zeros((3, 3))
        mass = change.mass
    if change.center_of_mass is not None:
        center = np.array(change.center_of_mass)
    return pin.Inertia(mass, center, rotational)


class PinocchioModel:
    """A fixed-base arm of pinocchio, built from URDF text (`from_urdf`), as a `RobotModel`.

    Args:
        model: pinocchio's model (reduced by the locked joints).
        urdf: The checked URDF it was built from.
        joint_names: The model's joints, in the URDF's order.
        links: Each link's spatial inertia in its own frame (None: the URDF's).
        payloads: The payloads added so far: (joint index, inertia in the joint's frame).
        changes: The mass changes applied so far, in order.
        locked_joints: The joints locked when it was built, with their positions.
        gravity: Its gravitational acceleration along -z [m/s^2].
        like: A model of the same joints whose layout (joint order, configuration indices,
            limits) this one shares instead of reading it from pinocchio again.
        check: Refuse a singular mass matrix (a model that only adds payloads to a checked
            one need not: a point mass adds a positive semidefinite term to M(q)).

    """

    _LAYOUT = ('_order', '_to_pin', '_from_pin', '_plain_q', '_plain_v', '_circle_cos',
               '_circle_sin', '_circle_v', '_effort', '_lower', '_upper')

    def __init__(self, model: pin.Model, urdf: Urdf, joint_names: Sequence[str],
                 links: Mapping[str, pin.Inertia] | None = None,
                 payloads: Sequence[tuple[int, pin.Inertia]] = (),
                 changes: Sequence[MassChange] = (),
                 locked_joints: Sequence[tuple[str, float]] = (),
                 gravity: float = 9.81, like: PinocchioModel | None = None,
                 check: bool = True) -> None:
        self._model = model
        self._locked = tuple((str(name), float(position)) for name, position in locked_joints)
        self._gravity = float(gravity)
        self._urdf = urdf
        self._joint_names = tuple(joint_names)
        self._links = dict(links) if links is not None else {
            link: _urdf_inertia(urdf, link) for link in urdf.inertials}
        self._payloads = tuple(payloads)
        self.changes = tuple(changes)
        """The mass changes applied since the URDF, in order."""
        if like is not None:  # a study builds a model per payload: share what is the same
            for name in self._LAYOUT:
                setattr(self, name, getattr(like, name))
        else:
            self._read_layout(model, urdf)
        if check:
            self._check_mass_matrix()

    @cached_property
    def _data(self) -> pin.Data:
        return self._model.createData()  # on first use: a study's models need none

    def _read_layout(self, model: pin.Model, urdf: Urdf) -> None:
        """Read the joints' order, configuration indices and limits (`_LAYOUT`)."""
        joints = [model.joints[model.getJointId(name)] for name in self._joint_names]
        self._order = np.array([joint.idx_v for joint in joints], dtype=np.intp)
        self._from_pin: np.ndarray | None = None
        if self._order.tolist() == list(range(len(joints))):
            self._to_pin: np.ndarray | None = None
        else:  # our order -> pinocchio's, for q, dq, tau stacked (3n) and back (2n)
            inverse = np.argsort(self._order)
            n = len(joints)
            self._to_pin = np.concatenate([inverse + i * n for i in range(3)])
            self._from_pin = np.concatenate([self._order + i * n for i in range(2)])
        # pinocchio's configuration from angles (in pinocchio's velocity order)
        self._plain_q = np.array([j.idx_q for j in model.joints[1:] if j.nq == j.nv], np.intp)
        self._plain_v = np.array([j.idx_v for j in model.joints[1:] if j.nq == j.nv], np.intp)
        circle = [j for j in model.joints[1:] if j.nq == 2 and j.nv == 1]
        self._circle_cos = np.array([j.idx_q for j in circle], dtype=np.intp)
        self._circle_sin = self._circle_cos + 1
        self._circle_v = np.array([j.idx_v for j in circle], dtype=np.intp)
        if len(self._plain_q) + len(circle) != model.njoints - 1:
            raise RobotModelError('the URDF has a joint that is not one coordinate')
        by_name = {joint.name: joint for joint in urdf.moving_joints}
        self._effort = tuple(by_name[name].effort for name in self._joint_names)
        self._lower = tuple(by_name[name].lower for name in self._joint_names)
        self._upper = tuple(by_name[name].upper for name in self._joint_names)

    # -- building ---------------------------------------------------------------------------

    @classmethod
    def from_urdf(cls, text: str, locked_joints: Mapping[str, float],
                  gravity: float = 9.81) -> PinocchioModel:
        """Build the model from URDF text, with joints locked at positions [rad or m]."""
        urdf = read_urdf(text)
        if not (math.isfinite(gravity) and gravity >= 0.0):
            raise RobotModelError(f'gravity must be finite and >= 0, got {gravity!r}')
        try:
            full = pin.buildModelFromXML(text)
        except (RuntimeError, ValueError) as error:
            raise RobotModelError(
                f'pinocchio cannot read the URDF: {_first_line(error)}') from None
        full.gravity = pin.Motion(np.array([0.0, 0.0, -float(gravity)]), np.zeros(3))
        moving = [joint.name for joint in urdf.moving_joints]
        if sorted(full.names[1:]) != sorted(moving):
            raise RobotModelError('pinocchio built other joints than the URDF has: '
                                  f'{", ".join(full.names[1:])}')
        for name, position in locked_joints.items():
            if name not in moving:
                raise RobotModelError(f'cannot lock joint {name!r}: the URDF has no moving joint '
                                      'of that name')
            if not math.isfinite(float(position)):
                raise RobotModelError(f'locked joint {name}: position {position!r} is not finite')
        names = [name for name in moving if name not in locked_joints]
        if not names:
            raise RobotModelError('every joint of the URDF is locked')
        model = full
        if locked_joints:
            reference = pin.neutral(full)
            for name, position in locked_joints.items():
                joint = full.joints[full.getJointId(name)]
                if joint.nq == 2:
                    reference[joint.idx_q:joint.idx_q + 2] = (math.cos(position),
                                                              math.sin(position))
                else:
                    reference[joint.idx_q] = position
            model = pin.buildReducedModel(
                full, [full.getJointId(name) for name in locked_joints], reference)
        return cls(model, urdf, names, locked_joints=tuple(locked_joints.items()),
                   gravity=gravity)

    def __reduce__(self) -> tuple[object, tuple[object, ...]]:
        """Pickle as the URDF text, locked joints, gravity and mass changes (module docstring)."""
        return rebuild_model, (self._urdf.text, self._locked, self._gravity, self.changes)

    def _check_mass_matrix(self) -> None:
        """Refuse a model whose M(0) is singular, naming the first joint that moves no mass."""
        mass = self.mass_matrix(np.zeros(self.joint_count))
        if np.all(np.isfinite(mass)):
            try:
                np.linalg.cholesky(mass)
                return
            except np.linalg.LinAlgError:
                pass
        for index in range(1, self.joint_count + 1):
            try:
                np.linalg.cholesky(mass[:index, :index])
            except np.linalg.LinAlgError:
                break
        raise RobotModelError(f'the mass matrix is singular: joint {self._joint_names[index - 1]} '
                              'moves no inertia about its axis')

    def __repr__(self) -> str:
        change = ''.join(f', {change.describe()}' for change in self.changes)
        return f'PinocchioModel({self._urdf.name!r}, {len(self._joint_names)} joints{change})'

    # -- the RobotModel interface -----------------------------------------------------------

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The moving, unlocked joints in the URDF's order."""
        return self._joint_names

    @property
    def joint_count(self) -> int:
        """n."""
        return len(self._joint_names)

    @property
    def effort_limits(self) -> tuple[float, ...]:
        """<limit effort> per joint (inf if missing or 0)."""
        return self._effort

    @property
    def position_limits(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """<limit lower, upper> per joint (+-inf if missing, and for continuous joints)."""
        return self._lower, self._upper

    @property
    def pinocchio_model(self) -> pin.Model:
        """The pinocchio.Model (read it, do not change it: the model is shared)."""
        return self._model

    @property
    def urdf(self) -> Urdf:
        """The checked URDF the model was built from."""
        return self._urdf

    def link_frames(self, q: ArrayLike) -> dict[str, FloatArray]:
        """Return each URDF link's placement in the root link's frame at q, as 4x4 matrices.

        Forward kinematics with pinocchio's `framesForwardKinematics`: every link is a body
        frame of the model (fixed and locked joints' links too), so the tf tree and the tool
        frame come from the same model as the dynamics (dsmc_ros.core.kinematics).
        """
        data = self._data
        pin.framesForwardKinematics(self._model, data, self._configuration(self._vector(q, 'q')))
        return {name: data.oMf[index].homogeneous for name, index in self._body_frames}

    @cached_property
    def _body_frames(self) -> tuple[tuple[str, int], ...]:
        return tuple((frame.name, index) for index, frame in enumerate(self._model.frames)
                     if frame.type == pin.FrameType.BODY)

    def _vector(self, values: ArrayLike, name: str) -> FloatArray:
        """Return a vector of our joint order in pinocchio's velocity order."""
        array = np.array(values, dtype=np.float64)
        if array.shape != (self.joint_count,):
            raise ValueError(f'{name} must have shape ({self.joint_count},), got {array.shape}')
        if self._to_pin is None:
            return array
        pinned = np.empty_like(array)
        pinned[self._order] = array
        return pinned

    def _ours(self, vector: FloatArray) -> FloatArray:
        return vector if self._to_pin is None else vector[self._order]

    def _configuration(self, angles: FloatArray) -> FloatArray:
        """Return pinocchio's q for coordinates in pinocchio's velocity order."""
        if len(self._circle_v) == 0:
            return angles
        q = np.empty(self._model.nq)
        q[self._plain_q] = angles[self._plain_v]
        circle = angles[self._circle_v]
        q[self._circle_cos] = np.cos(circle)
        q[self._circle_sin] = np.sin(circle)
        return q

    def mass_matrix(self, q: ArrayLike) -> FloatArray:
        """M(q), crba, shape (n, n)."""
        mass = pin.crba(self._model, self._data, self._configuration(self._vector(q, 'q')))
        mass = np.triu(mass) + np.triu(mass, 1).T
        return mass if self._to_pin is None else mass[np.ix_(self._order, self._order)]

    def bias_forces(self, q: ArrayLike, dq: ArrayLike) -> FloatArray:
        """n(q, dq) = V dq + G, nonLinearEffects, shape (n,)."""
        return self._ours(pin.nonLinearEffects(
            self._model, self._data, self._configuration(self._vector(q, 'q')),
            self._vector(dq, 'dq')).copy())

    def forward_dynamics(self, q: ArrayLike, dq: ArrayLike, tau: ArrayLike) -> FloatArray:
        """Ddq, aba, shape (n,)."""
        return self._ours(pin.aba(self._model, self._data,
                                  self._configuration(self._vector(q, 'q')),
                                  self._vector(dq, 'dq'), self._vector(tau, 'tau')).copy())

    def inverse_dynamics(self, q: ArrayLike, dq: ArrayLike, ddq: ArrayLike) -> FloatArray:
        """Tau, rnea, shape (n,)."""
        return self._ours(pin.rnea(self._model, self._data,
                                   self._configuration(self._vector(q, 'q')),
                                   self._vector(dq, 'dq'), self._vector(ddq, 'ddq')).copy())

    def mechanical_energy(self, q: ArrayLike, dq: ArrayLike) -> float:
        """Kinetic plus potential energy [J] (potential zero at the base frame's height)."""
        return float(pin.computeMechanicalEnergy(
            self._model, self._data, self._configuration(self._vector(q, 'q')),
            self._vector(dq, 'dq')))

    def with_mass_change(self, change: MassChange) -> PinocchioModel:
        """Return a new model with this one's link masses changed, then the payloads added.

        Changes add up: a model changed twice has both. Each joint's body inertia is rebuilt
        from its links (at their body frames' placements) and payloads, in a copy of
        pinocchio's model. Raises RobotModelError naming an unknown or immovable link or
        frame, or a change that leaves a joint moving no mass. A change that changes nothing
        returns this model itself (models never change; rebuilt, it would differ in the last
        bits).
        """
        if change.empty:
            return self
        model = self._model.copy()
        links = dict(self._links)
        for link in change.links:
            self._moving_frame(link.link, f'link {link.link}', body=True)
            links[link.link] = _changed_inertia(links[link.link], link)
        payloads = list(self._payloads)
        for payload in change.payloads:
            frame = self._moving_frame(payload.frame, f'payload at {payload.frame}')
            point = pin.Inertia(payload.mass, np.array(payload.offset), np.zeros((3, 3)))
            payloads.append((frame.parentJoint, frame.placement.act(point)))
        bodies = {joint: pin.Inertia.Zero() for joint in range(1, model.njoints)}
        for link, inertia in links.items():
            frame = model.frames[model.getFrameId(link, pin.BODY)]
            if frame.parentJoint != 0:
                bodies[frame.parentJoint] = bodies[frame.parentJoint] + frame.placement.act(
                    inertia)
        for joint, inertia in payloads:
            bodies[joint] = bodies[joint] + inertia
        for joint, inertia in bodies.items():
            model.inertias[joint] = inertia
        return PinocchioModel(model, self._urdf, self._joint_names, links, payloads,
                              self.changes + (change,), self._locked, self._gravity, like=self,
                              check=bool(change.links))

    def _moving_frame(self, name: str, what: str, body: bool = False) -> pin.Frame:
        """Return the frame called `name` (a link's body frame first); refuse one on the base."""
        model = self._model
        if body and name not in self._urdf.inertials:
            raise RobotModelError(f'{what}: the URDF has no link {name!r}')
        frame_id = model.getFrameId(name, pin.BODY)
        if frame_id == model.nframes:
            if not model.existFrame(name):
                raise RobotModelError(f'{what}: the URDF has no link or frame {name!r}')
            frame_id = model.getFrameId(name)
        frame = model.frames[frame_id]
        if frame.parentJoint == 0:
            raise RobotModelError(f'{what}: {name} is fixed to the base and does not move')
        return frame

    def make_plant_step(self, sample_time: float, substeps: int = 1) -> PlantStep:
        """Return step(*q, *dq, *tau) -> (*q, *dq): RK4 of `aba`, torque held, angles integrated.

        The state is stacked, x = (q, dq), x' = (dq, aba(q, dq, tau)); each stage is one aba at
        the stage point (pinocchio's configuration built from the stage's angles). Stage i
        lives in row i of one array as (q_i, dq_i, ddq_i), so its slope (dq_i, ddq_i) is a view
        of that row, never copied, and the four slopes are summed with the RK4 weights in one
        product. The views are made once: a view costs as much as an add.
        """
        tableau = rk4_tableau(sample_time, substeps)
        (half, _), _, (whole, _), _ = tableau
        weights = np.array([weight for _, weight in tableau])
        model, data, aba = self._model, self._model.createData(), pin.aba
        configuration = self._configuration
        plain = len(self._circle_v) == 0  # pinocchio's q is the angles: no conversion
        n = self.joint_count
        to_pin = self._to_pin
        from_pin = None if to_pin is None else self._from_pin
        stages = np.empty((4, 3 * n))
        slopes = stages[:, n:]
        (x1, x2, x3, x4), (q1, q2, q3, q4), (v1, v2, v3, v4), (a1, a2, a3, a4), (
            k1, k2, k3, _) = (stages[:, :2 * n], stages[:, :n], stages[:, n:2 * n],
                              stages[:, 2 * n:], slopes)
        work = np.empty(2 * n)
        array, multiply, add = np.array, np.multiply, np.add

        def rk4(*values: float) -> tuple[float, ...]:
            x = array(values)
            if to_pin is not None:
                x = x[to_pin]
            tau = x[2 * n:]
            state = x[:2 * n]
            for _ in range(substeps):
                x1[:] = state
                a1[:] = aba(model, data, q1 if plain else configuration(q1), v1, tau)
                multiply(k1, half, out=work)
                add(state, work, out=x2)
                a2[:] = aba(model, data, q2 if plain else configuration(q2), v2, tau)
                multiply(k2, half, out=work)
                add(state, work, out=x3)
                a3[:] = aba(model, data, q3 if plain else configuration(q3), v3, tau)
                multiply(k3, whole, out=work)
                add(state, work, out=x4)
                a4[:] = aba(model, data, q4 if plain else configuration(q4), v4, tau)
                state = state + weights @ slopes
            if from_pin is not None:
                state = state[from_pin]
            return tuple(state.tolist())

        return rk4

    def make_inverse_dynamics(self) -> InverseDynamics:
        """Return inverse(*q, *dq, *ddq) -> tau (rnea) on Python floats."""
        model, data, rnea = self._model, self._model.createData(), pin.rnea
        configuration = self._configuration
        n = self.joint_count
        to_pin = self._to_pin
        order = self._order

        array = np.array

        def inverse_dynamics(*values: float) -> tuple[float, ...]:
            x = array(values)
            if to_pin is not None:
                x = x[to_pin]
            tau = rnea(model, data, configuration(x[:n]), x[n:2 * n], x[2 * n:])
            return tuple((tau if to_pin is None else tau[order]).tolist())

        def plain_inverse_dynamics(*values: float) -> tuple[float, ...]:
            x = array(values)
            return tuple(rnea(model, data, x[:n], x[n:2 * n], x[2 * n:]).tolist())

        if to_pin is None and len(self._circle_v) == 0:
            return plain_inverse_dynamics
        return inverse_dynamics

    @classmethod
    def stack(cls, models: Sequence[RobotModel]) -> BatchDynamics:
        """Return N models of one URDF as one `urdf_batch.UrdfBatchDynamics` (batch ABA/RNEA)."""
        from .urdf_batch import stack_pinocchio_models
        return stack_pinocchio_models(models)


@lru_cache(maxsize=16)
def _base_model(text: str, locked_joints: tuple[tuple[str, float], ...],
                gravity: float) -> PinocchioModel:
    # Models never change (a mass change makes a new one), so a process builds each URDF once.
    return PinocchioModel.from_urdf(text, dict(locked_joints), gravity)


def rebuild_model(text: str, locked_joints: tuple[tuple[str, float], ...], gravity: float,
                  changes: Sequence[MassChange] = ()) -> PinocchioModel:
    """Return the model of this URDF text, locked joints and gravity with the changes applied.

    What an unpickled `PinocchioModel` is: built from the text (once per process for each
    text, locked joints and gravity), then changed in order, as the pickled one was.
    """
    model = _base_model(text, tuple(locked_joints), float(gravity))
    for change in changes:
        model = model.with_mass_change(change)
    return model
