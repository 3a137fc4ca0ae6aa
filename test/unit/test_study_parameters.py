"""Study parameters of any arm: per-joint values (eta_sm[2], whole vectors) and payloads.

A study names per-joint parameters by element or as a whole vector, the general payload change
(payload_mass with payload_frame, link masses with mass_change_links), and refuses what would
change nothing, or a URDF arm until its batch dynamics land (issue 19), in one line.
"""
from __future__ import annotations

import csv
from pathlib import Path

from dsmc_ros.cli.study import main as study_main
from dsmc_ros.core.simulation import simulate
from dsmc_ros.results.metrics import study_metrics
from dsmc_ros.studies.scenarios import generate
from dsmc_ros.studies.spec import load_study, StudyError
from harness.paths import CONFIG, PAPER
import pytest


def write(tmp_path: Path, text: str, name: str = 'study.yaml') -> Path:
    path = tmp_path / name
    path.write_text(text, encoding='utf-8')
    return path


def study(tmp_path: Path, body: str, base: Path = PAPER) -> Path:
    return write(tmp_path, f'study: s\nbase: {base}\nset: {{dsmc_plant.duration: 0.02, '
                 f'dsmc_plant.mass_change_time: 0.01}}\n{body}')


def test_per_joint_elements_and_whole_vectors_reach_the_gains(tmp_path):
    spec = load_study(study(tmp_path, 'grid:\n'
                            '  dsmc_controller.eta_sm[1]: [10.0, 40.0]\n'
                            '  dsmc_controller.epsilon: [[0.01, 0.02], 0.03]\n'
                            '  dsmc_controller.lambda[0]: [-0.5]\n'))
    scenarios = generate(spec)
    gains = [s.controller.gains for s in scenarios]
    assert [g.eta_sm for g in gains] == [(27.5, 10.0)] * 2 + [(27.5, 40.0)] * 2
    assert [g.epsilon for g in gains] == [(0.01, 0.02), 0.03] * 2
    assert all(g.lambdas == (-0.5, -0.4) for g in gains)
    assert scenarios[0].values == (10.0, (0.01, 0.02), -0.5)


def test_a_payload_study_of_the_papers_arm(tmp_path):
    path = write(tmp_path, f'study: s\nbase: {PAPER}\nset:\n  dsmc_plant.duration: 1.0\n'
                 '  dsmc_plant.mass_change_time: 0.5\n  dsmc_plant.payload_frame: tool\n'
                 'grid:\n  dsmc_plant.payload_mass: [0.0, 0.5, 2.0]\n'
                 'metrics: [max_abs_error_after_change]\n')
    scenarios = generate(load_study(path))
    masses = [s.plant.model.with_mass_change(s.plant.scheduled_change).params.m2
              for s in scenarios]
    assert masses == [1.0, 1.5, 3.0]  # the paper's m1, m2 change is replaced by the payload
    output = tmp_path / 'out'
    assert study_main([str(path), '--output', str(output), '--workers', '1', '--quiet']) == 0
    rows = list(csv.reader((output / 'results.csv').open()))
    assert rows[0] == ['scenario', 'dsmc_plant.payload_mass', 'max_abs_error_after_change',
                       'diverged']
    errors = [float(row[2]) for row in rows[1:]]
    assert errors[0] < errors[1] < errors[2]  # the heavier the part, the larger the error


def test_a_whole_vector_is_one_results_cell(tmp_path):
    path = study(tmp_path, 'grid:\n  dsmc_controller.eta_sm: [[27.5, 10.0], 27.5]\n'
                 'metrics: [max_abs_error]\n')
    output = tmp_path / 'out'
    assert study_main([str(path), '--output', str(output), '--workers', '1', '--quiet']) == 0
    rows = list(csv.reader((output / 'results.csv').open()))
    assert [row[1] for row in rows[1:]] == ['[27.5 10.0]', '27.5']


@pytest.mark.parametrize('body, words', [
    ('grid:\n  dsmc_controller.eta_sm[2]: [1.0]', 'eta_sm has 2 elements (one per joint)'),
    ('grid: {dsmc_controller.eta_sm: [[1.0, 2.0, 3.0]]}', 'needs 2 values (one per joint), got 3'),
    ('grid: {dsmc_plant.payload_mass: [1.0]}', 'payload_mass needs payload_frame'),
    ('grid:\n  dsmc_plant.mass_change_link_masses[0]: [1.0]',
     'mass_change_link_masses has 0 elements (one per link of mass_change_links)'),
    ('set:\n  dsmc_plant.mass_change_links: [link1]\ngrid:\n'
     '  dsmc_plant.mass_change_link_masses: [[1.0, 2.0]]',
     'needs 1 values (one per link of mass_change_links), got 2'),
    ('set: {dsmc_plant.payload_frame: tool}\ngrid: {dsmc_plant.mass_change_m1: [1.0, 2.0]}',
     'mass_change_m1 changes nothing: mass_change_links / payload_frame set the payload change'),
    ('set: {dsmc_plant.payload_frame: gripper}', "payload at 'gripper'"),
    ('grid: {dsmc_controller.epsilon: [[0.1, 0.2]]}\nfigures: [{kind: scatter, '
     'metric: max_abs_error, x: dsmc_controller.epsilon}]',
     'a scatter needs a number parameter'),
])
def test_study_parameters_that_cannot_apply_are_refused_in_one_line(tmp_path, body, words):
    path = write(tmp_path, f'study: s\nbase: {PAPER}\n{body}\n')
    with pytest.raises(StudyError) as caught:
        generate(load_study(path))
    message = str(caught.value)
    assert '\n' not in message and message.startswith(str(path)) and words in message, message


def test_a_urdf_study_runs_through_the_batch_dynamics_as_simulate_runs_it(tmp_path):
    path = write(tmp_path, f'study: ur5\nbase: {CONFIG / "ur5.yaml"}\n'
                 'set: {dsmc_plant.duration: 0.2, dsmc_plant.mass_change_time: 0.1}\n'
                 'grid: {dsmc_plant.payload_mass: [0.0, 2.0]}\n')
    output = tmp_path / 'out'
    assert study_main([str(path), '--output', str(output), '--workers', '1', '--quiet']) == 0
    with open(output / 'results.csv', newline='') as stream:
        rows = list(csv.DictReader(stream))
    assert [row['dsmc_plant.payload_mass'] for row in rows] == ['0.0', '2.0']
    # the 2 kg part changes the run after t = 0.1 s; each row is simulate's, to 1e-9
    assert rows[0]['rms_error_after_change'] != rows[1]['rms_error_after_change']
    for scenario, row in zip(generate(load_study(path)), rows):
        expected = study_metrics(simulate(scenario.plant, scenario.controller).trajectory)
        for name in ('rms_error', 'max_abs_error', 'rms_error_after_change'):
            assert float(row[name]) == pytest.approx(expected[name], rel=1e-9)


def test_link_masses_of_the_base_can_be_varied(tmp_path):
    base = write(tmp_path, 'dsmc_plant:\n  ros__parameters:\n'
                 '    mass_change_links: [link1, link2]\n'
                 '    mass_change_link_masses: [1.0, 1.0]\n', 'base.yaml')
    path = write(tmp_path, f'study: s\nbase: {base}\n'
                 'grid:\n  dsmc_plant.mass_change_link_masses[1]: [2.0, 3.0]\n')
    scenarios = generate(load_study(path))
    assert [s.plant.scheduled_change.describe() for s in scenarios] == [
        'link1 = 1 kg, link2 = 2 kg', 'link1 = 1 kg, link2 = 3 kg']
