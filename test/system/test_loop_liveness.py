"""No silent zero torque, no run that waits forever: the loop's liveness, as a user runs it.

A realtime controller paused for 2 s comes back by resynchronising to the plant's newest
state; the plant's status turns ERROR while it applies zero torque; dsmc_bringup fails the run
naming how long the arm ran without answers. Plant and controller started by hand with other
sample times or other joints both stop within seconds, each with a line naming both values.
Each run has two busy loops beside it.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
import os
from pathlib import Path
import re
import signal
import sys
import time

from dsmc_ros.interface import EXIT_PEER_MISMATCH, parse_controller_done_line, parse_done_line
from harness.load import busy_loops
from harness.paths import PAPER, REALTIME, ROOT
from harness.processes import BringupProcess, descendants, LoggedProcess, node_env
import pytest

RUN_TIMEOUT = 240.0
"""Longest wait for one run [s]: generous, the machine is shared and may be loaded."""
MISMATCH_WITHIN = 30.0
"""Both nodes must have stopped this long after they were started [s] (seen: 2 to 4 s)."""


def wait_for(condition: Callable[[], bool], timeout: float = RUN_TIMEOUT) -> bool:
    """Poll condition() until it is true or timeout [s] passes; return condition()."""
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.05)
    return condition()


def child_pid(bringup: BringupProcess, node: str) -> int:
    """Return the pid of bringup's child that runs `node` ('controller', 'plant', ...)."""
    for pid in descendants(bringup.process.pid):
        try:
            command = Path(f'/proc/{pid}/cmdline').read_bytes().split(b'\0')
        except OSError:
            continue
        if any(part.endswith((f'{node}_node'.encode(), f'nodes.{node}'.encode()))
               or f'dsmc_ros.nodes.{node} import'.encode() in part for part in command):
            return pid
    raise AssertionError(f'no {node} among the children of dsmc_bringup')


def test_a_paused_realtime_controller_resynchronises_and_bringup_names_the_fallback(
        tmp_path: Path, ros_env: dict[str, str]) -> None:
    output = tmp_path / 'run'
    with busy_loops():
        bringup = BringupProcess(['--params', str(REALTIME), '--duration', '8.0',
                                  '--output', str(output), '--no-analyze'], ros_env,
                                 tmp_path / 'bringup.log')
        try:
            assert wait_for(lambda: re.search(r't = [2-9]\.', bringup.output()) is not None), (
                bringup.output())
            pid = child_pid(bringup, 'controller')
            bringup.children.add(pid)
            os.kill(pid, signal.SIGSTOP)
            time.sleep(2.0)
            os.kill(pid, signal.SIGCONT)
            assert wait_for(lambda: bringup.process.poll() is not None), bringup.output()
        finally:
            code = bringup.stop(signal.SIGKILL)
    log = bringup.output()
    done = parse_done_line(log)
    controller_done = parse_controller_done_line(log)
    assert done is not None and controller_done is not None, log[-4000:]
    # the controller came back: it resynchronised instead of rejecting every later state
    assert int(controller_done.fields['resyncs']) >= 1, log[-4000:]
    states = done.count('states')
    assert done.count('answers') >= states - 2.6 / 1e-3, log[-4000:]  # answered after it
    # zero torque for about the pause less command_timeout (was 4.9 s), not to the end
    zero = done.count('zero_torque_samples')
    assert 1.0 / 1e-3 <= zero <= 2.5 / 1e-3, log[-4000:]
    longest = float(done.fields['longest_fallback_s'])
    assert 1.5 <= longest <= 3.0, log[-4000:]
    # and the run is a failure that names it, not "every sample"
    assert code == 1, log[-4000:]
    assert re.search(r"dsmc_bringup: error: the arm ran \d\.\d{3} s without the controller's "
                     r'answers \(longest stretch, beyond command_timeout 0\.5 s\)', log), (
        log[-4000:])


def node(name: str, module: str, params: Path, arguments: Sequence[str],
         env: dict[str, str], log_dir: Path) -> LoggedProcess:
    """Start a node as `ros2 run` would, with its own params file and overrides."""
    return LoggedProcess(name, [sys.executable, '-m', module, '--ros-args', '--params-file',
                                str(params), *arguments], ROOT, env, log_dir)


@pytest.mark.parametrize('params, controller_arguments, expected', [
    (PAPER, ['-p', 'sample_time:=0.001'],
     'sample_time differs: dsmc_plant 0.0001 s, dsmc_controller 0.001 s'),
    (REALTIME, ['-p', 'sample_time:=0.0005'],
     'sample_time differs: dsmc_plant 0.001 s, dsmc_controller 0.0005 s'),
    (PAPER, ['-p', 'joints:=[joint1, elbow]'],
     'joints differ: dsmc_plant [joint1, joint2], dsmc_controller [joint1, elbow]'),
    (PAPER, ['-p', 'torque_limit:=1000.0'],
     'the controller may command more torque than the plant accepts: joint1 dsmc_controller '
     'torque_limit 1000 N m > dsmc_plant torque_limit 200 N m'),
], ids=['lockstep_sample_time', 'realtime_sample_time', 'joints', 'torque_limit'])
def test_separate_plant_and_controller_that_disagree_both_stop_naming_both_values(
        tmp_path: Path, ros_env: dict[str, str], params: Path,
        controller_arguments: list[str], expected: str) -> None:
    env = node_env(ros_env)
    with busy_loops():
        started = time.monotonic()
        controller = node('controller', 'dsmc_ros.nodes.controller', params,
                          controller_arguments, env, tmp_path)
        plant = node('plant', 'dsmc_ros.nodes.plant', params, ['-p', 'duration:=60.0'], env,
                     tmp_path)
        try:
            assert wait_for(lambda: not plant.running and not controller.running,
                            MISMATCH_WITHIN), (plant.output()[-2000:],
                                               controller.output()[-2000:])
            took = time.monotonic() - started
        finally:
            codes = (plant.stop(), controller.stop())
    assert codes == (EXIT_PEER_MISMATCH, EXIT_PEER_MISMATCH), (
        plant.output()[-2000:], controller.output()[-2000:])
    for process in (plant, controller):
        line = f'dsmc_{process.name}: error {expected}'
        assert line in process.output(), process.output()[-2000:]
    print(f'both stopped {took:.1f} s after they were started')
