"""Node `dsmc_recorder`: record the dsmc topics into a rosbag2 bag (MCAP or SQLite 3).

Runs `Recorder` (dsmc_ros.nodes.recording, which also says what is recorded and how) in a
process of its own.

Receiving. A SingleThreadedExecutor costs 230-320 us of CPU per message on the 2-core test
machine (it rebuilds a wait set and runs a coroutine per message): too much for ~18,000
messages/s (3,000 lockstep samples/s x 6 messages). So the subscriptions sit in a callback
group no executor runs (`dsmc_ros.nodes.waitset.ManualCallbackGroup`), and
`spin_until_stop_requested` takes every queued message in a loop (`Recorder.take_pending`: one
raw take, one clock read, one bag write per message, ~10 us); it blocks on an rcl wait set only
when nothing is queued. The executor is still spun without blocking every `SERVICE_PERIOD`
for the parameter services; flushing and topic discovery run in the same loop.

Completeness. After a stop signal the recorder drains until the bag holds as many samples of
each per-sample topic as the plant and the controller said on /diagnostics they published (or
`DRAIN_TIMEOUT` passed), so a bag is complete or its shortfall is known: closing the bag prints
one ``dsmc_recorder: recorded ...`` line per topic for dsmc_bringup.

Stopping. SIGINT and SIGTERM (and SIGHUP) stop the recorder cleanly: it takes what is still
queued, closes the bag (metadata.yaml, MCAP summary and footer), logs the message counts and
exits 0. A bag that cannot be written (a full disk, a read-only folder) ends the recording: the
recorder closes what it has, prints ``dsmc_recorder: error <cause>`` and exits 1.
rclpy 7.1.6 with its default `SignalHandlerOptions.ALL` handles SIGINT and SIGTERM by
shutting the context down (spin raises ExternalShutdownException, queued messages can no longer
be taken) and, for SIGINT, also raises KeyboardInterrupt at any bytecode, possibly inside a bag
write. So rclpy is initialized with `SignalHandlerOptions.NO` and `StopRequest` installs
handlers that only set a flag, checked at least every `WAIT_TIMEOUT`. A second signal skips the
draining. After SIGKILL, `dsmc_ros.bag.repair` makes the bag readable; what was written in the
last `flush_period` before the kill is lost.

Transport. A message the recorder's DDS participant drops because its receive queue is full
is resent by a reliable writer only after the writer's next heartbeat (Fast DDS: every 3 s, at
most 256 samples per round), so a burst into a busy recorder that is being stopped can miss the
bag: Fast DDS's shared-memory port holds 512 datagrams. So `main` gives the process the Fast
DDS profile of the dsmc nodes (dsmc_ros/nodes/fastdds_nodes.xml: a 16384-datagram port, a
4 MiB UDP receive buffer) unless the user configured Fast DDS themselves
(`dsmc_ros.nodes.process.fastdds_profile_to_use`).
"""
from __future__ import annotations

from collections.abc import Sequence
import os
import sys
import time
from typing import Any, Final

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from .process import StopRequest
# Re-exported (F401): the tests and benchmarks use them as dsmc_ros.nodes.recorder's.
from .recording import bag_qos, default_bag_path, DEFAULT_TOPICS  # noqa: F401
from .recording import NODE_NAME, NS_PER_S, Recorder
from .runner import configure_process
from .waitset import WaitSet
from ..bag import BagError, BagWriteError, error_text
from ..interface import (
    EXIT_CONFIG, EXIT_DUPLICATE_NODE, EXIT_FAILURE, format_error_line, format_ready_line)
from ..params import ConfigError
from ..runkey import KeyFileError

#: Longest wait for messages [s]: bounds the reaction time to a stop signal.
WAIT_TIMEOUT: Final = 0.02
#: Pause after a pass that found messages [s]: the next pass takes a batch instead of waking
#: up per message (a wait-set wake-up costs ~65 us, a raw take ~4 us, an empty take ~2 us).
POLL_PERIOD: Final = 0.001
#: Period of serving the parameter services through the executor [s].
SERVICE_PERIOD: Final = 0.05
#: After a stop signal: stop taking once nothing arrived for this long [s] (a loaded machine
#: delays delivery by a few hundred ms: 0.1 s lost messages on its way in a test) ...
DRAIN_QUIET_PERIOD: Final = 0.5
#: ... or after this long in any case [s] (also while the nodes' final counts are not reached).
DRAIN_TIMEOUT: Final = 10.0
#: How often the recorder looks for an older live recorder of its name [s].
PRESENCE_CHECK_PERIOD: Final = 0.2


def spin_until_stop_requested(recorder: Recorder, stop: StopRequest) -> Any:
    """Record until ``stop`` is requested, then take what is still queued.

    The loop writes everything queued; after a pass that found messages it sleeps
    `POLL_PERIOD` (so under load each pass takes a batch), after an empty pass it blocks on a
    wait set for at most `WAIT_TIMEOUT`. It flushes and checks the graph when due and spins
    the executor without blocking every `SERVICE_PERIOD` (parameter services). After the
    stop signal it goes on taking until the bag holds every sample the plant and the
    controller reported in their final status and nothing arrived for `DRAIN_QUIET_PERIOD`
    (at most `DRAIN_TIMEOUT`; a second signal ends it at once), so the messages that had
    reached the subscriptions when the signal came are in the bag.

    Returns:
        An older live recorder of the same name, if one was found (this one must stop).

    Raises:
        BagError: The bag cannot be written (its cause says why, e.g. a full disk).

    """
    executor = SingleThreadedExecutor(context=recorder.context)
    executor.add_node(recorder)
    waiter = WaitSet(recorder.context)
    next_service = next_presence = time.monotonic()
    try:
        while not stop.requested:
            if recorder.take_pending():
                time.sleep(POLL_PERIOD)
            else:
                waiter.set_subscriptions(recorder.subscription_handles)
                waiter.wait(int(WAIT_TIMEOUT * NS_PER_S))
            now = time.monotonic()
            if now >= next_service:
                next_service = now + SERVICE_PERIOD
                executor.spin_once(timeout_sec=0.0)
                recorder.housekeeping()
            if now >= next_presence:
                next_presence = now + PRESENCE_CHECK_PERIOD
                rival = recorder.presence.check()
                if rival is not None:
                    return rival
        deadline = time.monotonic() + DRAIN_TIMEOUT
        quiet_since = time.monotonic()
        while not stop.hurried and time.monotonic() < deadline:
            if recorder.take_pending():
                quiet_since = time.monotonic()
            elif (time.monotonic() - quiet_since >= DRAIN_QUIET_PERIOD
                  and not recorder.shortfall()):
                break
            waiter.set_subscriptions(recorder.subscription_handles)
            waiter.wait(int(DRAIN_QUIET_PERIOD / 5 * NS_PER_S))
    finally:
        executor.remove_node(recorder)
        executor.shutdown(timeout_sec=0.0)
    return None


def main(args: Sequence[str] | None = None) -> int:
    """Run the recorder until SIGINT or SIGTERM; return the process exit code."""
    argv = list(sys.argv if args is None else args)
    try:
        profile_note = configure_process(argv, NODE_NAME)
    except ConfigError as error:
        print(format_error_line(NODE_NAME, str(error)), file=sys.stderr, flush=True)
        return EXIT_CONFIG
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = StopRequest()
    stop.install()
    recorder: Recorder | None = None
    code = 0
    try:
        recorder = Recorder()
        recorder.get_logger().info(profile_note)
        print(format_ready_line(os.getpid()), flush=True)
        rival = spin_until_stop_requested(recorder, stop)
        if rival is not None:
            message = recorder.presence.duplicate_error(rival)
            print(format_error_line(NODE_NAME, message), file=sys.stderr, flush=True)
            code = EXIT_DUPLICATE_NODE
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except KeyFileError as error:  # before a bag is made
        print(format_error_line(NODE_NAME, str(error)), file=sys.stderr, flush=True)
        code = EXIT_CONFIG
    except (BagError, ValueError) as error:
        cause = error_text(error) if isinstance(error, BagWriteError) else str(error)
        print(format_error_line(NODE_NAME, cause), file=sys.stderr, flush=True)
        code = EXIT_FAILURE
    finally:
        if recorder is not None:
            try:
                recorder.close()
            except BagError as error:  # the disk filled up while closing, too
                print(format_error_line(NODE_NAME, f'closing the bag: {error_text(error)}'),
                      file=sys.stderr, flush=True)
                code = EXIT_FAILURE
            recorder.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
