"""The paper's laws for n joints: the general path, per-joint gains, any robot model.

The two-joint fast path (`ControllerGains.is_pair`) and the n-joint path give the same numbers
bit for bit, so the paper's scalar case is unchanged; per-joint eta and epsilon enter eq.
(17)/(28) as docs/paper-decisions.md decides; u_eq of eq. (14) is one inverse-dynamics call
of any nominal model (the UR5 under pinocchio here).
"""
from dataclasses import replace
import math

from dsmc_ros.core.batch import simulate_batch
from dsmc_ros.core.laws import (
    characteristic_model_step, ControllerGains, DiscreteSlidingModeController, equivalent_control,
    Law, phi, sliding_surface, switching_torque)
from dsmc_ros.core.robot_model import load_urdf_model
from dsmc_ros.core.simulation import simulate
from dsmc_ros.core.two_link_arm import ArmParameters
from dsmc_ros.params import load_scenario
from harness.paths import PAPER, UR5_URDF
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

TS = 1e-4
small = st.floats(-0.3, 0.3)


@pytest.fixture(scope='module')
def ur5():
    return load_urdf_model(UR5_URDF)


def per_joint(gains: ControllerGains) -> ControllerGains:
    """Return the same gains written one value per joint (which selects the n-joint path)."""
    return gains.updated(eta_eq=(gains.eta_eq,) * 2, eta_sm=(gains.eta_sm,) * 2,
                         epsilon=(gains.epsilon,) * 2, torque_limit=(gains.torque_limit,) * 2)


@settings(max_examples=80, deadline=None)
@given(law=st.sampled_from(list(Law)),
       states=st.lists(st.tuples(*[small] * 6), min_size=1, max_size=4),
       eta=st.tuples(st.floats(0.0, 60.0), st.floats(0.0, 60.0)), epsilon=st.floats(1e-3, 0.3),
       lambdas=st.tuples(st.floats(-0.99, 0.99), st.floats(-0.99, 0.99)),
       limit=st.sampled_from([math.inf, 5.0, 40.0]))
def test_the_n_joint_path_equals_the_two_joint_fast_path_bit_for_bit(
        law, states, eta, epsilon, lambdas, limit):
    gains = ControllerGains(law=law, eta_eq=eta[0], eta_sm=eta[1], epsilon=epsilon,
                            lambdas=lambdas, torque_limit=limit)
    nominal = ArmParameters(m1=1.2, m2=0.8)
    pair = DiscreteSlidingModeController(gains, nominal, TS)
    general = DiscreteSlidingModeController(per_joint(gains), nominal, TS)
    assert pair.update.__name__ == '_update_pair' and general.update.__name__ == '_update_joints'
    for controller in (pair, general):
        controller.start((1.0, 0.8), (0.3, -0.2), (0.99, 0.81))
    for offsets in states:
        values = [base + offset for base, offset in zip((1.0, 0.8, 1.0, 0.8, 1.0, 0.8),
                                                        offsets)]
        assert pair.update(*values) == general.update(*values)
        assert pair.previous_error == general.previous_error


def test_the_papers_run_is_the_same_on_the_n_joint_path():
    plant, controller = load_scenario(PAPER)
    plant = replace(plant, duration=1.0, mass_change_time=0.5)
    for law in Law:
        scalar = replace(controller, gains=controller.gains.updated(law=law))
        vector = replace(scalar, gains=per_joint(scalar.gains))
        first = simulate(plant, scalar).trajectory
        second = simulate(plant, vector).trajectory
        assert np.array_equal(first.as_columns(), second.as_columns()), law
    batch = simulate_batch([replace(plant, duration=0.2)] * 2,
                           [scalar, vector], record=True)
    assert np.array_equal(batch.trajectories[0].as_columns(), batch.trajectories[1].as_columns())


def test_sigma_phi_and_the_norm_run_over_all_joints():
    sigma = sliding_surface((0.1, -0.2, 0.3, 0.0, 0.1, -0.1), (0.2,) * 6, (0.5,) * 6)
    assert sigma == pytest.approx((0.2, -0.1, 0.4, 0.1, 0.2, 0.0))
    norm = math.sqrt(sum(s * s for s in sigma))
    torque = switching_torque(sigma, (10.0,) * 6, (0.01,) * 6)
    assert math.sqrt(sum(t * t for t in torque)) == pytest.approx(phi(norm) * 10.0)


@given(sigma=st.tuples(*[st.floats(-0.5, 0.5)] * 3),
       eta=st.tuples(*[st.floats(0.0, 50.0)] * 3),
       epsilon=st.tuples(*[st.floats(1e-3, 0.5)] * 3))
def test_per_joint_eta_and_epsilon_enter_eq17_per_joint(sigma, eta, epsilon):
    norm = math.sqrt(sum(s * s for s in sigma))
    torque = switching_torque(sigma, eta, epsilon)
    for s, e, w, u in zip(sigma, eta, epsilon, torque):
        assert u == pytest.approx(-phi(norm) * e * s / max(norm, w), rel=1e-12, abs=1e-300)
        assert u * s <= 0.0  # each joint's torque opposes its sigma
    # equal per-joint values are the paper's law exactly
    scalar = switching_torque(sigma, (eta[0],) * 3, (epsilon[0],) * 3)
    direction = [s / norm if norm > epsilon[0] else s / epsilon[0] for s in sigma]
    assert scalar == pytest.approx([-phi(norm) * eta[0] * d for d in direction], rel=1e-12,
                                   abs=1e-300)


@given(epsilon=st.tuples(st.floats(0.01, 0.5), st.floats(0.01, 0.5)),
       direction=st.floats(0.0, 2 * math.pi))
def test_per_joint_layers_keep_the_law_continuous(epsilon, direction):
    for edge in epsilon:  # crossing either joint's layer edge
        def at(radius):
            return switching_torque((radius * math.cos(direction), radius * math.sin(direction)),
                                    (20.0, 5.0), epsilon)
        inside, outside = at(edge * (1 - 1e-9)), at(edge * (1 + 1e-9))
        assert all(abs(a - b) <= 1e-6 for a, b in zip(inside, outside))


@settings(max_examples=30, deadline=None)
@given(q=st.tuples(*[st.floats(-2.0, 2.0)] * 6), error=st.tuples(*[small] * 6),
       previous_error=st.tuples(*[small] * 6), lam=st.floats(-0.9, 0.9),
       rate=st.tuples(*[st.floats(-1e-3, 1e-3)] * 6))
def test_u_eq_holds_sigma_on_the_discrete_model_of_the_ur5(ur5, q, error, previous_error, lam,
                                                           rate):
    """Corrected eq. (15) for n = 6: u_eq of a pinocchio nominal keeps sigma(k+1) = sigma(k)."""
    ts = 1e-3
    lambdas = (lam,) * 6
    previous_q = tuple(a - b for a, b in zip(q, rate))
    next_reference = tuple(a - e + 1e-4 for a, e in zip(q, error))
    tau = equivalent_control(q, previous_q, error, previous_error, next_reference, lambdas,
                             ur5.make_inverse_dynamics(), ts)
    next_q = characteristic_model_step(q, previous_q, tau, ur5, ts)
    next_error = [a - b for a, b in zip(next_q, next_reference)]
    assert sliding_surface(next_error, error, lambdas) == pytest.approx(
        sliding_surface(error, previous_error, lambdas), abs=1e-7)


def test_gains_must_fit_the_joint_count(ur5):
    with pytest.raises(ValueError, match='6 values'):
        DiscreteSlidingModeController(ControllerGains(lambdas=(0.1,) * 3), ur5, 1e-3)
    controller = DiscreteSlidingModeController(ControllerGains(lambdas=-0.5), ur5, 1e-3)
    old = controller.gains
    with pytest.raises(ValueError):
        controller.gains = ControllerGains(eta_sm=(1.0, 2.0), lambdas=(0.1, 0.2))
    assert controller.gains is old
    with pytest.raises(ValueError, match='2 joints'):
        controller.set_nominal(ArmParameters())
    with pytest.raises(ValueError, match='18 values'):
        controller.start((0.0,) * 6, (0.0,) * 6, (0.0,) * 6) or controller.update(0.0, 0.0)


def test_scalar_gains_mean_every_joint_and_limits_clip_per_joint(ur5):
    limits = ur5.effort_limits
    one = DiscreteSlidingModeController(
        ControllerGains(eta_eq=500.0, eta_sm=500.0, epsilon=0.001, lambdas=-0.5,
                        torque_limit=limits), ur5, 1e-3)
    many = DiscreteSlidingModeController(
        ControllerGains(eta_eq=(500.0,) * 6, eta_sm=(500.0,) * 6, epsilon=(0.001,) * 6,
                        lambdas=(-0.5,) * 6, torque_limit=limits), ur5, 1e-3)
    q = (0.5, -1.0, 1.0, -1.5, 0.0, 0.2)
    reference = (0.0, -1.5, 1.5, -1.0, 0.5, -0.2)
    for controller in (one, many):
        controller.start(q, (0.0,) * 6, reference)
    answer = one.update(*q, *reference, *reference)
    assert answer == many.update(*q, *reference, *reference)
    assert tuple(abs(t) for t in answer[:6]) == limits  # far outside the layer: clipped
    # a NaN reaches every joint through ||sigma|| and the clip never turns it into a torque
    nan = one.update(math.nan, *q[1:], *reference, *reference)
    assert all(math.isnan(t) for t in nan[:6])
