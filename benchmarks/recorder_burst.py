#!/usr/bin/env python3
"""Messages a starved recorder loses when stopped right after a burst: its Fast DDS profile on/off.

    python benchmarks/recorder_burst.py [--runs 10] [--messages 500] [--domain 160]

Each run starts `recorder_node` pinned to CPU 0 at nice 19, puts a busy loop on CPU 0, publishes
--messages JointState and --messages Float64MultiArray messages (reliable, as fast as rclpy
goes) from this process, stops the busy loop, sends SIGINT and counts the messages in the bag.
The starved recorder cannot empty its receive queue during the burst; what does not fit is
dropped and resent only at the writer's next heartbeat (Fast DDS: 3 s), after the bag is
closed. Two configurations, --runs each:

- ``dsmc_ros profile``: the nodes' packaged profile (dsmc_ros/nodes/fastdds_nodes.xml);
- ``Fast DDS defaults``: a user profile that changes nothing (512-datagram shared-memory port).

This process's own participant gets a 16 MiB shared-memory segment, so that the publishing side
is not the limit (its default 512 KiB segment recycles buffers the starved reader has not read).
Needs Linux and 2 CPUs. Every process is stopped.
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time

from ros_loop import environment, ROOT  # benchmarks/ is on sys.path when run as a script

sys.path.insert(0, str(ROOT))

PROFILE_HEAD = ('<?xml version="1.0" encoding="UTF-8"?>\n'
                '<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"><profiles>')
#: A user profile that leaves Fast DDS's defaults as they are.
DEFAULTS_PROFILE = (PROFILE_HEAD + '<participant profile_name="defaults" '
                    'is_default_profile="true"><rtps/></participant></profiles></dds>\n')
#: The publishing participant: built-in transports, but a 16 MiB shared-memory segment.
PUBLISHER_PROFILE = (
    PROFILE_HEAD + '<transport_descriptors><transport_descriptor><transport_id>shm'
    '</transport_id><type>SHM</type><segment_size>16777216</segment_size>'
    '</transport_descriptor><transport_descriptor><transport_id>udp</transport_id>'
    '<type>UDPv4</type></transport_descriptor></transport_descriptors>'
    '<participant profile_name="publisher" is_default_profile="true"><rtps><userTransports>'
    '<transport_id>shm</transport_id><transport_id>udp</transport_id></userTransports>'
    '<useBuiltinTransports>false</useBuiltinTransports></rtps></participant></profiles></dds>\n')
TOPICS = ('/joint_states', '/effort_controller/commands')


def starve() -> None:
    """Run in the recorder child: CPU 0 only, lowest priority."""
    os.sched_setaffinity(0, {0})
    os.nice(19)


def wait_for_lines(stream: object, prefixes: set[str], timeout: float = 30.0) -> None:
    """Read stdout lines until one starting with each prefix has come."""
    deadline = time.monotonic() + timeout
    missing = set(prefixes)
    while missing:
        line = stream.readline()  # type: ignore[attr-defined]
        if not line or time.monotonic() > deadline:
            raise RuntimeError(f'recorder did not print {sorted(missing)}')
        missing = {prefix for prefix in missing if not line.startswith(prefix)}


def one_run(env: dict[str, str], workdir: Path, messages: int) -> tuple[dict[str, int], float]:
    """One burst into a starved recorder; return (messages in the bag per topic, stop s)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from dsmc_ros import bag
    from dsmc_ros import interface

    bag_path = workdir / 'bag'
    with open(workdir / 'recorder.log', 'w') as log:
        recorder = subprocess.Popen(
            [sys.executable, '-m', 'dsmc_ros.nodes.recorder', '--ros-args', '-p',
             f'bag_path:={bag_path}'], env=env, cwd=workdir, stdout=subprocess.PIPE,
            stderr=log, text=True, preexec_fn=starve)
    hog = None
    context = Context()
    rclpy.init(context=context, domain_id=int(env['ROS_DOMAIN_ID']))
    try:
        wait_for_lines(recorder.stdout, {interface.RECORDER_READY_PREFIX})
        node = rclpy.create_node('burst_publisher', context=context)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=messages,
                         reliability=ReliabilityPolicy.RELIABLE)
        states = node.create_publisher(JointState, 'joint_states', qos)
        commands = node.create_publisher(Float64MultiArray, 'effort_controller/commands', qos)
        wait_for_lines(recorder.stdout, {interface.format_matched_line(topic, 1)
                                         for topic in TOPICS})
        while states.get_subscription_count() < 1 or commands.get_subscription_count() < 1:
            time.sleep(0.01)
        hog = subprocess.Popen([sys.executable, '-c',
                                'import os\nos.sched_setaffinity(0, {0})\nwhile True: pass'])
        time.sleep(0.2)
        for k in range(messages):
            states.publish(JointState(name=['joint1', 'joint2'], position=[0.001 * k, 0.0]))
            commands.publish(Float64MultiArray(data=[float(k), -float(k)]))
        hog.kill()
        hog.wait()
        stop_start = time.monotonic()
        recorder.send_signal(signal.SIGINT)
        recorder.wait(timeout=60)
        stop_s = time.monotonic() - stop_start
        node.destroy_node()
    finally:
        for process in (hog, recorder):
            if process is not None and process.poll() is None:
                process.kill()
                process.wait()
        rclpy.try_shutdown(context=context)
    counts = bag.message_counts(bag_path)
    return {topic: counts.get(topic, 0) for topic in TOPICS}, stop_s


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--runs', type=int, default=10, help='runs per configuration')
    parser.add_argument('--messages', type=int, default=500, help='messages per topic')
    parser.add_argument('--domain', type=int, default=160, help='ROS_DOMAIN_ID (0..232)')
    args = parser.parse_args()
    if not hasattr(os, 'sched_setaffinity') or (os.cpu_count() or 1) < 2:
        print('needs Linux with at least 2 CPUs')
        return 2
    with tempfile.TemporaryDirectory(prefix='recorder_burst_') as scratch:
        scratch_path = Path(scratch)
        (scratch_path / 'publisher.xml').write_text(PUBLISHER_PROFILE)
        (scratch_path / 'defaults.xml').write_text(DEFAULTS_PROFILE)
        # Read by this process's participants (created after this point).
        os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(scratch_path / 'publisher.xml')
        base = environment(args.domain)
        base.pop('FASTRTPS_DEFAULT_PROFILES_FILE')
        configurations = {
            'dsmc_ros profile': base,
            'Fast DDS defaults': dict(base, FASTRTPS_DEFAULT_PROFILES_FILE=str(
                scratch_path / 'defaults.xml')),
        }
        print(f'{args.runs} runs per configuration, {args.messages} messages per topic, '
              f'{len(TOPICS) * args.messages} per burst')
        for name, env in configurations.items():
            lossy_runs, lost, stop_times = 0, 0, []
            for run in range(args.runs):
                workdir = scratch_path / f'{name.split()[0]}_{run}'
                workdir.mkdir()
                counts, stop_s = one_run(env, workdir, args.messages)
                missing = sum(args.messages - count for count in counts.values())
                lossy_runs += missing > 0
                lost += missing
                stop_times.append(stop_s)
            print(f'{name:18s} runs with loss {lossy_runs}/{args.runs}, messages lost '
                  f'{lost} of {args.runs * len(TOPICS) * args.messages}, stop took '
                  f'{min(stop_times):.2f}-{max(stop_times):.2f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
