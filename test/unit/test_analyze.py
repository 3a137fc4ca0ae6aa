"""dsmc_analyze of bags written by other means (rosbags directly), and of unusable ones."""
from __future__ import annotations

import gc
import json
from pathlib import Path

from dsmc_ros.cli.analyze import main as analyze_main
from dsmc_ros.core.simulation import simulate
from dsmc_ros.params import load_scenario
from dsmc_ros.results.files import read_trajectory_csv
from harness.paths import PAPER
import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores


def write_foreign_bag(path: Path, storage: StoragePlugin, samples: int = 400,
                      leave_out: tuple[int, ...] = ()) -> np.ndarray:
    """Write a bag of joint_states only with rosbags directly (not with our recorder).

    The states of the samples in `leave_out` are not written (a bag with gaps).

    Returns:
        The trajectory's CSV table that an analysis of the bag must give.

    """
    plant, controller = load_scenario(PAPER)
    trajectory = simulate(plant, controller, duration=samples * 1e-4).trajectory
    typestore = get_typestore(Stores.ROS2_JAZZY)
    JointState = typestore.types['sensor_msgs/msg/JointState']
    Header = typestore.types['std_msgs/msg/Header']
    Time = typestore.types['builtin_interfaces/msg/Time']
    with Writer(path, version=9, storage_plugin=storage) as writer:
        connection = writer.add_connection('/joint_states', JointState.__msgtype__,
                                           typestore=typestore)
        for k in range(samples + 1):
            if k in leave_out:
                continue
            row = min(k, samples - 1)  # state N only carries tau(N-1) in its effort
            effort = trajectory.tau[k - 1] if k > 0 else np.zeros(2)
            nanoseconds = k * 100_000
            message = JointState(
                header=Header(stamp=Time(sec=nanoseconds // 10**9, nanosec=nanoseconds % 10**9),
                              frame_id=''),
                name=['joint2', 'joint1'],  # another order than ours: matched by name
                position=trajectory.q[row][::-1].copy(),
                velocity=trajectory.dq[row][::-1].copy(),
                effort=np.asarray(effort)[::-1].copy())
            writer.write(connection, 1_700_000_000_000_000_000 + nanoseconds,
                         typestore.serialize_cdr(message, JointState.__msgtype__))
    return trajectory.as_columns()


@pytest.mark.parametrize('storage', [StoragePlugin.MCAP, StoragePlugin.SQLITE3])
def test_a_bag_written_by_other_means_can_be_analysed(tmp_path, storage, capsys):
    bag = tmp_path / 'foreign'
    expected = write_foreign_bag(bag, storage)
    output = tmp_path / 'analysis'
    assert analyze_main([str(bag), '--output', str(output), '--params', str(PAPER)]) == 0
    table = read_trajectory_csv(output / 'trajectory.csv')
    # rows k = 0..399: each state k with a successor k+1, whose effort is tau(k)
    assert table.shape == (400, 11)
    columns = slice(0, 9)  # t, q, dq, qd, tau: exact; sigma is recomputed (e(-1) = e(0))
    assert np.abs(table[:, columns] - expected[:, columns]).max() <= 1e-12
    assert np.abs(table[1:, 9:] - expected[1:, 9:]).max() <= 1e-12
    metrics = json.loads((output / 'metrics.json').read_text())
    assert metrics['samples'] == 400 and metrics['sample_time'] == 1e-4
    assert '400 samples' in capsys.readouterr().out


def test_analysis_of_a_bag_without_joint_states_is_a_clear_error(tmp_path, capsys):
    bag = tmp_path / 'empty'
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        writer.add_connection('/chatter', 'std_msgs/msg/String',
                              typestore=get_typestore(Stores.ROS2_JAZZY))
    assert analyze_main([str(bag), '--output', str(tmp_path / 'out')]) == 2
    assert 'joint_states' in capsys.readouterr().err
    assert analyze_main([str(tmp_path / 'missing'), '--output', str(tmp_path / 'o')]) == 2


def test_the_analysis_leaves_the_garbage_collector_as_it_found_it(tmp_path):
    """Leave nothing frozen or paused: dsmc_bringup and the tests call dsmc_analyze in-process.

    It freezes the run's objects for its own collections, and unfreezes them at its end.
    """
    bag = tmp_path / 'foreign'
    write_foreign_bag(bag, StoragePlugin.MCAP)
    frozen = gc.get_freeze_count()
    assert analyze_main([str(bag), '--output', str(tmp_path / 'analysis')]) == 0
    assert gc.isenabled() and gc.get_freeze_count() == frozen
    assert analyze_main([str(tmp_path / 'missing'), '--output', str(tmp_path / 'a2')]) != 0
    assert gc.isenabled() and gc.get_freeze_count() == frozen
