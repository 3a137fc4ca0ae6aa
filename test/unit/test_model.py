"""The closed form of eq. (29): structure, the paper's equation, energy, and the integrator."""
import math

from dsmc_ros.core.integrator import make_plant_step
from dsmc_ros.core.two_link_arm import ArmParameters, TwoLinkArm
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest


def mass_matrix(q, params):
    return TwoLinkArm(params).mass_matrix(q)


def coriolis_matrix(q, dq, params):
    return TwoLinkArm(params).coriolis_matrix(q, dq)


def gravity_vector(q, params):
    return TwoLinkArm(params).gravity_torques(q)


def forward_dynamics(q, dq, tau, params):
    return TwoLinkArm(params).forward_dynamics(q, dq, tau)


def inverse_dynamics(q, dq, ddq, params):
    return TwoLinkArm(params).inverse_dynamics(q, dq, ddq)


def mechanical_energy(q, dq, params):
    return TwoLinkArm(params).mechanical_energy(q, dq)


angles = st.floats(-2 * math.pi, 2 * math.pi)
rates = st.floats(-10.0, 10.0)
torques = st.floats(-100.0, 100.0)
positive = st.floats(0.1, 10.0)
arms = st.builds(ArmParameters, m1=positive, m2=positive, l1=positive, l2=positive,
                 g=st.floats(0.0, 20.0))
pairs = st.tuples


def paper_eq29(q, dq, ddq, p: ArmParameters) -> np.ndarray:
    """Eq. (29) as printed, except the tau2 gravity term uses l2 (README decision)."""
    q1, q2 = q
    dq1, dq2 = dq
    ddq1, ddq2 = ddq
    c2, s2 = math.cos(q2), math.sin(q2)
    s1, s12 = math.sin(q1), math.sin(q1 + q2)
    m1, m2, l1, l2, g = p.m1, p.m2, p.l1, p.l2, p.g
    tau1 = (m2 * l2 ** 2 * (ddq1 + ddq2) + m2 * l1 * l2 * c2 * (2 * ddq1 + ddq2)
            + (m1 + m2) * l1 ** 2 * ddq1 - m2 * l1 * l2 * s2 * dq2 ** 2
            - 2 * m2 * l1 * l2 * s2 * dq1 * dq2 + m2 * l2 * g * s12 + (m1 + m2) * l1 * g * s1)
    tau2 = (m2 * l2 ** 2 * (ddq1 + ddq2) + m2 * l1 * l2 * c2 * ddq1
            + m2 * l1 * l2 * s2 * dq1 ** 2 + m2 * l2 * g * s12)
    return np.array([tau1, tau2])


@given(arms, pairs(angles, angles))
def test_mass_matrix_symmetric_positive_definite(params, q):
    mass = mass_matrix(q, params)
    assert np.array_equal(mass, mass.T)
    assert np.all(np.linalg.eigvalsh(mass) > 0.0)


@given(arms, pairs(angles, angles), pairs(rates, rates))
def test_dm_dt_minus_2v_is_skew_symmetric(params, q, dq):
    h = 1e-6
    q, dq = np.array(q), np.array(dq)
    dm_dt = (mass_matrix(q + h * dq, params) - mass_matrix(q - h * dq, params)) / (2 * h)
    skew = dm_dt - 2.0 * coriolis_matrix(q, dq, params)
    scale = 1.0 + np.abs(dm_dt).max()
    assert np.allclose(skew, -skew.T, atol=1e-6 * scale)


@given(arms, pairs(angles, angles), pairs(rates, rates), pairs(rates, rates))
def test_model_reproduces_eq29(params, q, dq, ddq):
    mass, v, g = mass_matrix(q, params), coriolis_matrix(q, dq, params), gravity_vector(q, params)
    expected = paper_eq29(q, dq, ddq, params)
    from_matrices = mass @ np.array(ddq) + v @ np.array(dq) + g
    scale = 1.0 + np.abs(expected).max()
    assert np.allclose(from_matrices, expected, rtol=0, atol=1e-12 * scale)
    assert np.allclose(inverse_dynamics(q, dq, ddq, params), expected, rtol=0,
                       atol=1e-12 * scale)
    velocity_torques = TwoLinkArm(params).bias_forces(q, dq) - g
    assert np.allclose(velocity_torques, v @ np.array(dq), rtol=0, atol=1e-12 * scale)


@given(arms, pairs(angles, angles), pairs(rates, rates), pairs(torques, torques))
def test_forward_dynamics_inverts_inverse_dynamics(params, q, dq, tau):
    ddq = forward_dynamics(q, dq, tau, params)
    assert np.allclose(inverse_dynamics(q, dq, ddq, params), tau, rtol=0, atol=1e-8)


@given(arms, pairs(angles, angles), pairs(rates, rates), pairs(torques, torques),
       st.floats(1e-5, 1e-2))
def test_plant_step_is_rk4_over_the_inverse_form(params, q, dq, tau, sample_time):
    """The plant's closed-form ddq (forward form) agrees with solving M ddq = tau - n."""
    arm = TwoLinkArm(params)

    def derivative(state):
        return (state[2], state[3], *arm.forward_dynamics(state[:2], state[2:], tau).tolist())

    def shifted(state, slope, factor):
        return tuple(x + factor * k for x, k in zip(state, slope))

    state = (*q, *dq)
    k1 = derivative(state)
    k2 = derivative(shifted(state, k1, sample_time / 2))
    k3 = derivative(shifted(state, k2, sample_time / 2))
    k4 = derivative(shifted(state, k3, sample_time))
    expected = tuple(x + sample_time / 6 * (a + 2 * b + 2 * c + d)
                     for x, a, b, c, d in zip(state, k1, k2, k3, k4))
    got = make_plant_step(params, sample_time)(*q, *dq, *tau)
    # Both sides round differently; scale the tolerance by the size of one step's change.
    change = max(abs(k) for k in k1 + k4) * sample_time
    assert np.allclose(got, expected, rtol=1e-12, atol=1e-9 * change + 1e-15)


@given(pairs(angles, angles))
def test_gravity_is_gradient_of_potential_with_l2_in_tau2(q):
    # l1 != l2 tells the Lagrangian's m2 l2 g s12 apart from eq. (29)'s printed m2 l1 g s12.
    params = ArmParameters(m1=1.3, m2=0.7, l1=1.0, l2=0.6)
    h = 1e-6
    gradient = [
        (mechanical_energy(np.add(q, step), (0, 0), params)
         - mechanical_energy(np.subtract(q, step), (0, 0), params)) / (2 * h)
        for step in (np.array([h, 0.0]), np.array([0.0, h]))]
    assert np.allclose(gravity_vector(q, params), gradient, atol=1e-7)
    printed_tau2 = params.m2 * params.l1 * params.g * math.sin(q[0] + q[1])
    if abs(math.sin(q[0] + q[1])) > 0.1:
        assert abs(gravity_vector(q, params)[1] - printed_tau2) > 1e-3


def test_arm_hangs_still_at_the_origin():
    assert np.array_equal(gravity_vector((0.0, 0.0), ArmParameters()), [0.0, 0.0])
    assert np.array_equal(forward_dynamics((0, 0), (0, 0), (0, 0), ArmParameters()), [0, 0])


@pytest.mark.parametrize('gravity', [0.0, 9.81])
def test_unforced_arm_conserves_energy_under_rk4(gravity):
    """Drift bound: |E(t) - E(0)| <= 1e-9 |E(0)| over 2 s at Ts = 0.1 ms (20,000 RK4 steps)."""
    params = ArmParameters(m1=1.0, m2=1.25, l1=1.0, l2=0.8, g=gravity)
    step = make_plant_step(params, 1e-4)
    state = (1.0, 0.8, 2.0, -3.0)
    initial = mechanical_energy(state[:2], state[2:], params)
    worst = 0.0
    for k in range(20_000):
        state = step(*state, 0.0, 0.0)
        if k % 1000 == 0:
            worst = max(worst, abs(mechanical_energy(state[:2], state[2:], params) - initial))
    worst = max(worst, abs(mechanical_energy(state[:2], state[2:], params) - initial))
    assert worst <= 1e-9 * abs(initial)
    # and the arm really moved (so the bound is not met by standing still)
    assert abs(state[0] - 1.0) > 0.1


def test_rk4_is_fourth_order_with_substeps():
    params = ArmParameters()
    reference = make_plant_step(params, 0.02, substeps=64)(1.0, 0.8, 1.0, -1.0, 5.0, 1.0)
    errors = []
    for substeps in (1, 2, 4):
        state = make_plant_step(params, 0.02, substeps=substeps)(1.0, 0.8, 1.0, -1.0, 5.0, 1.0)
        errors.append(np.abs(np.subtract(state, reference)).max())
    # halving the step divides the error by about 2^5 = 32 locally (order 4 globally)
    assert errors[0] / errors[1] > 16.0
    assert errors[1] / errors[2] > 16.0


@pytest.mark.parametrize('bad', [
    {'m1': 0.0}, {'m2': -1.0}, {'l1': float('nan')}, {'l2': float('inf')}, {'g': -9.81}])
def test_invalid_parameters_raise(bad):
    with pytest.raises(ValueError):
        ArmParameters(**bad)


@settings(max_examples=25)
@given(st.floats(1e-6, 0.5), st.integers(1, 8))
def test_plant_step_validates_and_is_deterministic(sample_time, substeps):
    step = make_plant_step(ArmParameters(), sample_time, substeps)
    assert step(1.0, 0.8, 0.1, 0.0, 1.0, 2.0) == step(1.0, 0.8, 0.1, 0.0, 1.0, 2.0)


@pytest.mark.parametrize('sample_time, substeps', [(0.0, 1), (-1e-3, 1), (math.nan, 1),
                                                   (1e-3, 0)])
def test_plant_step_rejects_bad_arguments(sample_time, substeps):
    with pytest.raises(ValueError):
        make_plant_step(ArmParameters(), sample_time, substeps)
