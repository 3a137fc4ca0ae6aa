"""Forward kinematics from the robot model: the paper's arm, the UR5, tf, the viewers' URDF.

The paper's arm in closed form must put its links where config/robots/paper_arm.urdf puts them
under pinocchio (to 1e-12), at the angles of eq. (29) (from the downward vertical, q2 relative
to link 1: its heights give eq. (29)'s potential energy); the UR5's tool0 must be Universal
Robots' own DH forward kinematics; the tf transforms must compose back to the link frames.
"""
import math

from dsmc_ros.core.kinematics import (
    add_stick_visuals, Kinematics, paper_arm_frames, paper_arm_urdf, relative_placement)
from dsmc_ros.core.robot_model import closed_form_model, load_urdf_model, RobotModelError
from dsmc_ros.core.two_link_arm import ArmParameters
from dsmc_ros.core.urdf import read_urdf
from harness.paths import PAPER_ARM_URDF, UR5_URDF
from harness.runs import ur5_dh
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

angles = st.floats(-2 * math.pi, 2 * math.pi)


@pytest.fixture(scope='module')
def paper_urdf():
    return Kinematics.of(load_urdf_model(PAPER_ARM_URDF))


@pytest.fixture(scope='module')
def ur5():
    return Kinematics.of(load_urdf_model(UR5_URDF))


@settings(max_examples=60, deadline=None)
@given(q1=angles, q2=angles)
def test_the_papers_closed_form_frames_equal_its_urdf_under_pinocchio(paper_urdf, q1, q2):
    closed = Kinematics.of(closed_form_model(ArmParameters()))
    expected = paper_urdf.link_frames((q1, q2))
    frames = closed.link_frames((q1, q2))
    assert set(frames) == set(expected) == {'base_link', 'link1', 'link2', 'tool'}
    for link in frames:
        assert np.abs(frames[link] - expected[link]).max() < 1e-12, link
    assert closed.tool == paper_urdf.tool == 'tool'


@settings(max_examples=30, deadline=None)
@given(l1=st.floats(0.2, 3.0), l2=st.floats(0.2, 3.0), q1=angles, q2=angles)
def test_other_arms_closed_form_frames_equal_their_generated_urdf(l1, l2, q1, q2):
    params = ArmParameters(m1=1.3, m2=0.7, l1=l1, l2=l2)
    urdf = load_urdf_model(paper_arm_urdf(params))
    expected = urdf.link_frames((q1, q2))
    frames = paper_arm_frames(params, (q1, q2))
    for link in frames:
        assert np.abs(frames[link] - expected[link]).max() < 1e-12, link
    # the generated URDF is the same arm for the dynamics too
    closed = closed_form_model(params)
    assert np.abs(urdf.mass_matrix((q1, q2)) - closed.mass_matrix((q1, q2))).max() < 1e-10


def test_the_link_ends_are_where_eq_29_measures_the_angles():
    params = ArmParameters(l1=1.0, l2=0.5)
    hanging = paper_arm_frames(params, (0.0, 0.0))
    assert np.allclose(hanging['link2'][:3, 3], (0.0, 0.0, -1.0))
    assert np.allclose(hanging['tool'][:3, 3], (0.0, 0.0, -1.5))  # G(0) = 0: it hangs
    # q2 is relative to link 1: q = (pi/2, -pi/2) turns link 1 level and link 2 down again
    bent = paper_arm_frames(params, (math.pi / 2, -math.pi / 2))
    assert np.allclose(bent['link2'][:3, 3], (-1.0, 0.0, 0.0), atol=1e-15)
    assert np.allclose(bent['tool'][:3, 3], (-1.0, 0.0, -0.5), atol=1e-15)


@settings(max_examples=40, deadline=None)
@given(q1=angles, q2=angles)
def test_the_link_heights_give_eq_29s_potential_energy(q1, q2):
    params = ArmParameters(m1=1.5, m2=1.25, l1=1.0, l2=0.8)
    frames = paper_arm_frames(params, (q1, q2))
    heights = params.m1 * frames['link2'][2, 3] + params.m2 * frames['tool'][2, 3]
    energy = closed_form_model(params).mechanical_energy((q1, q2), (0.0, 0.0))
    assert abs(params.g * heights - energy) < 1e-12


@settings(max_examples=40, deadline=None)
@given(q=st.lists(angles, min_size=6, max_size=6))
def test_the_ur5_tool0_is_universal_robots_dh_forward_kinematics(ur5, q):
    frames = ur5.link_frames(q)
    # base_link_inertia is UR's DH base frame (base_link turned by pi about z)
    tool = relative_placement(frames['base_link_inertia'], frames['tool0'])
    assert np.abs(tool - ur5_dh(q)).max() < 1e-12
    assert ur5.tool == 'tool0'


@pytest.mark.parametrize('which', ['paper', 'ur5'])
def test_the_tf_transforms_compose_back_to_the_link_frames(which, paper_urdf, ur5):
    kinematics = {'paper': Kinematics.of(closed_form_model(ArmParameters())),
                  'ur5': ur5}[which]
    rng = np.random.default_rng(5)
    for _ in range(20):
        q = rng.uniform(-3.0, 3.0, len(kinematics.joint_names))
        frames = kinematics.link_frames(q)
        edges = {child: (parent, pose) for parent, child, pose in
                 kinematics.transforms(q) + kinematics.static_transforms()}
        assert len(edges) == len(kinematics.urdf.joints)
        for link in frames:
            pose, node = np.eye(4), link
            while node != kinematics.root:
                parent, step = edges[node]
                pose, node = step @ pose, parent
            assert np.abs(frames[kinematics.root] @ pose - frames[link]).max() < 1e-12, link
    zero = np.zeros(len(kinematics.joint_names))
    moving = {child for _, child, _ in kinematics.transforms(zero)}
    assert moving == set(kinematics.moving_links)


def test_locked_joints_go_to_tf_static():
    model = load_urdf_model(UR5_URDF, locked_joints={'wrist_3_joint': 0.4})
    kinematics = Kinematics.of(model)
    static = {child: pose for _, child, pose in kinematics.static_transforms()}
    assert 'wrist_3_link' in static and 'wrist_3_link' not in kinematics.moving_links
    full = Kinematics.of(load_urdf_model(UR5_URDF))
    q = np.array([0.1, -1.0, 1.2, -0.5, 0.3])
    locked_tool = kinematics.tool_pose(q)
    assert np.abs(locked_tool - full.tool_pose(np.r_[q, 0.4])).max() < 1e-12


@pytest.mark.parametrize('path', [PAPER_ARM_URDF, UR5_URDF])
def test_the_viewers_urdf_adds_a_stick_figure_and_keeps_the_dynamics(path):
    model = load_urdf_model(path)
    kinematics = Kinematics.of(model)
    text = kinematics.description
    described = read_urdf(text)
    assert [j.name for j in described.joints] == [j.name for j in model.urdf.joints]
    viewer = load_urdf_model(text)
    rng = np.random.default_rng(2)
    for _ in range(5):
        q = rng.uniform(-3, 3, model.joint_count)
        assert np.abs(viewer.mass_matrix(q) - model.mass_matrix(q)).max() < 1e-12
    assert text.count('<visual>') >= len(described.inertials)
    assert '<cylinder' in text and '<sphere' in text
    # a URDF with its own visuals is passed on as it is
    assert add_stick_visuals(read_urdf(text)) == text


def test_a_model_without_kinematics_is_refused_in_one_line():
    class NoKinematics:
        joint_names = ('a',)

    with pytest.raises(RobotModelError, match='NoKinematics has no forward kinematics'):
        Kinematics.of(NoKinematics())
    with pytest.raises(RobotModelError, match="tool frame 'nowhere'"):
        Kinematics.of(closed_form_model(ArmParameters()), tool='nowhere')
