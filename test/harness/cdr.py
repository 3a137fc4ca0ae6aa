"""CDR bytes of known messages, made with rosbags alone (no ROS).

The bag tests write these, and so does the writer process that a bag test kills.
"""
import numpy as np
from rosbags.typesys import get_typestore, Stores

JOINT_STATE = 'sensor_msgs/msg/JointState'
FLOAT64_ARRAY = 'std_msgs/msg/Float64MultiArray'
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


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
