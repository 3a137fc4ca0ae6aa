"""`plant_node` (node `dsmc_plant`): the simulated two-link arm of eq. (29) as a ROS 2 node.

Publishes `/clock` (rosgraph_msgs/Clock) and `joint_states` (sensor_msgs/JointState, stamp =
simulation time t_k, effort = the torque held over [t_k-1, t_k)) for each sample k, takes
`effort_controller/commands` (std_msgs/Float64MultiArray, `joints` order) and advances with
dsmc_ros.simulation.ArmPlant, the same RK4 step `dsmc_sim` uses.

Modes (parameter `mode`):

- `lockstep` (default): publish state k, wait for the command that answers it, integrate one
  sample, repeat. Deterministic and as fast as the loop allows. With no valid command within
  `command_timeout` (wall time) the state is re-published and simulation time is held: a
  frozen simulation is the safe state, and a restarted controller resumes at the same sample.
- `realtime`: a wall-clock timer at 1/Ts applies the latest valid command, as a ros2_control
  hardware loop does; with none newer than `command_timeout` it applies zero torque (the
  documented safe torque) until commands return. Late ticks are counted as overruns.

Payload: m1, m2 are live parameters; `~/apply_mass_change` (std_srvs/Trigger) applies
`mass_change_m1`, `mass_change_m2` now, and the scheduled change at `mass_change_time` goes
through the same path. Every change is logged, appears on /parameter_events and is published
on `~/mass_change` (diagnostic_msgs/DiagnosticArray, stamp = simulation time).
"""
from __future__ import annotations

import math
import sys
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.parameter import Parameter
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from .glue import (
    check_parameters, CountedParametersNode, Diagnostics, EVENT_QOS, plain_value,
    seconds_to_stamp, STATE_QOS, STREAM_QOS)
from .waitset import HotSubscription, ManualCallbackGroup, spin_hot
from ..core.simulation import ArmPlant
from ..interface import (
    APPLY_MASS_CHANGE_SERVICE, CLOCK, EFFORT_COMMANDS, EXIT_DIVERGED, EXIT_OK,
    format_done_line, format_progress_line, JOINT_STATES, MASS_CHANGE, PLANT_NODE)
from ..params import plant_config, PLANT_PARAMETERS

DIVERGENCE_VELOCITY = 1e4
"""|dq| [rad/s] beyond which the simulation is declared diverged and the plant stops."""


class DsmcPlant(CountedParametersNode):
    """The plant node. `finished` completes with the process exit code."""

    def __init__(self, **node_options: Any) -> None:
        super().__init__(PLANT_NODE, PLANT_PARAMETERS, **node_options)
        self.config = plant_config(self._values)
        self.plant = ArmPlant(self.config)
        self.finished: Future = Future()
        self._mass_source = 'parameter'
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)

        self._clock_publisher = self.create_publisher(Clock, CLOCK.name, STREAM_QOS)
        self._state_publisher = self.create_publisher(
            JointState, JOINT_STATES.name, STREAM_QOS)
        self._mass_publisher = self.create_publisher(
            DiagnosticArray, MASS_CHANGE.published_as, EVENT_QOS)
        # In lockstep the command is the hot path, served by spin_hot's private wait set; in
        # realtime mode the executor serves it between timer ticks.
        lockstep = self.config.mode == 'lockstep'
        self._command_subscription = self.create_subscription(
            Float64MultiArray, EFFORT_COMMANDS.name, self._on_command, STATE_QOS,
            callback_group=ManualCallbackGroup() if lockstep else None)
        self.hot = HotSubscription(self._command_subscription, self) if lockstep \
            else None
        self._service = self.create_service(Trigger, APPLY_MASS_CHANGE_SERVICE,
                                            self._on_apply_mass_change)

        self._state_message = JointState(name=list(self.config.joints), position=[0.0, 0.0],
                                         velocity=[0.0, 0.0], effort=[0.0, 0.0])
        self._clock_message = Clock()
        self._applied_torque = (0.0, 0.0)
        self._latest_command: tuple[float, float] | None = None
        self._latest_command_wall = 0.0
        self._waiting = False
        self._started = False
        self._published_wall = 0.0
        self._start_wall = 0.0
        self._progress_wall = 0.0
        self._progress_sample = 0
        self._watchdog_tripped = False
        self.overruns = 0
        self._publish_mass_event('initial')

        self._start_timer = self.create_timer(0.02, self._try_start)
        # Every timer exists before the loop starts: the hot wait set includes them all.
        self._watchdog_timer = self.create_timer(
            min(0.05, self.config.command_timeout / 2.0), self._watch_lockstep) \
            if lockstep else None
        self._tick_timer = None
        self.get_logger().info(
            f'{self.config.mode} mode, Ts = {self.config.sample_time:g} s, duration '
            f'{self.config.duration:g} s ({self.config.sample_count} samples), waiting for '
            f'{self.config.start_subscribers} joint_states subscriber(s) and a controller')

    # -- start, progress, finish ------------------------------------------------------------

    def _try_start(self) -> None:
        wanted = self.config.start_subscribers
        others = wanted - 1
        if (self._state_publisher.get_subscription_count() < wanted
                or self._command_subscription.get_publisher_count() < 1
                or self._clock_publisher.get_subscription_count() < others
                or self._mass_publisher.get_subscription_count() < others):
            return
        self._start_timer.cancel()
        self._started = True
        self._start_wall = self._progress_wall = time.monotonic()
        self.get_logger().info('controller found: starting')
        if self.config.mode == 'lockstep':
            self._publish_state()
        else:
            self._next_tick = time.monotonic()
            self._tick_timer = self.create_timer(self.config.sample_time, self._tick)

    def _report_progress(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._progress_wall < 1.0:
            return
        elapsed = max(now - self._progress_wall, 1e-9)
        rate = (self.plant.sample - self._progress_sample) / elapsed
        print(format_progress_line(self.plant.time, self.config.duration, rate), flush=True)
        self._progress_wall = now
        self._progress_sample = self.plant.sample

    def _finish(self, code: int, message: str) -> None:
        if self.finished.done():
            return
        for timer in (self._watchdog_timer, self._tick_timer):
            if timer is not None:
                timer.cancel()
        self._waiting = False
        wall = time.monotonic() - self._start_wall
        summary = (f'{message}: {self.plant.sample} samples, t = {self.plant.time:.4f} s, '
                   f'{wall:.2f} s wall, {self.plant.sample / max(wall, 1e-9):.1f} samples/s, '
                   f'{self.overruns} overruns, rejected {dict(self.diagnostics.counts)}')
        if code == EXIT_OK:
            self.get_logger().info(summary)
        else:
            self.get_logger().error(summary)
        print(format_done_line(code, self.plant.sample, wall, self.overruns), flush=True)
        self.diagnostics.publish()
        self.finished.set_result(code)

    # -- state output -----------------------------------------------------------------------

    def _publish_state(self) -> None:
        """Publish /clock and joint_states for the current sample k."""
        q1, q2, dq1, dq2 = self.plant.state
        stamp = seconds_to_stamp(self.plant.time)
        if self._clock_publisher.get_subscription_count():  # else nobody needs the time
            self._clock_message.clock = stamp
            self._clock_publisher.publish(self._clock_message)
        message = self._state_message
        message.header.stamp = stamp
        # in place: the arrays exist (set in __init__), writing items skips a conversion
        position, velocity, effort = message.position, message.velocity, message.effort
        position[0], position[1] = q1, q2
        velocity[0], velocity[1] = dq1, dq2
        effort[0], effort[1] = self._applied_torque
        self._published_wall = time.monotonic()
        self._waiting = True
        self._state_publisher.publish(message)

    def _advance(self, tau1: float, tau2: float) -> bool:
        """Integrate one sample; publish the next state. False once the run has ended."""
        if self.plant.mass_change_due:
            self._change_masses(self.config.mass_change_m1, self.config.mass_change_m2,
                                'scheduled')
        q1, q2, dq1, dq2 = self.plant.advance(tau1, tau2)
        self._applied_torque = (tau1, tau2)
        if not (math.isfinite(q1) and math.isfinite(q2) and abs(dq1) < DIVERGENCE_VELOCITY
                and abs(dq2) < DIVERGENCE_VELOCITY):
            self.diagnostics.counts['diverged'] += 1
            self.diagnostics.set_status(Diagnostics.ERROR_LEVEL, 'state diverged')
            self._finish(EXIT_DIVERGED, f'state diverged at sample {self.plant.sample} '
                         f'(q = ({q1}, {q2}), dq = ({dq1}, {dq2})); stopped, nothing published')
            return False
        self._publish_state()
        if self.plant.finished:
            self._finish(EXIT_OK, 'duration reached')
            return False
        self._report_progress()
        return True

    # -- command input ----------------------------------------------------------------------

    def _read_command(self, message: Float64MultiArray) -> tuple[float, float] | None:
        data = message.data
        if len(data) != 2:
            self.diagnostics.reject('command_length', f'effort command has {len(data)} values, '
                                    f'expected 2 ({", ".join(self.config.joints)})')
            return None
        tau1, tau2 = float(data[0]), float(data[1])
        if not (math.isfinite(tau1) and math.isfinite(tau2)):
            self.diagnostics.reject('command_non_finite', f'non-finite effort ({tau1}, {tau2})')
            return None
        limit = self._values['torque_limit']
        if abs(tau1) > limit or abs(tau2) > limit:
            self.diagnostics.reject('command_limit', f'effort ({tau1}, {tau2}) beyond '
                                    f'torque_limit {limit:g} N m')
            return None
        return tau1, tau2

    def _on_command(self, message: Float64MultiArray) -> None:
        command = self._read_command(message)
        if command is None or self.finished.done():
            return
        self._latest_command = command
        self._latest_command_wall = time.monotonic()
        if self._watchdog_tripped:
            self._watchdog_tripped = False
            self.diagnostics.set_status(Diagnostics.OK_LEVEL, 'running')
            self.get_logger().info('commands are back: resuming')
        if self.config.mode != 'lockstep':
            return
        if not self._waiting:
            self.diagnostics.counts['unexpected_commands'] += 1
            return
        self._waiting = False
        self._advance(*command)

    def _watch_lockstep(self) -> None:
        """Watchdog: no command for command_timeout -> hold time, warn, re-publish state k."""
        if not self._waiting or self.finished.done():
            return
        silent = time.monotonic() - self._published_wall
        if silent < self._values['command_timeout']:
            return
        self.diagnostics.counts['command_timeouts'] += 1
        if not self._watchdog_tripped:
            self._watchdog_tripped = True
            self.diagnostics.set_status(Diagnostics.WARN_LEVEL, 'no command: time held')
        self.get_logger().warning(
            f'no valid command for {silent:.2f} s at sample {self.plant.sample}: holding '
            'simulation time and re-publishing the state', throttle_duration_sec=2.0)
        self._publish_state()

    def _tick(self) -> None:
        """Realtime mode: one sample per wall-clock period with the latest valid command."""
        now = time.monotonic()
        late = now - self._next_tick
        if late > self.config.sample_time:
            self.overruns += int(late / self.config.sample_time)
            self._next_tick = now
        self._next_tick += self.config.sample_time
        command = self._latest_command
        if command is None or now - self._latest_command_wall > self._values['command_timeout']:
            if not self._watchdog_tripped and command is not None:
                self.get_logger().warning('no valid command within command_timeout: applying '
                                          'zero torque until commands return')
                self.diagnostics.set_status(Diagnostics.WARN_LEVEL, 'no command: zero torque')
            if command is not None:
                self._watchdog_tripped = True
                self.diagnostics.counts['command_timeouts'] += 1
            command = (0.0, 0.0)
        self._advance(*command)

    # -- payload ----------------------------------------------------------------------------

    def _on_apply_mass_change(self, request: Trigger.Request,
                              response: Trigger.Response) -> Trigger.Response:
        result = self._change_masses(self._values['mass_change_m1'],
                                     self._values['mass_change_m2'], 'service')
        response.success = result.successful
        response.message = (
            f'm1 = {self.plant.arm.m1:g} kg, m2 = {self.plant.arm.m2:g} kg from sample '
            f'{self.plant.sample} (t = {self.plant.time:.4f} s)' if result.successful
            else result.reason)
        return response

    def _change_masses(self, m1: float, m2: float, source: str) -> SetParametersResult:
        """Change the payload (the one path of all changes): parameters, plant, event, log."""
        self._mass_source = source
        try:
            return self.set_parameters_atomically(
                [Parameter('m1', value=m1), Parameter('m2', value=m2)])
        finally:
            self._mass_source = 'parameter'

    def _publish_mass_event(self, source: str) -> None:
        arm = self.plant.arm
        status = DiagnosticStatus(
            level=DiagnosticStatus.OK, name=f'{PLANT_NODE}/payload',
            message=f'mass change ({source})', hardware_id='dsmc_ros',
            values=[KeyValue(key='m1', value=repr(arm.m1)),
                    KeyValue(key='m2', value=repr(arm.m2)),
                    KeyValue(key='source', value=source),
                    KeyValue(key='sample', value=str(self.plant.sample)),
                    KeyValue(key='sim_time', value=repr(self.plant.time))])
        event = DiagnosticArray(status=[status])
        event.header.stamp = seconds_to_stamp(self.plant.time)
        self._mass_publisher.publish(event)

    # -- parameters -------------------------------------------------------------------------

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        return check_parameters(self._specs, parameters)

    def _after_set_parameters(self, parameters: list[Parameter]) -> None:
        self._values.update({p.name: plain_value(p.value) for p in parameters
                             if p.name in self._specs})
        names = {p.name for p in parameters}
        if names & {'m1', 'm2'}:
            self.plant.set_masses(self._values['m1'], self._values['m2'])
            self._publish_mass_event(self._mass_source)
            self.get_logger().info(
                f'payload changed ({self._mass_source}): m1 = {self.plant.arm.m1:g} kg, '
                f'm2 = {self.plant.arm.m2:g} kg from sample {self.plant.sample} '
                f'(t = {self.plant.time:.4f} s)')


def main(args: list[str] | None = None) -> None:
    """Run the plant until the duration is reached; exit 0, or non-zero on divergence."""
    rclpy.init(args=args)
    node = None
    code = EXIT_OK
    try:
        node = DsmcPlant()
        if node.hot is not None:
            spin_hot(node, node.hot, done=node.finished.done)
        else:
            rclpy.spin_until_future_complete(node, node.finished)
        if node.finished.done():
            code = node.finished.result()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    sys.exit(code)


if __name__ == '__main__':
    main()
