"""dsmc_analyze's visual outputs: the viewer bag, the animation and report.html, on by default."""
from __future__ import annotations

from pathlib import Path

from dsmc_ros import bag
from dsmc_ros.bag.viewer import string_cdr
from dsmc_ros.cli.analyze import main as analyze_main
from dsmc_ros.core.kinematics import add_stick_visuals
from dsmc_ros.core.urdf import read_urdf
from harness.bags import state_cdr, write_run_bag
from harness.cdr import JOINT_STATE
from harness.mcap_read import read_mcap
from harness.paths import PAPER, PAPER_ARM_URDF
import pytest


def analyze(bag_path: Path, output: Path, *options: str) -> int:
    return analyze_main([str(bag_path), '--output', str(output), '--params', str(PAPER),
                         *options])


def test_dsmc_analyze_writes_the_viewer_bag_the_animation_and_the_report(tmp_path, capsys):
    write_run_bag(tmp_path / 'bag', 'mcap', samples=600)
    output = tmp_path / 'analysis'
    assert analyze(tmp_path / 'bag', output) == 0
    out = capsys.readouterr().out
    assert 'wrote viewer_bag/ (4 /tf messages' in out
    assert 'animation.gif (2 frames' in out and out.rstrip().endswith('report.html')
    messages, _ = read_mcap(output / 'viewer_bag')
    assert len(messages['/tf']) == 4 and len(messages['/robot_description']) == 1
    report = (output / 'report.html').read_text()
    for name in ('figure2.png', 'animation.gif'):
        assert f'src="{name}"' in report
    assert 'lockstep through ROS, recorded in' in report
    # the analysis' warnings (here: no run key) are at the top of the page
    assert 'the bag cannot be authenticated' in report.split('<h2>The run</h2>')[0]
    # a second analysis into the same folder replaces the viewer bag; it names the recorder's
    (tmp_path / 'bag_viewer').mkdir()
    (tmp_path / 'bag_viewer' / 'metadata.yaml').write_text('')
    assert analyze(tmp_path / 'bag', output) == 0
    assert len(read_mcap(output / 'viewer_bag')[0]['/tf']) == 4
    assert f"the recorder's viewer bag is {tmp_path / 'bag_viewer'}" in capsys.readouterr().out


def test_dsmc_analyze_draws_the_arm_of_the_bags_robot_description(tmp_path):
    # joint_states as write_run_bag writes them, and the plant's /robot_description
    urdf = PAPER_ARM_URDF.read_text()
    described = tmp_path / 'described'
    writer = bag.BagWriter(described, 'mcap')
    writer.open()
    topic = writer.add_topic('/robot_description', 'std_msgs/msg/String')
    writer.write(topic, 10**18 - 1, string_cdr(urdf))
    states = writer.add_topic('/joint_states', JOINT_STATE)
    for k in range(300):
        writer.write(states, 10**18 + 2 * k, state_cdr(k))
    writer.close()
    output = tmp_path / 'analysis'
    assert analyze(described, output) == 0
    messages, _ = read_mcap(output / 'viewer_bag')
    description = messages['/robot_description'][0][1].data
    assert description == add_stick_visuals(read_urdf(urdf))
    assert 'robot name="paper_arm"' in description


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_dsmc_analyze_writes_only_what_is_asked(tmp_path, storage):
    write_run_bag(tmp_path / 'bag', storage, samples=300)
    output = tmp_path / 'analysis'
    assert analyze(tmp_path / 'bag', output, '--no-animation', '--no-viewer-bag',
                   '--no-report') == 0
    written = sorted(p.name for p in output.iterdir())
    assert written == ['figure2.png', 'metrics.json', 'trajectory.csv']
