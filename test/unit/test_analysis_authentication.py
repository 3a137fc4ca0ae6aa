"""dsmc_analyze trusts the run, not the domain: small synthetic bags with strangers in them.

A bag of the paper's first 400 samples, written with rosbags as the run's nodes sign them
(dsmc_ros.runkey), with a stranger's messages mixed in: states at q = (0, 0) with the run's
stamps, a mass-change event m1 = 50 kg, /parameter_events declaring epsilon 3.0 and
sample_time 2e-4, a plant status claiming a realtime run. With the key the analysis equals
that of the clean bag and counts the strangers; without it, it says the bag cannot be
authenticated, names the conflicts and warns about the replay check.
"""
from __future__ import annotations

import json
from pathlib import Path

from dsmc_ros.cli.analyze import main as analyze_main
from dsmc_ros.core.simulation import simulate
from dsmc_ros.params import load_scenario
from dsmc_ros.results.files import read_trajectory_csv
from dsmc_ros.runkey import generate_key, purpose, Tagger, write_key_file
from harness.paths import PAPER
import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

SAMPLES = 400
STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types
JOINT_STATE = 'sensor_msgs/msg/JointState'
DIAGNOSTICS = 'diagnostic_msgs/msg/DiagnosticArray'
PARAMETER_EVENT = 'rcl_interfaces/msg/ParameterEvent'


def stamp(k: int):
    nanoseconds = k * 100_000
    return T['builtin_interfaces/msg/Time'](
        sec=nanoseconds // 10**9, nanosec=nanoseconds % 10**9)


def header(k: int):
    return T['std_msgs/msg/Header'](stamp=stamp(k), frame_id='')


def joint_state(k: int, q, dq, tau):
    return T[JOINT_STATE](header=header(k), name=['joint1', 'joint2'],
                          position=np.asarray(q, dtype=np.float64).copy(),
                          velocity=np.asarray(dq, dtype=np.float64).copy(),
                          effort=np.asarray(tau, dtype=np.float64).copy())


def diagnostic_array(k: int, name: str, message: str, values: dict[str, str]):
    status = T['diagnostic_msgs/msg/DiagnosticStatus'](
        level=0, name=name, message=message, hardware_id='dsmc_ros',
        values=[T['diagnostic_msgs/msg/KeyValue'](key=key, value=value)
                for key, value in values.items()])
    return T[DIAGNOSTICS](header=header(k), status=[status])


def parameter_event(node: str, name: str, value: float):
    parameter = T['rcl_interfaces/msg/Parameter'](
        name=name, value=T['rcl_interfaces/msg/ParameterValue'](
            type=3, bool_value=False, integer_value=0, double_value=value, string_value='',
            byte_array_value=np.array([], dtype=np.uint8),
            bool_array_value=np.array([], dtype=np.bool_),
            integer_array_value=np.array([], dtype=np.int64),
            double_array_value=np.array([], dtype=np.float64), string_array_value=[]))
    return T[PARAMETER_EVENT](stamp=stamp(0), node=node, new_parameters=[parameter],
                              changed_parameters=[], deleted_parameters=[])


def write_bag(path: Path, key: bytes, strangers: bool) -> None:
    """Write the run's signed messages, with (or without) a stranger's among them."""
    plant, controller = load_scenario(PAPER)
    trajectory = simulate(plant, controller, duration=SAMPLES * 1e-4).trajectory
    tagger = Tagger(key)
    signed = {topic: purpose(topic, role) for topic, role in (
        ('joint_states', 'plant'), ('dsmc_plant/mass_change', 'plant'),
        ('/diagnostics', 'plant'), ('dsmc_controller/parameter_changes', 'controller'),
        ('dsmc_plant/parameter_changes', 'plant'))}
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {
            topic: writer.add_connection(topic, msgtype, typestore=STORE)
            for topic, msgtype in (('/joint_states', JOINT_STATE),
                                   ('/dsmc_plant/mass_change', DIAGNOSTICS),
                                   ('/diagnostics', DIAGNOSTICS),
                                   ('/dsmc_controller/parameter_changes', DIAGNOSTICS),
                                   ('/dsmc_plant/parameter_changes', DIAGNOSTICS),
                                   ('/parameter_events', PARAMETER_EVENT))}
        time = iter(range(1_700_000_000_000_000_000, 1_800_000_000_000_000_000, 1000))

        def write(topic: str, message, sign: str | None) -> None:
            if sign is not None:
                tagger.sign(signed[sign], message)
            writer.write(connections[topic], next(time),
                         STORE.serialize_cdr(message, message.__msgtype__))

        record = diagnostic_array(0, 'dsmc_controller/parameters', 'initial', {
            'sample': '0', 'epsilon': '0.03', 'lambda': '[-0.4, -0.4]', 'sample_time': '0.0001'})
        write('/dsmc_controller/parameter_changes', record, 'dsmc_controller/parameter_changes')
        record = diagnostic_array(0, 'dsmc_plant/parameters', 'initial', {
            'sample': '0', 'm1': '1.0', 'm2': '1.0', 'sample_time': '0.0001'})
        write('/dsmc_plant/parameter_changes', record, 'dsmc_plant/parameter_changes')
        write('/parameter_events', parameter_event('/dsmc_controller', 'epsilon', 0.03), None)
        write('/dsmc_plant/mass_change', diagnostic_array(0, 'dsmc_plant/payload', 'mass', {
            'm1': '1.0', 'm2': '1.0', 'source': 'initial', 'sample': '0'}),
            'dsmc_plant/mass_change')
        if strangers:
            write('/dsmc_plant/mass_change', diagnostic_array(100, 'dsmc_plant/payload', 'mass', {
                'm1': '50.0', 'm2': '1.0', 'source': 'service', 'sample': '100'}), None)
            write('/parameter_events', parameter_event('/dsmc_controller', 'epsilon', 3.0), None)
            write('/parameter_events', parameter_event('/dsmc_plant', 'sample_time', 2e-4), None)
        for k in range(SAMPLES + 1):
            row = min(k, SAMPLES - 1)
            tau = trajectory.tau[k - 1] if k > 0 else np.zeros(2)
            if strangers and 200 <= k < 250:  # the stranger's come first: no key, they win
                write('/joint_states', joint_state(k, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)), None)
            write('/joint_states', joint_state(k, trajectory.q[row], trajectory.dq[row], tau),
                  'joint_states')
        status = {'mode': 'lockstep', 'states': str(SAMPLES + 1), 'sample': str(SAMPLES),
                  'latency_p50_us': '300.0', 'deadline_misses': '0'}
        write('/diagnostics', diagnostic_array(SAMPLES, 'dsmc_plant', 'done', status),
              '/diagnostics')
        if strangers:
            write('/diagnostics', diagnostic_array(SAMPLES, 'dsmc_plant', 'running', {
                **status, 'mode': 'realtime', 'latency_p50_us': '1.0'}), None)


@pytest.fixture
def bags(tmp_path: Path) -> tuple[Path, Path, Path]:
    key_file = tmp_path / 'run.key'
    key = write_key_file(key_file, generate_key())
    write_bag(tmp_path / 'clean', key, strangers=False)
    write_bag(tmp_path / 'attacked', key, strangers=True)
    return tmp_path / 'clean', tmp_path / 'attacked', key_file


def analyze(bag: Path, output: Path, *extra: str) -> dict:
    assert analyze_main([str(bag), '--output', str(output), '--params', str(PAPER),
                         *extra]) == 0
    return json.loads((output / 'metrics.json').read_text())


def test_with_the_key_strangers_are_left_out_and_counted(
        bags: tuple[Path, Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    clean, attacked, key_file = bags
    reference = analyze(clean, tmp_path / 'a_clean', '--key-file', str(key_file))
    capsys.readouterr()
    metrics = analyze(attacked, tmp_path / 'a_attacked', '--key-file', str(key_file))
    err = capsys.readouterr().err
    # the same run as the clean bag: the trajectory, the metrics, the events, the timing
    assert np.array_equal(read_trajectory_csv(tmp_path / 'a_clean' / 'trajectory.csv'),
                          read_trajectory_csv(tmp_path / 'a_attacked' / 'trajectory.csv'))
    for section in ('joints', 'events', 'fraction_sigma_within_epsilon', 'sample_time'):
        assert metrics[section] == reference[section], section
    assert metrics['loop']['timing'] == reference['loop']['timing']
    assert metrics['loop']['timing']['mode'] == 'lockstep'
    assert metrics['loop']['replay_max_deviation'] == 0.0
    authentication = metrics['authentication']
    assert authentication['key'] is True and authentication['conflicts'] == {}
    assert authentication['ignored'] == {'/joint_states': 50, '/dsmc_plant/mass_change': 1,
                                         '/parameter_events': 2, '/diagnostics': 1}
    assert reference['authentication']['ignored'] == {}
    assert ("dsmc_analyze: warning: 50 message(s) on /joint_states not from the run's plant "
            'were ignored') in err
    assert 'cannot be authenticated' not in err and 'replay check deviates' not in err


def test_without_the_key_the_bag_cannot_be_authenticated_and_conflicts_are_named(
        bags: tuple[Path, Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    clean, attacked, _ = bags
    metrics = analyze(clean, tmp_path / 'clean')
    err = capsys.readouterr().err
    assert ('dsmc_analyze: warning: no run key (--key-file): the bag cannot be authenticated'
            in err)
    assert metrics['authentication'] == {'key': False, 'ignored': {}, 'conflicts': {}}
    assert metrics['loop']['replay_within_tolerance'] is True

    metrics = analyze(attacked, tmp_path / 'attacked')
    err = capsys.readouterr().err
    conflicts = metrics['authentication']['conflicts']
    assert conflicts['/joint_states']['messages'] == 50  # the same stamp, other values
    assert 'two different messages stamped 0.0200 s' in conflicts['/joint_states']['examples']
    events = ' '.join(conflicts['/parameter_events']['examples'])
    assert 'dsmc_controller declares epsilon = 3.0, the params file 0.03' in events
    assert 'dsmc_plant declares sample_time = 0.0002, the params file 0.0001' in events
    assert ('m1 = 50, m2 = 1 kg at sample 100: no parameter change of the plant says so'
            in conflicts['/dsmc_plant/mass_change']['examples'])
    assert 'a plant status in realtime mode' in ' '.join(
        conflicts['/diagnostics']['examples'])
    for topic in conflicts:
        assert f'dsmc_analyze: warning: {topic}: ' in err
    # the stranger's states were taken (no key tells them apart): the replay check says so
    assert metrics['loop']['replay_within_tolerance'] is False
    assert metrics['loop']['replay_max_deviation'] > 0.1
    assert 'dsmc_analyze: warning: the replay check deviates by' in err


def test_a_wrong_key_leaves_nothing_and_says_so(
        bags: tuple[Path, Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _, attacked, _ = bags
    other = tmp_path / 'other.key'
    write_key_file(other)
    assert analyze_main([str(attacked), '--output', str(tmp_path / 'x'), '--key-file',
                         str(other)]) == 2
    assert 'signed with the run key (is it the key of this run?)' in capsys.readouterr().err
    missing = tmp_path / 'missing.key'
    assert analyze_main([str(attacked), '--output', str(tmp_path / 'x'), '--key-file',
                         str(missing)]) == 2
    assert f'dsmc_analyze: error: key file {missing} does not exist' in capsys.readouterr().err
