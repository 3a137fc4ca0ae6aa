"""Loop integrity in-process: strangers on the domain cannot poison, hijack or stall the loop.

Each test runs the paper's lockstep loop (plant, controller, a tap) while other nodes on the
same domain send well-formed messages from the wrong source at the wrong time, and checks that
the loop still equals dsmc_sim bit for bit (so no foreign message was ever used), that the
nodes counted what they rejected, and that their status said so on /diagnostics.
"""
from __future__ import annotations

from collections.abc import Callable
import os
import re
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from dsmc_ros.core.simulation import simulate
from dsmc_ros.nodes.controller import DsmcController
from dsmc_ros.nodes.glue import EVENT_QOS, stamp_to_seconds
from dsmc_ros.nodes.plant import DsmcPlant
from dsmc_ros.params import load_scenario
from harness.paths import PAPER, ROOT
from harness.processes import LoggedProcess
from harness.ros import (
    Harness, overrides, params_file_args, ros_context, ros_harness, start_loop, unique_states)
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

DURATION = 0.3
"""Simulated time of each loop [s]: 3,000 samples at Ts = 0.1 ms."""
TIMEOUT = 120.0
RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
IMPOSTORS = ROOT / 'test' / 'harness' / 'impostors.py'


class Statuses:
    """Every /diagnostics status the nodes published during a run."""

    def __init__(self, harness: Harness) -> None:
        self.seen: list[DiagnosticStatus] = []
        node = harness.node('status_tap')
        node.create_subscription(DiagnosticArray, '/diagnostics',
                                 lambda m: self.seen.extend(m.status), 100)

    def warned(self, name: str, text: str) -> bool:
        return any(s.name == name and s.level == DiagnosticStatus.WARN and text in s.message
                   for s in self.seen)


class Attacker:
    """Nodes in a context of their own (as another process would be), run by threads."""

    def __init__(self) -> None:
        self._context_manager = ros_context(int(os.environ['ROS_DOMAIN_ID']))
        self.context = None
        self.stop = threading.Event()
        self.sent = 0
        self._threads: list[threading.Thread] = []

    def __enter__(self) -> Attacker:
        self.context = self._context_manager.__enter__()
        return self

    def run(self, body: Callable[[Attacker], None]) -> None:
        """Run body(self) in a thread until `stop` is set."""
        thread = threading.Thread(target=body, args=(self,), daemon=True)
        thread.start()
        self._threads.append(thread)

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        for thread in self._threads:
            thread.join(timeout=10.0)
        self._context_manager.__exit__(*exc)


def run_loop_under_attack(attack: Callable[[Attacker, Harness], None]) -> tuple:
    """Run the paper loop with `attack` started once the loop runs; return the loop's data."""
    with ros_harness() as harness, Attacker() as attacker:
        statuses = Statuses(harness)
        plant, controller, tap = start_loop(harness, DURATION)
        assert harness.spin_until(lambda: len(tap.states) > 50, timeout=TIMEOUT)
        attack(attacker, harness)
        assert harness.spin_until(lambda: plant.finished, timeout=TIMEOUT)
        harness.spin_for(1.5)  # the tap's last messages; a status period
        attacker.stop.set()
        return plant, controller, tap, statuses, attacker


def assert_equals_dsmc_sim(plant, tap=None) -> None:
    """Check that the loop's states (and torques, if tapped) are dsmc_sim's, bit for bit.

    The plant's final state alone already shows it: one foreign torque anywhere changes it.
    """
    plant_config, controller_config = load_scenario(PAPER)
    result = simulate(plant_config, controller_config, duration=DURATION)
    assert plant.plant.state == result.final_state
    if tap is None:
        return
    trajectory = result.trajectory
    samples = len(trajectory.t)
    # the tap hears the forged states too (stamped 100 s): it cannot tell their publisher
    states = unique_states([s for s in tap.states if s.header.stamp.sec < 100])
    assert len(states) == samples + 1
    q = np.array([list(s.position) for s in states[:samples]])
    efforts = np.array([list(s.effort) for s in states[1:samples + 1]])
    assert np.array_equal(q, trajectory.q)
    assert np.array_equal(efforts, trajectory.tau)


def spin_publishing(attacker: Attacker, node, rate: float, publish: Callable[[], None]) -> None:
    """Publish with `publish` at about `rate` per second until the attacker stops."""
    executor = SingleThreadedExecutor(context=attacker.context)
    executor.add_node(node)
    period = 1.0 / rate
    next_time = time.monotonic()
    while not attacker.stop.is_set() and attacker.context.ok():
        publish()
        attacker.sent += 1
        executor.spin_once(timeout_sec=0.0)
        next_time += period
        delay = next_time - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    executor.shutdown(timeout_sec=0.0)


def test_forged_states_from_strangers_and_a_second_dsmc_plant_change_nothing():
    """Attack 1: a joint_states message stamped sec = 100, valid names, finite values."""

    def attack(attacker: Attacker, harness: Harness) -> None:
        for name in ('intruder', 'dsmc_plant'):  # a stranger, and one named like the plant
            node = rclpy.create_node(name, context=attacker.context)
            publisher = node.create_publisher(JointState, 'joint_states', RELIABLE)
            forged = JointState(name=['joint1', 'joint2'], position=[1.0, 0.8],
                                velocity=[0.0, 0.0])
            forged.header.stamp.sec = 100

            def body(attacker: Attacker, node=node, publisher=publisher,
                     forged=forged) -> None:
                spin_publishing(attacker, node, 500.0, lambda: publisher.publish(forged))
            attacker.run(body)

    plant, controller, tap, statuses, attacker = run_loop_under_attack(attack)
    assert plant.exit_code == 0 and attacker.sent > 50
    assert_equals_dsmc_sim(plant, tap)
    counts = controller.diagnostics.counts
    assert counts['joint_states_publisher'] > 0
    # once the plant had ended and its binding was released, the one named like the plant got
    # past the binding, and its forged stamp was refused: no sample 10^6 was ever answered
    assert controller._last_sample <= round(DURATION / 1e-4)
    assert plant.diagnostics.counts['command_timeouts'] == 0
    assert statuses.warned('dsmc_controller', 'from other publishers')


def test_stranger_commands_at_2_khz_never_reach_the_arm():
    """Attack 2: [0, 0] at 2 kHz on effort_controller/commands, and racing stamped answers."""

    def attack(attacker: Attacker, harness: Harness) -> None:
        stranger = rclpy.create_node('stranger', context=attacker.context)
        unstamped = stranger.create_publisher(Float64MultiArray, 'effort_controller/commands',
                                              RELIABLE)
        zero = Float64MultiArray(data=[0.0, 0.0])
        attacker.run(lambda a: spin_publishing(a, stranger, 2000.0,
                                               lambda: unstamped.publish(zero)))
        # one named like the controller, answering every state it sees with zero torque
        impostor = rclpy.create_node('dsmc_controller', context=attacker.context)
        stamped = impostor.create_publisher(JointState, 'joint_commands', RELIABLE)

        def answer(state: JointState) -> None:
            command = JointState(name=['joint1', 'joint2'], effort=[0.0, 0.0])
            command.header.stamp = state.header.stamp
            stamped.publish(command)
            attacker.sent += 1
        impostor.create_subscription(JointState, 'joint_states', answer, RELIABLE)

        def body(attacker: Attacker) -> None:
            executor = SingleThreadedExecutor(context=attacker.context)
            executor.add_node(impostor)
            while not attacker.stop.is_set() and attacker.context.ok():
                executor.spin_once(timeout_sec=0.01)
            executor.shutdown(timeout_sec=0.0)
        attacker.run(body)

    plant, controller, tap, statuses, attacker = run_loop_under_attack(attack)
    assert plant.exit_code == 0 and attacker.sent > 100
    assert_equals_dsmc_sim(plant, tap)  # not one sample got the stranger's torque
    assert plant.diagnostics.counts['command_publisher'] > 0
    assert plant.diagnostics.counts['command_timeouts'] == 0
    assert statuses.warned('dsmc_plant', 'from other publishers')


def test_a_flood_of_bad_states_never_pushes_a_valid_state_out(tmp_path):
    """Attack 5: 10,000 bad joint_states at 7,500 per second (the issue's 7,359/s).

    The flooder is a process of its own, as an attacker is: in this process its publishing
    (and the delivery it does in the publishing thread) took the loop's interpreter lock, and
    under a full suite the loop took fewer than 7,500 messages a second.
    """
    flood = LoggedProcess('flooder', [sys.executable, str(IMPOSTORS), 'flooder'], ROOT,
                          dict(os.environ), tmp_path)
    try:
        plant, controller, tap, statuses, attacker = run_loop_under_attack(
            lambda attacker, harness: None)
    finally:
        flood.stop()
    output = flood.output()
    assert 'impostor: sent 10000' in output, output
    # the whole flood fell within the loop's 3,000 samples
    ended = re.search(r'flood ended at sample (\d+)', output)
    assert ended is not None and int(ended[1]) < round(DURATION / 1e-4), output
    assert plant.exit_code == 0
    # (the test's own tap drowns in the flood: the plant's final state tells)
    assert_equals_dsmc_sim(plant)
    # no valid state was lost: the plant never had to re-publish one
    assert plant.diagnostics.counts['command_timeouts'] == 0
    assert plant.diagnostics.counts['republished_states'] == 0
    assert controller.diagnostics.counts['joint_states_publisher'] > 0


def assert_the_loop_waits_for_its_named_recorder(
        harness: Harness, plant: DsmcPlant, start_recorder: str,
        heard: dict[str, list[JointState]], stranger: str,
        subscribe: Callable[[Harness, str], None]) -> None:
    """Check that nothing reaches the stranger before `start_recorder` subscribes, then all.

    `subscribe(harness, name)` makes a node of that name that appends what it hears to
    `heard[name]`; without `start_recorder` the stranger's subscriptions must start the loop.
    """
    harness.spin_for(3.0)
    if not start_recorder:
        assert heard[stranger], 'the stranger made up the count'
        return
    assert not heard[stranger], 'the loop ran without its recorder'
    subscribe(harness, 'dsmc_recorder')
    assert harness.spin_until(lambda: plant.finished, timeout=TIMEOUT)
    harness.spin_for(0.5)  # the last messages
    samples = sorted({round(stamp_to_seconds(message.header.stamp) / 1e-4)
                      for message in heard['dsmc_recorder']})
    assert samples == list(range(round(DURATION / 1e-4) + 1))  # every one, from sample 0 on


@pytest.mark.parametrize('start_recorder', ['dsmc_recorder', ''])
def test_a_strangers_subscriptions_do_not_start_the_plant_before_its_named_recorder(
        start_recorder: str) -> None:
    """A node named like the controller, subscribed as a recorder is, made up the count.

    With start_subscribers 2 alone the plant started on the controller and the stranger, and
    the bag of dsmc_bringup's run lacked the first 720 states (seen in CI). Without
    `start_recorder` it still does (the second case: what the parameter is for).
    """
    heard: dict[str, list[JointState]] = {'dsmc_controller': [], 'dsmc_recorder': []}

    def subscribe_as_a_recorder(harness: Harness, name: str) -> None:
        node = harness.node(name)
        harness.subscribe(node, JointState, 'joint_states', heard[name].append)
        harness.subscribe(node, Clock, '/clock', lambda message: None)
        harness.subscribe(node, DiagnosticArray, 'dsmc_plant/mass_change', lambda message: None,
                          EVENT_QOS)

    with ros_harness() as harness:
        harness.add(DsmcController(context=harness.context, cli_args=params_file_args()))
        subscribe_as_a_recorder(harness, 'dsmc_controller')  # the stranger
        plant = harness.add(DsmcPlant(
            context=harness.context, cli_args=params_file_args(),
            parameter_overrides=overrides(duration=DURATION, start_subscribers=2,
                                          start_recorder=start_recorder)))
        assert_the_loop_waits_for_its_named_recorder(
            harness, plant, start_recorder, heard, 'dsmc_controller', subscribe_as_a_recorder)


@pytest.mark.parametrize('start_recorder', ['dsmc_recorder', ''])
def test_a_strangers_subscriptions_do_not_let_the_controller_answer_before_its_named_recorder(
        start_recorder: str) -> None:
    """A plot of the controller's topics, started before the run, made up its start count.

    With start_subscribers 2 alone the controller answered once the plant and the stranger
    had matched, and a recorder that matched its topics later lacked those answers. With
    `start_recorder` it answers once a node of that name subscribes all four answer topics,
    so the recorder gets every answer from sample 0; without, the stranger starts it (the
    second case: what the parameter is for).
    """
    heard: dict[str, list[JointState]] = {'plotter': [], 'dsmc_recorder': []}

    def subscribe_the_answers(harness: Harness, name: str) -> None:
        node = harness.node(name)
        harness.subscribe(node, JointState, 'joint_commands', heard[name].append)
        for message_type, topic in ((Float64MultiArray, 'effort_controller/commands'),
                                    (JointState, 'dsmc_controller/reference'),
                                    (JointState, 'dsmc_controller/sliding_surface')):
            harness.subscribe(node, message_type, topic, lambda message: None)

    with ros_harness() as harness:
        subscribe_the_answers(harness, 'plotter')  # the stranger, before the run
        harness.add(DsmcController(
            context=harness.context, cli_args=params_file_args(),
            parameter_overrides=overrides(start_subscribers=2, start_recorder=start_recorder)))
        plant = harness.add(DsmcPlant(context=harness.context, cli_args=params_file_args(),
                                      parameter_overrides=overrides(duration=DURATION)))
        assert_the_loop_waits_for_its_named_recorder(
            harness, plant, start_recorder, heard, 'plotter', subscribe_the_answers)
