"""`read_bag(views=True)`: the loop's messages read from their CDR hold what rosbags decodes.

The analysis reads a run with views (dsmc_ros.bag.reader); each test compares them, field by
field and by the canonical bytes a tag covers, with rosbags' messages of the same bag.
"""
from __future__ import annotations

from pathlib import Path
import tempfile

from dsmc_ros import bag
from dsmc_ros.cdr.joint_state import JointStateView
from dsmc_ros.runkey import effort_command_stamp, message_bytes, purpose
from dsmc_ros.runkey.cdr import CdrEffortCommand
from harness.cdr import FLOAT64_ARRAY, JOINT_STATE, TYPESTORE
from hypothesis import given, HealthCheck, settings, strategies as st
import numpy as np

TYPES = TYPESTORE.types
PREFIX = purpose('joint_states', 'plant')
doubles = st.floats(allow_nan=True, allow_infinity=True, width=64)
texts = st.text(st.characters(blacklist_categories=('Cs',), blacklist_characters='\x00'),
                max_size=12)


@st.composite
def joint_states(draw: st.DrawFn) -> tuple[bytes, object]:
    """Draw a JointState of any names, frame_id and array lengths, as CDR of either endianness."""
    names = draw(st.lists(texts, max_size=4))
    arrays = [np.array(draw(st.lists(doubles, max_size=5)), dtype=np.float64)
              for _ in range(3)]
    message = TYPES[JOINT_STATE](
        header=TYPES['std_msgs/msg/Header'](stamp=TYPES['builtin_interfaces/msg/Time'](
            sec=draw(st.integers(-2**31, 2**31 - 1)), nanosec=draw(st.integers(0, 10**9 - 1))),
            frame_id=draw(texts)),
        name=names, position=arrays[0], velocity=arrays[1], effort=arrays[2])
    little = draw(st.booleans())
    data = TYPESTORE.serialize_cdr(message, JOINT_STATE, little_endian=little)
    return bytes(data), message


@st.composite
def effort_commands(draw: st.DrawFn) -> bytes:
    """Draw a Float64MultiArray with any labels and data, as CDR of either endianness."""
    dims = [TYPES['std_msgs/msg/MultiArrayDimension'](label=label, size=3, stride=1)
            for label in draw(st.lists(texts, max_size=2))]
    message = TYPES[FLOAT64_ARRAY](
        layout=TYPES['std_msgs/msg/MultiArrayLayout'](dim=dims, data_offset=0),
        data=np.array(draw(st.lists(doubles, max_size=4)), dtype=np.float64))
    return bytes(TYPESTORE.serialize_cdr(message, FLOAT64_ARRAY,
                                         little_endian=draw(st.booleans())))


def same_doubles(a: object, b: object) -> bool:
    return np.asarray(a, dtype=np.float64).tobytes() == np.asarray(b, dtype=np.float64).tobytes()


def write_and_read(folder: Path, states: list[bytes], commands: list[bytes]) -> tuple[dict, dict]:
    path = folder / 'bag'
    with bag.BagWriter(path, 'mcap') as writer:
        state_topic = writer.add_topic('/joint_states', JOINT_STATE)
        command_topic = writer.add_topic('/effort_controller/commands', FLOAT64_ARRAY)
        for index, data in enumerate(states):
            writer.write(state_topic, 1000 + index, data)
        for index, data in enumerate(commands):
            writer.write(command_topic, 1000 + index, data)
    return bag.read_bag(path), bag.read_bag(path, views=True)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(joint_states(), min_size=1, max_size=12), st.data())
def test_joint_state_views_hold_rosbags_values(messages: list, data: st.DataObject) -> None:
    # the run's layout again and again, with other layouts in between (strangers)
    order = data.draw(st.lists(st.integers(0, len(messages) - 1), min_size=1, max_size=40))
    states = [messages[index][0] for index in order]
    with tempfile.TemporaryDirectory() as folder:
        plain, views = write_and_read(Path(folder), states, [])
    for cdr, (bag_ns, expected), (view_ns, view) in zip(
            states, plain['/joint_states'], views['/joint_states'], strict=True):
        assert view_ns == bag_ns
        # little-endian CDR (what Fast DDS writes) is read from its bytes, the rest by rosbags
        assert isinstance(view, JointStateView) == (cdr[1] == 1)
        assert view.header.stamp.sec == expected.header.stamp.sec
        assert view.header.stamp.nanosec == expected.header.stamp.nanosec
        assert view.header.frame_id == expected.header.frame_id
        assert list(view.name) == list(expected.name)
        for field in ('position', 'velocity', 'effort'):
            assert same_doubles(getattr(view, field), getattr(expected, field)), field
        assert message_bytes(PREFIX, view) == message_bytes(PREFIX, expected)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(effort_commands(), min_size=1, max_size=12))
def test_effort_command_views_hold_rosbags_values(commands: list[bytes]) -> None:
    with tempfile.TemporaryDirectory() as folder:
        plain, views = write_and_read(Path(folder), [], commands)
    topic = '/effort_controller/commands'
    for (_, expected), (_, view) in zip(plain[topic], views[topic], strict=True):
        assert isinstance(view, CdrEffortCommand)
        assert [d.label for d in view.layout.dim] == [d.label for d in expected.layout.dim]
        assert same_doubles(view.data, expected.data)
        assert effort_command_stamp(view) == effort_command_stamp(expected)
        stamp = effort_command_stamp(expected)
        assert message_bytes(PREFIX, view, stamp) == message_bytes(PREFIX, expected, stamp)
