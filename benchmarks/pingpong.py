#!/usr/bin/env python3
"""Two-process rclpy ping-pong benchmark with the message types of the dsmc_ros lockstep loop.

Process A (the "plant", node ``ping_a``) publishes a sensor_msgs/JointState (2 joints, position,
velocity and effort filled, header stamp = t_k) on ``joint_states`` and waits for the answer
before it publishes the next one. Process B (the "controller", node ``ping_b``) answers each
state with a std_msgs/Float64MultiArray (2 values) on ``effort_controller/commands``. The
sample index k travels in the stamp (t_k = k * 1 ms) and comes back in ``layout.data_offset``,
so A checks that every answer belongs to the state it just sent.

QoS of every topic: reliable, keep_last, depth 10 (``--depth``), volatile, i.e. the default
ROS 2 QoS profile (``--best-effort`` only for comparison).

Modes (``--mode`` for A, ``--peer-mode`` for B, default the same):

* ``executor``: callback driven, SingleThreadedExecutor, ``spin_once()`` without timeout;
  A publishes state k + 1 from the command callback.
* ``waitset``: no executor at all; a loop waits on a low-level ``_rclpy.WaitSet`` holding only
  the hot subscription and takes with ``subscription.handle.take_message``. Parameter services
  exist but are never served (the bare figure).
* ``hybrid``: like ``waitset`` but the hot subscription is hidden from the executor (callback
  group that never executes) and ``executor.spin_once(timeout_sec=0)`` runs every
  ``--spin-every`` samples, so parameters, services and timers are still served.
* ``combined``: like ``waitset`` but the one wait set also holds the node's services and
  timers; ``executor.spin_once(timeout_sec=0)`` runs only when one of them is ready.
* ``thread``: like ``hybrid`` but ``executor.spin()`` runs in a background thread.
* ``multithreaded``: callback driven, MultiThreadedExecutor (2 threads), hot subscription in
  its own MutuallyExclusiveCallbackGroup.

Every mode except ``waitset`` also has a ``~/trigger`` std_srvs/Trigger service, a declared
double parameter ``gain`` and a 10 Hz timer, as the real nodes do.

Extras: ``--realistic`` (A also publishes rosgraph_msgs/Clock before each state, B also
publishes two more JointState messages, reference and sliding surface, per answer),
``--recorder`` (a third process subscribes to every topic with ``raw=True``; ``--recorder-mode
waitset`` drains them from one wait set instead of executor callbacks), ``--probe`` (an extra
process calls ``set_parameters`` and ``~/trigger`` of both nodes during the run and reports the
response times), ``--sync`` / ``--async`` (RMW_FASTRTPS_PUBLICATION_MODE in all processes;
without either the variable is unset and Jazzy's default, SYNCHRONOUS, applies), ``--micro``
(single-process cost of building, publishing and taking the messages and of spin_once).

The script starts the other processes itself (this file with ``--role``), waits until A's
endpoints are matched at DDS level, runs ``--warmup`` round trips, times only the steady-state
loop, stops its children and exits by itself: every wait is bounded and ``--timeout`` bounds the
run. Besides round trips/s it reports the CPU time per round trip of A and B (all threads),
which is the figure to compare on a shared machine.

Example::

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID=77 \
        python3 benchmarks/pingpong.py --mode combined --realistic --samples 20000
"""

import argparse
import array
import json
import os
import signal
import statistics
import subprocess
import sys
import threading
import time
from typing import Any, Callable, Dict, List, Optional, Tuple

TOPIC_STATE = 'joint_states'
TOPIC_COMMAND = 'effort_controller/commands'
TOPIC_CLOCK = '/clock'
TOPIC_REFERENCE = 'dsmc_controller/reference'
TOPIC_SURFACE = 'dsmc_controller/sliding_surface'
JOINTS = ['joint1', 'joint2']
NODE_A = 'ping_a'
NODE_B = 'ping_b'
DT_NS = 1_000_000  # t_k = k * 1 ms: the stamp carries the sample index k
MODES = ('executor', 'waitset', 'hybrid', 'combined', 'thread', 'multithreaded')
POLLED_MODES = ('waitset', 'hybrid', 'combined', 'thread')
SLICE_NS = 100_000_000  # longest single wait, so deadlines and signals are noticed
RESEND_NS = 100_000_000  # resend state k during discovery/warm-up when unanswered this long


def parse_args(argv: Optional[List[str]] = None) -> argparse.Namespace:
    """Parse the command line."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--mode', choices=MODES, default='executor', help='loop style of A')
    parser.add_argument('--peer-mode', choices=MODES, default=None,
                        help='loop style of B (default: same as --mode)')
    parser.add_argument('--sync', action='store_true',
                        help='RMW_FASTRTPS_PUBLICATION_MODE=SYNCHRONOUS in every process')
    parser.add_argument('--async', dest='async_', action='store_true',
                        help='RMW_FASTRTPS_PUBLICATION_MODE=ASYNCHRONOUS in every process')
    parser.add_argument('--samples', type=int, default=20000, help='timed round trips')
    parser.add_argument('--warmup', type=int, default=1000, help='untimed round trips first')
    parser.add_argument('--realistic', action='store_true',
                        help='A also publishes /clock, B also publishes reference and surface')
    parser.add_argument('--recorder', action='store_true',
                        help='third process subscribing to every topic with raw=True')
    parser.add_argument('--probe', action='store_true',
                        help='extra process calling set_parameters/trigger during the run')
    parser.add_argument('--depth', type=int, default=10,
                        help='keep_last depth of every publisher and subscription')
    parser.add_argument('--best-effort', action='store_true',
                        help='best-effort instead of reliable QoS (comparison only: a lost '
                        'sample stalls the loop until the resend/timeout)')
    parser.add_argument('--recorder-mode', choices=('executor', 'waitset'), default='executor',
                        help='recorder: executor callbacks or one wait set draining all topics')
    parser.add_argument('--busy-poll', action='store_true',
                        help='polled modes: spin on take_message instead of blocking waits')
    parser.add_argument('--timer-slack-ns', type=int, default=0,
                        help='prctl(PR_SET_TIMERSLACK) in every process before rclpy.init '
                        '(0 = keep the Linux default of 50000 ns)')
    parser.add_argument('--spin-every', type=int, default=10,
                        help='hybrid mode: executor.spin_once(timeout_sec=0) every N samples')
    parser.add_argument('--fresh-messages', action='store_true',
                        help='build new message objects for every publish instead of reusing')
    parser.add_argument('--command-last', action='store_true',
                        help='B publishes reference and surface before the command')
    parser.add_argument('--timeout', type=float, default=120.0,
                        help='upper bound on the whole run [s]')
    parser.add_argument('--reply-timeout', type=float, default=2.0,
                        help='a timed round trip longer than this aborts the run [s]')
    parser.add_argument('--json', action='store_true', help='also print one JSON result line')
    parser.add_argument('--micro', action='store_true',
                        help='only run the single-process message cost measurements')
    parser.add_argument('--role', choices=('a', 'b', 'recorder', 'probe'), default='a',
                        help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    args.deadline = 0.0  # monotonic end of the run; set by the parent, children use --timeout
    if args.peer_mode is None:
        args.peer_mode = args.mode
    if args.sync and args.async_:
        parser.error('--sync and --async exclude each other')
    if args.samples < 1 or args.warmup < 1 or args.spin_every < 1:
        parser.error('--samples, --warmup and --spin-every must be positive')
    return args


def configure_environment(args: argparse.Namespace) -> None:
    """Set the middleware environment before rclpy creates any DDS participant.

    Without --sync/--async RMW_FASTRTPS_PUBLICATION_MODE is removed, so rmw_fastrtps_cpp uses
    its default, which in Jazzy is SYNCHRONOUS.
    """
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    if args.sync:
        os.environ['RMW_FASTRTPS_PUBLICATION_MODE'] = 'SYNCHRONOUS'
    elif args.async_:
        os.environ['RMW_FASTRTPS_PUBLICATION_MODE'] = 'ASYNCHRONOUS'
    else:
        os.environ.pop('RMW_FASTRTPS_PUBLICATION_MODE', None)
    if args.timer_slack_ns > 0:
        set_timer_slack(args.timer_slack_ns)


def set_timer_slack(slack_ns: int) -> bool:
    """Set this thread's timer slack (inherited by threads created later, e.g. DDS threads).

    Linux rounds every timed sleep up by the slack (default 50 us), so a zero-timeout rcl_wait,
    i.e. ``executor.spin_once(timeout_sec=0)``, costs ~60 us instead of ~11 us.
    """
    import ctypes
    pr_set_timerslack = 29
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(pr_set_timerslack, slack_ns, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


# Everything below imports rclpy lazily, after configure_environment() ran.

def make_qos(depth: int = 10, best_effort: bool = False) -> Any:
    """Return the QoS of every benchmark topic: reliable, keep_last depth (10), volatile."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    reliability = ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=reliability,
                      durability=DurabilityPolicy.VOLATILE)


def make_manual_callback_group() -> Any:
    """Return a callback group whose entities no executor ever waits on or executes."""
    from rclpy.callback_groups import CallbackGroup

    class ManualCallbackGroup(CallbackGroup):
        """Entities in this group are served by hand (wait set + take), never by an executor."""

        def can_execute(self, entity: Any) -> bool:
            return False

        def beginning_execution(self, entity: Any) -> bool:
            return False

        def ending_execution(self, entity: Any) -> None:
            pass

    return ManualCallbackGroup()


class HotSubscription:
    """Wait on one subscription with a private rcl wait set and take its messages.

    With ``node`` the wait set also holds the node's services and timers (``combined`` mode):
    ``other_ready`` then tells after each wait whether the executor has work.
    """

    def __init__(self, subscription: Any, context: Any, busy_poll: bool = False,
                 node: Any = None) -> None:
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        self._busy_poll = busy_poll
        self._handle = subscription.handle
        self._msg_type = subscription.msg_type
        self._raw = subscription.raw
        self._services = [srv.handle for srv in node.services] if node is not None else []
        self._timers = [tmr.handle for tmr in node.timers] if node is not None else []
        self.other_ready = False
        # WaitSet(subscriptions, guard_conditions, timers, clients, services, events, context)
        self._wait_set = _rclpy.WaitSet(1, 0, len(self._timers), 0, len(self._services), 0,
                                        context.handle)

    def take_combined(self, timeout_ns: int) -> Any:
        """Wait on subscription, services and timers; return a message or None."""
        wait_set = self._wait_set
        wait_set.clear_entities()
        wait_set.add_subscription(self._handle)
        for handle in self._services:
            wait_set.add_service(handle)
        for handle in self._timers:
            wait_set.add_timer(handle)
        wait_set.wait(timeout_ns)
        self.other_ready = bool(wait_set.get_ready_entities('service')
                                or wait_set.get_ready_entities('timer'))
        info = self._handle.take_message(self._msg_type, self._raw)
        return None if info is None else info[0]

    def take(self, timeout_ns: int) -> Any:
        """Return the next message, or None when nothing arrived within timeout_ns."""
        info = self._handle.take_message(self._msg_type, self._raw)
        if info is None and self._busy_poll:
            end = time.perf_counter_ns() + timeout_ns
            while info is None and time.perf_counter_ns() < end:
                info = self._handle.take_message(self._msg_type, self._raw)
            return None if info is None else info[0]
        if info is None:
            self._wait_set.clear_entities()
            self._wait_set.add_subscription(self._handle)
            self._wait_set.wait(timeout_ns)
            info = self._handle.take_message(self._msg_type, self._raw)
            if info is None:
                return None
        return info[0]


def make_executor(mode: str) -> Any:
    """Return the executor a mode uses (None for the bare wait set mode)."""
    from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
    if mode == 'waitset':
        return None
    if mode == 'multithreaded':
        return MultiThreadedExecutor(num_threads=2)
    return SingleThreadedExecutor()


def new_joint_state() -> Any:
    """Return a JointState with 2 joints and zeroed float64 arrays."""
    from sensor_msgs.msg import JointState
    msg = JointState()
    msg.name = list(JOINTS)
    msg.position = array.array('d', (0.0, 0.0))
    msg.velocity = array.array('d', (0.0, 0.0))
    msg.effort = array.array('d', (0.0, 0.0))
    return msg


def stamp_of(k: int) -> Tuple[int, int]:
    """Return (sec, nanosec) of t_k = k * DT_NS."""
    return divmod(k * DT_NS, 1_000_000_000)


def index_of(stamp: Any) -> int:
    """Return the sample index k carried by a stamp."""
    return (stamp.sec * 1_000_000_000 + stamp.nanosec) // DT_NS


class PeerNode:
    """Common part of both benchmark nodes: extras, executor, stop conditions."""

    def __init__(self, name: str, args: argparse.Namespace, mode: str) -> None:
        from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
        from rclpy.node import Node
        from std_srvs.srv import Trigger
        self.args = args
        self.mode = mode
        self.node = Node(name)
        self.qos = make_qos(args.depth, args.best_effort)
        self.executor = make_executor(mode)
        self.triggers = 0
        self.timer_ticks = 0
        self.stop = False
        self.error = ''
        self.deadline = args.deadline or (time.monotonic() + args.timeout)
        self.parent = os.getppid()
        if mode in POLLED_MODES:
            self.hot_group = make_manual_callback_group()
        else:
            self.hot_group = MutuallyExclusiveCallbackGroup()
        if mode != 'waitset':
            self.node.declare_parameter('gain', 1.0)
            self._trigger = self.node.create_service(Trigger, '~/trigger', self._on_trigger)
            self._timer = self.node.create_timer(0.1, self._on_timer)
            self.executor.add_node(self.node)

    def _on_trigger(self, request: Any, response: Any) -> Any:
        """Answer the Trigger service."""
        self.triggers += 1
        response.success = True
        response.message = 'triggered {}'.format(self.triggers)
        return response

    def _on_timer(self) -> None:
        """Count timer ticks; executor modes also check the stop conditions here."""
        self.timer_ticks += 1
        if self.mode not in POLLED_MODES:
            self.watchdog()

    def watchdog(self) -> None:
        """Check deadline and parent; overridden to add protocol timeouts."""
        if time.monotonic() > self.deadline:
            self.error = self.error or 'deadline reached'
            self.stop = True

    def spin_until_stop(self) -> None:
        """Executor modes: spin until a callback sets self.stop."""
        while not self.stop:
            self.executor.spin_once()

    def run_polled(self, subscription: Any, handle: Callable[[Any, int], int]) -> None:
        """Wait set loop of the polled modes (waitset, hybrid, combined, thread).

        handle(msg, now_ns) processes one message taken at now_ns and returns the count of
        messages handled, which paces the executor spins of hybrid mode.
        """
        combined = self.mode == 'combined'
        hot = HotSubscription(subscription, self.node.context, self.args.busy_poll,
                              self.node if combined else None)
        spinner = None
        if self.mode == 'thread':
            spinner = threading.Thread(target=self._spin_background, daemon=True)
            spinner.start()
        spin_every = self.args.spin_every
        hybrid = self.mode == 'hybrid'
        executor = self.executor
        try:
            while not self.stop and self.node.context.ok():
                msg = hot.take_combined(SLICE_NS) if combined else hot.take(SLICE_NS)
                now_ns = time.perf_counter_ns()
                if combined and hot.other_ready:
                    executor.spin_once(timeout_sec=0)
                if msg is None:
                    self.watchdog()
                    if hybrid:
                        executor.spin_once(timeout_sec=0)
                    continue
                handled = handle(msg, now_ns)
                if hybrid and handled % spin_every == 0:
                    executor.spin_once(timeout_sec=0)
        finally:
            if spinner is not None:
                executor.shutdown(timeout_sec=2.0)
                spinner.join(timeout=5.0)

    def _spin_background(self) -> None:
        """Thread mode: serve parameters, services and timers next to the hot loop."""
        from rclpy.executors import ExternalShutdownException, ShutdownException
        try:
            self.executor.spin()
        except (ShutdownException, ExternalShutdownException):
            pass

    def destroy(self) -> None:
        """Shut the executor down and destroy the node."""
        if self.executor is not None:
            self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()


class Pinger(PeerNode):
    """Process A: publishes state k, waits for its command, repeats."""

    def __init__(self, args: argparse.Namespace) -> None:
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        super().__init__(NODE_A, args, args.mode)
        self.state_pub = self.node.create_publisher(JointState, TOPIC_STATE, self.qos)
        self.clock_pub = None
        if args.realistic:
            self.clock_pub = self.node.create_publisher(Clock, TOPIC_CLOCK, self.qos)
        self.sub = self.node.create_subscription(
            Float64MultiArray, TOPIC_COMMAND, self._on_command, self.qos,
            callback_group=self.hot_group)
        self.state = new_joint_state()
        self.clock = Clock()
        self.total = args.warmup + args.samples
        self.k = 0
        self.sent_ns = 0
        self.t0_ns = 0
        self.t1_ns = 0
        self.cpu0 = 0.0
        self.cpu1 = 0.0
        self.latencies: List[int] = []
        self.publish_ns = 0
        self.stale = 0
        self.resends = 0
        self.started = False
        self.done = False

    def publish_state(self, k: int) -> None:
        """Publish /clock (realistic) and joint_states for sample k."""
        from rosgraph_msgs.msg import Clock
        sec, nanosec = stamp_of(k)
        x = 1e-3 * k
        if self.args.fresh_messages:
            self.state = new_joint_state()
            self.clock = Clock()
        if self.clock_pub is not None:
            self.clock.clock.sec = sec
            self.clock.clock.nanosec = nanosec
            self.clock_pub.publish(self.clock)
        msg = self.state
        msg.header.stamp.sec = sec
        msg.header.stamp.nanosec = nanosec
        msg.position[0] = x
        msg.position[1] = -x
        msg.velocity[0] = 1.0
        msg.velocity[1] = -1.0
        msg.effort[0] = 0.5
        msg.effort[1] = -0.5
        self.state_pub.publish(msg)

    def send(self, k: int) -> None:
        """Publish state k and remember when (round trips are timed from here)."""
        self.sent_ns = time.perf_counter_ns()
        self.publish_state(k)
        if k > self.args.warmup:
            self.publish_ns += time.perf_counter_ns() - self.sent_ns

    def accept(self, msg: Any, now_ns: int) -> None:
        """Handle one command; publish the next state unless finished."""
        if msg.layout.data_offset != self.k % 2 ** 32:
            self.stale += 1
            return
        if self.k >= self.args.warmup:
            self.latencies.append(now_ns - self.sent_ns)
        self.k += 1
        if self.k == self.args.warmup:
            self.t0_ns = now_ns
            self.cpu0 = time.process_time()
        if self.k >= self.total:
            self.t1_ns = now_ns
            self.cpu1 = time.process_time()
            self.done = self.stop = True
            return
        self.send(self.k)

    def _on_command(self, msg: Any) -> None:
        """Executor modes: command callback."""
        self.accept(msg, time.perf_counter_ns())

    def watchdog(self) -> None:
        """Resend during discovery/warm-up, abort on a stuck timed round trip or deadline."""
        super().watchdog()
        if self.stop or not self.started:
            return
        waited = time.perf_counter_ns() - self.sent_ns
        if self.k < self.args.warmup:
            if waited > RESEND_NS:
                self.resends += 1
                self.send(self.k)
        elif waited > self.args.reply_timeout * 1e9:
            self.error = 'no answer to state {} within {} s'.format(
                self.k, self.args.reply_timeout)
            self.stop = True

    def wait_for_matching(self, timeout: float) -> None:
        """Wait until A's own endpoints are matched at DDS level (not just in the ROS graph).

        ``Publisher.get_subscription_count()`` and ``Subscription.get_publisher_count()`` count
        DDS-matched endpoints; ``Node.count_subscribers()`` only counts graph entries, which
        can appear before the writer has matched the reader (early samples then get lost).
        """
        readers = 1 + self.args.recorder
        checks = [('joint_states readers', lambda: self.state_pub.get_subscription_count(),
                   readers),
                  ('command writers', lambda: self.sub.get_publisher_count(), 1)]
        if self.clock_pub is not None:
            checks.append(('/clock readers', lambda: self.clock_pub.get_subscription_count(),
                           self.args.recorder))
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if all(count() >= n for _, count, n in checks):
                return
            if self.executor is not None:
                self.executor.spin_once(timeout_sec=0.01)  # serve requests meanwhile
            else:
                time.sleep(0.01)
        raise RuntimeError('discovery timed out: {}'.format(
            {name: (count(), n) for name, count, n in checks}))

    def run(self) -> None:
        """Run warm-up and timed round trips in the configured mode."""
        self.started = True
        self.send(0)
        if self.mode in POLLED_MODES:
            self.run_polled(self.sub, self._handle_polled)
        else:
            self.spin_until_stop()
        if not self.done and not self.error:
            self.error = 'stopped early'

    def _handle_polled(self, msg: Any, now_ns: int) -> int:
        """Polled modes: accept one command; return the round-trip count."""
        self.accept(msg, now_ns)
        if self.k % 1000 == 0:
            self.watchdog()
        return self.k

    def result(self) -> Dict[str, Any]:
        """Return the measured figures."""
        elapsed = (self.t1_ns - self.t0_ns) / 1e9 if self.done else float('nan')
        lat = sorted(self.latencies)
        res: Dict[str, Any] = {
            'mode': self.mode, 'peer_mode': self.args.peer_mode,
            'publication_mode': os.environ.get('RMW_FASTRTPS_PUBLICATION_MODE', 'default'),
            'realistic': self.args.realistic, 'recorder': self.args.recorder,
            'probe': self.args.probe, 'fresh_messages': self.args.fresh_messages,
            'command_last': self.args.command_last, 'samples': self.args.samples,
            'ok': self.done and not self.error, 'error': self.error,
            'depth': self.args.depth, 'busy_poll': self.args.busy_poll,
            'timer_slack_ns': self.args.timer_slack_ns, 'best_effort': self.args.best_effort,
            'recorder_mode': self.args.recorder_mode if self.args.recorder else None,
            'transports': os.environ.get('FASTDDS_BUILTIN_TRANSPORTS', ''),
            'stale': self.stale, 'resends': self.resends, 'timer_ticks': self.timer_ticks,
        }
        if self.mode == 'hybrid':
            res['spin_every'] = self.args.spin_every
        if self.done:
            res['rate_hz'] = self.args.samples / elapsed
            res['us_per_round_trip'] = elapsed * 1e6 / self.args.samples
            res['p50_us'] = lat[len(lat) // 2] / 1e3
            res['p99_us'] = lat[int(len(lat) * 0.99)] / 1e3
            res['max_us'] = lat[-1] / 1e3
            res['publish_us'] = self.publish_ns / 1e3 / max(1, self.args.samples - 1)
            res['cpu_us_a'] = (self.cpu1 - self.cpu0) * 1e6 / self.args.samples
        return res


class Ponger(PeerNode):
    """Process B: answers each state with a command (and reference and surface, realistic)."""

    def __init__(self, args: argparse.Namespace) -> None:
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        super().__init__(NODE_B, args, args.peer_mode)
        self.command_pub = self.node.create_publisher(Float64MultiArray, TOPIC_COMMAND,
                                                      self.qos)
        self.reference_pub = None
        self.surface_pub = None
        if args.realistic:
            self.reference_pub = self.node.create_publisher(JointState, TOPIC_REFERENCE,
                                                            self.qos)
            self.surface_pub = self.node.create_publisher(JointState, TOPIC_SURFACE, self.qos)
        self.sub = self.node.create_subscription(JointState, TOPIC_STATE, self._on_state,
                                                 self.qos, callback_group=self.hot_group)
        self.command = Float64MultiArray()
        self.command.data = array.array('d', (0.0, 0.0))
        self.reference = new_joint_state()
        self.surface = new_joint_state()
        self.answered = 0
        self.handle_ns = 0
        self.unmatched = 0
        self.matched = False
        self.cpu0 = 0.0
        self.cpu1 = 0.0

    def writers_matched(self) -> bool:
        """Return True once every publisher has matched its readers at DDS level."""
        if not self.matched:
            readers = 1 + self.args.recorder
            pubs = [(self.command_pub, readers)]
            if self.reference_pub is not None:
                pubs += [(self.reference_pub, self.args.recorder),
                         (self.surface_pub, self.args.recorder)]
            self.matched = all(pub.get_subscription_count() >= n for pub, n in pubs)
        return self.matched

    def answer(self, msg: Any) -> None:
        """Compute a toy control law; publish the command (and reference, surface)."""
        from std_msgs.msg import Float64MultiArray
        if not self.writers_matched():
            self.unmatched += 1  # A re-sends the state; nothing is lost that way
            return
        start = time.perf_counter_ns()
        k = index_of(msg.header.stamp)
        q = msg.position
        dq = msg.velocity
        if self.args.fresh_messages:
            self.command = Float64MultiArray()
            self.command.data = array.array('d', (0.0, 0.0))
            self.reference = new_joint_state()
            self.surface = new_joint_state()
        command = self.command
        command.layout.data_offset = k % 2 ** 32
        command.data[0] = -10.0 * q[0] - 2.0 * dq[0]
        command.data[1] = -10.0 * q[1] - 2.0 * dq[1]
        if not self.args.command_last:
            self.command_pub.publish(command)
        if self.reference_pub is not None:
            for extra, pub in ((self.reference, self.reference_pub),
                               (self.surface, self.surface_pub)):
                extra.header.stamp = msg.header.stamp
                extra.position[0] = q[0] + 0.1
                extra.position[1] = q[1] - 0.1
                extra.velocity[0] = dq[0]
                extra.velocity[1] = dq[1]
                pub.publish(extra)
        if self.args.command_last:
            self.command_pub.publish(command)
        self.answered += 1
        self.handle_ns += time.perf_counter_ns() - start
        if self.answered == self.args.warmup:
            self.cpu0 = time.process_time()
        elif self.answered == self.args.warmup + self.args.samples:
            self.cpu1 = time.process_time()

    def _on_state(self, msg: Any) -> None:
        """Executor modes: state callback."""
        self.answer(msg)

    def watchdog(self) -> None:
        """Stop when the parent process is gone or the deadline passed."""
        super().watchdog()
        if os.getppid() != self.parent:
            self.stop = True

    def run(self) -> None:
        """Answer states until stopped (SIGINT from the parent, deadline, parent gone)."""
        if self.mode not in POLLED_MODES:
            self.spin_until_stop()
            return
        self.run_polled(self.sub, self._handle_polled)

    def _handle_polled(self, msg: Any, now_ns: int) -> int:
        """Polled modes: answer one state; return the answer count."""
        self.answer(msg)
        return self.answered

    def result(self) -> Dict[str, Any]:
        """Return what B measured."""
        return {'answered': self.answered, 'unmatched': self.unmatched,
                'triggers': self.triggers,
                'timer_ticks': self.timer_ticks,
                'handle_us': round(self.handle_ns / 1e3 / max(1, self.answered), 1),
                'cpu_us': round((self.cpu1 - self.cpu0) * 1e6 / self.args.samples, 1)
                if self.cpu1 else None,
                'gain': self.node.get_parameter('gain').value
                if self.node.has_parameter('gain') else None}


def recorder_topics(args: argparse.Namespace) -> Dict[str, Any]:
    """Return topic -> message type of everything the loop publishes."""
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    topics: Dict[str, Any] = {TOPIC_STATE: JointState, TOPIC_COMMAND: Float64MultiArray}
    if args.realistic:
        topics.update({TOPIC_CLOCK: Clock, TOPIC_REFERENCE: JointState,
                       TOPIC_SURFACE: JointState})
    return topics


def run_recorder(args: argparse.Namespace, result: Dict[str, Any]) -> None:
    """Third process: raw (serialized) subscriptions to every topic, counted, like a recorder."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    node = rclpy.create_node('ping_recorder')
    counts: Dict[str, int] = {}
    sizes: Dict[str, int] = {}
    types: Dict[str, str] = {}
    result.update({'counts': counts, 'bytes': sizes, 'types': types})
    cpu_start = time.process_time()

    def make_callback(topic: str) -> Callable[[Any], None]:
        def callback(data: Any) -> None:
            counts[topic] += 1
            sizes[topic] += len(data)
            types[topic] = type(data).__name__
        return callback

    subs = []
    for topic, msg_type in recorder_topics(args).items():
        counts[topic] = sizes[topic] = 0
        subs.append(node.create_subscription(msg_type, topic, make_callback(topic),
                                             make_qos(args.depth, args.best_effort),
                                             raw=True))
    deadline = args.deadline or time.monotonic() + args.timeout
    parent = os.getppid()
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    stop = []

    def check() -> None:
        if time.monotonic() > deadline or os.getppid() != parent:
            stop.append(True)

    node.create_timer(0.1, check)
    try:
        if args.recorder_mode == 'executor':
            while not stop:
                executor.spin_once()
        else:
            drain_raw(subs, list(counts), counts, sizes, types, check, stop)
    finally:
        total = sum(counts.values())
        result['cpu_us_per_message'] = round(
            (time.process_time() - cpu_start) * 1e6 / max(1, total), 1)
        executor.shutdown(timeout_sec=2.0)
        node.destroy_node()


def drain_raw(subs: List[Any], topics: List[str], counts: Dict[str, int],
              sizes: Dict[str, int], types: Dict[str, str], check: Callable[[], None],
              stop: List[bool]) -> None:
    """Wait on all raw subscriptions with one wait set and drain each (recorder wait set mode)."""
    import rclpy
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    context = rclpy.get_default_context()
    wait_set = _rclpy.WaitSet(len(subs), 0, 0, 0, 0, 0, context.handle)
    entries = [(sub.handle, sub.msg_type, topic) for sub, topic in zip(subs, topics)]
    while not stop and context.ok():
        wait_set.clear_entities()
        for handle, _, _ in entries:
            wait_set.add_subscription(handle)
        wait_set.wait(SLICE_NS)
        for handle, msg_type, topic in entries:
            while True:
                info = handle.take_message(msg_type, True)
                if info is None:
                    break
                counts[topic] += 1
                sizes[topic] += len(info[0])
                types[topic] = type(info[0]).__name__
        check()


def run_probe(args: argparse.Namespace, result: Dict[str, Any]) -> None:
    """Extra process: call set_parameters and ~/trigger of both nodes, measure response time."""
    import rclpy
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    from std_srvs.srv import Trigger
    node = rclpy.create_node('ping_probe')
    deadline = args.deadline or time.monotonic() + args.timeout
    parent = os.getppid()
    clients = []
    for name in (NODE_A, NODE_B):
        clients.append((name + '/set_parameters',
                        node.create_client(SetParameters, '/{}/set_parameters'.format(name))))
        clients.append((name + '/trigger',
                        node.create_client(Trigger, '/{}/trigger'.format(name))))
    times: Dict[str, List[float]] = {name: [] for name, _ in clients}
    failures: Dict[str, int] = {name: 0 for name, _ in clients}
    i = 0
    try:
        while time.monotonic() < deadline and os.getppid() == parent and rclpy.ok():
            name, client = clients[i % len(clients)]
            i += 1
            if not client.service_is_ready():
                time.sleep(0.05)
                continue
            if name.endswith('set_parameters'):
                request = SetParameters.Request()
                request.parameters = [Parameter('gain', value=1.0 + 0.001 * i).to_parameter_msg()]
            else:
                request = Trigger.Request()
            start = time.perf_counter()
            future = client.call_async(request)
            rclpy.spin_until_future_complete(node, future, timeout_sec=2.0)
            if future.done():
                times[name].append((time.perf_counter() - start) * 1e3)
            else:
                failures[name] += 1
                client.remove_pending_request(future)
            time.sleep(0.05)
    finally:
        node.destroy_node()
        result.update({
            'calls': {n: len(t) for n, t in times.items()}, 'failures': failures,
            'mean_ms': {n: round(statistics.fmean(t), 2) if t else None
                        for n, t in times.items()},
            'max_ms': {n: round(max(t), 2) if t else None for n, t in times.items()}})


def run_child(args: argparse.Namespace) -> int:
    """Entry of a child process (B, recorder or probe); prints one JSON line at the end."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    rclpy.init()
    result: Dict[str, Any] = {}
    peer = None
    try:
        if args.role == 'b':
            peer = Ponger(args)
            peer.run()
        elif args.role == 'recorder':
            run_recorder(args, result)
        else:
            run_probe(args, result)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if peer is not None:
            result = peer.result()
            peer.destroy()
        rclpy.try_shutdown()
    print(json.dumps(result), flush=True)
    return 0


def spawn(role: str, args: argparse.Namespace) -> subprocess.Popen:
    """Start this script in another role, same options; its stdout is captured."""
    argv = [sys.executable, os.path.abspath(__file__), '--role', role,
            '--mode', args.mode, '--peer-mode', args.peer_mode,
            '--spin-every', str(args.spin_every), '--timeout', str(args.timeout + 30.0),
            '--samples', str(args.samples), '--warmup', str(args.warmup)]
    argv += ['--depth', str(args.depth), '--recorder-mode', args.recorder_mode,
             '--timer-slack-ns', str(args.timer_slack_ns)]
    for flag in ('sync', 'async_', 'realistic', 'fresh_messages', 'command_last', 'busy_poll',
                 'recorder', 'best_effort'):
        if getattr(args, flag):
            argv.append('--' + flag.strip('_').replace('_', '-'))
    env = dict(os.environ)
    env['PYTHONUNBUFFERED'] = '1'
    return subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stdin=subprocess.DEVNULL,
                            text=True)


def stop_children(children: Dict[str, subprocess.Popen]) -> Dict[str, Any]:
    """SIGINT every child, wait a bounded time, kill what is left; return their JSON lines.

    The recorder gets a short grace period first: rclpy's SIGINT handler shuts the context
    down, after which a lagging recorder can no longer take what is still queued.
    """
    reports: Dict[str, Any] = {}
    if 'recorder' in children:
        time.sleep(0.5)
    for child in children.values():
        if child.poll() is None:
            child.send_signal(signal.SIGINT)
    for role, child in children.items():
        try:
            out, _ = child.communicate(timeout=10.0)
        except subprocess.TimeoutExpired:
            child.kill()
            out, _ = child.communicate(timeout=5.0)
        lines = [line for line in (out or '').splitlines() if line.startswith('{')]
        reports[role] = json.loads(lines[-1]) if lines else {'returncode': child.returncode}
    return reports


def run_parent(args: argparse.Namespace) -> int:
    """Process A: start the children, run the loop, stop the children, print the figures."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    start = time.monotonic()
    args.deadline = start + args.timeout
    children: Dict[str, subprocess.Popen] = {}
    result: Dict[str, Any] = {}
    pinger = None
    rclpy.init()
    try:
        children['b'] = spawn('b', args)
        if args.recorder:
            children['recorder'] = spawn('recorder', args)
        if args.probe:
            children['probe'] = spawn('probe', args)
        pinger = Pinger(args)
        pinger.wait_for_matching(timeout=min(30.0, args.timeout / 2))
        pinger.run()
    except (KeyboardInterrupt, ExternalShutdownException):
        if pinger is not None:
            pinger.error = 'interrupted'
    except RuntimeError as exc:
        if pinger is not None:
            pinger.error = str(exc)
        else:
            raise
    finally:
        # The probe goes first, while A's node still exists: its last calls must not fail.
        reports = stop_children({'probe': children.pop('probe')}) if 'probe' in children else {}
        if pinger is not None:
            result = pinger.result()
            pinger.destroy()
        reports.update(stop_children(children))
        rclpy.try_shutdown()
    result['children'] = reports
    result['wall_s'] = time.monotonic() - start
    print_result(result)
    if args.json:
        print(json.dumps(result))
    return 0 if result.get('ok') else 1


def print_result(res: Dict[str, Any]) -> None:
    """Print the human readable summary."""
    name = 'A={} B={} publication={} realistic={} recorder={} probe={}'.format(
        res.get('mode'), res.get('peer_mode'), res.get('publication_mode'),
        res.get('realistic'), res.get('recorder'), res.get('probe'))
    if res.get('spin_every'):
        name += ' spin_every={}'.format(res['spin_every'])
    if res.get('fresh_messages'):
        name += ' fresh_messages'
    if res.get('command_last'):
        name += ' command_last'
    for key in ('depth', 'recorder_mode', 'busy_poll', 'transports', 'timer_slack_ns',
                'best_effort'):
        if res.get(key) not in (None, False, 0, 10, 'executor', ''):
            name += ' {}={}'.format(key, res[key])
    if not res.get('ok'):
        print('{}: FAILED ({})'.format(name, res.get('error')))
    else:
        print('{}: {:.0f} round trips/s, {:.1f} us/round trip '
              '(p50 {:.1f}, p99 {:.1f}, max {:.0f} us; A publish {:.1f} us)'.format(
                  name, res['rate_hz'], res['us_per_round_trip'], res['p50_us'],
                  res['p99_us'], res['max_us'], res['publish_us']))
    for role, report in res.get('children', {}).items():
        print('  {}: {}'.format(role, json.dumps(report)))


def time_per_call(func: Callable[[], Any], n: int) -> float:
    """Return the mean wall time of func() in microseconds (best of 3 batches)."""
    best = float('inf')
    for _ in range(3):
        start = time.perf_counter_ns()
        for _ in range(n):
            func()
        best = min(best, (time.perf_counter_ns() - start) / n / 1e3)
    return best


def run_micro(args: argparse.Namespace) -> int:
    """Single process: cost of building, filling, serializing and publishing the messages."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from std_srvs.srv import Trigger
    rclpy.init()
    node = rclpy.create_node('ping_micro')
    node.declare_parameter('gain', 1.0)
    node.create_service(Trigger, '~/trigger', lambda request, response: response)
    node.create_timer(0.1, lambda: None)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    n = max(1000, args.samples // 4)
    qos = make_qos()
    pub = node.create_publisher(JointState, 'micro/joint_states', qos)
    cmd_pub = node.create_publisher(Float64MultiArray, 'micro/commands', qos)
    reused = new_joint_state()
    reused_cmd = Float64MultiArray()
    reused_cmd.data = [0.0, 0.0]
    loop_sub = node.create_subscription(JointState, 'micro/loop', lambda msg: None, qos,
                                        callback_group=make_manual_callback_group())
    loop_pub = node.create_publisher(JointState, 'micro/loop', qos)
    hot = HotSubscription(loop_sub, node.context)
    end = time.monotonic() + 5.0
    while loop_pub.get_subscription_count() < 1 and time.monotonic() < end:
        time.sleep(0.01)

    def publish_take() -> None:
        loop_pub.publish(reused)
        if hot.take(1_000_000_000) is None:
            raise RuntimeError('in-process message not received')

    def fresh() -> Any:
        msg = JointState()
        msg.header.stamp.sec = 1
        msg.header.stamp.nanosec = 2
        msg.name = ['joint1', 'joint2']
        msg.position = [0.1, 0.2]
        msg.velocity = [0.3, 0.4]
        msg.effort = [0.5, 0.6]
        return msg

    def fill_lists() -> None:
        reused.header.stamp.sec = 1
        reused.header.stamp.nanosec = 2
        reused.position = [0.1, 0.2]
        reused.velocity = [0.3, 0.4]
        reused.effort = [0.5, 0.6]

    def fill_in_place() -> None:
        reused.header.stamp.sec = 1
        reused.header.stamp.nanosec = 2
        pos = reused.position
        pos[0] = 0.1
        pos[1] = 0.2
        vel = reused.velocity
        vel[0] = 0.3
        vel[1] = 0.4
        eff = reused.effort
        eff[0] = 0.5
        eff[1] = 0.6

    def fresh_cmd() -> Any:
        msg = Float64MultiArray()
        msg.data = [0.1, 0.2]
        return msg

    figures = {
        'JointState() + fill (new object)': time_per_call(fresh, n),
        'JointState fill, reused object, list assignment': time_per_call(fill_lists, n),
        'JointState fill, reused object, in-place array items': time_per_call(fill_in_place, n),
        'Float64MultiArray() + data (new object)': time_per_call(fresh_cmd, n),
        'serialize_message(JointState)': time_per_call(lambda: serialize_message(reused), n),
        'publish(JointState), no subscriber': time_per_call(lambda: pub.publish(reused), n),
        'new JointState + publish, no subscriber': time_per_call(
            lambda: pub.publish(fresh()), n),
        'publish(Float64MultiArray), no subscriber': time_per_call(
            lambda: cmd_pub.publish(reused_cmd), n),
        'publish(bytes) (publish_raw), no subscriber': time_per_call(
            lambda: pub.publish(serialize_message(reused)), n),
        'publish + wait set take, same process (JointState)': time_per_call(publish_take, n),
        'executor.spin_once(timeout_sec=0), idle node': time_per_call(
            lambda: executor.spin_once(timeout_sec=0), n),
        'executor.spin_once(timeout_sec=1e-6), idle node': time_per_call(
            lambda: executor.spin_once(timeout_sec=1e-6), n // 4),
    }
    executor.shutdown(timeout_sec=1.0)
    node.destroy_node()
    rclpy.try_shutdown()
    mode = os.environ.get('RMW_FASTRTPS_PUBLICATION_MODE', 'default (SYNCHRONOUS)')
    print('micro benchmark, {} calls per batch, publication mode {}:'.format(n, mode))
    for label, us in figures.items():
        print('  {:55s} {:7.2f} us'.format(label, us))
    if args.json:
        print(json.dumps(figures))
    return 0


def main(argv: Optional[List[str]] = None) -> int:
    """Dispatch on --role / --micro."""
    args = parse_args(argv)
    configure_environment(args)
    if args.micro:
        return run_micro(args)
    if args.role == 'a':
        return run_parent(args)
    return run_child(args)


if __name__ == '__main__':
    sys.exit(main())
