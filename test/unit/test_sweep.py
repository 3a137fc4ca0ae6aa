"""The Lambda sweep: the batch's figures per value, the delay model, the growth per window."""
import argparse
from dataclasses import astuple, replace
import math
import os

from dsmc_ros.cli import sweep
from dsmc_ros.core.delay import DelayModel
from dsmc_ros.core.simulation import simulate
from dsmc_ros.params import load_scenario
from dsmc_ros.results.metrics import compute_metrics
from harness.paths import REALTIME
import numpy as np
import pytest


def row(windows, diverged=False, largest=0.05):
    """Return a sweep row with these windows and otherwise plain figures."""
    return sweep.SweepRow(
        lambdas=(-0.5, -0.5), epsilon=0.03, rms_error=0.02, max_abs_error=largest,
        rms_error_after_change=0.02, fraction_sigma_within_epsilon=0.9,
        torque_total_variation=1000.0, max_abs_torque=53.0, diverged=diverged,
        diverged_time=math.nan, windows=tuple(windows))


def test_a_lambda_value_is_one_for_every_joint_or_one_per_joint():
    assert sweep.parse_lambda('-0.3') == (-0.3,)
    assert sweep.lambdas_for(sweep.parse_lambda('-0.3'), 2) == (-0.3, -0.3)
    assert sweep.lambdas_for(sweep.parse_lambda('-0.3'), 6) == (-0.3,) * 6
    assert sweep.parse_lambda('0.5,-0.3') == (0.5, -0.3)
    assert sweep.lambdas_for((0.5, -0.3), 2) == (0.5, -0.3)
    assert sweep.parse_lambda('0.2,0.3,0.4') == (0.2, 0.3, 0.4)
    with pytest.raises(ValueError, match='has 3 values; the arm has 2 joints'):
        sweep.lambdas_for((0.2, 0.3, 0.4), 2)
    for bad in ('1.0', '-1', '0.2,0.3,-1.5', 'x', 'nan', '0.2,'):
        with pytest.raises(argparse.ArgumentTypeError, match='|L| < 1'):
            sweep.parse_lambda(bad)
    # a negative per-joint value of any length is a value, not an option
    assert sweep.NEGATIVE_VALUE.match('-0.5,-0.4,-0.3,-0.2,-0.1,-0.6')


def test_growth_is_the_last_window_over_the_middle_one():
    first, middle, last, ratio = row([0.03, 0.05, 0.06, 0.061, 0.06]).growth()
    assert (first, middle, last) == (0.03, 0.06, 0.06) and ratio == 1.0
    assert row([0.03, 0.05, 0.06, 0.061, 0.06]).bounded()
    # the window that ends at half the run for an even count: window 2 of 6
    assert row([0.1, 0.1, 0.2, 0.3, 0.4, 0.5]).growth()[1:] == (0.2, 0.5, 2.5)
    assert not row([0.1, 0.1, 0.2, 0.3, 0.4, 0.5]).bounded()
    assert row([0.1, 0.1, 0.1, 0.104]).bounded(tolerance=0.05)
    assert not row([0.1, 0.1, 0.1, 0.104]).bounded(tolerance=0.02)
    assert row([0.2, 0.15, 0.1]).bounded()  # decreasing
    # fewer than three windows, a diverged run: no growth, not bounded
    assert math.isnan(row([0.02, 0.03]).growth()[3]) and not row([0.02, 0.03]).bounded()
    assert not row([math.nan] * 4, diverged=True).bounded()


def test_each_row_is_the_offline_run_with_its_lambda_epsilon_and_delay_model():
    # Per-joint Lambda, a second epsilon, a command delay with misses: each row holds the
    # figures of `simulate` with the same settings, and its windows the worst |e| per window.
    delay = DelayModel(delay=1, miss_probability=0.05, seed=7)
    settings = sweep.SweepSettings(REALTIME, duration=0.9, window=0.2, delay=delay)
    points = [sweep.SweepPoint((-0.5, -0.4)), sweep.SweepPoint((-0.3, -0.3), 0.05)]
    rows = sweep.evaluate(settings, points)
    plant, controller = load_scenario(REALTIME)
    for point, result in zip(points, rows):
        gains = controller.gains.updated(lambdas=point.lambdas)
        if point.epsilon is not None:
            gains = gains.updated(epsilon=point.epsilon)
        trajectory = simulate(replace(plant, duration=0.9, delay=delay),
                              replace(controller, gains=gains)).trajectory
        study = compute_metrics(trajectory)['study_metrics']
        assert result.lambdas == point.lambdas and result.epsilon == gains.epsilon
        for name in ('rms_error', 'max_abs_error', 'fraction_sigma_within_epsilon',
                     'torque_total_variation', 'max_abs_torque'):
            assert getattr(result, name) == pytest.approx(study[name], rel=1e-9), name
        # no mass change within 0.9 s: nan here, None (null) in metrics.json
        assert math.isnan(result.rms_error_after_change)
        assert study['rms_error_after_change'] is None
        largest = np.abs(trajectory.error).max(axis=1)
        assert len(result.windows) == 5  # 900 samples in windows of 200
        assert result.windows == pytest.approx(
            [largest[k:k + 200].max() for k in range(0, 900, 200)], rel=1e-9)
    # the delay model changes the run
    ideal = sweep.evaluate(replace(settings, delay=DelayModel()), points[:1])[0]
    assert ideal.rms_error != pytest.approx(rows[0].rms_error, rel=1e-3)


def test_a_sweep_in_two_processes_gives_the_rows_of_one_sorted_by_max_error():
    settings = sweep.SweepSettings(REALTIME, duration=0.3, window=0.1)
    points = [sweep.SweepPoint((value, value)) for value in (0.5, -0.3, -0.6)]
    one = sweep.run_sweep(settings, points, jobs=1)
    two = sweep.run_sweep(settings, points, jobs=2)
    np.testing.assert_equal([astuple(r) for r in one], [astuple(r) for r in two])
    assert [r.max_abs_error for r in one] == sorted(r.max_abs_error for r in one)


def test_main_prints_both_tables_with_the_growth(capsys):
    assert sweep.main(['--params', str(REALTIME), '--values', '-0.4', '-0.5,-0.6',
                       '--epsilon', '0.03', '--duration', '0.6', '--window', '0.2',
                       '--delay', '1', '--miss-probability', '0.01', '--seed', '3',
                       '--jobs', '1']) == 0
    captured = capsys.readouterr()
    out = captured.out
    assert 'sweep: 2 runs of 0.6 s at Ts = 0.001 s, command_delay 1, miss probability 0.01 ' \
        '(seed 3)' in captured.err
    table, windows = out.split('worst |e| per window of 0.2 s [rad]:')
    header = table.splitlines()[0]
    for column in ('Lambda', 'epsilon [rad]', 'RMS e [rad]', 'max abs e [rad]',
                   'RMS e after change [rad]', 'share of ‖sigma‖ <= eps', 'TV(tau) [N m]',
                   'max abs tau [N m]', 'max abs e first / middle / last window [rad]',
                   'growth', 'bounded'):
        assert f'| {column} |' in header
    lines = [line for line in table.splitlines() if line.startswith('|')]
    assert len(lines) == 4 and all(line.count('|') == header.count('|') for line in lines)
    assert {line.split(' | ')[0] for line in lines[2:]} == {'| -0.4', '| -0.5, -0.6'}
    assert '| Lambda | epsilon [rad] | 0-0.2 s | 0.2-0.4 s | 0.4-0.6 s |' in windows
    assert 'best: Lambda = ' in out


def test_main_refuses_bad_options_and_files(tmp_path, capsys):
    assert sweep.main(['--params', str(tmp_path / 'missing.yaml')]) == 2
    assert 'sweep: error:' in capsys.readouterr().err
    os.mkfifo(tmp_path / 'fifo.yaml')  # the sweep reads the params file as dsmc_sim does
    assert sweep.main(['--params', str(tmp_path / 'fifo.yaml')]) == 2
    assert capsys.readouterr().err == (f'sweep: error: cannot read params file {tmp_path}/'
                                       'fifo.yaml: it is a FIFO (named pipe), not a regular '
                                       'file\n')
    assert sweep.main(['--params', str(REALTIME), '--delay', '-1', '--duration', '0.1']) == 2
    assert 'command_delay' in capsys.readouterr().err
    for options in (['--window', '0'], ['--duration', '-1'], ['--epsilon', '0'],
                    ['--values', '1.2']):
        with pytest.raises(SystemExit) as exit_info:
            sweep.main(['--params', str(REALTIME), *options])
        assert exit_info.value.code == 2
