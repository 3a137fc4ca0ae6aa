"""Params files read as rcl reads them, checked like the nodes check them (no ROS).

test/nodes/test_params_like_rcl.py compares the reading with rcl itself.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

from dsmc_ros.interface import CONTROLLER_NODE, PLANT_NODE, RECORDER_NODE
from dsmc_ros.params import (
    check_node_arguments, ConfigError, load_params_file, load_scenario, validate)
from dsmc_ros.params import rcl_params
from dsmc_ros.params.arguments import parse_node_arguments, ros_arguments
from dsmc_ros.params.input_file import MAX_INPUT_FILE_BYTES, MAX_YAML_DEPTH
from dsmc_ros.params.rcl_params import (
    ParameterSet, parse_override, rcl_scalar, read_params_file, section_matches)
from harness.paths import PAPER
from harness.processes import fail_if_blocked
import pytest


def write(tmp_path: Path, text: str, name: str = 'p.yaml') -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def node_reason(params: Path, node: str) -> str:
    """Return the one line the node's own check gives for `params`."""
    with pytest.raises(ConfigError) as refused:
        check_node_arguments([f'{node}_exe', '--ros-args', '--params-file', str(params)], node)
    return str(refused.value)


def plant_file(tmp_path: Path, line: str) -> Path:
    return write(tmp_path, f'dsmc_plant:\n  ros__parameters:\n    {line}\n')


@pytest.mark.parametrize('text, value', [
    ('1', 1), ('-7', -7), ('+5', 5), ('0x10', 16), ('-0x10', -16), ('010', 8),
    ('1.0', 1.0), ('1.', 1.0), ('.5', 0.5), ('1e-4', 1e-4), ('08', 8.0), ('0x1p3', 8.0),
    ('99999999999999999999', 1e20), ('.inf', math.inf), ('-.INF', -math.inf),
    ('Infinity', math.inf), ('true', True), ('y', True), ('On', True), ('no', False),
    ('OFF', False), ('abc', 'abc'), ('1_000', '1_000'), ('~', '~'), ('null', 'null'),
    ('1e999', '1e999'), ('1e-400', '1e-400'),
])
def test_plain_scalars_are_read_as_rcl_reads_them(text: str, value: object) -> None:
    got = rcl_scalar(text, quoted=False)
    assert type(got) is type(value) and got == value
    assert rcl_scalar(text, quoted=True) == text  # quoted: always the string


def test_nan_and_quoted_and_tagged_scalars(tmp_path: Path) -> None:
    assert math.isnan(rcl_scalar('.nan', quoted=False))
    assert math.isnan(rcl_scalar('nan', quoted=False))
    path = write(tmp_path, "n:\n  ros__parameters:\n    a: '5'\n    b: !!str 5\n    c: !!float 1\n"
                 '    d: [y, n]\n    e: "1e-4"\n    ns:\n      inner: 3\n')
    values = {name: a.value for name, a in read_params_file(path).sections['n'].items()}
    assert values == {'a': '5', 'b': '5', 'c': 1, 'd': [True, False], 'e': '1e-4',
                      'ns.inner': 3}


@pytest.mark.parametrize('text, reason', [
    ('dsmc_plant:\n  ros__parameters:\n    lambda: [0, 0.5]\n',
     r'p.yaml:3: dsmc_plant: lambda: a list must not mix types, got double and integer \(write '
     r'0.0, not 0, in a list of doubles\)'),
    ('dsmc_plant:\n  ros__parameters:\n    a: &x 1\n    b: *x\n',
     r'p.yaml:4: rcl does not support YAML aliases \(\*x\)'),
    ('dsmc_plant:\n  ros__parameters:\n    m1:\n', 'p.yaml:3: dsmc_plant: m1 has no value'),
    ('dsmc_plant:\n  ros__parameters:\n    m1: 1.0\n  foo: 2\n',
     "p.yaml:4: 'foo' needs a mapping below it; parameters go under dsmc_plant: "
     'ros__parameters:'),
    ('dsmc_plant:\n  ros__parameter:\n    m1: 1.0\n',
     "p.yaml:2: 'ros__parameter': did you mean ros__parameters?"),
    ('ros__parameters:\n  m1: 1\n', 'p.yaml:1: ros__parameters needs a node name above it'),
    ('dsmc-plant:\n  ros__parameters:\n    m1: 1\n',
     "p.yaml:2: section 'dsmc-plant': 'dsmc-plant' is not a node or namespace name"),
    ('dsmc_plant:\n  ros__parameters:\n    l: [[1]]\n',
     'p.yaml:3: dsmc_plant: l: a list item must be a plain value'),
    ('dsmc_plant:\n  ros__parameters:\n    l: []\n',
     r'p.yaml:3: dsmc_plant: l: an empty list \[\] has no type'),
    ('dsmc_plant:\n  ros__parameters: 3\n',
     "p.yaml:2: section 'dsmc_plant': ros__parameters must be a mapping"),
    ('- a\n', 'p.yaml:1: a params file is a mapping of node names'),
    ('dsmc_plant:\n  ros__parameters:\n    m1: [1.0\n',
     r"p.yaml:4:1: malformed YAML: expected ',' or '\]', but got '<stream end>' \(while "
     'parsing a flow sequence at line 3\\)'),
    (b'\xff\xfe', 'p.yaml: not UTF-8 text'),
])
def test_files_rcl_refuses_are_refused_in_one_line(tmp_path: Path, text: str | bytes,
                                                   reason: str) -> None:
    path = tmp_path / 'p.yaml'
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    with pytest.raises(ConfigError, match=reason) as caught:
        read_params_file(path)
    assert '\n' not in str(caught.value)


def test_a_missing_or_unreadable_params_file_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match='^cannot read params file .*none.yaml: No such file '
                       'or directory$'):
        load_scenario(tmp_path / 'none.yaml')
    with pytest.raises(ConfigError, match='it is a directory, not a regular file$'):
        load_scenario(tmp_path)


def test_a_fifo_a_device_or_a_folder_is_refused_at_once_naming_what_it_is(
        tmp_path: Path) -> None:
    """A FIFO hung every reader, /dev/zero was read until 7.5 GB, a folder "did not exist"."""
    fifo = tmp_path / 'params.yaml'
    os.mkfifo(fifo)
    for path, kind in ((fifo, 'a FIFO (named pipe)'), (Path('/dev/zero'), 'a character device'),
                       (tmp_path, 'a directory')):
        reason = f'cannot read params file {path}: it is {kind}, not a regular file'
        with fail_if_blocked(), pytest.raises(ConfigError) as refused:
            load_scenario(path)
        assert str(refused.value) == reason
        with fail_if_blocked():
            assert node_reason(path, PLANT_NODE) == reason  # a node started by hand, alike


def test_a_params_file_over_the_size_cap_is_refused(tmp_path: Path) -> None:
    text = PAPER.read_text()
    padded = text + '#' * (MAX_INPUT_FILE_BYTES - len(text.encode()) - 1) + '\n'
    path = write(tmp_path, padded)
    assert path.stat().st_size == MAX_INPUT_FILE_BYTES
    assert load_scenario(path) == load_scenario(PAPER)  # at the cap: read
    path.write_text(padded + '\n')
    with pytest.raises(ConfigError, match=f'^cannot read params file {path}: it is larger '
                       r'than 256 KiB \(a params file is a few KiB\)$'):
        load_scenario(path)


def test_deep_nesting_and_huge_numbers_give_one_line(tmp_path: Path) -> None:
    """3,000 levels were a RecursionError, a 5,001-digit integer a ValueError traceback."""
    head = 'dsmc_plant:\n  ros__parameters:\n'
    cases = {
        f'{head}    a: {"[" * 3000}{"]" * 3000}\n': 'p.yaml:3: nested deeper than 32 levels',
        f'{head}    a: {"{b: " * 3000}1{"}" * 3000}\n': 'p.yaml:3: nested deeper than 32 levels',
        f'{head}    m1: {"1" * 5001}\n': "p.yaml:3: dsmc_plant: m1 must be a number, got '"
        + '1' * 56 + '... (5003 characters)',
        f'{head}    substeps: 0x{"f" * 5001}\n': 'p.yaml:3: dsmc_plant: substeps must be a number',
        f'{head}    joints: [{", ".join(["j"] * 25_000)}]\n': 'p.yaml:3: more than 20000 values',
    }
    for text, reason in cases.items():
        path = write(tmp_path, text)
        with pytest.raises(ConfigError) as refused:
            load_scenario(path)
        message = str(refused.value)
        assert message.startswith(str(tmp_path / reason)), message
        assert '\n' not in message and len(message) < 300
    # 32 levels are read (parameter namespaces a.a.a...), 33 are not
    deepest = ('n:\n  ros__parameters:\n    ' + '{a: ' * (MAX_YAML_DEPTH - 3) + '1'
               + '}' * (MAX_YAML_DEPTH - 3) + '\n')
    name = '.'.join(['a'] * (MAX_YAML_DEPTH - 3))
    assert read_params_file(write(tmp_path, deepest)).sections['n'][name].value == 1
    with pytest.raises(ConfigError, match='nested deeper than 32 levels'):
        read_params_file(write(tmp_path, deepest.replace('{a: ', '{a: {a: ', 1) + '}'))
    # overrides too; and numbers beyond any type are what rcl makes of them: strings
    with pytest.raises(ConfigError, match=r'^-p a:=\[\[.*: nested deeper than 32 levels$'):
        parse_override('a:=' + '[' * 3000 + ']' * 3000)
    for text in ('1' * 5001, '-' + '9' * 5001, '0x' + 'f' * 5001, '0' * 5000 + '7', '0x1p-99999'):
        expected = 7 if text.endswith('7') else text
        assert rcl_scalar(text, quoted=False) == expected


def test_a_params_file_is_parsed_once_per_process_and_never_stale(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    parses = []
    parse = rcl_params._parse_params_text

    def counted(text: str, shown: str) -> ParameterSet:
        parses.append(shown)
        return parse(text, shown)

    monkeypatch.setattr(rcl_params, '_parse_params_text', counted)
    path = write(tmp_path, PAPER.read_text())
    argv = ['plant_node', '--ros-args', '--params-file', str(path)]
    for _ in range(3):
        load_scenario(path)
        check_node_arguments(argv, PLANT_NODE)
        check_node_arguments(argv, CONTROLLER_NODE)
        load_params_file(path)
    assert parses == [str(path)]
    # the same size and inode, changed within the same clock tick: read again, not stale
    path.write_text(PAPER.read_text().replace('m1: 1.0 ', 'm1: 2.0 ', 1))
    assert load_scenario(path)[0].arm.m1 == 2.0
    assert len(parses) == 2
    # a refusal is kept too, and the values handed out are copies
    bad = write(tmp_path, 'dsmc_plant:\n  ros__parameters:\n    m1: "x"\n', 'bad.yaml')
    for _ in range(2):
        with pytest.raises(ConfigError, match='m1 must be a number'):
            load_scenario(bad)
    assert len(parses) == 3
    load_params_file(path)[PLANT_NODE]['joints'].append('spoiled')
    assert load_params_file(path)[PLANT_NODE]['joints'] == ['joint1', 'joint2']


@pytest.mark.parametrize('section, name, applies', [
    ('/**', '/dsmc_plant', True), ('/**', '/a/b/dsmc_plant', True),
    ('dsmc_plant', '/dsmc_plant', True), ('/dsmc_plant', '/dsmc_plant', True),
    ('*', '/dsmc_plant', True), ('*', '/a/dsmc_plant', False), ('/a/*', '/a/x', True),
    ('/**/dsmc_plant', '/dsmc_plant', True), ('/**/dsmc_plant', '/q/r/dsmc_plant', True),
    ('/arm/dsmc_plant', '/dsmc_plant', False), ('dsmc_plant', '/dsmc_controller', False),
    ('/*/dsmc_plant', '/a/dsmc_plant', True), ('/*/dsmc_plant', '/dsmc_plant', False),
])
def test_sections_apply_to_nodes_as_rclpy_matches_them(section: str, name: str,
                                                       applies: bool) -> None:
    assert section_matches(section, name) is applies


def test_later_sections_and_overrides_win_in_rcl_order(tmp_path: Path) -> None:
    first = write(tmp_path, 'dsmc_plant:\n  ros__parameters:\n    m1: 2.0\n'
                  '/**:\n  ros__parameters:\n    m1: 3.0\n    m2: 3.0\n', 'a.yaml')
    second = write(tmp_path, '/dsmc_plant:\n  ros__parameters:\n    m2: 4.0\n', 'b.yaml')
    parameters = read_params_file(second, read_params_file(first))
    effective = parameters.effective('/dsmc_plant')
    # Sections in the order they first appear: dsmc_plant, /**, /dsmc_plant.
    assert {name: a.value for name, (a, _) in effective.items()} == {'m1': 3.0, 'm2': 4.0}
    assert effective['m2'][0].origin.endswith('b.yaml:3')
    # A -p override goes to /**, which came second: it does not beat /dsmc_plant's m2.
    parse_override('m2:=5.0', parameters)
    assert parameters.effective('/dsmc_plant')['m2'][0].value == 4.0
    # dsmc_plant:m2 goes to the section dsmc_plant, which came first: still not.
    parse_override('dsmc_plant:m2:=6.0', parameters)
    assert parameters.effective('/dsmc_plant')['m2'][0].value == 4.0
    parse_override('dsmc_plant:m3:=6.0', parameters)
    assert parameters.effective('/dsmc_plant')['m3'][0].origin == '-p dsmc_plant:m3:=6.0'


@pytest.mark.parametrize('rule, reason', [
    ('m1', 'a parameter override is NAME:=VALUE'),
    (':=1', 'a parameter override is NAME:=VALUE'),
    ('m1:=', 'the value must be one value or one list of values'),
    ('m1:={a: 1}', 'the value must be one value or one list of values'),
    ('lambda:=[0, 0.5]', 'a list must not mix types'),
])
def test_bad_overrides_are_refused(rule: str, reason: str) -> None:
    with pytest.raises(ConfigError, match=reason):
        parse_override(rule, ParameterSet())


def test_unknown_names_in_own_sections_and_wildcards(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"p.yaml:3: dsmc_plant has no parameter 'sample_tme' "
                       r"\(did you mean 'sample_time'\?\)"):
        load_scenario(plant_file(tmp_path, 'sample_tme: 0.001'))
    # In /** a name of any dsmc node (or of rclpy) is fine: each node takes its own.
    path = write(tmp_path, '/**:\n  ros__parameters:\n    sample_time: 0.001\n'
                 '    use_sim_time: false\n    qos_overrides./clock.publisher.depth: 5\n')
    plant, controller = load_scenario(path)
    assert plant.sample_time == controller.sample_time == 0.001
    assert check_node_arguments(['x', '--ros-args', '--params-file', str(path)],
                                RECORDER_NODE) == {}
    write(tmp_path, '/**:\n  ros__parameters:\n    sampletime: 0.001\n')
    with pytest.raises(ConfigError, match="p.yaml:3: no dsmc node has a parameter 'sampletime' "
                       r"\(section '/\*\*'\) \(did you mean 'sample_time'\?\)"):
        load_scenario(path)
    # rclpy's own parameters: rclpy refuses another type, so do we.
    with pytest.raises(ConfigError, match='p.yaml:3: dsmc_plant: use_sim_time must be true or '
                       'false, got 1'):
        load_scenario(plant_file(tmp_path, 'use_sim_time: 1'))


def test_an_integer_where_a_float_is_expected_is_that_float(tmp_path: Path) -> None:
    """The decision: in files, in overrides and in live values alike (docs/ros-interface.md)."""
    path = write(tmp_path, 'dsmc_plant:\n  ros__parameters:\n    m1: 2\n'
                 'dsmc_controller:\n  ros__parameters:\n    lambda: [0, 0]\n    eta_sm: 30\n')
    plant, controller = load_scenario(path)
    assert plant.arm.m1 == 2.0 and type(plant.arm.m1) is float
    assert controller.gains.lambdas == (0.0, 0.0) and type(controller.gains.eta_sm) is float
    values = check_node_arguments(['x', '--ros-args', '--params-file', str(path),
                                   '-p', 'm2:=3'], PLANT_NODE)
    assert values == {'m1': 2.0, 'm2': 3.0} and type(values['m2']) is float
    assert check_node_arguments(['x', '--ros-args', '--params-file', str(path)],
                                CONTROLLER_NODE)['lambda'] == [0.0, 0.0]
    assert validate(CONTROLLER_NODE, {'lambda': [0, 0]}) == {'lambda': [0.0, 0.0]}
    # ... but not the other way round, and never a bool.
    with pytest.raises(ConfigError, match='p.yaml:3: dsmc_plant: substeps must be an integer, '
                       'got 2.0'):
        load_scenario(plant_file(tmp_path, 'substeps: 2.0'))
    with pytest.raises(ConfigError, match='m1 must be a number, got True'):
        load_scenario(plant_file(tmp_path, 'm1: true'))


def test_ros_arguments_are_found_as_rcl_finds_them() -> None:
    argv = ['plant_node', '-p', 'x', '--ros-args', '-p', 'm1:=2.0', '--', 'user', '-p',
            'm2:=9.0', '--ros-args', '--log-level', 'info', '-r', '__ns:=/arm', '-r',
            'dsmc_plant:__node:=plant2', '-r', 'dsmc_controller:__node:=other']
    assert ros_arguments(argv) == ['-p', 'm1:=2.0', '--log-level', 'info', '-r', '__ns:=/arm',
                                   '-r', 'dsmc_plant:__node:=plant2', '-r',
                                   'dsmc_controller:__node:=other']
    arguments = parse_node_arguments(argv, PLANT_NODE)
    assert arguments.fully_qualified_name == '/arm/plant2'
    assert {n: a.value for n, (a, _) in arguments.parameters.effective('/arm/plant2').items()} \
        == {'m1': 2.0}
    with pytest.raises(ConfigError, match='^--params-file needs a value after it$'):
        check_node_arguments(['x', '--ros-args', '--params-file'], PLANT_NODE)


def test_the_node_check_gives_the_message_load_scenario_gives(tmp_path: Path) -> None:
    text = PAPER.read_text()
    for old, new in (('m1: 1.0 ', 'm1: -1.0 '), ('m1: 1.0 ', 'm1: "abc" '),
                     ('m1: 1.0 ', 'mx: 1.0 '), ('m1: 1.0 ', 'm1: [1.0 '),
                     ('sample_time: 0.0001          # s (Ts', 'sample_time: 0.001  # (Ts')):
        path = write(tmp_path, text.replace(old, new, 1))
        with pytest.raises(ConfigError) as from_file:
            load_scenario(path)
        with pytest.raises(ConfigError) as from_node:
            check_node_arguments(['plant_node', '--ros-args', '--params-file', str(path),
                                  '-p', 'start_subscribers:=2'], PLANT_NODE)
        assert str(from_node.value) == str(from_file.value)
    # The controller's sample_time is the plant's business only when the file has both.
    alone = write(tmp_path, 'dsmc_plant:\n  ros__parameters:\n    sample_time: 0.001\n')
    assert check_node_arguments(['x', '--ros-args', '--params-file', str(alone)],
                                PLANT_NODE) == {'sample_time': 0.001}
