"""A joint_states tap as a process of its own: every state it takes, one exact line each.

Run as `python test/harness/state_tap.py` where the test needs a listener of its own that the
pytest process cannot be (inside a network namespace, for instance). For each joint_states
message it prints

    state <sec> <nanosec> <q1> <q2> <dq1> <dq2> <effort1> <effort2>

with the floats as `repr` gives them: the shortest text that reads back as the same double, so
a test compares them bit for bit. It also subscribes /clock and dsmc_plant/mass_change (never
read), so that a plant started with start_subscribers:=2 waits for it as it waits for a recorder
and the tap sees every sample from 0. SIGINT or SIGTERM stops it.
"""
import sys

from diagnostic_msgs.msg import DiagnosticArray
from dsmc_ros.interface import CLOCK, JOINT_STATES, MASS_CHANGE
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

STATES_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10000,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
"""As deep as the plant's history: a tap that falls behind for a while loses no state."""
UNREAD_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)


def print_state(message: JointState) -> None:
    """Print one state line (flushed: the test reads the file while the tap runs)."""
    values = (*message.position, *message.velocity, *message.effort)
    stamp = message.header.stamp
    sys.stdout.write(f'state {stamp.sec} {stamp.nanosec} '
                     + ' '.join(repr(value) for value in values) + '\n')
    sys.stdout.flush()


def main() -> None:
    """Tap joint_states until stopped."""
    rclpy.init(args=sys.argv)
    node = rclpy.create_node('dsmc_test_state_tap')
    node.create_subscription(JointState, JOINT_STATES.name, print_state, STATES_QOS)
    node.create_subscription(Clock, CLOCK.name, lambda message: None, UNREAD_QOS)
    node.create_subscription(DiagnosticArray, MASS_CHANGE.name, lambda message: None,
                             UNREAD_QOS)
    print('tap: ready', flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
