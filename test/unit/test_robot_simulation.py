"""The simulator for any robot model: a UR5 closed loop, its payload, delays, the plant.

Also: the closed form's batch form beside its scalar form, the generic batch RK4 over any
`BatchDynamics`, and that the paper's path never imports pinocchio.
"""
import math
import subprocess
import sys

from dsmc_ros.core.batch_step import BatchRK4Step
from dsmc_ros.core.delay import DelayModel
from dsmc_ros.core.laws import ControllerGains, Law
from dsmc_ros.core.reference import SinusoidReference
from dsmc_ros.core.robot_model import (
    BatchDynamics, load_urdf_model, MassChange, PointPayload, RobotModel, RobotModelError)
from dsmc_ros.core.scenario import ControllerConfig, PlantConfig
from dsmc_ros.core.simulation import ArmPlant, simulate
from dsmc_ros.core.two_link_arm import ArmParameters, TwoLinkArm
from harness.paths import ROOT, UR5_URDF
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

REFERENCE = SinusoidReference(offset=(0.0, -1.2, 1.2, -1.5, -1.57, 0.0), amplitude=(0.3,) * 6,
                              frequency=(0.5, 0.4, 0.5, 0.6, 0.5, 0.7),
                              phase=(0.0, 1.0, 2.0, 3.0, 4.0, 5.0))
ETA = (30.0, 60.0, 30.0, 4.0, 2.5, 0.25)


@pytest.fixture(scope='module')
def ur5():
    return load_urdf_model(UR5_URDF)


def ur5_scenario(robot, law=Law.MODEL_FREE_DSMC, duration=1.0, change_time=0.5,
                 delay=DelayModel()):
    """Return a UR5 scenario at Ts = 1 ms: all six joints on sinusoids, 2 kg at tool0."""
    position, velocity, _ = REFERENCE.evaluate(0.0)
    plant = PlantConfig(
        joints=robot.joint_names, arm=ArmParameters(), sample_time=1e-3, substeps=1,
        initial_position=tuple(position.tolist()), initial_velocity=tuple(velocity.tolist()),
        duration=duration, mode='lockstep', command_timeout=1.0, mass_change_time=change_time,
        mass_change_m1=1.0, mass_change_m2=1.0, torque_limit=math.inf, delay=delay,
        robot=robot, mass_change=MassChange(payloads=(PointPayload('tool0', 2.0),)))
    gains = ControllerGains(law=law, eta_eq=ETA, eta_sm=ETA, epsilon=(0.01,) * 6,
                            lambdas=(-0.7,) * 6, torque_limit=robot.effort_limits)
    return plant, ControllerConfig(joints=robot.joint_names, gains=gains, sample_time=1e-3,
                                   reference=REFERENCE, nominal=robot, state_timeout=1.0)


@pytest.mark.parametrize('law', [Law.MODEL_FREE_DSMC, Law.DSMC])
def test_the_ur5_closed_loop_tracks_all_six_joints_through_a_payload(ur5, law):
    plant, controller = ur5_scenario(ur5, law)
    result = simulate(plant, controller)
    trajectory = result.trajectory
    assert trajectory.q.shape == trajectory.tau.shape == trajectory.sigma.shape == (1000, 6)
    assert trajectory.joints == ur5.joint_names
    assert [e.description for e in trajectory.events] == ['as loaded', '2 kg at tool0']
    assert trajectory.events[1].time == 0.5 and trajectory.mass_change_time == 0.5
    assert np.abs(trajectory.error).max() < 0.05
    assert np.all(np.abs(trajectory.tau) <= np.array(ur5.effort_limits))
    assert result.final_arm is None and result.final_model.changes[-1].describe() == \
        '2 kg at tool0'


def test_computed_torque_with_the_exact_ur5_tracks_until_the_payload(ur5):
    plant, controller = ur5_scenario(ur5, Law.COMPUTED_TORQUE, duration=0.6)
    trajectory = simulate(plant, controller).trajectory
    before = trajectory.t < 0.5
    # 4.5e-5 rad measured: the discrete model (3) of u_eq against the RK4 plant at Ts = 1 ms
    assert np.abs(trajectory.error[before]).max() < 2e-4
    # then the nominal model lacks the 2 kg, and the wrists lag (0.037 rad measured at 0.6 s)
    assert np.abs(trajectory.error[~before]).max() > 1e-2


def test_a_delayed_ur5_loop_holds_zero_torque_first(ur5):
    plant, controller = ur5_scenario(ur5, duration=0.05, delay=DelayModel(delay=2))
    delayed = simulate(plant, controller).trajectory
    assert np.all(delayed.tau[:2] == 0.0) and np.any(delayed.tau[2] != 0.0)


def test_the_plant_steps_a_urdf_arm_and_changes_its_payload(ur5):
    plant_config, controller = ur5_scenario(ur5, duration=0.01)
    trajectory = simulate(plant_config, controller).trajectory
    plant = ArmPlant(plant_config)
    assert plant.arm is None
    for k in range(5):
        assert plant.state == tuple(trajectory.q[k]) + tuple(trajectory.dq[k])
        plant.advance(*trajectory.tau[k])
    before = plant.model
    plant.change_mass(MassChange(payloads=(PointPayload('tool0', 1.0),)))
    assert plant.model is not before and before.changes == ()
    with pytest.raises(RobotModelError, match='link1'):
        plant.set_masses(1.5, 1.25)  # the paper's m1, m2: the UR5 has no link1
    assert plant.model.changes[-1].payloads[0].mass == 1.0  # unchanged by the refusal
    with pytest.raises(ValueError, match='6 joints'):
        ArmPlant(PlantConfig(**{**plant_config.__dict__, 'initial_position': (0.0, 0.0)}))
    renamed = ('j1', *ur5.joint_names[1:])
    with pytest.raises(ValueError, match='not its model'):  # joints go by name
        ArmPlant(PlantConfig(**{**plant_config.__dict__, 'joints': renamed}))


def test_joint_counts_must_agree_between_plant_controller_and_reference(ur5):
    plant, controller = ur5_scenario(ur5, duration=0.01)
    two = SinusoidReference()
    with pytest.raises(ValueError, match='6 joints'):
        simulate(plant, ControllerConfig(**{**controller.__dict__, 'reference': two}))


arms = st.builds(ArmParameters, m1=st.floats(0.2, 5.0), m2=st.floats(0.2, 5.0),
                 l1=st.floats(0.3, 2.0), l2=st.floats(0.3, 2.0), g=st.floats(0.0, 12.0))
columns = st.tuples(*[st.floats(-3.0, 3.0)] * 6)


@settings(max_examples=40, deadline=None)
@given(arm=st.lists(arms, min_size=1, max_size=4), data=st.data())
def test_the_closed_forms_batch_dynamics_equal_its_scalar_form(arm, data):
    values = np.array([data.draw(columns) for _ in arm]).T
    q, dq, other = values[0:2], values[2:4], values[4:6]
    batch = TwoLinkArm.stack([TwoLinkArm(a) for a in arm])
    inverse = batch.inverse_dynamics(q, dq, other)
    forward = batch.forward_dynamics(q, dq, other)
    for i, a in enumerate(arm):
        scalar = TwoLinkArm(a)
        assert inverse[:, i].tolist() == scalar.inverse_dynamics(q[:, i], dq[:, i],
                                                                 other[:, i]).tolist()
        assert forward[:, i].tolist() == scalar.forward_dynamics(q[:, i], dq[:, i],
                                                                 other[:, i]).tolist()
    mask = np.arange(len(arm)) % 2 == 0
    mixed = batch.where(mask, TwoLinkArm.stack([TwoLinkArm(ArmParameters())] * len(arm)))
    assert np.array_equal(mixed.coefficients[:, ~mask], batch.coefficients[:, ~mask])


@settings(max_examples=30, deadline=None)
@given(arm=st.lists(arms, min_size=1, max_size=4), data=st.data(), substeps=st.integers(1, 2))
def test_the_generic_batch_rk4_equals_the_fused_closed_form_step(arm, data, substeps):
    values = np.array([data.draw(columns) for _ in arm]).T
    state, torque = values[0:4].copy(), 10.0 * values[4:6]
    batch = TwoLinkArm.stack([TwoLinkArm(a) for a in arm])
    fused = state.copy()
    batch.make_plant_step(1e-3, substeps)(fused, torque)
    generic = state.copy()
    BatchRK4Step(batch, 1e-3, substeps)(generic, torque)
    np.testing.assert_allclose(generic, fused, rtol=1e-12, atol=1e-12)


def test_both_models_implement_the_interface(ur5):
    for model in (TwoLinkArm(ArmParameters()), ur5):
        assert isinstance(model, RobotModel)
        assert isinstance(type(model).stack([model]) if model is not ur5 else
                          TwoLinkArm.stack([TwoLinkArm(ArmParameters())]), BatchDynamics)


def test_the_papers_path_does_not_import_pinocchio():
    code = ('import sys\n'
            'import dsmc_ros.core.simulation, dsmc_ros.core.batch, dsmc_ros.cli.sim\n'
            'import dsmc_ros.params, dsmc_ros.studies.runner\n'
            'from dsmc_ros.core.simulation import simulate\n'
            'from dsmc_ros.params import load_scenario\n'
            'simulate(*load_scenario("config/paper.yaml"), duration=0.01)\n'
            'assert "pinocchio" not in sys.modules, "pinocchio was imported"\n'
            'from dsmc_ros.core.robot_model import load_urdf_model\n'
            'load_urdf_model("config/robots/ur5.urdf")\n'
            'assert "pinocchio" in sys.modules\n')
    result = subprocess.run([sys.executable, '-c', code], cwd=ROOT, capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0, result.stderr
