"""The batch simulator runs URDF arms: plant step, payload switch, closed loops, kernels.

`PinocchioModel.stack` gives a `UrdfBatchDynamics`, whose plant step must be the scalar step
of `PinocchioModel.make_plant_step` per scenario, whose `where` switches scenarios' models,
and through which `simulate_batch` runs the paper's arm from its URDF as the closed form runs
it (to 1e-9 rad) and as `simulate` runs the URDF arm. Both kernels are held to the same.
"""
from dataclasses import replace
import os
import subprocess
import sys

from dsmc_ros.core.batch import simulate_batch
from dsmc_ros.core.laws import ControllerGains, Law
from dsmc_ros.core.reference import SinusoidReference
from dsmc_ros.core.robot_model import (
    LinkMass, load_urdf_model, MassChange, PointPayload, RobotModelError, stack_models)
from dsmc_ros.core.scenario import ControllerConfig, PlantConfig
from dsmc_ros.core.simulation import simulate
from dsmc_ros.core.two_link_arm import ArmParameters
from dsmc_ros.core.urdf_batch import (
    compiled_kernels_available, KERNELS_VARIABLE, stack_pinocchio_models, urdf_batch_dynamics,
    UrdfBatchDynamics)
from dsmc_ros.params import load_scenario
from dsmc_ros.results.metrics import compute_metrics
from harness.paths import PAPER, PAPER_ARM_URDF, ROOT, UR5_URDF
from harness.random_arms import random_arm, random_changes, random_state
import numpy as np
import pytest

KERNELS = [False] + ([True] if compiled_kernels_available() else [])


@pytest.fixture(scope='module')
def paper_urdf():
    return load_urdf_model(PAPER_ARM_URDF)


@pytest.fixture(scope='module')
def ur5():
    return load_urdf_model(UR5_URDF)


@pytest.mark.parametrize('compiled', KERNELS)
@pytest.mark.parametrize('substeps', [1, 3])
def test_urdf_batch_plant_step_equals_the_scalar_plant_step(ur5, compiled, substeps):
    rng = np.random.default_rng(5)
    for model in (ur5, load_urdf_model(random_arm(11)), load_urdf_model(random_arm(12))):
        models = random_changes(model, rng, 6)
        n = model.joint_count
        q, dq, tau = random_state(rng, n, len(models))
        state = np.vstack((q, dq))
        batch = stack_pinocchio_models(models, compiled=compiled)
        step = batch.make_plant_step(1e-3, substeps)
        for _ in range(3):
            expected = np.array([each.make_plant_step(1e-3, substeps)(*state[:, s], *tau[:, s])
                                 for s, each in enumerate(models)]).T
            step(state, tau)
            np.testing.assert_allclose(state, expected, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize('compiled', KERNELS)
def test_where_switches_each_scenarios_model_at_its_payload_change(ur5, compiled):
    heavy = ur5.with_mass_change(MassChange(payloads=(PointPayload('tool0', 4.0, (0, 0, .1)),)))
    before = stack_pinocchio_models([ur5] * 4, compiled=compiled)
    after = stack_pinocchio_models([heavy] * 4, compiled=compiled)
    mask = np.array([True, False, False, True])
    mixed = before.where(mask, after)
    expected = stack_pinocchio_models([heavy, ur5, ur5, heavy], compiled=compiled)
    assert np.array_equal(mixed.inertias, expected.inertias)
    rng = np.random.default_rng(1)
    q, dq, tau = random_state(rng, 6, 4)
    state = np.vstack((q, dq))
    switched = state.copy()
    step = before.make_plant_step(1e-3)
    step.set_dynamics(mixed)
    step(switched, tau)
    expected_step = expected.make_plant_step(1e-3)
    expected_step(state, tau)
    assert np.array_equal(switched, state)


@pytest.mark.parametrize('compiled', KERNELS)
@pytest.mark.parametrize('law', list(Law))
def test_simulate_batch_runs_the_paper_arm_urdf_as_the_closed_form(paper_urdf, compiled, law,
                                                                   monkeypatch):
    """0.03 s of the paper's scenario, payloads per scenario from 0.015 s, nominal from URDF."""
    monkeypatch.setenv(KERNELS_VARIABLE, 'compiled' if compiled else 'numpy')
    plant, controller = load_scenario(PAPER)
    controller = replace(controller, gains=controller.gains.updated(law=law))
    masses = [(1.0, 1.0), (1.5, 1.25), (2.5, 0.4), (0.6, 2.0)]
    plants = [replace(plant, duration=0.03, mass_change_time=0.015, mass_change_m1=m1,
                      mass_change_m2=m2) for m1, m2 in masses]
    nominal = paper_urdf.with_mass_change(MassChange(links=(LinkMass('link2', 1.1),)))
    closed = simulate_batch(plants, [replace(controller, nominal=replace(
        controller.nominal, m2=1.1))] * len(plants), record=True)
    urdf = simulate_batch([replace(p, robot=paper_urdf) for p in plants],
                          [replace(controller, nominal=nominal)] * len(plants), record=True)
    for ours, theirs in zip(urdf.trajectories, closed.trajectories):
        assert len(ours.t) == 300
        assert np.abs(ours.q - theirs.q).max() <= 1e-9
        assert np.abs(ours.dq - theirs.dq).max() <= 1e-7
        assert np.abs(ours.tau - theirs.tau).max() <= 1e-6
    for name, values in urdf.metrics.items():
        np.testing.assert_allclose(values, closed.metrics[name], rtol=1e-7, atol=1e-12,
                                   err_msg=name)
    # and each scenario as simulate runs the URDF arm, one after another
    first = simulate(replace(plants[2], robot=paper_urdf),
                     replace(controller, nominal=nominal)).trajectory
    assert np.abs(urdf.trajectories[2].q - first.q).max() <= 1e-9


def ur5_scenario(robot, law, payload, change_time, duration=0.1):
    """Return the UR5 on sinusoids of all six joints, per-joint gains, a payload at tool0."""
    reference = SinusoidReference(offset=(0.0, -1.2, 1.2, -1.5, -1.57, 0.0), amplitude=(0.3,) * 6,
                                  frequency=(0.5, 0.4, 0.5, 0.6, 0.5, 0.7),
                                  phase=(0.0, 1.0, 2.0, 3.0, 4.0, 5.0))
    position, velocity, _ = reference.evaluate(0.0)
    plant = PlantConfig(
        joints=robot.joint_names, arm=ArmParameters(), sample_time=1e-3, substeps=1,
        initial_position=tuple(position.tolist()), initial_velocity=tuple(velocity.tolist()),
        duration=duration, mode='lockstep', command_timeout=1.0, mass_change_time=change_time,
        mass_change_m1=1.0, mass_change_m2=1.0, torque_limit=float('inf'), robot=robot,
        mass_change=MassChange(payloads=(PointPayload('tool0', payload, (0.0, 0.0, 0.05)),)))
    eta = (30.0, 60.0, 30.0, 4.0, 2.5, 0.25)
    gains = ControllerGains(law=law, eta_eq=eta, eta_sm=eta, epsilon=(0.01,) * 6,
                            lambdas=(-0.7,) * 6, torque_limit=robot.effort_limits)
    return plant, ControllerConfig(joints=robot.joint_names, gains=gains, sample_time=1e-3,
                                   reference=reference, nominal=robot, state_timeout=1.0)


@pytest.mark.parametrize('compiled', KERNELS)
@pytest.mark.parametrize('law', [Law.MODEL_FREE_DSMC, Law.DSMC])
def test_simulate_batch_runs_the_ur5_as_simulate_runs_it(ur5, law, compiled, monkeypatch):
    """Six joints, a payload per scenario from its own time: trajectory and metrics."""
    monkeypatch.setenv(KERNELS_VARIABLE, 'compiled' if compiled else 'numpy')
    batch = [ur5_scenario(ur5, law, payload, change) for payload, change in
             ((2.0, 0.05), (0.5, 0.02), (4.5, -1.0))]
    plants, controllers = zip(*batch)
    result = simulate_batch(plants, controllers, record=True)
    for index, (plant, controller) in enumerate(batch):
        expected = simulate(plant, controller).trajectory
        ours = result.trajectories[index]
        assert ours.q.shape == expected.q.shape == (100, 6)
        for column in ('q', 'dq', 'sigma', 'qd'):
            np.testing.assert_allclose(getattr(ours, column), getattr(expected, column),
                                       rtol=0, atol=1e-9, err_msg=column)
        np.testing.assert_allclose(ours.tau, expected.tau, rtol=0, atol=1e-6)
        scalar = compute_metrics(expected)['study_metrics']
        for name, value in result.scenario_metrics(index).items():
            if scalar[name] is None:
                assert not np.isfinite(value), name
            else:
                assert value == pytest.approx(scalar[name], rel=1e-7, abs=1e-12), name
    assert not result.metrics['diverged'].any()


def test_stack_models_of_urdf_arms_is_a_urdf_batch(paper_urdf):
    batch = stack_models([paper_urdf, paper_urdf.with_mass_change(
        MassChange(links=(LinkMass('link1', 2.0),)))])
    assert isinstance(batch, UrdfBatchDynamics)
    assert (batch.joint_count, batch.count) == (2, 2)
    assert batch.inertias[0, 0, 0] == 1.0 and batch.inertias[1, 0, 0] == 2.0


def test_the_numpy_kernels_run_without_numba():
    """With numba not importable the batch falls back to NumPy and gives the same numbers."""
    script = """
import sys
sys.modules['numba'] = None  # import numba raises ImportError
import numpy as np
from dsmc_ros.core.robot_model import load_urdf_model
from dsmc_ros.core.urdf_batch import compiled_kernels_available, stack_pinocchio_models
model = load_urdf_model(sys.argv[1])
batch = stack_pinocchio_models([model] * 3)
assert not compiled_kernels_available() and not batch.compiled
q = np.linspace(-1, 1, 18).reshape(6, 3)
ddq = batch.forward_dynamics(q, q, q)
assert np.allclose(ddq[:, 1], model.forward_dynamics(q[:, 1], q[:, 1], q[:, 1]), atol=1e-9)
print('numpy kernels')
"""
    result = subprocess.run([sys.executable, '-c', script, str(UR5_URDF)], cwd=ROOT,
                            env=dict(os.environ, PYTHONPATH=str(ROOT)), capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == 'numpy kernels'


def test_a_study_gets_its_batch_from_urdf_text_and_mass_changes(ur5):
    payload = MassChange(payloads=(PointPayload('tool0', 2.0, (0.0, 0.0, 0.1)),))
    heavier = MassChange(links=(LinkMass('forearm_link', 3.0),))
    batch = urdf_batch_dynamics(UR5_URDF.read_text(), [None, payload, [payload, heavier],
                                                       payload])
    expected = stack_pinocchio_models([ur5, ur5.with_mass_change(payload), ur5.with_mass_change(
        payload).with_mass_change(heavier), ur5.with_mass_change(payload)])
    assert np.array_equal(batch.inertias, expected.inertias)
    assert batch.count == 4 and batch.joint_count == 6
    with pytest.raises(RobotModelError, match='no link or frame'):
        urdf_batch_dynamics(UR5_URDF, [MassChange(payloads=(PointPayload('hand', 1.0),))])
