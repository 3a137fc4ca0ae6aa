"""URDF robots and n joints in the plant and controller nodes, in-process.

The plant steps a URDF robot exactly as `ArmPlant` offline, publishes its robot_description
(and its SHA-256 in the signed record), applies the configured payload change by service and
schedule; the controller takes its nominal model from the plant's robot_description (the
first from the plant, refusing bad and changed ones), answers no state of law (16) before,
and then exactly as the law offline; the lockstep UR5 loop equals `simulate` bit for bit.
URDF robots reach the nodes through their configuration builders (harness.robots).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
import json
import math
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from dsmc_ros.core.laws import DiscreteSlidingModeController, Law
from dsmc_ros.core.robot_model import load_urdf_model
from dsmc_ros.core.simulation import ArmPlant, simulate
from dsmc_ros.core.two_link_arm import TwoLinkArm
from dsmc_ros.interface import ROBOT_DESCRIPTION_SHA256
from dsmc_ros.nodes.controller import DsmcController
from dsmc_ros.nodes.glue import declare_parameters, seconds_to_stamp, stamp_to_seconds, STATE_QOS
from dsmc_ros.nodes.plant import DsmcPlant
from dsmc_ros.nodes.robot_description import DESCRIPTION_QOS, description_sha256
from dsmc_ros.params import ParameterSpec
from dsmc_ros.runkey import write_key_file
from harness.robots import (
    FakePlantDescription, paper_arm_scenario, PAPER_ARM_TEXT, torques, ur5_scenario,
    UR5_TEXT, urdf_controller, urdf_plant)
from harness.ros import EVENT_QOS, overrides, params_file_args, ros_harness, Tap, unique_states
import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

TIMEOUT = 60.0
"""Longest wait for any one condition [s]: the machine is shared."""
UR5_TS = 1e-3


def values_of(event: DiagnosticArray) -> dict[str, str]:
    return {kv.key: kv.value for kv in event.status[0].values}


class Driver:
    """A test controller (named dsmc_controller) that answers a plant's states by hand."""

    def __init__(self, harness: Any, plant: DsmcPlant, interface: str = 'joint_commands',
                 namespace: str = '') -> None:
        self.harness = harness
        self.plant = plant
        self.node = harness.add(rclpy.create_node('dsmc_controller', namespace=namespace,
                                                  context=harness.context))
        self.stamped = interface == 'joint_commands'
        self.publisher = self.node.create_publisher(
            JointState if self.stamped else Float64MultiArray,
            'joint_commands' if self.stamped else 'effort_controller/commands', STATE_QOS)
        self.states: list[JointState] = []
        self.events: list[DiagnosticArray] = []
        harness.subscribe(self.node, JointState, 'joint_states', self.states.append)
        harness.subscribe(self.node, DiagnosticArray, 'dsmc_plant/mass_change',
                          self.events.append, EVENT_QOS)
        assert harness.spin_until(lambda: len(self.states) >= 1, timeout=TIMEOUT)

    def command(self, tau: Sequence[float], names: Sequence[str] | None = None) -> Any:
        if not self.stamped:
            return Float64MultiArray(data=[float(v) for v in tau])
        names = self.plant.config.joints if names is None else names
        message = JointState(name=list(names), effort=[float(v) for v in tau])
        message.header.stamp = seconds_to_stamp(self.plant.plant.sample
                                                * self.plant.config.sample_time)
        return message

    def step(self, tau: Sequence[float]) -> None:
        """Answer the held state with `tau`; wait for the next state."""
        sample = self.plant.plant.sample
        self.publisher.publish(self.command(tau))
        assert self.harness.spin_until(
            lambda: self.plant.plant.sample == sample + 1 and self.last_sample() == sample + 1,
            timeout=TIMEOUT)

    def last_sample(self) -> int:
        return round(stamp_to_seconds(self.states[-1].header.stamp)
                     / self.plant.config.sample_time)


def ur5_plant(harness: Any, scenario: Any = None, **parameters: Any) -> DsmcPlant:
    plant_config = scenario or ur5_scenario()[0]
    parameters = {'sample_time': UR5_TS, 'duration': 100.0, 'command_timeout': 600.0,
                  'mass_change_time': -1.0, **parameters}
    return harness.add(urdf_plant(plant_config, UR5_TEXT)(
        context=harness.context, parameter_overrides=overrides(**parameters)))


@pytest.mark.parametrize('robot', ['paper_arm', 'ur5'])
def test_a_urdf_plant_steps_exactly_as_arm_plant_offline(robot):
    if robot == 'ur5':
        scenario, text, parameters = ur5_scenario()[0], UR5_TEXT, {'sample_time': UR5_TS}
    else:
        scenario, text, parameters = paper_arm_scenario()[0], PAPER_ARM_TEXT, {}
    with ros_harness() as harness:
        plant = harness.add(urdf_plant(scenario, text)(
            context=harness.context, parameter_overrides=overrides(
                duration=100.0, command_timeout=600.0, mass_change_time=-1.0, **parameters)))
        driver = Driver(harness, plant)
        limits = plant.torque_limits
        applied = [torques(k, limits) for k in range(25)]
        for tau in applied:
            driver.step(tau)
        states = unique_states(driver.states)
    joints = scenario.robot.joint_names
    assert plant.config.robot is scenario.robot and plant.config.joints == joints
    assert plant.get_parameter('joints').value == list(joints)
    assert list(plant.get_parameter('initial_position').value) == list(
        scenario.initial_position)
    assert limits == scenario.robot.effort_limits
    twin = ArmPlant(plant.config)
    expected = [twin.state] + [twin.advance(*tau) for tau in applied]
    count = len(joints)
    assert len(states) == len(expected)
    for k, (state, want) in enumerate(zip(states, expected)):
        assert state.name == list(joints)
        # bit for bit: the node steps the same model's RK4 with the same floats
        assert tuple(state.position) == want[:count], k
        assert tuple(state.velocity) == want[count:], k
        assert tuple(state.effort) == (applied[k - 1] if k else (0.0,) * count)


def test_the_plant_publishes_its_robot_description_and_signs_its_sha256():
    with ros_harness() as harness:
        plant = ur5_plant(harness)
        late = harness.node('late_viewer')  # RViz started later: transient local
        texts: list[String] = []
        records: list[DiagnosticArray] = []
        late.create_subscription(String, 'robot_description', texts.append, DESCRIPTION_QOS)
        late.create_subscription(DiagnosticArray, 'dsmc_plant/parameter_changes',
                                 records.append, EVENT_QOS)
        assert harness.spin_until(lambda: texts and records, timeout=TIMEOUT)
        assert texts[0].data == UR5_TEXT
        initial = values_of(records[0])
        assert json.loads(initial[ROBOT_DESCRIPTION_SHA256]) == description_sha256(UR5_TEXT)
        assert json.loads(initial['joints']) == list(plant.config.joints)
        assert plant.handshake.mine.torque_limits == (150.0,) * 3 + (28.0,) * 3
        # the paper's plant (closed form) publishes a URDF of the same arm, masses and all
        paper = harness.add(DsmcPlant(context=harness.context, namespace='paper',
                                      cli_args=params_file_args(),
                                      parameter_overrides=overrides(m1=1.5, m2=0.75)))
        paper_texts: list[String] = []
        late.create_subscription(String, '/paper/robot_description', paper_texts.append,
                                 DESCRIPTION_QOS)
        assert harness.spin_until(lambda: paper_texts, timeout=TIMEOUT)
    urdf = load_urdf_model(paper_texts[0].data)
    closed = paper.plant.model
    assert isinstance(closed, TwoLinkArm) and urdf.joint_names == closed.joint_names
    for q, dq in (((0.3, -1.1), (0.5, 2.0)), ((2.0, 0.4), (-1.0, 0.1))):
        assert np.allclose(urdf.mass_matrix(q), closed.mass_matrix(q), rtol=0, atol=1e-12)
        assert np.allclose(urdf.bias_forces(q, dq), closed.bias_forces(q, dq), rtol=0,
                           atol=1e-12)


def test_a_urdf_payload_change_by_service_and_schedule_is_applied_whole_once():
    plant_config = ur5_scenario()[0]
    change = plant_config.mass_change
    with ros_harness() as harness:
        plant = ur5_plant(harness, mass_change_time=6 * UR5_TS)
        driver = Driver(harness, plant)
        client = driver.node.create_client(Trigger, 'dsmc_plant/apply_mass_change')
        assert client.wait_for_service(timeout_sec=TIMEOUT)
        initial = plant.plant.model
        applied = [torques(k, plant.torque_limits) for k in range(9)]
        responses = []
        for k, tau in enumerate(applied):
            if k in (2, 4):  # the service, twice: the payload is picked up once
                responses.append(harness.call(client.call_async(Trigger.Request())))
            driver.step(tau)
        # the paper's masses are not this robot's: refused with the reason, nothing changes
        for name in ('m1', 'mass_change_m2'):
            result = plant.set_parameters([Parameter(name, value=2.0)])[0]
            assert not result.successful and 'URDF' in result.reason
        assert harness.spin_until(lambda: len(driver.events) == 4, timeout=TIMEOUT)
        states = unique_states(driver.states)
    assert all(response.success for response in responses), responses
    assert '2 kg at tool0' in responses[0].message
    events = [values_of(event) for event in driver.events]
    assert [event['source'] for event in events] == ['initial', 'service', 'service',
                                                     'scheduled']
    assert [int(event['sample']) for event in events] == [0, 2, 4, 6]
    assert 'm1' not in events[0]
    assert json.loads(events[0]['payload']) == [] and json.loads(events[0]['links']) == []
    assert json.loads(events[3]['payload']) == [
        {'frame': 'tool0', 'mass': 2.0, 'offset': [0.0, 0.0, 0.0]}]
    # the model in force: the robot as configured with the change, once (not 6 kg)
    twin = ArmPlant(plant.config)
    changed = initial.with_mass_change(change)
    q = np.array(states[-1].position)
    assert np.array_equal(plant.plant.model.mass_matrix(q), changed.mass_matrix(q))
    assert not np.array_equal(changed.mass_matrix(q), initial.mass_matrix(q))
    expected = [twin.state]
    for k, tau in enumerate(applied):
        if k == 2:
            twin.use_model(changed)
        expected.append(twin.advance(*tau))
    count = twin.model.joint_count
    assert [tuple(s.position) + tuple(s.velocity) for s in states] == expected
    assert len(expected[0]) == 2 * count


def test_a_urdf_plant_without_a_configured_change_changes_nothing():
    """The paper's mass_change_m1, mass_change_m2 are not a URDF robot's change."""
    scenario = replace(ur5_scenario()[0], mass_change=None)
    with ros_harness() as harness:
        plant = ur5_plant(harness, scenario, mass_change_time=2 * UR5_TS)
        driver = Driver(harness, plant)
        model = plant.plant.model
        client = driver.node.create_client(Trigger, 'dsmc_plant/apply_mass_change')
        assert client.wait_for_service(timeout_sec=TIMEOUT)
        response = harness.call(client.call_async(Trigger.Request()))
        for k in range(4):
            driver.step(torques(k, plant.torque_limits))
        harness.spin_for(0.3)
    assert not response.success and 'no payload change is configured' in response.message
    assert plant.plant.model is model
    assert [values_of(event)['source'] for event in driver.events] == ['initial']


def test_commands_of_the_wrong_joint_count_are_refused():
    with ros_harness() as harness:
        plant = ur5_plant(harness)
        driver = Driver(harness, plant)
        joints = plant.config.joints
        bad = {
            'command_names': [driver.command([1.0, 2.0], names=('shoulder_pan_joint',
                                                                'elbow_joint'))],
            'command_length': [driver.command([0.0] * 7, names=(*joints, 'gripper_joint')),
                               driver.command([0.0] * 5, names=joints)],
        }
        for messages in bad.values():
            for message in messages:
                driver.publisher.publish(message)
        expected = {counter: len(messages) for counter, messages in bad.items()}
        assert harness.spin_until(
            lambda: all(plant.diagnostics.counts[c] == n for c, n in expected.items()),
            timeout=TIMEOUT), dict(plant.diagnostics.counts)
        effort = Driver(harness, harness.add(urdf_plant(ur5_scenario()[0], UR5_TEXT)(
            context=harness.context, namespace='effort', parameter_overrides=overrides(
                sample_time=UR5_TS, command_interface='effort_commands',
                command_timeout=600.0))), 'effort_commands', 'effort')
        for data in ([1.0, 2.0], [0.0] * 7):
            effort.publisher.publish(Float64MultiArray(data=data))
        # a six-joint command to the paper's two-joint plant
        paper = harness.add(DsmcPlant(context=harness.context, namespace='paper',
                                      cli_args=params_file_args(),
                                      parameter_overrides=overrides(command_timeout=600.0)))
        paper_driver = harness.add(rclpy.create_node('dsmc_controller', namespace='paper',
                                                     context=harness.context))
        message = JointState(name=['joint1', 'joint2', 'j3', 'j4', 'j5', 'j6'],
                             effort=[0.0] * 6)
        publisher = paper_driver.create_publisher(JointState, 'joint_commands', STATE_QOS)
        assert harness.spin_until(lambda: publisher.get_subscription_count(), timeout=TIMEOUT)
        publisher.publish(message)
        assert harness.spin_until(
            lambda: effort.plant.diagnostics.counts['command_length'] == 2
            and paper.diagnostics.counts['command_length'] == 1, timeout=TIMEOUT)
        for node in (plant, effort.plant, paper):
            assert node.plant.sample == 0  # nothing moved any arm
            assert node.diagnostics.counts['command_saturated'] == 0


class StateFeeder:
    """A test plant (named dsmc_plant) that publishes six-joint states by hand."""

    def __init__(self, harness: Any, controller: DsmcController) -> None:
        self.harness = harness
        self.node = harness.node('dsmc_plant')
        self.publisher = self.node.create_publisher(JointState, 'joint_states', STATE_QOS)
        self.commands: list[list[float]] = []
        harness.subscribe(self.node, Float64MultiArray, 'effort_controller/commands',
                          lambda m: self.commands.append(list(m.data)))
        assert harness.spin_until(
            lambda: self.publisher.get_subscription_count() >= 1
            and controller._effort_publisher.get_subscription_count() >= 1, timeout=TIMEOUT)

    def send(self, sample: int, q: Sequence[float], dq: Sequence[float],
             joints: Sequence[str]) -> None:
        message = JointState(name=list(joints), position=list(q), velocity=list(dq))
        message.header.stamp = seconds_to_stamp(sample * UR5_TS)
        self.publisher.publish(message)


def ur5_controller(harness: Any, law: Law = Law.DSMC) -> DsmcController:
    config = ur5_scenario(law=law)[1]
    return harness.add(urdf_controller(config)(
        context=harness.context, parameter_overrides=ur5_controller_overrides(
            law, state_timeout=600.0)))


def ur5_controller_overrides(law: Law, **parameters: Any) -> list[Parameter]:
    """Return the parameters a six-joint controller starts with: joints, lambdas, reference.

    (Its gains and reference come from the scenario; these make its live checks, which
    rebuild them from the parameters, see six joints.)
    """
    config = ur5_scenario()[1]
    reference = config.reference
    return overrides(sample_time=UR5_TS, law=law.value, joints=list(config.joints),
                     reference_offset=list(reference.offset),
                     reference_amplitude=list(reference.amplitude),
                     reference_frequency=list(reference.frequency),
                     reference_phase=list(reference.phase), **{'lambda': [-0.7] * 6},
                     **parameters)


def test_the_controller_takes_its_nominal_model_from_the_plant_and_answers_as_the_law():
    plant_config, config = ur5_scenario()
    joints = config.joints
    rng = np.random.default_rng(16)
    states = [(plant_config.initial_position + 0.01 * rng.standard_normal(6),
               plant_config.initial_velocity + 0.1 * rng.standard_normal(6))
              for _ in range(12)]
    with ros_harness() as harness:
        controller = ur5_controller(harness)
        feeder = StateFeeder(harness, controller)
        feeder.send(0, *states[0], joints)
        harness.spin_for(1.0)  # no model yet: law (16) answers nothing
        assert feeder.commands == [] and controller.answered == 0
        assert controller.diagnostics.level == controller.diagnostics.WARN_LEVEL
        refused = controller.set_parameters([Parameter('nominal_m1', value=2.0)])[0]
        assert not refused.successful and 'robot_description' in refused.reason
        FakePlantDescription(feeder.node, UR5_TEXT)
        assert harness.spin_until(lambda: controller.nominal.ready, timeout=TIMEOUT)
        model = controller.controller.nominal
        feeder.send(0, *states[0], joints)
        assert harness.spin_until(lambda: len(feeder.commands) == 1, timeout=TIMEOUT)
        for k in range(1, 6):
            feeder.send(k, *states[k], joints)
            assert harness.spin_until(lambda: len(feeder.commands) == k + 1, timeout=TIMEOUT)
        # another text from the plant, and one from a stranger: refused, the model stays
        FakePlantDescription(feeder.node, PAPER_ARM_TEXT).publish(PAPER_ARM_TEXT)
        stranger = harness.node('stranger')
        stranger.create_publisher(String, 'robot_description', DESCRIPTION_QOS).publish(
            String(data=UR5_TEXT.replace('8.393', '80.393')))
        counts = controller.diagnostics.counts
        assert harness.spin_until(lambda: counts['robot_description_changed'] >= 1
                                  and counts['robot_description_publisher'] >= 1,
                                  timeout=TIMEOUT), dict(counts)
        assert controller.controller.nominal is model
        for k in range(6, 12):
            feeder.send(k, *states[k], joints)
            assert harness.spin_until(lambda: len(feeder.commands) == k + 1, timeout=TIMEOUT)
    twin = DiscreteSlidingModeController(config.gains, load_urdf_model(UR5_TEXT), UR5_TS)
    reference, _, _ = config.reference.evaluate(np.arange(-1, 14) * UR5_TS)
    twin.start(states[0][0].tolist(), states[0][1].tolist(), reference[0].tolist())
    expected = [list(twin.update(*q.tolist(), *reference[k + 1].tolist(),
                                 *reference[k + 2].tolist())[:6])
                for k, (q, _) in enumerate(states)]
    assert feeder.commands == expected  # bit for bit


def test_the_controller_refuses_bad_robot_descriptions_and_takes_the_first_good_one():
    with ros_harness() as harness:
        controller = ur5_controller(harness, Law.MODEL_FREE_DSMC)
        feeder = harness.node('dsmc_plant')
        counts = controller.diagnostics.counts
        steps = [  # (text, record's SHA-256, counter)
            ('<robot name="broken"><link', None, 'robot_description_invalid'),
            (PAPER_ARM_TEXT, None, 'robot_description_invalid'),  # two joints, not six
            (UR5_TEXT, description_sha256(PAPER_ARM_TEXT), 'robot_description_auth')]
        for text, sha256, counter in steps:
            before = counts[counter]
            FakePlantDescription(feeder, text, record_sha256=sha256)
            assert harness.spin_until(lambda: counts[counter] == before + 1,
                                      timeout=TIMEOUT), dict(counts)
            assert not controller.nominal.ready
        # law (16) needs the model: refused while there is none; law (28) runs without
        refused = controller.set_parameters([Parameter('law', value='dsmc')])[0]
        assert not refused.successful and 'robot_description' in refused.reason
        FakePlantDescription(feeder, UR5_TEXT)
        assert harness.spin_until(lambda: controller.nominal.ready, timeout=TIMEOUT)
        assert controller.set_parameters([Parameter('law', value='dsmc')])[0].successful
        assert controller.controller.nominal.joint_names == controller.joints
    assert counts['robot_description_invalid'] == 2 and counts['robot_description_auth'] == 1


@pytest.mark.parametrize('keyed', [False, True], ids=['no key', 'run key'])
def test_lockstep_ur5_loop_reproduces_simulate_bit_for_bit(keyed, tmp_path):
    """With a run key every six-joint message is signed and checked, the record too."""
    duration = 0.3
    plant_config, controller_config = ur5_scenario(duration=duration, mass_change_time=0.15)
    key = {}
    if keyed:
        write_key_file(tmp_path / 'run.key')
        key = {'key_file': str(tmp_path / 'run.key')}
    with ros_harness() as harness:
        controller = harness.add(urdf_controller(controller_config)(
            context=harness.context, parameter_overrides=ur5_controller_overrides(
                Law.DSMC, **key)))
        tap = Tap(harness)
        plant = harness.add(urdf_plant(plant_config, UR5_TEXT)(
            context=harness.context, parameter_overrides=overrides(
                sample_time=UR5_TS, duration=duration, mass_change_time=0.15,
                start_subscribers=2, **key)))
        assert harness.spin_until(lambda: plant.finished, timeout=120.0)
        assert plant.exit_code == 0
        harness.spin_for(0.2)  # the tap's last messages
    assert controller.nominal.ready  # from the plant's robot_description
    assert controller.diagnostics.counts['robot_description_auth'] == 0
    assert plant.diagnostics.counts['command_auth'] == 0
    assert controller.diagnostics.counts['joint_states_auth'] == 0
    trajectory = simulate(plant_config, controller_config).trajectory
    samples = len(trajectory.t)
    states = unique_states(tap.states)
    assert len(states) == samples + 1
    assert np.array_equal(np.array([list(s.position) for s in states[:samples]]), trajectory.q)
    assert np.array_equal(np.array([list(s.velocity) for s in states[:samples]]),
                          trajectory.dq)
    assert np.array_equal(np.array(tap.commands[:samples]), trajectory.tau)
    assert [values_of(e)['source'] for e in tap.mass_events] == ['initial', 'scheduled']
    assert np.abs(trajectory.q - trajectory.qd).max() < 0.05  # it tracks (measured 0.008 rad)


class PerJointSpec(ParameterSpec):
    """A spec of the params loader's coming kind: one double, or one per joint."""

    @property
    def kind(self) -> str:
        return 'per_joint'

    def check(self, value: Any) -> str | None:
        values = value if isinstance(value, list) else [value]
        if not all(isinstance(v, float) and math.isfinite(v) and v > 0 for v in values):
            return f'{self.name} must be numbers > 0, got {value!r}'
        return None


def test_per_joint_and_empty_list_parameters_are_declared_and_typed_on_set():
    specs = (PerJointSpec('torque_limit', 200.0, 'limit [N m]', minimum=0.0, maximum=1e6),
             ParameterSpec('locked_joints', [], 'joints held still', read_only=True))
    with ros_harness() as harness:
        node = harness.add(rclpy.create_node(
            'typed', context=harness.context, parameter_overrides=overrides(
                locked_joints=['finger_joint'])))
        values = declare_parameters(node, specs)
        assert values['torque_limit'] == 200.0
        assert list(values['locked_joints']) == ['finger_joint']
        descriptor = node.describe_parameter('torque_limit')
        assert descriptor.dynamic_typing and descriptor.floating_point_range
        for value in (30.0, [30.0, 30.0, 20.0, 10.0, 10.0, 5.0]):
            assert node.set_parameters([Parameter('torque_limit', value=value)])[0].successful
            assert list(np.atleast_1d(node.get_parameter('torque_limit').value)) == list(
                np.atleast_1d(value))
