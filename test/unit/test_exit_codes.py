"""Exit codes of docs/exit-codes.md that no other test shows (no ROS)."""
from __future__ import annotations

from pathlib import Path

from dsmc_ros.cli.analyze import main as analyze_main
from dsmc_ros.cli.repair import main as repair_main
from dsmc_ros.cli.sim import main as sim_main
from harness.bags import write_run_bag
from harness.paths import PAPER
import pytest


def one_error(err: str, prog: str) -> str:
    lines = [line for line in err.splitlines() if line.startswith(f'{prog}: error: ')]
    assert len(lines) == 1 and 'Traceback' not in err, err
    return lines[0].removeprefix(f'{prog}: error: ')


def test_dsmc_sim_exits_3_when_the_state_diverges(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    """Gains far too large for Ts = 10 ms: the arm's state leaves the finite numbers."""
    text = PAPER.read_text()
    for old, new in (('eta_eq: 27.5 ', 'eta_eq: 900000.0 '), ('epsilon: 0.03 ', 'epsilon: 1e-4 '),
                     ('torque_limit: 150.0 ', 'torque_limit: 1e6 '),
                     ('torque_limit: 200.0 ', 'torque_limit: 1e6 ')):
        text = text.replace(old, new, 1)
    params = tmp_path / 'unstable.yaml'
    params.write_text(text.replace('sample_time: 0.0001 ', 'sample_time: 0.01 '))
    output = tmp_path / 'out'
    assert sim_main(['--params', str(params), '--output', str(output), '--duration', '2',
                     '--quiet']) == 3
    assert one_error(capsys.readouterr().err, 'dsmc_sim') == (
        'the state diverged (not finite); the files show where')
    assert (output / 'trajectory.csv').is_file()


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_dsmc_analyze_exits_3_for_a_bag_that_was_not_closed(
        tmp_path: Path, storage: str, capsys: pytest.CaptureFixture[str]) -> None:
    killed = tmp_path / 'bag'
    write_run_bag(killed, storage, close=False)
    argv = [str(killed), '--output', str(tmp_path / 'analysis'), '--sample-time', '1e-4']
    assert analyze_main(argv) == 3
    assert one_error(capsys.readouterr().err, 'dsmc_analyze').endswith(
        f'(was the recorder killed?); run dsmc_repair {killed}')
    assert repair_main([str(killed)]) == 0
    assert analyze_main(argv) == 0
