"""config/ur5.yaml end to end offline, and the results, metrics and sweep of n joints.

dsmc_sim runs the UR5 (six joints, per-joint gains, 2 kg picked up at tool0 at t = 6 s) and
writes the n-joint trajectory.csv, metrics.json and figure; the metrics over n joints reduce to
the two-joint formulas for the paper's arm; the Lambda sweep runs an arm the batch simulator
cannot (yet) one point after another with the same figures.
"""
from __future__ import annotations

from dataclasses import replace
import json
import math

from dsmc_ros.cli import sweep
from dsmc_ros.cli.sim import main as sim_main
from dsmc_ros.core.simulation import simulate
from dsmc_ros.core.study_metrics import joint_max, joint_norm, joint_sum, sample_terms
from dsmc_ros.params import load_scenario
from dsmc_ros.results.files import CSV_COLUMNS, csv_columns, read_trajectory_csv
from dsmc_ros.results.metrics import study_metrics
from harness.paths import CONFIG
import numpy as np
import pytest

UR5_PARAMS = CONFIG / 'ur5.yaml'
JOINTS = ['shoulder_pan_joint', 'shoulder_lift_joint', 'elbow_joint', 'wrist_1_joint',
          'wrist_2_joint', 'wrist_3_joint']


def test_the_csv_columns_of_n_joints_and_the_papers_eleven():
    assert CSV_COLUMNS == ('t', 'q1', 'q2', 'dq1', 'dq2', 'qd1', 'qd2', 'tau1', 'tau2',
                           'sigma1', 'sigma2')
    assert csv_columns(2) == CSV_COLUMNS
    assert csv_columns(3) == ('t', 'q1', 'q2', 'q3', 'dq1', 'dq2', 'dq3', 'qd1', 'qd2', 'qd3',
                              'tau1', 'tau2', 'tau3', 'sigma1', 'sigma2', 'sigma3')


def test_dsmc_sim_runs_the_ur5_and_tracks_every_joint_through_the_payload(tmp_path):
    output = tmp_path / 'ur5'
    assert sim_main(['--params', str(UR5_PARAMS), '--output', str(output), '--quiet']) == 0
    table = read_trajectory_csv(output / 'trajectory.csv')
    assert table.shape == (12000, 31)
    header = (output / 'trajectory.csv').read_text().split('\n', 1)[0]
    assert header == ','.join(csv_columns(6))
    metrics = json.loads((output / 'metrics.json').read_text())
    assert list(metrics['joints']) == JOINTS  # the names, in column order
    assert [e['kind'] for e in metrics['events']] == ['mass', 'mass']
    assert metrics['events'][1]['time'] == 6.0
    assert metrics['events'][1]['description'] == '2 kg at tool0'
    # the claim of config/ur5.yaml: every joint within 0.01 rad, before and after the part
    for name in JOINTS:
        joint = metrics['joints'][name]
        assert joint['max_abs_error_before_change'] < 0.01, name
        assert joint['max_abs_error_after_change'] < 0.01, name
    study = metrics['study_metrics']
    assert study['max_abs_error'] == max(max(j['max_abs_error_before_change'],
                                             j['max_abs_error_after_change'])
                                         for j in metrics['joints'].values())
    error = table[:, 1:7] - table[:, 13:19]
    assert math.isclose(study['rms_error'], float(np.sqrt(np.mean(error ** 2))), rel_tol=1e-12)
    assert (output / 'figure2.png').stat().st_size > 10_000


def test_the_metrics_of_n_joints_are_the_two_joint_formulas_for_two():
    rng = np.random.default_rng(5)
    error, sigma, torque, previous = rng.normal(size=(4, 2, 7))
    epsilon = np.full(7, 0.5)
    pair = sample_terms(error, sigma, torque, previous, 0.3, epsilon)
    padded = [np.vstack((a, np.zeros((1, 7)))) for a in (error, sigma, torque, previous)]
    general = sample_terms(*padded[:3], padded[3], 0.3, epsilon)  # three joints, one at 0
    for name in pair:
        assert np.allclose(pair[name], general[name], rtol=1e-15, atol=0), name
    values = rng.normal(size=(4, 5))
    assert np.array_equal(joint_sum(values), ((values[0] + values[1]) + values[2]) + values[3])
    assert np.array_equal(joint_max(values), values.max(axis=0))
    assert np.allclose(joint_norm(values), np.linalg.norm(values, axis=0), rtol=1e-15)


def test_the_rms_error_of_n_joints_divides_by_n_samples():
    plant, controller = load_scenario(UR5_PARAMS)
    trajectory = simulate(plant, controller, duration=0.05).trajectory
    metrics = study_metrics(trajectory)
    error = trajectory.error
    assert math.isclose(metrics['rms_error'], float(np.sqrt(np.mean(error ** 2))),
                        rel_tol=1e-12)
    assert math.isclose(metrics['ise'], float(np.sum(error ** 2)) * 1e-3, rel_tol=1e-12)


@pytest.mark.parametrize('values', [[(-0.7,), (-0.5, -0.5, -0.6, -0.7, -0.7, -0.7)]])
def test_the_sweep_runs_a_urdf_arm_with_the_figures_of_simulate(values):
    settings = sweep.SweepSettings(UR5_PARAMS, duration=0.3, window=0.1)
    rows = sweep.evaluate(settings, [sweep.SweepPoint(v) for v in values])
    plant, controller = load_scenario(UR5_PARAMS)
    for lambdas, row in zip(values, rows):
        gains = controller.gains.updated(lambdas=sweep.lambdas_for(lambdas, 6))
        trajectory = simulate(plant, replace(controller, gains=gains),
                              duration=0.3).trajectory
        expected = study_metrics(trajectory)
        # the batch rigid-body dynamics equal pinocchio's to 1e-9 (issue 19), not bit for bit
        assert row.lambdas == lambdas
        assert row.max_abs_error == pytest.approx(expected['max_abs_error'], rel=1e-9)
        assert row.rms_error == pytest.approx(expected['rms_error'], rel=1e-9)
        windows = [float(np.abs(trajectory.error[k:k + 100]).max()) for k in (0, 100, 200)]
        assert row.windows == pytest.approx(tuple(windows), rel=1e-9)
    with pytest.raises(ValueError, match='has 2 values; the arm has 6 joints'):
        sweep.evaluate(settings, [sweep.SweepPoint((-0.5, -0.6))])
