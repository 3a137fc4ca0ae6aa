"""The offline reading of params files and -p overrides against rcl and rclpy themselves.

For each case a node is created in a private context from the same command line: the
parameter overrides rclpy hands to it must be exactly what `ParameterSet.effective` gives, and
a command line rcl refuses must be refused by `check_node_arguments` too (with one line
instead of rcl's traceback).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from dsmc_ros.interface import CONTROLLER_NODE, PLANT_NODE, RECORDER_NODE
from dsmc_ros.nodes.controller import DsmcController
from dsmc_ros.nodes.plant import DsmcPlant
from dsmc_ros.nodes.recorder import Recorder
from dsmc_ros.params import ConfigError, SPECS
from dsmc_ros.params.arguments import parse_node_arguments
from dsmc_ros.params.files import is_rclpy_parameter
import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter


def rclpy_overrides(argv: list[str], name: str, namespace: str = '/') -> dict[str, Any] | None:
    """Return {name: value} rclpy gives node `namespace/name` from `argv`, None if rcl fails."""
    context = Context()
    try:
        rclpy.init(args=argv, context=context)
    except Exception:  # rcl refused the arguments (RCLError)
        return None
    try:
        node = Node(name, namespace=namespace, context=context)
        try:
            return {key: parameter.value for key, parameter in node._parameter_overrides.items()}
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def ours(argv: list[str], name: str) -> dict[str, Any]:
    arguments = parse_node_arguments(argv, name)
    return {key: assignment.value for key, (assignment, _) in
            arguments.parameters.effective(arguments.fully_qualified_name).items()}


def same(a: dict[str, Any], b: dict[str, Any]) -> bool:
    def normal(value: Any) -> Any:
        if isinstance(value, float) and math.isnan(value):
            return 'nan'
        return [normal(v) for v in value] if isinstance(value, (list, tuple)) else value

    return ({k: (type(v).__name__ if not isinstance(v, (list, tuple)) else 'list', normal(v))
             for k, v in a.items()}
            == {k: (type(v).__name__ if not isinstance(v, (list, tuple)) else 'list', normal(v))
                for k, v in b.items()})


SCALARS = ['1e-4', 'y', 'on', 'OFF', '0x10', '-0x10', '010', '08', '.inf', '-.INF', 'nan',
           'Infinity', '1_000', '~', 'null', "'5'", '"true"', '1e999', '1e-400',
           '99999999999999999999', '0x1p3', '+5', '1.', '.5', '!!str 5', '!!float 1',
           '[1, 2]', '[y, n]', '[a, "b"]', '[1.5, 2.5]', 'abc def', '"a: b"']


def test_scalars_and_lists_are_typed_as_rcl_types_them(tmp_path: Path) -> None:
    path = tmp_path / 'scalars.yaml'
    path.write_text('dsmc_plant:\n  ros__parameters:\n'
                    + ''.join(f'    p{i}: {text}\n' for i, text in enumerate(SCALARS))
                    + '    ns:\n      inner: 3\n')
    argv = ['x', '--ros-args', '--params-file', str(path)]
    theirs = rclpy_overrides(argv, 'dsmc_plant')
    assert theirs is not None
    assert same(ours(argv, 'dsmc_plant'), theirs)


@pytest.mark.parametrize('value', ['1', '1.0', '1e-4', "'text'", '[0, 0]', '[0.5, 0.5]', 'true',
                                   '[a, b]', '0x10'])
def test_overrides_are_typed_as_rcl_types_them(value: str) -> None:
    argv = ['x', '--ros-args', '-p', f'v:={value}']
    theirs = rclpy_overrides(argv, 'dsmc_plant')
    assert theirs is not None and same(ours(argv, 'dsmc_plant'), theirs)


def test_sections_overrides_and_remaps_apply_in_rcl_order(tmp_path: Path) -> None:
    first = tmp_path / 'a.yaml'
    first.write_text('dsmc_plant:\n  ros__parameters:\n    m1: 2.0\n    m3: 1\n'
                     '/**:\n  ros__parameters:\n    m1: 3.0\n    m2: 3.0\n'
                     '/**/dsmc_plant:\n  ros__parameters:\n    m4: 4\n'
                     '/arm/*:\n  ros__parameters:\n    m5: 5\n'
                     'arm:\n  dsmc_plant:\n    ros__parameters:\n      m6: 6\n'
                     '/*/dsmc_plant:\n  ros__parameters:\n    m7: 7\n')
    second = tmp_path / 'b.yaml'
    second.write_text('/dsmc_plant:\n  ros__parameters:\n    m2: 4.0\n')
    for extra in ([], ['-r', '__ns:=/arm'], ['-r', 'dsmc_plant:__node:=other'],
                  ['-r', '__ns:=/arm', '-r', '__node:=plant2']):
        argv = ['x', '--ros-args', '--params-file', str(first), '-p', 'm2:=5.0',
                '-p', 'dsmc_plant:m3:=9', '--params-file', str(second), *extra]
        arguments = parse_node_arguments(argv, 'dsmc_plant')
        namespace, _, name = arguments.fully_qualified_name.rpartition('/')
        theirs = rclpy_overrides(argv, name, namespace or '/')
        assert theirs is not None
        assert same(ours(argv, 'dsmc_plant'), theirs), extra


@pytest.mark.parametrize('text', [
    'dsmc_plant:\n  ros__parameters:\n    l: [0, 0.5]\n',
    'dsmc_plant:\n  ros__parameters:\n    a: &x 1\n    b: *x\n',
    'dsmc_plant:\n  ros__parameters:\n    m1:\n',
    'dsmc_plant:\n  ros__parameters:\n    m1: 1\n  foo: 2\n',
    'dsmc-plant:\n  ros__parameters:\n    m1: 1\n',
    'ros__parameters:\n  m1: 1\n',
    '- a\n',
    'dsmc_plant:\n  ros__parameters: 3\n',
    'dsmc_plant: 3\n',
    'dsmc_plant:\n  ros__parameters:\n    m1: [1.0\n',
])
def test_what_rcl_refuses_is_refused_in_one_line(tmp_path: Path, text: str) -> None:
    path = tmp_path / 'bad.yaml'
    path.write_text(text)
    argv = ['x', '--ros-args', '--params-file', str(path)]
    assert rclpy_overrides(argv, 'dsmc_plant') is None
    with pytest.raises(ConfigError) as refused:
        parse_node_arguments(argv, 'dsmc_plant')
    assert '\n' not in str(refused.value) and str(path) in str(refused.value)


@pytest.mark.parametrize('text', [
    'dsmc_plant:\n  ros__parameters:\n    l: [[1]]\n',
    'dsmc_plant:\n  ros__parameters:\n    l: [{a: 1}]\n',
    'dsmc_plant:\n  ros__parameters:\n    l: []\n',
    'dsmc_plant:\n  ros__parametersX:\n    m1: 1\n',
    '5\n',
])
def test_deliberately_stricter_than_rcl(tmp_path: Path, text: str) -> None:
    """Refuse what rcl accepts as nonsense: a nested list flattened, a typo of the key, ..."""
    path = tmp_path / 'odd.yaml'
    path.write_text(text)
    argv = ['x', '--ros-args', '--params-file', str(path)]
    assert rclpy_overrides(argv, 'dsmc_plant') is not None
    with pytest.raises(ConfigError):
        parse_node_arguments(argv, 'dsmc_plant')


def test_every_parameter_a_node_declares_is_in_the_table(tmp_path: Path) -> None:
    """check_node_arguments refuses names outside the table: the nodes declare no others."""
    context = Context()
    rclpy.init(context=context)
    try:
        for name, make in (
                (PLANT_NODE, lambda: DsmcPlant(context=context)),
                (CONTROLLER_NODE, lambda: DsmcController(context=context)),
                (RECORDER_NODE, lambda: Recorder(context=context, parameter_overrides=[
                    Parameter('bag_path', value=str(tmp_path / 'bag'))]))):
            node = make()
            try:
                declared = {n for n in node._parameters if not is_rclpy_parameter(n)}
                assert declared == set(SPECS[name]), name
            finally:
                if hasattr(node, 'close'):
                    node.close()
                node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
