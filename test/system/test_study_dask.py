"""dsmc_study on a real Dask cluster: a `dask scheduler` and two `dask worker` processes.

The cluster runs on the loopback (127.0.0.1) and is started and stopped by the tests. A study
run there must write the results.csv of the local run byte for byte, also when one worker is
killed (SIGKILL to its whole process group, nanny included) while the study runs: its task is
run again on the other worker, and no row is lost or duplicated. A study of a URDF arm (the
UR5) too: its chunks carry the URDF text, and each worker rebuilds the model and runs the
batch rigid-body kernels.
"""
from __future__ import annotations

from collections.abc import Iterator
import csv
import json
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time

from harness.paths import CONFIG, REALTIME, ROOT
from harness.processes import wait_until_gone
import pytest

BIN = Path(sys.executable).parent
START_TIMEOUT = 60.0
"""Longest wait for the scheduler file and the workers' registration [s]."""
STUDY_TIMEOUT = 300.0
"""Longest run of one study [s] (about 10 s unloaded)."""

# 160 scenarios in 16 chunks of 10, each chunk about 0.7 s of batch simulation (8 s at
# Ts = 1 ms): long enough to kill a worker while the study runs, short enough for a test.
STUDY = """
study: dask_cluster_test
base: {base}
set: {{dsmc_plant.duration: 8.0}}
grid:
  dsmc_controller.law: [model_free_dsmc, dsmc]
  dsmc_controller.lambda: [-0.5, -0.3]
monte_carlo:
  draws: 40
  seed: 11
  parameters:
    dsmc_plant.mass_change_m1: {{uniform: [1.0, 2.5]}}
    dsmc_plant.command_delay: {{integers: [0, 2]}}
chunk_size: 10
"""
SCENARIOS = 160

# The UR5 of config/ur5.yaml: 12 scenarios of 0.3 s in 4 chunks, payloads with offsets at the
# tool, wrist gains and per-joint metrics.
UR5_STUDY = """
study: dask_ur5_test
base: {base}
set: {{dsmc_plant.duration: 0.3, dsmc_plant.mass_change_time: 0.1}}
grid:
  'dsmc_controller.eta_sm[5]': [0.04, 2.0]
monte_carlo:
  draws: 6
  seed: 19
  parameters:
    dsmc_plant.payload_mass: {{uniform: [0.0, 5.0]}}
    'dsmc_plant.payload_offset[0]': {{uniform: [-0.03, 0.03]}}
joint_metrics: [max_abs_error, max_abs_torque]
chunk_size: 3
"""


def _environment() -> dict[str, str]:
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(
        [str(ROOT)] + ([env['PYTHONPATH']] if env.get('PYTHONPATH') else []))
    env['MPLBACKEND'] = 'Agg'
    env['PYTHONUNBUFFERED'] = '1'
    return env


class Cluster:
    """A scheduler and workers as processes, each in its own process group, output to files."""

    def __init__(self, directory: Path) -> None:
        self.directory = directory
        self.scheduler_file = directory / 'scheduler.json'
        self.processes: dict[str, subprocess.Popen] = {}
        self._logs = []

    def start(self, name: str, arguments: list[str]) -> None:
        log = open(self.directory / f'{name}.log', 'wb')
        self._logs.append(log)
        self.processes[name] = subprocess.Popen(
            [str(BIN / 'dask'), *arguments], cwd=self.directory, env=_environment(),
            stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            start_new_session=True)

    def log(self, name: str) -> str:
        return (self.directory / f'{name}.log').read_text(errors='replace')

    @property
    def address(self) -> str:
        return json.loads(self.scheduler_file.read_text())['address']

    def kill(self, name: str) -> None:
        """SIGKILL the process group of `name` (a worker: its nanny and the worker)."""
        process = self.processes[name]
        os.killpg(process.pid, signal.SIGKILL)
        process.wait(30)

    def stop(self) -> None:
        """Stop every process group (SIGTERM, then SIGKILL after 20 s) and reap."""
        for process in self.processes.values():
            if process.poll() is None:
                try:
                    os.killpg(process.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        for process in self.processes.values():
            try:
                process.wait(20)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait(10)
        for log in self._logs:
            log.close()


def _wait_for(condition, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out after {timeout:g} s waiting for {what}')
        time.sleep(0.1)


@pytest.fixture(scope='module')
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Cluster]:
    """Start a `dask scheduler` and two `dask worker` processes on 127.0.0.1."""
    directory = tmp_path_factory.mktemp('dask')
    cluster = Cluster(directory)
    try:
        cluster.start('scheduler', ['scheduler', '--host', '127.0.0.1', '--port', '0',
                                    '--no-dashboard', '--scheduler-file',
                                    str(cluster.scheduler_file)])
        _wait_for(cluster.scheduler_file.exists, START_TIMEOUT, 'the scheduler file')
        for number in (1, 2):
            cluster.start(f'worker{number}', [
                'worker', '--scheduler-file', str(cluster.scheduler_file), '--host',
                '127.0.0.1', '--nthreads', '1', '--nworkers', '1', '--no-dashboard',
                '--memory-limit', '0', '--local-directory', str(directory / f'w{number}')])
        _wait_for(lambda: cluster.log('scheduler').count('Register worker') >= 2,
                  START_TIMEOUT, 'two workers to register')
        yield cluster
    finally:
        cluster.stop()
        pids = [p.pid for p in cluster.processes.values()]
        assert not wait_until_gone(pids, 10.0)


@pytest.fixture(scope='module')
def study_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp('study') / 'dask_cluster_test.yaml'
    path.write_text(STUDY.format(base=REALTIME), encoding='utf-8')
    return path


def run_study(spec: Path, output: Path, *options: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / 'dsmc_study'), str(spec), '--output', str(output),
                           *options], cwd=ROOT, env=_environment(), capture_output=True,
                          text=True, timeout=STUDY_TIMEOUT)


@pytest.fixture(scope='module')
def local_results(study_file: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    output = tmp_path_factory.mktemp('local')
    result = run_study(study_file, output, '--workers', '2')
    assert result.returncode == 0, result.stderr
    return output


def test_a_study_on_a_dask_cluster_writes_the_local_results_byte_for_byte(
        cluster, study_file, local_results, tmp_path):
    result = run_study(study_file, tmp_path, '--scheduler', cluster.address)
    assert result.returncode == 0, result.stderr
    assert f'on the Dask cluster at {cluster.address}' in result.stderr
    assert (tmp_path / 'results.csv').read_bytes() == (
        local_results / 'results.csv').read_bytes()
    assert (tmp_path / 'summary.json').read_bytes() == (
        local_results / 'summary.json').read_bytes()
    with open(tmp_path / 'results.csv', newline='') as stream:
        rows = list(csv.DictReader(stream))
    assert [int(row['scenario']) for row in rows] == list(range(SCENARIOS))
    assert {row['dsmc_controller.law'] for row in rows} == {'model_free_dsmc', 'dsmc'}


def test_a_urdf_study_on_a_dask_cluster_writes_the_local_results_byte_for_byte(
        cluster, tmp_path):
    spec = tmp_path / 'dask_ur5_test.yaml'
    spec.write_text(UR5_STUDY.format(base=CONFIG / 'ur5.yaml'), encoding='utf-8')
    local = run_study(spec, tmp_path / 'local', '--workers', '2')
    assert local.returncode == 0, local.stderr
    dask = run_study(spec, tmp_path / 'dask', '--scheduler', cluster.address)
    assert dask.returncode == 0, dask.stderr
    assert '12 scenarios in 4 chunks, on the Dask cluster' in dask.stderr
    compared = subprocess.run(['cmp', str(tmp_path / 'local' / 'results.csv'),
                               str(tmp_path / 'dask' / 'results.csv')], capture_output=True,
                              text=True)
    assert compared.returncode == 0, compared.stdout + compared.stderr
    assert (tmp_path / 'dask' / 'summary.json').read_bytes() == (
        tmp_path / 'local' / 'summary.json').read_bytes()
    with open(tmp_path / 'dask' / 'results.csv', newline='') as stream:
        rows = list(csv.DictReader(stream))
    assert [int(row['scenario']) for row in rows] == list(range(12))
    assert {row['dsmc_controller.eta_sm[5]'] for row in rows} == {'0.04', '2.0'}
    assert all(float(row['max_abs_error[5]']) > 0 for row in rows)


def test_a_worker_killed_mid_study_loses_and_duplicates_no_rows(
        cluster, study_file, local_results, tmp_path):
    study = subprocess.Popen(
        [str(BIN / 'dsmc_study'), str(study_file), '--output', str(tmp_path), '--scheduler',
         cluster.address], cwd=ROOT, env=_environment(), stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True)
    lines = []
    killed_at = None
    try:
        for line in study.stderr:  # not a terminal: one progress line per finished chunk
            lines.append(line)
            done = re.search(r'(\d+)/(\d+) chunks', line)
            if killed_at is None and done and int(done.group(1)) >= 2:
                killed_at = int(done.group(1))
                cluster.kill('worker1')
        study.wait(STUDY_TIMEOUT)
    finally:
        if study.poll() is None:
            study.kill()
            study.wait()
    stderr = ''.join(lines)
    assert study.returncode == 0, stderr
    assert killed_at is not None and killed_at < 16, stderr  # killed while chunks were left
    _wait_for(lambda: 'Remove worker' in cluster.log('scheduler'), 30.0,
              'the scheduler to remove the killed worker')
    assert (tmp_path / 'results.csv').read_bytes() == (
        local_results / 'results.csv').read_bytes()
    with open(tmp_path / 'results.csv', newline='') as stream:
        assert [int(row['scenario']) for row in csv.DictReader(stream)] == list(
            range(SCENARIOS))
