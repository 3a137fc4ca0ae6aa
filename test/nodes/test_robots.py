"""URDF robots and n joints in the plant and controller nodes, in-process, from their parameters.

The plant steps a URDF robot exactly as `ArmPlant` offline, publishes its robot_description
(and its SHA-256 in the signed record), applies the configured payload change by service and
schedule; the controller takes its nominal model from the plant's robot_description (the
first from the plant, refusing bad and changed ones), answers nothing before, and then exactly
as the law offline; the lockstep UR5 loop of config/ur5.yaml equals dsmc_sim bit for bit.
"""
from __future__ import annotations

from collections.abc import Sequence
import json
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from dsmc_ros.core.laws import DiscreteSlidingModeController
from dsmc_ros.core.robot_model import load_urdf_model, MassChange, PointPayload
from dsmc_ros.core.simulation import ArmPlant, simulate
from dsmc_ros.core.two_link_arm import TwoLinkArm
from dsmc_ros.interface import (
    CONTROLLER_NODE, description_sha256, PLANT_NODE, ROBOT_DESCRIPTION_SHA256)
from dsmc_ros.nodes.controller import DsmcController
from dsmc_ros.nodes.glue import seconds_to_stamp, stamp_to_seconds, STATE_QOS
from dsmc_ros.nodes.plant import DsmcPlant
from dsmc_ros.nodes.robot_description import DESCRIPTION_QOS
from dsmc_ros.params import controller_config, load_scenario, plant_config
from dsmc_ros.runkey import write_key_file
from harness.paths import PAPER_ARM_URDF
from harness.robots import (
    FakePlantDescription, PAPER_ARM_TEXT, torques, ur5_params, UR5_SAMPLE_TIME as UR5_TS,
    ur5_section, UR5_TEXT)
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
HELD = {'duration': 100.0, 'command_timeout': 600.0, 'mass_change_time': -1.0}
"""A plant driven by hand: no end, no watchdog re-publication, no scheduled change."""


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


def ur5_plant_values(**parameters: Any) -> dict[str, Any]:
    """Return the UR5 plant's values of config/ur5.yaml, held (`HELD`), with `parameters`."""
    return {**ur5_section(PLANT_NODE), **HELD, **parameters}


def ur5_plant(harness: Any, namespace: str = '', **parameters: Any) -> DsmcPlant:
    return harness.add(DsmcPlant(context=harness.context, namespace=namespace,
                                 parameter_overrides=overrides(**ur5_plant_values(
                                     **parameters))))


PAPER_ARM_PLANT = {'robot_description_file': str(PAPER_ARM_URDF), 'initial_position': [1.0, 0.8],
                   'initial_velocity': [0.6283185307179586, 0.0], **HELD}
"""The paper's arm from its URDF under pinocchio, at the paper's initial state."""


@pytest.mark.parametrize('robot', ['paper_arm', 'ur5'])
def test_a_urdf_plant_steps_exactly_as_arm_plant_offline(robot):
    values = ur5_plant_values() if robot == 'ur5' else PAPER_ARM_PLANT
    text = UR5_TEXT if robot == 'ur5' else PAPER_ARM_TEXT
    with ros_harness() as harness:
        plant = harness.add(DsmcPlant(context=harness.context,
                                      parameter_overrides=overrides(**values)))
        driver = Driver(harness, plant)
        limits = plant.torque_limits
        applied = [torques(k, limits) for k in range(25)]
        for tau in applied:
            driver.step(tau)
        states = unique_states(driver.states)
        declared = {name: plant.get_parameter(name).value
                    for name in ('joints', 'initial_position', 'torque_limit')}
    config = plant_config(values)  # as dsmc_sim builds it
    joints = load_urdf_model(text).joint_names
    assert config.joints == joints and plant.config.joints == joints
    assert declared['joints'] == list(joints)  # the URDF's, as the node shows them
    assert list(declared['initial_position']) == list(config.initial_position)
    assert tuple(declared['torque_limit']) == limits == config.torque_limit
    twin = ArmPlant(config)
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


def test_a_urdf_payload_change_by_service_and_schedule_is_applied_whole():
    change = MassChange(payloads=(PointPayload('tool0', 2.0),))  # config/ur5.yaml's
    with ros_harness() as harness:
        plant = ur5_plant(harness, mass_change_time=6 * UR5_TS)
        driver = Driver(harness, plant)
        client = driver.node.create_client(Trigger, 'dsmc_plant/apply_mass_change')
        assert client.wait_for_service(timeout_sec=TIMEOUT)
        initial = plant.plant.model
        applied = [torques(k, plant.torque_limits) for k in range(9)]
        responses = []
        for k, tau in enumerate(applied):
            if k in (2, 4):  # the service, twice: each call picks up the payload once more
                responses.append(harness.call(client.call_async(Trigger.Request())))
            driver.step(tau)
        # the paper's masses are not this robot's: refused with the reason, nothing changes
        for name in ('m1', 'mass_change_m2'):
            result = plant.set_parameters([Parameter(name, value=2.0)])[0]
            assert not result.successful and 'URDF' in result.reason
        # a live payload change on an unknown frame is refused, a good one applies next time
        bad = plant.set_parameters([Parameter('payload_frame', value='no_such_frame')])[0]
        assert not bad.successful and 'no_such_frame' in bad.reason
        assert plant.set_parameters([Parameter('payload_mass', value=0.5)])[0].successful
        response = harness.call(client.call_async(Trigger.Request()))
        assert harness.spin_until(lambda: len(driver.events) == 5, timeout=TIMEOUT)
        states = unique_states(driver.states)
        final = plant.plant.model
    assert all(r.success for r in responses + [response]), responses + [response]
    assert '2 kg at tool0' in responses[0].message and '0.5 kg at tool0' in response.message
    events = [values_of(event) for event in driver.events]
    assert [event['source'] for event in events] == ['initial', 'service', 'service',
                                                     'scheduled', 'service']
    assert [int(event['sample']) for event in events] == [0, 2, 4, 6, 9]
    assert 'm1' not in events[0]
    assert MassChange.from_values(events[0]) == MassChange()
    assert [MassChange.from_values(event) for event in events[1:4]] == [change] * 3
    # the analysis replays the events in order: the model in force is theirs
    twin = ArmPlant(plant.config)
    expected = [twin.state]
    for k, tau in enumerate(applied):
        if k in (2, 4, 6):
            twin.change_mass(change)
        expected.append(twin.advance(*tau))
    assert [tuple(s.position) + tuple(s.velocity) for s in states] == expected
    q = np.array(states[-1].position)
    twin.change_mass(MassChange(payloads=(PointPayload('tool0', 0.5),)))
    assert np.array_equal(final.mass_matrix(q), twin.model.mass_matrix(q))
    assert not np.array_equal(final.mass_matrix(q), initial.mass_matrix(q))


def test_a_urdf_plant_without_a_configured_change_changes_nothing():
    """The paper's mass_change_m1, mass_change_m2 are not a URDF robot's change."""
    with ros_harness() as harness:
        plant = ur5_plant(harness, payload_frame='', payload_mass=0.0,
                          mass_change_time=2 * UR5_TS)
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
        effort_plant = ur5_plant(harness, 'effort', command_interface='effort_commands')
        effort = Driver(harness, effort_plant, 'effort_commands', 'effort')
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
            lambda: effort_plant.diagnostics.counts['command_length'] == 2
            and paper.diagnostics.counts['command_length'] == 1, timeout=TIMEOUT)
        for node in (plant, effort_plant, paper):
            assert node.plant.sample == 0  # nothing moved any arm
            assert node.diagnostics.counts['command_saturated'] == 0


class StateFeeder:
    """A test plant (named dsmc_plant) that publishes six-joint states by hand."""

    def __init__(self, harness: Any, controller: DsmcController, node: Any) -> None:
        self.harness = harness
        self.node = node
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


def controller_values(**parameters: Any) -> dict[str, Any]:
    """Return the UR5 controller's values of config/ur5.yaml (law (16)) with `parameters`."""
    return {**ur5_section(CONTROLLER_NODE), 'law': 'dsmc', 'state_timeout': 600.0,
            **parameters}


def ur5_controller(harness: Any, **parameters: Any) -> DsmcController:
    return harness.add(DsmcController(context=harness.context, parameter_overrides=overrides(
        **controller_values(**parameters))))


def test_the_controller_takes_its_nominal_model_from_the_plant_and_answers_as_the_law():
    values = controller_values()
    offline = controller_config(values, load_urdf_model(UR5_TEXT))  # dsmc_sim's
    joints = offline.joints
    start = np.array(ur5_section(PLANT_NODE)['initial_position'])
    rng = np.random.default_rng(16)
    states = [(start + 0.01 * rng.standard_normal(6), 0.1 * rng.standard_normal(6))
              for _ in range(12)]
    with ros_harness() as harness:
        controller = ur5_controller(harness)
        feeder = harness.node('dsmc_plant')
        harness.spin_for(1.0)  # no robot_description: nothing to answer with, not even joints
        assert not controller.configured and not controller.has_parameter('joints')
        refused = controller.set_parameters([Parameter('nominal_m1', value=2.0)])[0]
        assert not refused.successful and 'robot_description' in refused.reason
        FakePlantDescription(feeder, UR5_TEXT)
        assert harness.spin_until(lambda: controller.configured, timeout=TIMEOUT)
        # the robot's defaults, declared as the controller's parameters
        assert controller.get_parameter('joints').value == list(joints)
        assert list(controller.get_parameter('torque_limit').value) == [150.0] * 3 + [28.0] * 3
        feeder_states = StateFeeder(harness, controller, feeder)
        nominal = controller.controller.nominal
        for k in range(6):
            feeder_states.send(k, *states[k], joints)
            assert harness.spin_until(lambda: len(feeder_states.commands) == k + 1,
                                      timeout=TIMEOUT)
        # another text from the plant, and one from a stranger: refused, the model stays
        FakePlantDescription(feeder, PAPER_ARM_TEXT).publish(PAPER_ARM_TEXT)
        stranger = harness.node('stranger')
        stranger.create_publisher(String, 'robot_description', DESCRIPTION_QOS).publish(
            String(data=UR5_TEXT.replace('8.393', '80.393')))
        counts = controller.diagnostics.counts
        assert harness.spin_until(lambda: counts['robot_description_changed'] >= 1
                                  and counts['robot_description_publisher'] >= 1,
                                  timeout=TIMEOUT), dict(counts)
        assert controller.controller.nominal is nominal
        for k in range(6, 12):
            feeder_states.send(k, *states[k], joints)
            assert harness.spin_until(lambda: len(feeder_states.commands) == k + 1,
                                      timeout=TIMEOUT)
    twin = DiscreteSlidingModeController(offline.gains, offline.nominal, UR5_TS)
    reference, _, _ = offline.reference.evaluate(np.arange(-1, 14) * UR5_TS)
    twin.start(states[0][0].tolist(), states[0][1].tolist(), reference[0].tolist())
    expected = [list(twin.update(*q.tolist(), *reference[k + 1].tolist(),
                                 *reference[k + 2].tolist())[:6])
                for k, (q, _) in enumerate(states)]
    assert feeder_states.commands == expected  # bit for bit


def test_the_controller_refuses_bad_robot_descriptions_and_takes_the_first_good_one():
    with ros_harness() as harness:
        controller = ur5_controller(harness)
        feeder = harness.node('dsmc_plant')
        counts = controller.diagnostics.counts
        steps = [  # (text, record's SHA-256, counter)
            ('<robot name="broken"><link', None, 'robot_description_invalid'),
            (PAPER_ARM_TEXT, None, 'robot_description_invalid'),  # two joints: six per array
            (UR5_TEXT, description_sha256(PAPER_ARM_TEXT), 'robot_description_auth')]
        for text, sha256, counter in steps:
            before = counts[counter]
            FakePlantDescription(feeder, text, record_sha256=sha256)
            assert harness.spin_until(lambda: counts[counter] == before + 1,
                                      timeout=TIMEOUT), dict(counts)
            assert not controller.configured
        FakePlantDescription(feeder, UR5_TEXT)
        assert harness.spin_until(lambda: controller.configured, timeout=TIMEOUT)
        assert controller.controller.nominal.joint_names == controller.joints
    assert counts['robot_description_invalid'] == 2 and counts['robot_description_auth'] == 1


@pytest.mark.parametrize('keyed', [False, True], ids=['no key', 'run key'])
def test_lockstep_ur5_loop_reproduces_dsmc_sim(keyed, tmp_path):
    """config/ur5.yaml under law (16), 0.3 s, 2 kg picked up at 0.15 s; with a run key too."""
    key = {}
    if keyed:
        write_key_file(tmp_path / 'run.key')
        key = {'key_file': str(tmp_path / 'run.key')}
    params = ur5_params(tmp_path)
    with ros_harness() as harness:
        controller = harness.add(DsmcController(
            context=harness.context, cli_args=params_file_args(params),
            parameter_overrides=overrides(**key)))
        tap = Tap(harness)
        plant = harness.add(DsmcPlant(
            context=harness.context, cli_args=params_file_args(params),
            parameter_overrides=overrides(start_subscribers=2, **key)))
        assert harness.spin_until(lambda: plant.finished, timeout=120.0)
        assert plant.exit_code == 0
        harness.spin_for(0.2)  # the tap's last messages
    assert controller.configured and controller.nominal.source == 'topic'  # from the plant's
    assert controller.controller.gains.law.value == 'dsmc'  # law (16): the nominal model acts
    for node, counter in ((controller, 'robot_description_auth'), (plant, 'command_auth'),
                          (controller, 'joint_states_auth')):
        assert node.diagnostics.counts[counter] == 0
    plant_config, controller_config = load_scenario(params)
    trajectory = simulate(plant_config, controller_config).trajectory
    samples = len(trajectory.t)
    states = unique_states(tap.states)
    assert samples == 300 and len(states) == samples + 1
    assert np.array_equal(np.array([list(s.position) for s in states[:samples]]), trajectory.q)
    assert np.array_equal(np.array([list(s.velocity) for s in states[:samples]]),
                          trajectory.dq)
    assert np.array_equal(np.array(tap.commands[:samples]), trajectory.tau)
    assert [values_of(e)['source'] for e in tap.mass_events] == ['initial', 'scheduled']
    assert np.abs(trajectory.q - trajectory.qd).max() < 0.05  # it tracks


def test_per_joint_and_locked_joint_parameters_of_a_urdf_plant():
    with ros_harness() as harness:
        plant = ur5_plant(harness, locked_joints=['wrist_3_joint'], locked_positions=[0],
                          initial_position=[0.0] * 5, initial_velocity=[0.0] * 5)
        descriptor = plant.describe_parameter('torque_limit')
        assert descriptor.dynamic_typing and descriptor.floating_point_range
        results = {value if isinstance(value, float) else len(value):
                   plant.set_parameters([Parameter('torque_limit', value=value)])[0]
                   for value in (30.0, [100, 100, 100, 20, 20], [30.0] * 6)}
        assert results[30.0].successful and results[5].successful  # integers are doubles
        assert not results[6].successful and '5 (one per joint)' in results[6].reason
        limits = plant.torque_limits
        joints = plant.get_parameter('joints').value
    assert joints == ['shoulder_pan_joint', 'shoulder_lift_joint', 'elbow_joint',
                      'wrist_1_joint', 'wrist_2_joint']
    assert limits == (100.0, 100.0, 100.0, 20.0, 20.0)
    assert plant.config.locked_joints == (('wrist_3_joint', 0.0),)
