"""Bad URDFs, locks and mass changes are refused in one line naming the joint, link or frame.

Each refusal is a RobotModelError (a ValueError) whose message is one line, and the model a
change was asked of stays as it was.
"""
import math

from dsmc_ros.core.robot_model import (
    LinkMass, load_urdf_model, MassChange, PointPayload, RobotModelError, stack_models)
from dsmc_ros.core.two_link_arm import ArmParameters, TwoLinkArm
from harness.paths import PAPER_ARM_URDF, UR5_URDF
import numpy as np
import pytest

INERTIAL = """<inertial><origin xyz="0 0 -1"/><mass value="1"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>"""


def arm(joint='type="revolute"', extra='', link=INERTIAL, limit=None) -> str:
    """Return a one-joint arm with parts replaced."""
    limit = ('<limit lower="-3" upper="3" effort="10" velocity="1"/>' if limit is None
             else limit)
    return f"""<robot name="bad"><link name="base"/>
        <joint name="shoulder" {joint}><parent link="base"/><child link="upper"/>
          <axis xyz="0 1 0"/>{limit}{extra}</joint>
        <link name="upper">{link}</link></robot>"""


def refused(urdf, *names, **kwargs) -> str:
    """Load, expect a refusal; return its message after checking it is one line with names."""
    with pytest.raises(RobotModelError) as caught:
        load_urdf_model(urdf, **kwargs)
    message = str(caught.value)
    assert '\n' not in message and message
    for name in names:
        assert name in message, message
    return message


def test_a_good_one_joint_arm_loads():
    model = load_urdf_model(arm())
    assert model.joint_names == ('shoulder',) and model.effort_limits == (10.0,)


@pytest.mark.parametrize('urdf, names', [
    ('', ('empty',)),
    ('   \n', ('empty',)),
    ('<robot name="x"><link name="a"></robot>', ('malformed',)),
    ('<robt/>', ('<robt>',)),
    ('<robot name="x"/>', ('no <link>',)),
    (arm(joint='type="floating"'), ('shoulder', 'floating')),
    (arm(joint='type="planar"'), ('shoulder', 'planar')),
    (arm(joint='type="spherical"'), ('shoulder', 'spherical')),
    (arm(extra='<mimic joint="elbow" multiplier="1"/>'), ('shoulder', 'mimic')),
    (arm(link=''), ('shoulder', 'upper', '<inertial>')),
    (arm(link=INERTIAL.replace('value="1"', 'value="nan"')), ('upper', 'mass')),
    (arm(link=INERTIAL.replace('value="1"', 'value="-2"')), ('upper', 'mass')),
    (arm(link=INERTIAL.replace('ixx="0.01"', 'ixx="-1"')), ('upper', 'positive semidefinite')),
    (arm(link=INERTIAL.replace('ixx="0.01"', 'ixx="inf"')), ('upper', 'ixx')),
    (arm(link=INERTIAL.replace('<mass value="1"/>', '')), ('upper', '<mass')),
    (arm(limit=''), ('shoulder', '<limit>')),
    (arm(limit='<limit lower="3" upper="-3" effort="1" velocity="1"/>'), ('shoulder',)),
    (arm(limit='<limit lower="-3" upper="3" effort="-1" velocity="1"/>'), ('shoulder', 'effort')),
    (arm(limit='<limit lower="-3" upper="3" effort="1"/>'), ('shoulder', 'velocity')),
    (arm().replace('<parent link="base"/>', '<parent link="nowhere"/>'), ('shoulder', 'nowhere')),
    (arm().replace('<axis xyz="0 1 0"/>', '<axis xyz="0 0 0"/>'), ('shoulder', 'axis')),
    (arm().replace('</robot>', '<link name="upper"/></robot>'), ('upper', 'twice')),
    (arm().replace('</robot>', '<link name="stray"/></robot>'), ('root',)),
])
def test_bad_urdf_text_is_refused_in_one_line_naming_the_cause(urdf, names):
    refused(urdf, *names)


def test_a_joint_that_moves_no_inertia_is_refused():
    # a point mass on the joint's own axis: M = 0 for that joint
    point = """<inertial><origin xyz="0 0.5 0"/><mass value="1"/>
        <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>"""
    refused(arm(link=point), 'shoulder', 'singular')


def test_a_moving_link_may_carry_its_mass_on_a_link_fixed_to_it():
    urdf = arm(link='').replace('</robot>', f"""<joint name="bolt" type="fixed">
        <parent link="upper"/><child link="housing"/></joint>
        <link name="housing">{INERTIAL}</link></robot>""")
    assert load_urdf_model(urdf).joint_names == ('shoulder',)


def test_unreadable_files_and_bad_locks_are_refused(tmp_path):
    refused(tmp_path / 'missing.urdf', 'missing.urdf', 'cannot read')
    refused(PAPER_ARM_URDF, 'elbow', locked_joints={'elbow': 0.0})
    refused(PAPER_ARM_URDF, 'tool_joint', locked_joints={'tool_joint': 0.0})
    refused(PAPER_ARM_URDF, 'joint1', locked_joints={'joint1': math.nan})
    refused(PAPER_ARM_URDF, 'every joint', locked_joints={'joint1': 0.0, 'joint2': 0.0})
    refused(PAPER_ARM_URDF, 'gravity', gravity=-1.0)


@pytest.mark.parametrize('change, names', [
    (MassChange(links=(LinkMass('forearm', 1.0),)), ('forearm',)),
    (MassChange(links=(LinkMass('base_link', 1.0),)), ('base_link', 'does not move')),
    (MassChange(payloads=(PointPayload('gripper', 1.0),)), ('gripper',)),
    (MassChange(payloads=(PointPayload('base_link', 1.0),)), ('base_link', 'does not move')),
])
def test_a_mass_change_on_an_unknown_or_fixed_link_is_refused(change, names):
    model = load_urdf_model(PAPER_ARM_URDF)
    before = model.mass_matrix((0.3, 0.4))
    with pytest.raises(RobotModelError) as caught:
        model.with_mass_change(change)
    assert '\n' not in str(caught.value) and all(n in str(caught.value) for n in names)
    assert np.array_equal(model.mass_matrix((0.3, 0.4)), before)


def test_a_mass_change_that_empties_a_joint_is_refused():
    model = load_urdf_model(PAPER_ARM_URDF)
    with pytest.raises(RobotModelError, match='joint2'):
        model.with_mass_change(MassChange(links=(LinkMass('link2', 0.0),)))


@pytest.mark.parametrize('bad', [
    lambda: LinkMass('link1', -1.0), lambda: LinkMass('link1', math.nan),
    lambda: LinkMass('link1', None, (0.0, math.inf, 0.0)), lambda: LinkMass('link1', None, (1.0,)),
    lambda: PointPayload('tool', 0.0), lambda: PointPayload('tool', -2.0),
    lambda: PointPayload('tool', 1.0, (0.0, 0.0)),
    lambda: MassChange(links=(LinkMass('link1', 1.0), LinkMass('link1', 2.0))),
])
def test_bad_mass_changes_are_refused_when_made(bad):
    with pytest.raises(RobotModelError):
        bad()


@pytest.mark.parametrize('change', [
    MassChange(links=(LinkMass('link3', 1.0),)),
    MassChange(links=(LinkMass('link1', None, (0.0, 0.0, -0.5)),)),
    MassChange(payloads=(PointPayload('tool', 1.0, (0.1, 0.0, 0.0)),)),
    MassChange(payloads=(PointPayload('tool0', 1.0),)),
    MassChange(links=(LinkMass('link1', 0.0),)),
])
def test_the_closed_form_refuses_what_it_cannot_express(change):
    with pytest.raises(RobotModelError):
        TwoLinkArm(ArmParameters()).with_mass_change(change)


def test_batches_take_arms_of_one_kind():
    assert stack_models([load_urdf_model(UR5_URDF)] * 2).count == 2  # test_urdf_batch.py
    with pytest.raises(RobotModelError, match='one kind'):
        stack_models([TwoLinkArm(ArmParameters()), load_urdf_model(PAPER_ARM_URDF)])
    with pytest.raises(RobotModelError):
        stack_models([])
