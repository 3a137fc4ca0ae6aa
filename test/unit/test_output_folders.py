"""Output folders: one that exists, one that cannot be written, a full disk (no ROS).

Every command says what went wrong in one line that names the path and the cause, and exits
with its documented code (docs/exit-codes.md): dsmc_bringup refuses an existing --output
(unless --overwrite) before it starts anything, and reports the cause a failing child printed;
the bag writer stops with `BagWriteError` on a full disk and leaves what it flushed, which
dsmc_repair recovers onto another disk. A full disk is a 2 MiB tmpfs (root only: the tests skip
otherwise), a read-only folder a read-only tmpfs (or a folder without write permission).
"""
from __future__ import annotations

import os
from pathlib import Path
import sys

from dsmc_ros import bag
from dsmc_ros.cli import bringup
from dsmc_ros.cli.analyze import main as analyze_main
from dsmc_ros.cli.repair import main as repair_main
from dsmc_ros.cli.sim import main as sim_main
from dsmc_ros.cli.study import main as study_main
from dsmc_ros.interface import escape_text
from harness.bags import write_run_bag
from harness.cdr import JOINT_STATE, joint_state_cdr
from harness.dummy_children import DUMMY
from harness.filesystems import fill, read_only_folder, tmpfs
from harness.paths import PAPER, ROOT
from harness.processes import fail_if_blocked
import pytest

FULL = 'No space left on device'
READ_ONLY = 'Read-only file system'
RECORDER_ERROR = f'dsmc_recorder: error cannot write bag /full/bag: {FULL}'


def use_dummy_nodes(monkeypatch: pytest.MonkeyPatch, recorder: str = 'serve') -> None:
    behaviours = {'recorder_node': ('recorder', recorder),
                  'controller_node': ('controller', 'serve'),
                  'plant_node': ('plant', 'finish:0.5:0')}

    def resolve(executable: str, module: str) -> tuple[list[str], bool]:
        return [sys.executable, '-c', DUMMY, *behaviours[executable]], False

    monkeypatch.setattr(bringup, 'resolve_node_command', resolve)


def error_line(err: str, prog: str) -> str:
    errors = [line for line in err.splitlines() if line.startswith(f'{prog}: error: ')]
    assert len(errors) == 1, err
    assert 'Traceback' not in err
    return errors[0].removeprefix(f'{prog}: error: ')


def test_an_existing_output_folder_is_refused_unless_overwrite(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    use_dummy_nodes(monkeypatch)
    run = tmp_path / 'run'
    (run / 'bag').mkdir(parents=True)
    (run / 'bag' / 'metadata.yaml').write_text('old')
    (run / 'bag' / 'bag.mcap').write_bytes(b'old')
    (run / 'analysis').mkdir()
    (run / 'analysis' / 'metrics.json').write_text('{}')
    (run / 'notes.txt').write_text('mine')

    assert bringup.main(['--output', str(run), '--no-analyze']) == 2
    out, err = capsys.readouterr()
    assert error_line(err, 'dsmc_bringup') == (
        f'output folder {run} exists; choose another --output, or give --overwrite to '
        'replace the bag and analysis in it')
    assert '[recorder]' not in out and (run / 'bag' / 'bag.mcap').read_bytes() == b'old'

    assert bringup.main(['--output', str(run), '--no-analyze', '--overwrite']) == 0, (
        capsys.readouterr())
    assert not (run / 'bag').exists()  # deleted (the dummy recorder writes no new one)
    assert not (run / 'analysis').exists()
    assert (run / 'notes.txt').read_text() == 'mine'  # the rest is kept


def test_overwrite_deletes_nothing_but_an_earlier_bag_and_analysis(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    use_dummy_nodes(monkeypatch)
    run = tmp_path / 'run'
    (run / 'bag').mkdir(parents=True)
    (run / 'bag' / 'thesis.tex').write_text('precious')
    assert bringup.main(['--output', str(run), '--overwrite']) == 2
    assert error_line(capsys.readouterr().err, 'dsmc_bringup') == (
        f'bag path {run / "bag"} holds more than a bag; --overwrite does not delete it')
    (run / 'bag' / 'thesis.tex').unlink()
    (run / 'analysis').mkdir()
    (run / 'analysis' / 'plan.txt').write_text('precious')
    assert bringup.main(['--output', str(run), '--overwrite']) == 2
    assert 'holds more than an analysis' in error_line(capsys.readouterr().err, 'dsmc_bringup')
    assert (run / 'analysis' / 'plan.txt').exists()


def test_read_only_folders_give_one_line_naming_the_path(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    use_dummy_nodes(monkeypatch)
    good = tmp_path / 'good'
    write_run_bag(good, 'mcap')
    killed = tmp_path / 'killed'
    write_run_bag(killed, 'mcap', close=False)
    with read_only_folder(tmp_path / 'ro') as read_only:
        cause = READ_ONLY if os.geteuid() == 0 else 'Permission denied'
        out = read_only / 'out'
        assert sim_main(['--params', str(PAPER), '--output', str(out), '--quiet']) == 1
        assert error_line(capsys.readouterr().err, 'dsmc_sim') == (
            f'cannot write to {out}: {cause}')
        assert analyze_main([str(good), '--output', str(out), '--sample-time', '1e-4']) == 1
        assert error_line(capsys.readouterr().err, 'dsmc_analyze') == (
            f'cannot write to {out}: {cause}')
        assert bringup.main(['--output', str(out)]) == 1
        assert error_line(capsys.readouterr().err, 'dsmc_bringup') == (
            f'cannot write to {out}: {cause}')
        assert bringup.main(['--output', str(tmp_path / 'run'), '--bag',
                             str(read_only / 'bag')]) == 1
        assert error_line(capsys.readouterr().err, 'dsmc_bringup') == (
            f'cannot write to {read_only}: {cause}')
        assert repair_main([str(killed), '--output', str(out)]) == 1
        line = error_line(capsys.readouterr().err, 'dsmc_repair')
        assert line.startswith(f'cannot write the repaired bag {out}: ') and cause in line
        with pytest.raises(bag.BagWriteError, match=f'cannot create bag {out}: .*{cause}'):
            bag.BagWriter(out).open()


def test_a_full_disk_gives_one_line_and_the_bag_is_recovered_onto_another(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with tmpfs(tmp_path / 'full', size='2m') as full:
        recording = full / 'bag'
        writer = bag.BagWriter(recording, 'mcap')
        writer.open()
        states = writer.add_topic('/joint_states', JOINT_STATE)
        flushed = 0
        with pytest.raises(bag.BagWriteError) as stopped:
            for k in range(10**6):
                writer.write(states, 10**9 + k, joint_state_cdr(k))
                if k % 500 == 499:
                    writer.flush()
                    flushed = k + 1
        assert str(stopped.value) == f'cannot write bag {recording}: {FULL}'
        with pytest.raises(bag.BagWriteError) as closing:
            writer.close()  # releases the files, does not pretend the bag is complete
        assert str(closing.value) == (
            f'cannot write bag {recording}: {FULL}; the bag is incomplete: dsmc_repair '
            f'{recording} --output DIR recovers what was flushed (on another disk if this one '
            'is full)')
        assert not (recording / 'metadata.yaml').exists()

        assert repair_main([str(recording)]) == 1  # in place: no room for the new file
        assert error_line(capsys.readouterr().err, 'dsmc_repair') == (
            f'cannot write the repaired bag {recording}: {FULL}; repair it onto another disk: '
            f'dsmc_repair {recording} --output DIR')
        assert sorted(p.name for p in recording.iterdir()) == ['bag.mcap']  # unchanged
        elsewhere = tmp_path / 'repaired'
        assert repair_main([str(recording), '--output', str(elsewhere)]) == 0
        capsys.readouterr()
        assert bag.message_counts(elsewhere)['/joint_states'] >= flushed > 0

        fill(full)
        out = full / 'out'
        assert sim_main(['--params', str(PAPER), '--output', str(out), '--quiet']) == 1
        assert error_line(capsys.readouterr().err, 'dsmc_sim') == (
            f'cannot write to {out}: {FULL}')
        good = tmp_path / 'good'
        write_run_bag(good, 'sqlite3')
        assert analyze_main([str(good), '--output', str(out), '--sample-time', '1e-4']) == 1
        assert error_line(capsys.readouterr().err, 'dsmc_analyze') == (
            f'cannot write to {out}: {FULL}')
        assert bringup.main(['--output', str(full / 'run')]) == 1
        assert error_line(capsys.readouterr().err, 'dsmc_bringup') == (
            f'cannot write to {full / "run"}: {FULL}')


def test_a_sqlite3_bag_on_a_full_disk_keeps_what_was_committed(tmp_path: Path) -> None:
    with tmpfs(tmp_path / 'full', size='2m') as full:
        recording = full / 'bag'
        writer = bag.BagWriter(recording, 'sqlite3')
        writer.open()
        states = writer.add_topic('/joint_states', JOINT_STATE)
        committed = 0
        with pytest.raises(bag.BagWriteError, match=f'cannot write bag {recording}: '
                           'database or disk is full'):
            for k in range(10**6):
                writer.write(states, 10**9 + k, joint_state_cdr(k))
                if k % 500 == 499:
                    writer.flush()
                    committed = k + 1
        with pytest.raises(bag.BagWriteError, match='the bag is incomplete'):
            writer.close()
        report = bag.repair(recording, tmp_path / 'repaired')
        assert report.message_counts == {'/joint_states': committed}
        assert bag.read_raw(tmp_path / 'repaired')['/joint_states'][-1][1] == joint_state_cdr(
            committed - 1)


def test_bringup_reports_the_cause_a_failing_child_printed(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    """The recorder prints ``dsmc_recorder: error <cause>`` and exits 1 (a full disk)."""
    use_dummy_nodes(monkeypatch, recorder=f'die:0.2:1:{RECORDER_ERROR}')
    assert bringup.main(['--output', str(tmp_path / 'run'), '--stop-timeout', '2']) == 1
    out, err = capsys.readouterr()
    assert error_line(err, 'dsmc_bringup') == (
        f'recorder exited (code 1) before the run was over: {RECORDER_ERROR}')
    assert (f'[bringup]   recorder    FAILED: exited 1 before it was stopped; last error: '
            f'{RECORDER_ERROR}') in out


def test_an_output_name_with_control_characters_is_refused_and_nothing_is_created(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    """A newline in --output wrote the bag outside it (YAML folds it in -p bag_path:='...')."""
    use_dummy_nodes(monkeypatch)
    good, killed = tmp_path / 'good', tmp_path / 'killed'
    write_run_bag(good, 'mcap')
    write_run_bag(killed, 'mcap', close=False)
    study = ROOT / 'config' / 'studies' / 'ts1ms_robustness.yaml'
    for name, shown, found in (('run\nbag', 'run\\nbag', '\\n'),
                               ('run\x1b[2J', 'run\\x1b[2J', '\\x1b'),
                               ('a\x07\tb', 'a\\x07\\tb', '\\x07, \\t'),
                               ('p\u2028q', 'p\\u2028q', '\\u2028')):
        out = tmp_path / name
        assert escape_text(str(out)) == f'{tmp_path}/{shown}'
        why = (f'{tmp_path}/{shown}: the path has control characters ({found}); choose a name '
               'without them')
        for prog, run, option in (
                ('dsmc_sim', lambda: sim_main(['--params', str(PAPER), '--output', str(out)]),
                 '--output'),
                ('dsmc_analyze', lambda: analyze_main([str(good), '--output', str(out)]),
                 '--output'),
                ('dsmc_bringup', lambda: bringup.main(['--output', str(out)]), '--output'),
                ('dsmc_bringup', lambda: bringup.main(['--output', str(tmp_path / 'run'),
                                                       '--bag', str(out)]), '--bag'),
                ('dsmc_study', lambda: study_main([str(study), '--output', str(out)]),
                 '--output'),
                ('dsmc_repair', lambda: repair_main([str(killed), '--output', str(out)]),
                 '--output')):
            assert run() == 2, prog
            out_text, err = capsys.readouterr()
            assert error_line(err, prog) == f'{option} {why}'
            assert '[recorder]' not in out_text
    assert sorted(tmp_path.iterdir()) == [good, killed]  # nothing created anywhere


def test_a_fifo_where_a_result_goes_is_refused_before_the_work(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = tmp_path / 'good'
    write_run_bag(good, 'mcap')
    out = tmp_path / 'out'
    out.mkdir()
    os.mkfifo(out / 'trajectory.csv')
    with fail_if_blocked():
        assert sim_main(['--params', str(PAPER), '--output', str(out), '--quiet']) == 1
        assert error_line(capsys.readouterr().err, 'dsmc_sim') == (
            f'cannot write to {out / "trajectory.csv"}: it is a FIFO (named pipe), not a '
            'regular file')
        assert analyze_main([str(good), '--output', str(out)]) == 1
        assert error_line(capsys.readouterr().err, 'dsmc_analyze') == (
            f'cannot write to {out / "trajectory.csv"}: it is a FIFO (named pipe), not a '
            'regular file')
