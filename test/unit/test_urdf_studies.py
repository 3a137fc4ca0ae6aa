"""Studies of a URDF arm end to end: what they vary, what their chunks carry, per-joint results.

A study names its robot through its base params file (config/ur5.yaml) and varies the arm's
payloads, link masses, per-joint gains, Lambda, epsilon, Ts, delays and references; every row
is `simulate`'s run of that scenario. A chunk pickles the URDF text and the mass changes, not
a file path or a pinocchio object, so a worker on another machine runs it. Bad input is one
line naming the key, exit 2, before any scenario runs.
"""
from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
import pickle

from dsmc_ros.cli import study as study_cli
from dsmc_ros.core.joint_metrics import JOINT_METRICS
from dsmc_ros.core.robot_model import LinkMass, load_urdf_model, MassChange, PointPayload
from dsmc_ros.core.simulation import simulate
from dsmc_ros.results.metrics import study_metrics
from dsmc_ros.studies.runner import make_chunks, run_chunk
from dsmc_ros.studies.scenarios import generate
from dsmc_ros.studies.spec import load_study, StudyError
from harness.paths import CONFIG, UR5_URDF
import numpy as np
import pytest

UR5 = CONFIG / 'ur5.yaml'
JOINTS = ('shoulder_pan_joint', 'shoulder_lift_joint', 'elbow_joint', 'wrist_1_joint',
          'wrist_2_joint', 'wrist_3_joint')

# Every kind of parameter a URDF study varies, 12 scenarios of 40 to 80 samples.
EVERYTHING = f"""
study: ur5_everything
base: {UR5}
set:
  dsmc_plant.duration: 0.04
  dsmc_plant.mass_change_time: 0.02
  dsmc_plant.mass_change_links: [wrist_3_link]
  dsmc_controller.reference_amplitude[1]: 0.35
grid:
  dsmc_plant.sample_time: [0.001, 0.0005]
  dsmc_controller.eta_sm[2]: [100.0, 150.0]
  dsmc_controller.epsilon: [[0.01, 0.01, 0.01, 0.02, 0.02, 0.02], 0.015]
monte_carlo:
  draws: 3
  seed: 4
  parameters:
    dsmc_plant.payload_mass: {{uniform: [0.5, 5.0]}}
    dsmc_plant.payload_offset[2]: {{uniform: [0.0, 0.05]}}
    dsmc_plant.mass_change_link_masses: {{normal: [0.2, 0.05, 0.1, 0.3]}}
    dsmc_plant.command_delay: {{integers: [0, 2]}}
    dsmc_controller.lambda: {{choice: [-0.7, -0.5]}}
joint_metrics: {list(JOINT_METRICS)}
chunk_size: 5
figures:
  - {{kind: joints, metric: max_abs_error}}
  - {{kind: joints, metric: max_abs_torque, x: dsmc_plant.payload_mass}}
  - {{kind: scatter, metric: 'max_abs_error[5]', x: dsmc_plant.payload_mass}}
"""


def write(tmp_path: Path, text: str, name: str = 'study.yaml') -> Path:
    path = tmp_path / name
    path.write_text(text, encoding='utf-8')
    return path


def joint_reference(trajectory, change_sample: int) -> dict[str, float]:
    """Return the per-joint metrics of a recorded run, from their definitions."""
    error, torque, ts = trajectory.error, trajectory.tau, trajectory.sample_time
    before, after = error[:change_sample], error[change_sample:]
    values = {}
    for joint in range(error.shape[1]):
        e, u = error[:, joint], torque[:, joint]
        values.update({
            f'rms_error[{joint}]': math.sqrt(np.sum(e * e) / len(e)),
            f'max_abs_error[{joint}]': np.max(np.abs(e)),
            f'rms_error_before_change[{joint}]': math.sqrt(
                np.sum(before[:, joint] ** 2) / len(before)),
            f'max_abs_error_before_change[{joint}]': np.max(np.abs(before[:, joint])),
            f'rms_error_after_change[{joint}]': math.sqrt(
                np.sum(after[:, joint] ** 2) / len(after)),
            f'max_abs_error_after_change[{joint}]': np.max(np.abs(after[:, joint])),
            f'iae[{joint}]': ts * np.sum(np.abs(e)),
            f'torque_total_variation[{joint}]': np.sum(np.abs(np.diff(u))),
            f'control_energy[{joint}]': ts * np.sum(u * u),
            f'max_abs_torque[{joint}]': np.max(np.abs(u)),
        })
    return values


def test_a_urdf_study_varies_every_kind_of_parameter_as_simulate_runs_it(tmp_path):
    path = write(tmp_path, EVERYTHING)
    spec = load_study(path)
    scenarios = generate(spec)
    assert len(scenarios) == 24 and spec.joints == JOINTS
    first = scenarios[0]
    assert first.plant.robot.joint_names == JOINTS and first.plant.sample_time == 0.001
    assert first.controller.gains.eta_sm == (100.0, 200.0, 100.0, 8.0, 1.5, 0.04)
    assert scenarios[-1].controller.gains.eta_sm[2] == 150.0
    assert scenarios[-1].plant.sample_time == scenarios[-1].controller.sample_time == 0.0005
    assert first.controller.reference.amplitude[1] == 0.35
    change = first.plant.scheduled_change
    assert change.links[0].link == 'wrist_3_link' and change.payloads[0].frame == 'tool0'
    output = tmp_path / 'out'
    assert study_cli.main([str(path), '--output', str(output), '--workers', '2',
                           '--quiet']) == 0
    with open(output / 'results.csv', newline='') as stream:
        rows = list(csv.DictReader(stream))
    header = list(rows[0])
    # all metrics (the default, diverged and diverged_time among them), then those per joint
    assert header[-61:-60] == ['diverged_time'] and header[-60] == 'rms_error[0]'
    assert header[-1] == 'max_abs_torque[5]'
    assert len({row['dsmc_controller.lambda'] for row in rows}) == 2
    for scenario, row in zip(scenarios, rows):
        run = simulate(scenario.plant, scenario.controller).trajectory
        expected = study_metrics(run)
        for name in ('rms_error', 'max_abs_error', 'max_abs_error_after_change', 'iae',
                     'torque_total_variation', 'max_abs_torque'):
            assert float(row[name]) == pytest.approx(expected[name], rel=1e-9), name
        per_joint = joint_reference(run, scenario.plant.mass_change_sample)
        for name, value in per_joint.items():
            assert float(row[name]) == pytest.approx(value, rel=1e-9, abs=1e-15), name
        # the worst joint's max |e| is the max |e| over all joints
        assert float(row['max_abs_error']) == max(
            float(row[f'max_abs_error[{joint}]']) for joint in range(6))
    summary = json.loads((output / 'summary.json').read_text())
    assert summary['joints'] == list(JOINTS)
    assert summary['units']['max_abs_torque[5]'] == 'N m'
    assert summary['metrics']['max_abs_error[5]']['count'] == 24
    for name in ('joints_max_abs_error.png', 'joints_max_abs_torque_payload_mass.png',
                 'scatter_max_abs_error_5_payload_mass.png', 'report.html'):
        assert (output / name).stat().st_size > 1000, name
    assert 'wrist_3_joint' in (output / 'report.html').read_text()


class _Globals(pickle.Unpickler):
    """An unpickler that records the modules of the classes and functions a pickle names."""

    def __init__(self, data: bytes) -> None:
        super().__init__(io.BytesIO(data))
        self.modules: set[str] = set()

    def find_class(self, module: str, name: str):
        self.modules.add(module)
        return super().find_class(module, name)


def test_a_chunk_carries_the_urdf_text_and_mass_changes_and_runs_the_same_unpickled(tmp_path):
    spec_text = EVERYTHING.replace('draws: 3', 'draws: 40')
    scenarios = [s for s in generate(load_study(write(tmp_path, spec_text)))
                 if s.plant.sample_time == 0.001]
    chunk = make_chunks(scenarios, 250, 10.0, ('max_abs_error',))[0]
    assert len(chunk.indices) == 160
    data = pickle.dumps(chunk)
    reader = _Globals(data)
    copy = reader.load()
    assert not any(module.split('.')[0] == 'pinocchio' for module in reader.modules)
    assert UR5_URDF.read_text().encode() in data  # the text itself, once: no path to a file
    assert data.count(b'<robot name=') == 1 and str(UR5_URDF).encode() not in data
    assert len(data) < 6_000 + 1_500 * len(chunk.indices)
    assert copy.plants[0].robot.joint_names == JOINTS
    assert copy.plants[0].robot is copy.controllers[5].nominal  # one model, rebuilt once
    expected = run_chunk(chunk).metrics
    got = run_chunk(copy).metrics
    assert list(got) == list(expected)
    for name, values in expected.items():
        assert np.array_equal(got[name], values, equal_nan=True), name  # bit for bit


def test_a_pinocchio_model_pickles_as_its_urdf_and_changes_and_is_the_same_model():
    model = load_urdf_model(UR5_URDF, {'wrist_3_joint': 0.3}, 9.7)
    changed = model.with_mass_change(MassChange(links=(LinkMass('wrist_2_link', 1.5),)))
    changed = changed.with_mass_change(MassChange(payloads=(
        PointPayload('tool0', 2.0, (0.01, -0.02, 0.03)),)))
    data = pickle.dumps(changed)
    assert len(data) < 2 * len(UR5_URDF.read_text())
    copy = pickle.loads(data)
    assert copy is not changed and repr(copy) == repr(changed)
    assert copy.changes == changed.changes and copy.joint_names == changed.joint_names
    generator = np.random.default_rng(3)
    for _ in range(5):
        q, dq, tau = (generator.uniform(-2, 2, 5) for _ in range(3))
        assert np.array_equal(copy.forward_dynamics(q, dq, tau),
                              changed.forward_dynamics(q, dq, tau))
        assert np.array_equal(copy.mass_matrix(q), changed.mass_matrix(q))


def run_refused(tmp_path: Path, text: str, monkeypatch, capsys) -> str:
    """Run dsmc_study on a study file; return its one error line (no scenario may run)."""
    def no_run(*args, **kwargs):
        raise AssertionError('a scenario ran')

    monkeypatch.setattr(study_cli, 'run_local', no_run)
    path = write(tmp_path, text)
    output = tmp_path / 'out'
    assert study_cli.main([str(path), '--output', str(output), '--quiet']) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and not output.exists(), lines
    assert lines[0].startswith(f'dsmc_study: error: {path}: ')
    return lines[0]


BAD_URDF = UR5_URDF.read_text().replace('<mass value="3.7"/>', '<mass value="-3.7"/>', 1)


@pytest.mark.parametrize('body, words', [
    ('set: {dsmc_plant.payload_frame: tool9}',
     'set.dsmc_plant.payload_frame: dsmc_plant.payload_frame: payload at tool9: the URDF has '
     "no link or frame 'tool9'"),
    ('grid: {dsmc_plant.payload_frame: [tool0, flange, gripper]}',
     'grid.dsmc_plant.payload_frame: dsmc_plant.payload_frame: payload at gripper: the URDF has '
     "no link or frame 'gripper'"),
    ('monte_carlo: {draws: 4, seed: 1, parameters: '
     '{dsmc_plant.payload_frame: {choice: [tool0, base_link]}}}',
     'monte_carlo.parameters.dsmc_plant.payload_frame: dsmc_plant.payload_frame: payload at '
     'base_link: base_link is fixed to the base and does not move'),
    ('set: {dsmc_plant.mass_change_links: [wrist_3_link, wrist_4_link]}',
     'set.dsmc_plant.mass_change_links: dsmc_plant.mass_change_links: link wrist_4_link: the '
     "URDF has no link 'wrist_4_link'"),
    ('grid: {dsmc_controller.eta_sm: [[100.0, 200.0]]}',
     'grid.dsmc_controller.eta_sm: dsmc_controller.eta_sm needs 6 values (one per joint), '
     'got 2'),
    ("grid: {'dsmc_controller.eta_sm[6]': [1.0]}",
     'dsmc_controller.eta_sm[6]: eta_sm has 6 elements (one per joint)'),
    ('set: {dsmc_controller.reference_amplitude: [0.1, 0.2, 0.3]}',
     'set.dsmc_controller.reference_amplitude: dsmc_controller.reference_amplitude needs 6 '
     'values (one per joint), got 3'),
    ('grid: {dsmc_plant.initial_position: [[0.0, 0.0]]}',
     'needs 6 values (one per joint), got 2'),
    ('monte_carlo: {draws: 10, seed: 1, parameters: '
     '{dsmc_plant.payload_mass: {normal: [2.0, 1.0]}}}',
     'monte_carlo.parameters.dsmc_plant.payload_mass: normal [2.0, 1.0] draws any real number, '
     'and dsmc_plant.payload_mass must be 0 <= x <= 1000'),
    ('set: {dsmc_plant.mass_change_links: [wrist_3_link]}\nmonte_carlo: {draws: 10, seed: 1, '
     'parameters: {dsmc_plant.mass_change_link_masses: {normal: [0.2, 0.01]}}}',
     'normal [0.2, 0.01] draws any real number, and dsmc_plant.mass_change_link_masses '
     'must be 0 <= x <= 1000'),
    ('monte_carlo: {draws: 10, seed: 1, parameters: '
     '{dsmc_plant.payload_mass: {uniform: [-1.0, 2.0]}}}',
     'monte_carlo.parameters.dsmc_plant.payload_mass: payload_mass must be 0 <= x <= 1000, '
     'got -1.0'),
    ('monte_carlo: {draws: 10, seed: 1, parameters: '
     '{dsmc_plant.payload_mass: {normal: [2.0, 1.0, -0.5, 5.0]}}}',
     'payload_mass must be 0 <= x <= 1000, got -0.5'),
    ('monte_carlo: {draws: 10, seed: 1, parameters: '
     '{dsmc_plant.payload_mass: {normal: [20.0, 1.0, 0.0, 5.0]}}}',
     '[low, high] holds 0 of the draws'),
    ('set: {dsmc_plant.m2: 2.0}', "is the paper's closed-form arm's; the base's arm is a URDF"),
    ('joint_metrics: [max_abs_eror]', "joint_metrics: unknown metric 'max_abs_eror' (did you "
     "mean 'max_abs_error'?)"),
    ('figures: [{kind: joints, metric: max_abs_error}]',
     "figures[0].metric: 'max_abs_error' is not in joint_metrics (none)"),
])
def test_bad_input_to_a_urdf_study_is_one_line_naming_the_key_before_any_scenario_runs(
        tmp_path, monkeypatch, capsys, body, words):
    line = run_refused(tmp_path, f'study: s\nbase: {UR5}\n{body}\n', monkeypatch, capsys)
    assert words in line, line


def test_a_study_over_a_urdf_the_loader_refuses_names_the_base_and_the_file(
        tmp_path, monkeypatch, capsys):
    urdf = write(tmp_path, BAD_URDF, 'bad.urdf')
    base = write(tmp_path, UR5.read_text().replace(
        'package://dsmc_ros/config/robots/ur5.urdf', str(urdf)), 'base.yaml')
    line = run_refused(tmp_path, f'study: s\nbase: {base}\n', monkeypatch, capsys)
    assert line.endswith(f': base: {base}: robot_description_file {urdf}: link shoulder_link: '
                         "mass '-3.7' must be finite and >= 0"), line


def test_a_truncated_normal_draws_within_its_bounds_only(tmp_path):
    path = write(tmp_path, f'study: s\nbase: {UR5}\nmonte_carlo: {{draws: 300, seed: 2, '
                 'parameters: {dsmc_plant.payload_mass: {normal: [0.5, 1.0, 0.0, 2.0]}}}\n')
    spec = load_study(path)
    masses = np.array([s.values[0] for s in generate(spec)])
    assert masses.min() >= 0.0 and masses.max() <= 2.0 and len(masses) == 300
    assert abs(np.median(masses) - 0.7) < 0.15  # the normal's shape inside [0, 2]
    again = np.array([s.values[0] for s in generate(load_study(path))])
    assert np.array_equal(masses, again)  # from the seed


def test_a_normal_on_a_parameter_that_may_be_negative_keeps_its_draw_check(tmp_path):
    path = write(tmp_path, f'study: s\nbase: {UR5}\nmonte_carlo: {{draws: 30, seed: 2, '
                 "parameters: {'dsmc_controller.reference_offset[1]': {normal: [-1.2, 0.1]}}}\n")
    assert len(generate(load_study(path))) == 30
    path = write(tmp_path, f'study: s\nbase: {UR5}\nmonte_carlo: {{draws: 30, seed: 2, '
                 "parameters: {'dsmc_controller.lambda': {normal: [-0.9, 0.1]}}}\n")
    with pytest.raises(StudyError, match=r'monte_carlo\.parameters\.dsmc_controller\.lambda: '
                       r'draw \d+ is '):
        generate(load_study(path))
