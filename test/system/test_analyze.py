"""dsmc_analyze of a recorded lockstep run gives the simulator's metrics (dsmc_bringup run)."""
from __future__ import annotations

import json
import subprocess
import sys

from dsmc_ros.core.simulation import simulate
from dsmc_ros.params import load_scenario
from dsmc_ros.results.files import read_trajectory_csv
from dsmc_ros.results.metrics import compute_metrics
from harness.paths import PAPER
import numpy as np
import pytest

DURATION = 0.3


def _numbers(tree, prefix=''):
    """Flatten the numeric leaves of a metrics dict (events compared separately)."""
    if isinstance(tree, dict):
        for key, value in tree.items():
            if key != 'events':
                yield from _numbers(value, f'{prefix}{key}.')
    elif isinstance(tree, (int, float)) and not isinstance(tree, bool):
        yield prefix.rstrip('.'), float(tree)


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_recorded_lockstep_run_gives_the_simulators_metrics(tmp_path, ros_env, fresh_domain_id,
                                                            storage):
    run = tmp_path / 'run'
    completed = subprocess.run(
        [sys.executable, '-m', 'dsmc_ros.cli.bringup', '--params', str(PAPER), '--duration',
         str(DURATION), '--domain-id', str(fresh_domain_id), '--output', str(run),
         '--storage', storage],
        env=ros_env, cwd=tmp_path, capture_output=True, text=True, timeout=240)
    assert completed.returncode == 0, completed.stdout[-3000:] + completed.stderr[-3000:]
    storage_files = list((run / 'bag').glob('*.mcap' if storage == 'mcap' else '*.db3'))
    assert len(storage_files) == 1
    recorded = json.loads((run / 'analysis' / 'metrics.json').read_text())

    plant, controller = load_scenario(PAPER)
    trajectory = simulate(plant, controller, duration=DURATION).trajectory
    expected = json.loads(json.dumps(compute_metrics(trajectory)))
    got, want = dict(_numbers(recorded)), dict(_numbers(expected))
    assert got.keys() == want.keys()
    for key, value in want.items():
        assert got[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
    table = read_trajectory_csv(run / 'analysis' / 'trajectory.csv')
    assert table.shape == (len(trajectory.t), 11)
    assert np.abs(table - trajectory.as_columns()).max() <= 1e-9
    assert (run / 'analysis' / 'figure2.png').stat().st_size > 20_000
