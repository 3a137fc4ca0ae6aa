"""`dsmc_param`: set, get and list a running node's parameters, like `ros2 param`.

    dsmc_param set NODE NAME VALUE [--timeout SECONDS]
    dsmc_param get NODE NAME [--hide-type] [--timeout SECONDS]
    dsmc_param list NODE [--param-type] [--timeout SECONDS]

A thin layer over the node's parameter services (rclpy's AsyncParameterClient) for machines
without ros2cli. VALUE is read as YAML exactly like `ros2 param set` does (see
`dsmc_ros.params.values`), and the output is that of ros2cli: ``Set parameter successful`` or
``Setting parameter failed: <reason>`` (stderr, exit 1), ``Double value is: 0.5``, and the
sorted parameter names indented by two spaces. NODE may be given with or without the leading
'/'. The node is looked for in the ROS graph of ROS_DOMAIN_ID for up to --timeout seconds.
When more than one live node has the name, dsmc_param refuses to act (exit 1): a parameter
request would reach either of them.

Differences from ros2cli, for scripts: every failure exits 1 (a refused set, a parameter that
is not set, a node not found; ros2cli exits 0 after a refused set), and arrays are printed as
lists (``Double values are: [0.5, 0.5]``, not ``array('d', [0.5, 0.5])``). Usage errors, such
as an integer outside int64, exit 2.
"""
from __future__ import annotations

import argparse
from collections.abc import Iterator, Sequence
import contextlib
import itertools
import os
import sys
import time
from typing import Any, Final

from rcl_interfaces.msg import Parameter as ParameterMessage
from rcl_interfaces.msg import ParameterValue
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter_client import AsyncParameterClient
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from ..nodes.presence import ANNOUNCEMENT_TYPE, Instance, live, PRESENCE_QOS, read_instances
from ..nodes.waitset import ManualCallbackGroup
from ..params.values import format_get_output, parse_parameter_value, parsed_from_message
from ..params.values import ParameterType, ParsedValue, TYPE_NAMES, VALUE_FIELDS

PROG: Final = 'dsmc_param'
DEFAULT_TIMEOUT: Final = 5.0
DEFAULT_SERVICE_TIMEOUT: Final = 5.0
GRAPH_POLL_PERIOD: Final = 0.1
DISCOVERY_SETTLE_TIME: Final = 0.5
"""After a node is found, how long to look for another of its name [s]."""
PRESENCE_LISTEN_TIME: Final = 1.5
"""How long to listen for the live instances of an ambiguous name [s] (announced each 1 s)."""

# Each call gets a fresh, hidden (leading '_') node name, so that calls made one after the
# other in one process (tests) never meet a not yet forgotten node of the same name.
_client_numbers = itertools.count()


class ParamCommandError(Exception):
    """A failure to report as ``dsmc_param: error: <message>`` with exit code 1."""


def absolute_node_name(node_name: str) -> str:
    """Return `node_name` with a leading '/' (relative names are in the root namespace)."""
    return node_name if node_name.startswith('/') else '/' + node_name


def to_parameter_value_message(value: ParsedValue) -> ParameterValue:
    """Return the rcl_interfaces ParameterValue message holding `value`."""
    message = ParameterValue(type=int(value.type))
    if value.type != ParameterType.NOT_SET:
        setattr(message, VALUE_FIELDS[value.type], value.value)
    return message


class ParameterSession:
    """A short-lived hidden node in a context of its own, to talk to one remote node."""

    def __init__(self, remote_node: str, timeout: float, service_timeout: float) -> None:
        """Remember what to talk to; `open` creates the context and the node."""
        self.remote_node = absolute_node_name(remote_node)
        self.timeout = timeout
        self.service_timeout = service_timeout
        self._context: Context | None = None
        self._node: Node | None = None
        self._executor: SingleThreadedExecutor | None = None
        self._client: AsyncParameterClient | None = None

    @contextlib.contextmanager
    def open(self) -> Iterator[ParameterSession]:  # noqa: A003 (session.open(), as a file's)
        """Create the context, node and executor; destroy them on exit, whatever happens."""
        # A context of our own leaves any context of the caller (a test's node) alone; no
        # signal handlers, so that Ctrl-C is Python's KeyboardInterrupt.
        self._context = Context()
        rclpy.init(args=[], context=self._context,
                   signal_handler_options=SignalHandlerOptions.NO)
        try:
            self._node = Node(f'_dsmc_param_{os.getpid()}_{next(_client_numbers)}',
                              context=self._context, start_parameter_services=False,
                              enable_rosout=False)
            self._executor = SingleThreadedExecutor(context=self._context)
            self._executor.add_node(self._node)
            yield self
        finally:
            if self._executor is not None:
                self._executor.shutdown(timeout_sec=0.0)
            if self._node is not None:
                self._node.destroy_node()
            rclpy.try_shutdown(context=self._context)

    def connect(self) -> AsyncParameterClient:
        """Wait for the remote node and its parameter services, within `timeout` in all.

        Raises:
            ParamCommandError: The node or its parameter services were not found in time.
        """
        assert self._node is not None, 'use within open()'
        deadline = time.monotonic() + self.timeout
        while self.remote_node not in self._graph_node_names():
            if time.monotonic() >= deadline:
                raise ParamCommandError(
                    f'Node not found: {self.remote_node} (waited {self.timeout:g} s on '
                    f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')}; is it running? "
                    'see --timeout)')
            time.sleep(GRAPH_POLL_PERIOD)
        self._refuse_an_ambiguous_name()
        self._client = AsyncParameterClient(self._node, self.remote_node)
        remaining = max(deadline - time.monotonic(), 0.0)
        if not self._client.wait_for_services(timeout_sec=remaining):
            raise ParamCommandError(
                f'Node {self.remote_node} found, but its parameter services did not become '
                f'available within {self.timeout:g} s')
        return self._client

    def call(self, future: Future) -> Any:
        """Spin until `future` is done; return its result.

        Raises:
            ParamCommandError: No response within `service_timeout`, or the call failed.
        """
        assert self._executor is not None, 'use within open()'
        self._executor.spin_until_future_complete(future, timeout_sec=self.service_timeout)
        if not future.done():
            future.cancel()
            raise ParamCommandError(
                f'No response from {self.remote_node} within {self.service_timeout:g} s '
                '(see --service-timeout)')
        if future.exception() is not None:
            raise ParamCommandError(
                f"Exception while calling service of node '{self.remote_node}': "
                f'{future.exception()}')
        return future.result()

    def _graph_node_names(self) -> set[str]:
        assert self._node is not None
        return set(self._graph_node_list())

    def _graph_node_list(self) -> list[str]:
        assert self._node is not None
        return [namespace.rstrip('/') + '/' + name
                for name, namespace in self._node.get_node_names_and_namespaces()]

    def _refuse_an_ambiguous_name(self) -> None:
        """Refuse to act when more than one live node has the name.

        A parameter request would reach either of them. The graph alone cannot tell: a node
        killed with SIGKILL stays in it for Fast DDS's 20 s lease. The dsmc nodes announce
        each running instance on ``<node>/_presence`` (dsmc_ros.nodes.presence); what is heard
        there is live. For a name the graph lists more than once, only one live instance may
        be heard; other nodes (which do not announce themselves) are refused outright.

        Raises:
            ParamCommandError: The name is ambiguous.
        """
        assert self._node is not None
        # The first entry of the name was just seen: let discovery find any other one.
        listed = 0
        settled = time.monotonic() + DISCOVERY_SETTLE_TIME
        while True:
            listed = max(listed, self._graph_node_list().count(self.remote_node))
            if time.monotonic() >= settled:
                break
            time.sleep(GRAPH_POLL_PERIOD)
        if listed <= 1:
            return
        heard: dict[str, tuple[Instance, float]] = {}
        subscription = self._node.create_subscription(
            ANNOUNCEMENT_TYPE, f'{self.remote_node}/_presence', lambda message: None,
            PRESENCE_QOS,
            callback_group=ManualCallbackGroup())
        try:
            deadline = time.monotonic() + PRESENCE_LISTEN_TIME
            while time.monotonic() < deadline:
                read_instances(subscription, heard)
                time.sleep(GRAPH_POLL_PERIOD)
        finally:
            self._node.destroy_subscription(subscription)
        instances = live(heard)
        if len(instances) == 1:
            return  # the other entries are ghosts of killed processes
        described = '; '.join(instance.describe() for instance in instances)
        raise ParamCommandError(
            f'{listed} nodes are named {self.remote_node}'
            + (f' ({len(instances)} live: {described})' if instances else '')
            + ': a parameter request would reach either of them; refusing to act (stop the '
            'extra one, or give it another name)')


def run_set(session: ParameterSession, name: str, value: ParsedValue) -> int:
    """Set one parameter; print the outcome like `ros2 param set`."""
    client = session.connect()
    parameter = ParameterMessage(name=name, value=to_parameter_value_message(value))
    response = session.call(client.set_parameters([parameter]))
    if len(response.results) != 1:
        raise ParamCommandError(
            f'Expected one result from {session.remote_node}, got {len(response.results)}')
    result = response.results[0]
    if result.successful:
        print('Set parameter successful' + (f': {result.reason}' if result.reason else ''))
        return 0
    print('Setting parameter failed' + (f': {result.reason}' if result.reason else ''),
          file=sys.stderr)
    return 1


def run_get(session: ParameterSession, name: str, hide_type: bool) -> int:
    """Print one parameter like `ros2 param get`; exit code 1 when it is not set."""
    client = session.connect()
    response = session.call(client.get_parameters([name]))
    if not response.values:
        print('Parameter not set', file=sys.stderr)
        return 1
    value = parsed_from_message(response.values[0])
    print(format_get_output(value, hide_type=hide_type))
    return 1 if value.type == ParameterType.NOT_SET else 0


def run_list(session: ParameterSession, param_type: bool) -> int:
    """Print the node's parameter names (sorted, indented) like `ros2 param list NODE`."""
    client = session.connect()
    names = sorted(session.call(client.list_parameters()).result.names)
    types: dict[str, str] = {}
    if param_type and names:
        descriptors = session.call(client.describe_parameters(names)).descriptors
        types = {d.name: TYPE_NAMES.get(d.type, f'unknown ({d.type})') for d in descriptors}
    for name in names:
        print(f'  {name} (type: {types.get(name, "unknown")})' if param_type else f'  {name}')
    return 0


def build_parser() -> argparse.ArgumentParser:
    """Command-line interface of dsmc_param."""
    parser = argparse.ArgumentParser(
        prog=PROG, description='Set, get or list the parameters of a running ROS 2 node '
        '(like ros2 param set/get/list).')
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument('node_name', metavar='NODE',
                        help='node name, with or without the leading "/"')
    common.add_argument('--timeout', metavar='SECONDS', type=float, default=DEFAULT_TIMEOUT,
                        help='wait this long for the node and its parameter services '
                        '(default %(default)s)')
    common.add_argument('--service-timeout', metavar='SECONDS', type=float,
                        default=DEFAULT_SERVICE_TIMEOUT,
                        help='wait this long for each service response (default %(default)s)')
    verbs = parser.add_subparsers(dest='verb', metavar='{set,get,list}', required=True)
    set_parser = verbs.add_parser('set', parents=[common], help='set a parameter')
    set_parser.add_argument('parameter_name', metavar='NAME', help='parameter name')
    set_parser.add_argument('value', metavar='VALUE',
                            help='value, read as YAML like ros2 param set: 0.5, 3, true, '
                            'text, [0.5, 0.5], ["a", "b"]')
    get_parser = verbs.add_parser('get', parents=[common], help='print a parameter')
    get_parser.add_argument('parameter_name', metavar='NAME', help='parameter name')
    get_parser.add_argument('--hide-type', action='store_true',
                            help='print the value only')
    list_parser = verbs.add_parser('list', parents=[common], help='list the parameter names')
    list_parser.add_argument('--param-type', action='store_true',
                             help="print each parameter's type too")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of dsmc_param; return the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    value: ParsedValue | None = None
    if args.verb == 'set':
        try:
            value = parse_parameter_value(args.value)
        except ValueError as error:
            parser.error(str(error))  # exits 2, like other usage errors
    session = ParameterSession(args.node_name, args.timeout, args.service_timeout)
    try:
        with session.open():
            if args.verb == 'set':
                assert value is not None
                return run_set(session, args.parameter_name, value)
            if args.verb == 'get':
                return run_get(session, args.parameter_name, args.hide_type)
            return run_list(session, args.param_type)
    except ParamCommandError as error:
        print(f'{PROG}: error: {error}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == '__main__':
    sys.exit(main())
