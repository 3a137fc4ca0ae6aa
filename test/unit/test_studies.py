"""Study files, their scenarios, results.csv and summary.json, and the dsmc_study command.

Locally only (the Dask cluster is test/system/test_study_dask.py).
"""
from __future__ import annotations

import csv
from dataclasses import replace
import json
import math
from pathlib import Path

from dsmc_ros.cli.study import main as study_main
from dsmc_ros.core.batch import simulate_batch
from dsmc_ros.core.laws import Law
from dsmc_ros.core.simulation import simulate
from dsmc_ros.core.study_metrics import STUDY_METRIC_NAMES
from dsmc_ros.params import load_scenario
from dsmc_ros.results.metrics import compute_metrics
from dsmc_ros.studies.output import format_value, results_header
from dsmc_ros.studies.runner import ChunkResult, collect, make_chunks, run_chunk, StudyRunError
from dsmc_ros.studies.scenarios import generate
from dsmc_ros.studies.spec import load_study, StudyError
from harness.paths import CONFIG, PAPER, REALTIME
import numpy as np
import pytest

STUDIES = sorted((CONFIG / 'studies').glob('*.yaml'))

# A small study: 2 x 2 grid points x 3 draws at Ts = 1 ms, 0.3 s each.
SMALL = f"""
study: small
base: {REALTIME}
set: {{dsmc_plant.duration: 0.3, dsmc_plant.mass_change_time: 0.15}}
grid:
  dsmc_controller.law: [model_free_dsmc, dsmc]
  dsmc_controller.lambda: [-0.3, 0.2]
monte_carlo:
  draws: 3
  seed: 7
  parameters:
    dsmc_plant.mass_change_m1: {{uniform: [1.0, 2.0]}}
    dsmc_plant.command_delay: {{integers: [0, 2]}}
    dsmc_controller.nominal_m2: {{choice: [0.8, 1.2]}}
metrics: [max_abs_error, rms_error_after_change, reaching_time]
chunk_size: 5
figures:
  - {{kind: heatmap, metric: max_abs_error, x: dsmc_controller.lambda,
     y: dsmc_controller.law}}
  - {{kind: boxplot, metric: max_abs_error, by: dsmc_controller.law}}
  - {{kind: histogram, metric: rms_error_after_change}}
  - {{kind: scatter, metric: max_abs_error, x: dsmc_plant.mass_change_m1,
     by: dsmc_controller.lambda}}
"""


def write(tmp_path: Path, text: str, name: str = 'study.yaml') -> Path:
    path = tmp_path / name
    path.write_text(text, encoding='utf-8')
    return path


@pytest.fixture
def small(tmp_path):
    return write(tmp_path, SMALL)


@pytest.mark.parametrize('path', STUDIES, ids=[p.stem for p in STUDIES])
def test_the_shipped_studies_load_and_make_their_scenarios(path):
    spec = load_study(path)
    scenarios = generate(spec)
    assert len(scenarios) == spec.scenario_count > 1
    assert [s.index for s in scenarios] == list(range(len(scenarios)))
    assert spec.figures  # each ships the figures a person looks at first
    assert spec.base.is_file() and spec.base.parent == CONFIG


def test_the_shipped_studies_cover_the_issue():
    specs = {p.stem: load_study(p) for p in STUDIES}
    payload = specs['payload_uncertainty']
    assert {p.text for p in payload.distributions} == {
        'dsmc_plant.mass_change_m1', 'dsmc_plant.mass_change_m2'}
    grid = {p.text: v for p, v in specs['lambda_epsilon_grid'].grid.items()}
    assert grid['dsmc_plant.sample_time'] == (0.0001, 0.001)
    assert {'dsmc_controller.lambda', 'dsmc_controller.epsilon'} <= set(grid)
    laws = {p.text: v for p, v in specs['law_comparison'].grid.items()}
    assert set(laws['dsmc_controller.law']) == {law.value for law in Law}
    assert specs['law_comparison'].distributions
    ur5 = specs['ur5_payload']  # issue 19: 1,000 parts of 0 to 5 kg at the tool, with offsets
    assert ur5.base == CONFIG / 'ur5.yaml' and ur5.draws >= 1000 and not ur5.fixed
    drawn = {p.text: d for p, d in ur5.distributions.items()}
    assert drawn['dsmc_plant.payload_mass'].arguments == (0.0, 5.0)
    assert {'dsmc_plant.payload_offset[0]', 'dsmc_plant.payload_offset[1]',
            'dsmc_plant.payload_offset[2]'} <= set(drawn)
    plant = ur5.base_values['dsmc_plant']
    assert (plant['payload_frame'], plant['duration'], plant['sample_time'],
            plant['mass_change_time']) == ('tool0', 12.0, 0.001, 6.0)
    assert 'max_abs_error' in ur5.joint_metrics
    gains = {p.text for p in specs['ur5_payload_gains'].grid}
    assert {'dsmc_controller.eta_sm[4]', 'dsmc_controller.eta_sm[5]'} <= gains


def test_grid_and_draws_make_every_combination_with_common_draws(small):
    spec = load_study(small)
    scenarios = generate(spec)
    assert len(scenarios) == 2 * 2 * 3
    assert [p.text for p in spec.varied] == [
        'dsmc_controller.law', 'dsmc_controller.lambda', 'dsmc_plant.mass_change_m1',
        'dsmc_plant.command_delay', 'dsmc_controller.nominal_m2']
    # first grid key slowest, the draws fastest; the same draws at every grid point
    assert [s.values[:2] for s in scenarios[::3]] == [
        ('model_free_dsmc', -0.3), ('model_free_dsmc', 0.2), ('dsmc', -0.3), ('dsmc', 0.2)]
    draws = [s.values[2:] for s in scenarios[:3]]
    assert all([s.values[2:] for s in scenarios[g * 3:g * 3 + 3]] == draws for g in range(4))
    assert len({d[0] for d in draws}) == 3 and all(1.0 <= d[0] <= 2.0 for d in draws)
    assert all(d[1] in (0, 1, 2) and isinstance(d[1], int) for d in draws)
    assert all(d[2] in (0.8, 1.2) for d in draws)
    # the values are in the configurations the batch runs
    scenario = scenarios[4]
    assert scenario.controller.gains.law is Law.MODEL_FREE_DSMC
    assert scenario.controller.gains.lambdas == (0.2, 0.2)  # a number sets both joints
    assert scenario.plant.mass_change_m1 == scenario.values[2]
    assert scenario.plant.delay.delay == scenario.values[3]
    assert scenario.controller.nominal.m2 == scenario.values[4]
    assert scenario.plant.duration == 0.3 and scenario.plant.mass_change_time == 0.15


def test_the_draws_come_from_the_seed(small, tmp_path):
    first = [s.values for s in generate(load_study(small))]
    assert first == [s.values for s in generate(load_study(small))]
    other = write(tmp_path, SMALL.replace('seed: 7', 'seed: 8'), 'other.yaml')
    assert first != [s.values for s in generate(load_study(other))]


def test_sample_time_sets_both_nodes_and_an_element_sets_one_joint(tmp_path):
    spec = load_study(write(tmp_path, f"""
study: rates
base: {PAPER}
set: {{dsmc_plant.duration: 0.01}}
grid:
  dsmc_controller.sample_time: [0.0001, 0.001]
  dsmc_controller.lambda[1]: [0.1, 0.2]
"""))
    scenarios = generate(spec)
    assert [(s.plant.sample_time, s.controller.sample_time) for s in scenarios] == [
        (1e-4, 1e-4), (1e-4, 1e-4), (1e-3, 1e-3), (1e-3, 1e-3)]
    first = load_scenario(PAPER)[1].gains.lambdas[0]  # joint 1 keeps the base file's
    assert [s.controller.gains.lambdas for s in scenarios[:2]] == [(first, 0.1), (first, 0.2)]
    chunks = make_chunks(scenarios, 10, 10.0)
    assert [c.indices for c in chunks] == [(0, 1), (2, 3)]  # one sample time per batch


@pytest.mark.parametrize('text, message', [
    ('study: x\nbase: {base}\ngrid: {{dsmc_controller.lamda: [0.1]}}\n',
     "grid.dsmc_controller.lamda: dsmc_controller.lamda: dsmc_controller has no parameter 'lamda'"
     " (did you mean 'lambda'?)"),
    ('study: x\nbase: {base}\ngrid: {{dsmc_controler.epsilon: [0.1]}}\n',
     "no node 'dsmc_controler' in an offline run"),
    ('study: x\nbase: {base}\ngrid: {{epsilon: [0.1]}}\n',
     "'epsilon' is not a parameter name: write node.parameter"),
    ('study: x\nbase: {base}\ngrid: {{dsmc_controller.epsilon: [0.1, -1.0]}}\n',
     'grid.dsmc_controller.epsilon: epsilon must be 0 < x <= 100, got -1.0'),
    ('study: x\nbase: {base}\ngrid: {{dsmc_controller.law: [dsmc, pid]}}\n',
     'law must be one of '),
    ('study: x\nbase: {base}\ngrid: {{dsmc_plant.command_timeout: [1.0]}}\n',
     'does not change an offline run'),
    ('study: x\nbase: {base}\ngrid: {{dsmc_controller.epsilon: 0.1}}\n',
     'grid.dsmc_controller.epsilon: needs a non-empty list of values'),
    ('study: x\nbase: {base}\nset: {{dsmc_controller.epsilon: 0.1}}\n'
     'grid: {{dsmc_controller.epsilon: [0.2]}}\n', 'is also in set'),
    ('study: x\nbase: {base}\ngrid: {{dsmc_plant.sample_time: [0.001], '
     'dsmc_controller.sample_time: [0.001]}}\n', 'sample_time is one value for both nodes'),
    ('study: x\nbase: {base}\nmonte_carlo: {{draws: 5, parameters: '
     '{{dsmc_plant.m1: {{uniform: [1, 2]}}}}}}\n', 'monte_carlo.seed: needs an integer >= 0'),
    ('study: x\nbase: {base}\nmonte_carlo: {{draws: 5, seed: 1, parameters: '
     '{{dsmc_plant.m1: {{gaussian: [1, 2]}}}}}}\n', "unknown distribution 'gaussian'"),
    ('study: x\nbase: {base}\nmonte_carlo: {{draws: 5, seed: 1, parameters: '
     '{{dsmc_plant.m1: {{uniform: [2, 1]}}}}}}\n', 'needs [low, high] with low <= high'),
    ('study: x\nbase: {base}\nmonte_carlo: {{draws: 50, seed: 1, parameters: '
     '{{dsmc_plant.m1: {{normal: [0.01, 1.0]}}}}}}\n',
     'monte_carlo.parameters.dsmc_plant.m1: normal [0.01, 1.0] draws any real number, and '
     'dsmc_plant.m1 must be '),
    ('study: x\nbase: {base}\nmonte_carlo: {{draws: 50, seed: 1, parameters: '
     '{{dsmc_controller.lambda: {{normal: [0.5, 1.0]}}}}}}\n',
     'monte_carlo.parameters.dsmc_controller.lambda: draw '),
    ('study: x\nbase: {base}\nmonte_carlo: {{draws: 5, seed: 1, parameters: '
     '{{dsmc_plant.command_delay: {{uniform: [0, 2]}}}}}}\n',
     'command_delay must be an integer'),
    ('study: x\nbase: {base}\nmetrics: [max_abs_eror]\n',
     "unknown metric 'max_abs_eror' (did you mean 'max_abs_error'?)"),
    ('study: x\nbase: {base}\ngrids: {{}}\n', "grids: unknown key (did you mean 'grid'?)"),
    ('study: x\nbase: missing.yaml\n', 'base: cannot read params file'),
    ('base: {base}\n', 'study: needs a name'),
    ('study: x\nbase: {base}\ngrid: {{dsmc_controller.epsilon: [0.1]}}\n'
     'figures: [{{kind: heatmap, metric: max_abs_error, x: dsmc_controller.epsilon}}]\n',
     'figures[0]: a heatmap needs metric, x, y'),
    ('study: x\nbase: {base}\ngrid: {{dsmc_controller.epsilon: [0.1]}}\n'
     'figures: [{{kind: boxplot, metric: max_abs_error, by: dsmc_plant.m1}}]\n',
     "figures[0].by: 'dsmc_plant.m1' is not a parameter the study varies"),
    ('study: x\nbase: {base}\nchunk_size: 0\n', 'chunk_size: must be an integer >= 1'),
    ('study: [x\n', 'cannot read the study file'),
])
def test_a_bad_study_file_is_one_clear_line(tmp_path, text, message):
    path = write(tmp_path, text.format(base=PAPER))
    with pytest.raises(StudyError) as caught:
        generate(load_study(path))
    reason = str(caught.value)
    assert '\n' not in reason
    assert reason.startswith(str(path))
    assert message in reason


def test_results_do_not_depend_on_chunks_or_workers(small, tmp_path):
    outputs = []
    for name, workers, chunk_size in (('a', '1', 5), ('b', '2', 5), ('c', '2', 2)):
        spec = small if chunk_size == 5 else write(
            tmp_path, SMALL.replace('chunk_size: 5', f'chunk_size: {chunk_size}'), 'c.yaml')
        assert study_main([str(spec), '--output', str(tmp_path / name), '--workers', workers,
                           '--quiet']) == 0
        outputs.append((tmp_path / name / 'results.csv').read_bytes())
    assert outputs[0] == outputs[1] == outputs[2]


def test_results_csv_has_one_row_per_scenario_with_the_batch_metrics(small, tmp_path):
    assert study_main([str(small), '--output', str(tmp_path / 'out'), '--workers', '1',
                       '--quiet']) == 0
    spec = load_study(small)
    text = (tmp_path / 'out' / 'results.csv').read_text()
    rows = list(csv.reader(text.splitlines()))
    assert rows[0] == results_header(spec) == [
        'scenario', 'dsmc_controller.law', 'dsmc_controller.lambda',
        'dsmc_plant.mass_change_m1', 'dsmc_plant.command_delay', 'dsmc_controller.nominal_m2',
        'max_abs_error', 'rms_error_after_change', 'reaching_time', 'diverged']
    assert [int(r[0]) for r in rows[1:]] == list(range(12))
    scenarios = generate(spec)
    # each row is its scenario's simulate + compute_metrics, written with repr
    for row, scenario in zip(rows[1:], scenarios):
        assert row[1:6] == [format_value(v) for v in scenario.values]
        expected = compute_metrics(simulate(scenario.plant, scenario.controller).trajectory)
        study = expected['study_metrics']
        for cell, name in zip(row[6:], spec.metrics):
            value = float(cell)
            if name == 'diverged':
                assert cell == '0' and study['diverged'] is False
            elif study[name] is None:  # metrics.json's null: nan or inf here
                assert not math.isfinite(value)
            else:
                assert value == pytest.approx(study[name], rel=1e-9, abs=0.0)
                assert cell == repr(float(cell))
    summary = json.loads((tmp_path / 'out' / 'summary.json').read_text())
    assert summary['scenarios'] == 12 and summary['diverged'] == 0
    assert len(summary['groups']) == 4 and summary['groups'][0]['scenarios'] == 3
    worst = max(float(r[6]) for r in rows[1:4])
    assert summary['groups'][0]['worst']['max_abs_error'] == worst
    assert summary['best']['worst']['max_abs_error'] == min(
        g['worst']['max_abs_error'] for g in summary['groups'])
    for figure in ('heatmap_max_abs_error_lambda_law.png', 'boxplot_max_abs_error_law.png',
                   'histogram_rms_error_after_change.png',
                   'scatter_max_abs_error_mass_change_m1_lambda.png'):
        assert (tmp_path / 'out' / figure).stat().st_size > 5000


def test_a_diverged_scenario_is_a_row_with_the_flag_and_no_metrics(tmp_path):
    path = write(tmp_path, f"""
study: runaway
base: {REALTIME}
set: {{dsmc_plant.duration: 0.3, dsmc_controller.law: computed_torque,
      dsmc_controller.torque_limit: 1000000.0}}
grid:
  dsmc_controller.nominal_m1: [1.0, 5.0]
  dsmc_controller.nominal_m2: [1.0, 5.0]
figures: [{{kind: heatmap, metric: max_abs_error, x: dsmc_controller.nominal_m1,
            y: dsmc_controller.nominal_m2}}]
""")
    assert study_main([str(path), '--output', str(tmp_path / 'out'), '--quiet']) == 0
    rows = list(csv.DictReader((tmp_path / 'out' / 'results.csv').read_text().splitlines()))
    assert [r['diverged'] for r in rows] == ['0', '1', '1', '1']
    assert rows[3]['max_abs_error'] == 'nan' and float(rows[3]['diverged_time']) > 0
    assert math.isfinite(float(rows[0]['max_abs_error']))
    summary = json.loads((tmp_path / 'out' / 'summary.json').read_text())
    assert summary['diverged'] == 3 and summary['metrics']['max_abs_error']['count'] == 1
    assert summary['best']['point'] == {'dsmc_controller.nominal_m1': 1.0,
                                        'dsmc_controller.nominal_m2': 1.0}


def test_collect_refuses_lost_and_duplicated_rows(small):
    spec = load_study(small)
    chunks = make_chunks(generate(spec), 5, spec.divergence_bound)
    results = [run_chunk(chunk) for chunk in chunks]
    metrics = collect(reversed(results), spec.scenario_count)  # any order
    assert metrics['max_abs_error'].shape == (12,) and not np.isnan(
        metrics['max_abs_error']).any()
    with pytest.raises(StudyRunError, match='no row'):
        collect(results[1:], spec.scenario_count)
    duplicate = ChunkResult(number=9, indices=results[0].indices, metrics=results[0].metrics)
    with pytest.raises(StudyRunError, match='more than one'):
        collect([*results, duplicate], spec.scenario_count)
    # a chunk's metrics are those of the batch simulator for its scenarios
    chunk = chunks[1]
    direct = simulate_batch(chunk.plants, chunk.controllers).metrics
    assert all(np.array_equal(direct[name], metrics[name][list(chunk.indices)],
                              equal_nan=name != 'diverged') for name in STUDY_METRIC_NAMES)


def test_dsmc_study_reports_a_bad_file_in_one_line_and_exits_2(tmp_path, capsys):
    path = write(tmp_path, f'study: x\nbase: {PAPER}\ngrid: {{dsmc_controller.lamda: [0.1]}}\n')
    assert study_main([str(path), '--output', str(tmp_path / 'out')]) == 2
    error = capsys.readouterr().err
    assert error.count('\n') == 1 and error.startswith('dsmc_study: error: ')
    assert "did you mean 'lambda'?" in error
    assert not (tmp_path / 'out').exists()
    with pytest.raises(SystemExit):
        study_main([str(path), '--output', str(tmp_path), '--workers', '2',
                    '--scheduler', 'tcp://127.0.0.1:1'])


def test_dsmc_study_without_a_reachable_scheduler_fails_in_one_line(small, tmp_path, capsys):
    # port 9 (discard) on the loopback: nothing listens there
    code = study_main([str(small), '--output', str(tmp_path / 'out'), '--scheduler',
                       'tcp://127.0.0.1:9', '--connect-timeout', '2', '--quiet'])
    assert code == 1
    error = capsys.readouterr().err
    assert 'cannot connect to the Dask scheduler at tcp://127.0.0.1:9' in error
    assert error.count('\n') == 1


def test_format_value_writes_floats_that_read_back_exactly():
    for value in (0.1, 1e-300, -2.5e17, 1.0 / 3.0, np.float64(0.7)):
        assert float(format_value(value)) == value
    assert format_value(float('nan')) == 'nan' and format_value(math.inf) == 'inf'
    assert format_value(True) == '1' and format_value(np.bool_(False)) == '0'
    assert format_value(3) == '3' and format_value('dsmc') == 'dsmc'
    with pytest.raises(ValueError):
        format_value('a,b')


def test_a_mixed_duration_study_counts_each_scenario_to_its_own_end(tmp_path):
    path = write(tmp_path, f"""
study: durations
base: {REALTIME}
grid:
  dsmc_plant.duration: [0.05, 0.2, 0.5]
metrics: [iae, fraction_sigma_within_epsilon]
""")
    spec = load_study(path)
    scenarios = generate(spec)
    assert len(make_chunks(scenarios, 250, 10.0)) == 1  # one batch, run to the longest
    metrics = collect([run_chunk(c) for c in make_chunks(scenarios, 250, 10.0)], 3)
    for index, scenario in enumerate(scenarios):
        plant = replace(scenario.plant)
        expected = compute_metrics(simulate(plant, scenario.controller).trajectory)
        assert metrics['iae'][index] == pytest.approx(
            expected['study_metrics']['iae'], rel=1e-9)
