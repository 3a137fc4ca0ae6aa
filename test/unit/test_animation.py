"""The animation of a run: the arm from its forward kinematics, the ghost, the strip that fills.

Looked at in its pixels: the arm's dark line and the grey ghost are in the arm's panel, the
error strip gains coloured pixels frame by frame, the frames change as the arm moves, and the
same run gives the same bytes twice.
"""
import math
import sys

from dsmc_ros.cli import visual
from dsmc_ros.cli.sim import main as sim_main
from dsmc_ros.core.kinematics import Kinematics
from dsmc_ros.results import animation
from dsmc_ros.results.animation import (
    _choose_view, AnimationError, AnimationSettings, frame_rows, write_animation)
from harness.paths import PAPER
from harness.runs import paper_run, ur5_model, ur5_run
import numpy as np
from PIL import Image
import pytest

BLUE = np.array((31, 119, 180))  # tab:blue, joint 1's trace in the strip


def frames_of(path):
    image = Image.open(path)
    frames = []
    for index in range(image.n_frames):
        image.seek(index)
        frames.append(np.asarray(image.convert('RGB')).astype(int))
    return image, frames


def near(pixels, colour, tolerance=40):
    return int((np.abs(pixels - colour).sum(axis=-1) < tolerance).sum())


@pytest.fixture(scope='module')
def paper():
    trajectory, plant = paper_run(duration=1.0, change_time=0.5)
    return trajectory, Kinematics.of(plant.model)


def test_the_animation_is_the_same_bytes_twice(tmp_path, paper):
    trajectory, kinematics = paper
    first = write_animation(trajectory, kinematics, tmp_path / 'a.gif', title='run')
    second = write_animation(trajectory, kinematics, tmp_path / 'b.gif', title='run')
    assert (tmp_path / 'a.gif').read_bytes() == (tmp_path / 'b.gif').read_bytes()
    assert first.size_bytes == second.size_bytes > 10_000
    other = write_animation(trajectory, kinematics, tmp_path / 'c.gif', title='another run')
    assert (tmp_path / 'c.gif').read_bytes() != (tmp_path / 'a.gif').read_bytes()
    assert other.frames == first.frames


def test_the_arm_moves_the_ghost_follows_and_the_strip_fills(tmp_path, paper):
    trajectory, kinematics = paper
    done = []
    result = write_animation(trajectory, kinematics, tmp_path / 'run.gif',
                             progress=lambda i, n: done.append((i, n)))
    image, frames = frames_of(tmp_path / 'run.gif')
    # 1 s at 2 s per simulated second, 80 ms per frame: 26 frames, looping
    assert result.frames == len(frames) == 26 and done[-1] == (26, 26) and len(done) == 26
    assert image.info['duration'] == 80 and image.info['loop'] == 0
    assert image.size == (512, 512)
    height = image.size[1]
    arm, strip = slice(0, int(0.62 * height)), slice(int(0.78 * height), height)
    blue = [near(frame[strip], BLUE) for frame in frames]
    assert blue[0] < 30 < blue[-1] and all(b <= a + 2 for b, a in zip(blue, blue[1:]))
    for frame in frames:
        assert near(frame[arm], (38, 38, 38), 30) > 300  # the arm: a dark line
        assert near(frame[arm], (189, 189, 189), 40) > 100  # the ghost: light grey
    moved = [np.abs(frames[i][arm] - frames[i + 1][arm]).sum() for i in range(len(frames) - 1)]
    assert min(moved) > 0


def test_frames_are_bounded_and_keep_the_pace():
    settings = AnimationSettings()
    rows, played = frame_rows(np.arange(120_000) * 1e-4, settings)
    assert len(rows) == 300 and rows[0] == 0 and rows[-1] == 119_999
    assert played == pytest.approx(299 * 0.08 / 11.9999)  # a long run plays faster
    rows, played = frame_rows(np.arange(1_000) * 1e-3, settings)
    assert len(rows) == 26 and played == pytest.approx(2.0, rel=0.02)
    assert np.all(np.diff(rows) > 0)
    with pytest.raises(ValueError, match='multiple of 10'):
        AnimationSettings(frame_interval_ms=85)
    with pytest.raises(AnimationError, match='no samples'):
        frame_rows(np.array([]), settings)


def test_the_papers_arm_is_drawn_in_its_plane_and_the_ur5_in_3d(tmp_path):
    trajectory, plant = paper_run(duration=0.2, change_time=0.1)
    points = np.array([list(Kinematics.of(plant.model).points(q).values())
                       for q in trajectory.q[::100]])
    view = _choose_view(points)
    assert view.planar and (view.horizontal, view.vertical, view.flip) == (0, 2, True)
    robot = ur5_model()
    trajectory, plant = ur5_run(robot, duration=0.4, change_time=0.2)
    kinematics = Kinematics.of(robot)
    points = np.array([list(kinematics.points(q).values()) for q in trajectory.q[::50]])
    assert not _choose_view(points).planar
    result = write_animation(trajectory, kinematics, tmp_path / 'ur5.gif')
    _, frames = frames_of(tmp_path / 'ur5.gif')
    assert result.frames == len(frames) == 11
    assert np.abs(frames[0] - frames[-1]).sum() > 0


def test_a_missing_package_or_joint_is_one_line(monkeypatch, paper, tmp_path):
    trajectory, kinematics = paper
    monkeypatch.setitem(sys.modules, 'PIL', None)
    with pytest.raises(AnimationError, match='needs Pillow') as error:
        animation._pillow()
    assert '\n' not in str(error.value)
    monkeypatch.undo()
    robot = ur5_model()
    with pytest.raises(AnimationError, match="no joint 'shoulder_pan_joint'"):
        write_animation(trajectory, Kinematics.of(robot), tmp_path / 'x.gif')


def test_dsmc_sim_writes_the_animation_and_the_report_when_asked(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(visual, 'PROGRESS_AFTER', 0.0)
    output = tmp_path / 'run'
    assert sim_main(['--params', str(PAPER), '--output', str(output), '--duration', '0.5',
                     '--animation']) == 0
    captured = capsys.readouterr()
    assert 'animation: 13/13 frames (100 %)' in captured.err
    assert '\r' not in captured.err  # not a terminal (a log): whole lines
    assert 'wrote animation.gif (13 frames' in captured.out and 'report.html' in captured.out
    assert (output / 'animation.gif').stat().st_size > 10_000
    report = (output / 'report.html').read_text()
    assert 'src="animation.gif"' in report and 'src="figure2.png"' in report
    quiet = tmp_path / 'quiet'
    assert sim_main(['--params', str(PAPER), '--output', str(quiet), '--duration', '0.2',
                     '--no-report', '--quiet']) == 0
    assert not (quiet / 'report.html').exists() and not (quiet / 'animation.gif').exists()
    assert math.isfinite((quiet / 'trajectory.csv').stat().st_size)


def test_dsmc_sim_without_pillow_writes_the_rest_and_exits_1(tmp_path, capsys, monkeypatch):
    real = animation._pillow

    def without_pillow():  # matplotlib needs Pillow too: take it away from the animation only
        with monkeypatch.context() as patch:
            patch.setitem(sys.modules, 'PIL', None)
            return real()

    monkeypatch.setattr(animation, '_pillow', without_pillow)
    output = tmp_path / 'run'
    assert sim_main(['--params', str(PAPER), '--output', str(output), '--duration', '0.2',
                     '--animation', '--quiet']) == 1
    error = capsys.readouterr().err.strip().splitlines()
    assert error[-1].startswith('dsmc_sim: error: the animation needs Pillow, which cannot be '
                                'imported')
    assert (output / 'metrics.json').is_file() and (output / 'report.html').is_file()
    assert not (output / 'animation.gif').exists()


def test_a_diverged_run_is_animated_until_it_diverges_and_its_report_warns(tmp_path):
    text = PAPER.read_text()  # gains far too large for Ts = 10 ms (test_exit_codes)
    for old, new in (('eta_eq: 27.5 ', 'eta_eq: 900000.0 '), ('epsilon: 0.03 ', 'epsilon: 1e-4 '),
                     ('torque_limit: 150.0 ', 'torque_limit: 1e6 '),
                     ('torque_limit: 200.0 ', 'torque_limit: 1e6 ')):
        text = text.replace(old, new, 1)
    params = tmp_path / 'unstable.yaml'
    params.write_text(text.replace('sample_time: 0.0001 ', 'sample_time: 0.01 '))
    output = tmp_path / 'out'
    assert sim_main(['--params', str(params), '--output', str(output), '--duration', '2',
                     '--quiet', '--animation']) == 3
    _, frames = frames_of(output / 'animation.gif')
    assert len(frames) == 51  # 1.99 s at 2 s per simulated second, 80 ms per frame
    report = (output / 'report.html').read_text()
    assert 'The state diverged (not finite)' in report and 'class="warnings"' in report
