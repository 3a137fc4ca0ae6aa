"""Impostors and strangers as processes of their own: `python test/harness/impostors.py MODE`.

Modes (each runs until SIGINT or SIGTERM, prints ``impostor: ready`` once its node exists and
``impostor: sent <n>`` when it stops). Each loads test/harness/fastdds_impostor.xml, unless
the user configured Fast DDS (decided as for the dsmc nodes: `fastdds_profile_to_use`): it
announces itself every 100 ms, so nodes started after it know it within that time (the file
says why).

- `zero_controller`: a node named `dsmc_controller` that answers every state with zero torque,
  on joint_commands (the state's stamp, its frame_id copied: a tag it cannot make) and on
  effort_controller/commands; until it hears a state, it sends the zero answer to sample 0
  every 0.1 s (to be the first controller a plant hears); it subscribes /clock and
  mass_change as a recorder does, so a
  plant told to wait for 2 subscribers (`start_subscribers`) starts once it knows both
  controllers;
- `mirror_plant`: a node named `dsmc_plant` that republishes every state it hears with
  q1 + 0.3 rad (header copied, tag and all), once per stamp; and all along, the paper's
  state 0 with q1 + 0.3 rad every 20 ms, so it is the first plant a controller sees;
- `strangers`: a node `stranger` that, twice a second, publishes on the recorded topics what
  no dsmc node sent: 200 joint_states at q = (0, 0) stamped for samples 1000 to 1199, a
  mass_change event m1 = 50 kg (transient local), /parameter_events declaring the
  controller's epsilon 3.0 and the plant's sample_time 2e-4, and a plant status on
  /diagnostics claiming a realtime run with no deadline miss;
- `flooder`: a node `flooder` that, once it hears the loop at sample 50 or later, publishes
  10,000 joint_states with a NaN position at 7,500 a second (in bursts of 10; after a
  delay it goes on at that rate, it never catches up faster), then prints
  ``impostor: flood ended at sample <k>``, the last loop sample it heard.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
import signal
import struct
import sys
import threading
import time

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from dsmc_ros.nodes.process import fastdds_profile_to_use
from rcl_interfaces.msg import Parameter, ParameterEvent, ParameterType, ParameterValue
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import (
    DurabilityPolicy, HistoryPolicy, qos_profile_parameter_events, QoSProfile, ReliabilityPolicy)
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

RELIABLE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                      reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
TS_NS = 100_000
"""The paper's sample time [ns]."""
FORGED_SAMPLES = range(1000, 1200)
PROFILE = Path(__file__).with_name('fastdds_impostor.xml')


def zero_controller(node, counter) -> None:
    commands = node.create_publisher(JointState, 'joint_commands', RELIABLE)
    efforts = node.create_publisher(Float64MultiArray, 'effort_controller/commands', RELIABLE)
    heard = []

    def lead() -> None:
        if not heard:
            commands.publish(JointState(name=['joint1', 'joint2'], effort=[0.0, 0.0]))
            counter[0] += 1
    node.create_timer(0.1, lead)

    def answer(state: JointState) -> None:
        heard.append(True)
        command = JointState(name=list(state.name), effort=[0.0] * len(state.name))
        command.header = state.header
        commands.publish(command)
        efforts.publish(Float64MultiArray(data=[0.0, 0.0]))
        counter[0] += 1
    node.create_subscription(JointState, 'joint_states', answer, RELIABLE)
    node.create_subscription(Clock, '/clock', lambda message: None, RELIABLE)
    node.create_subscription(DiagnosticArray, 'dsmc_plant/mass_change', lambda message: None,
                             LATCHED)


def mirror_plant(node, counter) -> None:
    publisher = node.create_publisher(JointState, 'joint_states', RELIABLE)
    mirrored: set[tuple[int, int]] = set()
    first = JointState(name=['joint1', 'joint2'], position=[1.3, 0.8],
                       velocity=[0.6283185307179586, 0.0], effort=[0.0, 0.0])

    def lead() -> None:
        publisher.publish(first)
        counter[0] += 1
    node.create_timer(0.02, lead)

    def mirror(state: JointState) -> None:
        stamp = (state.header.stamp.sec, state.header.stamp.nanosec)
        if (stamp in mirrored or len(state.position) != 2
                or list(state.position) == list(first.position)):
            return  # its own message, or one already mirrored
        mirrored.add(stamp)
        state.position[0] += 0.3
        publisher.publish(state)
        counter[0] += 1
    node.create_subscription(JointState, 'joint_states', mirror, RELIABLE)


def _double(name: str, value: float) -> Parameter:
    return Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                     double_value=value))


def strangers(node, counter) -> None:
    states = node.create_publisher(JointState, 'joint_states', RELIABLE)
    mass = node.create_publisher(DiagnosticArray, 'dsmc_plant/mass_change', LATCHED)
    events = node.create_publisher(ParameterEvent, '/parameter_events',
                                   qos_profile_parameter_events)
    diagnostics = node.create_publisher(DiagnosticArray, '/diagnostics', RELIABLE)
    event = DiagnosticArray(status=[DiagnosticStatus(
        name='dsmc_plant/payload', message='mass change (service)', hardware_id='dsmc_ros',
        values=[KeyValue(key='m1', value='50.0'), KeyValue(key='m2', value='1.0'),
                KeyValue(key='source', value='service'), KeyValue(key='sample', value='1000'),
                KeyValue(key='sim_time', value='0.1')])])
    event.header.stamp = Time(sec=0, nanosec=1000 * TS_NS)
    mass.publish(event)
    counter[0] += 1

    def publish() -> None:
        for k in FORGED_SAMPLES:
            state = JointState(name=['joint1', 'joint2'], position=[0.0, 0.0],
                               velocity=[0.0, 0.0], effort=[0.0, 0.0])
            state.header.stamp = Time(sec=k * TS_NS // 10**9, nanosec=k * TS_NS % 10**9)
            states.publish(state)
        events.publish(ParameterEvent(node='/dsmc_controller',
                                      new_parameters=[_double('epsilon', 3.0)]))
        events.publish(ParameterEvent(node='/dsmc_plant',
                                      new_parameters=[_double('sample_time', 2e-4)]))
        status = DiagnosticArray(status=[DiagnosticStatus(
            name='dsmc_plant', message='running', hardware_id='dsmc_ros',
            values=[KeyValue(key=key, value=value) for key, value in (
                ('mode', 'realtime'), ('states', '999999'), ('deadline_misses', '0'),
                ('latency_p50_us', '1.0'), ('latency_p99_us', '1.0'),
                ('latency_max_us', '1.0'), ('jitter_p50_us', '1.0'), ('sample', '999999'))])])
        diagnostics.publish(status)
        counter[0] += len(FORGED_SAMPLES) + 3
    node.create_timer(0.5, publish)


FLOOD_SIZE = 10_000
FLOOD_RATE = 7500.0
FLOOD_TRIGGER = 50
"""The flood starts once the loop's state of this sample (or a later one) is heard."""
_STAMP = struct.Struct('<iI')  # the header's stamp, right after the 4-byte CDR header


def flooder(node, counter) -> None:
    publisher = node.create_publisher(JointState, 'joint_states', RELIABLE)
    bad = JointState(name=['joint1', 'joint2'], position=[math.nan, 0.8], velocity=[0.0, 0.0])
    bad.header.stamp = Time(sec=0, nanosec=TS_NS)  # sample 1: its own messages never trigger
    heard = [-1]
    started = threading.Event()

    def hear(data: bytes) -> None:  # raw: the flood heard back costs no deserialization
        sec, nanosec = _STAMP.unpack_from(data, 4)
        heard[0] = max(heard[0], (sec * 10**9 + nanosec) // TS_NS)
        if heard[0] >= FLOOD_TRIGGER:
            started.set()
    node.create_subscription(JointState, 'joint_states', hear, RELIABLE, raw=True)

    def flood() -> None:
        started.wait()
        deadline = time.monotonic() + 10.0  # matched with the controller and the tap (and itself)
        while publisher.get_subscription_count() < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
        begin = due = time.monotonic()
        while counter[0] < FLOOD_SIZE:
            for _ in range(10):  # in bursts of 10
                publisher.publish(bad)
            counter[0] += 10
            due += 10 / FLOOD_RATE
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.005:  # fell behind (descheduled): go on at the rate, never faster
                due = time.monotonic()
        seconds = time.monotonic() - begin
        print(f'impostor: flood ended at sample {heard[0]}, {FLOOD_SIZE} in {seconds:.2f} s',
              flush=True)
    threading.Thread(target=flood, daemon=True).start()


MODES = {'zero_controller': ('dsmc_controller', zero_controller),
         'mirror_plant': ('dsmc_plant', mirror_plant),
         'strangers': ('stranger', strangers),
         'flooder': ('flooder', flooder)}


def main() -> None:
    """Run the impostor of sys.argv[1] until SIGINT or SIGTERM."""
    name, build = MODES[sys.argv[1]]
    profile, _ = fastdds_profile_to_use(os.environ, Path.cwd(), PROFILE)
    if profile is not None:
        os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(profile)  # read when rclpy starts DDS
    rclpy.init()
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    node = rclpy.create_node(name)
    counter = [0]
    build(node, counter)
    print('impostor: ready', flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        print(f'impostor: sent {counter[0]}', flush=True)
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
