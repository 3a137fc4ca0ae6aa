"""The one params format: ROS 2 params YAML, read by the offline tools like rcl reads it."""
import math

from dsmc_ros.core.delay import DelayModel
from dsmc_ros.core.laws import Law
from dsmc_ros.interface import CONTROLLER_NODE, PLANT_NODE
from dsmc_ros.params import (
    ConfigError, CONTROLLER_PARAMETERS, load_params_file, load_scenario, PLANT_PARAMETERS, SPECS,
    validate)
from harness.paths import CONFIG
import pytest


def test_paper_yaml_is_the_papers_scenario():
    plant, controller = load_scenario(CONFIG / 'paper.yaml')
    assert (plant.arm.l1, plant.arm.l2, plant.arm.m1, plant.arm.m2) == (1.0, 1.0, 1.0, 1.0)
    assert (plant.mass_change_time, plant.mass_change_m1, plant.mass_change_m2) == (6.0, 1.5,
                                                                                    1.25)
    assert plant.sample_time == 1e-4 and plant.sample_count == 120_000
    assert plant.initial_position == (1.0, 0.8)
    assert plant.initial_velocity == pytest.approx((0.2 * math.pi, 0.0), abs=1e-15)
    gains = controller.gains
    assert gains.law is Law.MODEL_FREE_DSMC
    assert gains.eta_eq + gains.eta_sm == 55.0 and gains.epsilon == 0.03
    # the paper gives no Lambda: the 120 s sweep of docs/paper-decisions.md chose it
    assert gains.lambdas == (-0.4, -0.4)
    assert plant.delay == DelayModel()  # the paper's loop: tau(k) held over [t_k, t_k+1)
    qd, dqd, _ = controller.reference.evaluate([0.0, 0.25])
    assert qd[0] == pytest.approx((1.0, 0.8))
    assert qd[1] == pytest.approx((1 + 0.2 * math.sin(math.pi * 0.25),
                                   1 - 0.2 * math.cos(math.pi * 0.25)))
    assert dqd[0] == pytest.approx(plant.initial_velocity)  # the arm starts on the reference


def test_realtime_yaml_has_its_own_sample_time_and_lambda():
    plant, controller = load_scenario(CONFIG / 'realtime.yaml')
    paper_plant, paper_controller = load_scenario(CONFIG / 'paper.yaml')
    assert plant.sample_time == 1e-3 and plant.mode == 'realtime'
    assert controller.gains.lambdas != paper_controller.gains.lambdas
    # chosen by the 120 s sweeps at Ts = 1 ms (docs/paper-decisions.md): the controller has
    # two periods to answer, and Lambda, epsilon keep the error bounded with delay 0 and 1
    assert plant.delay == DelayModel(delay=1)
    assert controller.gains.lambdas == (-0.7, -0.7) and controller.gains.epsilon == 0.01
    gains, paper_gains = controller.gains, paper_controller.gains
    assert (gains.law, gains.eta_eq, gains.eta_sm) == (paper_gains.law, paper_gains.eta_eq,
                                                       paper_gains.eta_sm)


def test_wildcard_and_namespaced_sections(tmp_path):
    params = tmp_path / 'p.yaml'
    params.write_text('/**:\n  ros__parameters:\n    sample_time: 0.001\n    joints: [a, b]\n'
                      '/**/dsmc_controller:\n  ros__parameters:\n    epsilon: 0.05\n')
    nodes = load_params_file(params)
    assert nodes[PLANT_NODE] == {'sample_time': 0.001, 'joints': ['a', 'b']}
    assert nodes[CONTROLLER_NODE]['epsilon'] == 0.05
    plant, controller = load_scenario(params)
    assert controller.gains.epsilon == 0.05 and plant.joints == ('a', 'b')

    # rclpy applies /arm/dsmc_controller only to a node in namespace /arm; dsmc_sim and
    # dsmc_bringup run the nodes in the root namespace, so that section would be ignored.
    params.write_text('/arm/dsmc_controller:\n  ros__parameters:\n    epsilon: 0.05\n')
    assert load_params_file(params)[CONTROLLER_NODE] == {}
    with pytest.raises(ConfigError, match=r"p.yaml:2: section '/arm/dsmc_controller' applies "
                       'to none of the nodes /dsmc_plant, /dsmc_controller, /dsmc_recorder'):
        load_scenario(params)


@pytest.mark.parametrize('text, reason', [
    ('dsmc_plant:\n  ros__parameters:\n    sample_time: 0.001\n', 'sample_time differs'),
    ('dsmc_controller:\n  ros__parameters:\n    lambda: [1.0, 0.0]\n', 'lambda'),
    ('dsmc_controller:\n  ros__parameters:\n    epsilon: .nan\n', 'finite'),
    ('dsmc_controller:\n  ros__parameters:\n    eta_sm: fast\n', 'number'),
    ('dsmc_controller:\n  ros__parameters:\n    law: pid\n', 'law'),
    ('dsmc_plant:\n  ros__parameters:\n    m1: -1.0\n', 'm1'),
    ('dsmc_plant:\n  ros__parameters:\n    no_such: 1\n', 'no_such'),
    ('dsmc_plant: 3\n', 'ros__parameters'),
    ('[1, 2', 'malformed YAML'),
    ('dsmc_plnt:\n  ros__parameters:\n    m1: 1.0\n', "did you mean 'dsmc_plant'"),
    ('dsmc_recorder:\n  ros__parameters:\n    storage: zip\n', 'storage must be one of'),
])
def test_bad_params_files_give_clear_errors(tmp_path, text, reason):
    params = tmp_path / 'bad.yaml'
    params.write_text(text)
    with pytest.raises(ConfigError, match=reason):
        load_scenario(params)


def test_every_parameter_has_description_and_a_valid_default():
    for node, specs in ((PLANT_NODE, PLANT_PARAMETERS), (CONTROLLER_NODE, CONTROLLER_PARAMETERS)):
        for spec in specs:
            assert spec.description and spec.check(spec.default) is None, spec.name
        assert validate(node, {s.name: s.default for s in specs})
    assert SPECS[CONTROLLER_NODE]['epsilon'].check(0.0) is not None
    assert SPECS[CONTROLLER_NODE]['lambda'].check([0.5, -1.0]) is not None
    assert SPECS[CONTROLLER_NODE]['eta_sm'].check(True) is not None
    assert SPECS[PLANT_NODE]['substeps'].check(1.5) is not None
    assert SPECS[PLANT_NODE]['joints'].check(['a', 'a']) is not None
    assert validate(CONTROLLER_NODE, {'eta_sm': 3})['eta_sm'] == 3.0
