"""Plant and controller agree on the loop or stop; a controller behind a realtime plant catches up.

In-process, against running nodes: the loop settings each side publishes on `~/loop_config`
(dsmc_ros.nodes.handshake) end a node that disagrees with its peer (sample_time, joints, a
controller torque limit above the plant's) with EXIT_PEER_MISMATCH and a line naming both
values; a stranger's settings, or two candidates, end nothing. A controller that fell behind a
realtime plant resynchronises to its newest state instead of rejecting it forever.
"""
from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray
from dsmc_ros.interface import EXIT_PEER_MISMATCH
from dsmc_ros.nodes.handshake import CONFIG_QOS, disagreements, LoopSettings
from harness.ros import ros_harness
from nodes.test_bad_inputs import ControllerRig, PlantRig, state_message, TIMEOUT
from rclpy.node import Node
from rclpy.parameter import Parameter

JOINTS = ('joint1', 'joint2')
PLANT = LoopSettings('plant', 1e-4, JOINTS, (200.0, 200.0), 'lockstep')
CONTROLLER = LoopSettings('controller', 1e-4, JOINTS, (150.0, 150.0))


def publish_settings(node: Node, topic: str, settings: LoopSettings) -> None:
    """Publish `settings` on `topic` as the node of that name does (latched)."""
    publisher = node.create_publisher(DiagnosticArray, topic, CONFIG_QOS)
    publisher.publish(DiagnosticArray(status=[settings.to_status(
        node.get_fully_qualified_name())]))


def test_disagreements_name_both_values_and_agreeing_settings_have_none():
    assert disagreements(PLANT, CONTROLLER) == []
    # the order of the joints does not matter: they are matched by name
    reordered = LoopSettings('controller', 1e-4, ('joint2', 'joint1'), (150.0, 100.0))
    assert disagreements(PLANT, reordered) == []
    slower = LoopSettings('plant', 1e-3, JOINTS, (200.0, 200.0), 'realtime')
    assert disagreements(slower, CONTROLLER) == [
        'sample_time differs: dsmc_plant 0.001 s, dsmc_controller 0.0001 s']
    other = LoopSettings('controller', 1e-4, ('joint1', 'elbow'), (150.0, 150.0))
    assert disagreements(PLANT, other) == [
        'joints differ: dsmc_plant [joint1, joint2], dsmc_controller [joint1, elbow]']
    strong = LoopSettings('controller', 1e-4, JOINTS, (150.0, 1e6))
    assert disagreements(PLANT, strong) == [
        'the controller may command more torque than the plant accepts: joint2 '
        'dsmc_controller torque_limit 1e+06 N m > dsmc_plant torque_limit 200 N m']
    # round trip through the message, and what is not a loop_config status
    for settings in (PLANT, CONTROLLER, slower, other):
        assert LoopSettings.from_status(settings.to_status('/x')) == settings
    status = PLANT.to_status('/x')
    status.values[1].value = 'nan'
    assert LoopSettings.from_status(status) is None


def test_a_controller_stops_when_its_plant_runs_another_sample_time():
    with ros_harness() as harness:
        rig = ControllerRig(harness)
        rig.send_good()
        # the feeder is the dsmc_plant node: its settings count
        publish_settings(rig.feeder, 'dsmc_plant/loop_config',
                         LoopSettings('plant', 1e-3, JOINTS, (200.0, 200.0), 'lockstep'))
        node = rig.node
        assert harness.spin_until(lambda: node.finished, timeout=TIMEOUT)
        assert node.exit_code == EXIT_PEER_MISMATCH == 6
        assert node.finish_message == (
            'sample_time differs: dsmc_plant 0.001 s, dsmc_controller 0.0001 s: start both '
            'with the same params file')


def test_a_strangers_settings_and_two_candidates_stop_nothing():
    with ros_harness() as harness:
        rig = ControllerRig(harness)
        rig.send_good()
        wrong = LoopSettings('plant', 1e-3, ('a', 'b'), (1.0, 1.0), 'lockstep')
        # a node of another name: not the plant's settings
        publish_settings(harness.node('stranger'), 'dsmc_plant/loop_config', wrong)
        harness.spin_for(1.0)
        assert not rig.node.finished
        # two nodes named like the plant publish settings: neither is chosen
        publish_settings(rig.feeder, 'dsmc_plant/loop_config', PLANT)
        publish_settings(harness.node('dsmc_plant'), 'dsmc_plant/loop_config', wrong)
        harness.spin_for(1.5)
        assert not rig.node.finished
        assert rig.node.handshake.peer is None
        rig.send_good()
        rig.finish({})


def test_a_plant_stops_when_its_controller_may_command_more_than_it_accepts():
    with ros_harness() as harness:
        rig = PlantRig(harness)
        rig.send_good()
        publish_settings(rig.driver, 'dsmc_controller/loop_config',
                         LoopSettings('controller', 1e-4, JOINTS, (1e6, 1e6)))
        node = rig.node
        assert harness.spin_until(lambda: node.finished, timeout=TIMEOUT)
        assert node.exit_code == EXIT_PEER_MISMATCH
        assert node.finish_message.startswith(
            'the controller may command more torque than the plant accepts: joint1 '
            'dsmc_controller torque_limit 1e+06 N m > dsmc_plant torque_limit 200 N m')


def test_live_torque_limits_are_refused_where_the_peer_would_saturate_them():
    with ros_harness() as harness:
        rig = ControllerRig(harness)
        publish_settings(rig.feeder, 'dsmc_plant/loop_config', PLANT)
        node = rig.node
        assert harness.spin_until(lambda: node.handshake.peer == PLANT, timeout=TIMEOUT)
        result = node.set_parameters([Parameter('torque_limit', value=1e6)])[0]
        assert not result.successful
        assert result.reason == ("torque_limit 1e+06 N m is above the plant's torque_limit "
                                 '(joint1 200 N m, joint2 200 N m): its commands would be '
                                 'saturated')
        assert node.set_parameters([Parameter('torque_limit', value=200.0)])[0].successful
        # its new settings are published: a plant would see the new limit
        assert node.handshake.mine.torque_limits == (200.0, 200.0)
    with ros_harness() as harness:
        rig = PlantRig(harness)
        publish_settings(rig.driver, 'dsmc_controller/loop_config', CONTROLLER)
        node = rig.node
        assert harness.spin_until(lambda: node.handshake.peer == CONTROLLER, timeout=TIMEOUT)
        result = node.set_parameters([Parameter('torque_limit', value=100.0)])[0]
        assert not result.successful and "controller's torque_limit" in result.reason
        assert node.set_parameters([Parameter('torque_limit', value=150.0)])[0].successful
        assert not node.finished


def restart_twin(rig: ControllerRig) -> None:
    """Restart the twin's law at the next measured state (a resync does, like a gap)."""
    rig.twin.controller.previous_error = None


def test_a_controller_behind_a_realtime_plant_resynchronises_and_catches_up():
    with ros_harness() as harness:
        rig = ControllerRig(harness)
        publish_settings(rig.feeder, 'dsmc_plant/loop_config',
                         LoopSettings('plant', 1e-4, JOINTS, (200.0, 200.0), 'realtime'))
        assert harness.spin_until(lambda: rig.node.realtime_plant, timeout=TIMEOUT)
        for _ in range(5):
            rig.send_good()
        # the controller was away (paused) 0.5 s: the plant moved on 5,000 samples
        time.sleep(0.5)
        rig.next_sample += 3000
        restart_twin(rig)
        rig.send_good()
        rig.send_good()
        # a jump far beyond what the wall time allows is still a forged stamp
        sample = rig.next_sample + 1_000_000
        q, dq = rig.good_state(sample)
        rig.send_bad(state_message(sample, JOINTS, q, dq), 'joint_states_stamp')
        # a burst of 50 queued states (a controller a little behind): every one is answered,
        # in order, by the law going on (the twin agrees), no resynchronisation
        first = rig.next_sample
        expected = []
        for sample in range(first, first + 50):
            q, dq = rig.good_state(sample)
            rig.publisher.publish(state_message(sample, JOINTS, q, dq))
            expected.append(rig.twin.answer(sample, q, dq))
        answered = len(rig.answered)
        assert harness.spin_until(lambda: len(rig.answered) == answered + 50, timeout=TIMEOUT)
        assert rig.answered[answered:] == list(range(first, first + 50))
        assert rig.commands[-50:] == expected
        rig.next_sample += 50
        rig.good_count += 50
        rig.finish({'joint_states_stamp': 1, 'resyncs': 1})


def test_a_lockstep_plant_never_runs_ahead_so_a_jump_stays_rejected():
    with ros_harness() as harness:
        rig = ControllerRig(harness)
        publish_settings(rig.feeder, 'dsmc_plant/loop_config', PLANT)
        assert harness.spin_until(lambda: rig.node.handshake.peer == PLANT, timeout=TIMEOUT)
        for _ in range(5):
            rig.send_good()
        time.sleep(0.5)
        sample = rig.next_sample + 3000
        q, dq = rig.good_state(sample)
        rig.send_bad(state_message(sample, JOINTS, q, dq), 'joint_states_stamp')
        rig.finish({'joint_states_stamp': 1})
