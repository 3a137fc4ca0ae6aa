"""Batch rigid-body dynamics equal pinocchio's and the closed form, kernel for kernel.

`UrdfBatchDynamics` (PinocchioModel.stack) computes ABA, RNEA and CRBA over N scenarios at
once, each scenario with its own payloads and link masses. Held equal here, to 1e-9
(|batch - pinocchio| <= 1e-9 (1 + |pinocchio|)), to pinocchio's `aba`, `rnea`,
`nonLinearEffects` and `crba` at random states for random chains and trees of 1 to 7
revolute, continuous and prismatic joints (aligned and oblique axes, fixed joints merged,
joints listed out of pinocchio's order) and for the shipped UR5 and paper arm with random
payloads; the paper's arm also equal to the closed form of eq. (29). Both kernels (NumPy, and
the compiled ones where numba imports) are checked, and held equal to each other.
"""
import math

from dsmc_ros.core.rbd_chain import axis_turn, chain_from_pinocchio
from dsmc_ros.core.robot_model import LinkMass, load_urdf_model, MassChange, RobotModelError
from dsmc_ros.core.two_link_arm import ArmParameters, TwoLinkArm
from dsmc_ros.core.urdf_batch import compiled_kernels_available, stack_pinocchio_models
from harness.paths import PAPER_ARM_URDF, UR5_URDF
from harness.random_arms import random_arm, random_changes, random_state
from hypothesis import given, settings, strategies as st
import numpy as np
import pinocchio as pin
import pytest

TOLERANCE = 1e-9
KERNELS = [False] + ([True] if compiled_kernels_available() else [])
"""compiled=False (NumPy) always, compiled=True where numba imports."""


def assert_close(batch, expected, what=''):
    np.testing.assert_allclose(batch, expected, rtol=TOLERANCE, atol=TOLERANCE, err_msg=what)


def check_against_pinocchio(models, rng, compiled):
    """Hold every kernel of the stacked models equal to pinocchio's algorithms."""
    batch = stack_pinocchio_models(models, compiled=compiled)
    n, count = models[0].joint_count, len(models)
    q, dq, tau = random_state(rng, n, count)
    ddq = batch.forward_dynamics(q, dq, tau)
    torque = batch.inverse_dynamics(q, dq, ddq)
    bias = batch.bias_forces(q, dq)
    mass = batch.mass_matrix(q)
    assert ddq.shape == torque.shape == bias.shape == (n, count)
    assert mass.shape == (n, n, count)
    for s, model in enumerate(models):
        # PinocchioModel's methods are pin.aba, pin.rnea, pin.nonLinearEffects, pin.crba
        assert_close(ddq[:, s], model.forward_dynamics(q[:, s], dq[:, s], tau[:, s]), 'aba')
        assert_close(torque[:, s], model.inverse_dynamics(q[:, s], dq[:, s], ddq[:, s]),
                     'rnea')
        assert_close(bias[:, s], model.bias_forces(q[:, s], dq[:, s]), 'nonLinearEffects')
        assert_close(mass[:, :, s], model.mass_matrix(q[:, s]), 'crba')
    assert_close(torque, tau, 'rnea(aba(tau))')


@pytest.mark.parametrize('compiled', KERNELS)
@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_batch_rbd_equals_pinocchio_for_random_arms(seed, compiled):
    rng = np.random.default_rng(seed)
    model = load_urdf_model(random_arm(seed))
    check_against_pinocchio(random_changes(model, rng, int(rng.integers(1, 6))), rng, compiled)


@pytest.mark.parametrize('compiled', KERNELS)
@pytest.mark.parametrize('path', [UR5_URDF, PAPER_ARM_URDF], ids=['ur5', 'paper_arm'])
def test_batch_rbd_equals_pinocchio_for_the_shipped_robots_with_payloads(path, compiled):
    rng = np.random.default_rng(19)
    model = load_urdf_model(path)
    for _ in range(5):
        check_against_pinocchio(random_changes(model, rng, 8), rng, compiled)


def test_batch_rbd_equals_pinocchio_called_directly():
    """The same check written with pin's own calls on the pinocchio models (no wrapper)."""
    rng = np.random.default_rng(7)
    for seed in range(12):
        model = load_urdf_model(random_arm(seed))
        models = random_changes(model, rng, 4)
        batch = stack_pinocchio_models(models)
        n = model.joint_count
        q, dq, tau = random_state(rng, n, len(models))
        ddq = batch.forward_dynamics(q, dq, tau)
        bias = batch.bias_forces(q, dq)
        mass = batch.mass_matrix(q)
        names = model.joint_names
        for s, each in enumerate(models):
            pinned = each.pinocchio_model
            data = pinned.createData()
            index = [pinned.joints[pinned.getJointId(name)].idx_v for name in names]
            config = pin.neutral(pinned)
            velocity, torque = np.zeros(n), np.zeros(n)
            for i, name in enumerate(names):
                joint = pinned.joints[pinned.getJointId(name)]
                if joint.nq == 2:
                    config[joint.idx_q:joint.idx_q + 2] = math.cos(q[i, s]), math.sin(q[i, s])
                else:
                    config[joint.idx_q] = q[i, s]
                velocity[index[i]], torque[index[i]] = dq[i, s], tau[i, s]
            assert_close(ddq[:, s], pin.aba(pinned, data, config, velocity, torque)[index])
            assert_close(bias[:, s], pin.nonLinearEffects(pinned, data, config, velocity)[index])
            full = pin.crba(pinned, data, config)
            full = np.triu(full) + np.triu(full, 1).T
            assert_close(mass[:, :, s], full[np.ix_(index, index)])


@pytest.mark.parametrize('compiled', KERNELS)
def test_paper_arm_batch_rbd_equals_the_closed_form(compiled):
    rng = np.random.default_rng(29)
    urdf = load_urdf_model(PAPER_ARM_URDF)
    masses = rng.uniform(0.2, 5.0, (12, 2))
    models = [urdf.with_mass_change(MassChange(links=(LinkMass('link1', m1),
                                                      LinkMass('link2', m2))))
              for m1, m2 in masses]
    batch = stack_pinocchio_models(models, compiled=compiled)
    closed = TwoLinkArm.stack([TwoLinkArm(ArmParameters(m1=m1, m2=m2)) for m1, m2 in masses])
    for _ in range(10):
        q, dq, tau = random_state(rng, 2, len(models))
        assert_close(batch.forward_dynamics(q, dq, tau), closed.forward_dynamics(q, dq, tau))
        assert_close(batch.inverse_dynamics(q, dq, tau), closed.inverse_dynamics(q, dq, tau))


def test_joint_axes_are_turned_onto_z():
    rng = np.random.default_rng(3)
    for axis in list(np.eye(3)) + list(-np.eye(3)) + list(rng.normal(size=(20, 3))):
        axis = axis / np.linalg.norm(axis)
        turn = axis_turn(axis)
        np.testing.assert_allclose(turn @ [0.0, 0.0, 1.0], axis, atol=1e-15)
        np.testing.assert_allclose(turn.T @ turn, np.eye(3), atol=1e-15)
        assert np.linalg.det(turn) == pytest.approx(1.0, abs=1e-15)
    ur5 = chain_from_pinocchio(load_urdf_model(UR5_URDF).pinocchio_model)
    assert ur5.names[0] == 'shoulder_pan_joint' and ur5.joint_count == 6
    assert np.array_equal(ur5.axes, np.broadcast_to(np.eye(3), (6, 3, 3)))  # z already


def test_a_batch_refuses_arms_of_other_structures():
    ur5, paper = load_urdf_model(UR5_URDF), load_urdf_model(PAPER_ARM_URDF)
    with pytest.raises(RobotModelError, match='one joint list'):
        stack_pinocchio_models([ur5, paper])
    longer = load_urdf_model(PAPER_ARM_URDF.read_text().replace('xyz="0 0 -1" rpy',
                                                                'xyz="0 0 -1.5" rpy'))
    with pytest.raises(RobotModelError, match='one structure'):
        stack_pinocchio_models([paper, longer])
    with pytest.raises(RobotModelError, match='URDF arms'):
        stack_pinocchio_models([paper, TwoLinkArm(ArmParameters())])
    batch = stack_pinocchio_models([paper, paper])
    with pytest.raises(RobotModelError, match='own structure'):
        batch.where(np.array([True, False]), stack_pinocchio_models([longer, longer]))
    with pytest.raises(RobotModelError, match='own structure'):
        batch.where(np.array([True, False]), TwoLinkArm.stack([TwoLinkArm(ArmParameters())] * 2))
    with pytest.raises(ValueError, match=r'q must have shape \(2, 2\)'):
        batch.forward_dynamics(np.zeros((2, 3)), np.zeros((2, 2)), np.zeros((2, 2)))


@pytest.mark.skipif(not compiled_kernels_available(), reason='numba cannot be imported')
def test_compiled_kernels_equal_the_numpy_kernels_over_many_lanes():
    """150 scenarios: two full groups of lanes and a padded one; the UR5 and a random tree."""
    rng = np.random.default_rng(31)
    for model in (load_urdf_model(UR5_URDF), load_urdf_model(random_arm(4))):
        models = random_changes(model, rng, 150)
        numpy_batch = stack_pinocchio_models(models, compiled=False)
        compiled_batch = stack_pinocchio_models(models, compiled=True)
        q, dq, tau = random_state(rng, model.joint_count, len(models))
        for name, args in (('forward_dynamics', (q, dq, tau)), ('inverse_dynamics', (q, dq, tau)),
                           ('bias_forces', (q, dq)), ('mass_matrix', (q,))):
            expected = getattr(numpy_batch, name)(*args)
            assert_close(getattr(compiled_batch, name)(*args), expected, name)
        state, expected = np.vstack((q, dq)), np.vstack((q, dq))
        compiled_batch.make_plant_step(1e-3, 2)(state, tau)
        numpy_batch.make_plant_step(1e-3, 2)(expected, tau)
        assert_close(state, expected, 'plant step')


@pytest.mark.parametrize('compiled', KERNELS)
def test_a_non_finite_scenario_stays_non_finite_and_leaves_its_neighbours_alone(compiled):
    """Propagate NaN and inf (the batch simulator flags such a scenario as diverged)."""
    rng = np.random.default_rng(41)
    models = random_changes(load_urdf_model(UR5_URDF), rng, 70)
    batch = stack_pinocchio_models(models, compiled=compiled)
    q, dq, tau = random_state(rng, 6, len(models))
    clean = batch.forward_dynamics(q, dq, tau)
    q[2, 5], dq[0, 66], tau[4, 30] = np.nan, np.inf, -np.inf
    state = np.vstack((q, dq))
    with np.errstate(all='ignore'):  # as simulate_batch runs them
        dirty = batch.forward_dynamics(q, dq, tau)
        batch.make_plant_step(1e-3)(state, tau)
    bad = [5, 30, 66]
    assert not np.isfinite(dirty[:, bad]).all(axis=0).any()
    good = np.setdiff1d(np.arange(len(models)), bad)
    assert np.array_equal(dirty[:, good], clean[:, good])
    assert not np.isfinite(state[:, bad]).all(axis=0).any()
    assert np.isfinite(state[:, good]).all()
