"""`plant_node` (node `dsmc_plant`): a simulated arm of n joints as a ROS 2 node.

The arm is the robot of its configuration (`plant_config` of its parameters, as `dsmc_sim`
builds it): the paper's two-link arm of eq. (29) in closed form, or a URDF robot under
pinocchio. Publishes `/clock` (rosgraph_msgs/Clock) and `joint_states` (sensor_msgs/JointState,
its `joints`, stamp = simulation time t_k, effort = the torque held over [t_k-1, t_k)) for each
sample k (dsmc_ros.nodes.plant_state), takes the controller's answers (dsmc_ros.nodes.commands:
stamped `joint_commands` by default, one effort per joint, each saturated to its torque limit)
and advances with dsmc_ros.core.simulation.ArmPlant, the RK4 step `dsmc_sim` uses. Its URDF
goes out once on `robot_description` (dsmc_ros.nodes.robot_description), its SHA-256 into the
signed parameter record. Which answer is held over [t_k, t_k+1) is decided by the delay model
of dsmc_ros.core.delay, as in `dsmc_sim`: the answer to state k - `command_delay`, or the last
torque when that answer is missing (a modelled miss, or a real one in realtime mode).

Modes (parameter `mode`):

- `lockstep` (default): publish state k, wait for the answer to it, integrate one sample,
  repeat. Deterministic: equal to `dsmc_sim` to the last bit, delay model included. With no
  answer within `command_timeout` (wall time) the state is re-published and simulation time is
  held (a restarted controller resumes at the same sample). A slow subscriber (a recorder)
  slows the loop and loses nothing: once a subscriber is half of `publish_history` behind in
  acknowledging, the plant waits for it (dsmc_ros.nodes.backpressure).
- `realtime`: the clock starts once sample 0 is published and answered (within
  `start_timeout`, else exit 4). Then a tick every Ts of wall time on absolute deadlines
  (T_k = T_1 + (k - 1) Ts, no drift): at T_k+1 the plant integrates [t_k, t_k+1) with the
  answer that is due (state k - d), or holds the last torque and counts a deadline miss when
  it has not come, and publishes state k+1. With no valid answer for `command_timeout` it
  applies zero torque until answers return, its status ERROR at once; the samples on this
  fallback and their longest stretch are counted (dsmc_bringup fails a run whose stretch
  exceeds `command_timeout`). A tick that starts more than one period late is an overrun: the
  schedule is moved on (the slip is reported) instead of bursting.
  `realtime_priority` and `lock_memory` ask the OS for SCHED_FIFO and mlockall.

The tick schedule, the timing figures (on /diagnostics and in the final line) and the fallback
record: dsmc_ros.nodes.plant_timing.

Payload changes (the configured `MassChange` by the `~/apply_mass_change` service and the
schedule; the paper's arm's live m1, m2): dsmc_ros.nodes.payload. Live parameters:
dsmc_ros.nodes.plant_parameters. The loop settings plant and controller check each other
against (sample_time, joints, torque limits; a disagreement stops both):
dsmc_ros.nodes.handshake.
"""
from __future__ import annotations

from collections.abc import Mapping
import math
import time
from typing import Any, Final

from std_msgs.msg import String
from std_srvs.srv import Trigger

from .authentication import NodeKey, PLANT_PARAMETERS as PARAMETERS_PREFIX, PLANT_STATUS
from .backpressure import ACK_CHECK_PERIOD, Backpressure
from .commands import Answer, CommandInput, COUNTERS as COMMAND_COUNTERS
from .glue import CountedParametersNode, Diagnostics, subscribing_nodes
from .glue import wait_for_acknowledgements
from .handshake import Handshake, LoopSettings
from .parameter_record import ParameterRecord
from .payload import configured_change, Payload
from .plant_parameters import PlantParameters
from .plant_state import diverged, DIVERGENCE_VELOCITY, ROBOT_PARAMETERS, StateOutput
from .plant_timing import FallbackRecord, PlantTiming
from .plant_watchdog import PlantWatchdog
from .presence import Presence
from .process import apply_realtime
from .robot_description import DESCRIPTION_QOS, description_sha256
from .runner import run_node
from .waitset import LoopTimer, WaitSet
from ..core.delay import Applied, CommandPipeline
from ..core.robot_model import MassChange
from ..core.scenario import PlantConfig
from ..core.simulation import ArmPlant
from ..interface import (
    APPLY_MASS_CHANGE_SERVICE, CONTROLLER_LOOP_CONFIG, EXIT_DIVERGED, EXIT_OK,
    EXIT_PEER_MISMATCH, EXIT_START_TIMEOUT, format_done_line, format_progress_line,
    PLANT_LOOP_CONFIG, PLANT_NODE, PLANT_PARAMETER_CHANGES, RECORDER_NODE, ROBOT_DESCRIPTION,
    ROBOT_DESCRIPTION_SHA256)
from ..params import plant_config, PLANT_PARAMETERS, robot_defaults, robot_description_text
from ..params.configs import per_joint_tuple

__all__ = ['DIVERGENCE_VELOCITY', 'DsmcPlant', 'main']
COUNTERS: Final = COMMAND_COUNTERS + (
    'late_answers', 'deadline_misses', 'injected_misses', 'overruns', 'command_timeouts',
    'republished_states', 'diverged')
"""Every counter of the plant's /diagnostics status, zeros included."""
ACK_TIMEOUT: Final = 5.0
"""Longest wait at the end for subscribers to acknowledge the last states [s]."""
START_REPUBLISH_PERIOD: Final = 0.5
"""realtime: re-publish state 0 this often [s] until it is answered."""


class DsmcPlant(PlantParameters, CountedParametersNode):
    """The plant node; `finished` and `exit_code` tell how its run ended."""

    def __init__(self, **node_options: Any) -> None:
        super().__init__(PLANT_NODE, PLANT_PARAMETERS, COUNTERS, late=ROBOT_PARAMETERS,
                         **node_options)
        self.key = NodeKey.from_parameter(self._values['key_file'])
        # built from what the params give, as dsmc_sim builds it: the robot decides the rest
        given = self.given_values()
        self.config = self._configure(given)
        self.declare_late(robot_defaults(PLANT_NODE, given, self.config.robot))
        self.plant = ArmPlant(self.config)
        self.joint_count = count = self.plant.model.joint_count
        self.torque_limits = per_joint_tuple(self.config.torque_limit, count, 'torque_limit')
        """The live torque limit of each joint [N m or N]."""
        self.pipeline = CommandPipeline(self.config.delay, count)
        self._apply_realtime()
        self.lockstep = self.config.mode == 'lockstep'

        self.output = StateOutput(self, self.config.joints, self._values['publish_history'],
                                  self.key)
        self.mass_change: MassChange = configured_change(self.config, self.plant.model)
        """The configured change the schedule and the service apply."""
        self.payload = Payload(self, self.plant, self._values, lambda: self.mass_change,
                               self.key)
        self.commands = CommandInput(
            self, self._values['command_interface'], self.config.joints,
            self._values['controller_name'], self.config.sample_time, self.diagnostics,
            lambda: self.torque_limits, self.key)
        self.diagnostics.sign = lambda array: self.key.sign(PLANT_STATUS, array)
        description = self._describe(self._values)
        self.parameter_record = ParameterRecord(
            self, PLANT_PARAMETER_CHANGES, self.key, PARAMETERS_PREFIX, self.config.sample_time,
            self._values, {ROBOT_DESCRIPTION_SHA256: description_sha256(description)})
        self._description_publisher = self.create_publisher(String, ROBOT_DESCRIPTION.name,
                                                            DESCRIPTION_QOS)
        self._description_publisher.publish(String(data=description))
        self.watchdog = PlantWatchdog(self, self.diagnostics, self.commands.binding,
                                      lambda: self._values['command_timeout'])
        self._service = self.create_service(Trigger, APPLY_MASS_CHANGE_SERVICE,
                                            self.payload.on_apply_mass_change)

        self._phase = 'waiting'  # waiting -> (starting ->) running -> finished
        self._exit_code = EXIT_OK
        self._finish_message = ''
        self._answered = -1  # the last sample an answer was received for
        self._awaiting_since = 0.0  # wall time state k was last (re)published
        self._last_answer_wall = 0.0
        self.backpressure = Backpressure(
            (self.output.state_publisher, self.output.clock_publisher), self.get_logger(),
            self._values['publish_history'])
        self._start_wall = self._progress_wall = time.monotonic()
        self._progress_sample = 0
        self._start_deadline = math.inf
        self.states_published = 0
        self.answers = 0  # distinct states the bound controller answered
        self.timing = PlantTiming(self.config.sample_time, ACK_CHECK_PERIOD)
        self.fallback = FallbackRecord(self.config.sample_time)
        self.payload.publish_event('initial')
        self.handshake = Handshake(self, self._loop_settings(), PLANT_LOOP_CONFIG,
                                   CONTROLLER_LOOP_CONFIG, self._values['controller_name'])
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)

        self.presence = Presence(self)
        self._start_timer = self.create_timer(0.02, self._try_start)
        self._watchdog = LoopTimer(min(0.05, self.config.command_timeout / 2.0), self._watch)
        self.diagnostics.before_publish = self._update_status
        # Every entity exists now: the wait set holds the commands, services and timers.
        self._wait_set = WaitSet(self.context, [self.commands.handle], self)
        self._command_wait_set = WaitSet(self.context, [self.commands.handle])
        self.get_logger().info(
            f'{self.config.mode} mode, joints {", ".join(self.config.joints)}, '
            f'Ts = {self.config.sample_time:g} s, duration '
            f'{self.config.duration:g} s ({self.config.sample_count} samples), command delay '
            f'{self.config.delay.delay} samples, miss probability '
            f'{self.config.delay.miss_probability:g}; '
            f'{self.realtime.describe(self._values["realtime_priority"])}; '
            f'{self.key.describe()}; waiting for '
            f'{self.config.start_subscribers} joint_states subscriber(s) and a controller'
            + (f" and {self._values['start_recorder']}" if self._values['start_recorder'] else ''))

    def _configure(self, values: Mapping[str, Any]) -> PlantConfig:
        """Return the plant's configuration from parameter values (the loader's plant_config)."""
        return plant_config(values)

    def _describe(self, values: Mapping[str, Any]) -> str:
        """Return the URDF text the plant publishes on robot_description."""
        return robot_description_text(values)

    # -- the loop ---------------------------------------------------------------------------

    @property
    def finished(self) -> bool:
        """True once the run has ended (duration reached, diverged, start timeout)."""
        return self._phase == 'finished'

    @property
    def exit_code(self) -> int:
        """The process exit code of the ended run."""
        return self._exit_code

    def _apply_realtime(self) -> None:
        """Ask for the real-time settings (idempotent) and show the result on /diagnostics."""
        self.realtime = apply_realtime(self._values['realtime_priority'],
                                       self._values['lock_memory'])
        self.diagnostics.state['realtime'] = self.realtime.describe(
            self._values['realtime_priority'])

    @property
    def finish_message(self) -> str:
        """Why the run ended ('' while it runs)."""
        return self._finish_message

    def serve(self, timeout_ns: int) -> tuple[bool, bool]:
        """Take commands, run the loop's next step, or wait up to timeout_ns for either.

        Returns:
            (something was handled, a service or timer is ready for the executor)

        """
        if self._watchdog.due() and self.executor_allowed():  # (away from a realtime tick)
            self._watchdog.run()
        ticking = self._phase == 'running' and not self.lockstep
        # A tick takes the answers that came first; otherwise the wait comes first (it returns
        # at once while a command is queued; a take that finds nothing costs as much as one
        # that finds a command).
        handled = self._take_commands() if ticking else False
        if ticking:
            now = time.monotonic()
            if self.timing.due(now):
                self._tick(now)
                return True, False
            timeout_ns = min(timeout_ns, self.timing.nanoseconds_left(now))
        elif self.backpressure.held:
            self._release_held_state()
            return True, False
        busy = False
        if not handled and timeout_ns > 0:
            # A timer or service that may not run now would wake the wait at once, again and
            # again (a spin at real-time priority, which starves the process's own receive
            # threads): close to a tick, wait for the commands alone.
            wait_set = self._wait_set if self.executor_allowed() else self._command_wait_set
            busy = wait_set.wait(timeout_ns)
        if not handled:
            handled = self._take_commands()
        return handled, busy

    def executor_allowed(self) -> bool:
        """Return True if an executor round may run now (runner.spin asks before each).

        A realtime plant keeps the round (a few hundred us) away from its next tick: only with
        `EXECUTOR_SLACK` of a period left. The answers keep arriving meanwhile (in the DDS
        receive threads); they are taken right after the round.
        """
        if self.lockstep or self._phase != 'running':
            return True
        return self.timing.executor_allowed(time.monotonic())

    def _take_commands(self) -> bool:
        if self._phase == 'finished':
            return False
        answers = self.commands.take(self.plant.sample if self.states_published else -1,
                                     self._answered, first_only=self.lockstep)
        for answer in answers:
            self._on_answer(answer)
        return bool(answers)

    def _on_answer(self, answer: Answer) -> None:
        if self.commands.binding.confirm(answer.gid):
            self.diagnostics.state['bound_controller'] = self.commands.binding.bound_name
        self._answered = answer.sample
        self.answers += 1
        self._last_answer_wall = answer.received
        if self._phase == 'running' or self.lockstep:  # not sample 0's wait at the start
            self.timing.answered(answer.sample, answer.received)
        self.watchdog.answered()
        if not self.pipeline.offer(answer.sample, answer.torque):
            self.diagnostics.counts['late_answers'] += 1
            return
        if self._phase == 'starting' and answer.sample == 0:
            self._phase = 'running'
            # Some threads of the process start with the first samples: switch them too.
            self._apply_realtime()
            self.timing.start(answer.received)  # T_1: state 1 is due at once
            self._start_wall = self._progress_wall = time.monotonic()
            self.get_logger().info('sample 0 answered: realtime clock started')
        elif self.lockstep and self._phase == 'running' and answer.sample == self.plant.sample:
            self._step()

    def _step(self) -> None:
        """lockstep: integrate the current sample and publish the next state."""
        torque, source = self.pipeline.apply(self.plant.sample)
        if source is Applied.HOLD_INJECTED:
            self.diagnostics.counts['injected_misses'] += 1
        if not self._advance(torque):
            return
        if not self.backpressure.hold(self.plant.sample):
            self._publish_state()

    def _release_held_state(self) -> None:
        if self.backpressure.release(self.plant.sample):
            self._publish_state()

    def _tick(self, now: float) -> None:
        """realtime: integrate [t_k, t_k+1) with the due answer, publish state k+1."""
        self.diagnostics.counts['overruns'] += self.timing.advance(now)
        torque, source = self.pipeline.apply(self.plant.sample)
        missed = source is Applied.HOLD_MISSED
        if missed:
            self.diagnostics.counts['deadline_misses'] += 1
        elif source is Applied.HOLD_INJECTED:
            self.diagnostics.counts['injected_misses'] += 1
        silent = now - self._last_answer_wall
        zero_torque = silent > self._values['command_timeout']
        if zero_torque:
            torque = (0.0,) * self.joint_count
            self.watchdog.zero_torque(silent)
        self.fallback.applied(missed or zero_torque, zero_torque, now)
        if self._advance(torque):
            self.timing.ticked(time.monotonic())
            self._publish_state()

    def _advance(self, torque: tuple[float, ...]) -> bool:
        """Integrate one sample with `torque`; False (and finished) once the run has ended."""
        if self.plant.mass_change_due:
            self.payload.apply('scheduled')
        state = self.plant.advance(*torque)
        self.output.hold(torque)
        count = self.joint_count
        if diverged(state, count):
            self.diagnostics.counts['diverged'] += 1
            self.diagnostics.set_status(Diagnostics.ERROR_LEVEL, 'state diverged')
            self._finish(EXIT_DIVERGED, f'state diverged at sample {self.plant.sample} '
                         f'(q = {state[:count]}, dq = {state[count:]}); stopped, nothing '
                         'published')
            return False
        if self.plant.finished:
            self._publish_state()
            self._finish(EXIT_OK, 'duration reached')
            return False
        self._report_progress()
        return True

    # -- start, progress, finish ------------------------------------------------------------

    def _try_start(self) -> None:
        """Start once the controller (and a recorder, if awaited) have matched."""
        wanted = self.config.start_subscribers
        others = wanted - 1
        if (self.output.state_publisher.get_subscription_count() < wanted
                or self.commands.subscription.get_publisher_count() < 1
                or self.output.clock_publisher.get_subscription_count() < others
                or self.payload.publisher.get_subscription_count() < others):
            return
        if (others or self._values['start_recorder']) and not self._recorders_take_states():
            return
        self._start_timer.cancel()
        self._start_wall = self._progress_wall = time.monotonic()
        self._last_answer_wall = time.monotonic()
        self.get_logger().info('controller found: starting')
        if self.lockstep:
            self._phase = 'running'
        else:
            self._phase = 'starting'
            self._start_deadline = time.monotonic() + self._values['start_timeout']
        self._publish_state()

    def _recorders_take_states(self) -> bool:
        """Return True if the awaited recorder takes the states (and /clock, mass_change).

        Else a stranger's subscriptions (one named like the controller, subscribed as a
        recorder is) make up the count: the bag lacked the first 720 states in CI. With
        `start_recorder` that node must subscribe all three (the graph shows an endpoint once
        matched); without, every dsmc_recorder on /clock must subscribe joint_states too.
        """
        state, clock, payload = (self.output.state_publisher, self.output.clock_publisher,
                                 self.payload.publisher)
        name = self._values['start_recorder']
        if not name:
            return (subscribing_nodes(self, clock, RECORDER_NODE)
                    <= subscribing_nodes(self, state, RECORDER_NODE))
        return all(subscribing_nodes(self, publisher, name)
                   for publisher in (state, clock, payload))

    def _report_progress(self) -> None:
        now = time.monotonic()
        if now - self._progress_wall < 1.0:
            return
        rate = (self.plant.sample - self._progress_sample) / (now - self._progress_wall)
        print(format_progress_line(self.plant.time, self.config.duration, rate), flush=True)
        self._progress_wall = now
        self._progress_sample = self.plant.sample

    def _finish(self, code: int, message: str) -> None:
        if self._phase == 'finished':
            return
        self._phase = 'finished'
        self._exit_code = code
        self._finish_message = message
        self._watchdog.cancel()
        self._start_timer.cancel()
        log = self.get_logger().info if code == EXIT_OK else self.get_logger().error
        log(message)

    def timing_fields(self) -> dict[str, str]:
        """Return the timing figures (also of the final line and /diagnostics) as text."""
        fields = self.timing.fields(self.config.mode, self.states_published,
                                    self.diagnostics.counts, self.realtime)
        fields['answers'] = str(self.answers)
        fields.update(self.fallback.fields())
        fields['command_timeout_s'] = repr(float(self._values['command_timeout']))
        return fields

    def _loop_settings(self) -> LoopSettings:
        """Return what a controller must agree with (dsmc_ros.nodes.handshake)."""
        return LoopSettings('plant', self.config.sample_time, tuple(self.config.joints),
                            self.torque_limits, self.config.mode)

    def wrap_up(self, reason: str) -> None:
        """Publish the final status, wait for the last states to be acknowledged, report."""
        if self.exit_code == EXIT_PEER_MISMATCH:
            self.handshake.linger()
        if self._phase != 'finished':
            self._finish(EXIT_OK, f'{reason} at sample {self.plant.sample}')
        self.diagnostics.publish()
        wait_for_acknowledgements(
            self, (self.output.state_publisher, self.output.clock_publisher,
                   self.payload.publisher, self._description_publisher), ACK_TIMEOUT)
        self.commands.close()
        self.handshake.close()
        self.presence.close()
        wall = time.monotonic() - self._start_wall
        fields = self.timing_fields()
        summary = (f'{self._finish_message}: {self.plant.sample} samples, t = '
                   f'{self.plant.time:.4f} s, {wall:.2f} s wall, '
                   f'{self.plant.sample / max(wall, 1e-9):.1f} samples/s, counters '
                   f'{dict(self.diagnostics.counts)}')
        (self.get_logger().info if self._exit_code == EXIT_OK else
         self.get_logger().error)(summary)
        print(format_done_line(self._exit_code, self.plant.sample, wall,
                               self.diagnostics.counts['overruns'], fields), flush=True)

    # -- state output and watchdog ----------------------------------------------------------

    def _publish_state(self) -> None:
        """Publish /clock and joint_states for the current sample k."""
        message = self.output.prepare(self.plant.time, self.plant.state)
        now = time.monotonic()
        self._awaiting_since = now
        if self.timing.published(self.plant.sample, now):
            self.states_published += 1
        self.output.state_publisher.publish(message)

    def _watch(self) -> None:
        """Watchdog: the lockstep answer that does not come, the realtime start that does not."""
        now = time.monotonic()
        self.commands.binding.check_graph()
        mismatch = self.handshake.check()
        if mismatch is not None:
            self._finish(EXIT_PEER_MISMATCH, mismatch)
            return
        if self._phase == 'starting':
            if now >= self._start_deadline:
                # two controllers without a run key: the answer came, and was refused
                ambiguity = self.commands.binding.ambiguity()
                hint = (f'{ambiguity}; stop one, or give both nodes a run key' if ambiguity
                        else 'is the controller running with the same sample_time?')
                self._finish(EXIT_START_TIMEOUT, 'sample 0 was not answered within '
                             f'start_timeout ({self._values["start_timeout"]:g} s): {hint}')
            elif now - self._awaiting_since >= START_REPUBLISH_PERIOD:
                self.diagnostics.counts['republished_states'] += 1
                self._publish_state()
            return
        if not self.lockstep or self._phase != 'running' or self.backpressure.held:
            return
        if self._answered >= self.plant.sample:
            return
        silent = now - self._awaiting_since
        if silent < self._values['command_timeout']:
            return
        self.watchdog.time_held(silent, self.plant.sample)
        self._publish_state()

    def _update_status(self) -> None:
        """Put the timing figures and the arm's speed on /diagnostics."""
        state = self.diagnostics.state
        fields = self.timing_fields()
        # counters are on /diagnostics already, and the full real-time description stays
        for key in ('realtime', 'memory', *self.diagnostics.counts):
            fields.pop(key, None)
        state.update(fields)
        state['latency_histogram'] = self.timing.latency.to_text()
        state['jitter_histogram'] = self.timing.jitter.to_text()
        state['sample'] = str(self.plant.sample)
        speed = max([abs(v) for v in self.plant.state[self.joint_count:]])
        self.watchdog.update_status(self._phase == 'running', speed,
                                    self._values['velocity_warn_bound'])


def main(args: list[str] | None = None) -> int:
    """Run the plant until its duration is reached or it is stopped; return the exit code."""
    return run_node(DsmcPlant, PLANT_NODE, args)


if __name__ == '__main__':
    raise SystemExit(main())
