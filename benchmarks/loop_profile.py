#!/usr/bin/env python3
"""Where a lockstep sample goes: the wall time of each step of the loop, per sample, per side.

    python benchmarks/loop_profile.py [--samples 10000] [--key] [--record] [--params FILE]

Runs `dsmc_plant` and `dsmc_controller` as two processes (the lockstep loop of the params
file, on a ROS_DOMAIN_ID of its own; with --record also `dsmc_recorder`, untimed, as
dsmc_bringup runs it) with a timer around each call below, installed in each
process before its node starts: `time.perf_counter` before and after (about 0.3 us per call,
included in the figures). Printed per side: the calls, how many per sample, and their wall
time per sample, which is what each guarantee of the loop costs:

- waiting for the peer (`WaitSet.wait`), publishing (`Publisher.publish`), the take with the
  publisher's GID (`PublisherTake.take`), reading the message (`JointStateReader.read`, and
  rclpy's `deserialize_message` for a layout not known yet);
- the publisher binding (`PeerBinding.admit`, `confirm`), the run key (`NodeKey.verify`,
  `joint_state_tag`, `sign`, `effort_label`), the plausibility checks (the controller's
  `StateInput.read` and `classify`, the plant's `CommandInput._read`);
- the plant's step (`ArmPlant.advance`: RK4 over the sample), the controller's answer (the
  reference rows and the law, `_answer` without its publishes);
- executor rounds (`SingleThreadedExecutor.spin_once`: services, the presence, diagnostics and
  watchdog timers).

Figures are wall times in the loop (each call runs after a wake-up, on a cold core), not in a
hot loop; compare them within one run. Both processes are stopped in every case.
"""
from __future__ import annotations

import argparse
import atexit
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
TIMED = {
    'wait': ('dsmc_ros.nodes.waitset', 'WaitSet', 'wait'),
    'publish': ('rclpy.publisher', 'Publisher', 'publish'),
    'take (with GID)': ('dsmc_ros.nodes.publisher_take', 'PublisherTake', 'take'),
    'read CDR': ('dsmc_ros.cdr.joint_state', 'JointStateReader', 'read'),
    'binding admit': ('dsmc_ros.nodes.binding', 'PeerBinding', 'admit'),
    'binding confirm': ('dsmc_ros.nodes.binding', 'PeerBinding', 'confirm'),
    'run key: verify': ('dsmc_ros.nodes.authentication', 'NodeKey', 'verify'),
    'run key: tag': ('dsmc_ros.nodes.authentication', 'NodeKey', 'joint_state_tag'),
    'run key: sign a message': ('dsmc_ros.nodes.authentication', 'NodeKey', 'sign'),
    'run key: effort label': ('dsmc_ros.nodes.authentication', 'NodeKey', 'effort_label'),
    'checks: state read': ('dsmc_ros.nodes.state_input', 'StateInput', 'read'),
    'checks: state classify': ('dsmc_ros.nodes.state_input', 'StateInput', 'classify'),
    'checks: command read': ('dsmc_ros.nodes.commands', 'CommandInput', '_read'),
    'plant step (RK4)': ('dsmc_ros.core.simulation', 'ArmPlant', 'advance'),
    'controller answer (with its publish)': ('dsmc_ros.nodes.controller', 'DsmcController',
                                             '_answer'),
    'executor round': ('rclpy.executors', 'SingleThreadedExecutor', 'spin_once'),
    '  in it: plant watchdog': ('dsmc_ros.nodes.plant', 'DsmcPlant', '_watch'),
    '  in it: controller watchdog': ('dsmc_ros.nodes.controller', 'DsmcController', '_watch'),
    '  in watchdogs: binding graph check': ('dsmc_ros.nodes.binding', 'PeerBinding',
                                            'check_graph'),
    '  in watchdogs: handshake check': ('dsmc_ros.nodes.handshake', 'Handshake', 'check'),
    '  in it: diagnostics publish': ('dsmc_ros.nodes.glue', 'Diagnostics', 'publish'),
    '  in it: presence announce': ('dsmc_ros.nodes.presence', 'Presence', 'announce'),
}
DESERIALIZE = ('dsmc_ros.nodes.state_input', 'dsmc_ros.nodes.commands')


def install(totals: dict[str, list[float]]) -> None:
    """Wrap every call of TIMED (and deserialize_message where the loop calls it)."""
    import importlib
    clock = time.perf_counter

    def timed(name: str, function: Any) -> Any:
        entry = totals.setdefault(name, [0, 0.0])

        def wrapper(*args: Any, **kwargs: Any) -> Any:
            started = clock()
            try:
                return function(*args, **kwargs)
            finally:
                entry[0] += 1
                entry[1] += clock() - started
        return wrapper

    for name, (module_name, class_name, method) in TIMED.items():
        owner = getattr(importlib.import_module(module_name), class_name, None)
        if owner is not None and hasattr(owner, method):
            setattr(owner, method, timed(name, getattr(owner, method)))
    from dsmc_ros.nodes import waitset
    busy = totals.setdefault('wait said: a timer or service is ready', [0, 0.0])
    plain_wait = waitset.WaitSet.wait

    def counted_wait(self: Any, timeout_ns: int) -> bool:
        ready = plain_wait(self, timeout_ns)
        if ready:
            busy[0] += 1
            if self._node is not None:
                names = {timer.handle.pointer: getattr(timer.callback, '__qualname__', '?')
                         for timer in self._node.timers}
                names.update({service.handle.pointer: service.srv_name
                              for service in self._node.services})
                for kind in ('timer', 'service'):
                    for pointer in self._wait_set.get_ready_entities(kind):
                        entry = totals.setdefault(f'  ready: {names.get(pointer, kind)}',
                                                  [0, 0.0])
                        entry[0] += 1
        return ready
    waitset.WaitSet.wait = counted_wait
    for module_name in DESERIALIZE:
        module = importlib.import_module(module_name)
        module.deserialize_message = timed('deserialize_message', module.deserialize_message)


def run_role(role: str, output: str, node_args: list[str]) -> int:
    """Child: time the node of `role` with `node_args`; write the totals to `output`."""
    totals: dict[str, list[float]] = {}
    install(totals)
    module = {'plant': 'dsmc_ros.nodes.plant', 'controller': 'dsmc_ros.nodes.controller'}[role]
    import importlib
    main = importlib.import_module(module).main
    started = time.perf_counter()

    def write() -> None:
        totals['(whole run)'] = [1, time.perf_counter() - started]
        Path(output).write_text(json.dumps(totals))
    atexit.register(write)
    return int(main([role] + node_args) or 0)


def table(name: str, totals: dict[str, list[float]], samples: int) -> None:
    """Print one side's figures per sample."""
    print(f'{name} ({samples} samples, {1e6 * totals["(whole run)"][1] / samples:.0f} us per '
          'sample in all, start and stop included):')
    for call, (count, seconds) in sorted(totals.items(), key=lambda item: -item[1][1]):
        if count and call != '(whole run)':
            print(f'  {call:40s} {count / samples:5.2f} calls  {1e6 * seconds / samples:8.1f} us')


def main() -> int:
    """Run plant and controller with the timers; print where a sample goes."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--samples', type=int, default=10_000)
    parser.add_argument('--params', type=Path, default=ROOT / 'config' / 'paper.yaml')
    parser.add_argument('--key', action='store_true', help='with a run key (key_file)')
    parser.add_argument('--record', action='store_true',
                        help='with recorder_node too, as dsmc_bringup runs it (not timed)')
    parser.add_argument('--domain', type=int, default=30 + os.getpid() % 20)
    parser.add_argument('--role', choices=('plant', 'controller'), help=argparse.SUPPRESS)
    parser.add_argument('--output', help=argparse.SUPPRESS)
    args, node_args = parser.parse_known_args()
    if args.role:
        return run_role(args.role, args.output, node_args)
    sys.path.insert(0, str(ROOT / 'benchmarks'))
    from ros_loop import sample_time_of  # the same Ts reading as the loop benchmark
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
    with tempfile.TemporaryDirectory() as scratch:
        params = ['--ros-args', '--params-file', str(args.params)]
        if args.key:
            key = Path(scratch) / 'run.key'
            subprocess.run([sys.executable, '-m', 'dsmc_ros.runkey', str(key)],
                           check=True, env=env, capture_output=True)
            params += ['-p', f'key_file:={key}']
        me = [sys.executable, str(Path(__file__).resolve())]
        recorder = None
        if args.record:
            recorder = subprocess.Popen(
                [sys.executable, '-m', 'dsmc_ros.nodes.recorder'] + params
                + ['-p', f'bag_path:={Path(scratch) / "bag"}', '-p', 'storage:=mcap'],
                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            params = params + ['-p', 'start_subscribers:=2']
        outputs = {role: str(Path(scratch) / f'{role}.json') for role in ('plant', 'controller')}
        controller = subprocess.Popen(
            me + ['--role', 'controller', '--output', outputs['controller']] + params, env=env,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            duration = args.samples * sample_time_of(args.params)
            plant = subprocess.run(
                me + ['--role', 'plant', '--output', outputs['plant']] + params
                + ['-p', f'duration:={duration!r}'],
                env=env, capture_output=True, text=True, timeout=1800)
        finally:
            for process in (controller, recorder):
                if process is None:
                    continue
                process.send_signal(signal.SIGINT)
                try:
                    process.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait()
        if plant.returncode != 0:
            print(f'plant failed ({plant.returncode}): {plant.stderr[-2000:]}')
            return 1
        for role in ('plant', 'controller'):
            table(role, json.loads(Path(outputs[role]).read_text()), args.samples)
    return 0


if __name__ == '__main__':
    sys.exit(main())
