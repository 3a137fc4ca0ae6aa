"""CDR bytes of known messages, made with rosbags alone (no ROS).

The bag tests write these, and so does the writer process that a bag test kills.
"""
import numpy as np
from rosbags.typesys import get_typestore, Stores

JOINT_STATE = 'sensor_msgs/msg/JointState'
FLOAT64_ARRAY = 'std_msgs/msg/Float64MultiArray'
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def joint_state(sec: int = 1, nanosec: int = 500, names=('joint1', 'joint2'),
                position=(1.0, 0.8), velocity=(0.1, -0.2), effort=(3.0, 4.0)):
    """Return a rosbags JointState (frame_id empty: a test signs it)."""
    types = TYPESTORE.types
    return types[JOINT_STATE](
        header=types['std_msgs/msg/Header'](
            stamp=types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec), frame_id=''),
        name=list(names), position=np.array(position, dtype=np.float64),
        velocity=np.array(velocity, dtype=np.float64),
        effort=np.array(effort, dtype=np.float64))


def joint_state_cdr(k: int) -> bytes:
    """Return the CDR of a JointState of sample k (stamp k ms, two joints, values of k)."""
    types = TYPESTORE.types
    message = types[JOINT_STATE](
        header=types['std_msgs/msg/Header'](
            stamp=types['builtin_interfaces/msg/Time'](sec=k // 1000, nanosec=k % 1000 * 10**6),
            frame_id=''),
        name=['joint1', 'joint2'],
        position=np.array([0.001 * k, -0.002 * k]),
        velocity=np.array([1.0 + k, 2.0]),
        effort=np.array([3.0, 4.0 - k]))
    return bytes(TYPESTORE.serialize_cdr(message, JOINT_STATE))


def command_cdr(k: int) -> bytes:
    """Return the CDR of a Float64MultiArray with two torques depending on k."""
    types = TYPESTORE.types
    message = types[FLOAT64_ARRAY](
        layout=types['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=k),
        data=np.array([0.5 * k, -0.25 * k]))
    return bytes(TYPESTORE.serialize_cdr(message, FLOAT64_ARRAY))
