"""The controller's Float64MultiArray CDR (dsmc_ros.cdr.multi_array) against rosbags' serializer.

The controller publishes the bytes `MultiArrayWriter` writes on `effort_controller/commands`:
they must be what a ROS 2 serializer writes for the same fields, and, with a run key, carry
the label `Tagger.sign` puts into the message (so the plant, the recorder and the analysis
accept them as before).
"""
import struct

from dsmc_ros import runkey
from dsmc_ros.cdr.multi_array import MultiArrayWriter
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
from rosbags.typesys import get_typestore, Stores

STORE = get_typestore(Stores.ROS2_JAZZY)
TYPES = STORE.types
FLOAT64_ARRAY = 'std_msgs/msg/Float64MultiArray'
LABEL = st.text(alphabet=st.characters(blacklist_categories=('Cs',), blacklist_characters='\x00'),
                max_size=60)
DOUBLES = st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=9)


def rosbags_cdr(label: str | None, data) -> bytes:
    dims = [] if label is None else [TYPES['std_msgs/msg/MultiArrayDimension'](
        label=label, size=len(data), stride=len(data))]
    message = TYPES[FLOAT64_ARRAY](
        layout=TYPES['std_msgs/msg/MultiArrayLayout'](dim=dims, data_offset=0),
        data=np.array(data, dtype=np.float64))
    return bytes(STORE.serialize_cdr(message, FLOAT64_ARRAY))


@settings(max_examples=200, deadline=None)
@given(st.one_of(st.none(), LABEL), DOUBLES)
def test_the_writer_writes_the_bytes_of_rosbags_serializer(label, data) -> None:
    writer = MultiArrayWriter(len(data), with_dimension=label is not None)
    for _ in range(2):  # the struct kept for this label's length, too
        assert writer.write(label or '', data) == rosbags_cdr(label, data)
    decoded = STORE.deserialize_cdr(writer.write(label or '', data), FLOAT64_ARRAY)
    assert [struct.pack('<d', x) for x in decoded.data] == [struct.pack('<d', x) for x in data]


def test_a_writer_refuses_data_of_another_length() -> None:
    with pytest.raises(ValueError, match='3 doubles for a writer of 2'):
        MultiArrayWriter(2, with_dimension=False).write('', (1.0, 2.0, 3.0))


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(0, 999_999_999), DOUBLES)
def test_the_signed_bytes_carry_the_label_sign_puts_into_the_message(sec, nanosec, data) -> None:
    tagger = runkey.Tagger(runkey.generate_key())
    prefix = runkey.purpose('effort_controller/commands', 'controller')
    label = tagger.effort_label(prefix, sec, nanosec, data)
    message = TYPES[FLOAT64_ARRAY](
        layout=TYPES['std_msgs/msg/MultiArrayLayout'](
            dim=[TYPES['std_msgs/msg/MultiArrayDimension'](label='', size=len(data),
                                                           stride=len(data))],
            data_offset=0),
        data=np.array(data, dtype=np.float64))
    tagger.sign(prefix, message, (sec, nanosec))
    assert message.layout.dim[0].label == label
    written = MultiArrayWriter(len(data), with_dimension=True).write(label, data)
    assert written == bytes(STORE.serialize_cdr(message, FLOAT64_ARRAY))
    view = runkey.effort_command_from_cdr(written)
    assert view is not None and tagger.verify(prefix, view)
