"""dsmc_param against a live rclpy node; parameter values to and from rcl_interfaces messages."""
from __future__ import annotations

from collections.abc import Iterator
import threading

from dsmc_ros.cli import param as param_cli
from dsmc_ros.cli.param import to_parameter_value_message
from dsmc_ros.params.values import ParameterType, parse_parameter_value, parsed_from_message
import pytest
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rcl_interfaces.msg import ParameterType as ParameterTypeMessage
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions


def test_parameter_type_codes_are_rcl_interfaces_ones() -> None:
    for member in ParameterType:
        assert getattr(ParameterTypeMessage, f'PARAMETER_{member.name}') == member.value


def test_parsed_value_round_trips_through_the_message() -> None:
    for text in ('true', '3', '0.5', 'foo', '[true]', '[1, 2]', '[0.5, 1.5]', '[a, b]', '[]'):
        parsed = parse_parameter_value(text)
        assert parsed_from_message(to_parameter_value_message(parsed)) == parsed


# --- against a live node ---------------------------------------------------------------------

class LiveNode:
    """An rclpy node `dsmc_param_test_node` spun by a thread in a context of its own."""

    NAME = 'dsmc_param_test_node'

    def __init__(self, domain_id: int) -> None:
        self.context = Context()
        rclpy.init(args=[], context=self.context, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = None
        self.executor = None
        self.thread = None
        try:
            self.node = Node(self.NAME, context=self.context)
            self.node.declare_parameter(
                'x', 1.0, ParameterDescriptor(description='must not be negative'))
            self.node.declare_parameter('gains', [0.5, 0.5])
            self.node.declare_parameter('law', 'model_free_dsmc')
            self.node.declare_parameter('enabled', True)

            def reject_negative_x(parameters: list) -> SetParametersResult:
                for parameter in parameters:
                    if parameter.name == 'x' and parameter.value < 0.0:
                        return SetParametersResult(
                            successful=False, reason=f'x must be >= 0, got {parameter.value}')
                return SetParametersResult(successful=True)

            self.node.add_on_set_parameters_callback(reject_negative_x)
            self.executor = SingleThreadedExecutor(context=self.context)
            self.executor.add_node(self.node)
            self.thread = threading.Thread(target=self.executor.spin, daemon=True)
            self.thread.start()
        except BaseException:
            self.close()
            raise

    def value(self, name: str) -> object:
        return self.node.get_parameter(name).value

    def close(self) -> None:
        if self.executor is not None:
            self.executor.shutdown(timeout_sec=5.0)
        if self.thread is not None:
            self.thread.join(timeout=5.0)
            assert not self.thread.is_alive(), 'executor thread did not stop'
        if self.node is not None:
            self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def live_node(fresh_domain_id: int, monkeypatch: pytest.MonkeyPatch) -> Iterator[LiveNode]:
    # dsmc_param reads the domain from the environment, as a separate process would.
    monkeypatch.setenv('ROS_DOMAIN_ID', str(fresh_domain_id))
    node = LiveNode(fresh_domain_id)
    try:
        yield node
    finally:
        node.close()


def test_set_get_list_against_a_live_node(live_node: LiveNode,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    assert param_cli.main(['set', '/' + LiveNode.NAME, 'x', '0.5']) == 0
    assert capsys.readouterr().out == 'Set parameter successful\n'
    assert live_node.value('x') == 0.5

    # Without the leading '/', like ros2 param.
    assert param_cli.main(['get', LiveNode.NAME, 'x']) == 0
    assert capsys.readouterr().out == 'Double value is: 0.5\n'

    assert param_cli.main(['set', LiveNode.NAME, 'gains', '[0.25, 2.0]']) == 0
    assert capsys.readouterr().out == 'Set parameter successful\n'
    assert list(live_node.value('gains')) == [0.25, 2.0]
    assert param_cli.main(['get', LiveNode.NAME, 'gains']) == 0
    assert capsys.readouterr().out == 'Double values are: [0.25, 2.0]\n'

    assert param_cli.main(['get', LiveNode.NAME, 'law', '--hide-type']) == 0
    assert capsys.readouterr().out == 'model_free_dsmc\n'

    assert param_cli.main(['list', LiveNode.NAME]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines == sorted(lines)
    assert {'  x', '  gains', '  law', '  enabled', '  use_sim_time'} <= set(lines)

    assert param_cli.main(['list', LiveNode.NAME, '--param-type']) == 0
    lines = capsys.readouterr().out.splitlines()
    assert '  x (type: double)' in lines
    assert '  gains (type: double array)' in lines
    assert '  enabled (type: boolean)' in lines


def test_rejected_value_prints_the_reason_and_keeps_the_value(
        live_node: LiveNode, capsys: pytest.CaptureFixture[str]) -> None:
    assert param_cli.main(['set', LiveNode.NAME, 'x', '-0.5']) == 1
    captured = capsys.readouterr()
    assert captured.out == ''
    assert captured.err == 'Setting parameter failed: x must be >= 0, got -0.5\n'
    assert live_node.value('x') == 1.0

    # The type check of rclpy: '2' is an integer, x is a double.
    assert param_cli.main(['set', LiveNode.NAME, 'x', '2']) == 1
    captured = capsys.readouterr()
    assert captured.err.startswith('Setting parameter failed: Wrong parameter type')
    assert live_node.value('x') == 1.0

    # A nested list is sent as text, which the node refuses for a double array.
    assert param_cli.main(['set', LiveNode.NAME, 'gains', '[[1.0], [2.0]]']) == 1
    assert capsys.readouterr().err.startswith('Setting parameter failed: Wrong parameter type')
    assert list(live_node.value('gains')) == [0.5, 0.5]


def test_get_of_an_undeclared_parameter_fails(live_node: LiveNode,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    assert param_cli.main(['get', LiveNode.NAME, 'no_such_parameter']) == 1
    assert capsys.readouterr().err == 'Parameter not set\n'


def test_missing_node_is_an_error_after_the_timeout(live_node: LiveNode,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    assert param_cli.main(['get', '/no_such_node', 'x', '--timeout', '0.5']) == 1
    error = capsys.readouterr().err
    assert error.startswith('dsmc_param: error: Node not found: /no_such_node (waited 0.5 s')


def test_value_outside_int64_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        param_cli.main(['set', 'node', 'n', str(2 ** 64)])
    assert exit_info.value.code == 2
    assert '64-bit' in capsys.readouterr().err


def test_an_ambiguous_node_name_is_refused(live_node: LiveNode, fresh_domain_id: int,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    twin = LiveNode(fresh_domain_id)  # a second live node of the same name
    try:
        assert param_cli.main(['set', LiveNode.NAME, 'x', '0.25', '--timeout', '20']) == 1
        error = capsys.readouterr().err
        assert error.startswith(f'dsmc_param: error: 2 nodes are named /{LiveNode.NAME}: a '
                                'parameter request would reach either of them; refusing')
        assert live_node.value('x') == twin.value('x') == 1.0  # neither was changed
    finally:
        twin.close()


def test_two_live_dsmc_nodes_of_one_name_are_named_in_the_refusal(
        fresh_domain_id: int, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv('ROS_DOMAIN_ID', str(fresh_domain_id))
    from dsmc_ros.nodes.controller import DsmcController
    from harness.ros import params_file_args, ros_harness
    with ros_harness(fresh_domain_id) as first, ros_harness(fresh_domain_id) as second:
        for harness in (first, second):
            harness.add(DsmcController(context=harness.context, cli_args=params_file_args()))
        stop = threading.Event()

        def spin() -> None:
            while not stop.is_set():
                first.spin_some()
                second.spin_some()
        spinner = threading.Thread(target=spin, daemon=True)
        spinner.start()
        try:
            assert param_cli.main(['get', 'dsmc_controller', 'epsilon', '--timeout', '20']) == 1
        finally:
            stop.set()
            spinner.join(timeout=10.0)
        error = capsys.readouterr().err
        assert '2 nodes are named /dsmc_controller (2 live: pid ' in error
        assert 'refusing to act' in error
