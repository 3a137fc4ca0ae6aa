"""`controller_node` (node `dsmc_controller`): the paper's DSMC as a live, tunable ROS 2 node.

Subscribes `joint_states` (sensor_msgs/JointState, matched by joint name), computes tau(k) with
the law of the `law` parameter (eq. (28) by default, or (16), (13)) through
dsmc_ros.core.laws.DiscreteSlidingModeController, and publishes per answered state k, each
stamped with state k's stamp:

- `joint_commands` (sensor_msgs/JointState): effort = tau(k) [N m] by joint name; the stamp
  names the state it answers, and the plant applies it to that state only;
- `effort_controller/commands` (std_msgs/Float64MultiArray): tau(k) in `joints` order, the
  ros2_control convention (unstamped; published only while something subscribes);
- `~/reference` (JointState): qd(k) [rad], dqd(k) [rad/s], ddqd(k) [rad/s^2];
- `~/sliding_surface` (JointState): position = sigma(k) [rad] per joint.

Which states it answers, from which plant, and how it catches up behind a realtime plant:
dsmc_ros.nodes.state_input. Plant and controller check each other's settings (sample_time,
joints, torque limits) and stop on a disagreement: dsmc_ros.nodes.handshake.

Bad states are rejected (counted on /diagnostics) and never reach the law; a non-finite torque
is never published (`non_finite_output`; the law's state stays that of the last answer). The
status turns WARN while |e| exceeds `error_warn_bound` or ||sigma|| exceeds `sigma_warn_bound`.
Gains are ROS parameters, validated on set and applied from the next sample on.
"""
from __future__ import annotations

from collections.abc import Sequence
import math
import time
from typing import Any, Final

from rcl_interfaces.msg import SetParametersResult
from rclpy.event_handler import PublisherEventCallbacks, QoSPublisherMatchedInfo
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from .authentication import (
    COMMAND, CONTROLLER_PARAMETERS as PARAMETERS_PREFIX, CONTROLLER_STATUS, EFFORT_COMMAND,
    NodeKey, REFERENCE_OUT, SIGMA_OUT, STATE)
from .glue import (
    check_parameters, CountedParametersNode, Diagnostics, plain_value, sample_of, stream_qos,
    wait_for_acknowledgements)
from .handshake import Handshake, LoopSettings
from .parameter_record import ParameterRecord
from .presence import Presence
from .process import apply_realtime
from .publisher_take import gid_text
from .runner import run_node
from .state_input import StateInput
from .waitset import WaitSet
from ..core.laws import DiscreteSlidingModeController
from ..core.reference import ReferenceTable
from ..core.simulation import make_controller
from ..interface import (
    CONTROLLER_LOOP_CONFIG, CONTROLLER_NODE, CONTROLLER_PARAMETER_CHANGES, EFFORT_COMMANDS,
    EXIT_OK, EXIT_PEER_MISMATCH, format_controller_done_line, JOINT_COMMANDS, PLANT_LOOP_CONFIG,
    REFERENCE, SLIDING_SURFACE)
from ..params import (
    controller_config, controller_gains, CONTROLLER_PARAMETERS, nominal_from, reference_from)

_GAIN_NAMES: Final = {'law', 'eta_eq', 'eta_sm', 'epsilon', 'lambda', 'torque_limit'}
_REFERENCE_NAMES: Final = {'reference_offset', 'reference_amplitude', 'reference_frequency',
                           'reference_phase'}
_NOMINAL_NAMES: Final = {'nominal_m1', 'nominal_m2', 'nominal_l1', 'nominal_l2', 'nominal_g'}
COUNTERS: Final = (
    'joint_states_empty', 'joint_states_length', 'joint_states_names',
    'joint_states_non_finite', 'joint_states_stamp', 'joint_states_publisher',
    'joint_states_auth', 'non_finite_output', 'state_timeouts', 'republished_states',
    'sample_gaps', 'resyncs')
"""Every counter of the controller's /diagnostics status, zeros included."""
ACK_TIMEOUT: Final = 5.0
"""Longest wait at the end for subscribers to acknowledge the last answers [s]."""


class DsmcController(CountedParametersNode):
    """The controller node: one answer (command, reference, sigma) per accepted state."""

    def __init__(self, **node_options: Any) -> None:
        super().__init__(CONTROLLER_NODE, CONTROLLER_PARAMETERS, COUNTERS, **node_options)
        self.key = NodeKey.from_parameter(self._values['key_file'])
        config = controller_config(self._values)
        self.joints = config.joints
        self.sample_time = config.sample_time
        self.state_timeout = config.state_timeout
        self.reference = config.reference
        self.reference_table = ReferenceTable(config.reference, config.sample_time)
        self.controller: DiscreteSlidingModeController = make_controller(config)
        self.realtime = apply_realtime(self._values['realtime_priority'],
                                       self._values['lock_memory'])
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)

        self._command_matches = 0  # command subscriptions matched so far (DDS total count)
        self._matches_answered = 0  # ... when the last state was answered
        stream = stream_qos(self._values['publish_history'])
        self._joint_command_publisher = self.create_publisher(
            JointState, JOINT_COMMANDS.name, stream,
            event_callbacks=PublisherEventCallbacks(matched=self._on_command_matched))
        self._effort_publisher = self.create_publisher(
            Float64MultiArray, EFFORT_COMMANDS.name, stream)
        self._reference_publisher = self.create_publisher(
            JointState, REFERENCE.published_as, stream)
        self._sigma_publisher = self.create_publisher(
            JointState, SLIDING_SURFACE.published_as, stream)
        self.states = StateInput(self, self.joints, self.sample_time, self._values['plant_name'],
                                 self.diagnostics, lambda: self._values['max_sample_gap'],
                                 lambda: self.realtime_plant, self._authentic,
                                 refuse_two=not self.key.enabled)
        self._subscription = self.states.subscription
        self._binding = self.states.binding
        self._command = JointState(name=list(self.joints), effort=[0.0, 0.0])
        self._effort = Float64MultiArray()
        if self.key.enabled:  # its first dimension's label carries the tag (dsmc_ros.runkey)
            self._effort.layout.dim = [MultiArrayDimension(label='', size=2, stride=2)]
        self._reference_message = JointState(name=list(self.joints))
        self._sigma_message = JointState(name=list(self.joints))
        self._last_sample: int | None = None
        self._last_valid_wall = time.monotonic()
        self._stale = True  # nothing received yet: the first state starts the law
        self.answered = 0
        self.resent = 0
        self._window_error = 0.0
        self._window_sigma = 0.0
        self._foreign_reported = 0
        self._start_subscribers = config.start_subscribers
        self._outputs_matched = False
        self._exit_code = EXIT_OK
        self._finish_message = ''
        self.handshake = Handshake(self, self._loop_settings(), CONTROLLER_LOOP_CONFIG,
                                   PLANT_LOOP_CONFIG, self._values['plant_name'])
        self.presence = Presence(self)
        self._watchdog = self.create_timer(min(0.1, self.state_timeout / 4.0), self._watch)
        self.diagnostics.before_publish = self._update_status
        self.diagnostics.sign = lambda array: self.key.sign(CONTROLLER_STATUS, array)
        self.parameter_record = ParameterRecord(self, CONTROLLER_PARAMETER_CHANGES, self.key,
                                                PARAMETERS_PREFIX, self.sample_time,
                                                self._values)
        self.diagnostics.state['realtime'] = self.realtime.describe(
            self._values['realtime_priority'])
        self.diagnostics.set_status(Diagnostics.OK_LEVEL, 'waiting for joint_states')
        # Every entity exists now: the wait set holds the subscription, services and timers.
        self._wait_set = WaitSet(self.context, [self.states.handle], self)
        self.get_logger().info(
            f'law {config.gains.law.value} eq. {config.gains.law.equation}, '
            f'Ts = {self.sample_time:g} s, joints {", ".join(self.joints)}; '
            f'{self.realtime.describe(self._values["realtime_priority"])}; '
            f'{self.key.describe()}')

    # -- the loop ---------------------------------------------------------------------------

    @property
    def finished(self) -> bool:
        """The controller runs until it is stopped, or until its plant disagrees with it."""
        return self._exit_code != EXIT_OK

    @property
    def exit_code(self) -> int:
        """Exit code when finished: EXIT_PEER_MISMATCH."""
        return self._exit_code

    @property
    def finish_message(self) -> str:
        """Why the controller stopped by itself ('' while it runs)."""
        return self._finish_message

    @property
    def realtime_plant(self) -> bool:
        """True once the plant's settings say it runs on the wall clock (it may run ahead)."""
        peer = self.handshake.peer
        return peer is not None and peer.mode == 'realtime'

    def _loop_settings(self) -> LoopSettings:
        """Return what the plant must agree with (dsmc_ros.nodes.handshake)."""
        return LoopSettings('controller', self.sample_time, tuple(self.joints),
                            (float(self._values['torque_limit']),) * len(self.joints))

    def serve(self, timeout_ns: int) -> tuple[bool, bool]:
        """Answer every queued state (waiting up to timeout_ns for one).

        Returns:
            (a message was handled, a service or timer is ready for the executor)

        """
        handled = self._take_all()
        busy = False
        if not handled and timeout_ns > 0:
            busy = self._wait_set.wait(timeout_ns)
            handled = self._take_all()
        return handled > 0, busy

    def _take_all(self) -> int:
        """Take and handle every queued joint_states message; return how many."""
        count, states = self.states.take_all()
        for message, gid in states:
            self._on_state(message, gid)
        return count

    def wrap_up(self, reason: str) -> None:
        """Publish the final status, wait for the last answers to be acknowledged, report."""
        if self.exit_code == EXIT_PEER_MISMATCH:
            self.handshake.linger()
        self.diagnostics.publish()
        wait_for_acknowledgements(self, (self._joint_command_publisher, self._reference_publisher,
                                  self._sigma_publisher, self._effort_publisher), ACK_TIMEOUT)
        self.states.close()
        self.handshake.close()
        self.presence.close()
        rejected = sum(self.diagnostics.counts[name] for name in COUNTERS
                       if name.startswith(('joint_states', 'non_finite')))
        counts = self.diagnostics.counts
        print(format_controller_done_line(
            self.answered, self.resent,
            {'rejected': rejected, 'resyncs': counts['resyncs'], 'reason': reason.split()[0]}),
            flush=True)
        self.get_logger().info(f'{reason}: answered {self.answered} states '
                               f'({self.resent} answers resent), counters '
                               f'{dict(self.diagnostics.counts)}')

    # -- parameters -------------------------------------------------------------------------

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        result = check_parameters(self._specs, parameters)
        for parameter in parameters:
            refusal = (self.handshake.torque_limit_refusal(parameter.value)
                       if result.successful and parameter.name == 'torque_limit' else None)
            if refusal:
                result = SetParametersResult(successful=False, reason=refusal)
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
        if 'torque_limit' in names:
            self.handshake.publish(self._loop_settings())
        self.parameter_record.changed(
            names, 0 if self._last_sample is None else self._last_sample + 1)
        changed = ', '.join(f'{p.name} = {plain_value(p.value)}' for p in parameters)
        self.get_logger().info(f'parameters changed: {changed} (from the next sample on)')

    # -- state input ------------------------------------------------------------------------

    def _outputs_ready(self) -> bool:
        """Return True once the plant (and a recorder, if awaited) have matched our outputs."""
        wanted = self._start_subscribers
        self._outputs_matched = (
            self._joint_command_publisher.get_subscription_count()
            + self._effort_publisher.get_subscription_count() >= wanted
            and self._reference_publisher.get_subscription_count() >= wanted - 1
            and self._sigma_publisher.get_subscription_count() >= wanted - 1)
        if not self._outputs_matched:
            self.get_logger().info(
                f'waiting for {wanted} subscriber(s) of the command topics before answering',
                throttle_duration_sec=2.0)
        return self._outputs_matched

    def _authentic(self, message: JointState, gid: bytes | None) -> bool:
        """Return True if the state has the run key's tag (or there is no key); count if not."""
        if self.key.verify(STATE, message):
            return True
        self.diagnostics.reject('joint_states_auth', "joint_states without the run key's tag "
                                f'(from gid {gid_text(gid)})')
        return False

    def _on_state(self, message: JointState, gid: bytes | None) -> None:
        if not self._outputs_matched and not self._outputs_ready():
            return  # unanswered: the lockstep plant re-publishes this state after its timeout
        state = self.states.read(message)
        if isinstance(state[0], str):
            self.diagnostics.reject(*state)
            return
        q, dq = state
        sample = sample_of(message.header.stamp, self.sample_time)
        if sample is None:
            self.diagnostics.reject(
                'joint_states_stamp', f'stamp {message.header.stamp.sec}.'
                f'{message.header.stamp.nanosec:09d} s is not on the Ts = '
                f'{self.sample_time:g} s grid (does sample_time match the plant?)')
            return
        kind, why = self.states.classify(sample, self._last_sample, self.controller.started,
                                         self._stale, gid)
        if kind == 'reject':
            self.diagnostics.reject('joint_states_stamp', why)
            return
        if kind == 'resend':
            self._resend(message)
            return
        if (kind == 'start' and self._last_sample is not None and sample <= self._last_sample
                and self._command_matches == self._matches_answered):
            # A restarted plant: until its command subscription has matched, an answer could
            # be lost or come late; unanswered, the lockstep plant re-publishes the state.
            self.get_logger().info(
                f"joint_states restart at sample {sample}: waiting for the new plant's "
                'command subscription before answering', throttle_duration_sec=2.0)
            return
        if kind == 'gap':
            self.diagnostics.counts['sample_gaps'] += 1
            self.get_logger().warning(why, throttle_duration_sec=1.0)
        elif kind == 'resync':
            self.diagnostics.counts['resyncs'] += 1
            self.get_logger().warning(why)
        if self._answer(message, sample, q, dq, restart=kind in ('start', 'gap', 'resync'),
                        gid=gid):
            self.states.answered(sample, restarted=kind == 'start')

    def _answer(self, message: JointState, sample: int, q: Sequence[float],
                dq: Sequence[float], restart: bool, gid: bytes | None) -> bool:
        controller = self.controller
        kept = (controller.previous_q, controller.previous_error)
        table = self.reference_table
        if restart:
            controller.start(q, dq, table.at(sample - 1)[:2])
        qd1, qd2, dqd1, dqd2, ddqd1, ddqd2 = table.at(sample)
        next_qd1, next_qd2 = table.at(sample + 1)[:2]
        tau1, tau2, sigma1, sigma2 = controller.update(q[0], q[1], qd1, qd2,
                                                       next_qd1, next_qd2)
        if not all(math.isfinite(v) for v in (tau1, tau2, sigma1, sigma2)):
            # as for every rejection, the law's state stays that of the last answer
            controller.previous_q, controller.previous_error = kept
            self.diagnostics.reject('non_finite_output', f'law gave tau = ({tau1}, {tau2}): '
                                    'not published; state kept')
            return False
        if self._binding.confirm(gid):
            self.diagnostics.state['bound_plant'] = self._binding.bound_name
        if self._stale:
            if self.answered:
                how = 'restarting' if restart else 'continuing'
                self.get_logger().info(f'joint_states back: {how} at sample {sample}')
            self._stale = False
            self.diagnostics.set_status(Diagnostics.OK_LEVEL, 'running')
        self._last_sample = sample
        self._last_valid_wall = time.monotonic()
        self._matches_answered = self._command_matches
        stamp = message.header.stamp
        key = self.key
        command = self._command
        command.header.stamp = stamp
        command.effort[0], command.effort[1] = tau1, tau2
        key.sign(COMMAND, command)
        self._joint_command_publisher.publish(command)
        if self._effort_publisher.get_subscription_count():
            self._effort.data = [tau1, tau2]
            key.sign(EFFORT_COMMAND, self._effort, (stamp.sec, stamp.nanosec))
            self._effort_publisher.publish(self._effort)
        # Nobody listening (no recorder, no plot): skip the serialisation of the two topics
        # analysis uses; a volatile late subscriber would not get old samples anyway.
        if self._reference_publisher.get_subscription_count():
            reference = self._reference_message
            reference.header.stamp = stamp
            reference.position = [qd1, qd2]
            reference.velocity = [dqd1, dqd2]
            reference.effort = [ddqd1, ddqd2]
            key.sign(REFERENCE_OUT, reference)
            self._reference_publisher.publish(reference)
        if self._sigma_publisher.get_subscription_count():
            sigma = self._sigma_message
            sigma.header.stamp = stamp
            sigma.position = [sigma1, sigma2]
            key.sign(SIGMA_OUT, sigma)
            self._sigma_publisher.publish(sigma)
        self.answered += 1
        error = max(abs(q[0] - qd1), abs(q[1] - qd2))
        if error > self._window_error:
            self._window_error = error
        sigma_norm = math.hypot(sigma1, sigma2)
        if sigma_norm > self._window_sigma:
            self._window_sigma = sigma_norm
        return True

    def _resend(self, message: JointState) -> None:
        """Send the answer to the last answered state again (it was re-published)."""
        self.diagnostics.counts['republished_states'] += 1
        self._last_valid_wall = time.monotonic()
        self._joint_command_publisher.publish(self._command)
        if self._effort_publisher.get_subscription_count():
            self._effort_publisher.publish(self._effort)
        self.resent += 1

    def _on_command_matched(self, info: QoSPublisherMatchedInfo) -> None:
        self._command_matches = info.total_count

    # -- watchdog and status ----------------------------------------------------------------

    def _watch(self) -> None:
        """Go stale (and release the plant) when joint_states have stopped coming."""
        self._binding.check_graph()
        mismatch = self.handshake.check()
        if mismatch is not None and self._exit_code == EXIT_OK:
            self._exit_code = EXIT_PEER_MISMATCH
            self._finish_message = mismatch
            self.diagnostics.set_status(Diagnostics.ERROR_LEVEL, mismatch)
            self.get_logger().error(mismatch)
            return
        if self._stale:
            return
        silent = time.monotonic() - self._last_valid_wall
        if silent > self.state_timeout:
            self._stale = True
            self._binding.release(f'no valid joint_states for {silent:.2f} s')
            self.diagnostics.state['bound_plant'] = ''
            self.diagnostics.counts['state_timeouts'] += 1
            self.diagnostics.set_status(
                Diagnostics.WARN_LEVEL, f'no valid joint_states for {silent:.2f} s')
            self.get_logger().warning(
                f'no valid joint_states for {silent:.2f} s (state_timeout '
                f'{self.state_timeout:g} s): waiting for the plant')

    def _update_status(self) -> None:
        """Set the status for /diagnostics from the last period's error and sigma."""
        state = self.diagnostics.state
        state['answered'] = str(self.answered)
        state['answers_resent'] = str(self.resent)
        state['max_abs_error_last_period'] = f'{self._window_error:.6g}'
        state['max_sigma_norm_last_period'] = f'{self._window_sigma:.6g}'
        foreign = self.diagnostics.counts['joint_states_publisher'] - self._foreign_reported
        self._foreign_reported += foreign
        if not self._stale:
            error_bound = self._values['error_warn_bound']
            sigma_bound = self._values['sigma_warn_bound']
            if foreign:
                self.diagnostics.set_status(
                    Diagnostics.WARN_LEVEL, f'rejected {foreign} joint_states message(s) from '
                    f'other publishers (bound to {self._binding.bound_name or "none yet"})')
            elif self._window_error > error_bound:
                self.diagnostics.set_status(
                    Diagnostics.WARN_LEVEL, f'tracking error {self._window_error:.3g} rad '
                    f'beyond error_warn_bound {error_bound:g} rad')
            elif self._window_sigma > sigma_bound:
                self.diagnostics.set_status(
                    Diagnostics.WARN_LEVEL, f'||sigma|| {self._window_sigma:.3g} rad beyond '
                    f'sigma_warn_bound {sigma_bound:g} rad')
            elif self.answered:
                self.diagnostics.set_status(Diagnostics.OK_LEVEL, 'running')
        if self._binding.ambiguous:  # no key, two plants: neither is answered
            self.diagnostics.set_status(Diagnostics.ERROR_LEVEL, self._binding.ambiguity())
        self._window_error = 0.0
        self._window_sigma = 0.0


def main(args: list[str] | None = None) -> int:
    """Run the controller node until it is stopped; return the exit code."""
    return run_node(DsmcController, CONTROLLER_NODE, args)


if __name__ == '__main__':
    raise SystemExit(main())
