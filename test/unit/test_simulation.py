"""Offline simulator: the paper's scenario, computed torque, and the dsmc_sim command."""
from dataclasses import replace
import json

from dsmc_ros.cli.sim import main as sim_main
from dsmc_ros.core.delay import DelayModel
from dsmc_ros.core.laws import Law
from dsmc_ros.core.simulation import ArmPlant, simulate
from dsmc_ros.params import load_scenario
from dsmc_ros.results.files import CSV_COLUMNS, read_trajectory_csv
from harness.paths import PAPER, REALTIME
import numpy as np
import pytest


@pytest.fixture(scope='module')
def paper_run():
    plant, controller = load_scenario(PAPER)
    return simulate(plant, controller).trajectory


def test_paper_scenario_is_bounded_and_errors_grow_after_the_mass_change(paper_run):
    trajectory = paper_run
    assert len(trajectory.t) == 120_000
    assert np.all(np.isfinite(trajectory.as_columns()))
    error = trajectory.error
    before, after = trajectory.t < 6.0, trajectory.t >= 6.0
    assert np.abs(error).max() < 0.1  # bounded tracking error [rad]
    assert np.abs(trajectory.tau).max() < 100.0
    for joint in range(2):
        rms_before = np.sqrt(np.mean(error[before, joint] ** 2))
        rms_after = np.sqrt(np.mean(error[after, joint] ** 2))
        assert rms_after > 1.05 * rms_before  # Section 6: errors increase after t = 6 s
    # the run starts on the reference (our reading of the initial-state line)
    assert np.allclose(trajectory.q[0], trajectory.qd[0], atol=1e-15)
    assert [e.values['source'] for e in trajectory.events] == ['initial', 'scheduled']
    assert trajectory.events[1].time == pytest.approx(6.0)


def window_maxima(trajectory, window: float) -> np.ndarray:
    """Return max |e| over both joints per window of `window` seconds of a run [rad]."""
    largest = np.abs(trajectory.error).max(axis=1)
    width = round(window / trajectory.sample_time)
    return np.array([largest[k:k + width].max() for k in range(0, len(largest), width)])


def stays_bounded(maxima: np.ndarray) -> bool:
    """Return True if the worst |e| per window stopped growing, as the Lambda sweep judges it.

    The last window is within 5 % of the middle one (the sweep's growth <= 1.05), and so are
    the last three windows of each other.
    """
    last = maxima[-3:]
    return bool(np.all(np.isfinite(maxima)) and maxima[-1] <= 1.05 * maxima[
        (len(maxima) - 1) // 2] and last.max() <= 1.05 * last.min())


@pytest.mark.parametrize('params, delays, bound', [(PAPER, (0,), 0.08),
                                                   (REALTIME, (1, 0), 0.045)])
def test_the_params_files_stay_bounded_over_120_s_offline(params, delays, bound):
    # The paper's 12 s do not show it: Lambda = 0.5 (paper.yaml) and -0.3 (realtime.yaml)
    # were smallest at 12 s and grow to 1.4 and 0.75 rad by 120 s. The chosen values keep the
    # worst |e| per 12 s window flat; realtime.yaml's also with command_delay 0, so it does
    # not hang on the loop's delay. The scalar simulator: 1.2 M samples in about 5 s.
    plant, controller = load_scenario(params)
    assert plant.delay.delay == delays[0]
    for delay in delays:
        trajectory = simulate(replace(plant, delay=DelayModel(delay=delay)), controller,
                              duration=120.0).trajectory
        maxima = window_maxima(trajectory, 12.0)
        assert len(maxima) == 10
        assert stays_bounded(maxima), (delay, maxima)
        assert maxima.max() < bound, (delay, maxima)


def test_the_old_realtime_lambda_grows_over_120_s():
    # What the sweeps of 12 s missed: realtime.yaml's old Lambda = -0.3, epsilon = 0.03 (no
    # delay) was the best at 12 s and grows from 0.06 to 0.75 rad by 120 s.
    plant, controller = load_scenario(REALTIME)
    controller = replace(controller, gains=controller.gains.updated(lambdas=(-0.3, -0.3),
                                                                    epsilon=0.03))
    trajectory = simulate(replace(plant, delay=DelayModel()), controller,
                          duration=120.0).trajectory
    maxima = window_maxima(trajectory, 12.0)
    assert not stays_bounded(maxima)
    assert maxima[0] < 0.06 and maxima[-1] > 0.7


def test_computed_torque_with_exact_model_tracks_to_numerical_precision():
    plant, controller = load_scenario(PAPER)
    controller = replace(controller, gains=controller.gains.updated(law=Law.COMPUTED_TORQUE))
    trajectory = simulate(plant, controller, duration=7.0).trajectory
    before = trajectory.t < 6.0
    assert np.abs(trajectory.error[before]).max() < 1e-7
    # after the payload change the nominal model is wrong and the error is visible
    assert np.abs(trajectory.error[~before]).max() > 1e-5


def test_simulation_is_deterministic_and_mass_change_is_applied_once():
    plant, controller = load_scenario(PAPER)
    plant = replace(plant, mass_change_time=0.05)
    first = simulate(plant, controller, duration=0.1)
    second = simulate(plant, controller, duration=0.1)
    assert np.array_equal(first.trajectory.as_columns(), second.trajectory.as_columns())
    assert (first.final_arm.m1, first.final_arm.m2) == (1.5, 1.25)


def test_arm_plant_advance_matches_simulation():
    plant_config, controller = load_scenario(PAPER)
    trajectory = simulate(plant_config, controller, duration=0.01).trajectory
    plant = ArmPlant(plant_config)
    for k in range(len(trajectory.t)):
        assert plant.state == tuple(trajectory.q[k]) + tuple(trajectory.dq[k])
        plant.advance(*trajectory.tau[k])


def test_dsmc_sim_writes_csv_metrics_and_figure(tmp_path, capsys):
    assert sim_main(['--params', str(PAPER), '--output', str(tmp_path), '--duration', '0.5',
                     '--quiet']) == 0
    header = (tmp_path / 'trajectory.csv').read_text().splitlines()[0]
    assert header == 't,q1,q2,dq1,dq2,qd1,qd2,tau1,tau2,sigma1,sigma2'
    table = read_trajectory_csv(tmp_path / 'trajectory.csv')
    assert table.shape == (5000, len(CSV_COLUMNS))
    assert table[1, 0] == pytest.approx(1e-4)
    metrics = json.loads((tmp_path / 'metrics.json').read_text())
    assert metrics['samples'] == 5000
    assert set(metrics['joints']) == {'joint1', 'joint2'}
    for joint in metrics['joints'].values():
        assert joint['rms_error_after_change'] is None  # the run ends before t = 6 s
        assert joint['rms_error_before_change'] > 0.0
        assert joint['torque_total_variation'] > 0.0
    assert 0.0 <= metrics['fraction_sigma_within_epsilon'] <= 1.0
    png = (tmp_path / 'figure2.png').read_bytes()
    assert png[:8] == b'\x89PNG\r\n\x1a\n' and len(png) > 20_000
    assert '5000 samples' in capsys.readouterr().out


def test_dsmc_sim_reports_bad_params_clearly(tmp_path, capsys):
    bad = tmp_path / 'bad.yaml'
    bad.write_text(PAPER.read_text().replace('epsilon: 0.03', 'epsilon: 0.0'))
    assert sim_main(['--params', str(bad), '--output', str(tmp_path / 'out')]) == 2
    assert 'epsilon' in capsys.readouterr().err
    assert not (tmp_path / 'out').exists()
