"""dsmc_ros.analysis.loop: gaps of a recorded run, the replay of its plant, its timing."""
from __future__ import annotations

from dataclasses import replace
import json
from pathlib import Path
from types import SimpleNamespace

from dsmc_ros.analysis.loop import plant_timing, replay_deviation, sample_gaps
from dsmc_ros.analysis.recorded import BagRun
from dsmc_ros.cli.analyze import main as analyze_main
from dsmc_ros.core.simulation import simulate
from dsmc_ros.params import defaults, load_scenario
from dsmc_ros.results.timing import DurationHistogram
from harness.paths import PAPER
import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin
from unit.test_analyze import write_foreign_bag

TS = 1e-4


def key_values(**values: str) -> list[SimpleNamespace]:
    return [SimpleNamespace(key=key, value=value) for key, value in values.items()]


def mass_event(sample: int, m1: float, m2: float) -> SimpleNamespace:
    status = SimpleNamespace(name='dsmc_plant/payload', values=key_values(
        m1=repr(m1), m2=repr(m2), sample=str(sample), source='test'))
    return SimpleNamespace(status=[status])


def run_of(stamps: list[int], references: list[int] = (), events=()) -> BagRun:
    """Return a decoded run with states (and reference messages) at the given samples only."""
    return BagRun(states=[(round(k * TS * 1e9), 0, None) for k in stamps], commands=[],
                  references={round(k * TS * 1e9): None for k in references}, sigmas={},
                  mass_events=list(events), parameter_events=[])


def test_sample_gaps_name_the_missing_samples_of_each_topic():
    run = run_of([0, 1, 2, 5, 6, 9], references=[0, 1, 2, 3, 4, 5, 6, 7, 8])
    gaps = sample_gaps(run, TS)
    assert gaps == {'joint_states': {'missing': 4, 'first_missing': [3, 4, 7, 8]}}
    run = run_of(list(range(10)), references=[0, 1, 4, 5, 6, 7, 8])  # the last: unanswered
    assert sample_gaps(run, TS) == {'reference': {'missing': 2, 'first_missing': [2, 3]}}
    assert sample_gaps(run_of(list(range(10)), references=list(range(9))), TS) == {}


def paper_run(duration: float = 7.0):
    """Return dsmc_sim's run of the paper scenario past its mass change at 6 s, as a bag has it."""
    plant, controller = load_scenario(PAPER)
    trajectory = simulate(plant, controller, duration=duration).trajectory
    run = run_of([], events=[mass_event(0, 1.0, 1.0), mass_event(60_000, 1.5, 1.25)])
    return run, trajectory, dict(defaults('dsmc_plant'))


def test_the_replay_of_a_simulated_run_is_exact_across_the_mass_change():
    run, trajectory, plant = paper_run()
    assert replay_deviation(run, trajectory, plant) == 0.0
    # with the payload change at the wrong sample the replay tells at once
    wrong = replace(run, mass_events=[mass_event(0, 1.0, 1.0), mass_event(60_001, 1.5, 1.25)])
    assert replay_deviation(wrong, trajectory, plant) > 1e-9


def test_the_replay_finds_a_state_the_plant_did_not_integrate():
    run, trajectory, plant = paper_run(duration=0.2)
    q = trajectory.q.copy()
    q[1000, 0] += 1e-7  # one state nudged (a bug, or a forged state that was recorded)
    tampered = replace(trajectory, q=q)
    assert 1e-7 <= replay_deviation(run, tampered, plant) < 2e-7
    assert replay_deviation(run_of([]), trajectory, plant) is None  # no payload events


def test_plant_timing_reads_the_final_status_and_its_histograms():
    latency = DurationHistogram()
    for value in (3e-4, 4e-4, 9e-4):
        latency.add(value)
    status = {'mode': 'realtime', 'states': '3', 'deadline_misses': '1', 'latency_p50_us':
              '400.0', 'latency_histogram': latency.to_text(),
              'jitter_histogram': DurationHistogram().to_text()}
    figures, histograms = plant_timing(replace(run_of([]), plant_status=status))
    assert figures == {'mode': 'realtime', 'states': 3, 'deadline_misses': 1,
                       'latency_p50_us': 400.0}
    assert set(histograms) == {'latency'}  # an empty jitter histogram (lockstep) is left out
    assert histograms['latency'].count == 3
    assert plant_timing(run_of([])) == (None, {})


@pytest.mark.parametrize('storage', [StoragePlugin.MCAP])
def test_dsmc_analyze_warns_about_a_bag_with_gaps(tmp_path: Path, storage, capsys):
    bag = tmp_path / 'gappy'
    write_foreign_bag(bag, storage, samples=400, leave_out=(100, 101, 250))
    output = tmp_path / 'analysis'
    assert analyze_main([str(bag), '--output', str(output), '--params', str(PAPER)]) == 0
    error = capsys.readouterr().err
    assert 'warning: joint_states lacks 3 sample(s) (first: 100, 101, 250)' in error
    loop = json.loads((output / 'metrics.json').read_text())['loop']
    assert loop['gaps'] == {'joint_states': {'missing': 3, 'first_missing': [100, 101, 250]}}
    assert loop['timing'] is None and loop['replay_max_deviation'] is None
    assert np.isfinite(json.loads((output / 'metrics.json').read_text())['samples'])
