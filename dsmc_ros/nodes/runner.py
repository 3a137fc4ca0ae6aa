"""The main() of every dsmc node process: arguments, rclpy, signals, the loop, a clean exit.

`run_node` is what `ros2 run dsmc_ros <executable>` ends up in, for all three nodes:

1. The params files and `-p` overrides of the command line are checked with the loader of
   dsmc_sim and dsmc_bringup (dsmc_ros.params.check_node_arguments): a bad file ends the
   process with exit code 2 and the loader's one line, before rclpy reads it.
2. The process gets the packaged Fast DDS profile (dsmc_ros/nodes/fastdds_nodes.xml: deeper
   queues, 50 ms writer heartbeats) unless the user configured Fast DDS.
3. rclpy is initialized without its signal handlers; `StopRequest` takes SIGINT, SIGTERM and
   SIGHUP and only sets a flag, so a stop always lands between two samples, never inside a
   take or a publish (rclpy's own handlers shut the context down under a running publish:
   "publisher's context is invalid", exit 1).
4. The node is built; bad parameter values end the process with exit code 2 and one line
   ``<node>: error <reason>`` on stderr, not a traceback.
5. The node's loop runs (`spin`): its hot input is served from a private wait set, the executor
   runs services and timers when they are ready. Every `PRESENCE_CHECK_PERIOD` the node looks
   for an older live node of its name (dsmc_ros.nodes.presence) and gives way if there is one
   (exit code 5).
6. However it ends (done, stop signal, duplicate), the node's `wrap_up` runs: it publishes its
   final status, waits until subscribers have acknowledged what it published (bounded) and
   prints its final line; then the node is destroyed and rclpy shut down.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
import os
from pathlib import Path
import sys
import time
import traceback
from typing import Any, Final, Protocol

import rclpy
from rclpy.exceptions import (
    InvalidParameterTypeException, InvalidParameterValueException,
    ParameterImmutableException)
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from .presence import Presence
from .process import ProcessOwner, StopRequest, use_transport
from ..interface import (
    EXIT_CONFIG, EXIT_DUPLICATE_NODE, EXIT_FAILURE, EXIT_OK, format_error_line)
from ..params import check_node_arguments, ConfigError, SPECS

PRESENCE_CHECK_PERIOD: Final = 0.2
"""How often a running node looks for an older live node of its name [s]."""
IDLE_WAIT_NS: Final = 20_000_000
"""Longest wait for the hot input before the loop looks around again [ns]."""
SERVE_EVERY: Final = 1000
"""Hot messages between two executor rounds when no service or timer is ready."""

_INTERRUPTED_CONVERSION: Final = 'Unable to convert call argument'
"""pybind11's message when a Python exception interrupts an argument conversion."""

PARAMETER_ERRORS: Final = (ConfigError, ValueError, InvalidParameterTypeException,
                           InvalidParameterValueException, ParameterImmutableException)
"""What a node's constructor raises for bad parameter values (exit code 2)."""


class LoopNode(Protocol):
    """What `run_node` needs of a node."""

    presence: Presence

    def serve(self, timeout_ns: int) -> tuple[bool, bool]:
        """Handle the hot input (waiting up to timeout_ns); return (handled, executor ready)."""

    @property
    def finished(self) -> bool:
        """True once the node's work is done (the plant's duration reached)."""

    @property
    def exit_code(self) -> int:
        """The process exit code once finished (0 until then)."""

    def wrap_up(self, reason: str) -> None:
        """Publish the final status, wait for acknowledgements, print the final line."""


def spin(node: Node, serve: Callable[[int], tuple[bool, bool]], done: Callable[[], bool],
         between: Callable[[], None] = lambda: None,
         executor_allowed: Callable[[], bool] = lambda: True) -> None:
    """Serve the node's hot input until done() or shutdown; run the executor when needed.

    The executor runs the node's services (parameter changes, `ros2 service call`) and timers
    (watchdogs, diagnostics) as soon as one is ready, and otherwise every SERVE_EVERY hot
    messages and whenever the hot input is idle for IDLE_WAIT_NS, but only while
    executor_allowed() (a realtime plant keeps an executor round, some hundred us, away from
    its next tick). `between` runs every PRESENCE_CHECK_PERIOD.
    """
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    served = 0
    next_check = time.monotonic()
    try:
        while not done() and node.context.ok():
            handled, busy = serve(IDLE_WAIT_NS)
            now = time.monotonic()
            if now >= next_check:
                next_check = now + PRESENCE_CHECK_PERIOD
                between()
            if handled:
                served += 1
                if not busy and served % SERVE_EVERY:
                    continue
            if executor_allowed():
                executor.spin_once(timeout_sec=0)
    except (ExternalShutdownException, RuntimeError) as error:  # RCLError is a RuntimeError
        # A context shut down from outside (rclpy.shutdown in a test), or a signal that came
        # while a take converted a message: a stop, anything else is not.
        if node.context.ok() and _INTERRUPTED_CONVERSION not in str(error):
            raise
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=1.0)


def configure_process(argv: Sequence[str], node_name: str) -> str:
    """Check a node process's arguments and choose its Fast DDS transport; return the note.

    The params files and overrides are checked as dsmc_sim and dsmc_bringup check them. Call
    before rclpy.init: Fast DDS reads its configuration once per process.

    Raises:
        ConfigError: One line naming the bad file, override or value.

    """
    values = check_node_arguments(argv, node_name)
    shared_memory = values.get('shared_memory', SPECS[node_name]['shared_memory'].default)
    return use_transport(os.environ, Path.cwd(), shared_memory)  # this process only


def run_node(make_node: Callable[[], Any], node_name: str,
             args: Sequence[str] | None = None) -> int:
    """Run one node process to its end; return the exit code (docs/exit-codes.md)."""
    argv = list(sys.argv if args is None else args)
    try:
        profile_note = configure_process(argv, node_name)
    except ConfigError as error:
        print(format_error_line(node_name, str(error)), file=sys.stderr, flush=True)
        return EXIT_CONFIG
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = StopRequest()
    stop.install()
    node = None
    code = 0
    ProcessOwner.claim()  # the node may set the process's scheduling and memory locking
    try:
        try:
            node = make_node()
        except PARAMETER_ERRORS as error:
            print(format_error_line(node_name, str(error)), file=sys.stderr, flush=True)
            return EXIT_CONFIG
        node.get_logger().info(profile_note)
        rival: list[Any] = []

        def look_for_rivals() -> None:
            other = node.presence.check()
            if other is not None:
                rival.append(other)

        spin(node, node.serve, lambda: node.finished or stop.requested or bool(rival),
             look_for_rivals, getattr(node, 'executor_allowed', lambda: True))
        if rival:
            message = node.presence.duplicate_error(rival[0])
            node.get_logger().error(message)
            print(format_error_line(node_name, message), file=sys.stderr, flush=True)
            code = EXIT_DUPLICATE_NODE
            node.wrap_up('another node of this name is running')
        elif node.finished:
            code = node.exit_code
            node.wrap_up('done')
            if code != EXIT_OK:  # diverged, start timeout: the cause in the one error line
                print(format_error_line(node_name, node.finish_message), file=sys.stderr,
                      flush=True)
        else:
            reason = (f'stopped by {stop.signal_name}' if stop.requested
                      else 'the context was shut down')
            node.wrap_up(reason)
    except Exception as error:  # a bug: its traceback, then the one-line error, exit 1
        traceback.print_exc()
        print(format_error_line(node_name, f'{type(error).__name__}: {error}'),
              file=sys.stderr, flush=True)
        code = EXIT_FAILURE
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code
