"""A stranger that forges presence announcements, as a process of its own.

Run as `python test/harness/presence_forger.py MODE RATE DURATION TOPIC [TOPIC ...]`:

- MODE `string:BYTES`: what an attacker of the old announcement format sent, a std_msgs/String
  of BYTES bytes (50 MB in the attack) on each topic;
- MODE `announcement`: an announcement of the current format (fixed size) of an instance that
  started long ago, pid 4242 on host 'robot-7' with an ESC sequence, from a node named
  'intruder' (not the attacked node's name).

It publishes RATE times a second for DURATION seconds, prints `sent <n>` after each round, and
exits. SIGINT or SIGTERM stops it.
"""
import signal
import sys
import time

from dsmc_ros.nodes.presence import ANNOUNCEMENT_TYPE, Instance, PRESENCE_QOS
import rclpy
from std_msgs.msg import String


def main() -> None:
    """Publish the forgeries, then exit."""
    mode, rate, duration, *topics = sys.argv[1:]
    rclpy.init()
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    node = rclpy.create_node('intruder')
    if mode.startswith('string:'):
        message = String(data='x' * int(mode.split(':')[1]))
        publishers = [node.create_publisher(String, topic, PRESENCE_QOS) for topic in topics]
    else:
        message = Instance('ab' * 16, 4242, 'robot-7\x1b[2J\x07', 1.0).to_message()
        publishers = [node.create_publisher(ANNOUNCEMENT_TYPE, topic, PRESENCE_QOS)
                      for topic in topics]
    sent = 0
    try:
        end = time.monotonic() + float(duration)
        while time.monotonic() < end:
            for publisher in publishers:
                publisher.publish(message)
            sent += 1
            print(f'sent {sent}', flush=True)
            time.sleep(1.0 / float(rate))
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
