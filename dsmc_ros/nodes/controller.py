"""`controller_node` (node `dsmc_controller`): the paper's DSMC as a live, tunable ROS 2 node.

Subscribes `joint_states` (sensor_msgs/JointState, matched by joint name), computes tau(k) with
the law of the `law` parameter (eq. (28) by default, or (16), (13)) through
dsmc_ros.laws.DiscreteSlidingModeController, and publishes per answered state:

- `effort_controller/commands` (std_msgs/Float64MultiArray): tau(k) [N m], in `joints` order;
- `~/reference` (sensor_msgs/JointState): qd(k) [rad], dqd(k) [rad/s], ddqd(k) [rad/s^2];
- `~/sliding_surface` (sensor_msgs/JointState): position = sigma(k) [rad] per joint;

both stamped with the stamp of the state they answer. Gains are ROS parameters, validated on
set and applied from the next sample on. Bad states are rejected (counted on /diagnostics)
and never reach the law; a non-finite torque is never published (counted as
`non_finite_output`; the law's state stays that of the last answered sample).

Stale input: with no valid joint_states for `state_timeout` (wall time) the controller stops
commanding (WARN on /diagnostics, `state_timeouts` counted) and forgets e(k-1); the next valid
state starts it afresh. A stream that comes back at an earlier sample than the last answered
one is a restarted plant: it is answered once a new subscription of the command topic has
matched (until then its states go unanswered and the lockstep plant re-publishes them), so no
answer gets lost, or arrives late and is applied by the plant to a later sample.
"""
from __future__ import annotations

import math
import time
from typing import Any

from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.event_handler import PublisherEventCallbacks, QoSPublisherMatchedInfo
from rclpy.executors import ExternalShutdownException
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from .glue import (
    check_parameters, CountedParametersNode, plain_value, stamp_to_seconds, STATE_QOS,
    STREAM_QOS)
from .waitset import HotSubscription, ManualCallbackGroup, spin_hot
from ..core.laws import DiscreteSlidingModeController
from ..core.reference import ReferenceTable
from ..core.simulation import make_controller
from ..interface import CONTROLLER_NODE, EFFORT_COMMANDS, JOINT_STATES, REFERENCE, SLIDING_SURFACE
from ..params import (
    controller_config, controller_gains, CONTROLLER_PARAMETERS, nominal_from, reference_from)

_GAIN_NAMES = {'law', 'eta_eq', 'eta_sm', 'epsilon', 'lambda', 'torque_limit'}
_REFERENCE_NAMES = {'reference_offset', 'reference_amplitude', 'reference_frequency',
                    'reference_phase'}
_NOMINAL_NAMES = {'nominal_m1', 'nominal_m2', 'nominal_l1', 'nominal_l2', 'nominal_g'}
_GRID_TOLERANCE = 1e-3
"""A stamp must lie within 0.1 % of a sample of the Ts grid (else sample_time mismatches)."""


class DsmcController(CountedParametersNode):
    """The controller node: one answer (command, reference, sigma) per accepted state."""

    def __init__(self, **node_options: Any) -> None:
        super().__init__(CONTROLLER_NODE, CONTROLLER_PARAMETERS, **node_options)
        config = controller_config(self._values)
        self.joints = config.joints
        self.sample_time = config.sample_time
        self.state_timeout = config.state_timeout
        self.reference = config.reference
        self.reference_table = ReferenceTable(config.reference, config.sample_time)
        self.controller: DiscreteSlidingModeController = make_controller(config)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)

        self._command_matches = 0  # command subscriptions matched so far (DDS total count)
        self._matches_answered = 0  # ... when the last state was answered
        self._command_publisher = self.create_publisher(
            Float64MultiArray, EFFORT_COMMANDS.name, STREAM_QOS,
            event_callbacks=PublisherEventCallbacks(matched=self._on_command_matched))
        self._reference_publisher = self.create_publisher(
            JointState, REFERENCE.published_as, STREAM_QOS)
        self._sigma_publisher = self.create_publisher(
            JointState, SLIDING_SURFACE.published_as, STREAM_QOS)
        # joint_states is the hot path: served by spin_hot's private wait set, not the executor
        self._subscription = self.create_subscription(
            JointState, JOINT_STATES.name, self._on_joint_state, STATE_QOS,
            callback_group=ManualCallbackGroup())
        self.hot = HotSubscription(self._subscription, self)
        self._command = Float64MultiArray()
        self._reference_message = JointState(name=list(self.joints))
        self._sigma_message = JointState(name=list(self.joints))
        self._last_sample: int | None = None
        self._known_names: list[str] = []
        self._known_indices: list[int] = []
        self._last_valid_wall = time.monotonic()
        self._stale = True  # nothing received yet: the first state starts the controller
        self.answered = 0
        self._start_subscribers = config.start_subscribers
        self._outputs_matched = False
        self._watchdog = self.create_timer(min(0.1, self.state_timeout / 4.0), self._watch)
        self.diagnostics.set_status(self.diagnostics.level, 'waiting for joint_states')
        self.get_logger().info(
            f'law {config.gains.law.value} eq. {config.gains.law.equation}, '
            f'Ts = {self.sample_time:g} s, joints {", ".join(self.joints)}')

    # -- parameters -------------------------------------------------------------------------

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        result = check_parameters(self._specs, parameters)
        if result.successful:
            proposed = dict(self._values)
            proposed.update({p.name: plain_value(p.value) for p in parameters})
            try:  # cross-field checks, exactly as the next sample will use them
                controller_gains(proposed)
                reference_from(proposed)
                nominal_from(proposed)
            except ValueError as error:
                result = SetParametersResult(successful=False, reason=str(error))
        return result

    def _after_set_parameters(self, parameters: list[Parameter]) -> None:
        names = {p.name for p in parameters}
        self._values.update({p.name: plain_value(p.value) for p in parameters
                             if p.name in self._specs})
        if names & _GAIN_NAMES:
            self.controller.gains = controller_gains(self._values)
        if names & _REFERENCE_NAMES:
            self.reference = reference_from(self._values)
            self.reference_table = ReferenceTable(self.reference, self.sample_time)
        if names & _NOMINAL_NAMES:
            self.controller.set_nominal(nominal_from(self._values))
        if 'state_timeout' in names:
            self.state_timeout = float(self._values['state_timeout'])
        changed = ', '.join(f'{p.name} = {plain_value(p.value)}' for p in parameters)
        self.get_logger().info(f'parameters changed: {changed} (from the next sample on)')

    # -- state input ------------------------------------------------------------------------

    def _read_state(self, message: JointState) -> tuple[str, str] | tuple[list[float], ...]:
        """Return (q, dq) in `joints` order, or (counter, reason) of a rejection."""
        names = message.name
        count = len(names)
        if count == 0:
            return 'joint_states_empty', 'joint_states has no joint names'
        if len(message.position) != count or len(message.velocity) != count:
            return ('joint_states_length',
                    f'joint_states arrays differ in length: {count} names, '
                    f'{len(message.position)} positions, {len(message.velocity)} velocities')
        if len(message.effort) not in (0, count):
            return ('joint_states_length',
                    f'joint_states has {len(message.effort)} efforts for {count} names')
        if names != self._known_names:  # the plant sends the same names every sample
            try:
                indices = [names.index(joint) for joint in self.joints]
            except ValueError:
                missing = [joint for joint in self.joints if joint not in names]
                return ('joint_states_names',
                        f'joint_states lacks joint(s) {", ".join(missing)} (got {names})')
            if len(set(names)) != count:
                return 'joint_states_names', f'joint_states repeats a joint name: {names}'
            self._known_names, self._known_indices = list(names), indices
        first, second = self._known_indices
        position, velocity = message.position, message.velocity
        q = [position[first], position[second]]
        dq = [velocity[first], velocity[second]]
        if not (math.isfinite(q[0]) and math.isfinite(q[1]) and math.isfinite(dq[0])
                and math.isfinite(dq[1])):
            return 'joint_states_non_finite', f'non-finite position or velocity: {q}, {dq}'
        return q, dq

    def _outputs_ready(self) -> bool:
        """Return True once the plant (and a recorder, if awaited) have matched our outputs."""
        wanted = self._start_subscribers
        self._outputs_matched = (
            self._command_publisher.get_subscription_count() >= wanted
            and self._reference_publisher.get_subscription_count() >= wanted - 1
            and self._sigma_publisher.get_subscription_count() >= wanted - 1)
        if not self._outputs_matched:
            self.get_logger().info(
                f'waiting for {wanted} subscriber(s) of the command topic before answering',
                throttle_duration_sec=2.0)
        return self._outputs_matched

    def _on_joint_state(self, message: JointState) -> None:
        if not self._outputs_matched and not self._outputs_ready():
            return  # unanswered: the lockstep plant re-publishes this state after its timeout
        state = self._read_state(message)
        if isinstance(state[0], str):
            self.diagnostics.reject(*state)
            return
        q, dq = state
        t = stamp_to_seconds(message.header.stamp)
        sample = round(t / self.sample_time)
        if abs(t / self.sample_time - sample) > _GRID_TOLERANCE:
            self.diagnostics.reject(
                'joint_states_stamp', f'stamp {t:.9f} s is not on the Ts = '
                f'{self.sample_time:g} s grid (does sample_time match the plant?)')
            return
        if not self._stale and self._last_sample is not None and sample <= self._last_sample:
            self.diagnostics.reject(
                'joint_states_stamp', f'stamp of sample {sample} is not newer than the last '
                f'answered sample {self._last_sample} (repeated or backwards)')
            return
        controller = self.controller
        kept = (controller.previous_q, controller.previous_error)
        starting = self._stale or not controller.started
        if (starting and self._last_sample is not None and sample <= self._last_sample
                and self._command_matches == self._matches_answered):
            # A stream from an earlier sample after state_timeout: a restarted plant. Until
            # its command subscription has matched, an answer could be lost or come late,
            # after the plant re-published the state and got a second answer: the plant
            # would apply that one to its next sample. Unanswered, it re-publishes the state.
            self.get_logger().info(
                f"joint_states restart at sample {sample}: waiting for the new plant's "
                'command subscription before answering', throttle_duration_sec=2.0)
            return
        table = self.reference_table
        if starting:
            controller.start(q, dq, table.at(sample - 1)[:2])
        qd1, qd2, dqd1, dqd2, ddqd1, ddqd2 = table.at(sample)
        next_qd1, next_qd2 = table.at(sample + 1)[:2]
        tau1, tau2, sigma1, sigma2 = controller.update(q[0], q[1], qd1, qd2,
                                                       next_qd1, next_qd2)
        if not all(math.isfinite(v) for v in (tau1, tau2, sigma1, sigma2)):
            # as for every rejection, the state is unchanged: q(k-1), e(k-1) of the last
            # answered sample (or none yet), as if this message had never come
            controller.previous_q, controller.previous_error = kept
            self.diagnostics.reject('non_finite_output', f'law gave tau = ({tau1}, {tau2}): '
                                    'not published; state kept')
            return
        if starting:
            if self.answered:
                self.get_logger().info(f'joint_states back: restarting at sample {sample}')
            self._stale = False
            self.diagnostics.set_status(self.diagnostics.OK_LEVEL, 'running')
        self._last_sample = sample
        self._last_valid_wall = time.monotonic()
        self._matches_answered = self._command_matches
        self._command.data = [tau1, tau2]
        self._command_publisher.publish(self._command)
        # Nobody listening (no recorder, no plot): skip the serialisation of the two topics
        # analysis uses; a volatile late subscriber would not get old samples anyway.
        if self._reference_publisher.get_subscription_count():
            reference = self._reference_message
            reference.header.stamp = message.header.stamp
            reference.position = [qd1, qd2]
            reference.velocity = [dqd1, dqd2]
            reference.effort = [ddqd1, ddqd2]
            self._reference_publisher.publish(reference)
        if self._sigma_publisher.get_subscription_count():
            sigma = self._sigma_message
            sigma.header.stamp = message.header.stamp
            sigma.position = [sigma1, sigma2]
            self._sigma_publisher.publish(sigma)
        self.answered += 1

    def _on_command_matched(self, info: QoSPublisherMatchedInfo) -> None:
        self._command_matches = info.total_count

    def _watch(self) -> None:
        """Stop commanding (and forget e(k-1)) when joint_states have gone stale."""
        if self._stale:
            return
        silent = time.monotonic() - self._last_valid_wall
        if silent > self.state_timeout:
            self._stale = True
            self.controller.previous_error = None
            self.diagnostics.counts['state_timeouts'] += 1
            self.diagnostics.set_status(
                self.diagnostics.WARN_LEVEL, f'no valid joint_states for {silent:.2f} s')
            self.get_logger().warning(
                f'no valid joint_states for {silent:.2f} s (state_timeout '
                f'{self.state_timeout:g} s): stopped commanding until the plant is back')


def main(args: list[str] | None = None) -> None:
    """Run the controller node until shutdown."""
    rclpy.init(args=args)
    node = None
    try:
        node = DsmcController()
        spin_hot(node, node.hot, done=lambda: False)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
