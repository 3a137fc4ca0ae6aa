"""A stranger's topic echo as a process of its own: what `ros2 topic echo /joint_states` is.

Run as `python test/harness/topic_echo.py`. It subscribes joint_states and joint_commands with
rclpy's default QoS (reliable, the last 10), in the environment it is given (the default Fast
DDS transports: shared memory with any process on this host that offers it), and prints
`received <n>` after every 100 messages. A test suspends it (SIGSTOP, as Ctrl-Z does) to check
that a frozen subscriber of someone else's never holds up the loop. SIGINT or SIGTERM stops it.
"""
import signal
import sys

from dsmc_ros.interface import JOINT_COMMANDS, JOINT_STATES
import rclpy
from rclpy.executors import ExternalShutdownException
from sensor_msgs.msg import JointState


def main() -> None:
    """Echo (count) until SIGINT or SIGTERM."""
    rclpy.init()
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    node = rclpy.create_node('stranger_topic_echo')
    received = 0

    def count(message: JointState) -> None:
        nonlocal received
        received += 1
        if received % 100 == 0:
            sys.stdout.write(f'received {received}\n')
            sys.stdout.flush()

    node.create_subscription(JointState, JOINT_STATES.name, count, 10)
    node.create_subscription(JointState, JOINT_COMMANDS.name, count, 10)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
