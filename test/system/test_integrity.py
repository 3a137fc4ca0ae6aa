"""Loop integrity with processes, as a user runs them.

A duplicate node, a loaded machine, a paused recorder, a flood from another process, and every
stop signal ending in exit code 0.
"""
from __future__ import annotations

from pathlib import Path
import re
import signal
import subprocess
import sys
import time

from dsmc_ros.bag import message_counts
from dsmc_ros.interface import EXIT_DUPLICATE_NODE, parse_controller_done_line, parse_done_line
from harness.load import busy_loops
from harness.paths import REALTIME
from harness.processes import BringupProcess, node_env, NodeProcess
import pytest

RUN_TIMEOUT = 240.0
"""Longest wait for one run [s]: generous, the machine is shared and may be loaded."""


def wait_for(condition, timeout: float = RUN_TIMEOUT, period: float = 0.1) -> bool:
    """Poll condition() until it is true or timeout [s] passes; return condition()."""
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        time.sleep(period)
    return condition()


def rss_kib(pid: int) -> int:
    """Return the resident set size of process `pid` [KiB]."""
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1])
    raise AssertionError(f'no VmRSS for {pid}')


def progressed(process: NodeProcess, samples: int) -> bool:
    """Return True once the plant's progress lines report at least `samples` samples."""
    times = [float(m) for m in re.findall(r'progress t=([0-9.]+)/', process.output())]
    return bool(times) and times[-1] / 1e-4 >= samples


def test_a_second_controller_of_the_same_name_refuses_to_start(
        tmp_path: Path, ros_env: dict[str, str]) -> None:
    """Attack 3: a second controller_node started by mistake."""
    env = node_env(ros_env)
    plant = NodeProcess('plant', 'dsmc_ros.nodes.plant', ['-p', 'duration:=3.0'], env, tmp_path)
    first = NodeProcess('controller', 'dsmc_ros.nodes.controller', [], env, tmp_path)
    second = None
    try:
        assert wait_for(lambda: progressed(plant, 2000)), plant.output()
        second = NodeProcess('controller_b', 'dsmc_ros.nodes.controller', [], env, tmp_path)
        assert second.process.wait(RUN_TIMEOUT) == EXIT_DUPLICATE_NODE, second.output()
        assert ('dsmc_controller: error another node named /dsmc_controller is running (pid '
                f'{first.process.pid} on host') in second.output()
        assert plant.process.wait(RUN_TIMEOUT) == 0, plant.output()
        assert first.running  # the first one kept running, and kept the loop
        done = parse_done_line(plant.output())
        assert done is not None and done.count('command_timeouts') == 0, plant.output()
    finally:
        for process in (second, plant):
            if process is not None:
                process.stop(signal.SIGKILL)
        assert first.stop(signal.SIGINT) == 0, first.output()
    answered = parse_controller_done_line(first.output())
    assert answered is not None and answered.answered == done.count('states')


def test_recorded_runs_on_a_loaded_machine_are_complete(tmp_path: Path,
                                                        ros_env: dict[str, str]) -> None:
    """Attack 4: 4 of 10 one-second recorded runs beside two busy loops lost their end."""
    with busy_loops(2):
        for run in range(4):
            output = tmp_path / f'run{run}'
            bringup = BringupProcess(
                ['--duration', '1.0', '--output', str(output), '--no-analyze'], ros_env,
                tmp_path / f'bringup{run}.log')
            code = bringup.stop(signal.SIGKILL) if not wait_for(
                lambda: bringup.process.poll() is not None) else bringup.process.wait()
            log = bringup.output()
            assert code == 0, log[-4000:]
            assert 'every sample the plant published, and every answer it took' in log
            counts = message_counts(output / 'bag')
            done = parse_done_line(log)
            assert counts['/joint_states'] >= done.count('states') == 10_001
            assert counts['/joint_commands'] >= 10_001


def test_a_paused_recorder_slows_the_lockstep_loop_and_loses_nothing(
        tmp_path: Path, ros_env: dict[str, str]) -> None:
    """Attack 6: the recorder stopped (SIGSTOP) for 5 s in the middle of a lockstep run."""
    output = tmp_path / 'run'
    bringup = BringupProcess(['--duration', '1.5', '--output', str(output), '--no-analyze'],
                             ros_env, tmp_path / 'bringup.log')
    recorder = None
    try:
        assert wait_for(lambda: 'ready pid=' in bringup.output()), bringup.output()
        recorder = int(re.search(r'dsmc_recorder: ready pid=(\d+)', bringup.output())[1])
        assert wait_for(lambda: 't = 0.1' in bringup.output() or 't = 0.2' in bringup.output())
        subprocess.run(['kill', '-STOP', str(recorder)], check=True)
        time.sleep(5.0)
        subprocess.run(['kill', '-CONT', str(recorder)], check=True)
        assert wait_for(lambda: bringup.process.poll() is not None), bringup.output()
    finally:
        if recorder is not None:
            subprocess.run(['kill', '-CONT', str(recorder)], check=False)
        code = bringup.stop(signal.SIGKILL)
    log = bringup.output()
    assert code == 0, log[-4000:]
    assert 'every sample the plant published, and every answer it took' in log
    assert message_counts(output / 'bag')['/joint_states'] >= 15_001


FLOODER = """
import math, sys, time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node('flooder')
publisher = node.create_publisher(
    JointState, 'joint_states', QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
while publisher.get_subscription_count() < 1:
    time.sleep(0.01)
bad = JointState(name=['joint1', 'joint2'], position=[math.nan, 0.8], velocity=[0.0, 0.0])
started = time.monotonic()
for sent in range(1, 10001):
    publisher.publish(bad)
    if sent % 10 == 0:
        time.sleep(max(started + sent / 7400.0 - time.monotonic(), 0.0))
print('sent', sent, 'in', round(time.monotonic() - started, 3), 's', flush=True)
"""


def test_a_flood_from_another_process_changes_nothing_and_leaves_memory_bounded(
        tmp_path: Path, ros_env: dict[str, str]) -> None:
    """Attack 5: 10,000 bad joint_states at 7,400/s from another process."""
    env = node_env(ros_env)
    controller = NodeProcess('controller', 'dsmc_ros.nodes.controller', [], env, tmp_path)
    plant = NodeProcess('plant', 'dsmc_ros.nodes.plant', ['-p', 'duration:=6.0'], env,
                        tmp_path)
    flooder = None
    try:
        assert wait_for(lambda: progressed(plant, 3000)), plant.output()
        before = rss_kib(controller.process.pid)
        flooder = subprocess.run([sys.executable, '-c', FLOODER], env=env,
                                 capture_output=True, text=True, timeout=RUN_TIMEOUT)
        assert 'sent 10000' in flooder.stdout, flooder.stderr[-2000:]
        after = rss_kib(controller.process.pid)
        assert plant.process.wait(RUN_TIMEOUT) == 0, plant.output()
        settled = rss_kib(controller.process.pid)
    finally:
        plant.stop(signal.SIGKILL)
        assert controller.stop(signal.SIGINT) == 0, controller.output()
    done = parse_done_line(plant.output())
    # no valid state was pushed out of the controller's queue: nothing had to be re-published
    assert done.count('command_timeouts') == 0 and done.count('republished_states') == 0
    assert done.count('states') == 60_001
    # the flood cost no lasting memory (Python and Fast DDS keep some pools: a few MiB)
    assert after - before < 8 * 1024 and settled - before < 8 * 1024, (before, after, settled)
    assert 'rejected (joint_states_publisher' in controller.output()


@pytest.mark.parametrize('params', ['paper', 'realtime'])
def test_every_stop_signal_ends_the_nodes_with_exit_code_0(
        params: str, tmp_path: Path, ros_env: dict[str, str]) -> None:
    """SIGINT and SIGTERM (Ctrl-C on `ros2 run`, a supervisor) stop every node cleanly."""
    env = node_env(ros_env)
    extra = ['--params-file', str(REALTIME)] if params == 'realtime' else []
    for attempt, stop_signal in enumerate([signal.SIGINT, signal.SIGTERM] * 3):
        logs = tmp_path / f'{attempt}'
        logs.mkdir()
        controller = NodeProcess('controller', 'dsmc_ros.nodes.controller', extra, env, logs)
        plant = NodeProcess('plant', 'dsmc_ros.nodes.plant', extra + ['-p', 'duration:=600.0'],
                            env, logs)
        try:
            assert wait_for(lambda: 'progress t=' in plant.output()), plant.output()
            time.sleep(0.2 * attempt)  # a stop at other moments of the loop
        finally:
            codes = (plant.stop(stop_signal), controller.stop(stop_signal))
        for name, code, process in (('plant', codes[0], plant),
                                    ('controller', codes[1], controller)):
            assert code == 0, f'{name} exited {code} on {stop_signal.name}: ' \
                f'{process.output()[-3000:]}'
            assert 'Traceback' not in process.output()
        assert parse_done_line(plant.output()) is not None
        assert parse_controller_done_line(controller.output()) is not None
