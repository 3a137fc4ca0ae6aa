"""Realtime mode with the ros2_control command convention (effort_commands, unstamped).

Commands come as std_msgs/Float64MultiArray at the controller's own rate, not one per state:
the plant holds the latest one, applies zero torque (status ERROR) once none came for
command_timeout, and recovers when they return.
"""
from __future__ import annotations

import time

from dsmc_ros.nodes.plant import DsmcPlant
from harness.paths import REALTIME
from harness.ros import overrides, params_file_args, ros_harness
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray


def test_realtime_watchdog_zero_torque_then_recovery():
    with ros_harness() as harness:
        plant = harness.add(DsmcPlant(
            context=harness.context, cli_args=params_file_args(REALTIME),
            parameter_overrides=overrides(duration=30.0, command_timeout=0.2,
                                          command_interface='effort_commands')))
        tester = harness.node('dsmc_controller')
        states: list[JointState] = []
        harness.subscribe(tester, JointState, 'joint_states', states.append)
        publisher = tester.create_publisher(Float64MultiArray, 'effort_controller/commands', 10)
        command = Float64MultiArray(data=[3.0, -2.0])

        def command_for(seconds: float) -> None:
            deadline = time.monotonic() + seconds
            while time.monotonic() < deadline:
                publisher.publish(command)
                harness.spin_for(0.005)

        assert harness.spin_until(lambda: len(states) >= 1, timeout=20.0)
        command_for(0.5)  # the first command answers state 0: the clock starts
        assert len(states) > 100
        assert list(states[-1].effort) == [3.0, -2.0]  # the command is applied (held)
        assert plant.diagnostics.counts['command_timeouts'] == 0
        harness.spin_for(0.6)  # silence beyond command_timeout
        assert list(states[-1].effort) == [0.0, 0.0]  # the documented safe torque
        assert plant.diagnostics.counts['command_timeouts'] == 1
        # zero torque: status ERROR at once
        assert plant.diagnostics.level == plant.diagnostics.ERROR_LEVEL
        before = len(states)
        command_for(0.5)
        assert list(states[-1].effort) == [3.0, -2.0]  # recovered
        assert plant.diagnostics.level == plant.diagnostics.OK_LEVEL
        command_for(0.3)
        assert plant.diagnostics.counts['command_timeouts'] == 1  # no more timeouts
        assert len(states) > before and not plant.finished
        # simulation time advanced one sample per published state, never held in realtime
        stamps = [s.header.stamp.sec + 1e-9 * s.header.stamp.nanosec for s in states]
        assert all(b > a for a, b in zip(stamps, stamps[1:]))
