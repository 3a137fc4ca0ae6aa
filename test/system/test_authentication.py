"""Know your peer: impostors started before the real nodes, strangers on the recorded topics.

Issue 21's rows, with processes as a user runs them. Under dsmc_bringup every loop message
carries the run key's tag (docs/fault-tolerance.md): a node named like the peer that started
first is never bound, and what strangers publish on the recorded topics is recorded but left
out of the counts and the analysis. Without a key a node that sees two candidate peers binds
neither. No timing assertions: the machine is shared.
"""
from __future__ import annotations

import json
from pathlib import Path
import re
import signal
import subprocess
import sys
import time
from typing import Any

from dsmc_ros.bag import read_bag
from dsmc_ros.core.simulation import simulate
from dsmc_ros.interface import (
    DIAGNOSTICS, EXIT_CONFIG, EXIT_START_TIMEOUT, JOINT_COMMANDS, JOINT_STATES, parse_done_line,
    ROLE_CONTROLLER, ROLE_PLANT, SIGNED_BY, Topic)
from dsmc_ros.params import load_scenario
from dsmc_ros.results.metrics import compute_metrics
from dsmc_ros.runkey import KEY_FILE_NAME, purpose, read_key_file, Tagger, write_key_file
from harness.paths import PAPER, REALTIME, ROOT
from harness.processes import LoggedProcess, node_env, NodeProcess
import pytest

DURATION = 0.3
RUN_TIMEOUT = 300.0
"""Longest wait for one run [s]: generous, the machine is shared and may be loaded."""
IMPOSTORS = ROOT / 'test' / 'harness' / 'impostors.py'


def wait_for(condition, timeout: float = RUN_TIMEOUT) -> bool:
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.1)
    return condition()


def start_impostor(mode: str, env: dict[str, str], log_dir: Path) -> LoggedProcess:
    """Start an impostor of test/harness/impostors.py and wait until its node exists."""
    impostor = LoggedProcess(mode, [sys.executable, str(IMPOSTORS), mode], ROOT, env, log_dir)
    assert wait_for(lambda: 'impostor: ready' in impostor.output() or not impostor.running,
                    timeout=60.0), impostor.output()
    assert impostor.running, impostor.output()
    return impostor


def sent(impostor: LoggedProcess) -> int:
    match = re.search(r'impostor: sent (\d+)', impostor.output())
    return int(match[1]) if match else 0


def run_bringup(run: Path, domain_id: int, env: dict[str, str]) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, '-m', 'dsmc_ros.cli.bringup', '--params', str(PAPER), '--duration',
         str(DURATION), '--domain-id', str(domain_id), '--output', str(run)],
        env=env, cwd=run.parent, capture_output=True, text=True, timeout=RUN_TIMEOUT)


def _numbers(tree, prefix=''):
    if isinstance(tree, dict):
        for key, value in tree.items():
            if key not in ('events', 'loop', 'authentication'):
                yield from _numbers(value, f'{prefix}{key}.')
    elif isinstance(tree, (int, float)) and not isinstance(tree, bool):
        yield prefix.rstrip('.'), float(tree)


def assert_metrics_are_dsmc_sims(metrics: dict) -> None:
    """Check that the recorded run's metrics are those of dsmc_sim (RMS e, sigma, torques)."""
    plant, controller = load_scenario(PAPER)
    expected = json.loads(json.dumps(compute_metrics(
        simulate(plant, controller, duration=DURATION).trajectory)))
    got, want = dict(_numbers(metrics)), dict(_numbers(expected))
    assert got.keys() == want.keys()
    for key, value in want.items():
        assert got[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
    assert metrics['loop']['replay_max_deviation'] == 0.0


def strangers_in_summary(output: str) -> dict[str, int]:
    """Return {topic: messages} of the summary's strangers line (the recorder's counts)."""
    line = re.search(r'strangers   (.*): messages without', output)
    assert line is not None, output[-3000:]
    return {topic: int(count.replace(',', ''))
            for count, topic in re.findall(r'([\d,]+) on (\S+?)(?:,|$)', line[1])}


def final_status(bag: Path, node: str) -> dict[str, str]:
    """Return the values of the last /diagnostics status of `node` in the bag."""
    values: dict[str, str] = {}
    for _, message in read_bag(bag, topics=['/diagnostics'])['/diagnostics']:
        for status in message.status:
            if status.name == node:
                values = {kv.key: kv.value for kv in status.values}
    return values


def strangers_while_running(run: Path, topic: Topic, listener: str) -> tuple[int, list[Any]]:
    """Return the bag's messages on `topic` without the run's tag: how many, and those heard.

    Those heard: recorded after the plant's first state and before the final status of the
    run's node of role `listener` (its last signed one on /diagnostics), so that node was
    taking `topic` all along. An impostor's answers from the backlog of its own queue, which it
    works off after the loop has ended on a busy machine, come after it: no node of the run
    hears them, only the recorder while it drains. By the bag's receive times.
    """
    tagger = Tagger(read_key_file(run / KEY_FILE_NAME))
    bag_topic = topic.absolute
    data = read_bag(run / 'bag', topics=sorted({bag_topic, JOINT_STATES.absolute,
                                                DIAGNOSTICS.absolute}))
    start = min(bag_ns for bag_ns, message in data[JOINT_STATES.absolute]
                if tagger.verify(purpose(JOINT_STATES.name, ROLE_PLANT), message))
    end = max(bag_ns for bag_ns, message in data[DIAGNOSTICS.absolute]
              if tagger.verify(purpose(DIAGNOSTICS.name, listener), message))
    prefix = purpose(topic.name, SIGNED_BY[topic.name])
    strangers = [(bag_ns, message) for bag_ns, message in data[bag_topic]
                 if not tagger.verify(prefix, message)]
    return len(strangers), [message for bag_ns, message in strangers if start <= bag_ns <= end]


def test_a_zero_torque_dsmc_controller_started_before_bringup_is_never_bound(
        tmp_path: Path, ros_env: dict[str, str], fresh_domain_id: int) -> None:
    """Issue 21: it used to get all 20,000 samples (zero torque, RMS e 1.42 rad, exit 0)."""
    impostor = start_impostor('zero_controller', ros_env, tmp_path)
    try:
        completed = run_bringup(tmp_path / 'run', fresh_domain_id, ros_env)
    finally:
        impostor.stop(signal.SIGINT)
    output = completed.stdout + completed.stderr
    assert completed.returncode == 0, output[-4000:]
    assert sent(impostor) > 0, impostor.output()  # it did answer the real plant's states
    metrics = json.loads((tmp_path / 'run' / 'analysis' / 'metrics.json').read_text())
    assert_metrics_are_dsmc_sims(metrics)  # the real loop ran: RMS e as dsmc_sim's
    timing = metrics['loop']['timing']  # the plant's final status
    recorded, heard_messages = strangers_while_running(tmp_path / 'run', JOINT_COMMANDS,
                                                       ROLE_PLANT)
    heard = len(heard_messages)
    # its commands were refused: by their tag until the real controller was bound (if any
    # came before: a race with the real controller), then by their publisher; each one the
    # plant heard (those queued when it stopped taking are left out: at most a few)
    assert heard > 0 and timing['command_auth'] + timing['command_publisher'] > heard // 2, (
        timing, heard)
    # (command timeouts may happen at the start: the impostor's publisher counts as the
    # controller the plant waits for, and the real one may be slower to come)
    assert 'rejected (command_auth' in output or 'rejected (command_publisher' in output
    # the recorder kept its commands (evidence) and counted them apart, so did the analysis
    count = strangers_in_summary(output)['/joint_commands']
    assert count == recorded >= heard
    assert metrics['authentication']['ignored']['/joint_commands'] == count


def test_a_dsmc_plant_mirroring_states_started_before_the_real_plant_is_never_answered(
        tmp_path: Path, ros_env: dict[str, str], fresh_domain_id: int) -> None:
    """Issue 21: with q1 + 0.3 rad it was bound, and all 20,001 real states were rejected."""
    impostor = start_impostor('mirror_plant', ros_env, tmp_path)
    try:
        completed = run_bringup(tmp_path / 'run', fresh_domain_id, ros_env)
    finally:
        impostor.stop(signal.SIGINT)
    output = completed.stdout + completed.stderr
    assert completed.returncode == 0, output[-4000:]
    assert sent(impostor) > 0, impostor.output()
    metrics = json.loads((tmp_path / 'run' / 'analysis' / 'metrics.json').read_text())
    assert_metrics_are_dsmc_sims(metrics)  # the controller answered the real plant only
    status = final_status(tmp_path / 'run' / 'bag', 'dsmc_controller')
    rejected = int(status['joint_states_auth']) + int(status['joint_states_publisher'])
    recorded, heard_messages = strangers_while_running(tmp_path / 'run', JOINT_STATES,
                                                       ROLE_CONTROLLER)
    heard = len(heard_messages)
    assert int(status['joint_states_auth']) > 0 and rejected > heard // 2, (status, heard)
    assert status['bound_plant'] == '/dsmc_plant'
    assert metrics['authentication']['ignored']['/joint_states'] == recorded >= heard > 0
    # the controller heard the impostor's copies of the run's states (a later stamp than the
    # initial state's, which its own leading message has), not only its leading message
    copies_heard = sum(message.header.stamp.sec + message.header.stamp.nanosec > 0
                       for message in heard_messages)
    assert copies_heard > 0, (heard, impostor.output())


def test_strangers_on_the_recorded_topics_are_recorded_counted_and_left_out(
        tmp_path: Path, ros_env: dict[str, str], fresh_domain_id: int,
        capsys: pytest.CaptureFixture[str]) -> None:
    """Issue 21: q = (0, 0) states, m1 = 50 kg, epsilon 3.0, sample_time, a forged status."""
    stranger = start_impostor('strangers', ros_env, tmp_path)
    try:
        completed = run_bringup(tmp_path / 'run', fresh_domain_id, ros_env)
    finally:
        stranger.stop(signal.SIGINT)
    output = completed.stdout + completed.stderr
    assert completed.returncode == 0, output[-4000:]
    run = tmp_path / 'run'
    bag = run / 'bag'
    metrics = json.loads((run / 'analysis' / 'metrics.json').read_text())
    assert_metrics_are_dsmc_sims(metrics)  # results of a clean run
    assert [event['kind'] for event in metrics['events']] == ['mass']  # the initial masses
    timing = metrics['loop']['timing']
    assert timing['mode'] == 'lockstep' and timing['states'] == round(DURATION / 1e-4) + 1
    # the strangers are in the bag, and counted
    ignored = metrics['authentication']['ignored']
    for topic in ('/joint_states', '/dsmc_plant/mass_change', '/parameter_events',
                  '/diagnostics'):
        assert ignored.get(topic, 0) > 0, (topic, ignored)
    for line in ("not from the run's plant were ignored", 'on /parameter_events'):
        assert line in output
    # the bag check counted the run's stamps only (no forged 999,999 states held it up)
    assert 'every sample the plant published, and every answer it took' in output
    assert 'strangers   ' in output

    # without the key: said plainly, and the conflicts are found
    from dsmc_ros.cli.analyze import main as analyze_main
    assert analyze_main([str(bag), '--output', str(tmp_path / 'unkeyed'), '--params',
                         str(PAPER)]) == 0
    err = capsys.readouterr().err
    assert 'the bag cannot be authenticated' in err
    unkeyed = json.loads((tmp_path / 'unkeyed' / 'metrics.json').read_text())
    conflicts = unkeyed['authentication']['conflicts']
    assert unkeyed['authentication']['key'] is False
    assert conflicts['/joint_states']['messages'] > 0
    assert 'epsilon = 3.0' in ' '.join(conflicts['/parameter_events']['examples'])
    assert 'no parameter change of the plant says so' in ' '.join(
        conflicts['/dsmc_plant/mass_change']['examples'])
    assert 'realtime' in ' '.join(conflicts['/diagnostics']['examples'])
    # and the replay check, which the q = (0, 0) states break, warns
    assert unkeyed['loop']['replay_within_tolerance'] is False
    assert 'the replay check deviates by' in err


def test_without_a_key_two_candidate_controllers_are_refused_and_said(
        tmp_path: Path, ros_env: dict[str, str]) -> None:
    """No key: a zero-torque dsmc_controller beside the real one; the plant binds neither."""
    env = node_env(ros_env)
    controller = NodeProcess('controller', 'dsmc_ros.nodes.controller', [], env, tmp_path)
    impostor = start_impostor('zero_controller', ros_env, tmp_path)
    plant = NodeProcess('plant', 'dsmc_ros.nodes.plant',
                        ['-p', f'duration:={DURATION!r}', '-p', 'start_subscribers:=2'], env,
                        tmp_path)
    try:
        assert wait_for(lambda: 'binding neither until only one is left' in plant.output()
                        or not plant.running), plant.output()
        log = plant.output()
        line = next(line for line in log.splitlines() if 'binding neither until' in line)
        assert '2 publishers of nodes named dsmc_controller' in line
        assert line.count('gid ') == 2 and f'pid {controller.pid & 0xFFFF}' in line
        assert plant.running  # it waits, holding simulation time, and applies neither
        assert 'progress t=' not in log
        impostor.stop(signal.SIGINT)  # one is left: the plant binds it and runs
        assert plant.process.wait(RUN_TIMEOUT) == 0, plant.output()
    finally:
        impostor.stop(signal.SIGKILL)
        plant.stop(signal.SIGKILL)
        controller.stop(signal.SIGINT)
    done = parse_done_line(plant.output())
    assert done is not None and done.samples == round(DURATION / 1e-4)
    assert 'one publisher of dsmc_controller is left' in plant.output()


def test_a_realtime_plant_facing_two_candidates_names_them_when_it_gives_up(
        tmp_path: Path, ros_env: dict[str, str]) -> None:
    """No key, realtime: neither controller is bound, so sample 0 is never answered (exit 4)."""
    env = node_env(ros_env)
    realtime = ['--params-file', str(REALTIME)]
    controller = NodeProcess('controller', 'dsmc_ros.nodes.controller', realtime, env, tmp_path)
    impostor = start_impostor('zero_controller', ros_env, tmp_path)
    plant = NodeProcess('plant', 'dsmc_ros.nodes.plant',
                        realtime + ['-p', 'start_timeout:=4.0', '-p', 'start_subscribers:=2'],
                        env, tmp_path)
    try:
        code = plant.process.wait(RUN_TIMEOUT)
    finally:
        impostor.stop(signal.SIGKILL)
        plant.stop(signal.SIGKILL)
        controller.stop(signal.SIGINT)
    log = plant.output()
    assert code == EXIT_START_TIMEOUT, log[-3000:]
    line = next(line for line in log.splitlines() if 'was not answered within' in line)
    assert '2 publishers of /joint_commands named dsmc_controller and no run key' in line, line
    assert 'give both nodes a run key' in line and 'same sample_time' not in line, line


def test_a_bad_key_file_stops_each_node_with_exit_code_2_in_one_line(
        tmp_path: Path, ros_env: dict[str, str]) -> None:
    env = node_env(ros_env)
    readable = tmp_path / 'shared.key'
    write_key_file(readable)
    readable.chmod(0o644)
    for module, node in (('dsmc_ros.nodes.plant', 'dsmc_plant'),
                         ('dsmc_ros.nodes.controller', 'dsmc_controller'),
                         ('dsmc_ros.nodes.recorder', 'dsmc_recorder')):
        for path, cause in ((tmp_path / 'missing.key', 'does not exist'),
                            (readable, 'is open to group or others (mode 0644)')):
            extra = [f'bag_path:={tmp_path / "bag"}'] if node == 'dsmc_recorder' else []
            process = NodeProcess(f'{node}_{path.stem}', module,
                                  ['-p', f'key_file:={path}'] + [
                                      item for value in extra for item in ('-p', value)],
                                  env, tmp_path)
            try:
                code = process.process.wait(RUN_TIMEOUT)
            finally:
                process.stop(signal.SIGKILL)
            errors = [line for line in process.output().splitlines()
                      if line.startswith(f'{node}: error')]
            assert code == EXIT_CONFIG and errors == [
                f'{node}: error key file {path} {cause}' + (
                    f': chmod 600 {path}' if path == readable else '')], process.output()
            assert 'Traceback' not in process.output()
    assert not (tmp_path / 'bag').exists()
