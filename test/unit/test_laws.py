"""Control laws (8), (10), (13), (14), (16), (17), (28) and the reading of eq. (15)."""
import math

from dsmc_ros.core.laws import (
    characteristic_model_step, ControllerGains, DiscreteSlidingModeController, equivalent_control,
    Law, phi, sliding_surface, switching_torque)
from dsmc_ros.core.two_link_arm import ArmParameters, TwoLinkArm
from hypothesis import given, strategies as st
import pytest

small = st.floats(-0.3, 0.3)
angle = st.floats(-2.0, 2.0)
lambdas = st.floats(-0.99, 0.99)
TS = 1e-4


def nominal_inverse(params):
    """Return the closed form's inverse dynamics on floats, u_eq's nominal model."""
    return TwoLinkArm(params).make_inverse_dynamics()


def test_sliding_surface_and_phi_formulas():
    assert sliding_surface((0.1, -0.2), (0.3, 0.4), (0.5, -0.25)) == pytest.approx((0.25, -0.3))
    assert phi(0.0) == 1.0
    assert phi(2.0) == 7.0


@given(st.floats(0.001, 1.0), st.floats(0.0, 100.0), st.floats(0.0, 2 * math.pi))
def test_boundary_layer_law_is_continuous_at_epsilon(epsilon, gain, direction):
    unit = (math.cos(direction), math.sin(direction))
    gains, widths = (gain, gain), (epsilon, epsilon)
    inside = switching_torque([epsilon * (1 - 1e-9) * u for u in unit], gains, widths)
    on = switching_torque([epsilon * u for u in unit], gains, widths)
    outside = switching_torque([epsilon * (1 + 1e-9) * u for u in unit], gains, widths)
    scale = 1e-6 * (1.0 + gain)
    assert all(abs(a - b) <= scale for a, b in zip(inside, on))
    assert all(abs(a - b) <= scale for a, b in zip(outside, on))


@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(0.01, 100.0),
       st.floats(0.001, 0.5))
def test_switching_law_opposes_sigma_with_the_papers_magnitude(s1, s2, gain, epsilon):
    u1, u2 = switching_torque((s1, s2), (gain, gain), (epsilon, epsilon))
    norm = math.hypot(s1, s2)
    assert u1 * s1 + u2 * s2 <= 0.0  # eq. (25): sigma . u_sm = -phi eta ||sigma|| <= 0
    expected = phi(norm) * gain * (1.0 if norm > epsilon else norm / epsilon)
    assert math.hypot(u1, u2) == pytest.approx(expected, rel=1e-12, abs=1e-300)


@given(st.tuples(angle, angle), st.tuples(small, small), st.tuples(small, small),
       st.tuples(small, small), st.tuples(lambdas, lambdas), st.floats(-0.01, 0.01),
       st.floats(-0.01, 0.01))
def test_u_eq_on_the_discrete_model_keeps_sigma_constant(
        q, error, previous_error, step, lams, dq1, dq2):
    """Eq. (15) intends sigma(k+1) = sigma(k); its printed sign is wrong (README)."""
    params = ArmParameters(m1=1.2, m2=0.9)
    previous_q = (q[0] - dq1, q[1] - dq2)
    next_reference = (q[0] - error[0] + step[0] * 0.01, q[1] - error[1] + step[1] * 0.01)
    tau = equivalent_control(q, previous_q, error, previous_error, next_reference, lams,
                             nominal_inverse(params), TS)
    next_q = characteristic_model_step(q, previous_q, tau, params, TS)
    next_error = (next_q[0] - next_reference[0], next_q[1] - next_reference[1])
    sigma = sliding_surface(error, previous_error, lams)
    next_sigma = sliding_surface(next_error, error, lams)
    assert next_sigma == pytest.approx(sigma, abs=1e-7)
    # The corrected (15): e(k+1) - (1 - Lambda) e(k) - Lambda e(k-1) = 0 ...
    for i in range(2):
        residual = next_error[i] - (1 - lams[i]) * error[i] - lams[i] * previous_error[i]
        assert residual == pytest.approx(0.0, abs=1e-7)


def test_printed_eq15_sign_does_not_hold():
    params = ArmParameters()
    q, previous_q = (1.0, 0.8), (0.999, 0.8)
    error, previous_error, lams = (0.05, -0.02), (0.04, -0.01), (0.5, 0.5)
    next_reference = (1.001, 0.8)
    tau = equivalent_control(q, previous_q, error, previous_error, next_reference, lams,
                             nominal_inverse(params), TS)
    next_q = characteristic_model_step(q, previous_q, tau, params, TS)
    next_error = next_q[0] - next_reference[0]
    printed = next_error + (1 - lams[0]) * error[0] + lams[0] * previous_error[0]
    assert abs(printed) > 0.01


def test_equivalent_control_equals_eq14_with_f1_f2_of_eq4():
    """The cancellation-free form equals eq. (14) written with f1, f2 of eq. (4)."""
    import numpy as np
    params = ArmParameters(m1=1.1, m2=0.8, l1=0.9, l2=1.1)
    arm = TwoLinkArm(params)
    ts = 1e-3
    q, previous_q = np.array([1.0, 0.7]), np.array([0.998, 0.701])
    error, previous_error = np.array([0.02, -0.01]), np.array([0.018, -0.012])
    next_reference = np.array([0.985, 0.712])
    lam = np.diag([0.4, -0.3])
    dq_hat = (q - previous_q) / ts
    mass, v = arm.mass_matrix(q), arm.coriolis_matrix(q, dq_hat)
    f1 = -2.0 / ts ** 2 * mass + v / ts
    f2 = mass / ts ** 2 - v / ts
    expected = (mass / ts ** 2 @ (next_reference + (np.eye(2) - lam) @ error
                                  + lam @ previous_error)
                + f1 @ q + f2 @ previous_q + arm.gravity_torques(q))
    got = equivalent_control(tuple(q), tuple(previous_q), tuple(error), tuple(previous_error),
                             tuple(next_reference), (0.4, -0.3), nominal_inverse(params), ts)
    assert np.allclose(got, expected, rtol=1e-9, atol=1e-6)


def make_controller(**gains):
    controller = DiscreteSlidingModeController(ControllerGains(**gains), ArmParameters(), TS)
    controller.start((1.0, 0.8), (0.0, 0.0), (1.0, 0.8))
    return controller


def test_model_free_law_uses_eta_sum_and_depends_on_nothing_else():
    a = make_controller(eta_eq=10.0, eta_sm=45.0)
    b = make_controller(eta_eq=45.0, eta_sm=10.0)
    assert a.update(1.01, 0.79, 1.0, 0.8, 1.0, 0.8) == b.update(1.01, 0.79, 1.0, 0.8, 1.0, 0.8)
    c = make_controller(law=Law.MODEL_FREE_DSMC)
    c.set_nominal(ArmParameters(m1=5.0))
    d = make_controller(law=Law.MODEL_FREE_DSMC)
    assert c.update(1.01, 0.79, 1.0, 0.8, 2.0, 0.3) == d.update(1.01, 0.79, 1.0, 0.8, 1.0, 0.8)


def test_dsmc_is_computed_torque_plus_switching():
    ct = make_controller(law=Law.COMPUTED_TORQUE)
    dsmc = make_controller(law=Law.DSMC, eta_sm=20.0, epsilon=0.05)
    tau_ct = ct.update(1.01, 0.79, 1.0, 0.8, 1.0001, 0.8)
    tau_dsmc = dsmc.update(1.01, 0.79, 1.0, 0.8, 1.0001, 0.8)
    u1, u2 = switching_torque(tau_ct[2:], (20.0, 20.0), (0.05, 0.05))
    assert tau_dsmc[0] == pytest.approx(tau_ct[0] + u1, rel=1e-12)
    assert tau_dsmc[1] == pytest.approx(tau_ct[1] + u2, rel=1e-12)


def test_controller_history_and_torque_limit():
    controller = make_controller(torque_limit=5.0, epsilon=0.001)
    tau1, tau2, sigma1, sigma2 = controller.update(1.5, 0.3, 1.0, 0.8, 1.0, 0.8)
    assert abs(tau1) == 5.0 and abs(tau2) == 5.0
    assert controller.previous_error == (0.5, pytest.approx(-0.5))
    assert controller.previous_q == (1.5, 0.3)
    # e(k-1) from start(): q(k-1) = q - Ts dq, e(k-1) = q(k-1) - qd(k-1)
    fresh = DiscreteSlidingModeController(ControllerGains(), ArmParameters(), TS)
    with pytest.raises(RuntimeError):
        fresh.update(1.0, 0.8, 1.0, 0.8, 1.0, 0.8)
    fresh.start((1.0, 0.8), (2.0, -1.0), (0.9, 0.85))
    assert fresh.previous_q == pytest.approx((1.0 - 2e-4, 0.8 + 1e-4))
    assert fresh.previous_error == pytest.approx((0.1 - 2e-4, -0.05 + 1e-4))


@pytest.mark.parametrize('bad', [
    {'epsilon': 0.0}, {'epsilon': -1.0}, {'eta_eq': -1.0}, {'eta_sm': math.nan},
    {'lambdas': (1.0, 0.0)}, {'lambdas': (0.0, -1.0)}, {'lambdas': ()},
    {'lambdas': (0.1, 0.2, 0.3), 'eta_sm': (1.0, 2.0)}, {'epsilon': (0.01, -0.01)},
    {'torque_limit': (5.0, math.nan)},
    {'torque_limit': 0.0}, {'law': 'pid'}, {'epsilon': math.inf}])
def test_invalid_gains_raise(bad):
    with pytest.raises(ValueError):
        ControllerGains(**bad)


def test_torque_limit_never_turns_a_nan_into_a_torque():
    controller = make_controller(torque_limit=5.0)
    tau1, tau2, _, _ = controller.update(math.nan, 0.8, 1.0, 0.8, 1.0, 0.8)
    assert math.isnan(tau1) and math.isnan(tau2)
