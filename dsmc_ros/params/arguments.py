"""A node's ROS command line checked before rclpy.init: the same checks as `load_scenario`.

    check_node_arguments(sys.argv, PLANT_NODE)   # raises ConfigError with one line

reads the ROS arguments the way rcl does: every ``--ros-args`` section up to ``--``, in it
every ``--params-file FILE`` and ``-p``/``--param [node:]name:=value`` in order (a later value
wins), and the ``-r``/``--remap`` rules ``__node``/``__name`` and ``__ns`` that give the node's
fully qualified name, which decides the sections rclpy applies to it. The values are then
checked with `dsmc_ros.params.files.node_values`, so a bad file gives the node the message
dsmc_sim and dsmc_bringup give for it.

Other ROS arguments (``-e``, ``--log-level``, ...) are skipped with their value; rcl checks
them. No rclpy here.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Final

from .files import (
    build_scenario, check_file_values, controller_config, node_values, plant_config)
from .rcl_params import ConfigError, is_wildcard, ParameterSet, parse_override
from .rcl_params import read_params_file
from ..interface import CONTROLLER_NODE, PLANT_NODE

ROS_ARGS_FLAG: Final = '--ros-args'
ROS_ARGS_END: Final = '--'
PARAM_FLAGS: Final = ('-p', '--param')
PARAMS_FILE_FLAG: Final = '--params-file'
REMAP_FLAGS: Final = ('-r', '--remap')
#: rcl (Jazzy) flags that take the next argument as their value.
OTHER_VALUE_FLAGS: Final = ('-e', '--enclave', '--log-level', '--log-config-file',
                            '--log-file-name')
#: The nodes whose sample time and joints must agree (the two ends of the loop).
LOOP_PEERS: Final = {PLANT_NODE: CONTROLLER_NODE, CONTROLLER_NODE: PLANT_NODE}


@dataclass(frozen=True)
class NodeArguments:
    """What a node's ROS arguments say about its parameters and its name.

    Attributes:
        parameters: Sections from every params file and override, in rcl's order.
        name: The node name after ``__node`` / ``__name`` remaps.
        namespace: The namespace after ``__ns`` remaps ('/' by default).
    """

    parameters: ParameterSet
    name: str
    namespace: str

    @property
    def fully_qualified_name(self) -> str:
        """Return e.g. '/dsmc_plant' or '/arm/dsmc_plant'."""
        return self.namespace.rstrip('/') + '/' + self.name


def ros_arguments(argv: Sequence[str]) -> list[str]:
    """Return the arguments inside the ``--ros-args`` sections of `argv`, in order."""
    inside = False
    result: list[str] = []
    for argument in argv:
        if argument == ROS_ARGS_FLAG:
            inside = True
        elif inside and argument == ROS_ARGS_END:
            inside = False
        elif inside:
            result.append(argument)
    return result


def parse_node_arguments(argv: Sequence[str], node: str) -> NodeArguments:
    """Read the params files, overrides and name remaps of `node` from `argv`.

    Raises:
        ConfigError: A flag lacks its value, a params file cannot be read or rcl would refuse
            it, or an override is not ``name:=value``.
    """
    arguments = ros_arguments(argv)
    parameters = ParameterSet()
    name, namespace = node, '/'
    index = 0
    while index < len(arguments):
        flag = arguments[index]
        takes_value = (flag in PARAM_FLAGS or flag == PARAMS_FILE_FLAG or flag in REMAP_FLAGS
                       or flag in OTHER_VALUE_FLAGS)
        if not takes_value:
            index += 1
            continue
        if index + 1 >= len(arguments) or arguments[index + 1] == ROS_ARGS_END:
            raise ConfigError(f'{flag} needs a value after it')
        value = arguments[index + 1]
        index += 2
        if flag in PARAM_FLAGS:
            parse_override(value, parameters)
        elif flag == PARAMS_FILE_FLAG:
            read_params_file(value, parameters)
        elif flag in REMAP_FLAGS:
            target, separator, replacement = value.partition(':=')
            prefix, _, source = target.rpartition(':')
            if not separator or (prefix and prefix != node):
                continue
            if source in ('__node', '__name'):
                name = replacement
            elif source == '__ns':
                namespace = replacement if replacement.startswith('/') else '/' + replacement
    return NodeArguments(parameters, name, namespace)


def _file_of(origin: str) -> str:
    """Return the file of an origin ``FILE:LINE``; an override's origin as it is."""
    head, _, tail = origin.rpartition(':')
    return head if head and tail.isdigit() else origin


def _own_origin(arguments: NodeArguments, node: str) -> str:
    """Return the file (or override) of the first section that sets the node's values."""
    name = arguments.namespace.rstrip('/') + '/' + node
    for section, _ in arguments.parameters.matching(name):
        return _file_of(arguments.parameters.first_origin[section])
    return node


def _check_own_config(arguments: NodeArguments, node: str, values: dict[str, Any]) -> None:
    """Build the node's own configuration, so a robot it cannot use stops it before rclpy.

    The plant's URDF, its vectors and payload change; the controller's when it has its
    nominal model without the plant (closed form, or a URDF of its own).
    """
    if node not in LOOP_PEERS:
        return
    origin = _own_origin(arguments, node)
    try:
        if node == PLANT_NODE:
            check_file_values(origin, {node: values}, plant_config(values))
        elif values.get('nominal_model') != 'robot_description' or values.get(
                'robot_description') or values.get('robot_description_file'):
            controller_config(values)
    except ConfigError as error:
        text = str(error)
        raise ConfigError(text if text.startswith(f'{origin}:') else f'{origin}: {text}') from None


def _check_loop_peer(arguments: NodeArguments, node: str, values: dict[str, Any]) -> None:
    """Refuse values that disagree with the other end of the loop, if the arguments name it.

    Only when a section of the arguments is the peer's own (not a wildcard): then the file is
    meant for both nodes, and a disagreement would make the loop wait forever.
    """
    peer = LOOP_PEERS.get(node)
    if peer is None:
        return
    peer_name = arguments.namespace.rstrip('/') + '/' + peer
    own_sections = [section for section, _ in arguments.parameters.matching(peer_name)
                    if not is_wildcard(section)]
    if not own_sections:
        return
    try:
        peer_values = node_values(arguments.parameters, peer, peer_name)
    except ConfigError:
        return  # the peer refuses its own values when it starts
    configs = {node: values, peer: peer_values}
    path = _file_of(arguments.parameters.first_origin[own_sections[0]])
    build_scenario(path, configs)


def check_node_arguments(argv: Sequence[str], node: str) -> dict[str, Any]:
    """Check a node's params files and overrides before rclpy.init; return its values.

    Args:
        argv: The process arguments as rclpy.init gets them (sys.argv, or `args`).
        node: The node's name in the code: dsmc_plant, dsmc_controller or dsmc_recorder.

    Returns:
        {parameter: value} of the node's table set by the arguments, integers widened to
        floats where the table has a float (rcl would give the node the integer).

    Raises:
        ConfigError: One line, the same as `load_scenario` gives for the same file: a file
            rcl cannot read, an unknown name in the node's section (or in ``/**`` unknown to
            every dsmc node), a bad value, a robot the node cannot use (a URDF refused,
            vectors of the wrong length, a payload on an unknown link), or (plant and
            controller, when the arguments also have the other's section) a sample time or
            joints that disagree.
    """
    arguments = parse_node_arguments(argv, node)
    values = node_values(arguments.parameters, node, arguments.fully_qualified_name)
    _check_own_config(arguments, node, values)
    _check_loop_peer(arguments, node, values)
    return values
