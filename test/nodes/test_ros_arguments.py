"""dsmc_bringup's string arguments for the nodes, as rcl parses them in a node of this process."""
from dsmc_ros.cli import bringup
import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions


@pytest.mark.parametrize('value', ['/tmp/runs/x/bag', "/tmp/it's: # odd", '123', 'true', ''])
def test_ros_string_argument_is_read_back_by_rcl_as_that_string(value: str) -> None:
    context = Context()
    rclpy.init(args=['--ros-args', '-p', f'p:={bringup.ros_string_argument(value)}'],
               context=context, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = Node('ros_string_argument_test', context=context,
                    automatically_declare_parameters_from_overrides=True)
        try:
            assert node.get_parameter('p').value == value
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
