"""`controller_node` (node `dsmc_controller`): the paper's DSMC as a live, tunable ROS 2 node.

Subscribes `joint_states` (sensor_msgs/JointState, its n `joints` matched by name), computes
tau(k) with the law of the `law` parameter (eq. (28) by default, or (16), (13)) through
dsmc_ros.core.laws.DiscreteSlidingModeController, and publishes per answered state k, each
stamped with state k's stamp (dsmc_ros.nodes.controller_outputs): `joint_commands` (the plant
applies it to that state only), `effort_controller/commands` (the ros2_control convention),
`~/reference` and `~/sliding_surface`, n joints each.

The nominal model of laws (13) and (16) (`nominal_model`): the closed form of eq. (29) from
`nominal_m1` ... `nominal_g`, a URDF of the controller's own (`robot_description(_file)`), or
the plant's `robot_description` topic (dsmc_ros.nodes.robot_description: the first text from
the plant, a later different one refused). Until that text has come the controller answers
law (28), which needs no model, and no state of laws (13) and (16).

Which states it answers, from which plant, and how it catches up behind a realtime plant:
dsmc_ros.nodes.state_input. Plant and controller check each other's settings (sample_time,
joints, torque limits) and stop on a disagreement: dsmc_ros.nodes.handshake.

Bad states are rejected (counted on /diagnostics) and never reach the law; a non-finite torque
is never published (`non_finite_output`; the law's state stays that of the last answer). The
status turns WARN while |e| exceeds `error_warn_bound` or ||sigma|| exceeds `sigma_warn_bound`.
Gains are ROS parameters, validated on set and applied from the next sample on.

With `reference_type: joint_trajectory` the reference is the trajectories of
`~/joint_trajectory` and `trajectory_file` instead of the sinusoid, with `~/controller_state`
and `~/trajectory_outcome` (dsmc_ros.nodes.trajectory_input, docs/trajectories.md).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
import math
import time
from typing import Any, Final

from rclpy.event_handler import QoSPublisherMatchedInfo
from sensor_msgs.msg import JointState

from .authentication import (
    CONTROLLER_PARAMETERS as PARAMETERS_PREFIX, CONTROLLER_STATUS, NodeKey, STATE)
from .controller_nominal import nominal_source, NominalModel
from .controller_outputs import AnswerOutput
from .controller_parameters import ControllerParameters
from .glue import CountedParametersNode, Diagnostics, sample_of, wait_for_acknowledgements
from .handshake import Handshake, LoopSettings
from .parameter_record import ParameterRecord
from .presence import Presence
from .process import apply_realtime
from .publisher_take import gid_text
from .runner import run_node
from .state_input import StateInput
from .trajectory_input import (
    attach_trajectory_input, declare_joint_constraints, joint_constraint_overrides,
    TrajectoryInput)
from .waitset import LoopTimer, WaitSet
from ..core.laws import DiscreteSlidingModeController
from ..core.reference import ReferenceTable
from ..core.robot_model import as_robot_model, RobotModel
from ..core.scenario import ControllerConfig
from ..core.simulation import make_controller
from ..interface import (
    CONTROLLER_LOOP_CONFIG, CONTROLLER_NODE, CONTROLLER_PARAMETER_CHANGES, EXIT_OK,
    EXIT_PEER_MISMATCH, format_controller_done_line, PLANT_LOOP_CONFIG)
from ..params import controller_config, CONTROLLER_PARAMETERS, robot_defaults

ROBOT_PARAMETERS: Final = ('joints', 'torque_limit', 'lambda')
"""The controller's parameters whose defaults may come from its robot (declared once known)."""
COUNTERS: Final = (
    'joint_states_empty', 'joint_states_length', 'joint_states_names',
    'joint_states_non_finite', 'joint_states_stamp', 'joint_states_publisher',
    'joint_states_auth', 'non_finite_output', 'state_timeouts', 'republished_states',
    'sample_gaps', 'resyncs')
"""Every counter of the controller's /diagnostics status, zeros included."""
ACK_TIMEOUT: Final = 5.0
"""Longest wait at the end for subscribers to acknowledge the last answers [s]."""
IDLE_WAIT: Final = 0.02
"""Longest wait of `serve` before the loop is configured [s]."""


class DsmcController(ControllerParameters, CountedParametersNode):
    """The controller node: one answer (command, reference, sigma) per accepted state.

    `configured` is False while it waits for the plant's robot_description (its robot gives
    the joints; dsmc_ros.nodes.controller_nominal); everything of the loop exists from then on.
    """

    def __init__(self, **node_options: Any) -> None:
        super().__init__(CONTROLLER_NODE, CONTROLLER_PARAMETERS, COUNTERS,
                         late=ROBOT_PARAMETERS, **node_options)
        self.key = NodeKey.from_parameter(self._values['key_file'])
        self._given = {**self.given_values(), **joint_constraint_overrides(self)}
        self.configured = False
        self.realtime = apply_realtime(self._values['realtime_priority'],
                                       self._values['lock_memory'])
        self.state_timeout = float(self._values['state_timeout'])
        self._command_matches = 0  # command subscriptions matched so far (DDS total count)
        self._matches_answered = 0  # ... when the last state was answered
        self._last_sample: int | None = None
        self._last_valid_wall = time.monotonic()
        self._stale = True  # nothing received yet: the first state starts the law
        self.answered = 0
        self.resent = 0
        self._window_error = 0.0
        self._window_sigma = 0.0
        self._foreign_reported = 0
        self._outputs_matched = False
        self._exit_code = EXIT_OK
        self._finish_message = ''
        self.diagnostics.sign = lambda array: self.key.sign(CONTROLLER_STATUS, array)
        self.diagnostics.state['realtime'] = self.realtime.describe(
            self._values['realtime_priority'])
        self.nominal = NominalModel(self, nominal_source(self._values), self._config_values,
                                    self._configure, self.key, self.diagnostics)
        # the answers' publishers from the start: they are matched when the first state comes
        self.outputs = AnswerOutput(self, self._values['publish_history'], self.key,
                                    self._on_command_matched)
        self._joint_command_publisher = self.outputs.command_publisher
        self._effort_publisher = self.outputs.effort_publisher
        self._reference_publisher = self.outputs.reference_publisher
        self._sigma_publisher = self.outputs.sigma_publisher
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        self.presence = Presence(self)
        self._watchdog = LoopTimer(min(0.1, self.state_timeout / 4.0), self._watch)
        self.diagnostics.before_publish = self._update_status
        if self.nominal.source == 'topic':
            self.diagnostics.set_status(Diagnostics.OK_LEVEL,
                                        "waiting for the plant's robot_description")
            self._idle_wait_set = WaitSet(self.context, [], self)  # services and timers
            self.get_logger().info(
                "nominal model from the plant's robot_description: waiting for it (from "
                f"{self._values['plant_name'] or 'any node'}) before answering; "
                f'{self.key.describe()}')
            self._take_model()
        else:  # built from what the params give, as dsmc_sim builds it
            self._start(self._configure(self._given))

    def _start(self, config: ControllerConfig) -> None:
        """Configure the loop: joints, law, reference, inputs and outputs, settings, record."""
        self.joints = config.joints
        self.joint_count = len(self.joints)
        robot = None if self.nominal.source == 'closed_form' else as_robot_model(config.nominal)
        self.declare_late(robot_defaults(CONTROLLER_NODE, self._given, robot))
        if config.trajectory is not None:
            declare_joint_constraints(self)
        self.sample_time = config.sample_time
        self.reference = config.reference
        self.reference_table = ReferenceTable(config.reference, config.sample_time)
        self.controller: DiscreteSlidingModeController = make_controller(config)
        self.outputs.set_joints(self.joints)
        self.states = StateInput(self, self.joints, self.sample_time, self._values['plant_name'],
                                 self.diagnostics, lambda: self._values['max_sample_gap'],
                                 lambda: self.realtime_plant, self._authentic,
                                 refuse_two=not self.key.enabled)
        self._subscription = self.states.subscription
        self._binding = self.states.binding
        self._start_subscribers = config.start_subscribers
        # joint_trajectory: its input wraps _answer and sets the table at the first state;
        # the sinusoid's path stays as it is
        self.trajectory: TrajectoryInput | None = (
            None if config.trajectory is None else attach_trajectory_input(self, config))
        self.handshake = Handshake(self, self._loop_settings(), CONTROLLER_LOOP_CONFIG,
                                   PLANT_LOOP_CONFIG, self._values['plant_name'])
        self.parameter_record = ParameterRecord(self, CONTROLLER_PARAMETER_CHANGES, self.key,
                                                PARAMETERS_PREFIX, self.sample_time,
                                                self._values)
        self.diagnostics.set_status(Diagnostics.OK_LEVEL, 'waiting for joint_states')
        # Every entity exists now: the wait set holds the subscription, services and timers.
        self._wait_set = WaitSet(self.context, [self.states.handle] + (
            [] if self.trajectory is None else [self.trajectory.handle]), self)
        self.configured = True
        self.get_logger().info(
            f'law {config.gains.law.value} eq. {config.gains.law.equation}, '
            f'Ts = {self.sample_time:g} s, joints {", ".join(self.joints)}, nominal model '
            f'{self.nominal.source}; '
            f'{self.realtime.describe(self._values["realtime_priority"])}; '
            f'{self.key.describe()}')

    def _configure(self, values: Mapping[str, Any], plant_robot: RobotModel | None = None,
                   locked_joints: Mapping[str, float] | None = None) -> ControllerConfig:
        """Return the configuration from parameter values (the loader's controller_config).

        `plant_robot`, `locked_joints`: the plant's robot and the joints it locks, for
        `nominal_model: robot_description` (dsmc_ros.nodes.controller_nominal).
        """
        return controller_config(values, plant_robot, locked_joints)

    def _config_values(self) -> dict[str, Any]:
        """Return the values to configure with: the given ones, and the live ones so far."""
        return {**self._given, **self._values}

    def _take_model(self) -> None:
        """Configure the loop once the plant's robot_description has come (topic)."""
        config = self.nominal.poll()
        if config is not None and not self.configured:
            self._start(config)
            self.get_logger().info(
                f"nominal model: the plant's robot_description ({self.nominal.robot!r}, "
                f'SHA-256 {self.nominal.input.sha256[:16]}...)')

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
        if not self.configured:
            return False
        peer = self.handshake.peer
        return peer is not None and peer.mode == 'realtime'

    def _loop_settings(self) -> LoopSettings:
        """Return what the plant must agree with (dsmc_ros.nodes.handshake)."""
        return LoopSettings('controller', self.sample_time, tuple(self.joints),
                            self.controller.gains.per_joint(self.joint_count).torque_limit)

    def serve(self, timeout_ns: int) -> tuple[bool, bool]:
        """Answer every queued state (waiting up to timeout_ns for one).

        Returns:
            (a message was handled, a service or timer is ready for the executor)

        """
        if self._watchdog.due():
            self._watchdog.run()
        if not self.configured:  # only services and timers (the watchdog takes the text)
            busy = self._idle_wait_set.wait(min(timeout_ns, int(IDLE_WAIT * 1e9)))
            return False, busy
        # Wait first: the wait returns at once while a state is queued, and a take that finds
        # nothing costs as much as one that finds a state (some 20 us in the loop).
        busy = self._wait_set.wait(timeout_ns) if timeout_ns > 0 else False
        return self._take_all() > 0, busy

    def _take_all(self) -> int:
        """Take and handle the queued joint_states messages; return how many.

        Behind a lockstep plant, up to the first state answered (there is one at a time; a
        take after it would find nothing, and a state still queued wakes the next wait).
        """
        first_only = not self.realtime_plant
        total = 0
        while True:
            count, states = self.states.take_all(first_only)
            total += count
            handled = self.answered + self.resent
            for message, gid in states:
                self._on_state(message, gid)
            if not first_only or not count or self.answered + self.resent != handled:
                return total

    def wrap_up(self, reason: str) -> None:
        """Publish the final status, wait for the last answers to be acknowledged, report."""
        if self.configured and self.exit_code == EXIT_PEER_MISMATCH:
            self.handshake.linger()
        self.diagnostics.publish()
        trajectory = getattr(self, 'trajectory', None)
        wait_for_acknowledgements(self, self.outputs.publishers + (
            () if trajectory is None else trajectory.publishers), ACK_TIMEOUT)
        if self.configured:
            self.states.close()
            if trajectory is not None:
                trajectory.close()
            self.handshake.close()
        if self.nominal.input is not None:
            self.nominal.input.close()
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

    # -- state input ------------------------------------------------------------------------

    def _outputs_ready(self) -> bool:
        """Return True once the plant (and a recorder, if awaited) have matched our outputs."""
        wanted = self._start_subscribers
        recorder = self._values['start_recorder']
        self._outputs_matched = self.outputs.matched(wanted) and (
            not recorder or self.outputs.subscribed_by(recorder))
        if not self._outputs_matched:
            self.get_logger().info(
                f'waiting for {wanted} subscriber(s) of the command topics'
                + (f' and {recorder}' if recorder else '') + ' before answering',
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
        count = self.joint_count
        if restart:
            controller.start(q, dq, table.at(sample - 1)[:count])
        row = table.at(sample)  # qd(k), dqd(k), ddqd(k)
        if count == 2:  # the paper's arm: the unrolled law, no packing of arguments
            answer = controller.update(q[0], q[1], row[0], row[1], *table.at(sample + 1)[:2])
        else:
            answer = controller.update(*q, *row[:count], *table.at(sample + 1)[:count])
        if not all(map(math.isfinite, answer)):
            # as for every rejection, the law's state stays that of the last answer
            controller.previous_q, controller.previous_error = kept
            self.diagnostics.reject('non_finite_output', f'law gave tau = {answer[:count]}: '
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
        self.outputs.publish(message.header.stamp, answer, row)
        self.answered += 1
        error = (max(abs(q[0] - row[0]), abs(q[1] - row[1])) if count == 2
                 else max([abs(a - b) for a, b in zip(q, row)]))
        if error > self._window_error:
            self._window_error = error
        sigma_norm = math.hypot(*answer[count:])
        if sigma_norm > self._window_sigma:
            self._window_sigma = sigma_norm
        return True

    def _resend(self, message: JointState) -> None:
        """Send the answer to the last answered state again (it was re-published)."""
        self.diagnostics.counts['republished_states'] += 1
        self._last_valid_wall = time.monotonic()
        self.outputs.resend()
        self.resent += 1

    def _on_command_matched(self, info: QoSPublisherMatchedInfo) -> None:
        self._command_matches = info.total_count

    # -- watchdog and status ----------------------------------------------------------------

    def _watch(self) -> None:
        """Go stale (and release the plant) when joint_states have stopped coming."""
        self._take_model()
        if not self.configured:
            return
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
        if not self.configured:
            return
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
