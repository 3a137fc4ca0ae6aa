"""Two-link planar arm of the paper's Section 6, eq. (29), as plain functions.

Point masses m1, m2 [kg] sit at the ends of massless links of lengths l1, l2 [m]; joint angles
q = (q1, q2) [rad] are measured from the downward vertical (q2 relative to link 1), so the arm
hangs at q = 0 and gravity g [m/s^2] gives G(q) = 0 there. The model is the Lagrangian form of
eq. (1),

    M(q) ddq + V(q, dq) dq + G(q) = tau,

with, writing c2 = cos(q2), s2 = sin(q2), s1 = sin(q1), s12 = sin(q1 + q2):

    M11 = m2 l2^2 + 2 m2 l1 l2 c2 + (m1 + m2) l1^2,   M12 = M21 = m2 l2^2 + m2 l1 l2 c2,
    M22 = m2 l2^2,
    V(q, dq) dq = (-m2 l1 l2 s2 (2 dq1 dq2 + dq2^2),  m2 l1 l2 s2 dq1^2),
    G(q) = ((m1 + m2) l1 g s1 + m2 l2 g s12,  m2 l2 g s12).

Decision (documented in the README): eq. (29) prints the tau2 gravity term as m2 l1 g s12; the
Lagrangian of this arm gives m2 l2 g s12, which we use. The two agree for the paper's
l1 = l2 = 1 m, so the paper's scenario is unaffected.

Eq. (29) is evaluated in two directions, from one set of parameter products (`ArmCoefficients`):

- Inverse form, `make_dynamics_terms`: M(q) and n = V(q, dq) dq + G(q), for the nominal model
  of laws (13), (16) and for the NumPy views below (`mass_matrix`, `gravity_vector`,
  `forward_dynamics`, ...).
- Forward form, in the plant step (`integrator.make_plant_step`), the hot path: eq. (29) solved
  for ddq in closed form. With C = m2 l1 l2 c2, S = m2 l1 l2 s2, row 2 of eq. (29) and row 1
  minus row 2 read

      (m2 l2^2 + C) ddq1 + m2 l2^2 ddq2 = tau2 - S dq1^2 - m2 l2 g s12,
      ((m1 + m2) l1^2 + C) ddq1 + C ddq2 = tau1 - tau2 - (m1 + m2) l1 g s1 + S (dq1 + dq2)^2,

  (the subtraction cancels the s12 term), so with r_2 and r_d the two right-hand sides,

      ddq1 = (m2 l2^2 r_d - C r_2) / det,   ddq2 = (r_2 - (m2 l2^2 + C) ddq1) / (m2 l2^2),
      det = m2 l2^2 (m1 + m2) l1^2 - C^2 = m2 l1^2 l2^2 (m1 + m2 s2^2) > 0.

The two forms are the same equation solved two ways, as rigid-body libraries keep inverse and
forward dynamics (RNEA and ABA) apart for speed. The tests check the inverse form against
eq. (29) as printed, and that a plant step equals RK4 over `forward_dynamics` of the inverse
form.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

STANDARD_GRAVITY = 9.81
"""Gravity of the paper's scenario [m/s^2]."""

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ArmParameters:
    """Physical parameters of the two-link arm.

    Attributes:
        m1: Point mass at the end of link 1 [kg], > 0.
        m2: Point mass at the end of link 2 [kg], > 0.
        l1: Length of link 1 [m], > 0.
        l2: Length of link 2 [m], > 0.
        g: Gravitational acceleration [m/s^2], >= 0.

    """

    m1: float = 1.0
    m2: float = 1.0
    l1: float = 1.0
    l2: float = 1.0
    g: float = STANDARD_GRAVITY

    def __post_init__(self) -> None:
        for name in ('m1', 'm2', 'l1', 'l2'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'{name} must be finite and > 0, got {value!r}')
        if not (math.isfinite(self.g) and self.g >= 0.0):
            raise ValueError(f'g must be finite and >= 0, got {self.g!r}')

    def with_masses(self, m1: float, m2: float) -> ArmParameters:
        """Return a copy with new point masses [kg] (the paper's payload change at t = 6 s)."""
        return ArmParameters(m1=m1, m2=m2, l1=self.l1, l2=self.l2, g=self.g)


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

JointAccelerations = Callable[[float, float, float, float, float, float], tuple[float, float]]
"""accelerations(q1, q2, dq1, dq2, tau1, tau2) -> (ddq1, ddq2)."""


def make_dynamics_terms(params: ArmParameters) -> DynamicsTerms:
    """Build the inverse form of eq. (29) for fixed parameters.

    The returned function takes joint angles q1, q2 [rad] and velocities dq1, dq2 [rad/s] and
    returns the entries of the symmetric mass matrix M(q) (M11, M12, M22) [kg m^2] and the bias
    torques n = V(q, dq) dq + G(q) (n1, n2) [N m]. It works on Python floats, with the parameter
    products bound once, because the controller calls it every sample for laws (13) and (16).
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


def make_joint_accelerations(params: ArmParameters) -> JointAccelerations:
    """Build the forward dynamics ddq = M(q)^-1 (tau - V(q, dq) dq - G(q)) of eq. (29).

    The returned function takes q1, q2 [rad], dq1, dq2 [rad/s], tau1, tau2 [N m] and returns
    (ddq1, ddq2) [rad/s^2]. It solves the inverse form by cofactors; the plant step has its own
    closed-form solution fused into RK4 (module docstring), checked against this one.
    """
    dynamics_terms = make_dynamics_terms(params)

    def joint_accelerations(
        q1: float, q2: float, dq1: float, dq2: float, tau1: float, tau2: float,
    ) -> tuple[float, float]:
        m11, m12, m22, n1, n2 = dynamics_terms(q1, q2, dq1, dq2)
        r1 = tau1 - n1
        r2 = tau2 - n2
        # 2x2 inverse by cofactors; det = m2 l1^2 l2^2 (m1 + m2 sin^2 q2) > 0.
        inverse_det = 1.0 / (m11 * m22 - m12 * m12)
        return (m22 * r1 - m12 * r2) * inverse_det, (m11 * r2 - m12 * r1) * inverse_det

    return joint_accelerations


def _as_pair(values: ArrayLike, name: str) -> tuple[float, float]:
    array = np.asarray(values, dtype=np.float64)
    if array.shape != (2,):
        raise ValueError(f'{name} must have shape (2,), got {array.shape}')
    return float(array[0]), float(array[1])


def mass_matrix(q: ArrayLike, params: ArmParameters) -> FloatArray:
    """Mass matrix M(q) of eq. (29), shape (2, 2) [kg m^2]; symmetric positive definite."""
    q1, q2 = _as_pair(q, 'q')
    m11, m12, m22, _, _ = make_dynamics_terms(params)(q1, q2, 0.0, 0.0)
    return np.array([[m11, m12], [m12, m22]])


def gravity_vector(q: ArrayLike, params: ArmParameters) -> FloatArray:
    """Gravity torques G(q) of eq. (29), shape (2,) [N m]."""
    q1, q2 = _as_pair(q, 'q')
    _, _, _, g1, g2 = make_dynamics_terms(params)(q1, q2, 0.0, 0.0)
    return np.array([g1, g2])


def velocity_torques(q: ArrayLike, dq: ArrayLike, params: ArmParameters) -> FloatArray:
    """Centrifugal and Coriolis torques V(q, dq) dq of eq. (29), shape (2,) [N m]."""
    q1, q2 = _as_pair(q, 'q')
    dq1, dq2 = _as_pair(dq, 'dq')
    dynamics_terms = make_dynamics_terms(params)
    _, _, _, n1, n2 = dynamics_terms(q1, q2, dq1, dq2)
    _, _, _, g1, g2 = dynamics_terms(q1, q2, 0.0, 0.0)
    return np.array([n1 - g1, n2 - g2])


def coriolis_matrix(q: ArrayLike, dq: ArrayLike, params: ArmParameters) -> FloatArray:
    """Coriolis/centrifugal matrix V(q, dq) of eq. (1), shape (2, 2) [kg m^2/s].

    Of the matrices with V(q, dq) dq equal to eq. (29)'s velocity terms, this is the one from
    the Christoffel symbols, so dM/dt - 2 V is skew-symmetric (the passivity property):

        V = m2 l1 l2 s2 [[-dq2, -(dq1 + dq2)], [dq1, 0]].

    The nominal-model torque u_eq of eq. (14) uses it through f1, f2 of eq. (4).
    """
    _, q2 = _as_pair(q, 'q')
    dq1, dq2 = _as_pair(dq, 'dq')
    coupling_sin = params.m2 * params.l1 * params.l2 * math.sin(q2)
    return coupling_sin * np.array([[-dq2, -(dq1 + dq2)], [dq1, 0.0]])


def forward_dynamics(
    q: ArrayLike, dq: ArrayLike, tau: ArrayLike, params: ArmParameters,
) -> FloatArray:
    """Joint accelerations ddq [rad/s^2], shape (2,), of eq. (29) for torques tau [N m]."""
    q1, q2 = _as_pair(q, 'q')
    dq1, dq2 = _as_pair(dq, 'dq')
    tau1, tau2 = _as_pair(tau, 'tau')
    return np.array(make_joint_accelerations(params)(q1, q2, dq1, dq2, tau1, tau2))


def inverse_dynamics(
    q: ArrayLike, dq: ArrayLike, ddq: ArrayLike, params: ArmParameters,
) -> FloatArray:
    """Torques tau = M(q) ddq + V(q, dq) dq + G(q) [N m], shape (2,), of eq. (29)."""
    q1, q2 = _as_pair(q, 'q')
    dq1, dq2 = _as_pair(dq, 'dq')
    ddq1, ddq2 = _as_pair(ddq, 'ddq')
    m11, m12, m22, n1, n2 = make_dynamics_terms(params)(q1, q2, dq1, dq2)
    return np.array([m11 * ddq1 + m12 * ddq2 + n1, m12 * ddq1 + m22 * ddq2 + n2])


def mechanical_energy(q: ArrayLike, dq: ArrayLike, params: ArmParameters) -> float:
    """Kinetic plus potential energy [J], potential measured from the height of the base joint.

    Potential energy is -(m1 + m2) g l1 cos q1 - m2 g l2 cos(q1 + q2); its gradient is G(q).
    """
    q1, q2 = _as_pair(q, 'q')
    velocity = np.asarray(dq, dtype=np.float64)
    kinetic = 0.5 * float(velocity @ mass_matrix(q, params) @ velocity)
    potential = -params.g * (
        (params.m1 + params.m2) * params.l1 * math.cos(q1)
        + params.m2 * params.l2 * math.cos(q1 + q2))
    return kinetic + potential
