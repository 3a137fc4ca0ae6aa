"""A lockstep loop following a trajectory file equals dsmc_sim to the last bit (issue 17)."""
from __future__ import annotations

from dsmc_ros.core.simulation import simulate
from dsmc_ros.params import ConfigError, load_scenario
from harness.paths import PAPER
from harness.ros import ros_harness, start_loop, unique_states
import numpy as np
import pytest

TRAJECTORY = """\
# joint order is free; quintic, then cubic, then linear segments
joint_names: [joint2, joint1]
points:
- positions: [0.9, 1.05]
  velocities: [0.1, 0.2]
  accelerations: [0.0, -1.0]
  time_from_start: {sec: 0, nanosec: 100000000}
- positions: [1.0, 1.1]
  velocities: [0.0, 0.0]
  time_from_start: 0.2
- positions: [0.95, 1.0]
  time_from_start: 0.25
"""


def params_with_trajectory(tmp_path, extra='', mass_change_time=6.0):
    """Write config/paper.yaml with the controller following a trajectory file."""
    trajectory = tmp_path / 'waypoints.yaml'
    trajectory.write_text(TRAJECTORY)
    params = tmp_path / 'params.yaml'
    text = PAPER.read_text().replace('mass_change_time: 6.0 ',
                                     f'mass_change_time: {mass_change_time!r} ')
    params.write_text(text.replace(
        '    law: model_free_dsmc', '    reference_type: joint_trajectory\n'
        f'    trajectory_file: {trajectory}\n{extra}    law: model_free_dsmc'))
    return params, trajectory


@pytest.mark.parametrize('mass_change_time', [6.0, 0.15])  # 0.15 s: the payload changes
def test_a_lockstep_loop_with_a_trajectory_file_equals_dsmc_sim_bit_for_bit(
        tmp_path, mass_change_time):
    duration = 0.3
    params, trajectory = params_with_trajectory(tmp_path, mass_change_time=mass_change_time)
    plant_config, controller_config = load_scenario(params)
    assert controller_config.trajectory is not None
    result = simulate(plant_config, controller_config, duration=duration).trajectory
    samples = len(result.t)
    with ros_harness() as harness:
        plant, controller, tap = start_loop(harness, duration, plant_extra={
            'mass_change_time': mass_change_time}, controller_extra={
            'reference_type': 'joint_trajectory', 'trajectory_file': str(trajectory)})
        states = []
        harness.subscribe(tap.node, type(controller.trajectory._state),
                          'dsmc_controller/controller_state', states.append)
        assert harness.spin_until(lambda: plant.finished, timeout=120.0)
        assert plant.exit_code == 0
        harness.spin_for(0.2)
        assert [outcome for outcome, _, _ in controller.trajectory.events] == ['accepted']
    assert len(tap.mass_events) == (2 if mass_change_time < duration else 1)
    tap.states = unique_states(tap.states)
    assert len(tap.states) == samples + 1
    positions = np.array([list(s.position) for s in tap.states[:samples]])
    commands = np.array(tap.commands[:samples])
    assert np.array_equal(positions, result.q)
    assert np.array_equal(commands, result.tau)
    # the reference the node used: the simulator's qd, and it moved along the waypoints
    references = np.array([list(s.points[0].positions) for s in states[:samples]])
    assert np.array_equal(references, result.qd)
    assert np.array_equal(result.qd[0], [1.0, 0.8])  # the hold of q(0) at sample 0
    assert np.array_equal(result.qd[1000], [1.05, 0.9])  # point 0 at 0.1 s, in joint order
    assert np.array_equal(result.qd[-1], [1.0, 0.95])  # the last point, held


def test_dsmc_sim_refuses_tolerances_it_does_not_model_and_bad_files(tmp_path):
    params, _ = params_with_trajectory(
        tmp_path, '    constraints:\n      trajectory: 0.1\n')
    plant_config, controller_config = load_scenario(params)
    with pytest.raises(ValueError, match='constraints.trajectory'):
        simulate(plant_config, controller_config, duration=0.01)
    bad = tmp_path / 'bad.yaml'
    bad.write_text(TRAJECTORY.replace('[1.0, 1.1]', '[1.0, .nan]'))
    text = params.read_text().replace(str(tmp_path / 'waypoints.yaml'), str(bad))
    params.write_text(text.replace('    constraints:\n      trajectory: 0.1\n', ''))
    with pytest.raises(ConfigError, match=r'bad.yaml:\d+: '):
        load_scenario(params)
