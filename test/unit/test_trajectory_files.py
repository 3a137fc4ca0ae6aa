"""Trajectory files (dsmc_ros.params.trajectory_files): YAML and CSV, errors by line."""
from dsmc_ros.core.trajectory_points import TrajectoryRules
from dsmc_ros.params import trajectory_files
from dsmc_ros.params.trajectory_files import (
    load_trajectory, read_trajectory_file, TrajectoryFileError)
import numpy as np
import pytest

RULES = TrajectoryRules(('joint1', 'joint2'), ((-2.0, 2.0), (-2.0, 2.0)))

YAML = """\
# as `ros2 topic echo` prints a trajectory_msgs/JointTrajectory
header:
  stamp:
    sec: 2
    nanosec: 500000000
  frame_id: ''
joint_names:
- joint2
- joint1
points:
- positions: [0.8, 1.0]
  velocities: [0.1, 0.0]
  accelerations: []
  effort: []
  time_from_start:
    sec: 1
    nanosec: 250000000
- positions: [0.9, 1.2]
  velocities: [0.0, 0.0]
  time_from_start: 3
---
"""

CSV = """\
# waypoints, seconds and radians
time_from_start,joint1,joint2/position,joint1/velocity,joint2/velocity
1.25,1.0,0.8,0.0,0.1

3,1.2,0.9,0,0
"""


def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text, encoding='utf-8')
    return path


def test_the_same_trajectory_from_yaml_and_csv_validates_alike(tmp_path):
    from_yaml, valid_yaml = load_trajectory(write(tmp_path, 'a.yaml', YAML), RULES)
    from_csv, valid_csv = load_trajectory(write(tmp_path, 'a.csv', CSV), RULES)
    assert from_yaml.trajectory.start_time == 2.5 and from_csv.trajectory.start_time == 0.0
    assert from_yaml.point_lines == (11, 18) and from_csv.point_lines == (3, 5)
    for field in ('time_from_start', 'positions', 'velocities', 'has_velocities'):
        assert np.array_equal(getattr(valid_yaml, field), getattr(valid_csv, field)), field
    assert valid_yaml.positions.tolist() == [[1.0, 0.8], [1.2, 0.9]]
    assert valid_yaml.accelerations is None and valid_csv.accelerations is None


@pytest.mark.parametrize('name, text, line, words', [
    ('a.yaml', YAML.replace('  effort: []', '  effrot: []'), 14, "unknown key 'effrot'"),
    ('a.yaml', YAML.replace('[0.9, 1.2]', '[0.9, one]'), 18, "'one' is not a number"),
    ('a.yaml', YAML.replace('[0.9, 1.2]', '[0.9, true]'), 18, 'True is not a number'),
    ('a.yaml', YAML.replace('    nanosec: 250000000', '    nanosec: 2500000000'), 15,
     'nanosec an integer in [0, 1e9)'),
    ('a.yaml', YAML.replace('  time_from_start: 3\n', ''), 18, 'point 1: no time_from_start'),
    ('a.yaml', YAML.replace('- joint1', '- joint3'), 7, "joint 'joint3' is not a controller"),
    ('a.yaml', YAML.replace('[0.9, 1.2]', '[0.9, 2.5]'), 18,
     "point 1, joint 'joint1': position 2.5 above the upper limit 2.0"),
    ('a.yaml', YAML.replace('[0.9, 1.2]', '[0.9, .nan]'), 18, 'is not finite'),
    ('a.yaml', YAML.replace('  velocities: [0.0, 0.0]', '  velocities: [0.0, 0.5]'), 18,
     'is not zero'),
    ('a.yaml', YAML.replace('time_from_start: 3', 'time_from_start: 1'), 18,
     'not after point 0'),
    ('a.yaml', 'joint_names: [joint1, joint2]\npoints: [\n', 3, 'not YAML'),
    ('a.yaml', '- just\n- a list\n', 0, 'one mapping'),
    ('a.csv', CSV.replace('3,1.2', '3,x'), 5, "joint1: 'x' is not a number"),
    ('a.csv', CSV.replace('3,1.2,0.9,0,0', '3,1.2,0.9,0'), 5, '4 cells, the header has 5'),
    ('a.csv', CSV.replace(',joint2/velocity', ''), 2,
     'velocity columns for some joints only (none for joint2)'),
    ('a.csv', CSV.replace('time_from_start,', 'time,'), 2, 'first column must be'),
    ('a.csv', CSV.replace('joint2/position', 'joint1/position'), 2, 'appears twice'),
    ('a.csv', CSV.replace('3,1.2,0.9', '3,1.2,nan'), 5, "joint 'joint2': positions nan"),
    ('a.csv', CSV.replace('3,1.2', '1.0,1.2'), 5, 'not after point 0'),
    ('a.csv', '# only a comment\n', 0, 'no header line'),
    ('a.txt', CSV, 0, 'ends in .yaml, .yml or .csv'),
])
def test_each_error_names_the_file_and_the_line(tmp_path, name, text, line, words):
    path = write(tmp_path, name, text)
    with pytest.raises(TrajectoryFileError) as caught:
        load_trajectory(path, RULES)
    error = caught.value
    assert error.line == line and words in str(error), str(error)
    assert str(error).startswith(f'{path}:{line}: ' if line else f'{path}: ')
    assert '\n' not in str(error)


def test_a_missing_or_too_big_file_is_refused(tmp_path, monkeypatch):
    with pytest.raises(TrajectoryFileError, match='cannot read it') as caught:
        read_trajectory_file(tmp_path / 'missing.csv')
    assert caught.value.kind == 'file_unreadable'
    path = write(tmp_path, 'a.csv', CSV)
    monkeypatch.setattr(trajectory_files, 'MAX_FILE_BYTES', {'csv': 10, 'yaml': 10})
    with pytest.raises(TrajectoryFileError, match='more than the 10') as caught:
        read_trajectory_file(path)
    assert caught.value.kind == 'file_too_big'
    with pytest.raises(TrajectoryFileError, match='a CSV file may be bigger'):
        read_trajectory_file(write(tmp_path, 'a.yaml', YAML))


def test_yaml_numbers_without_a_dot_are_numbers(tmp_path):
    text = YAML.replace('[0.8, 1.0]', '[8e-1, 1E0]').replace('time_from_start: 3',
                                                             'time_from_start: 3e0')
    _, valid = load_trajectory(write(tmp_path, 'a.yaml', text), RULES)
    assert valid.positions[0].tolist() == [1.0, 0.8] and valid.duration == 3.0


def test_too_many_rows_are_refused_at_the_first_row_too_many(tmp_path, monkeypatch):
    monkeypatch.setattr(trajectory_files, 'MAX_TRAJECTORY_POINTS', 2)
    path = write(tmp_path, 'a.csv', CSV + '4,1.3,1.0,0,0\n')
    with pytest.raises(TrajectoryFileError) as caught:
        read_trajectory_file(path)
    assert (caught.value.kind, caught.value.line) == ('too_many_points', 6)


def test_accelerations_in_csv_and_bare_seconds_in_yaml(tmp_path):
    text = ('time_from_start,joint1,joint2,joint1/velocity,joint2/velocity,'
            'joint1/acceleration,joint2/acceleration\n0.5,0,0,1,1,0,0\n1.5,1,1,0,0,0,0\n')
    _, valid = load_trajectory(write(tmp_path, 'q.csv', text), RULES)
    assert valid.has_accelerations.all() and valid.accelerations.tolist() == [[0, 0], [0, 0]]
    text = 'joint_names: [joint1, joint2]\npoints:\n- {positions: [0, 0], time_from_start: 0.5}\n'
    loaded, valid = load_trajectory(write(tmp_path, 'p.yml', text), RULES)
    assert valid.time_from_start.tolist() == [0.5] and loaded.point_lines == (3,)
