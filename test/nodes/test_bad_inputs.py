"""Bad inputs against running nodes, in-process: each is rejected and changes nothing.

For every bad input of the fault-tolerance issue, a test node sends it to a running
`dsmc_controller` or `dsmc_plant` and checks that

- nothing answered it: no command, reference or sliding surface from the controller (its
  reference stamps name each state it answered), no new sample from the plant;
- the node's state is unchanged: the next good message gets exactly the answer it would have
  got had the bad one never come (compared with an offline twin of the law, or of the RK4 step,
  fed only the good messages);
- the rejection was counted under its own counter, and the counters appear on /diagnostics
  (diagnostic_msgs/DiagnosticArray, status name = node name);
- a reason was logged (seen on /rosout), throttled per counter.
"""
from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Sequence
import math
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from dsmc_ros.core.integrator import make_plant_step
from dsmc_ros.interface import EXIT_DIVERGED
from dsmc_ros.nodes.controller import DsmcController
from dsmc_ros.nodes.glue import seconds_to_stamp, stamp_to_seconds, STATE_QOS
from dsmc_ros.nodes.plant import DIVERGENCE_VELOCITY, DsmcPlant
from dsmc_ros.params import SPECS
from harness.ros import Harness, LawTwin, overrides, params_file_args, ros_harness
import pytest
from rcl_interfaces.msg import Log
import rclpy
from rclpy.exceptions import ParameterNotDeclaredException
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

NAN = float('nan')
INF = float('inf')
TS = 1e-4
"""Sample time of config/paper.yaml [s]."""
TIMEOUT = 60.0
"""Longest wait for any one condition [s]: generous, the machine is shared and slow."""

EVENT_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)


# --- observing a node from outside --------------------------------------------------------


class Observer:
    """/diagnostics and /rosout as an outside tool sees them."""

    def __init__(self, harness: Harness, node: Any) -> None:
        self.harness = harness
        self.statuses: dict[str, list[DiagnosticStatus]] = {}
        self.logs: list[Log] = []
        node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 100)
        node.create_subscription(Log, '/rosout', self.logs.append, 1000)

    def _on_diagnostics(self, message: DiagnosticArray) -> None:
        for status in message.status:
            self.statuses.setdefault(status.name, []).append(status)

    def latest(self, name: str) -> DiagnosticStatus | None:
        statuses = self.statuses.get(name)
        return statuses[-1] if statuses else None

    def wait_for_counts(self, name: str, expected: dict[str, int]) -> dict[str, str]:
        """Wait until /diagnostics of `name` shows exactly `expected` for each counter."""
        wanted = {key: str(value) for key, value in expected.items()}

        def shown() -> bool:
            status = self.latest(name)
            if status is None:
                return False
            values = {kv.key: kv.value for kv in status.values}
            return all(values.get(key) == value for key, value in wanted.items())

        # counters change only on rejections, so after the next publication it must hold
        assert self.harness.spin_until(shown, timeout=TIMEOUT), (
            f'/diagnostics of {name}: wanted {wanted}, last '
            f'{self.latest(name) and {kv.key: kv.value for kv in self.latest(name).values}}')
        return {kv.key: kv.value for kv in self.latest(name).values}

    def rejection_logs(self, node_name: str, counter: str) -> list[str]:
        """Return the node's /rosout warnings that report a rejection under `counter`.

        A saturated command is counted and logged the same way ('saturated (...').
        """
        return [log.msg for log in self.logs if log.name == node_name
                and log.level == Log.WARN and log.msg.startswith(
                    (f'rejected ({counter}, ', f'saturated ({counter}, '))]


def counter_changes(before: Counter, after: Counter) -> dict[str, int]:
    """Return the counters that changed, with their increase."""
    return {key: after[key] - before[key] for key in set(before) | set(after)
            if after[key] != before[key]}


def nonzero(counts: Counter) -> dict[str, int]:
    """Return the counters that are not zero (every counter is shown, zeros included)."""
    return {key: value for key, value in counts.items() if value}


def check_counted(observer: Observer, node: Any, expected: dict[str, int]) -> dict[str, str]:
    """Check the node counted exactly `expected`, shows it on /diagnostics, logged each."""
    assert nonzero(node.diagnostics.counts) == expected
    name = node.get_name()
    for counter in expected:
        if counter in ('state_timeouts', 'command_timeouts', 'diverged', 'republished_states',
                       'sample_gaps', 'resyncs'):
            continue  # faults, not rejections: logged in their own words
        assert observer.harness.spin_until(
            lambda: observer.rejection_logs(name, counter), timeout=TIMEOUT), (
            f'no logged reason for {counter}')
    everything = dict.fromkeys(node.diagnostics.counts, 0)
    everything.update(expected)
    return observer.wait_for_counts(name, everything)


# --- the controller -----------------------------------------------------------------------

def state_message(sample: float, names: Sequence[str], position: Sequence[float],
                  velocity: Sequence[float], effort: Sequence[float] = ()) -> JointState:
    message = JointState(name=list(names), position=[float(v) for v in position],
                         velocity=[float(v) for v in velocity],
                         effort=[float(v) for v in effort])
    message.header.stamp = seconds_to_stamp(sample * TS)
    return message


class ControllerRig:
    """A running dsmc_controller, a feeder of joint_states and an offline twin of the law.

    The twin gets only the good states, so equal answers after a bad message show that the
    bad message changed nothing in the node (e(k-1), q(k-1), the last sample, the gains).
    """

    JOINTS = ('joint1', 'joint2')

    def __init__(self, harness: Harness, namespace: str = '', **parameters: Any) -> None:
        self.harness = harness
        parameters.setdefault('state_timeout', 600.0)  # a slow machine must not make it stale
        self.node = harness.add(DsmcController(
            context=harness.context, namespace=namespace, cli_args=params_file_args(),
            parameter_overrides=overrides(**parameters)))
        self.twin = LawTwin()
        # the feeder is named like the plant: the controller answers the dsmc_plant only
        self.feeder = harness.add(rclpy.create_node('dsmc_plant', namespace=namespace,
                                                    context=harness.context))
        self.publisher = self.feeder.create_publisher(JointState, 'joint_states', STATE_QOS)
        self.commands: list[list[float]] = []
        self.answered: list[int] = []
        harness.subscribe(self.feeder, Float64MultiArray, 'effort_controller/commands',
                          lambda m: self.commands.append(list(m.data)))
        harness.subscribe(
            self.feeder, JointState, 'dsmc_controller/reference',
            lambda m: self.answered.append(round(stamp_to_seconds(m.header.stamp) / TS)))
        self.observer = Observer(harness, self.feeder)
        node = self.node
        assert harness.spin_until(
            lambda: node._subscription.get_publisher_count() >= 1
            and self.publisher.get_subscription_count() >= 1
            and node._effort_publisher.get_subscription_count() >= 1
            and node._reference_publisher.get_subscription_count() >= 1, timeout=TIMEOUT)
        self.next_sample = 0
        self.good_count = 0

    @property
    def counts(self) -> Counter:
        return Counter(self.node.diagnostics.counts)

    def good_state(self, sample: int) -> tuple[tuple[float, float], tuple[float, float]]:
        """Return a plausible measured state for sample k (a few mrad off the reference)."""
        return ((1.0 + 0.002 * (sample % 5), 0.8 - 0.001 * (sample % 3)),
                (0.6 + 0.01 * (sample % 2), -0.05))

    def send_good(self, q: Sequence[float] | None = None, dq: Sequence[float] | None = None,
                  names: Sequence[str] = JOINTS, order: Sequence[int] | None = None,
                  extra: int = 0) -> list[float]:
        """Send the state of the next sample; return the torque, checked against the twin.

        `order` permutes the joints in the message (the twin gets them in `joints` order);
        `extra` adds joints that are not ours (ros2_control's joint_states carry every joint).
        """
        sample = self.next_sample
        default_q, default_dq = self.good_state(sample)
        q = list(default_q if q is None else q)
        dq = list(default_dq if dq is None else dq)
        order = list(order if order is not None else range(len(names)))
        message_names = [names[i] for i in order] + [f'other{i}' for i in range(extra)]
        message = state_message(sample, message_names, [q[i] for i in order] + [0.5] * extra,
                                [dq[i] for i in order] + [0.0] * extra)
        answered, commanded = len(self.answered), len(self.commands)
        self.publisher.publish(message)
        assert self.harness.spin_until(
            lambda: len(self.answered) > answered and len(self.commands) > commanded,
            timeout=TIMEOUT), f'state of sample {sample} was not answered'
        # exactly one answer, to this state: a bad message before it got none
        assert self.answered[answered:] == [sample]
        assert len(self.commands) == commanded + 1
        expected = self.twin.answer(sample, q, dq)
        assert self.commands[-1] == expected, (sample, self.commands[-1], expected)
        assert all(math.isfinite(v) for v in self.commands[-1])
        self.next_sample += 1
        self.good_count += 1
        return self.commands[-1]

    def send_bad(self, message: JointState, counter: str) -> None:
        """Send a bad message: one rejection under `counter`, no answer, no change."""
        controller = self.node.controller
        before = self.counts
        state = (controller.previous_q, controller.previous_error, self.node._last_sample,
                 controller.gains)
        answered, commanded = len(self.answered), len(self.commands)
        self.publisher.publish(message)
        assert self.harness.spin_until(lambda: self.counts[counter] > before[counter],
                                       timeout=TIMEOUT), f'no {counter} rejection'
        assert counter_changes(before, self.counts) == {counter: 1}
        assert (controller.previous_q, controller.previous_error, self.node._last_sample,
                controller.gains) == state
        assert (len(self.answered), len(self.commands)) == (answered, commanded)
        self.send_good()  # answered exactly as if the bad message had never come

    def finish(self, expected: dict[str, int]) -> dict[str, str]:
        """Check every good state was answered once, nothing else; counters shown, logged."""
        assert len(self.commands) == len(self.answered) == self.good_count
        return check_counted(self.observer, self.node, expected)


def test_controller_rejects_non_finite_joint_states():
    with ros_harness() as harness:
        rig = ControllerRig(harness)
        rig.send_good()
        names = rig.JOINTS
        bad = [([NAN, 0.8], [0.6, 0.0]), ([1.0, INF], [0.6, 0.0]), ([1.0, 0.8], [-INF, 0.0]),
               ([1.0, 0.8], [0.6, NAN]), ([NAN, NAN], [NAN, NAN]), ([-INF, INF], [0.6, 0.0])]
        for position, velocity in bad:
            rig.send_bad(state_message(rig.next_sample, names, position, velocity),
                         'joint_states_non_finite')
        values = rig.finish({'joint_states_non_finite': len(bad)})
        assert rig.observer.latest('dsmc_controller').level == DiagnosticStatus.OK
        assert values['joint_states_non_finite'] == str(len(bad))


def test_controller_rejects_joint_states_of_wrong_or_differing_lengths_and_empty_ones():
    with ros_harness() as harness:
        rig = ControllerRig(harness)
        rig.send_good()
        names = list(rig.JOINTS)
        length = [
            (names, [1.0], [0.6, 0.0], ()),                        # one position short
            (names, [1.0, 0.8], [0.6, 0.0, 0.0], ()),              # one velocity too many
            (names, [1.0, 0.8], [], ()),                           # no velocities
            (names, [], [], ()),                                   # names only
            (names, [1.0, 0.8], [0.6, 0.0], [0.0]),                # efforts differ in length
            (names + ['joint3'], [1.0, 0.8], [0.6, 0.0], ()),      # a name without values
        ]
        for message_names, position, velocity, effort in length:
            rig.send_bad(state_message(rig.next_sample, message_names, position, velocity,
                                       effort), 'joint_states_length')
        empty = [([], []), ([1.0, 0.8], [0.6, 0.0])]             # no names at all
        for position, velocity in empty:
            rig.send_bad(state_message(rig.next_sample, [], position, velocity),
                         'joint_states_empty')
        rig.finish({'joint_states_length': len(length), 'joint_states_empty': len(empty)})


def test_controller_rejects_unknown_missing_or_repeated_joint_names():
    with ros_harness() as harness:
        rig = ControllerRig(harness)
        rig.send_good()
        bad = [
            (['a', 'b'], [1.0, 0.8], [0.6, 0.0]),                  # unknown
            (['Joint1', 'Joint2'], [1.0, 0.8], [0.6, 0.0]),        # names are case-sensitive
            (['joint1'], [1.0], [0.6]),                            # joint2 missing
            (['joint2', 'other'], [0.8, 0.0], [0.0, 0.0]),         # joint1 missing
            (['joint1', 'joint1'], [1.0, 0.8], [0.6, 0.0]),        # joint2 missing, repeated
            (['joint1', 'joint2', 'joint1'], [1.0, 0.8, 9.0], [0.6, 0.0, 9.0]),  # repeated
        ]
        for names, position, velocity in bad:
            rig.send_bad(state_message(rig.next_sample, names, position, velocity),
                         'joint_states_names')
        rig.finish({'joint_states_names': len(bad)})


def test_controller_matches_joint_states_by_name_reordered_and_with_extra_joints():
    with ros_harness() as harness:
        # two controllers, fed the same states: one in `joints` order, one reordered
        ordered = ControllerRig(harness)
        reordered = ControllerRig(harness, namespace='reordered')
        for sample in range(12):
            torque = ordered.send_good()
            # joint2 first, every other one with joints that are not ours (ros2_control)
            assert reordered.send_good(order=[1, 0], extra=2 * (sample % 2)) == torque
        assert ordered.commands == reordered.commands
        for rig in (ordered, reordered):
            assert len(rig.commands) == len(rig.answered) == 12
            assert nonzero(rig.node.diagnostics.counts) == {}


def test_controller_rejects_stamps_that_go_backwards_jump_ahead_or_are_off_the_grid():
    with ros_harness() as harness:
        rig = ControllerRig(harness)
        for _ in range(20):
            rig.send_good()
        q, dq = (1.0, 0.8), (0.6, 0.0)
        # relative to the next sample k: k - 1 is the sample just answered; max_sample_gap
        # is 10, so k + 10 is the first jump too far (k + 9 would be a gap of 9 samples);
        # 10^6 samples ahead is a forged stamp.sec = 100 at Ts = 0.1 ms
        offsets = [-2, -11, -0.5, 0.3, 10, 11, 1_000_000]
        for offset in offsets:
            rig.send_bad(state_message(rig.next_sample + offset, rig.JOINTS, q, dq),
                         'joint_states_stamp')
        rig.send_bad(state_message(0, rig.JOINTS, q, dq), 'joint_states_stamp')
        rig.finish({'joint_states_stamp': len(offsets) + 1})


def test_controller_answers_a_republished_state_with_the_same_answer_once_more():
    with ros_harness() as harness:
        rig = ControllerRig(harness)
        for _ in range(5):
            rig.send_good()
        sample = rig.next_sample - 1
        q, dq = rig.good_state(sample)
        answered, commands = len(rig.answered), list(rig.commands)
        rig.publisher.publish(state_message(sample, rig.JOINTS, q, dq))
        assert harness.spin_until(lambda: len(rig.commands) == len(commands) + 1,
                                  timeout=TIMEOUT)
        # the answer it had, not a second step of the law; no new reference sample
        assert rig.commands[-1] == commands[-1] and len(rig.answered) == answered
        rig.commands.pop()
        rig.send_good()  # the law goes on as if the repeat had not come
        rig.finish({'republished_states': 1})


def test_controller_goes_on_across_a_gap_of_lost_states_within_max_sample_gap():
    with ros_harness() as harness:
        rig = ControllerRig(harness)
        for _ in range(5):
            rig.send_good()
        rig.next_sample += 3  # three states lost on the way: the law restarts at the next
        rig.twin.controller.previous_error = None
        rig.send_good()
        rig.send_good()
        rig.finish({'sample_gaps': 1})


def test_controller_stale_input_stops_it_then_a_new_stream_from_sample_zero_is_accepted():
    with ros_harness() as harness:
        rig = ControllerRig(harness, state_timeout=2.0)
        for _ in range(5):
            rig.send_good()
        # nothing for state_timeout: WARN on /diagnostics, a state_timeouts count
        assert harness.spin_until(lambda: rig.counts['state_timeouts'] == 1, timeout=TIMEOUT)
        rig.observer.wait_for_counts('dsmc_controller', {'state_timeouts': 1})
        assert rig.observer.latest('dsmc_controller').level == DiagnosticStatus.WARN
        assert (len(rig.answered), len(rig.commands)) == (5, 5)
        # states from an earlier sample are a restarted plant's: not answered before a new
        # command subscription (the new plant's) has matched, nothing counted
        q, dq = rig.good_state(0)
        before = rig.counts
        for _ in range(3):
            rig.publisher.publish(state_message(0, rig.JOINTS, q, dq))
            harness.spin_for(0.5)
        assert (len(rig.answered), len(rig.commands)) == (5, 5)
        assert rig.counts == before
        matches = rig.node._command_matches
        new_plant = harness.node('new_plant')
        harness.subscribe(new_plant, JointState, 'joint_commands', lambda message: None)
        assert harness.spin_until(lambda: rig.node._command_matches > matches,
                                  timeout=TIMEOUT)
        # then its (re-published) sample 0 is answered, as by a fresh controller
        rig.twin = LawTwin()
        rig.next_sample = 0
        for _ in range(3):
            rig.send_good()
        assert harness.spin_until(
            lambda: rig.observer.latest('dsmc_controller').level == DiagnosticStatus.OK,
            timeout=TIMEOUT)
        # live again: a backwards stamp is a rejection again
        rig.send_bad(state_message(0, rig.JOINTS, (1.0, 0.8), (0.6, 0.0)), 'joint_states_stamp')
        rig.finish({'state_timeouts': 1, 'joint_states_stamp': 1})


def test_controller_continues_the_law_when_a_stalled_stream_resumes_at_the_next_sample():
    with ros_harness() as harness:
        rig = ControllerRig(harness, state_timeout=1.0)
        for _ in range(5):
            rig.send_good()
        assert harness.spin_until(lambda: rig.counts['state_timeouts'] == 1, timeout=TIMEOUT)
        # the lockstep plant held by a slow subscriber: the same stream, the next sample; the
        # twin goes on with its history, so equal answers show the law did too
        for _ in range(3):
            rig.send_good()
        rig.finish({'state_timeouts': 1})


def test_controller_torque_limit_saturates_a_huge_error_exactly():
    with ros_harness() as harness:
        rig = ControllerRig(harness)
        rig.send_good()
        # q far above qd for joint 1 and below for joint 2: tau = -phi eta sigma/|sigma| huge
        assert rig.send_good(q=(11.0, -9.2)) == [-150.0, 150.0]
        assert rig.send_good(q=(-9.0, 10.8), dq=(0.0, 0.0)) == [150.0, -150.0]
        # the limit is a live parameter
        assert rig.node.set_parameters([Parameter('torque_limit', value=80.0)])[0].successful
        rig.twin.gains = rig.twin.gains.updated(torque_limit=80.0)
        assert rig.send_good(q=(11.0, -9.2)) == [-80.0, 80.0]
        assert all(abs(v) <= 150.0 for command in rig.commands for v in command)
        rig.finish({})


def test_controller_never_publishes_a_non_finite_torque_and_keeps_its_state():
    with ros_harness() as harness:
        rig = ControllerRig(harness)
        # the law without a torque limit (ControllerGains' default, math.inf; the parameter
        # cannot be set so): finite but absurd states make ||sigma||^2 overflow, tau = -inf
        for law in (rig.node.controller, rig.twin):
            law.gains = law.gains.updated(torque_limit=INF)
        for _ in range(3):
            rig.send_good()
        for position in ([1e200, 0.8], [1.0, -1e300]):
            rig.send_bad(state_message(rig.next_sample, rig.JOINTS, position, [0.0, 0.0]),
                         'non_finite_output')
        rig.finish({'non_finite_output': 2})
        assert all(math.isfinite(v) for command in rig.commands for v in command)


def test_controller_rejects_an_absurd_finite_state_under_its_torque_limit():
    with ros_harness() as harness:
        rig = ControllerRig(harness)  # torque_limit 150 N m (config/paper.yaml)
        for _ in range(3):
            rig.send_good()
        # the law gives NaN; the saturation must not turn it into a full -150 N m command
        for position in ([1e200, 0.8], [1.0, -1e300]):
            rig.send_bad(state_message(rig.next_sample, rig.JOINTS, position, [0.0, 0.0]),
                         'non_finite_output')
        rig.finish({'non_finite_output': 2})
        assert all(abs(v) < 150.0 for command in rig.commands for v in command)


def test_rejections_are_logged_with_their_reason_throttled_per_counter():
    with ros_harness() as harness:
        rig = ControllerRig(harness)
        rig.send_good()
        observer = rig.observer
        burst = 20
        started = time.monotonic()
        for count in range(1, burst + 1):  # one at a time: the subscription keeps 10
            rig.publisher.publish(state_message(rig.next_sample, rig.JOINTS, [NAN, 0.8],
                                                [0.6, 0.0]))
            assert harness.spin_until(
                lambda: rig.counts['joint_states_non_finite'] == count, timeout=TIMEOUT)
        span = time.monotonic() - started
        # another kind of rejection right after: its own reason is logged, not swallowed
        rig.publisher.publish(state_message(rig.next_sample, ['a', 'b'], [1.0, 0.8],
                                            [0.6, 0.0]))
        assert harness.spin_until(lambda: rig.counts['joint_states_names'] == 1,
                                  timeout=TIMEOUT)
        assert harness.spin_until(
            lambda: observer.rejection_logs('dsmc_controller', 'joint_states_names')
            and observer.rejection_logs('dsmc_controller', 'joint_states_non_finite'),
            timeout=TIMEOUT)
        rig.send_good()
        harness.spin_for(0.5)  # /rosout lines that are late (a count too low passes anyway)
        non_finite = observer.rejection_logs('dsmc_controller', 'joint_states_non_finite')
        names = observer.rejection_logs('dsmc_controller', 'joint_states_names')
        assert 'non-finite position or velocity' in non_finite[0]
        assert 'lacks joint(s) joint1, joint2' in names[0]
        # throttled: at most one line per second of the burst, not one per message
        assert 1 <= len(non_finite) <= 1 + math.ceil(span) < burst, (len(non_finite), span)
        assert len(names) == 1
        rig.finish({'joint_states_non_finite': burst, 'joint_states_names': 1})


# --- parameters ---------------------------------------------------------------------------

CONTROLLER_BAD_PARAMETERS = [
    ('epsilon', NAN), ('eta_eq', INF), ('eta_sm', -INF), ('torque_limit', INF),
    ('eta_eq', -1.0), ('eta_sm', -0.5),                                  # negative gains
    ('epsilon', 0.0), ('epsilon', -0.01),
    ('lambda', [1.0, 0.5]), ('lambda', [0.5, -1.0]), ('lambda', [1.5, 0.5]),
    ('lambda', [0.5, NAN]), ('lambda', [0.5]), ('lambda', [0.5, 0.5, 0.5]),
    ('torque_limit', 0.0), ('torque_limit', -10.0), ('state_timeout', 0.0),
    ('nominal_m1', 0.0), ('reference_frequency', [-1.0, 0.5]),
    ('eta_eq', True), ('lambda', ['a', 'b']), ('law', 3), ('lambda', [True, False]),  # types
    ('epsilon', '0.05'), ('law', 'pid'),                                  # strings
    ('sample_time', 0.001), ('joints', ['a', 'b']), ('start_subscribers', 2),  # read-only
    ('plant_name', 'stranger'), ('realtime_priority', 50),
]


def parameter_values(node: Any) -> dict[str, Any]:
    """Return every spec'd parameter of a node, as get_parameter reads it."""
    return {name: node.get_parameter(name).value for name in SPECS[node.get_name()]}


def test_controller_refuses_bad_parameters_in_process_and_through_the_service():
    with ros_harness() as harness:
        rig = ControllerRig(harness)
        rig.send_good()
        node = rig.node
        client = AsyncParameterClient(harness.node('tuner'), 'dsmc_controller')
        assert client.wait_for_services(timeout_sec=TIMEOUT)
        values, gains, reference = parameter_values(node), node.controller.gains, node.reference
        attempts = 0
        for name, value in CONTROLLER_BAD_PARAMETERS:
            # in-process, then through the parameter service (what `ros2 param set` uses)
            result = node.set_parameters([Parameter(name, value=value)])[0]
            response = harness.call(client.set_parameters([Parameter(name, value=value)]),
                                    timeout=TIMEOUT)
            attempts += 2
            for refusal in (result, response.results[0]):
                assert not refusal.successful and refusal.reason, (name, value)
                if name in ('sample_time', 'joints', 'start_subscribers', 'plant_name',
                            'realtime_priority'):
                    assert 'read-only' in refusal.reason
            assert node.diagnostics.counts['parameters'] == attempts
            assert parameter_values(node) == values, (name, value)
            rig.send_good()  # still answering, with the old gains (the twin's)
        # an undeclared name: an exception in-process, a refusal through the service
        with pytest.raises(ParameterNotDeclaredException):
            node.set_parameters([Parameter('no_such_gain', value=1.0)])
        response = harness.call(client.set_parameters([Parameter('no_such_gain', value=1.0)]),
                                timeout=TIMEOUT)
        assert not response.results[0].successful
        attempts += 2
        assert not node.has_parameter('no_such_gain')
        assert (parameter_values(node), node.controller.gains, node.reference) == (
            values, gains, reference)
        # a good retune still works, from the next sample on
        response = harness.call(client.set_parameters([Parameter('epsilon', value=0.05)]),
                                timeout=TIMEOUT)
        assert response.results[0].successful
        rig.twin.gains = rig.twin.gains.updated(epsilon=0.05)
        rig.send_good()
        rig.finish({'parameters': attempts})


# --- the plant ----------------------------------------------------------------------------

class PlantRig:
    """A running lockstep dsmc_plant driven by a test controller, and an offline twin of its step.

    The driver node is named like the controller (the plant applies dsmc_controller's commands
    only). With `command_interface` joint_commands (the default) it answers with stamped
    JointState commands, with effort_commands with Float64MultiArray ones.
    """

    def __init__(self, harness: Harness, **parameters: Any) -> None:
        self.harness = harness
        # no watchdog re-publishes and no scheduled payload change unless a test asks
        parameters = {'duration': 100.0, 'command_timeout': 600.0, 'mass_change_time': -1.0,
                      **parameters}
        self.stamped = parameters.get('command_interface', 'joint_commands') == 'joint_commands'
        self.node = harness.add(DsmcPlant(
            context=harness.context, cli_args=params_file_args(),
            parameter_overrides=overrides(**parameters)))
        self.driver = harness.node('dsmc_controller')
        self.publisher = (
            self.driver.create_publisher(JointState, 'joint_commands', STATE_QOS) if self.stamped
            else self.driver.create_publisher(Float64MultiArray, 'effort_controller/commands',
                                              STATE_QOS))
        self.states: list[JointState] = []
        self.mass_events: list[DiagnosticArray] = []
        harness.subscribe(self.driver, JointState, 'joint_states', self.states.append)
        harness.subscribe(self.driver, DiagnosticArray, 'dsmc_plant/mass_change',
                          self.mass_events.append, EVENT_QOS)
        self.observer = Observer(harness, self.driver)
        assert harness.spin_until(lambda: len(self.states) >= 1, timeout=TIMEOUT)
        assert self.sample_of(self.states[0]) == 0
        self.applied = 0

    @staticmethod
    def sample_of(message: JointState) -> int:
        return round(stamp_to_seconds(message.header.stamp) / TS)

    @property
    def counts(self) -> Counter:
        return Counter(self.node.diagnostics.counts)

    def last_sample(self) -> int:
        return max(self.sample_of(state) for state in self.states)

    def command(self, tau: Sequence[float], sample: float | None = None,
                names: Sequence[str] = ('joint1', 'joint2')) -> Any:
        """Return the command `tau` answering state `sample` (default: the held state)."""
        if not self.stamped:
            return Float64MultiArray(data=[float(v) for v in tau])
        message = JointState(name=list(names), effort=[float(v) for v in tau])
        held = self.node.plant.sample if sample is None else sample
        message.header.stamp = seconds_to_stamp(held * TS)
        return message

    def send_good(self, tau: Sequence[float] = (1.0, -2.0)) -> JointState:
        """Command the held state; the next state must be exactly one RK4 step of it."""
        plant = self.node.plant
        held, sample = plant.state, plant.sample
        assert self.last_sample() == sample
        config = self.node.config
        step = make_plant_step(plant.arm, config.sample_time, config.substeps)
        self.publisher.publish(self.command(tau))
        assert self.harness.spin_until(lambda: self.last_sample() == sample + 1,
                                       timeout=TIMEOUT), 'the plant did not advance'
        state = self.states[-1]
        assert self.sample_of(state) == sample + 1 and plant.sample == sample + 1
        assert (*state.position, *state.velocity) == step(*held, *tau)
        assert list(state.effort) == list(tau)
        self.applied += 1
        return state

    def send_saturated(self, tau: Sequence[float], applied: Sequence[float]) -> None:
        """Command beyond the limit: the plant applies `applied` and counts it saturated."""
        plant = self.node.plant
        before, held, sample = self.counts, plant.state, plant.sample
        config = self.node.config
        step = make_plant_step(plant.arm, config.sample_time, config.substeps)
        self.publisher.publish(self.command(tau))
        assert self.harness.spin_until(lambda: self.last_sample() == sample + 1,
                                       timeout=TIMEOUT), 'the plant did not advance'
        assert counter_changes(before, self.counts) == {'command_saturated': 1}
        state = self.states[-1]
        assert (*state.position, *state.velocity) == step(*held, *applied)
        assert list(state.effort) == list(applied)
        self.applied += 1

    def send_bad(self, message: Any, counter: str) -> None:
        """Send a bad command: one rejection under `counter`; the plant holds sample, state."""
        plant = self.node.plant
        before, held, sample = self.counts, plant.state, plant.sample
        self.publisher.publish(message)
        assert self.harness.spin_until(lambda: self.counts[counter] > before[counter],
                                       timeout=TIMEOUT), f'no {counter} rejection'
        assert counter_changes(before, self.counts) == {counter: 1}
        assert (plant.state, plant.sample) == (held, sample)
        assert self.last_sample() == sample  # no new joint_states sample
        self.send_good()


@pytest.mark.parametrize('interface', ['joint_commands', 'effort_commands'])
def test_plant_rejects_non_finite_wrong_length_empty_and_saturates_too_large_commands(
        interface):
    with ros_harness() as harness:
        rig = PlantRig(harness, command_interface=interface)
        rig.send_good()
        non_finite = [[NAN, 0.0], [0.0, INF], [-INF, 0.0], [NAN, NAN], [INF, 1e9]]
        limit = [[200.5, 0.0], [0.0, -1e9], [-200.000001, 199.0], [1e300, 1e300]]
        for data in non_finite:
            rig.send_bad(rig.command(data), 'command_non_finite')
        if rig.stamped:
            length = [JointState(name=['joint1', 'joint2'], effort=[1.0]),
                      JointState(name=['joint1', 'joint2'], effort=[1.0, 2.0, 3.0]),
                      JointState(name=['joint1', 'joint2'])]
            for message in length:
                message.header.stamp = seconds_to_stamp(rig.node.plant.sample * TS)
            names = [rig.command([1.0, 2.0], names=('a', 'b')),
                     rig.command([1.0, 2.0], names=('joint1',)),
                     rig.command([1.0, 2.0], names=('joint1', 'joint1'))]
            for message in names:
                rig.send_bad(message, 'command_names')
        else:
            length = [rig.command(data) for data in ([1.0], [1.0, 2.0, 3.0], [], [0.0] * 10)]
            names = []
        for message in length:
            rig.send_bad(message, 'command_length')
        # beyond the limit: applied saturated to it (never zero torque), and counted
        for data in limit:
            rig.send_saturated(data, [min(max(v, -200.0), 200.0) for v in data])
        # the limit itself is not saturated
        rig.send_good((200.0, -200.0))
        # the limit is a live parameter; bad values of it are refused
        node = rig.node
        for value in (0.0, -1.0, NAN, INF, 'strong'):
            assert not node.set_parameters([Parameter('torque_limit', value=value)])[0]\
                .successful
        assert node.set_parameters([Parameter('torque_limit', value=50.0)])[0].successful
        rig.send_saturated([60.0, 0.0], [50.0, 0.0])
        rig.send_good((50.0, -50.0))
        expected = {'command_non_finite': len(non_finite), 'command_length': len(length),
                    'command_saturated': len(limit) + 1, 'parameters': 5}
        if names:
            expected['command_names'] = len(names)
        check_counted(rig.observer, node, expected)
        assert rig.observer.latest('dsmc_plant').level == DiagnosticStatus.OK
        # every published state is finite and each sample appears once
        samples = [rig.sample_of(state) for state in rig.states]
        assert samples == list(range(rig.applied + 1))
        assert all(math.isfinite(v) for s in rig.states for v in (*s.position, *s.velocity))


def test_plant_applies_a_stamped_command_to_the_state_it_answers_only():
    with ros_harness() as harness:
        rig = PlantRig(harness)
        for _ in range(3):
            rig.send_good()
        sample = rig.node.plant.sample
        # an answer to a state not published yet, one off the Ts grid, and a second answer to
        # the state before: none moves the plant
        rig.send_bad(rig.command([5.0, 5.0], sample=sample + 1), 'command_stamp')
        rig.send_bad(rig.command([5.0, 5.0], sample=sample + 0.5), 'command_stamp')
        rig.send_bad(rig.command([5.0, 5.0], sample=sample + 1000), 'command_stamp')
        rig.send_bad(rig.command([5.0, 5.0], sample=sample), 'command_stamp')  # answered
        check_counted(rig.observer, rig.node, {'command_stamp': 4})


PLANT_BAD_PARAMETERS = [
    ('command_timeout', 0.0), ('command_timeout', NAN), ('command_timeout', 'soon'),
    ('sample_time', 0.001), ('mode', 'realtime'), ('l1', 2.0), ('joints', ['a', 'b']),
    ('duration', 1.0), ('substeps', 4),
]

BAD_MASSES = [0.0, -1.0, NAN, INF, -INF, 1e9, 1e300, 1e-9, 'heavy', True]


def test_plant_refuses_bad_masses_by_parameter_and_service_and_bad_parameters():
    with ros_harness() as harness:
        rig = PlantRig(harness)
        rig.send_good()
        node = rig.node
        client = AsyncParameterClient(harness.node('tuner'), 'dsmc_plant')
        assert client.wait_for_services(timeout_sec=TIMEOUT)
        values = parameter_values(node)
        attempts = 0
        for name in ('m1', 'm2', 'mass_change_m1', 'mass_change_m2'):
            for value in BAD_MASSES:
                result = node.set_parameters([Parameter(name, value=value)])[0]
                assert not result.successful and result.reason, (name, value)
                response = harness.call(client.set_parameters([Parameter(name, value=value)]),
                                        timeout=TIMEOUT)
                assert not response.results[0].successful, (name, value)
                attempts += 2
                assert node.diagnostics.counts['parameters'] == attempts
                assert parameter_values(node) == values
                assert (node.plant.arm.m1, node.plant.arm.m2) == (1.0, 1.0)
            rig.send_good()  # still running, with the old masses
        # both at once, one bad: neither changes
        result = node.set_parameters_atomically([Parameter('m1', value=2.0),
                                                 Parameter('m2', value=NAN)])
        assert not result.successful
        attempts += 1
        for name, value in PLANT_BAD_PARAMETERS:
            assert not node.set_parameters([Parameter(name, value=value)])[0].successful
            response = harness.call(client.set_parameters([Parameter(name, value=value)]),
                                    timeout=TIMEOUT)
            assert not response.results[0].successful, (name, value)
            attempts += 2
        assert parameter_values(node) == values
        assert node.diagnostics.counts['parameters'] == attempts
        # mass_change_m1 could never be set bad: the service applies the valid payload
        trigger = rig.driver.create_client(Trigger, 'dsmc_plant/apply_mass_change')
        assert trigger.wait_for_service(timeout_sec=TIMEOUT)
        response = harness.call(trigger.call_async(Trigger.Request()), timeout=TIMEOUT)
        assert response.success, response.message
        assert (node.plant.arm.m1, node.plant.arm.m2) == (1.5, 1.25)
        rig.send_good()  # integrates with the new payload (the twin uses plant.arm)
        assert harness.spin_until(lambda: len(rig.mass_events) >= 2, timeout=TIMEOUT)
        sources = [{kv.key: kv.value for kv in e.status[0].values}['source']
                   for e in rig.mass_events]
        assert sources == ['initial', 'service']  # no event for any refused value
        check_counted(rig.observer, node, {'parameters': attempts})


def test_plant_realtime_watchdog_applies_zero_torque_without_valid_commands_and_recovers():
    with ros_harness() as harness:
        # realtime mode at 100 Hz (a Python test cannot keep 10 kHz), watchdog 0.3 s
        node = harness.add(DsmcPlant(
            context=harness.context, cli_args=params_file_args(),
            parameter_overrides=overrides(mode='realtime', sample_time=0.01, duration=1000.0,
                                          command_timeout=0.3, mass_change_time=-1.0)))
        # a stand-in controller: answers every state with the torque of the moment
        driver = harness.node('dsmc_controller')
        publisher = driver.create_publisher(JointState, 'joint_commands', STATE_QOS)
        answer = {'torque': (1.0, -2.0)}

        def on_state(state: JointState) -> None:
            command = JointState(name=['joint1', 'joint2'], effort=list(answer['torque']))
            command.header.stamp = state.header.stamp
            publisher.publish(command)
            efforts.append(tuple(state.effort))

        efforts: list[tuple[float, float]] = []
        harness.subscribe(driver, JointState, 'joint_states', on_state)
        observer = Observer(harness, driver)

        def drive(torque: Sequence[float], condition: Callable[[], bool]) -> None:
            answer['torque'] = tuple(torque)
            assert harness.spin_until(condition, timeout=TIMEOUT)

        drive((1.0, -2.0), lambda: efforts.count((1.0, -2.0)) >= 5)
        # only bad answers (non-finite) from now on: each due answer is missing, so the plant
        # holds the last torque (deadline misses), and after command_timeout applies the
        # documented safe torque, zero, with its status ERROR on /diagnostics at once
        good = len(efforts)
        drive((NAN, 0.0), lambda: efforts[good:].count((0.0, 0.0)) >= 5)
        counts = node.diagnostics.counts
        assert counts['command_non_finite'] >= 5 and counts['deadline_misses'] >= 5
        assert counts['command_timeouts'] == 1  # one trip
        assert harness.spin_until(
            lambda: observer.latest('dsmc_plant') is not None
            and observer.latest('dsmc_plant').level == DiagnosticStatus.ERROR,
            timeout=TIMEOUT), (
            [(s.level, s.message) for s in observer.statuses.get('dsmc_plant', [])])
        assert observer.latest('dsmc_plant').message.startswith('no valid command for ')
        assert observer.latest('dsmc_plant').message.endswith(
            '(command_timeout 0.3 s): zero torque')
        assert not any(math.isnan(v) for effort in efforts for v in effort)
        first_zero = good + efforts[good:].index((0.0, 0.0))
        # the last good torque held at most command_timeout, then zero until answers return
        assert set(efforts[good:first_zero]) <= {(1.0, -2.0)}
        assert set(efforts[first_zero:]) == {(0.0, 0.0)}
        # the fallback is counted: every held and zero-torque sample, the longest stretch
        # beyond command_timeout (what dsmc_bringup fails a run for)
        fallback = node.fallback
        assert fallback.zero_torque >= 5 and fallback.samples >= fallback.zero_torque + 5
        assert fallback.longest_seconds > 0.3
        fields = node.timing_fields()
        assert int(fields['zero_torque_samples']) == fallback.zero_torque
        assert float(fields['command_timeout_s']) == 0.3
        # valid answers again: applied, status back to OK (while they keep coming)
        resumed = len(efforts)
        drive((3.0, 4.0), lambda: efforts[resumed:].count((3.0, 4.0)) >= 5
              and observer.latest('dsmc_plant').level == DiagnosticStatus.OK)
        assert efforts[-1] == (3.0, 4.0)
        assert not node.finished


def test_plant_divergence_stops_it_with_exit_code_3_and_publishes_nothing_non_finite():
    with ros_harness() as harness:
        # a 1 g arm allowed 10^6 N m: one sample of full torque gives |dq| ~ 10^5 rad/s
        rig = PlantRig(harness, m1=0.001, m2=0.001, torque_limit=1e6, command_timeout=0.05)
        for _ in range(3):
            rig.send_good((0.0, 0.0))
        node = rig.node
        rig.publisher.publish(rig.command([1e6, -1e6]))
        assert harness.spin_until(lambda: node.finished, timeout=TIMEOUT)
        assert node.exit_code == EXIT_DIVERGED == 3
        assert node.diagnostics.counts['diverged'] == 1
        # the error line names the diverged (unpublished) sample, the one after the last state
        assert node.finish_message.startswith('state diverged at sample 4 ')
        # the diverged state was not published; nothing is published after the stop (the
        # watchdog, 0.05 s, would have re-published the held state many times in 1 s)
        published = len(rig.states)
        rig.publisher.publish(rig.command([0.0, 0.0], sample=4))
        harness.spin_for(1.0)
        assert len(rig.states) == published
        assert rig.last_sample() == 3 == node.plant.sample - 1
        for state in rig.states:
            values = (*state.position, *state.velocity, *state.effort)
            assert all(math.isfinite(v) for v in values)
            assert all(abs(v) < DIVERGENCE_VELOCITY for v in state.velocity)
        # the error is visible from outside
        assert harness.spin_until(
            lambda: rig.observer.latest('dsmc_plant') is not None
            and rig.observer.latest('dsmc_plant').level == DiagnosticStatus.ERROR,
            timeout=TIMEOUT)
        values = {kv.key: kv.value for kv in rig.observer.latest('dsmc_plant').values}
        assert values['diverged'] == '1'


def test_integers_for_float_parameters_are_taken_as_those_floats():
    """The decision of docs/ros-interface.md: 2 means 2.0, in files, overrides and live sets."""
    with ros_harness() as harness:
        # as an override (what `m1: 2` in a params file or `-p m1:=2` gives rcl)
        rig = PlantRig(harness, m2=2, mass_change_m1=3)
        node = rig.node
        assert node.get_parameter('m2').value == 2.0
        assert node.get_parameter('m2').type_ == Parameter.Type.DOUBLE
        assert (node.plant.arm.m2, node.config.mass_change_m1) == (2.0, 3.0)
        rig.send_good()
        # in-process and through the parameter service (`ros2 param set /dsmc_plant m1 2`)
        assert node.set_parameters([Parameter('m1', value=2)])[0].successful
        assert node.get_parameter('m1').value == 2.0 and node.plant.arm.m1 == 2.0
        client = AsyncParameterClient(harness.node('tuner'), 'dsmc_plant')
        assert client.wait_for_services(timeout_sec=TIMEOUT)
        response = harness.call(client.set_parameters([Parameter('m1', value=3)]),
                                timeout=TIMEOUT)
        assert response.results[0].successful and node.plant.arm.m1 == 3.0
        rig.send_good()
        # an integer array for a float array (`ros2 param set ... lambda "[0, 0]"`)
        controller = ControllerRig(harness, namespace='arrays')
        controller.send_good()
        client = AsyncParameterClient(controller.feeder, 'dsmc_controller')
        assert client.wait_for_services(timeout_sec=TIMEOUT)
        response = harness.call(client.set_parameters([Parameter('lambda', value=[0, 0])]),
                                timeout=TIMEOUT)
        assert response.results[0].successful
        assert list(controller.node.get_parameter('lambda').value) == [0.0, 0.0]
        controller.twin.gains = controller.twin.gains.updated(lambdas=(0.0, 0.0))
        controller.send_good()
        # out of range stays out of range: 5 for lambda is refused with the usual reason
        response = harness.call(client.set_parameters([Parameter('lambda', value=[5, 0])]),
                                timeout=TIMEOUT)
        assert not response.results[0].successful and 'lambda' in response.results[0].reason
