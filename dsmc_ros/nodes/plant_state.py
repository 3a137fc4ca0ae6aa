"""The plant's per-sample output and the robot facts it starts with, for n joints.

`StateOutput` publishes `/clock` and `joint_states` (sensor_msgs/JointState: the plant's
`joints` in its order, position q(k) [rad or m], velocity dq(k), effort the torque held over
[t_k-1, t_k)), signed with the run key. The message is made once and written in place every
sample: filling its arrays item by item skips rclpy's conversion of a new list.

`diverged` is the plant's divergence check over every joint; `ROBOT_PARAMETERS` the
parameters whose defaults its robot gives (the params loader's `robot_defaults`).
"""
from __future__ import annotations

from collections.abc import Sequence
import math
from typing import Final

from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from .authentication import NodeKey, STATE
from .glue import seconds_to_stamp, stream_qos
from ..interface import CLOCK, JOINT_STATES

DIVERGENCE_VELOCITY: Final = 1e4
"""|dq| [rad/s] beyond which the simulation is declared diverged and the plant stops."""
ROBOT_PARAMETERS: Final = ('joints', 'initial_position', 'initial_velocity', 'torque_limit')
"""The plant's parameters whose defaults come from its robot (declared once it is built)."""


def diverged(state: Sequence[float], count: int) -> bool:
    """Return True unless every q is finite and every |dq| below `DIVERGENCE_VELOCITY`.

    (A NaN |dq| is not below the bound.) Loops, not generators: this runs once per sample.
    """
    isfinite = math.isfinite
    if count == 2:  # the paper's arm: unrolled
        q1, q2, dq1, dq2 = state
        return not (isfinite(q1) and isfinite(q2) and abs(dq1) < DIVERGENCE_VELOCITY
                    and abs(dq2) < DIVERGENCE_VELOCITY)
    for index in range(count):
        if not (isfinite(state[index]) and abs(state[count + index]) < DIVERGENCE_VELOCITY):
            return True
    return False


class StateOutput:
    """`/clock` and `joint_states` of the plant.

    Args:
        node: The plant.
        joints: Its joint names, in its order.
        history: `publish_history` [samples].
        key: Its run key (signs every state).

    """

    def __init__(self, node: Node, joints: Sequence[str], history: int, key: NodeKey) -> None:
        stream = stream_qos(history)
        self.clock_publisher = node.create_publisher(Clock, CLOCK.name, stream)
        self.state_publisher = node.create_publisher(JointState, JOINT_STATES.name, stream)
        count = len(joints)
        self.message = JointState(name=list(joints), position=[0.0] * count,
                                  velocity=[0.0] * count, effort=[0.0] * count)
        self._clock = Clock()
        self._key = key
        self._count = count

    def hold(self, torque: Sequence[float]) -> None:
        """Put the torque held over the sample just integrated into the next state's effort."""
        effort = self.message.effort
        if self._count == 2:
            effort[0], effort[1] = torque
            return
        for index, value in enumerate(torque):
            effort[index] = value

    def prepare(self, sim_time: float, state: Sequence[float]) -> JointState:
        """Publish /clock (if anyone listens) and return state k, filled and signed."""
        stamp = seconds_to_stamp(sim_time)
        if self.clock_publisher.get_subscription_count():  # else nobody needs the time
            self._clock.clock = stamp
            self.clock_publisher.publish(self._clock)
        message = self.message
        message.header.stamp = stamp
        # in place: the arrays exist (made in __init__), writing items skips a conversion
        position, velocity = message.position, message.velocity
        count = self._count
        if count == 2:  # the paper's arm
            position[0], position[1], velocity[0], velocity[1] = state
        else:
            for index in range(count):
                position[index] = state[index]
                velocity[index] = state[count + index]
        self._key.sign(STATE, message)
        return message
