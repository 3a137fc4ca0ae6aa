"""The nodes' exit codes as `ros2 run` users meet them (docs/exit-codes.md, "The nodes").

Each node is started as a process. Codes 0 (a stop signal), 3 (divergence) and the recorder's
1 (a bag error) have their tests with the fault they answer; here: 2 (bad parameters) for each
node, 4 (the realtime plant's start timeout) and 5 (a second live node of a name) for each node.
"""
from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys
import time

from dsmc_ros import interface
from dsmc_ros.interface import EXIT_CONFIG, EXIT_DUPLICATE_NODE, EXIT_START_TIMEOUT
from harness.paths import PAPER, REALTIME, ROOT
from harness.processes import node_env, NodeProcess
from harness.ros import ros_context
import pytest
import rclpy
from sensor_msgs.msg import JointState

PROCESS_TIMEOUT = 60.0
"""Longest wait for a node process to start or exit [s] (the machine may be loaded)."""

MODULES = {'plant': 'dsmc_ros.nodes.plant', 'controller': 'dsmc_ros.nodes.controller',
           'recorder': 'dsmc_ros.nodes.recorder'}
NODE_NAMES = {'plant': interface.PLANT_NODE, 'controller': interface.CONTROLLER_NODE,
              'recorder': interface.RECORDER_NODE}


def run_node(node: str, arguments: list[str], env: dict[str, str],
             cwd: Path) -> subprocess.CompletedProcess[str]:
    """Run `python -m <node module> --ros-args ARGUMENTS` to its end."""
    return subprocess.run([sys.executable, '-m', MODULES[node], '--ros-args', *arguments],
                          cwd=cwd, env=node_env(env), capture_output=True, text=True,
                          timeout=PROCESS_TIMEOUT, stdin=subprocess.DEVNULL)


@pytest.mark.parametrize(('node', 'arguments', 'expected'), [
    ('plant', ['-p', 'm1:=-1.0'], 'dsmc_plant: error -p m1:=-1.0: dsmc_plant: m1 must be '
     '0.001 <= x <= 1000, got -1.0'),
    ('plant', ['-p', 'mode:=fast'], 'dsmc_plant: error -p mode:=fast: dsmc_plant: mode must be '
     "one of lockstep, realtime, got 'fast'"),
    ('controller', ['-p', 'epsilon:=0.0'], 'dsmc_controller: error -p epsilon:=0.0: '
     'dsmc_controller: epsilon must be 0 < x <= 100, got 0.0'),
    ('controller', ['--params-file', 'missing.yaml'], 'dsmc_controller: error cannot read '
     'params file missing.yaml: No such file or directory'),
    ('recorder', ['-p', 'queue_depth:=0'], 'dsmc_recorder: error -p queue_depth:=0: '
     'dsmc_recorder: queue_depth must be 1 <= x <= 100000, got 0'),
])
def test_a_node_given_bad_parameters_exits_2_with_one_line(
        node: str, arguments: list[str], expected: str, tmp_path: Path,
        ros_env: dict[str, str]) -> None:
    """Code 2: a bad override or params file, refused before rclpy starts, in one line."""
    result = run_node(node, arguments, ros_env, tmp_path)
    assert result.returncode == EXIT_CONFIG, result.stderr
    assert result.stderr.strip().splitlines() == [expected]
    assert 'Traceback' not in result.stdout + result.stderr


def test_a_node_given_a_fifo_or_a_device_as_params_file_exits_2_at_once(
        tmp_path: Path, ros_env: dict[str, str]) -> None:
    """plant_node --params-file FIFO hung forever; /dev/zero was read until memory ran out."""
    fifo = tmp_path / 'params.yaml'
    os.mkfifo(fifo)
    for node, path, kind in (('plant', fifo, 'a FIFO (named pipe)'),
                             ('controller', Path('/dev/zero'), 'a character device'),
                             ('recorder', fifo, 'a FIFO (named pipe)')):
        result = run_node(node, ['--params-file', str(path)], ros_env, tmp_path)
        assert result.returncode == EXIT_CONFIG, result.stderr
        assert result.stderr.strip().splitlines() == [
            f'{NODE_NAMES[node]}: error cannot read params file {path}: it is {kind}, not a '
            'regular file']


def test_a_realtime_plant_whose_sample_0_is_never_answered_exits_4(
        tmp_path: Path, ros_env: dict[str, str], fresh_domain_id: int) -> None:
    """Code 4: a 'controller' that subscribes and publishes commands but never answers."""
    plant = NodeProcess('plant', MODULES['plant'],
                        ['--params-file', str(REALTIME), '-p', 'start_timeout:=1.0'],
                        node_env(ros_env), tmp_path)
    try:
        with ros_context(fresh_domain_id) as context:
            silent = rclpy.create_node(interface.CONTROLLER_NODE, context=context)
            states: list[JointState] = []
            silent.create_subscription(JointState, interface.JOINT_STATES.name,
                                       states.append, 10)
            silent.create_publisher(JointState, interface.JOINT_COMMANDS.name, 10)
            executor = rclpy.executors.SingleThreadedExecutor(context=context)
            executor.add_node(silent)
            deadline = time.monotonic() + PROCESS_TIMEOUT
            while plant.running and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
            executor.shutdown()
            silent.destroy_node()
        code = plant.process.wait(PROCESS_TIMEOUT)
    finally:
        plant.stop()
    output = plant.output()
    assert code == EXIT_START_TIMEOUT, output
    assert ('dsmc_plant: error sample 0 was not answered within start_timeout (1 s): is the '
            'controller running with the same sample_time?') in output.splitlines()
    assert interface.parse_done_line(output).count('states') >= 1
    assert [state.header.stamp.sec * 10**9 + state.header.stamp.nanosec
            for state in states][:1] == [0], 'sample 0 was published'
    assert 'Traceback' not in output


@pytest.mark.parametrize('node', ['plant', 'controller', 'recorder'])
def test_a_second_node_of_a_name_exits_5_and_the_first_runs_on(
        node: str, tmp_path: Path, ros_env: dict[str, str]) -> None:
    """Code 5: `ros2 run` twice by mistake; the newer one names the running one and leaves."""
    env = node_env(ros_env)
    extra = [] if node != 'recorder' else ['-p', f'bag_path:={tmp_path / "bag_a"}']
    first = NodeProcess(f'{node}_a', MODULES[node], extra, env, tmp_path)
    try:
        # the profile line comes once rclpy runs; its first ~/_presence announcement follows
        deadline = time.monotonic() + PROCESS_TIMEOUT
        while ('Fast DDS profile' not in first.output() and first.running
               and time.monotonic() < deadline):
            time.sleep(0.1)
        time.sleep(1.0)
        second_extra = [] if node != 'recorder' else ['-p', f'bag_path:={tmp_path / "bag_b"}']
        second = run_node(node, ['--params-file', str(PAPER), *second_extra], ros_env, ROOT)
        assert second.returncode == EXIT_DUPLICATE_NODE, second.stdout + second.stderr
        name = NODE_NAMES[node]
        assert (f'{name}: error another node named /{name} is running (pid '
                f'{first.process.pid} on host') in second.stderr
        assert first.running, first.output()
    finally:
        code = first.stop()
    assert code == 0, first.output()
