"""Damaged, renamed and copied bags: dsmc_analyze and dsmc_repair answer each in one line.

The fuzz test damages the storage file of a small recorded-like bag (joint_states and
commands, several MCAP chunks) in three ways, truncations, byte flips and random bytes (in
SQLite 3 also random message blobs), and runs dsmc_analyze and dsmc_repair on every case:
each returns one of its documented exit codes (docs/exit-codes.md) and says why in exactly one
line, never with a traceback; what dsmc_repair repairs, dsmc_analyze reads or refuses in one
line.
"""
from __future__ import annotations

import os
from pathlib import Path
import random
import shutil
import sqlite3

from dsmc_ros import bag
from dsmc_ros.cli.analyze import main as analyze_main
from dsmc_ros.cli.repair import main as repair_main
from harness.bags import FLUSH_EVERY, SAMPLES, state_cdr, storage_file, write_run_bag
from harness.processes import fail_if_blocked
import pytest

STORAGES = ('mcap', 'sqlite3')
ANALYZE_CODES = {0, 2, 3}  # done; cannot be read or no run; not closed (docs/exit-codes.md)
REPAIR_CODES = {0, 2}  # repaired (or complete); no repairable bag
SEED = 12


@pytest.fixture
def no_figures(monkeypatch: pytest.MonkeyPatch) -> None:
    """Skip drawing figure2.png (0.3 s each): the fuzz is about reading, not plotting."""
    from dsmc_ros.results import outputs
    monkeypatch.setattr(outputs, 'plot_figure2', lambda trajectory, path, **_: path.touch())


def damaged_variants(data: bytes, rng: random.Random) -> list[tuple[str, bytes]]:
    """Return (name, bytes) of damaged copies of a storage file."""
    size = len(data)
    variants = [(f'truncated at {cut}', data[:cut]) for cut in (
        0, 1, 7, 8, 30, 200, size // 4, size // 2, 3 * size // 4, size - 40, size - 9, size - 1)]
    for _ in range(20):
        position = rng.randrange(size)
        flipped = bytearray(data)
        flipped[position] ^= 0xFF
        variants.append((f'byte {position} flipped', bytes(flipped)))
    for _ in range(8):
        position, length = rng.randrange(size), rng.randrange(1, 200)
        scrambled = bytearray(data)
        end = min(position + length, size)
        scrambled[position:end] = rng.randbytes(end - position)
        variants.append((f'{length} random bytes at {position}', bytes(scrambled)))
    variants.append(('all random', rng.randbytes(size)))
    return variants


def one_error_line(err: str, prog: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    errors = [line for line in lines if line.startswith(f'{prog}: error: ')]
    assert len(errors) == 1, err
    assert 'Traceback' not in err
    return errors[0]


def check_case(case: Path, root: Path, capsys: pytest.CaptureFixture[str]) -> tuple[int, int]:
    """Analyze and repair (elsewhere and in place) one damaged bag; return both exit codes."""
    code = analyze_main([str(case), '--output', str(root / 'analysis'), '--sample-time', '1e-4'])
    err = capsys.readouterr().err
    assert code in ANALYZE_CODES, (case, code, err)
    if code:
        one_error_line(err, 'dsmc_analyze')
    repaired = root / 'repaired'
    repair_code = repair_main([str(case), '--output', str(repaired)])
    out, err = capsys.readouterr()
    assert repair_code in REPAIR_CODES, (case, repair_code, err)
    if repair_code:
        one_error_line(err, 'dsmc_repair')
        assert not repaired.exists()  # nothing half-written left
    else:
        assert len(out.splitlines()) == 1 and out.startswith('dsmc_repair: '), out
        after = analyze_main([str(repaired), '--output', str(root / 'analysis2'),
                              '--sample-time', '1e-4'])
        err = capsys.readouterr().err
        assert after in {0, 2}, (case, after, err)  # a repaired bag is closed
        if after:
            one_error_line(err, 'dsmc_analyze')
    in_place = root / 'in_place'
    shutil.copytree(case, in_place)
    in_place_code = repair_main([str(in_place)])
    out, err = capsys.readouterr()
    assert in_place_code == repair_code, (case, err)
    if in_place_code:
        one_error_line(err, 'dsmc_repair')
    return code, repair_code


@pytest.mark.parametrize('storage', STORAGES)
def test_damaged_bags_give_one_line_and_a_documented_exit_code(
        tmp_path: Path, storage: str, capsys: pytest.CaptureFixture[str],
        no_figures: None) -> None:
    good = tmp_path / 'good'
    write_run_bag(good, storage)
    original = storage_file(good)
    rng = random.Random(f'{SEED} {storage}')
    cases = damaged_variants(original.read_bytes(), rng)
    if storage == 'sqlite3':
        for every in (7, 2, 1):
            cases.append((f'random blob in every message {every}', b''))
    outcomes = []
    for index, (name, data) in enumerate(cases):
        root = tmp_path / f'case{index}'
        case = root / 'bag'
        shutil.copytree(good, case)
        if name.startswith('random blob'):
            every = int(name.rsplit(' ', 1)[1])
            with sqlite3.connect(case / original.name) as connection:
                for row_id, length in connection.execute(
                        'SELECT id, length(data) FROM messages').fetchall():
                    if row_id % every == 0:
                        connection.execute('UPDATE messages SET data = ? WHERE id = ?',
                                           (rng.randbytes(length), row_id))
        else:
            (case / original.name).write_bytes(data)
        outcomes.append((name, *check_case(case, root, capsys)))
    assert len(outcomes) == (41 if storage == 'mcap' else 44)
    # Not every flip is harmful (a byte of a float), but most inputs are refused or repaired.
    assert sum(1 for _, code, _ in outcomes if code) >= len(outcomes) // 4


@pytest.mark.parametrize('storage', STORAGES)
@pytest.mark.parametrize('how', ['renamed', 'copied'])
def test_repair_works_on_a_renamed_or_copied_bag_folder(
        tmp_path: Path, storage: str, how: str, capsys: pytest.CaptureFixture[str]) -> None:
    original = tmp_path / 'bag'
    write_run_bag(original, storage, close=False)
    old_file = storage_file(original)
    moved = tmp_path / 'elsewhere' / 'run_17_bag'
    moved.parent.mkdir()
    (shutil.move if how == 'renamed' else shutil.copytree)(original, moved)
    assert storage_file(moved).name == old_file.name  # still named after the old folder
    with pytest.raises(bag.IncompleteBagError):
        bag.read_raw(moved)

    assert repair_main([str(moved)]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f'dsmc_repair: repaired {moved} ({storage}): {2 * SAMPLES} messages '
                          'on 2 topics readable')
    raw = bag.read_raw(moved)
    assert [data for _, data in raw['/joint_states']] == [state_cdr(k) for k in range(SAMPLES)]
    assert sorted(p.name for p in moved.iterdir()) == sorted([old_file.name, 'metadata.yaml'])
    # Repaired into another folder: named after it, the source left as it was.
    before = {p.name: p.read_bytes() for p in moved.iterdir()}
    assert repair_main([str(moved), '--output', str(tmp_path / 'copy')]) == 0
    assert sorted(p.name for p in (tmp_path / 'copy').iterdir()) == sorted(
        [f'copy{old_file.suffix}', 'metadata.yaml'])
    assert bag.read_raw(tmp_path / 'copy') == raw
    assert {p.name: p.read_bytes() for p in moved.iterdir()} == before
    assert repair_main([str(moved)]) == 0
    assert 'is complete' in capsys.readouterr().out


def test_repair_refuses_what_it_cannot_use_in_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    write_run_bag(tmp_path / 'bag', 'mcap', close=False)
    (tmp_path / 'taken').mkdir()
    (tmp_path / 'notes.txt').write_text('no bag')
    for argv, reason in (
            ([str(tmp_path / 'missing')], 'missing does not exist'),
            ([str(tmp_path / 'notes.txt')], 'is neither a bag directory nor'),
            ([str(tmp_path / 'bag'), '--output', str(tmp_path / 'taken')],
             'taken exists already; the repaired bag goes into a new folder'),
            ([str(tmp_path / 'bag' / 'bag.mcap')], 'is a storage file: repair its bag folder'),
            ([str(tmp_path / 'bag'), '--output', str(tmp_path / 'no' / 'such')],
             'is not a folder')):
        assert repair_main(argv) == 2
        assert reason in one_error_line(capsys.readouterr().err, 'dsmc_repair')
    # The storage file alone can be repaired into a new folder.
    assert repair_main([str(tmp_path / 'bag' / 'bag.mcap'), '--output',
                        str(tmp_path / 'from_file')]) == 0
    assert sum(bag.message_counts(tmp_path / 'from_file').values()) == 2 * SAMPLES


def test_repair_drops_what_does_not_decode_and_skips_unreadable_records(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / 'bag'
    write_run_bag(path, 'mcap', close=False)
    mcap = storage_file(path)
    data = bytearray(mcap.read_bytes())
    # Damage the length of the third message record of the second chunk: that chunk keeps
    # the two records before the damage, the other chunks are whole.
    chunks, offset = [], 8
    while offset + 9 <= len(data):
        if data[offset] == 0x06:
            chunks.append(offset)
        offset += 9 + int.from_bytes(data[offset + 1:offset + 9], 'little')
    assert len(chunks) == SAMPLES // FLUSH_EVERY
    second = chunks[1]
    compression = int.from_bytes(data[second + 37:second + 41], 'little')
    record = second + 9 + 8 + 8 + 8 + 4 + 4 + compression + 8  # the first inner record
    for _ in range(2):
        assert data[record] == 0x05
        record += 9 + int.from_bytes(data[record + 1:record + 9], 'little')
    data[record + 1:record + 9] = (2**40).to_bytes(8, 'little')
    mcap.write_bytes(bytes(data))
    report = bag.repair(path)
    assert report.records_skipped == 1
    assert sum(report.message_counts.values()) == 2 * SAMPLES - 2 * FLUSH_EVERY + 2
    assert bag.message_counts(path) == report.message_counts
    # A message that does not decode is dropped; the rest of its chunk is kept.
    assert repair_main([str(path)]) == 0  # complete now
    capsys.readouterr()


def test_repair_and_analyze_refuse_fifos_and_devices_in_a_bag_at_once(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A FIFO named bag.mcap hung dsmc_repair: every file they open must be a regular file."""
    cases = []
    fifo_bag = tmp_path / 'fifo_storage'
    fifo_bag.mkdir()
    os.mkfifo(fifo_bag / 'fifo_storage.mcap')
    cases.append((fifo_bag, fifo_bag / 'fifo_storage.mcap', 'a FIFO (named pipe)'))
    for name in ('metadata.yaml', 'metadata.yaml.tmp'):  # read by rosbags / written by repair
        folder = tmp_path / name.replace('.', '_')
        write_run_bag(folder, 'mcap', close=False)
        os.mkfifo(folder / name)
        cases.append((folder, folder / name, 'a FIFO (named pipe)'))
    sqlite = tmp_path / 'sqlite_bag'
    write_run_bag(sqlite, 'sqlite3', close=False)
    os.mkfifo(storage_file(sqlite).with_name(storage_file(sqlite).name + '-wal'))
    cases.append((sqlite, storage_file(sqlite).with_name(storage_file(sqlite).name + '-wal'),
                  'a FIFO (named pipe)'))
    folder_named_mcap = tmp_path / 'folder_storage'
    (folder_named_mcap / 'folder_storage.mcap').mkdir(parents=True)
    cases.append((folder_named_mcap, folder_named_mcap / 'folder_storage.mcap', 'a directory'))
    for given, culprit, kind in cases:
        for prog, run in (
                ('dsmc_repair', lambda: repair_main([str(given)])),
                ('dsmc_analyze', lambda: analyze_main([str(given), '--output',
                                                       str(tmp_path / 'out')]))):
            with fail_if_blocked():
                assert run() == 2
            line = one_error_line(capsys.readouterr().err, prog)
            assert line.endswith(f'{culprit} is {kind}, not a regular file: a bag holds regular '
                                 'files only'), line
    for given, kind in ((fifo_bag / 'fifo_storage.mcap', 'a FIFO (named pipe)'),
                        (Path('/dev/zero'), 'a character device')):
        with fail_if_blocked():
            assert repair_main([str(given), '--output', str(tmp_path / 'x')]) == 2
            assert analyze_main([str(given), '--output', str(tmp_path / 'out')]) == 2
        err = capsys.readouterr().err
        assert err.count(f'{given} is {kind}, not a bag directory or an .mcap or .db3 '
                         'file') == 2, err
    assert not (tmp_path / 'out').exists() and not (tmp_path / 'x').exists()
