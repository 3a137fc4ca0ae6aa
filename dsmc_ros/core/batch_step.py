"""Batch forms of the loop's equations: each one elementwise over N scenarios, shape (2, N).

Each function is its scalar form of `dsmc_ros.core.laws`, `model` or `integrator` in the same
order of floating-point operations (test/unit/test_batch.py holds them equal at random states):

- `batch_sliding_surface`: sigma of eq. (8);
- `batch_switching_torque`: the boundary-layer switching law of eqs. (17), (27), (28);
- `batch_dynamics_terms`: the inverse form of eq. (29), `model.make_dynamics_terms`;
- `batch_equivalent_control`: the nominal torque u_eq of eq. (14);
- `BatchPlantStep`: `integrator.make_plant_step`, RK4 over one sample with the torque held.
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def batch_sliding_surface(error: FloatArray, previous_error: FloatArray,
                          lambdas: FloatArray) -> FloatArray:
    """Eq. (8) over a batch: sigma(k) = e(k) + Lambda e(k-1) [rad], shape (2, N).

    Args:
        error: e(k) [rad], shape (2, N).
        previous_error: e(k-1) [rad], shape (2, N).
        lambdas: Diagonal of Lambda per scenario, shape (2, N).

    """
    return error + lambdas * previous_error


def batch_switching_torque(sigma: FloatArray, gain: FloatArray,
                           epsilon: FloatArray) -> FloatArray:
    """Boundary-layer switching law of eqs. (17), (27), (28) over a batch [N m], shape (2, N).

    `laws.switching_torque` elementwise: u = -phi(k) gain sigma / max(||sigma||, epsilon),
    phi(k) = 1 + ||sigma|| + ||sigma||^2 of eq. (10).

    Args:
        sigma: sigma(k) [rad], shape (2, N).
        gain: eta per scenario [N m], shape (N,).
        epsilon: Boundary-layer width per scenario [rad], shape (N,).

    """
    squared = sigma * sigma
    norm = np.sqrt(squared[0] + squared[1])
    phi = 1.0 + norm + norm * norm
    return (-phi * gain / np.maximum(norm, epsilon)) * sigma


def batch_dynamics_terms(coefficients: FloatArray, q: FloatArray,
                         dq: FloatArray) -> tuple[FloatArray, ...]:
    """Evaluate the inverse form of eq. (29) over a batch: `model.make_dynamics_terms`.

    Args:
        coefficients: `model.arm_coefficients` per scenario, shape (5, N).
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


def batch_equivalent_control(
    q: FloatArray, previous_q: FloatArray, error: FloatArray, previous_error: FloatArray,
    next_reference: FloatArray, lambdas: FloatArray, nominal: FloatArray, sample_time: float,
) -> FloatArray:
    """Eq. (14) over a batch: u_eq(k) [N m], shape (2, N); `laws.equivalent_control` elementwise.

    Args:
        q: q(k) [rad], shape (2, N).
        previous_q: q(k-1) [rad], shape (2, N).
        error: e(k) [rad], shape (2, N).
        previous_error: e(k-1) [rad], shape (2, N).
        next_reference: qd(k+1) [rad], shape (2, N) or (2, 1).
        lambdas: Diagonal of Lambda per scenario, shape (2, N).
        nominal: `arm_coefficients` of each nominal model, shape (5, N).
        sample_time: Ts [s].

    """
    velocity = (q - previous_q) / sample_time
    m11, m12, m22, n1, n2 = batch_dynamics_terms(nominal, q, velocity)
    inverse_ts2 = 1.0 / (sample_time * sample_time)
    target = (next_reference + (1.0 - lambdas) * error + lambdas * previous_error
              - 2.0 * q + previous_q) * inverse_ts2
    return np.stack((m11 * target[0] + m12 * target[1] + n1,
                     m12 * target[0] + m22 * target[1] + n2))


class BatchPlantStep:
    """The plant step of `integrator.make_plant_step` over N scenarios, in place.

    Classical RK4 over one sample (or `substeps` steps of Ts / substeps) with the torque held,
    eq. (29) solved for ddq in closed form at each stage (the forward form of dsmc_ros.model),
    in the scalar step's order of operations. Work arrays are allocated once.

    Args:
        coefficients: `model.arm_coefficients` per scenario, shape (5, N).
        sample_time: Ts [s], > 0.
        substeps: RK4 steps per sample, >= 1.

    """

    def __init__(self, coefficients: FloatArray, sample_time: float, substeps: int = 1) -> None:
        if not (math.isfinite(sample_time) and sample_time > 0.0):
            raise ValueError(f'sample_time must be finite and > 0, got {sample_time!r}')
        if substeps < 1:
            raise ValueError(f'substeps must be >= 1, got {substeps!r}')
        h = sample_time / substeps
        # (distance from the step's start to the next stage point, weight of this stage)
        self._tableau = ((0.5 * h, h / 6.0), (0.5 * h, h / 3.0), (h, h / 3.0), (0.0, h / 6.0))
        self.substeps = substeps
        count = np.asarray(coefficients).shape[1]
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
        self.set_coefficients(coefficients)

    def set_coefficients(self, coefficients: FloatArray) -> None:
        """Use new arm parameters per scenario (the payload change), shape (5, N)."""
        (self._inertia_distal, self._coupling, inertia_proximal, self._gravity_proximal,
         self._gravity_distal) = np.array(coefficients, dtype=np.float64)
        self._determinant_at_c2_zero = self._inertia_distal * inertia_proximal
        self._inverse_inertia_distal = 1.0 / self._inertia_distal

    def __call__(self, state: FloatArray, torque: FloatArray) -> None:
        """Advance `state` (rows q1, q2, dq1, dq2, shape (4, N)) by one sample, in place.

        Args:
            state: (q1, q2, dq1, dq2) at t_k [rad, rad/s]; becomes the state at t_k+1.
            torque: (tau1, tau2) held over the sample [N m], shape (2, N).

        """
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
            # Eq. (29) solved for ddq at the stage point (forward form, dsmc_ros.model).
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
