"""The viewer bag: /robot_description, /tf_static and /tf that Foxglove and RViz show the arm from.

Read back with mcap and mcap-ros2-support (what Foxglove's own libraries read), not with this
package's reader: the tool frame's pose composed from /tf_static and /tf at random samples must
be the forward kinematics of the run's state to 1e-9, by an independent route (the paper's
closed form against its URDF under pinocchio; the UR5 against Universal Robots' DH tables).
"""
import json
import math
import re

from dsmc_ros.analysis.viewer import FIRST_STAMP_NS, viewer_rows, write_viewer_bag
from dsmc_ros.bag import BagWriter, read_bag
from dsmc_ros.bag.viewer import (
    DEFAULT_RATE, joint_state_cdr, quaternion, tf_message_cdr, ViewerTopics)
from dsmc_ros.core.kinematics import Kinematics, relative_placement
from dsmc_ros.core.robot_model import load_urdf_model
from harness.mcap_read import pose_of, read_mcap, tool_in_root
from harness.paths import CONFIG, PAPER_ARM_URDF
from harness.runs import paper_run, ur5_dh, ur5_model, ur5_run
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
import yaml


@pytest.fixture(scope='module')
def ur5():
    return ur5_model()


@pytest.mark.parametrize('arm', ['paper', 'ur5'])
def test_the_tool_pose_in_the_viewer_bag_is_the_forward_kinematics(tmp_path, arm, ur5):
    if arm == 'paper':
        trajectory, plant = paper_run(duration=0.6, change_time=0.3)
        check = Kinematics.of(load_urdf_model(PAPER_ARM_URDF))  # pinocchio, not closed form

        def expected(q):
            return check.tool_pose(q)
    else:
        trajectory, plant = ur5_run(ur5, duration=0.6, change_time=0.3)

        def expected(q):  # base_link is UR's DH base frame turned by pi about z
            return np.diag([-1.0, -1.0, 1.0, 1.0]) @ ur5_dh(q)
    kinematics = Kinematics.of(plant.model)
    written = write_viewer_bag(tmp_path / 'viewer', trajectory, kinematics)
    messages, _ = read_mcap(tmp_path / 'viewer')
    tf, (static_time, static) = messages['/tf'], messages['/tf_static'][0]
    rows = viewer_rows(trajectory)
    assert written.tf_messages == len(tf) == len(rows) == 31  # 0.6 s at 50 Hz and the end
    rng = np.random.default_rng(11)
    for index in rng.choice(len(tf), 12, replace=False):
        log_time, message = tf[index]
        stamp = message.transforms[0].header.stamp
        stamp_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        assert log_time == stamp_ns  # the viewer bag's time axis is simulation time
        row = int(round(stamp_ns * 1e-9 / trajectory.sample_time))
        assert row == rows[index]
        q = trajectory.q[row]
        pose = tool_in_root(static, message, kinematics.root, kinematics.tool)
        assert np.abs(pose - expected(q)).max() < 1e-9
    assert static_time == FIRST_STAMP_NS  # Foxglove's URDF layer owns stamp 0


def test_the_viewer_topics_carry_their_qos_definitions_and_the_urdf(tmp_path):
    trajectory, plant = paper_run(duration=0.2, change_time=0.1)
    kinematics = Kinematics.of(plant.model)
    write_viewer_bag(tmp_path / 'viewer', trajectory, kinematics)
    metadata = yaml.safe_load((tmp_path / 'viewer' / 'metadata.yaml').read_text())
    info = metadata['rosbag2_bagfile_information']
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert {name: t['message_count'] for name, t in topics.items()} == {
        '/robot_description': 1, '/tf_static': 1, '/tf': 11, '/dsmc_viewer/tracking': 11}
    for name, durability, depth in (('/robot_description', 'transient_local', 1),
                                    ('/tf_static', 'transient_local', 1),
                                    ('/tf', 'volatile', 100)):
        qos = topics[name]['topic_metadata']['offered_qos_profiles'][0]
        assert (qos['durability'], qos['reliability'], qos['depth']) == (
            durability, 'reliable', depth)
    assert info['custom_data']['dsmc_ros.timestamp'].startswith('simulation time')
    messages, channels = read_mcap(tmp_path / 'viewer')
    schema, channel = channels['/tf']
    assert schema.name == 'tf2_msgs/msg/TFMessage' and schema.encoding == 'ros2msg'
    assert b'MSG: geometry_msgs/Quaternion' in schema.data  # nested definitions for Foxglove
    assert 'transient_local' in channels['/robot_description'][1].metadata[
        'offered_qos_profiles']
    description = messages['/robot_description'][0][1].data
    assert description == kinematics.description and '<visual>' in description
    tracking = messages['/dsmc_viewer/tracking'][3][1]
    row = viewer_rows(trajectory)[3]
    assert list(tracking.name) == ['joint1', 'joint2']
    assert np.array_equal(tracking.position, trajectory.error[row])
    assert np.array_equal(tracking.effort, trajectory.tau[row])
    stamps = [m.transforms[0].header.stamp.nanosec for _, m in messages['/tf']]
    assert stamps[0] == FIRST_STAMP_NS and np.all(np.diff(stamps)[1:-1] == 20_000_000)  # 50 Hz
    assert stamps[-1] == round(trajectory.t[-1] * 1e9)  # and the run's last state
    # and this package's own reader agrees
    assert len(read_bag(tmp_path / 'viewer')['/tf']) == 11


def test_due_keeps_a_viewers_rate_of_simulation_time(tmp_path):
    with BagWriter(tmp_path / 'bag') as writer:
        topics = ViewerTopics(writer, rate=DEFAULT_RATE)
        stamps = np.arange(0, 1_000_000_000, 100_000)  # 1 s at Ts = 0.1 ms
        due = [int(s) for s in stamps if topics.due(int(s))]
        assert due == list(range(0, 1_000_000_000, 20_000_000))
        assert topics.due(0)  # a stamp that jumps back starts again
        with pytest.raises(ValueError, match='tracking topic'):
            topics.write_tracking(['a'], [0.0], [0.0], 0, 0)
    with pytest.raises(ValueError, match='rate'):
        ViewerTopics(BagWriter(tmp_path / 'other'), rate=0.0)


def _rotation(axis, angle):
    axis = np.asarray(axis) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


@settings(max_examples=200, deadline=None)
@given(axis=st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(
    lambda v: np.linalg.norm(v) > 1e-3), angle=st.floats(-math.pi, math.pi))
def test_quaternions_of_rotations_round_trip(axis, angle):
    rotation = _rotation(axis, angle)
    x, y, z, w = quaternion(rotation)
    assert w >= 0.0 and abs(x * x + y * y + z * z + w * w - 1.0) < 1e-12

    class Transform:
        pass
    transform = Transform()
    transform.rotation = type('Q', (), {'x': x, 'y': y, 'z': z, 'w': w})
    transform.translation = type('V', (), {'x': 0.0, 'y': 0.0, 'z': 0.0})
    assert np.abs(pose_of(transform)[:3, :3] - rotation).max() < 1e-12


def test_a_tf_message_decodes_with_mcap_ros2_as_written(tmp_path):
    pose = np.eye(4)
    pose[:3, :3] = _rotation((0.3, -0.2, 0.9), 2.5)
    pose[:3, 3] = (0.1, -0.2, 0.3)
    data = tf_message_cdr([('a', 'b', pose)], 1_234_567_890)
    with BagWriter(tmp_path / 'bag') as writer:
        connection = writer.add_topic('/tf', 'tf2_msgs/msg/TFMessage')
        writer.write(connection, 5, data)
    (_, message), = read_mcap(tmp_path / 'bag')[0]['/tf']
    transform, = message.transforms
    assert (transform.header.frame_id, transform.child_frame_id) == ('a', 'b')
    assert (transform.header.stamp.sec, transform.header.stamp.nanosec) == (1, 234_567_890)
    assert np.abs(pose_of(transform.transform) - pose).max() < 1e-15
    assert np.abs(relative_placement(np.eye(4), pose) - pose).max() == 0.0


@settings(max_examples=50, deadline=None)
@given(frames=st.lists(st.tuples(st.text(max_size=12), st.text(max_size=12)), max_size=4),
       stamp=st.integers(0, 2**31 * 10**9 - 1), seed=st.integers(0, 2**32 - 1))
def test_the_tf_encoding_is_the_bytes_of_rosbags_serializer(frames, stamp, seed):
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    types = store.types
    rng = np.random.default_rng(seed)
    transforms = []
    for parent, child in frames:
        pose = np.eye(4)
        pose[:3, :3] = _rotation(rng.normal(size=3) + 1e-3, rng.uniform(-math.pi, math.pi))
        pose[:3, 3] = rng.normal(size=3)
        transforms.append((parent, child, pose))
    sec, nanosec = divmod(stamp, 10**9)
    message = types['tf2_msgs/msg/TFMessage'](transforms=[
        types['geometry_msgs/msg/TransformStamped'](
            header=types['std_msgs/msg/Header'](
                stamp=types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec),
                frame_id=parent),
            child_frame_id=child,
            transform=types['geometry_msgs/msg/Transform'](
                translation=types['geometry_msgs/msg/Vector3'](*pose[:3, 3].tolist()),
                rotation=types['geometry_msgs/msg/Quaternion'](*quaternion(pose[:3, :3]))))
        for parent, child, pose in transforms])
    expected = bytes(store.serialize_cdr(message, 'tf2_msgs/msg/TFMessage'))
    assert tf_message_cdr(transforms, stamp) == expected


@settings(max_examples=50, deadline=None)
@given(names=st.lists(st.text(max_size=10), max_size=4), stamp=st.integers(0, 2**31 * 10**9 - 1),
       data=st.data())
def test_the_joint_state_encoding_is_the_bytes_of_rosbags_serializer(names, stamp, data):
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    types = store.types
    floats = st.lists(st.floats(allow_nan=False), min_size=len(names), max_size=len(names))
    position, velocity = data.draw(floats), data.draw(st.sampled_from([[], names and [1.5]]))
    effort = data.draw(floats)
    sec, nanosec = divmod(stamp, 10**9)
    message = types['sensor_msgs/msg/JointState'](
        header=types['std_msgs/msg/Header'](
            stamp=types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec), frame_id=''),
        name=list(names), position=np.array(position, dtype=np.float64),
        velocity=np.array(velocity or [], dtype=np.float64),
        effort=np.array(effort, dtype=np.float64))
    expected = bytes(store.serialize_cdr(message, 'sensor_msgs/msg/JointState'))
    assert joint_state_cdr(names, stamp, position, velocity or [], effort) == expected


def test_the_foxglove_layout_plots_what_the_viewer_bag_holds(tmp_path, ur5):
    layout = json.loads((CONFIG / 'foxglove' / 'dsmc_run.json').read_text())
    panels = layout['configById']
    arm = panels['3D!arm']
    assert arm['topics']['/robot_description']['visible']  # hidden by Foxglove's default
    trajectory, plant = ur5_run(ur5, duration=0.1, change_time=0.05)
    kinematics = Kinematics.of(plant.model)
    assert arm['followTf'] == kinematics.root
    write_viewer_bag(tmp_path / 'viewer', trajectory, kinematics)
    messages, _ = read_mcap(tmp_path / 'viewer')
    plotted = [path['value'] for panel in panels.values() for path in panel.get('paths', [])]
    assert len(plotted) == 12  # e and tau of up to six joints
    for value in plotted:
        match = re.fullmatch(r'(/[\w/]+)\.(position|effort)\[(\d)\]', value)
        topic, field, index = match.group(1), match.group(2), int(match.group(3))
        _, message = messages[topic][-1]
        assert index < len(getattr(message, field)), value
    mosaic = json.dumps(layout['layout'])
    assert all(name in mosaic for name in panels)
