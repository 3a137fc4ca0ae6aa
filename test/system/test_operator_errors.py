"""Operator errors with the real nodes: integers for floats, and a full disk.

What dsmc_bringup lets through runs as dsmc_sim runs it; a full disk ends the run with the
recorder's cause, and the bag is recovered onto another disk. The refusals before any node
starts are in test/unit/test_operator_errors.py.
"""
from __future__ import annotations

from pathlib import Path
import subprocess
import sys

from dsmc_ros.results.files import read_trajectory_csv
from harness.filesystems import tmpfs
from harness.paths import PAPER
from harness.processes import node_env
import numpy as np

FULL = 'No space left on device'


def bringup(arguments: list[str], env: dict[str, str], cwd: Path,
            timeout: float = 240.0) -> subprocess.CompletedProcess[str]:
    """Run dsmc_bringup to its end (it stops its children itself, also on a timeout's kill)."""
    return subprocess.run([sys.executable, '-m', 'dsmc_ros.cli.bringup', *arguments], env=env,
                          cwd=cwd, capture_output=True, text=True, timeout=timeout)


def test_bringup_runs_integers_where_floats_are_expected_as_those_floats(
        tmp_path: Path, ros_env: dict[str, str], fresh_domain_id: int) -> None:
    text = PAPER.read_text()
    ints = tmp_path / 'ints.yaml'
    ints.write_text(text.replace('    m1: 1.0 ', '    m1: 1 ', 1)
                    .replace('    lambda: [-0.4, -0.4]', '    lambda: [0, 0]', 1))
    floats = tmp_path / 'floats.yaml'
    floats.write_text(text.replace('    lambda: [-0.4, -0.4]', '    lambda: [0.0, 0.0]', 1))
    run = tmp_path / 'run'
    completed = bringup(['--params', str(ints), '--duration', '0.1', '--domain-id',
                         str(fresh_domain_id), '--output', str(run)], node_env(ros_env), tmp_path)
    assert completed.returncode == 0, completed.stdout[-3000:] + completed.stderr[-3000:]
    simulated = subprocess.run(
        [sys.executable, '-m', 'dsmc_ros.cli.sim', '--params', str(floats), '--output',
         str(tmp_path / 'sim'), '--duration', '0.1', '--quiet'], env=node_env(ros_env),
        capture_output=True, text=True, timeout=120)
    assert simulated.returncode == 0, simulated.stderr
    recorded = read_trajectory_csv(run / 'analysis' / 'trajectory.csv')
    expected = read_trajectory_csv(tmp_path / 'sim' / 'trajectory.csv')
    # t, q, dq, qd, tau of the lockstep run are those of dsmc_sim with 1.0 and [0.0, 0.0].
    assert recorded.shape == expected.shape
    assert np.array_equal(recorded[:, :9], expected[:, :9])


def test_bringup_on_a_full_disk_names_the_recorders_cause_and_the_bag_is_recovered(
        tmp_path: Path, ros_env: dict[str, str], fresh_domain_id: int) -> None:
    env = node_env(ros_env)
    with tmpfs(tmp_path / 'full', size='2m') as full:
        run = full / 'run'
        completed = bringup(['--params', str(PAPER), '--duration', '2', '--domain-id',
                             str(fresh_domain_id), '--output', str(run)], env, tmp_path)
        output = completed.stdout + completed.stderr
        assert completed.returncode == 1, output[-3000:]
        errors = [line for line in completed.stderr.splitlines()
                  if line.startswith('dsmc_bringup: error: ')]
        assert len(errors) == 1, output[-3000:]
        assert errors[0].startswith('dsmc_bringup: error: recorder exited (code 1) before the '
                                    'run was over: ')
        assert FULL in errors[0] and str(run / 'bag') in errors[0]
        assert f'later: dsmc_repair {run / "bag"}' in completed.stdout

        repaired = tmp_path / 'repaired'
        fixed = subprocess.run([sys.executable, '-m', 'dsmc_ros.cli.repair', str(run / 'bag'),
                                '--output', str(repaired)], env=env, capture_output=True,
                               text=True, timeout=120)
        assert fixed.returncode == 0, fixed.stderr
        assert fixed.stdout.startswith(f'dsmc_repair: repaired {run / "bag"} into {repaired}')
        analysed = subprocess.run(
            [sys.executable, '-m', 'dsmc_ros.cli.analyze', str(repaired), '--output',
             str(tmp_path / 'analysis'), '--params', str(PAPER)], env=env,
            capture_output=True, text=True, timeout=120)
        assert analysed.returncode == 0, analysed.stderr
        assert read_trajectory_csv(tmp_path / 'analysis' / 'trajectory.csv').shape[0] > 1000
