"""The run key (dsmc_ros.runkey): key files, tags, the canonical bytes, the recorder's CDR view.

No ROS: the messages are rosbags' (as the analysis decodes them); test/nodes/test_authentication
checks that rclpy's messages give the same bytes.
"""
from __future__ import annotations

import hmac
import os
from pathlib import Path
import subprocess
import sys

from dsmc_ros import runkey
from dsmc_ros.runkey.__main__ import main as runkey_main
from harness.cdr import FLOAT64_ARRAY, JOINT_STATE, joint_state, TYPESTORE
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

TYPES = TYPESTORE.types
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'
STATE = runkey.purpose('joint_states', 'plant')


def diagnostic_array(values=(('states', '3'), ('mode', 'lockstep')), level: int = 0):
    """Return a rosbags DiagnosticArray with one status of the plant."""
    status = TYPES['diagnostic_msgs/msg/DiagnosticStatus'](
        level=level, name='dsmc_plant', message='running', hardware_id='dsmc_ros',
        values=[TYPES['diagnostic_msgs/msg/KeyValue'](key=k, value=v) for k, v in values])
    return TYPES[DIAGNOSTIC_ARRAY](
        header=TYPES['std_msgs/msg/Header'](
            stamp=TYPES['builtin_interfaces/msg/Time'](sec=2, nanosec=0), frame_id=''),
        status=[status])


def effort_command(data=(1.5, -2.0)):
    """Return a rosbags Float64MultiArray with the one dimension a tag needs."""
    return TYPES[FLOAT64_ARRAY](
        layout=TYPES['std_msgs/msg/MultiArrayLayout'](
            dim=[TYPES['std_msgs/msg/MultiArrayDimension'](label='', size=2, stride=2)],
            data_offset=0),
        data=np.array(data, dtype=np.float64))


def cdr(message, typename: str, little_endian: bool = True) -> bytes:
    return bytes(TYPESTORE.serialize_cdr(message, typename, little_endian=little_endian))


# --- key files ----------------------------------------------------------------------------

def test_a_key_file_is_written_mode_0600_and_never_over_another(tmp_path: Path) -> None:
    path = tmp_path / 'run.key'
    old_umask = os.umask(0)  # the file is 0600 whatever the umask
    try:
        key = runkey.write_key_file(path)
    finally:
        os.umask(old_umask)
    assert len(key) == runkey.KEY_BYTES
    assert path.stat().st_mode & 0o777 == 0o600
    assert path.read_text() == key.hex() + '\n'
    assert runkey.read_key_file(path) == key
    with pytest.raises(runkey.KeyFileError, match='exists: refusing to overwrite it'):
        runkey.write_key_file(path)
    assert runkey.read_key_file(path) == key
    assert runkey.generate_key() != runkey.generate_key()


def test_python_m_dsmc_ros_runkey_writes_a_new_key_and_refuses_an_existing_file(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / 'deploy.key'
    assert runkey_main([str(path)]) == 0
    key = runkey.read_key_file(path)
    assert runkey_main([str(path)]) == 1
    assert 'refusing to overwrite' in capsys.readouterr().err
    assert runkey.read_key_file(path) == key
    assert runkey_main([]) == 2


def _make_fifo(path: Path) -> None:
    os.mkfifo(path, 0o600)


@pytest.mark.parametrize('case, cause', [
    ('missing', 'does not exist'),
    ('directory', 'is not a regular file'),
    ('fifo', 'is not a regular file'),
    ('group_readable', 'is open to group or others (mode 0640): chmod 600'),
    ('other_writable', 'is open to group or others (mode 0602): chmod 600'),
    ('short', 'holds no run key (64 hexadecimal digits expected)'),
    ('not_hex', 'holds no run key'),
    ('huge', 'holds no run key'),
    ('empty', 'holds no run key'),
])
def test_a_bad_key_file_is_refused_in_one_line_naming_it(tmp_path: Path, case: str,
                                                         cause: str) -> None:
    path = tmp_path / f'{case}.key'
    good = runkey.generate_key().hex()
    if case == 'directory':
        path.mkdir(mode=0o700)
    elif case == 'fifo':
        _make_fifo(path)  # opened without waiting for a writer
    elif case != 'missing':
        text = {'short': good[:-1], 'not_hex': 'zz' + good[2:], 'huge': good * 100,
                'empty': ''}.get(case, good)
        path.write_text(text)
        path.chmod({'group_readable': 0o640, 'other_writable': 0o602}.get(case, 0o600))
    with pytest.raises(runkey.KeyFileError) as error:
        runkey.read_key_file(path)
    message = str(error.value)
    assert '\n' not in message and str(path) in message and cause in message


def test_a_key_file_with_surrounding_white_space_is_read() -> None:
    key = runkey.generate_key()
    path = Path(os.environ.get('TMPDIR', '/tmp')) / f'dsmc_runkey_test_{os.getpid()}.key'
    try:
        path.write_text(f'  {key.hex().upper()}\r\n')
        path.chmod(0o400)
        assert runkey.read_key_file(path) == key
    finally:
        path.unlink()


# --- tags ---------------------------------------------------------------------------------

@settings(max_examples=200, deadline=None)
@given(key=st.binary(min_size=1, max_size=200), data=st.binary(max_size=300))
def test_the_tagger_is_hmac_sha256_truncated_to_16_bytes(key: bytes, data: bytes) -> None:
    tagger = runkey.Tagger(key)
    assert tagger.digest(data) == hmac.digest(key, data, 'sha256')[:runkey.TAG_BYTES]
    assert tagger.tag(data) == 'dsmc1:' + hmac.digest(key, data, 'sha256')[:16].hex()


def test_a_tag_covers_every_field_the_receiver_uses_and_its_topic_and_role() -> None:
    key = runkey.generate_key()
    tagger = runkey.Tagger(key)
    message = joint_state()
    tagger.sign(STATE, message)
    assert message.header.frame_id.startswith('dsmc1:') and len(message.header.frame_id) == 38
    assert tagger.verify(STATE, message)
    changed = [joint_state(sec=2), joint_state(nanosec=501), joint_state(names=('joint1', 'j')),
               joint_state(names=('joint2', 'joint1')), joint_state(position=(1.0, 0.8000001)),
               joint_state(velocity=(0.1, -0.3)), joint_state(effort=(3.0, -4.0)),
               joint_state(effort=(3.0, 4.0, 0.0)), joint_state(effort=())]
    for other in changed:
        other.header.frame_id = message.header.frame_id  # a stranger copies the tag
        assert not tagger.verify(STATE, other)
    # the same message is no command, no reference, no controller's state; another key fails
    for prefix in (runkey.purpose('joint_commands', 'controller'),
                   runkey.purpose('dsmc_controller/reference', 'controller'),
                   runkey.purpose('joint_states', 'controller')):
        assert not tagger.verify(prefix, message)
    assert not runkey.Tagger(runkey.generate_key()).verify(STATE, message)
    # no tag, a malformed one, one that is not ASCII: refused, never an error
    for frame_id in ('', 'dsmc1:', 'dsmc1:' + 'é' * 32, 'map', message.header.frame_id.upper()):
        message.header.frame_id = frame_id
        assert not tagger.verify(STATE, message)


def test_the_canonical_bytes_are_the_documented_packing() -> None:
    message = joint_state(sec=3, nanosec=7, names=('a', 'bc'), position=(1.0,), velocity=(),
                          effort=(2.0, -0.5))
    expected = (b'dsmc1\x00joint_states\x00plant\x00'
                + (3).to_bytes(4, 'little') + (7).to_bytes(4, 'little')
                + b''.join(n.to_bytes(4, 'little') for n in (2, 1, 0, 2))
                + b'\x01\x00\x00\x00a' + b'\x02\x00\x00\x00bc'
                + np.array([1.0, 2.0, -0.5], dtype='<f8').tobytes())
    assert runkey.message_bytes(STATE, message) == expected
    # lists and array('d') give the same bytes as NumPy arrays
    message.position, message.effort = [1.0], [2.0, -0.5]
    assert runkey.message_bytes(STATE, message) == expected


def test_a_diagnostic_array_tag_covers_level_names_and_every_value() -> None:
    tagger = runkey.Tagger(runkey.generate_key())
    prefix = runkey.purpose('/diagnostics', 'plant')
    message = diagnostic_array()
    tagger.sign(prefix, message)
    assert tagger.verify(prefix, message)
    assert tagger.verify(prefix, runkey_view_of_diagnostics(message))
    for other in (diagnostic_array(values=(('states', '4'), ('mode', 'lockstep'))),
                  diagnostic_array(values=(('states', '3'),)), diagnostic_array(level=1)):
        other.header.frame_id = message.header.frame_id
        assert not tagger.verify(prefix, other)
    assert not tagger.verify(runkey.purpose('/diagnostics', 'controller'), message)


def runkey_view_of_diagnostics(message):
    """Return the message as the analysis decodes it from a bag (rosbags, CDR round trip)."""
    return TYPESTORE.deserialize_cdr(cdr(message, DIAGNOSTIC_ARRAY), DIAGNOSTIC_ARRAY)


def test_an_effort_command_carries_the_answered_stamp_and_its_tag_in_a_label() -> None:
    tagger = runkey.Tagger(runkey.generate_key())
    prefix = runkey.purpose('effort_controller/commands', 'controller')
    message = effort_command()
    tagger.sign(prefix, message, (12, 300))
    label = message.layout.dim[0].label
    assert label.startswith('dsmc1:12.000000300:')
    assert len(label) == len('dsmc1:12.000000300:') + 32
    assert runkey.effort_command_stamp(message) == (12, 300)
    assert tagger.verify(prefix, message)
    view = runkey.effort_command_from_cdr(cdr(message, FLOAT64_ARRAY))
    assert view is not None and tagger.verify(prefix, view)
    # another answered stamp in the label, other data, no label: refused
    message.layout.dim[0].label = label.replace('12.000000300', '12.000000400')
    assert not tagger.verify(prefix, message)
    other = effort_command((1.5, -2.5))
    other.layout.dim[0].label = label
    assert not tagger.verify(prefix, other)
    unlabelled = TYPES[FLOAT64_ARRAY](
        layout=TYPES['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0),
        data=np.array([1.5, -2.0]))
    assert runkey.effort_command_stamp(unlabelled) is None
    assert not tagger.verify(prefix, unlabelled)
    for bad in ('dsmc1:12.3:' + '0' * 32, 'dsmc1:99999999999.000000000:' + '0' * 32, 'x'):
        message.layout.dim[0].label = bad
        assert runkey.effort_command_stamp(message) is None


# --- the recorder's CDR view ----------------------------------------------------------------

@pytest.mark.parametrize('little_endian', [True, False])
def test_the_cdr_view_of_a_joint_state_gives_the_messages_bytes(little_endian: bool) -> None:
    tagger = runkey.Tagger(runkey.generate_key())
    reader = runkey.JointStateCdrReader()
    shapes = [{}, {'names': ('j',), 'position': (), 'velocity': (1.0,), 'effort': ()},
              {'names': (), 'position': (), 'velocity': (), 'effort': ()},
              {'names': ('a', 'bb', 'ccc', 'dddd'), 'position': (1, 2, 3, 4),
               'velocity': (5, 6, 7, 8), 'effort': (9, 10, 11, 12)}]
    for shape in shapes:
        for k in range(3):  # the same layout again: the reader's fast path
            message = joint_state(sec=k, nanosec=k * 100_000, **{
                'position': tuple(0.5 * k + v for v in shape.get('position', (1.0, 0.8))),
                **{name: value for name, value in shape.items() if name != 'position'}})
            tagger.sign(STATE, message)
            data = cdr(message, JOINT_STATE, little_endian)
            for view in (reader.read(data), runkey.joint_state_from_cdr(data)):
                assert view is not None
                assert runkey.message_bytes(STATE, view) == runkey.message_bytes(STATE, message)
                assert view.header.frame_id == message.header.frame_id
                assert tagger.verify(STATE, view)


def test_the_cdr_view_refuses_what_is_not_a_joint_state() -> None:
    reader = runkey.JointStateCdrReader()
    data = cdr(joint_state(), JOINT_STATE)
    for broken in (b'', data[:3], data[:20], data[:-9], b'\x00\x01\x00\x00' + b'\xff' * 40):
        assert reader.read(broken) is None
        assert runkey.joint_state_from_cdr(broken) is None
    assert runkey.effort_command_from_cdr(b'\x00\x01\x00\x00\xff\xff\xff\xff') is None
    assert reader.read(data) is not None  # and it reads again afterwards


def test_runkey_imports_neither_rclpy_nor_numpy() -> None:
    code = ('import sys, dsmc_ros.runkey; '
            'print(any(m.split(".")[0] in ("rclpy", "numpy") for m in sys.modules))')
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=60, cwd=Path(__file__).resolve().parents[2])
    assert result.stdout.strip() == 'False', result.stderr
