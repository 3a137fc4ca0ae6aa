"""dsmc_analyze for any arm: 6- and 2-joint bags, and the replay of a URDF plant.

Synthetic bags of simulated runs, signed as the run's nodes sign them (harness.robot_bags): the
analysis rebuilds the run with every joint, and the replay check rebuilds a URDF plant from the
bag's robot_description, checked against the SHA-256 in the plant's signed record, and applies
the recorded payload change: exact (0.0) for the plant's own states. A stranger's text on the
topic is left out with the key, counted as a conflict without it.
"""
from __future__ import annotations

import json
from pathlib import Path

from dsmc_ros.cli.analyze import main as analyze_main
from dsmc_ros.params import controller_config, load_scenario, plant_config
from dsmc_ros.results.files import csv_columns, read_trajectory_csv
from dsmc_ros.runkey import generate_key, write_key_file
from harness.paths import CONFIG, PAPER, PAPER_ARM_URDF, UR5_URDF
from harness.robot_bags import shortened, write_robot_bag
import numpy as np
import pytest

UR5_FILE = 'package://dsmc_ros/config/robots/ur5.urdf'


@pytest.fixture
def key_file(tmp_path: Path) -> tuple[Path, bytes]:
    path = tmp_path / 'run.key'
    return path, write_key_file(path, generate_key())


def ur5_run(bag: Path, key: bytes, texts: list[str] | None = None, **extra):
    plant, controller = load_scenario(CONFIG / 'ur5.yaml')
    plant = shortened(plant, duration=0.2, change=0.1)
    return write_robot_bag(bag, plant, controller, {'robot_description_file': UR5_FILE},
                           UR5_URDF.read_text(), key, texts, **extra)


def analyze(bag: Path, output: Path, *extra: str) -> dict:
    assert analyze_main([str(bag), '--output', str(output), *extra]) == 0
    return json.loads((output / 'metrics.json').read_text())


def test_a_six_joint_bag_is_the_run_and_its_urdf_plant_replays_exactly(tmp_path, key_file):
    path, key = key_file
    result = ur5_run(tmp_path / 'bag', key)
    metrics = analyze(tmp_path / 'bag', tmp_path / 'out', '--key-file', str(path))
    table = read_trajectory_csv(tmp_path / 'out' / 'trajectory.csv')
    trajectory = result.trajectory
    header = (tmp_path / 'out' / 'trajectory.csv').read_text().split('\n', 1)[0]
    assert header == ','.join(csv_columns(6)) and table.shape == (200, 31)
    assert np.array_equal(table[:, 1:7], trajectory.q)
    assert np.array_equal(table[:, 7:13], trajectory.dq)
    assert np.array_equal(table[:, 19:25], trajectory.tau)
    assert list(metrics['joints']) == list(trajectory.joints)
    assert metrics['mass_change_time'] == 0.1
    assert [e['description'] for e in metrics['events']] == [
        'no change (initial)', '2 kg at tool0 (scheduled)']
    assert metrics['loop']['replay_max_deviation'] == 0.0  # the payload change applied
    assert metrics['authentication']['ignored'] == {}


def test_a_strangers_robot_description_is_left_out_with_the_key(tmp_path, key_file):
    path, key = key_file
    heavier = UR5_URDF.read_text().replace('<mass value="2.33"/>', '<mass value="4.0"/>')
    assert heavier != UR5_URDF.read_text()
    ur5_run(tmp_path / 'bag', key, texts=[heavier, UR5_URDF.read_text()])
    metrics = analyze(tmp_path / 'bag', tmp_path / 'keyed', '--key-file', str(path))
    assert metrics['authentication']['ignored'] == {'/robot_description': 1}
    assert metrics['loop']['replay_max_deviation'] == 0.0
    # without the key: the plant's record still picks the text; the other is a conflict
    metrics = analyze(tmp_path / 'bag', tmp_path / 'plain')
    assert metrics['authentication']['conflicts']['/robot_description']['messages'] == 1
    assert metrics['loop']['replay_max_deviation'] == 0.0


def test_without_the_plants_text_the_local_file_must_match_its_record(
        tmp_path, key_file, capsys):
    path, key = key_file
    heavier = UR5_URDF.read_text().replace('<mass value="2.33"/>', '<mass value="4.0"/>')
    ur5_run(tmp_path / 'bag', key, texts=[heavier])
    # the stranger's text is left out; the plant's robot_description_file, read here, has
    # the SHA-256 of the signed record: that is the plant's URDF
    metrics = analyze(tmp_path / 'bag', tmp_path / 'keyed', '--key-file', str(path))
    assert metrics['authentication']['ignored'] == {'/robot_description': 1}
    assert metrics['loop']['replay_max_deviation'] == 0.0
    # a file this machine does not have: no URDF known, no replay
    plant, controller = load_scenario(CONFIG / 'ur5.yaml')
    write_robot_bag(tmp_path / 'elsewhere', shortened(plant, 0.05, 0.02), controller,
                    {'robot_description_file': '/elsewhere/ur5.urdf'}, UR5_URDF.read_text(),
                    key, texts=[heavier])
    metrics = analyze(tmp_path / 'elsewhere', tmp_path / 'none', '--key-file', str(path))
    assert metrics['loop']['replay_max_deviation'] is None
    # a plant record without a SHA-256 and no key: the text on the topic is taken as it is,
    # and the replay shows that the states are not that arm's
    ur5_run(tmp_path / 'old', key, texts=[heavier], record_sha256=False)
    metrics = analyze(tmp_path / 'old', tmp_path / 'plain')
    assert metrics['loop']['replay_max_deviation'] > 1e-9
    assert 'the replay check deviates' in capsys.readouterr().err


def test_a_two_joint_urdf_plant_replays_exactly(tmp_path, key_file):
    path, key = key_file
    values = {'robot_description_file': str(PAPER_ARM_URDF), 'torque_limit': 200.0,
              'initial_position': [1.0, 0.8], 'initial_velocity': [0.6283185307179586, 0.0],
              'mass_change_links': ['link1', 'link2'], 'mass_change_link_masses': [1.5, 1.25]}
    plant = shortened(plant_config(values), duration=0.05, change=0.02)
    _, paper_controller = load_scenario(PAPER)
    result = write_robot_bag(tmp_path / 'bag', plant, paper_controller,
                             {'robot_description_file': str(PAPER_ARM_URDF)},
                             PAPER_ARM_URDF.read_text(), key)
    metrics = analyze(tmp_path / 'bag', tmp_path / 'out', '--key-file', str(path))
    assert metrics['loop']['replay_max_deviation'] == 0.0
    table = read_trajectory_csv(tmp_path / 'out' / 'trajectory.csv')
    assert table.shape == (500, 11) and np.array_equal(table[:, 1:3], result.trajectory.q)


def test_a_two_joint_closed_form_bag_replays_exactly_as_before(tmp_path, key_file):
    path, key = key_file
    plant, controller = load_scenario(PAPER)
    plant = shortened(plant, duration=0.05, change=0.02)
    write_robot_bag(tmp_path / 'bag', plant, controller, {'m1': 1.0, 'm2': 1.0},
                    'unused', key, texts=[])
    metrics = analyze(tmp_path / 'bag', tmp_path / 'out', '--key-file', str(path))
    assert metrics['loop']['replay_max_deviation'] == 0.0
    assert [e['description'] for e in metrics['events']] == [
        'm1 = 1 kg, m2 = 1 kg (initial)', 'm1 = 1.5 kg, m2 = 1.25 kg (scheduled)']
    assert controller_config({}).joints == tuple(metrics['joints'])
