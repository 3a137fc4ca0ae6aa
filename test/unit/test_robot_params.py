"""Params files for any robot: URDF sources, defaults from the URDF, per-joint values, payloads.

Each bad input is refused in one line naming the params file (and both values where two
disagree), by dsmc_sim before anything is simulated (exit 2), as the loader refuses it for
dsmc_bringup and the nodes (docs/exit-codes.md, docs/fault-tolerance.md).
"""
from __future__ import annotations

import math
from pathlib import Path

from dsmc_ros.cli.sim import main as sim_main
from dsmc_ros.core.robot_model import load_urdf_model, MassChange, PointPayload
from dsmc_ros.core.two_link_arm import TwoLinkArm
from dsmc_ros.interface import CONTROLLER_NODE, PLANT_NODE
from dsmc_ros.params import (
    check_node_arguments, ConfigError, controller_config, load_scenario, plant_config,
    robot_defaults, robot_description_text, SPECS, validate)
from dsmc_ros.params.robots import package_roots, resolve_robot_file
from harness.paths import PAPER, PAPER_ARM_URDF, ROOT, UR5_URDF
import numpy as np
import pytest

UR5 = 'robot_description_file: package://dsmc_ros/config/robots/ur5.urdf'
UR5_JOINTS = ('shoulder_pan_joint', 'shoulder_lift_joint', 'elbow_joint', 'wrist_1_joint',
              'wrist_2_joint', 'wrist_3_joint')
SIX = '[0.0, 0.0, 0.0, 0.0, 0.0, 0.0]'
REFERENCE = '\n'.join(f'    {name}: {SIX}' for name in (
    'reference_offset', 'reference_amplitude', 'reference_frequency', 'reference_phase'))
ROBOT_CONTROLLER = f'    nominal_model: robot_description\n{REFERENCE}\n'


def params(tmp_path: Path, plant: str, controller: str = ROBOT_CONTROLLER,
           name: str = 'robot.yaml') -> Path:
    """Write a params file with these plant and controller lines (indented by the caller)."""
    path = tmp_path / name
    path.write_text(f'dsmc_plant:\n  ros__parameters:\n{plant}\n'
                    f'dsmc_controller:\n  ros__parameters:\n{controller}\n')
    return path


def refused(path: Path, capsys: pytest.CaptureFixture[str], *parts: str) -> str:
    """Run dsmc_sim on `path`: exit 2, nothing written, one line naming the file and `parts`."""
    output = path.parent / 'out'
    assert sim_main(['--params', str(path), '--output', str(output), '--quiet']) == 2
    assert not output.exists()
    error = capsys.readouterr().err.strip()
    assert '\n' not in error and error.startswith(f'dsmc_sim: error: {path}'), error
    for part in parts:
        assert part in error, error
    return error


def test_per_joint_parameters_take_a_double_or_a_list_and_keep_their_default_type():
    eta = SPECS[CONTROLLER_NODE]['eta_sm']
    assert eta.per_joint and eta.kind == 'float' and eta.type_text() == 'double or double[n]'
    assert eta.check(30.0) is None and eta.check(30) is None
    assert eta.check([30.0, 20.0, 5.0]) is None
    assert 'at least one value' in eta.check([])
    assert 'must be 0 <= x' in eta.check([30.0, -1.0])
    assert 'a number (every joint) or a list' in eta.check('30')
    assert eta.check(True) is not None
    assert SPECS[CONTROLLER_NODE]['lambda'].kind == 'float_list'  # [-0.4, -0.4] as today
    assert 'must be -1 < x < 1' in SPECS[CONTROLLER_NODE]['lambda'].check(-1.0)
    assert validate(CONTROLLER_NODE, {'eta_sm': 30, 'epsilon': [1, 2]}) == {
        'eta_sm': 30.0, 'epsilon': [1.0, 2.0]}
    assert SPECS[PLANT_NODE]['locked_joints'].kind == 'str_list'  # an empty default
    assert SPECS[PLANT_NODE]['joints'].type_text() == 'string[n]'


def test_the_papers_files_give_the_papers_configuration():
    plant, controller = load_scenario(PAPER)
    assert plant.robot is None and isinstance(plant.model, TwoLinkArm)
    assert plant.torque_limit == (200.0, 200.0) and plant.mass_change is None
    assert plant.scheduled_change.describe() == 'link1 = 1.5 kg, link2 = 1.25 kg'
    gains = controller.gains
    assert gains.lambdas == (-0.4, -0.4) and gains.eta_sm == 27.5 and gains.is_pair
    assert gains.torque_limit == 150.0 and controller.nominal_model.joint_count == 2


def test_a_urdf_robot_takes_its_joints_limits_and_zeros_from_the_urdf(tmp_path):
    plant, controller = load_scenario(params(tmp_path, f'    {UR5}'))
    assert plant.joints == controller.joints == UR5_JOINTS
    assert plant.torque_limit == (150.0, 150.0, 150.0, 28.0, 28.0, 28.0)
    assert plant.initial_position == plant.initial_velocity == (0.0,) * 6
    assert plant.mass_change is None and plant.mass_change_sample is None  # nothing to change
    assert controller.nominal is plant.model  # the plant's URDF: the same model
    assert controller.gains.lambdas == (-0.4,) * 6
    assert controller.gains.torque_limit == plant.torque_limit
    assert robot_defaults(PLANT_NODE, {'robot_description_file': str(UR5_URDF)}) == {
        'joints': list(UR5_JOINTS), 'initial_position': [0.0] * 6,
        'initial_velocity': [0.0] * 6, 'torque_limit': [150.0, 150.0, 150.0, 28.0, 28.0, 28.0]}
    assert robot_defaults(PLANT_NODE, {}) == {} == robot_defaults(CONTROLLER_NODE, {})


def test_a_joint_without_an_effort_limit_gets_1e6_and_locked_joints_leave(tmp_path):
    plant, controller = load_scenario(params(
        tmp_path, f'    {UR5}\n    locked_joints: [wrist_3_joint, wrist_1_joint]\n'
        '    locked_positions: [0.5, -1.0]',
        ROBOT_CONTROLLER.replace(SIX, '[0.0, 0.0, 0.0, 0.0]')))
    assert plant.joints == controller.joints == UR5_JOINTS[:3] + UR5_JOINTS[4:5]
    assert plant.locked_joints == (('wrist_3_joint', 0.5), ('wrist_1_joint', -1.0))
    urdf = PAPER_ARM_URDF.read_text().replace('effort="200"', 'effort="0"')
    config = plant_config({'robot_description': urdf})
    assert config.torque_limit == (1e6, 1e6)


def test_per_joint_gains_and_a_whole_vector_reach_the_laws(tmp_path):
    controller = ROBOT_CONTROLLER + ('    eta_sm: [30.0, 60.0, 30.0, 4.0, 2.5, 0.25]\n'
                                     '    epsilon: 0.02\n    lambda: [-0.7, -0.7, -0.6, -0.5, '
                                     '-0.5, -0.5]\n    torque_limit: 20.0\n')
    _, config = load_scenario(params(tmp_path, f'    {UR5}', controller))
    assert config.gains.eta_sm == (30.0, 60.0, 30.0, 4.0, 2.5, 0.25)
    assert config.gains.eta_eq == 27.5 and config.gains.epsilon == 0.02
    assert config.gains.lambdas == (-0.7, -0.7, -0.6, -0.5, -0.5, -0.5)
    assert config.gains.torque_limit == 20.0


def test_the_general_payload_change_is_a_mass_change_of_any_robot(tmp_path):
    plant, _ = load_scenario(params(
        tmp_path, f'    {UR5}\n    payload_frame: tool0\n    payload_mass: 2.0\n'
        '    payload_offset: [0.0, 0.0, 0.05]\n    mass_change_links: [wrist_3_link]\n'
        '    mass_change_link_masses: [0.3]'))
    assert plant.scheduled_change == MassChange(
        links=(plant.scheduled_change.links[0],),
        payloads=(PointPayload('tool0', 2.0, (0.0, 0.0, 0.05)),))
    assert plant.scheduled_change.describe() == (
        'wrist_3_link = 0.3 kg, 2 kg at tool0 + (0, 0, 0.05) m')
    assert plant.mass_change_sample == round(6.0 / 1e-4)
    # the closed form takes it too: a payload at its tool adds to m2
    closed = plant_config({'payload_frame': 'tool', 'payload_mass': 0.5})
    assert closed.model.with_mass_change(closed.scheduled_change).params.m2 == 1.5
    # 0 kg is no payload, and no change of masses
    empty = plant_config({'payload_frame': 'tool', 'payload_mass': 0.0})
    assert empty.scheduled_change.empty
    assert plant.model.with_mass_change(MassChange()) is plant.model  # not rebuilt


def test_event_values_give_the_change_back():
    change = MassChange(links=(), payloads=(PointPayload('tool0', 2.0, (0.0, 0.1, 0.0)),))
    assert MassChange.from_values(change.to_values()) == change
    plant = plant_config({'mass_change_links': ['link1'], 'mass_change_link_masses': [3.0]})
    assert MassChange.from_values(plant.scheduled_change.to_values()) == plant.scheduled_change


def test_the_closed_form_publishes_a_urdf_of_the_same_arm():
    values = {'m1': 1.5, 'l2': 0.8, 'joints': ['a', 'b'], 'torque_limit': [100.0, 50.0]}
    text = robot_description_text(values)
    assert text == robot_description_text(dict(values))  # the same text for the same values
    model = load_urdf_model(text)
    closed = plant_config(values).model
    assert model.joint_names == ('a', 'b') and model.effort_limits == (100.0, 50.0)
    rng = np.random.default_rng(3)
    for _ in range(20):
        q, dq, tau = rng.normal(size=(3, 2))
        assert np.allclose(model.forward_dynamics(q, dq, tau),
                           closed.forward_dynamics(q, dq, tau), rtol=0, atol=1e-10)
    assert robot_description_text({'robot_description_file': str(UR5_URDF)}) == (
        UR5_URDF.read_text())


def test_package_urls_resolve_to_the_share_directory_then_the_source_tree(
        tmp_path, monkeypatch):
    url = 'package://dsmc_ros/config/robots/ur5.urdf'
    monkeypatch.delenv('AMENT_PREFIX_PATH', raising=False)
    assert resolve_robot_file(url) == ROOT / 'config' / 'robots' / 'ur5.urdf'
    # an ament install (colcon) that has the package: its share directory first
    prefix = tmp_path / 'install'
    (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages').mkdir(parents=True)
    (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'dsmc_ros').touch()
    installed = prefix / 'share' / 'dsmc_ros' / 'config' / 'robots' / 'ur5.urdf'
    installed.parent.mkdir(parents=True)
    installed.write_text(UR5_URDF.read_text())
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(prefix))
    assert package_roots('dsmc_ros')[0] == prefix / 'share' / 'dsmc_ros'
    assert resolve_robot_file(url) == installed
    assert resolve_robot_file('relative/arm.urdf') == Path('relative/arm.urdf')
    for bad in ('package://dsmc_ros/../../etc/passwd', 'package://', 'package://dsmc_ros'):
        with pytest.raises(ConfigError, match='without ..'):
            resolve_robot_file(bad)


def test_row_a_malformed_or_empty_urdf(tmp_path, capsys):
    bad = tmp_path / 'bad.urdf'
    bad.write_text('<robot name="x"><link name="a"></robot>')
    refused(params(tmp_path, f'    robot_description_file: {bad}'), capsys,
            f'robot_description_file {bad}', 'malformed URDF')
    empty = tmp_path / 'empty.urdf'
    empty.write_text('')
    refused(params(tmp_path, f'    robot_description_file: {empty}'), capsys,
            f'robot_description_file {empty}', 'the URDF is empty')
    refused(params(tmp_path, '    robot_description: "not xml"'), capsys,
            'robot_description: malformed URDF: it does not start with <')


def test_row_a_urdf_without_the_joints_the_params_file_names(tmp_path, capsys):
    refused(params(tmp_path, f'    {UR5}\n    joints: [joint1, joint2, joint3, joint4, joint5, '
                   'joint6]'), capsys, 'joints [joint1, joint2', "are not the URDF's moving "
            'joints [shoulder_pan_joint, shoulder_lift_joint')
    refused(params(tmp_path, f'    {UR5}', ROBOT_CONTROLLER + '    joints: [a, b, c, d, e, f]'),
            capsys, 'dsmc_controller: joints [a, b, c, d, e, f]', "nominal model's "
            '[shoulder_pan_joint')


def test_row_joint_counts_that_disagree(tmp_path, capsys):
    # the URDF (6) and the params file's vectors (2)
    refused(params(tmp_path, f'    {UR5}\n    initial_position: [1.0, 0.8]'), capsys,
            'initial_position needs 6 values (one per joint of the URDF), got 2')
    refused(params(tmp_path, f'    {UR5}', '    nominal_model: robot_description'), capsys,
            'reference_offset needs 6 values (one per joint of the nominal model), got 2')
    # the plant (6) and the controller (the closed form's 2)
    refused(params(tmp_path, f'    {UR5}', REFERENCE.replace(SIX, '[0.0, 0.0]')), capsys,
            'the joint counts differ: dsmc_plant has 6 (shoulder_pan_joint', 'dsmc_controller 2 '
            '(joint1, joint2)')
    # the plant (6) and a controller with a URDF of its own (2)
    refused(params(tmp_path, f'    {UR5}', '    nominal_model: robot_description\n'
                   f'    robot_description_file: {PAPER_ARM_URDF}\n'
                   + REFERENCE.replace(SIX, '[0.0, 0.0]')), capsys,
            'the joint counts differ: dsmc_plant has 6', 'dsmc_controller 2 (joint1, joint2)')
    refused(params(tmp_path, '    m1: 1.0', '    joints: [a, b, c]'), capsys,
            "nominal_model closed_form is the paper's two-link arm, and joints names 3")


def test_row_a_per_joint_vector_of_the_wrong_length(tmp_path, capsys):
    refused(params(tmp_path, f'    {UR5}', ROBOT_CONTROLLER + '    eta_sm: [30.0, 20.0, 5.0]'),
            capsys, 'eta_sm needs one value or 6 (one per joint), got 3')
    refused(params(tmp_path, f'    {UR5}\n    torque_limit: [1.0, 2.0]'), capsys,
            'torque_limit needs one value or 6 (one per joint), got 2')
    refused(params(tmp_path, '    torque_limit: [1.0, 2.0, 3.0]', '    lambda: [0.1, 0.2, 0.3]'),
            capsys, 'torque_limit needs one value or 2 (one per joint), got 3')
    refused(params(tmp_path, '    m1: 1.0', '    lambda: [0.1, 0.2, 0.3]'), capsys,
            'lambda needs one value or 2 (one per joint), got 3')


def test_row_a_payload_on_an_unknown_link(tmp_path, capsys):
    refused(params(tmp_path, f'    {UR5}\n    payload_frame: gripper\n    payload_mass: 1.0'),
            capsys, "payload change: payload at gripper: the URDF has no link or frame 'gripper'")
    refused(params(tmp_path, f'    {UR5}\n    mass_change_links: [forearm]\n'
                   '    mass_change_link_masses: [3.0]'), capsys,
            "link forearm: the URDF has no link 'forearm'")
    refused(params(tmp_path, f'    {UR5}\n    payload_frame: base_link\n    payload_mass: 1.0'),
            capsys, 'base_link is fixed to the base and does not move')
    refused(params(tmp_path, '    payload_frame: elbow\n    payload_mass: 1.0'), capsys,
            "payload at 'elbow'", 'the closed form of eq. (29) takes a payload at link2 or tool')
    refused(params(tmp_path, f'    {UR5}\n    mass_change_links: [forearm_link, wrist_1_link]\n'
                   '    mass_change_link_masses: [3.0]'), capsys,
            'mass_change_links has 2 link(s) and mass_change_link_masses 1 value(s)')


@pytest.mark.parametrize('change, words', [
    ('<mass value="nan"/>', ("mass 'nan' must be finite and >= 0",)),
    ('<mass value="-2.33"/>', ("mass '-2.33' must be finite and >= 0",)),
    ('<inertia ixx="-1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/>',
     ('the inertia is not positive semidefinite',)),
])
def test_row_nan_or_negative_masses_or_an_inertia_that_is_not_positive_definite(
        tmp_path, capsys, change, words):
    text = UR5_URDF.read_text()
    start = text.index('<link name="forearm_link">')
    tag = '<mass' if change.startswith('<mass') else '<inertia '
    first = text.index(tag, start)
    end = text.index('/>', first) + 2
    bad = tmp_path / 'ur5_bad.urdf'
    bad.write_text(text[:first] + change + text[end:])
    refused(params(tmp_path, f'    robot_description_file: {bad}'), capsys,
            f'robot_description_file {bad}', 'link forearm_link', *words)


def test_row_both_robot_description_and_robot_description_file(tmp_path, capsys):
    refused(params(tmp_path, f'    {UR5}\n    robot_description: "<robot name=\'x\'/>"'), capsys,
            'robot_description and robot_description_file are both set: give one of them')


def test_row_a_package_url_to_a_missing_file(tmp_path, capsys):
    refused(params(tmp_path, '    robot_description_file: package://dsmc_ros/config/robots/'
                   'ur10.urdf'), capsys, 'robot_description_file package://dsmc_ros/config/'
            'robots/ur10.urdf: no such file in package dsmc_ros (looked in')
    refused(params(tmp_path, f'    robot_description_file: {tmp_path}/none.urdf'), capsys,
            f'cannot read URDF file {tmp_path}/none.urdf: No such file or directory')


def test_row_the_paper_arms_parameters_in_a_urdf_robots_file(tmp_path, capsys):
    refused(params(tmp_path, f'    {UR5}\n    m1: 2.0\n    mass_change_m2: 3.0'), capsys,
            "dsmc_plant: m1, mass_change_m2 are the paper's closed-form arm's")
    refused(params(tmp_path, '    mass_change_m1: 2.0\n    payload_frame: tool\n'
                   '    payload_mass: 1.0', '    law: dsmc'), capsys,
            'mass_change_m1 and mass_change_links / payload_frame both set the payload change')
    refused(params(tmp_path, f'    {UR5}', ROBOT_CONTROLLER + '    nominal_m1: 2.0'), capsys,
            "nominal_m1 are the closed-form nominal model's")
    refused(params(tmp_path, '    m1: 1.0', f'    robot_description_file: {UR5_URDF}'), capsys,
            'robot_description(_file) is the URDF of nominal_model robot_description')
    refused(params(tmp_path, '    locked_joints: [joint1]\n    locked_positions: [0.0]'), capsys,
            'locked_joints needs a URDF')
    refused(params(tmp_path, f'    {UR5}\n    locked_joints: [elbow]\n    locked_positions: '
                   '[0.0]'), capsys, "cannot lock joint 'elbow'")


def test_the_nodes_refuse_a_robot_they_cannot_use_before_rclpy(tmp_path):
    path = params(tmp_path, f'    {UR5}\n    payload_frame: gripper\n    payload_mass: 1.0')
    for node in (PLANT_NODE, CONTROLLER_NODE):
        with pytest.raises(ConfigError, match=f'{path}: .*gripper'):
            check_node_arguments([node, '--ros-args', '--params-file', str(path)], node)
    plant_only = tmp_path / 'plant.yaml'
    plant_only.write_text(f'dsmc_plant:\n  ros__parameters:\n    {UR5}\n'
                          '    torque_limit: [1.0, 2.0]\n')
    with pytest.raises(ConfigError, match=f'{plant_only}: torque_limit needs one value or 6'):
        check_node_arguments([PLANT_NODE, '--ros-args', '--params-file', str(plant_only)],
                             PLANT_NODE)
    # a controller that takes its model from the plant's topic: nothing to build yet
    controller_only = tmp_path / 'controller.yaml'
    controller_only.write_text('dsmc_controller:\n  ros__parameters:\n'
                               '    nominal_model: robot_description\n')
    check_node_arguments([CONTROLLER_NODE, '--ros-args', '--params-file',
                          str(controller_only)], CONTROLLER_NODE)


def test_a_controller_waiting_for_the_plants_model_takes_a_stand_in():
    class StandIn:
        joint_names = UR5_JOINTS
        joint_count = 6
        effort_limits = (math.inf,) * 6

    values = {'nominal_model': 'robot_description', 'reference_offset': [0.0] * 6,
              'reference_amplitude': [0.0] * 6, 'reference_frequency': [0.0] * 6,
              'reference_phase': [0.0] * 6}
    config = controller_config(values, StandIn())
    assert config.joints == UR5_JOINTS and config.gains.torque_limit == (1e6,) * 6
    with pytest.raises(ConfigError, match='nominal_model robot_description needs a URDF'):
        controller_config(values)
    assert robot_defaults(CONTROLLER_NODE, values, StandIn())['lambda'] == [-0.4] * 6
