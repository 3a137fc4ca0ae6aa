"""dsmc_ros.interface: the plant's status lines as bringup reads them, escaping, file kinds."""
import os

from dsmc_ros import interface
from dsmc_ros.cli import bringup
import pytest


def test_parse_progress_line_of_the_plant() -> None:
    progress = interface.parse_progress_line(
        'dsmc_plant: progress t=1.2345/12.0000 s samples_per_s=3100.5')
    assert progress == interface.Progress(1.2345, 12.0, 3100.5)
    assert progress.fraction == pytest.approx(1.2345 / 12.0)
    assert bringup.format_progress(progress) == 't = 1.23 / 12.00 s (10 %), 3100 samples/s'
    assert interface.parse_progress_line('dsmc_plant: started') is None
    assert interface.parse_progress_line('dsmc_plant: progress t=x/12 s samples_per_s=1') is None


def test_parse_done_line_of_the_plant() -> None:
    assert interface.parse_done_line(
        'dsmc_plant: done exit=0 samples=2000 wall_s=0.812 overruns=0') == \
        interface.PlantDone(0, 2000, 0.812)
    assert interface.parse_done_line('dsmc_plant: progress t=1/2 s samples_per_s=3') is None


def test_escape_text_shows_control_and_format_characters_as_escapes() -> None:
    assert interface.escape_text('plain µs – text, a\\b') == 'plain µs – text, a\\b'
    assert interface.escape_text('\x1b]0;owned\x07\x1b[2J\r\n\t\x00\x7f\x9b') == (
        '\\x1b]0;owned\\x07\\x1b[2J\\r\\n\\t\\x00\\x7f\\x9b')
    assert interface.escape_text('abc\u202edcba\u2028\u200b\udcff') == (
        'abc\\u202edcba\\u2028\\u200b\\udcff')  # bidi override, separator, zero width, surrogate
    assert interface.escape_text(interface.escape_text('\x1b')) == '\\x1b'  # idempotent
    assert interface.control_characters('a\nb\x1bc\n') == '\\n, \\x1b'
    assert interface.control_characters('runs/paper') == ''
    assert interface.format_error_line('dsmc_plant', 'host \x1b[31mx') == (
        'dsmc_plant: error host \\x1b[31mx')


def test_not_a_regular_file_names_what_a_path_is(tmp_path) -> None:
    fifo = tmp_path / 'fifo'
    os.mkfifo(fifo)
    (tmp_path / 'file').write_text('x')
    assert interface.not_a_regular_file(tmp_path / 'file') is None
    assert interface.not_a_regular_file(fifo) == 'it is a FIFO (named pipe), not a regular file'
    assert interface.not_a_regular_file('/dev/zero') == (
        'it is a character device, not a regular file')
    assert interface.not_a_regular_file(tmp_path) == 'it is a directory, not a regular file'
    assert interface.not_a_regular_file(tmp_path / 'none') == 'it does not exist'


def test_the_recorded_line_carries_the_unauthenticated_count_and_old_lines_still_parse() -> None:
    line = interface.format_recorded_line('/joint_states', 3201, 3001, 200)
    assert line == ('dsmc_recorder: recorded /joint_states messages=3201 stamps=3001 '
                    'unauthenticated=200')
    assert interface.parse_recorded_line(line) == interface.RecordedTopic(
        '/joint_states', 3201, 3001, 200)
    line = interface.format_recorded_line('/diagnostics', 12, None, 1)
    assert line == 'dsmc_recorder: recorded /diagnostics messages=12 unauthenticated=1'
    assert interface.parse_recorded_line(line) == interface.RecordedTopic(
        '/diagnostics', 12, None, 1)
    # without a key (and from an older recorder) the field is absent
    for line, stamps in (('dsmc_recorder: recorded /clock messages=5 stamps=5', 5),
                         ('dsmc_recorder: recorded /parameter_events messages=9', None)):
        assert interface.format_recorded_line(*line.split()[2:3], int(
            line.split('messages=')[1].split()[0]), stamps) == line
        parsed = interface.parse_recorded_line(line)
        assert parsed.stamps == stamps and parsed.unauthenticated is None
