"""The offline simulator honours the delay model: u(k) = tau(k - d), held on a modelled miss."""
from dataclasses import replace

from dsmc_ros.core.delay import DelayModel
from dsmc_ros.core.simulation import ArmPlant, make_controller, simulate
from dsmc_ros.params import load_scenario
from harness.paths import PAPER, REALTIME
import numpy as np
import pytest


@pytest.fixture(scope='module')
def realtime_scenario():
    """Return realtime.yaml's scenario for 0.5 s without its command delay (the tests set one)."""
    plant, controller = load_scenario(REALTIME)
    return replace(plant, duration=0.5, delay=DelayModel()), controller


def reference_loop(plant_config, controller_config, model):
    """Run the delay model written out plainly: every answer kept, u(k) = tau(k - d) or held."""
    plant = ArmPlant(plant_config)
    controller = make_controller(controller_config)
    ts = plant_config.sample_time
    total = plant_config.sample_count
    qd, _, _ = controller_config.reference.evaluate(np.arange(-1, total + 1) * ts)
    q1, q2, dq1, dq2 = plant.state
    controller.start((q1, q2), (dq1, dq2), qd[0].tolist())
    misses = np.random.Generator(np.random.PCG64(model.seed)).random(total) \
        < model.miss_probability
    answers, applied, rows = [], (0.0, 0.0), []
    for k in range(total):
        if plant.mass_change_due:
            plant.set_masses(plant_config.mass_change_m1, plant_config.mass_change_m2)
        q1, q2, dq1, dq2 = plant.state
        tau1, tau2, _, _ = controller.update(q1, q2, *qd[k + 1], *qd[k + 2])
        answers.append((tau1, tau2))
        if k >= model.delay and not misses[k]:
            applied = answers[k - model.delay]
        rows.append((q1, q2, *applied))
        plant.advance(*applied)
    return np.array(rows)


@pytest.mark.parametrize('model', [
    DelayModel(delay=1), DelayModel(delay=3), DelayModel(miss_probability=0.2, seed=3),
    DelayModel(delay=2, miss_probability=0.05, seed=11)])
def test_simulate_applies_the_delayed_answers_bit_for_bit(realtime_scenario, model):
    plant, controller = realtime_scenario
    trajectory = simulate(replace(plant, delay=model), controller).trajectory
    expected = reference_loop(replace(plant, delay=model), controller, model)
    assert np.array_equal(np.column_stack((trajectory.q, trajectory.tau)), expected)


def test_no_delay_model_is_the_papers_loop(realtime_scenario):
    plant, controller = realtime_scenario
    ideal = simulate(plant, controller).trajectory
    expected = reference_loop(plant, controller, DelayModel())
    assert np.array_equal(np.column_stack((ideal.q, ideal.tau)), expected)


def test_a_one_sample_delay_holds_zero_torque_first_and_costs_tracking():
    plant, controller = load_scenario(PAPER)
    plant = replace(plant, duration=2.0)
    ideal = simulate(plant, controller).trajectory
    delayed = simulate(replace(plant, delay=DelayModel(delay=1)), controller).trajectory
    assert np.array_equal(delayed.tau[0], [0.0, 0.0])
    assert np.abs(delayed.error).max() > np.abs(ideal.error).max()
