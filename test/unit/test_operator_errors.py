"""The operator errors of issue #12, one test per row of its table (params files).

dsmc_sim and dsmc_bringup refuse a bad params file before they start anything, with the same
one-line message, and accept an integer where a float is expected as that float. Each test
changes one line of config/paper.yaml, as a new user would. dsmc_bringup runs with dummy nodes
(no ROS); where it refuses, no child is started and no folder is created. The message is also
the one the nodes give for the file (`check_node_arguments`); the node processes themselves
are tested in test/system.
"""
from __future__ import annotations

import os
from pathlib import Path
import sys

from dsmc_ros.cli import bringup
from dsmc_ros.cli.sim import main as sim_main
from dsmc_ros.interface import CONTROLLER_NODE, PLANT_NODE
from dsmc_ros.params import check_node_arguments, ConfigError, rcl_params
from dsmc_ros.results.files import read_trajectory_csv
from harness.dummy_children import DUMMY
from harness.paths import PAPER
from harness.processes import fail_if_blocked
import numpy as np
import pytest

SAMPLE_TIME_LINE = '    sample_time: 0.0001          # s (Ts = 0.1 ms)'
PLANT_M1_LINE = '    m1: 1.0                      # kg'


def variant(tmp_path: Path, *changes: tuple[str, str], name: str = 'params.yaml') -> Path:
    """Write config/paper.yaml with each (old, new) line replaced (the first occurrence)."""
    text = PAPER.read_text()
    for old, new in changes:
        assert old in text
        text = text.replace(old, new, 1)
    path = tmp_path / name
    path.write_text(text)
    return path


class StartedChildren:
    """Counts the supervisors dsmc_bringup creates (one per run that starts its children)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.runs = 0
        real = bringup.Supervisor

        def counting(*args: object, **kwargs: object) -> bringup.Supervisor:
            self.runs += 1
            return real(*args, **kwargs)

        monkeypatch.setattr(bringup, 'Supervisor', counting)


@pytest.fixture
def started(monkeypatch: pytest.MonkeyPatch) -> StartedChildren:
    """Make bringup start dummies instead of the nodes, and count the runs it starts."""
    behaviours = {'recorder_node': ('recorder', 'serve'),
                  'controller_node': ('controller', 'serve'),
                  'plant_node': ('plant', 'finish:0.3:0')}

    def resolve(executable: str, module: str) -> tuple[list[str], bool]:
        return [sys.executable, '-c', DUMMY, *behaviours[executable]], False

    monkeypatch.setattr(bringup, 'resolve_node_command', resolve)
    return StartedChildren(monkeypatch)


def errors(text: str, prog: str) -> list[str]:
    return [line for line in text.splitlines() if line.startswith(f'{prog}: error: ')]


def refusals(params: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
             started: StartedChildren) -> str:
    """Run dsmc_sim and dsmc_bringup on `params`; check that both refuse it alike; return why."""
    sim_output, run_output = tmp_path / 'sim', tmp_path / 'run'
    assert sim_main(['--params', str(params), '--output', str(sim_output), '--quiet']) == 2
    sim_err = capsys.readouterr().err
    assert bringup.main(['--params', str(params), '--output', str(run_output)]) == 2
    out, bringup_err = capsys.readouterr()
    assert 'Traceback' not in sim_err + bringup_err + out
    [sim_line], [bringup_line] = errors(sim_err, 'dsmc_sim'), errors(bringup_err, 'dsmc_bringup')
    reason = sim_line.removeprefix('dsmc_sim: error: ')
    assert bringup_line.removeprefix('dsmc_bringup: error: ') == reason
    assert started.runs == 0  # nothing started ...
    assert not sim_output.exists() and not run_output.exists()  # ... nor created
    return reason


def node_reason(params: Path, node: str) -> str:
    with pytest.raises(ConfigError) as refused:
        check_node_arguments([f'{node}_exe', '--ros-args', '--params-file', str(params)], node)
    return str(refused.value)


def test_row_sample_time_differs_between_the_nodes(tmp_path, capsys, started):
    params = variant(tmp_path, (SAMPLE_TIME_LINE, '    sample_time: 0.001'))
    reason = refusals(params, tmp_path, capsys, started)
    assert reason == (f'{params}: sample_time differs between dsmc_plant (0.001) and '
                      'dsmc_controller (0.0001)')
    # Each node, given this file, refuses it with the same line instead of waiting forever.
    assert node_reason(params, PLANT_NODE) == reason
    assert node_reason(params, CONTROLLER_NODE) == reason


def test_row_an_unknown_parameter_name(tmp_path, capsys, started):
    params = variant(tmp_path, (PLANT_M1_LINE, '    mass_1: 1.0'))
    reason = refusals(params, tmp_path, capsys, started)
    assert reason == f"{params}:8: dsmc_plant has no parameter 'mass_1'"
    assert node_reason(params, PLANT_NODE) == reason


@pytest.mark.parametrize('value, why', [
    ('"abc"', "m1 must be a number, got 'abc'"),
    ('-1.0', 'm1 must be 0.001 <= x <= 1000, got -1.0'),
])
def test_row_a_mass_that_is_a_string_or_negative(tmp_path, capsys, started, value, why):
    params = variant(tmp_path, (PLANT_M1_LINE, f'    m1: {value}'))
    reason = refusals(params, tmp_path, capsys, started)
    assert reason == f'{params}:8: dsmc_plant: {why}'
    assert node_reason(params, PLANT_NODE) == reason


def test_row_malformed_yaml(tmp_path, capsys, started):
    params = variant(tmp_path, (PLANT_M1_LINE, '    m1: [1.0'))
    reason = refusals(params, tmp_path, capsys, started)
    assert reason.startswith(f'{params}:9:7: malformed YAML: expected')
    assert node_reason(params, PLANT_NODE) == reason


def test_row_an_integer_where_a_float_is_expected(tmp_path, capsys, started):
    """Accepted as that float by every entry point: the run is the run with 1.0."""
    params = variant(tmp_path, (PLANT_M1_LINE, '    m1: 1'),
                     ('    lambda: [-0.4, -0.4]', '    lambda: [0, 0]'))
    floats = variant(tmp_path, ('    lambda: [-0.4, -0.4]', '    lambda: [0.0, 0.0]'),
                     name='floats.yaml')
    for path, output in ((params, tmp_path / 'ints'), (floats, tmp_path / 'floats')):
        assert sim_main(['--params', str(path), '--output', str(output), '--duration', '0.05',
                         '--quiet']) == 0
    assert np.array_equal(read_trajectory_csv(tmp_path / 'ints' / 'trajectory.csv'),
                          read_trajectory_csv(tmp_path / 'floats' / 'trajectory.csv'))
    assert check_node_arguments(['x', '--ros-args', '--params-file', str(params)],
                                CONTROLLER_NODE)['lambda'] == [0.0, 0.0]
    # dsmc_bringup checks it, finds nothing wrong and starts the nodes with the file.
    assert bringup.main(['--params', str(params), '--output', str(tmp_path / 'run'),
                         '--no-analyze']) == 0, capsys.readouterr()
    assert started.runs == 1
    # A list that mixes integers and doubles is one rcl itself refuses: so does everyone.
    started.runs = 0
    mixed = variant(tmp_path, ('    lambda: [-0.4, -0.4]', '    lambda: [0, 0.5]'),
                    name='mixed.yaml')
    (tmp_path / 'mixed').mkdir()
    reason = refusals(mixed, tmp_path / 'mixed', capsys, started)
    assert reason.endswith('dsmc_controller: lambda: a list must not mix types, got double and '
                           'integer (write 0.0, not 0, in a list of doubles)')
    assert node_reason(mixed, CONTROLLER_NODE) == reason


def test_row_a_params_file_that_is_a_fifo_a_device_or_a_folder(tmp_path, capsys, started):
    """Refused at once, naming what it is: it hung dsmc_sim, bringup said "does not exist"."""
    fifo = tmp_path / 'fifo.yaml'
    os.mkfifo(fifo)
    for path, kind in ((fifo, 'a FIFO (named pipe)'), (Path('/dev/zero'), 'a character device'),
                       (tmp_path, 'a directory')):
        with fail_if_blocked():
            reason = refusals(path, tmp_path, capsys, started)
        assert reason == f'cannot read params file {path}: it is {kind}, not a regular file'
        assert node_reason(path, PLANT_NODE) == reason


def test_row_a_params_file_too_large_too_deep_or_with_a_huge_number(tmp_path, capsys, started):
    """One line each, exit 2: not minutes of parsing, a RecursionError or a ValueError."""
    rows = {
        'large.yaml': (PAPER.read_text() + '#' * 300_000 + '\n',
                       'it is larger than 256 KiB (a params file is a few KiB)'),
        'deep.yaml': (PAPER.read_text().replace('    m1: 1.0 ', '    m1: ' + '[' * 3000
                                                + ']' * 3000 + ' ', 1),
                      'nested deeper than 32 levels'),
        'number.yaml': (PAPER.read_text().replace('    m1: 1.0 ', '    m1: ' + '1' * 5001 + ' ',
                                                  1),
                        'dsmc_plant: m1 must be a number, got'),
    }
    for name, (text, why) in rows.items():
        params = tmp_path / name
        params.write_text(text)
        reason = refusals(params, tmp_path, capsys, started)
        assert why in reason and len(reason) < 300
        assert node_reason(params, PLANT_NODE) == reason


def test_bringup_parses_the_params_file_once(tmp_path, capsys, started, monkeypatch):
    """Its own check, each child's command line, the children's overrides: one parse."""
    parses = []
    parse = rcl_params._parse_params_text

    def counted(text, shown):
        parses.append(shown)
        return parse(text, shown)

    monkeypatch.setattr(rcl_params, '_parse_params_text', counted)
    params = variant(tmp_path, (PLANT_M1_LINE, '    m1: 1.0'))
    assert bringup.main(['--params', str(params), '--output', str(tmp_path / 'run'),
                         '--no-analyze']) == 0, capsys.readouterr()
    assert parses == [str(params)]
