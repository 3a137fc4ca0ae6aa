"""The run key in-process: the nodes sign what they publish and use only what is signed.

The finer cases of docs/fault-tolerance.md's rows on peers: one canonical packing for rclpy,
rosbags and the recorder's CDR view; a keyed loop equal to dsmc_sim with impostors racing for
the binding from the start; a bad tag never counts; without a key, two candidate plants are
both refused until one is left; the signed parameter records.
"""
from __future__ import annotations

import json
from pathlib import Path
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from dsmc_ros import runkey
from dsmc_ros.core.simulation import simulate
from dsmc_ros.nodes import authentication
from dsmc_ros.nodes.controller import DsmcController
from dsmc_ros.nodes.glue import seconds_to_stamp, STATE_QOS
from dsmc_ros.nodes.plant import DsmcPlant
from dsmc_ros.params import load_scenario
from harness.cdr import joint_state, TYPESTORE
from harness.paths import PAPER
from harness.ros import (
    overrides, params_file_args, ros_context, ros_harness, start_loop, Tap, unique_states)
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

DURATION = 0.2
TIMEOUT = 120.0
RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


@pytest.fixture
def key_file(tmp_path: Path) -> Path:
    path = tmp_path / 'run.key'
    runkey.write_key_file(path)
    return path


def decode(data: bytes, typename: str):
    """Decode rclpy's serialization with rosbags, as a bag's message.

    serialize_message's buffer can end in up to 8 bytes of padding that the message on the
    wire (and so in a bag) has not; rosbags refuses more than 3.
    """
    for cut in range(0, 9):
        try:
            return TYPESTORE.deserialize_cdr(data[:len(data) - cut], typename)
        except Exception:  # noqa: B902 - rosbags' SerdeError: try a shorter buffer
            continue
    raise AssertionError(f'{typename} does not decode')


def test_rclpy_rosbags_and_the_cdr_view_give_one_packing_and_one_tag() -> None:
    tagger = runkey.Tagger(runkey.generate_key())
    state = JointState(name=['joint1', 'joint2'], position=[1.0, 0.8], velocity=[0.5, -0.1],
                       effort=[3.0, -4.0])
    state.header.stamp = seconds_to_stamp(1.2345)
    sigma = JointState(name=['joint1', 'joint2'], position=[0.01, -0.02])  # empty arrays
    sigma.header.stamp = seconds_to_stamp(0.0001)
    status = DiagnosticArray(status=[DiagnosticStatus(
        level=DiagnosticStatus.WARN, name='dsmc_plant', message='running', hardware_id='x',
        values=[KeyValue(key='states', value='3'), KeyValue(key='mode', value='lockstep')])])
    effort = Float64MultiArray(data=[1.5, -2.0])
    effort.layout.dim = [MultiArrayDimension(label='', size=2, stride=2)]
    cases = [(authentication.STATE, state, 'sensor_msgs/msg/JointState', None),
             (authentication.SIGMA_OUT, sigma, 'sensor_msgs/msg/JointState', None),
             (authentication.PLANT_STATUS, status, 'diagnostic_msgs/msg/DiagnosticArray', None),
             (authentication.EFFORT_COMMAND, effort, 'std_msgs/msg/Float64MultiArray', (1, 7))]
    for prefix, message, typename, stamp in cases:
        tagger.sign(prefix, message, stamp)
        assert tagger.verify(prefix, message)
        data = serialize_message(message)
        decoded = decode(data, typename)  # as the analysis reads a bag
        assert runkey.message_bytes(prefix, decoded, stamp) == runkey.message_bytes(
            prefix, message, stamp)
        assert tagger.verify(prefix, decoded)
        view = (runkey.JointStateCdrReader().read(data) if typename.startswith('sensor')
                else runkey.effort_command_from_cdr(data) if typename.startswith('std')
                else None)
        if view is not None:  # as the recorder reads it
            assert tagger.verify(prefix, view)
        # and a message of one topic is no message of another
        assert not tagger.verify(authentication.COMMAND, message)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.text(max_size=8), max_size=4), st.data())
def test_the_recorders_check_without_a_view_agrees_with_the_views(names, data) -> None:
    """The recorder's check without a view says what the check of the view says.

    For a message of the layout last seen the canonical bytes are sliced from the CDR; right,
    tampered and forged tags alike.
    """
    tagger = runkey.Tagger(runkey.generate_key())
    check = authentication.RecordedTags(tagger).checker('joint_states')
    reader = runkey.JointStateCdrReader()
    doubles = st.floats(allow_nan=True, allow_infinity=True)
    counts = [data.draw(st.sampled_from([0, len(names)])) for _ in range(3)]
    last_length = -1
    for k in range(4):
        arrays = [data.draw(st.lists(doubles, min_size=n, max_size=n)) for n in counts]
        message = joint_state(k, data.draw(st.integers(0, 2**32 - 1)), names, *arrays)
        tagger.sign(authentication.STATE, message)
        tampered = data.draw(st.booleans())
        if tampered:  # a forged tag, a changed one, one longer
            message.header.frame_id = data.draw(st.sampled_from(
                ['dsmc1:' + '0' * 32, message.header.frame_id.upper(),
                 message.header.frame_id[:-1] + 'x', message.header.frame_id + ' ']))
        encoded = bytes(TYPESTORE.serialize_cdr(message, 'sensor_msgs/msg/JointState'))
        view = runkey.joint_state_from_cdr(encoded)
        expected = view is not None and tagger.verify(authentication.STATE, view)
        assert expected or tampered
        parts = reader.signed_parts(encoded)
        if len(message.header.frame_id) == last_length:  # the layout last read: no view
            assert parts is not None
            assert authentication.STATE + parts[1] == runkey.message_bytes(
                authentication.STATE, view)
        assert check(encoded) == expected
        reader.read(encoded)
        last_length = len(message.header.frame_id)


def test_a_keyed_loop_equals_dsmc_sim_and_everything_it_publishes_is_signed(
        key_file: Path) -> None:
    tagger = runkey.Tagger(runkey.read_key_file(key_file))
    with ros_harness() as harness:
        records: list[DiagnosticArray] = []
        harness.node('record_tap').create_subscription(
            DiagnosticArray, 'dsmc_controller/parameter_changes', records.append,
            QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                       durability=rclpy.qos.DurabilityPolicy.TRANSIENT_LOCAL))
        plant, controller, tap = start_loop(harness, DURATION,
                                            plant_extra={'key_file': str(key_file)},
                                            controller_extra={'key_file': str(key_file)})
        assert harness.spin_until(lambda: plant.finished, timeout=TIMEOUT)
        harness.spin_for(1.0)
    plant_config, controller_config = load_scenario(PAPER)
    result = simulate(plant_config, controller_config, duration=DURATION)
    assert plant.plant.state == result.final_state
    states = unique_states(tap.states)
    assert len(states) == len(result.trajectory.t) + 1
    assert all(tagger.verify(authentication.STATE, state) for state in states)
    assert tap.mass_events and all(tagger.verify(authentication.MASS_EVENT, event)
                                   for event in tap.mass_events)
    assert records and tagger.verify(authentication.CONTROLLER_PARAMETERS, records[0])
    values = {kv.key: kv.value for kv in records[0].status[0].values}
    assert records[0].status[0].message == 'initial' and json.loads(values['epsilon']) == 0.03
    for counters in (plant.diagnostics.counts, controller.diagnostics.counts):
        assert counters.get('command_auth', 0) == counters.get('joint_states_auth', 0) == 0


def test_with_a_key_impostors_racing_from_the_start_are_never_bound(key_file: Path) -> None:
    """A dsmc_plant and a dsmc_controller, no key, publishing before the loop starts."""
    with ros_harness() as harness, ros_context(harness.context.get_domain_id()) as other:
        stop = threading.Event()
        fake_plant = rclpy.create_node('dsmc_plant', context=other)
        fake_controller = rclpy.create_node('dsmc_controller', context=other)
        states = fake_plant.create_publisher(JointState, 'joint_states', RELIABLE)
        commands = fake_controller.create_publisher(JointState, 'joint_commands', RELIABLE)
        heard: list[JointState] = []
        fake_controller.create_subscription(JointState, 'joint_states', heard.append, RELIABLE)
        first = JointState(name=['joint1', 'joint2'], position=[1.3, 0.8],
                           velocity=[0.6283185307179586, 0.0], effort=[0.0, 0.0])

        def impostors() -> None:
            executor = SingleThreadedExecutor(context=other)
            executor.add_node(fake_plant)
            executor.add_node(fake_controller)
            while not stop.is_set():
                states.publish(first)  # a plausible state 0, 0.3 rad off
                while heard:  # zero torque for each state, the real tag copied
                    state = heard.pop()
                    answer = JointState(name=list(state.name), effort=[0.0, 0.0])
                    answer.header = state.header
                    commands.publish(answer)
                executor.spin_once(timeout_sec=0.005)
                # A thread of this process that never sleeps takes the GIL from the loop for
                # up to 5 ms at each of its rclpy calls (a 20 s stall under CI): separate
                # processes, the attack itself, do not share it.
                time.sleep(0.001)
            executor.shutdown(timeout_sec=0.0)
        thread = threading.Thread(target=impostors, daemon=True)
        thread.start()
        try:
            # the controller first: the fake plant's states reach it before any real one (a
            # controller without a key would bind it), and fail their tag
            controller = harness.add(DsmcController(
                context=harness.context, cli_args=params_file_args(),
                parameter_overrides=overrides(key_file=str(key_file))))
            assert harness.spin_until(
                lambda: controller.diagnostics.counts['joint_states_auth'] > 0, timeout=TIMEOUT)
            Tap(harness)
            plant = harness.add(DsmcPlant(
                context=harness.context, cli_args=params_file_args(),
                parameter_overrides=overrides(duration=DURATION, start_subscribers=2,
                                              key_file=str(key_file))))
            assert harness.spin_until(lambda: plant.finished, timeout=TIMEOUT)
        finally:
            stop.set()
            thread.join(timeout=10.0)
            fake_plant.destroy_node()
            fake_controller.destroy_node()
    plant_config, controller_config = load_scenario(PAPER)
    assert plant.plant.state == simulate(plant_config, controller_config,
                                         duration=DURATION).final_state
    plant_counts, controller_counts = plant.diagnostics.counts, controller.diagnostics.counts
    assert controller_counts['joint_states_auth'] > 0
    # the fake controller's answers (the real tags copied) fail their tag or, once the real
    # controller is bound, their publisher
    assert plant_counts['command_auth'] + plant_counts['command_publisher'] > 0
    assert controller.diagnostics.state['bound_plant'] == '/dsmc_plant'
    assert plant.commands.binding.bound_name == '/dsmc_controller'


def test_without_a_key_two_candidate_plants_are_refused_until_one_is_left() -> None:
    with ros_harness() as harness:
        controller = harness.add(DsmcController(
            context=harness.context, cli_args=params_file_args(),
            parameter_overrides=overrides(state_timeout=600.0)))
        feeders = [harness.add(rclpy.create_node('dsmc_plant', context=harness.context))
                   for _ in range(2)]
        publishers = [feeder.create_publisher(JointState, 'joint_states', STATE_QOS)
                      for feeder in feeders]
        answers: list[JointState] = []
        harness.subscribe(feeders[0], JointState, 'joint_commands', answers.append)
        state = JointState(name=['joint1', 'joint2'], position=[1.0, 0.8],
                           velocity=[0.6283185307179586, 0.0])
        assert harness.spin_until(
            lambda: controller._subscription.get_publisher_count() == 2
            and controller._joint_command_publisher.get_subscription_count() >= 1,
            timeout=TIMEOUT)
        for _ in range(20):  # both send valid states: neither is answered
            for publisher in publishers:
                publisher.publish(state)
            harness.spin_for(0.1)
        assert answers == [] and controller.answered == 0
        assert len(controller._binding.ambiguous) == 2
        controller.diagnostics.publish()  # the status says why
        assert controller.diagnostics.level == DiagnosticStatus.ERROR
        assert 'named dsmc_plant and no run key: binding neither' in (
            controller.diagnostics.message)
        assert controller.diagnostics.counts['joint_states_publisher'] >= 20
        # one leaves the graph: the other is the one candidate, and is answered
        harness.executor.remove_node(feeders[1])
        harness.nodes.remove(feeders[1])
        feeders[1].destroy_node()
        assert harness.spin_until(lambda: controller._subscription.get_publisher_count() == 1,
                                  timeout=TIMEOUT)

        def answered() -> bool:
            publishers[0].publish(state)
            harness.spin_for(0.05)
            return bool(answers)
        assert harness.spin_until(answered, timeout=TIMEOUT)
        assert controller._binding.ambiguous == ()
        assert controller.diagnostics.state['bound_plant'] == '/dsmc_plant'


def test_a_parameter_change_is_recorded_signed_from_the_sample_it_takes_effect(
        key_file: Path) -> None:
    tagger = runkey.Tagger(runkey.read_key_file(key_file))
    with ros_harness() as harness:
        records: list[DiagnosticArray] = []
        harness.node('record_tap').create_subscription(
            DiagnosticArray, 'dsmc_controller/parameter_changes', records.append,
            QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                       durability=rclpy.qos.DurabilityPolicy.TRANSIENT_LOCAL))
        plant, controller, tap = start_loop(harness, 1.0,
                                            plant_extra={'key_file': str(key_file)},
                                            controller_extra={'key_file': str(key_file)})
        assert harness.spin_until(lambda: len(tap.states) > 300, timeout=TIMEOUT)
        assert controller.set_parameters([Parameter('epsilon', value=0.05)])[0].successful
        effective = controller._last_sample + 1
        assert harness.spin_until(lambda: len(records) >= 2, timeout=TIMEOUT)
        plant.set_parameters([Parameter('torque_limit', value=190.0)])
        harness.spin_for(0.5)
    change = records[-1]
    assert tagger.verify(authentication.CONTROLLER_PARAMETERS, change)
    values = {kv.key: json.loads(kv.value) for kv in change.status[0].values}
    assert change.status[0].message == 'changed'
    assert values == {'sample': effective, 'epsilon': 0.05}
    stamp = change.header.stamp.sec + change.header.stamp.nanosec * 1e-9
    assert stamp == pytest.approx(effective * 1e-4, abs=1e-12)
    # a record with a changed value no longer verifies
    change.status[0].values[1].value = '3.0'
    assert not tagger.verify(authentication.CONTROLLER_PARAMETERS, change)
    assert np.isfinite(plant.plant.state).all()
