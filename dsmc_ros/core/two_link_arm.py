"""The paper's two-link arm, eq. (29), in closed form: the one home of that equation.

Point masses m1, m2 [kg] sit at the ends of massless links of lengths l1, l2 [m]; joint angles
q = (q1, q2) [rad] are measured from the downward vertical (q2 relative to link 1), so the arm
hangs at q = 0 and gravity g [m/s^2] gives G(q) = 0 there. With c2 = cos(q2), s2 = sin(q2),
s1 = sin(q1), s12 = sin(q1 + q2), eq. (29) is eq. (1) with

    M11 = m2 l2^2 + 2 m2 l1 l2 c2 + (m1 + m2) l1^2,   M12 = M21 = m2 l2^2 + m2 l1 l2 c2,
    M22 = m2 l2^2,
    V(q, dq) dq = (-m2 l1 l2 s2 (2 dq1 dq2 + dq2^2),  m2 l1 l2 s2 dq1^2),
    G(q) = ((m1 + m2) l1 g s1 + m2 l2 g s12,  m2 l2 g s12).

Decision (docs/paper-decisions.md): eq. (29) prints the tau2 gravity term as m2 l1 g s12; the
Lagrangian of this arm gives m2 l2 g s12, which we use (equal for the paper's l1 = l2 = 1 m).

One set of parameter products (`arm_coefficients`) is evaluated in two directions, each in a
scalar form (Python floats: the simulator, the nodes) and a batch form beside it (arrays over N
scenarios, the same operations in the same order: `dsmc_ros.core.batch`):

- Inverse form, `make_dynamics_terms` / `batch_dynamics_terms`: M(q) and n = V(q, dq) dq + G(q),
  for the nominal model of laws (13), (16) and for `TwoLinkArm`'s NumPy views.
- Forward form, fused into RK4 (`make_plant_step` / `TwoLinkArmBatchStep`), the hot path:
  eq. (29) solved for ddq. With C = m2 l1 l2 c2, S = m2 l1 l2 s2, row 2 and row 1 - row 2 read

      (m2 l2^2 + C) ddq1 + m2 l2^2 ddq2 = tau2 - S dq1^2 - m2 l2 g s12,
      ((m1 + m2) l1^2 + C) ddq1 + C ddq2 = tau1 - tau2 - (m1 + m2) l1 g s1 + S (dq1 + dq2)^2,

  (the s12 term cancels), so with r_2 and r_d the right-hand sides,

      ddq1 = (m2 l2^2 r_d - C r_2) / det,   ddq2 = (r_2 - (m2 l2^2 + C) ddq1) / (m2 l2^2),
      det = m2 l2^2 (m1 + m2) l1^2 - C^2 = m2 l1^2 l2^2 (m1 + m2 s2^2) > 0.

The stage function is inline in RK4: a call per stage would add 0.1 s to the paper's run, a
tenth of the simulator's time (docs/performance.md). `TwoLinkArm` is the `RobotModel` over all
of it; config/robots/paper_arm.urdf is the same arm for pinocchio (held equal by the tests).
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property
import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from .integrator import rk4_tableau
from .model import ArmParameters
from .robot_model import (
    BatchDynamics, FloatArray, InverseDynamics, MassChange, PlantStep, RobotModel,
    RobotModelError)

LINKS = ('link1', 'link2')
"""The links whose masses are m1, m2 (the names of config/robots/paper_arm.urdf)."""
PAYLOAD_FRAMES = {'link2': 0, 'tool': 1}
"""Where a point payload can sit (at the frame's origin): link2 = the end of link 1 (adds to
m1), tool = the end of link 2 (adds to m2)."""


class ArmCoefficients(NamedTuple):
    """The parameter products that eq. (29) is made of, bound once per parameter set."""

    inertia_distal: float
    """m2 l2^2 [kg m^2] (M22)."""
    coupling: float
    """m2 l1 l2 [kg m^2], times c2 in M and s2 in the velocity terms."""
    inertia_proximal: float
    """(m1 + m2) l1^2 [kg m^2]."""
    gravity_proximal: float
    """(m1 + m2) l1 g [N m], times s1."""
    gravity_distal: float
    """m2 l2 g [N m], times s12 (the Lagrangian's l2, not eq. (29)'s printed l1)."""


def arm_coefficients(params: ArmParameters) -> ArmCoefficients:
    """Return the parameter products of eq. (29) for `params`."""
    return ArmCoefficients(
        inertia_distal=params.m2 * params.l2 ** 2,
        coupling=params.m2 * params.l1 * params.l2,
        inertia_proximal=(params.m1 + params.m2) * params.l1 ** 2,
        gravity_proximal=(params.m1 + params.m2) * params.l1 * params.g,
        gravity_distal=params.m2 * params.l2 * params.g)


DynamicsTerms = Callable[[float, float, float, float], tuple[float, float, float, float, float]]
"""terms(q1, q2, dq1, dq2) -> (M11, M12, M22, n1, n2), n = V(q, dq) dq + G(q)."""


def make_dynamics_terms(params: ArmParameters) -> DynamicsTerms:
    """Build the inverse form of eq. (29) for fixed parameters.

    The returned function terms(q1, q2, dq1, dq2) -> (M11, M12, M22, n1, n2) gives the entries
    of the symmetric M(q) [kg m^2] and n = V(q, dq) dq + G(q) [N m], on Python floats with the
    parameter products bound once (the controller calls it every sample for laws (13), (16)).
    """
    (inertia_distal, coupling, inertia_proximal, gravity_proximal,
     gravity_distal) = arm_coefficients(params)
    sin = math.sin
    cos = math.cos

    def dynamics_terms(
        q1: float, q2: float, dq1: float, dq2: float,
    ) -> tuple[float, float, float, float, float]:
        coupling_cos = coupling * cos(q2)
        coupling_sin = coupling * sin(q2)
        gravity_12 = gravity_distal * sin(q1 + q2)
        m12 = inertia_distal + coupling_cos
        return (
            m12 + coupling_cos + inertia_proximal,
            m12,
            inertia_distal,
            gravity_12 + gravity_proximal * sin(q1) - coupling_sin * dq2 * (dq1 + dq1 + dq2),
            coupling_sin * dq1 * dq1 + gravity_12,
        )

    return dynamics_terms


def make_plant_step(params: ArmParameters, sample_time: float, substeps: int = 1) -> PlantStep:
    """Build step(q1, q2, dq1, dq2, tau1, tau2) -> (q1, q2, dq1, dq2) one sample later.

    RK4 (`integrator.rk4_tableau`) with the forward form of eq. (29) inline at each stage
    (module docstring); `substeps` RK4 steps of Ts / substeps per sample.
    """
    tableau = rk4_tableau(sample_time, substeps)
    (inertia_distal, coupling, inertia_proximal, gravity_proximal,
     gravity_distal) = arm_coefficients(params)
    determinant_at_c2_zero = inertia_distal * inertia_proximal
    inverse_inertia_distal = 1.0 / inertia_distal
    sin = math.sin
    cos = math.cos

    def rk4(
        q1: float, q2: float, dq1: float, dq2: float, tau1: float, tau2: float,
    ) -> tuple[float, float, float, float]:
        torque_difference = tau1 - tau2
        stage_q1, stage_q2, stage_dq1, stage_dq2 = q1, q2, dq1, dq2
        sum_q1 = sum_q2 = sum_dq1 = sum_dq2 = 0.0
        for advance, weight in tableau:
            # Eq. (29) solved for ddq at the stage point (the forward form).
            coupling_cos = coupling * cos(stage_q2)
            coupling_sin = coupling * sin(stage_q2)
            absolute_rate = stage_dq1 + stage_dq2  # link 2's rate in the world frame
            # r_d and r_2 of the module docstring: right-hand sides of row 1 - row 2 and row 2
            difference_rhs = (torque_difference - gravity_proximal * sin(stage_q1)
                              + coupling_sin * absolute_rate * absolute_rate)
            distal_rhs = (tau2 - coupling_sin * stage_dq1 * stage_dq1
                          - gravity_distal * sin(stage_q1 + stage_q2))
            ddq1 = ((inertia_distal * difference_rhs - coupling_cos * distal_rhs)
                    / (determinant_at_c2_zero - coupling_cos * coupling_cos))
            ddq2 = (distal_rhs - (inertia_distal + coupling_cos) * ddq1) * inverse_inertia_distal
            sum_q1 += weight * stage_dq1
            sum_q2 += weight * stage_dq2
            sum_dq1 += weight * ddq1
            sum_dq2 += weight * ddq2
            stage_q1 = q1 + advance * stage_dq1
            stage_q2 = q2 + advance * stage_dq2
            stage_dq1 = dq1 + advance * ddq1
            stage_dq2 = dq2 + advance * ddq2
        return q1 + sum_q1, q2 + sum_q2, dq1 + sum_dq1, dq2 + sum_dq2

    if substeps == 1:
        return rk4

    def stepped(
        q1: float, q2: float, dq1: float, dq2: float, tau1: float, tau2: float,
    ) -> tuple[float, float, float, float]:
        for _ in range(substeps):
            q1, q2, dq1, dq2 = rk4(q1, q2, dq1, dq2, tau1, tau2)
        return q1, q2, dq1, dq2

    return stepped


def _pair(values: ArrayLike, name: str) -> tuple[float, float]:
    array = np.asarray(values, dtype=np.float64)
    if array.shape != (2,):
        raise ValueError(f'{name} must have shape (2,), got {array.shape}')
    return float(array[0]), float(array[1])


@dataclass(frozen=True)
class TwoLinkArm:
    """The paper's arm as a `RobotModel`: eq. (29) in closed form, for any ArmParameters.

    Links link1, link2 (masses m1, m2) and the frame tool (the end of link 2), as in
    config/robots/paper_arm.urdf. No effort or position limits (the plant's torque_limit is a
    plant parameter).

    Attributes:
        params: m1, m2, l1, l2, g.
        joint_names: The two joints' names.

    """

    params: ArmParameters
    joint_names: tuple[str, ...] = ('joint1', 'joint2')

    def __post_init__(self) -> None:
        if len(self.joint_names) != 2:
            raise RobotModelError(f'the two-link arm has 2 joints, got {self.joint_names!r}')
        object.__setattr__(self, 'joint_names', tuple(self.joint_names))

    @cached_property
    def _terms(self) -> DynamicsTerms:
        """The inverse form for these parameters, built on first use (batches never use it)."""
        return make_dynamics_terms(self.params)

    @property
    def joint_count(self) -> int:
        """2."""
        return 2

    @property
    def effort_limits(self) -> tuple[float, ...]:
        """None: (inf, inf)."""
        return (math.inf, math.inf)

    @property
    def position_limits(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """None: the joints turn freely."""
        return (-math.inf, -math.inf), (math.inf, math.inf)

    def mass_matrix(self, q: ArrayLike) -> FloatArray:
        """M(q) [kg m^2], shape (2, 2)."""
        m11, m12, m22, _, _ = self._terms(*_pair(q, 'q'), 0.0, 0.0)
        return np.array([[m11, m12], [m12, m22]])

    def bias_forces(self, q: ArrayLike, dq: ArrayLike) -> FloatArray:
        """V(q, dq) dq + G(q) [N m], shape (2,)."""
        _, _, _, n1, n2 = self._terms(*_pair(q, 'q'), *_pair(dq, 'dq'))
        return np.array([n1, n2])

    def gravity_torques(self, q: ArrayLike) -> FloatArray:
        """G(q) [N m], shape (2,)."""
        return self.bias_forces(q, (0.0, 0.0))

    def coriolis_matrix(self, q: ArrayLike, dq: ArrayLike) -> FloatArray:
        """V(q, dq) of eq. (1) [kg m^2/s], shape (2, 2): the Christoffel-symbol matrix.

        Of the matrices with V dq equal to eq. (29)'s velocity terms, this one makes
        dM/dt - 2 V skew-symmetric: V = m2 l1 l2 s2 [[-dq2, -(dq1 + dq2)], [dq1, 0]].
        """
        _, q2 = _pair(q, 'q')
        dq1, dq2 = _pair(dq, 'dq')
        coupling_sin = arm_coefficients(self.params).coupling * math.sin(q2)
        return coupling_sin * np.array([[-dq2, -(dq1 + dq2)], [dq1, 0.0]])

    def forward_dynamics(self, q: ArrayLike, dq: ArrayLike, tau: ArrayLike) -> FloatArray:
        """Ddq [rad/s^2], shape (2,): the inverse form solved by cofactors."""
        m11, m12, m22, n1, n2 = self._terms(*_pair(q, 'q'), *_pair(dq, 'dq'))
        tau1, tau2 = _pair(tau, 'tau')
        r1 = tau1 - n1
        r2 = tau2 - n2
        inverse_det = 1.0 / (m11 * m22 - m12 * m12)  # m2 l1^2 l2^2 (m1 + m2 s2^2) > 0
        return np.array([(m22 * r1 - m12 * r2) * inverse_det,
                         (m11 * r2 - m12 * r1) * inverse_det])

    def inverse_dynamics(self, q: ArrayLike, dq: ArrayLike, ddq: ArrayLike) -> FloatArray:
        """Tau = M(q) ddq + V(q, dq) dq + G(q) [N m], shape (2,)."""
        return np.array(self.make_inverse_dynamics()(*_pair(q, 'q'), *_pair(dq, 'dq'),
                                                     *_pair(ddq, 'ddq')))

    def mechanical_energy(self, q: ArrayLike, dq: ArrayLike) -> float:
        """Kinetic plus potential energy [J], potential from the height of the base joint.

        The potential -(m1 + m2) g l1 cos q1 - m2 g l2 cos(q1 + q2) has the gradient G(q).
        """
        q1, q2 = _pair(q, 'q')
        velocity = np.array(_pair(dq, 'dq'))
        kinetic = 0.5 * float(velocity @ self.mass_matrix((q1, q2)) @ velocity)
        p = self.params
        potential = -p.g * ((p.m1 + p.m2) * p.l1 * math.cos(q1)
                            + p.m2 * p.l2 * math.cos(q1 + q2))
        return kinetic + potential

    def with_mass_change(self, change: MassChange) -> TwoLinkArm:
        """Return the arm with new m1, m2: link1, link2 masses, then payloads added.

        A payload sits at a link end: at link2's origin (the end of link 1, adds to m1) or at
        tool (the end of link 2, adds to m2). Centres of mass cannot move: the closed form has
        point masses at the link ends (config/robots/paper_arm.urdf under pinocchio can).
        """
        masses = [self.params.m1, self.params.m2]
        for link in change.links:
            if link.link not in LINKS:
                raise RobotModelError(f'unknown link {link.link!r}: the two-link arm has links '
                                      'link1, link2')
            if link.center_of_mass is not None:
                raise RobotModelError(f'link {link.link!r}: the closed form of eq. (29) keeps '
                                      'its point masses at the link ends; load '
                                      'config/robots/paper_arm.urdf to move a centre of mass')
            if link.mass is not None:
                masses[LINKS.index(link.link)] = link.mass
        for payload in change.payloads:
            if payload.frame not in PAYLOAD_FRAMES or payload.offset != (0.0, 0.0, 0.0):
                raise RobotModelError(
                    f'payload at {payload.frame!r} {payload.offset}: the closed form of eq. (29) '
                    'takes a payload at link2 or tool with no offset (the link ends)')
            masses[PAYLOAD_FRAMES[payload.frame]] += payload.mass
        try:
            return TwoLinkArm(self.params.with_masses(*masses), self.joint_names)
        except ValueError as error:
            raise RobotModelError(f'mass change {change.describe()}: {error}') from None

    def make_plant_step(self, sample_time: float, substeps: int = 1) -> PlantStep:
        """Return the fused RK4 step of eq. (29) (`make_plant_step`)."""
        return make_plant_step(self.params, sample_time, substeps)

    def make_inverse_dynamics(self) -> InverseDynamics:
        """Return inverse(q1, q2, dq1, dq2, ddq1, ddq2) -> M ddq + n (tau1, tau2) [N m]."""
        terms = self._terms

        def inverse_dynamics(q1: float, q2: float, dq1: float, dq2: float, ddq1: float,
                             ddq2: float) -> tuple[float, float]:
            m11, m12, m22, n1, n2 = terms(q1, q2, dq1, dq2)
            return m11 * ddq1 + m12 * ddq2 + n1, m12 * ddq1 + m22 * ddq2 + n2

        return inverse_dynamics

    @classmethod
    def stack(cls, models: Sequence[RobotModel]) -> TwoLinkArmBatch:
        """Return N two-link arms as one `TwoLinkArmBatch`."""
        arms = [model for model in models if isinstance(model, TwoLinkArm)]
        if len(arms) != len(models):
            raise RobotModelError('a two-link batch can only take two-link arms')
        return TwoLinkArmBatch(np.array([arm_coefficients(arm.params) for arm in arms],
                                        dtype=np.float64).T)


# -- the batch form: each function the scalar one above, elementwise over N scenarios ----------

def batch_dynamics_terms(coefficients: FloatArray, q: FloatArray,
                         dq: FloatArray) -> tuple[FloatArray, ...]:
    """Evaluate `make_dynamics_terms` over a batch.

    Args:
        coefficients: `arm_coefficients` per scenario, shape (5, N).
        q: Joint angles [rad], shape (2, N).
        dq: Joint velocities [rad/s], shape (2, N).

    Returns:
        (M11, M12, M22, n1, n2), each shape (N,): M(q) [kg m^2] and n = V dq + G [N m].

    """
    inertia_distal, coupling, inertia_proximal, gravity_proximal, gravity_distal = coefficients
    q1, q2 = q
    dq1, dq2 = dq
    coupling_cos = coupling * np.cos(q2)
    coupling_sin = coupling * np.sin(q2)
    gravity_12 = gravity_distal * np.sin(q1 + q2)
    m12 = inertia_distal + coupling_cos
    return (m12 + coupling_cos + inertia_proximal, m12, inertia_distal,
            gravity_12 + gravity_proximal * np.sin(q1) - coupling_sin * dq2 * (dq1 + dq1 + dq2),
            coupling_sin * dq1 * dq1 + gravity_12)


class TwoLinkArmBatch:
    """N two-link arms as one `BatchDynamics` (arrays (2, N)).

    Args:
        coefficients: `arm_coefficients` per scenario, shape (5, N).

    """

    joint_count = 2

    def __init__(self, coefficients: FloatArray) -> None:
        # C order: each coefficient's row is contiguous, as the elementwise loops want it
        self.coefficients = np.array(coefficients, dtype=np.float64, order='C')
        if self.coefficients.ndim != 2 or self.coefficients.shape[0] != 5:
            raise ValueError(f'coefficients must have shape (5, N), got '
                             f'{self.coefficients.shape}')

    @property
    def count(self) -> int:
        """N."""
        return self.coefficients.shape[1]

    def inverse_dynamics(self, q: FloatArray, dq: FloatArray, ddq: FloatArray) -> FloatArray:
        """`TwoLinkArm.make_inverse_dynamics` elementwise [N m], shape (2, N)."""
        m11, m12, m22, n1, n2 = batch_dynamics_terms(self.coefficients, q, dq)
        return np.stack((m11 * ddq[0] + m12 * ddq[1] + n1, m12 * ddq[0] + m22 * ddq[1] + n2))

    def forward_dynamics(self, q: FloatArray, dq: FloatArray, tau: FloatArray) -> FloatArray:
        """`TwoLinkArm.forward_dynamics` elementwise [rad/s^2], shape (2, N)."""
        m11, m12, m22, n1, n2 = batch_dynamics_terms(self.coefficients, q, dq)
        r1 = tau[0] - n1
        r2 = tau[1] - n2
        inverse_det = 1.0 / (m11 * m22 - m12 * m12)
        return np.stack(((m22 * r1 - m12 * r2) * inverse_det, (m11 * r2 - m12 * r1) * inverse_det))

    def where(self, mask: FloatArray, other: BatchDynamics) -> TwoLinkArmBatch:
        """Return `other`'s arms where mask (N,) is true, these elsewhere."""
        if not isinstance(other, TwoLinkArmBatch):
            raise RobotModelError('a two-link batch can only take two-link arms')
        return TwoLinkArmBatch(np.where(mask, other.coefficients, self.coefficients))

    def make_plant_step(self, sample_time: float, substeps: int = 1) -> TwoLinkArmBatchStep:
        """Return the fused batch RK4 step over these arms."""
        return TwoLinkArmBatchStep(self, sample_time, substeps)


class TwoLinkArmBatchStep:
    """`make_plant_step` over N scenarios, in place, in the scalar step's order of operations.

    Work arrays are allocated once. `set_dynamics` takes other arms (the payload change).
    """

    def __init__(self, dynamics: TwoLinkArmBatch, sample_time: float, substeps: int = 1) -> None:
        self._tableau = rk4_tableau(sample_time, substeps)
        self.substeps = substeps
        count = dynamics.count
        self._stage = np.empty((4, count))
        self._rates = np.empty((4, count))
        self._sum = np.empty((4, count))
        self._weighted = np.empty((4, count))
        self._sines = np.empty((2, count))
        self._cosine = np.empty(count)
        self._distal = np.empty(count)
        self._difference = np.empty(count)
        self._absolute_rate = np.empty(count)
        self._work = np.empty(count)
        self._torque_difference = np.empty(count)
        self.set_dynamics(dynamics)

    def set_dynamics(self, dynamics: BatchDynamics) -> None:
        """Use new arms per scenario (the payload change), a `TwoLinkArmBatch` of N."""
        if not isinstance(dynamics, TwoLinkArmBatch):
            raise RobotModelError('the two-link batch step needs two-link arms')
        (self._inertia_distal, self._coupling, inertia_proximal, self._gravity_proximal,
         self._gravity_distal) = dynamics.coefficients
        self._determinant_at_c2_zero = self._inertia_distal * inertia_proximal
        self._inverse_inertia_distal = 1.0 / self._inertia_distal

    def __call__(self, state: FloatArray, torque: FloatArray) -> None:
        """Advance state (rows q1, q2, dq1, dq2, shape (4, N)) by one sample, in place."""
        np.subtract(torque[0], torque[1], out=self._torque_difference)
        for _ in range(self.substeps):
            self._rk4(state, torque[1])

    def _rk4(self, state: FloatArray, tau2: FloatArray) -> None:
        stage, rates, total, weighted = state, self._rates, self._sum, self._weighted
        sines, coupling_cos, work = self._sines, self._cosine, self._work
        distal, difference, absolute_rate = self._distal, self._difference, self._absolute_rate
        coupling = self._coupling
        inertia_distal = self._inertia_distal
        for index, (advance, weight) in enumerate(self._tableau):
            # Eq. (29) solved for ddq at the stage point (the forward form).
            np.cos(stage[1], out=coupling_cos)
            coupling_cos *= coupling
            np.sin(stage[0:2], out=sines)  # sin q1, sin q2
            coupling_sin = sines[1]
            coupling_sin *= coupling
            # r_2 = tau2 - S dq1^2 - m2 l2 g s12 (right-hand side of row 2)
            np.add(stage[0], stage[1], out=work)
            np.sin(work, out=work)
            work *= self._gravity_distal
            np.multiply(coupling_sin, stage[2], out=distal)
            distal *= stage[2]
            np.subtract(tau2, distal, out=distal)
            distal -= work
            # r_d = tau1 - tau2 - (m1 + m2) l1 g s1 + S (dq1 + dq2)^2 (row 1 - row 2)
            np.add(stage[2], stage[3], out=absolute_rate)
            np.multiply(coupling_sin, absolute_rate, out=work)
            work *= absolute_rate
            np.multiply(sines[0], self._gravity_proximal, out=difference)
            np.subtract(self._torque_difference, difference, out=difference)
            difference += work
            ddq1, ddq2 = rates[2], rates[3]
            np.multiply(inertia_distal, difference, out=ddq1)
            np.multiply(coupling_cos, distal, out=work)
            ddq1 -= work
            np.multiply(coupling_cos, coupling_cos, out=work)
            np.subtract(self._determinant_at_c2_zero, work, out=work)
            ddq1 /= work
            np.add(inertia_distal, coupling_cos, out=work)
            work *= ddq1
            np.subtract(distal, work, out=ddq2)
            ddq2 *= self._inverse_inertia_distal
            rates[0:2] = stage[2:4]
            if index == 0:
                np.multiply(rates, weight, out=total)
            else:
                np.multiply(rates, weight, out=weighted)
                total += weighted
            if advance:
                np.multiply(rates, advance, out=weighted)
                np.add(state, weighted, out=self._stage)
                stage = self._stage
        state += total
