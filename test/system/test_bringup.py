"""dsmc_bringup with the real nodes, as a user runs it."""
from pathlib import Path
import signal
import subprocess
import sys

from harness.mcap_read import read_mcap
from harness.processes import node_env


def test_bringup_paper_short(tmp_path: Path, ros_env: dict[str, str],
                             fresh_domain_id: int) -> None:
    """The paper scenario for 0.2 s with the real nodes: exit 0, a bag, the analysis."""
    env = node_env(ros_env)
    command = [sys.executable, '-m', 'dsmc_ros.cli.bringup', '--duration', '0.2',
               '--domain-id', str(fresh_domain_id), '--output', 'tmp']
    process = subprocess.Popen(command, cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
    try:
        output, _ = process.communicate(timeout=180)
    finally:
        if process.poll() is None:
            process.send_signal(signal.SIGTERM)  # bringup stops its children
            try:
                process.communicate(timeout=30)
            except subprocess.TimeoutExpired:
                process.kill()
                process.communicate()
    assert process.returncode == 0, output
    bag = tmp_path / 'tmp' / 'bag'
    assert bag.is_dir(), output
    assert (bag / 'metadata.yaml').is_file(), output
    assert '[bringup] summary:' in output
    assert 'plant       exited 0' in output
    assert (tmp_path / 'tmp' / 'analysis' / 'metrics.json').is_file(), output
    # the recorder's viewer bag beside the bag, and where to look at the end of the summary
    messages, _ = read_mcap(tmp_path / 'tmp' / 'bag_viewer')
    assert len(messages['/tf']) == 11 and len(messages['/robot_description']) == 1  # 50 Hz
    assert len(messages['/dsmc_viewer/tracking']) == 10  # the last state has no next one
    summary = output.split('[bringup] summary:')[1].splitlines()
    analysis = tmp_path / 'tmp' / 'analysis'
    assert summary[-3:] == [
        f'[bringup]   viewer bag  {tmp_path / "tmp" / "bag_viewer"} (Foxglove, RViz: '
        'docs/visualisation.md)',
        f'[bringup]   report      {analysis / "report.html"}',
        f'[bringup]   animation   {analysis / "animation.gif"}'], output
