"""URDF arms under pinocchio: the shipped robots, the paper's arm equal to eq. (29), fidelity.

The paper's arm written as a URDF (config/robots/paper_arm.urdf) must equal the closed form
of eq. (29) to 1e-10 at random states and its closed loop the closed-form run to 1e-9 rad;
`rnea(aba(tau)) = tau` to 1e-9 for every shipped robot and random chains; the UR5 conserves
energy unforced. The full 12 s paper scenario under pinocchio is in
benchmarks/robot_model_speed.py (about 8 s here; this file runs 1 s of it).
"""
from dataclasses import replace
import math

from dsmc_ros.core.robot_model import (
    LinkMass, load_urdf_model, MassChange, PointPayload, RobotModel)
from dsmc_ros.core.simulation import simulate
from dsmc_ros.core.two_link_arm import ArmParameters, TwoLinkArm
from dsmc_ros.params import load_scenario
from harness.paths import PAPER, PAPER_ARM_URDF, UR5_URDF
from hypothesis import given, settings, strategies as st
import numpy as np
import pinocchio as pin
import pytest

angles = st.floats(-2 * math.pi, 2 * math.pi)
rates = st.floats(-10.0, 10.0)
torques = st.floats(-100.0, 100.0)
vectors = st.lists  # a vector of n values: vectors(x, min_size=n, max_size=n)


@pytest.fixture(scope='module')
def paper_urdf() -> RobotModel:
    return load_urdf_model(PAPER_ARM_URDF)


@pytest.fixture(scope='module')
def ur5() -> RobotModel:
    return load_urdf_model(UR5_URDF)


def paper_arm_text(m1=1.0, m2=1.0, l1=1.0, l2=1.0, first='joint1') -> str:
    """Return the paper's arm as URDF text for other parameters (joint order in the file)."""
    joints = {
        'joint1': """<joint name="joint1" type="continuous"><parent link="base_link"/>
            <child link="link1"/><axis xyz="0 1 0"/></joint>""",
        'joint2': f"""<joint name="joint2" type="continuous"><parent link="link1"/>
            <child link="link2"/><origin xyz="0 0 {-l1}"/><axis xyz="0 1 0"/></joint>"""}
    second = 'joint2' if first == 'joint1' else 'joint1'
    return f"""<robot name="arm"><link name="base_link"/>
        <link name="link1"><inertial><origin xyz="0 0 {-l1}"/><mass value="{m1}"/>
            <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>
        <link name="link2"><inertial><origin xyz="0 0 {-l2}"/><mass value="{m2}"/>
            <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>
        {joints[first]}{joints[second]}</robot>"""


def test_the_shipped_robots_load_with_their_joints_and_limits(paper_urdf, ur5):
    assert paper_urdf.joint_names == ('joint1', 'joint2')
    assert paper_urdf.effort_limits == (200.0, 200.0)
    assert paper_urdf.position_limits == ((-math.inf,) * 2, (math.inf,) * 2)  # continuous
    assert paper_urdf.pinocchio_model.nq == 4 and paper_urdf.pinocchio_model.nv == 2
    assert ur5.joint_names == ('shoulder_pan_joint', 'shoulder_lift_joint', 'elbow_joint',
                               'wrist_1_joint', 'wrist_2_joint', 'wrist_3_joint')
    assert ur5.effort_limits == (150.0, 150.0, 150.0, 28.0, 28.0, 28.0)
    lower, upper = ur5.position_limits
    assert upper[2] == pytest.approx(math.pi) and upper[0] == pytest.approx(2 * math.pi)
    # UR's masses (ur_description physical_parameters.yaml): 3.7 + 8.393 + 2.33 + 2 x 1.219
    # + 0.1879 kg move; the 4 kg base does not.
    moving = sum(inertia.mass for inertia in ur5.pinocchio_model.inertias[1:])
    assert moving == pytest.approx(3.7 + 8.393 + 2.33 + 1.219 + 1.219 + 0.1879, rel=1e-12)


def test_ur5_wrist_inertias_are_urs_not_example_robot_data(ur5):
    # example-robot-data's ur5_robot.urdf has wrist inertias about 100 times these.
    wrist_3 = ur5.pinocchio_model.inertias[6]
    assert wrist_3.mass == pytest.approx(0.1879)
    assert np.linalg.eigvalsh(wrist_3.inertia).max() < 2e-4


@settings(max_examples=60, deadline=None)
@given(q=vectors(angles, min_size=2, max_size=2), dq=vectors(rates, min_size=2, max_size=2),
       tau=vectors(torques, min_size=2, max_size=2))
def test_paper_arm_urdf_equals_the_closed_form_at_random_states(paper_urdf, q, dq, tau):
    closed = TwoLinkArm(ArmParameters())
    scale = 1.0 + max(abs(v) for v in dq) ** 2
    for ours, theirs in ((paper_urdf.mass_matrix(q), closed.mass_matrix(q)),
                         (paper_urdf.bias_forces(q, dq), closed.bias_forces(q, dq)),
                         (paper_urdf.inverse_dynamics(q, dq, tau),
                          closed.inverse_dynamics(q, dq, tau))):
        np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(paper_urdf.forward_dynamics(q, dq, tau),
                               closed.forward_dynamics(q, dq, tau), rtol=1e-10, atol=1e-10 * scale)
    assert paper_urdf.mechanical_energy(q, dq) == pytest.approx(
        closed.mechanical_energy(q, dq), rel=1e-12, abs=1e-10 * scale)
    ours = paper_urdf.make_plant_step(1e-4)(*q, *dq, *tau)
    np.testing.assert_allclose(ours, closed.make_plant_step(1e-4)(*q, *dq, *tau), rtol=0,
                               atol=1e-10)


@settings(max_examples=40, deadline=None)
@given(masses=st.tuples(st.floats(0.2, 5.0), st.floats(0.2, 5.0)),
       lengths=st.tuples(st.floats(0.3, 2.0), st.floats(0.3, 2.0)),
       q=vectors(angles, min_size=2, max_size=2), dq=vectors(rates, min_size=2, max_size=2))
def test_paper_arm_urdf_equals_the_closed_form_for_other_arms(masses, lengths, q, dq):
    urdf = load_urdf_model(paper_arm_text(*masses, *lengths))
    closed = TwoLinkArm(ArmParameters(*masses, *lengths))
    np.testing.assert_allclose(urdf.mass_matrix(q), closed.mass_matrix(q), rtol=0, atol=1e-10)
    np.testing.assert_allclose(urdf.bias_forces(q, dq), closed.bias_forces(q, dq), rtol=0,
                               atol=1e-10 * (1.0 + max(abs(v) for v in dq) ** 2))


def test_paper_arm_urdf_closed_loop_equals_the_closed_form_run(paper_urdf):
    """1 s of the paper's scenario, payload change at 0.5 s; the full 12 s: the benchmark."""
    plant, controller = load_scenario(PAPER)
    plant = replace(plant, duration=1.0, mass_change_time=0.5)
    closed = simulate(plant, controller).trajectory
    urdf = simulate(replace(plant, robot=paper_urdf), controller).trajectory
    assert len(urdf.t) == 10_000
    assert np.abs(urdf.q - closed.q).max() <= 1e-9
    assert np.abs(urdf.tau - closed.tau).max() <= 1e-6
    assert urdf.events[-1].time == closed.events[-1].time == 0.5


def test_a_continuous_joint_integrates_its_angle_past_pi(paper_urdf):
    closed = TwoLinkArm(ArmParameters()).make_plant_step(1e-3)
    step = paper_urdf.make_plant_step(1e-3)
    state = ours = (3.0, 0.0, 20.0, 0.0)
    for _ in range(200):
        state = closed(*state, 0.0, 0.0)
        ours = step(*ours, 0.0, 0.0)
    assert ours[0] > 2 * math.pi  # not wrapped to (-pi, pi]: one angle, not (cos, sin)
    np.testing.assert_allclose(ours, state, rtol=0, atol=1e-9)


def test_joints_follow_the_urdf_order_mapped_by_name():
    swapped = load_urdf_model(paper_arm_text(1.3, 0.7, 0.9, 0.6, first='joint2'))
    assert swapped.joint_names == ('joint2', 'joint1')
    closed = TwoLinkArm(ArmParameters(1.3, 0.7, 0.9, 0.6))
    q, dq, tau = (0.4, -0.7), (1.0, 2.0), (3.0, -1.0)  # joint1, joint2
    flip = [1, 0]
    np.testing.assert_allclose(swapped.mass_matrix(np.take(q, flip)),
                               closed.mass_matrix(q)[np.ix_(flip, flip)], atol=1e-12)
    np.testing.assert_allclose(swapped.forward_dynamics(np.take(q, flip), np.take(dq, flip),
                                                        np.take(tau, flip)),
                               np.take(closed.forward_dynamics(q, dq, tau), flip), atol=1e-10)
    ours = swapped.make_plant_step(1e-3)(q[1], q[0], dq[1], dq[0], tau[1], tau[0])
    theirs = closed.make_plant_step(1e-3)(*q, *dq, *tau)
    np.testing.assert_allclose(ours, np.take(theirs, [1, 0, 3, 2]), atol=1e-12)
    inverse = swapped.make_inverse_dynamics()(q[1], q[0], dq[1], dq[0], 0.5, 0.25)
    np.testing.assert_allclose(inverse, np.take(closed.inverse_dynamics(q, dq, (0.25, 0.5)),
                                                flip), atol=1e-10)


def random_chain(seed: int) -> str:
    """Return a random serial chain of 1 to 7 revolute and prismatic joints as URDF text."""
    rng = np.random.default_rng(seed)
    count = int(rng.integers(1, 8))
    parts = ['<robot name="chain"><link name="base"/>']
    parent = 'base'
    for i in range(count):
        kind = 'prismatic' if rng.random() < 0.3 else 'revolute'
        axis = ' '.join(f'{v:.6f}' for v in rng.normal(size=3))
        xyz = ' '.join(f'{v:.6f}' for v in rng.uniform(-0.5, 0.5, 3))
        rpy = ' '.join(f'{v:.6f}' for v in rng.uniform(-3, 3, 3))
        com = ' '.join(f'{v:.6f}' for v in rng.uniform(-0.3, 0.3, 3))
        principal = rng.uniform(0.01, 0.2, 3)
        ixx, iyy, izz = principal[0] + principal[1], principal[1] + principal[2], \
            principal[0] + principal[2]  # the triangle inequality holds
        parts.append(f"""<joint name="j{i}" type="{kind}"><parent link="{parent}"/>
            <child link="l{i}"/><origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>
            <limit lower="-3" upper="3" effort="{rng.uniform(1, 100):.3f}" velocity="1"/></joint>
            <link name="l{i}"><inertial><origin xyz="{com}" rpy="{rpy}"/>
            <mass value="{rng.uniform(0.2, 5):.4f}"/><inertia ixx="{ixx}" ixy="0.001" ixz="0"
            iyy="{iyy}" iyz="0" izz="{izz}"/></inertial></link>""")
        parent = f'l{i}'
    return ''.join(parts) + '</robot>'


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), data=st.data())
def test_rnea_of_aba_is_tau_for_random_chains_and_the_shipped_robots(
        ur5, paper_urdf, seed, data):
    for model in (load_urdf_model(random_chain(seed)), ur5, paper_urdf):
        n = model.joint_count
        q = np.array(data.draw(vectors(angles, min_size=n, max_size=n)))
        dq = np.array(data.draw(vectors(rates, min_size=n, max_size=n)))
        tau = np.array(data.draw(vectors(torques, min_size=n, max_size=n)))
        ddq = model.forward_dynamics(q, dq, tau)
        np.testing.assert_allclose(model.inverse_dynamics(q, dq, ddq), tau, rtol=0, atol=1e-9)
        # and M ddq + n = tau, with M and n apart (crba, nonLinearEffects)
        np.testing.assert_allclose(model.mass_matrix(q) @ ddq + model.bias_forces(q, dq), tau,
                                   rtol=0, atol=1e-8)
        mass = model.mass_matrix(q)
        assert np.array_equal(mass, mass.T) and np.linalg.eigvalsh(mass).min() > 0.0


def test_a_prismatic_joint_lifts_its_mass():
    slider = load_urdf_model("""<robot name="s"><link name="base"/>
        <joint name="lift" type="prismatic"><parent link="base"/><child link="carriage"/>
          <axis xyz="0 0 1"/><limit lower="-1" upper="2" effort="80" velocity="1"/></joint>
        <link name="carriage"><inertial><mass value="2.5"/>
          <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
        </robot>""")
    assert slider.position_limits == ((-1.0,), (2.0,)) and slider.effort_limits == (80.0,)
    assert slider.forward_dynamics([0.3], [1.0], [30.0])[0] == pytest.approx(30.0 / 2.5 - 9.81)
    assert slider.mechanical_energy([0.4], [2.0]) == pytest.approx(0.5 * 2.5 * 4 + 2.5 * 9.81
                                                                   * 0.4)


def test_ur5_conserves_energy_unforced_over_10_s_at_1_ms(ur5):
    """Measured drift 6e-5 J of 42.6 J (1.4e-6 relative); the bound is a sane 1e-4."""
    step = ur5.make_plant_step(1e-3)
    state = (0.3, -1.0, 1.2, -1.0, 0.5, 0.2, 0.5, -0.4, 0.8, 1.0, -1.0, 2.0)
    initial = ur5.mechanical_energy(state[:6], state[6:])
    worst = 0.0
    for k in range(10_000):
        state = step(*state, *(0.0,) * 6)
        if k % 500 == 0:
            worst = max(worst, abs(ur5.mechanical_energy(state[:6], state[6:]) - initial))
    worst = max(worst, abs(ur5.mechanical_energy(state[:6], state[6:]) - initial))
    assert worst <= 1e-4 * abs(initial)
    assert abs(state[0] - 0.3) > 1.0  # the arm really moved


def test_locked_joints_leave_the_model_and_hold_their_position(ur5):
    locked = load_urdf_model(UR5_URDF, {'wrist_3_joint': 0.3, 'wrist_1_joint': -1.0})
    assert locked.joint_names == ('shoulder_pan_joint', 'shoulder_lift_joint', 'elbow_joint',
                                  'wrist_2_joint')
    q = np.array([0.2, -1.1, 1.3, -1.0, 0.7, 0.3])
    dq = np.array([0.5, -0.2, 0.3, 0.0, 1.0, 0.0])
    kept = [0, 1, 2, 4]
    np.testing.assert_allclose(locked.mass_matrix(q[kept]),
                               ur5.mass_matrix(q)[np.ix_(kept, kept)], atol=1e-12)
    np.testing.assert_allclose(locked.bias_forces(q[kept], dq[kept]),
                               ur5.bias_forces(q, dq)[kept], atol=1e-12)
    assert locked.effort_limits == (150.0, 150.0, 150.0, 28.0)


def test_a_locked_continuous_joint_takes_an_angle(paper_urdf):
    single = load_urdf_model(PAPER_ARM_URDF, {'joint2': 0.5})
    q, dq = (0.8,), (1.5,)
    full = paper_urdf.mass_matrix((0.8, 0.5))
    assert single.mass_matrix(q)[0, 0] == pytest.approx(full[0, 0], abs=1e-12)
    assert single.bias_forces(q, dq)[0] == pytest.approx(
        paper_urdf.bias_forces((0.8, 0.5), (1.5, 0.0))[0], abs=1e-12)


def test_paper_mass_change_on_the_urdf_equals_the_closed_form(paper_urdf):
    change = MassChange(links=(LinkMass('link1', 1.5), LinkMass('link2', 1.25)),
                        payloads=(PointPayload('tool', 0.5),))
    changed = paper_urdf.with_mass_change(change)
    closed = TwoLinkArm(ArmParameters()).with_mass_change(change)
    assert closed.params == ArmParameters(m1=1.5, m2=1.75)
    q, dq = (0.7, -1.9), (2.0, -0.5)
    np.testing.assert_allclose(changed.mass_matrix(q), closed.mass_matrix(q), atol=1e-12)
    np.testing.assert_allclose(changed.bias_forces(q, dq), closed.bias_forces(q, dq),
                               atol=1e-12)
    # never a half-changed model: the original is as it was
    np.testing.assert_allclose(paper_urdf.mass_matrix(q),
                               TwoLinkArm(ArmParameters()).mass_matrix(q), atol=1e-12)
    # changes add up: a payload at link2's frame, 1 m down, is one at the tool
    twice = changed.with_mass_change(MassChange(payloads=(PointPayload('link2', 1.0,
                                                                       (0.0, 0.0, -1.0)),)))
    np.testing.assert_allclose(twice.mass_matrix(q), TwoLinkArm(
        ArmParameters(m1=1.5, m2=2.75)).mass_matrix(q), atol=1e-12)


def test_a_centre_of_mass_change_equals_the_urdf_written_that_way(paper_urdf):
    moved = paper_urdf.with_mass_change(MassChange(links=(
        LinkMass('link2', 2.0, (0.0, 0.0, -0.5)),)))
    written = load_urdf_model(paper_arm_text(1.0, 2.0, 1.0, 0.5))
    q, dq = (0.3, 1.1), (-1.0, 0.6)
    np.testing.assert_allclose(moved.mass_matrix(q), written.mass_matrix(q), atol=1e-12)
    np.testing.assert_allclose(moved.bias_forces(q, dq), written.bias_forces(q, dq),
                               atol=1e-12)


def test_a_payload_at_the_ur5_tool_weighs_on_the_joints_by_the_jacobian(ur5):
    q = np.array([0.3, -1.0, 1.2, -1.5, -1.57, 0.4])
    heavier = ur5.with_mass_change(MassChange(payloads=(PointPayload('tool0', 2.0),)))
    difference = heavier.bias_forces(q, np.zeros(6)) - ur5.bias_forces(q, np.zeros(6))
    model = ur5.pinocchio_model
    data = model.createData()
    frame = model.getFrameId('tool0')
    jacobian = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL_WORLD_ALIGNED)
    # G = -J^T f for the payload's weight f = (0, 0, -m g) at the tool
    np.testing.assert_allclose(difference, jacobian[:3].T @ np.array([0, 0, 2.0 * 9.81]),
                               atol=1e-9)
    assert abs(difference[1]) > 5.0


def test_body_inertias_rebuilt_from_the_urdf_equal_pinocchios(ur5, paper_urdf):
    """An empty mass change rebuilds every body from its links: pinocchio's own inertias."""
    locked = load_urdf_model(UR5_URDF, {'wrist_2_joint': 0.4})
    for model in (ur5, paper_urdf, locked):
        rebuilt = model.with_mass_change(MassChange())
        for ours, theirs in zip(rebuilt.pinocchio_model.inertias[1:],
                                model.pinocchio_model.inertias[1:]):
            np.testing.assert_allclose(ours.matrix(), theirs.matrix(), rtol=0, atol=1e-15)
