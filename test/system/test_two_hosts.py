"""Two hosts: the plant and the controller in two network namespaces joined by a veth pair.

Each test makes its own pair of namespaces (`harness.netns.TwoHosts`) and runs the plant in one
and the controller in the other, as `ip netns exec <namespace> .venv/bin/plant_node --ros-args
--params-file ...`. Discovery and data go over the veth by UDP and nothing else
(`udp_between_hosts_env`); the veth's byte counters and the processes' open files show it.

- lockstep (config/paper.yaml, 0.3 s): the plant's states equal dsmc_sim's bit for bit;
- realtime (config/realtime.yaml, Ts = 1 ms, 2 s): the plant's timing figures (printed; run
  with -s to see them) are there and sane, and the loop kept up.

Creating namespaces needs root (CI runs as root); the tests skip where `ip netns add` is
refused. Every process a test starts is stopped and reaped by it, and its namespaces and veth
pair are removed, also when it fails.
"""
from __future__ import annotations

from collections.abc import Iterator, Sequence
import os
from pathlib import Path
import subprocess
import sys
import time

from dsmc_ros.core.simulation import simulate
from dsmc_ros.interface import (
    CONTROLLER_EXECUTABLE, parse_done_line, PLANT_EXECUTABLE, PLANT_NODE, PlantDone)
from dsmc_ros.params import load_scenario
from harness.netns import (
    fastdds_shared_memory, Host, LinkBytes, NamespacedProcess, NamespacesNotPermitted, TwoHosts)
from harness.paths import PAPER, ROOT
from harness.processes import node_env
from harness.realtime_rate import RealtimeRate
import numpy as np
import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

START_TIMEOUT = 120.0
"""Longest wait for a node process to come up [s] (a shared machine with 2 cores)."""
RUN_TIMEOUT = 300.0
"""Longest wait for the plant to finish its run [s]."""
TAP_TIMEOUT = 60.0
"""Longest wait for the tap to print the last state once the plant is done [s]."""
LOCKSTEP_DURATION = 0.3
"""Simulation time of the lockstep run [s]: 3,000 samples at Ts = 0.1 ms."""
REALTIME_DURATION = 2.0
"""Simulation (and wall) time of the realtime run [s]: 2,000 ticks at Ts = 1 ms."""
MAX_DEADLINE_MISS_SHARE = 0.2
"""Largest share of realtime ticks whose answer may miss its deadline (see the test)."""
STATE_TAP = ROOT / 'test' / 'harness' / 'state_tap.py'
"""A joint_states listener as a process of its own (the pytest process is on neither host)."""
TIMING_FIELDS = (
    'states', 'deadline_misses', 'late_answers', 'overruns', 'command_timeouts',
    'latency_p50_us', 'latency_p99_us', 'latency_max_us', 'jitter_p50_us', 'jitter_p99_us',
    'jitter_max_us', 'slip_s', 'realtime', 'memory')
"""The timing figures of the plant's final line that the realtime test reports."""


# --- hosts and processes ------------------------------------------------------------------

@pytest.fixture
def hosts() -> Iterator[TwoHosts]:
    """Yield two fresh network namespaces joined by a veth pair; remove them at the end."""
    try:
        pair = TwoHosts.create()
    except NamespacesNotPermitted as refused:
        pytest.skip(f'cannot create network namespaces: {refused}')
    try:
        yield pair
    finally:
        pair.remove()  # raises (an error of the test) if a namespace is left


@pytest.fixture
def processes(hosts: TwoHosts) -> Iterator[list[NamespacedProcess]]:
    """Yield a list for the processes a test starts; each is stopped and reaped at the end.

    It needs `hosts`, so pytest tears it down first: the processes end before their
    namespaces are deleted (a namespace with a process in it would live on).
    """
    started: list[NamespacedProcess] = []
    try:
        yield started
    finally:
        for process in reversed(started):
            process.stop()


def udp_between_hosts_env(ros_env: dict[str, str], peer: Host) -> dict[str, str]:
    """Return the environment of a node that talks to `peer` over the link by UDP only.

    - FASTDDS_BUILTIN_TRANSPORTS=UDPv4: Fast DDS's only transport is UDP over IPv4. Without it
      Fast DDS adds its shared-memory transport, and both namespaces see the same /dev/shm.
      (The nodes then leave their packaged Fast DDS profile out: `fastdds_profile_to_use`.)
    - ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET (the ROS default): rmw_fastrtps 8.4 (Jazzy) leaves
      Fast DDS's transports as they are, so the variable above holds. LOCALHOST replaces them
      by a shared-memory and a UDP transport of rmw_fastrtps's own (tried: the nodes found each
      other over the veth through their static peers, but had /dev/shm segments open); OFF
      admits no participant but the node's own and reads no static peers. SUBNET discovers by
      multicast on every interface but loopback: here the only one is the veth, so nothing
      leaves the namespace but over the link.
    - ROS_STATIC_PEERS=<the other host's address>: discovery announcements go to the peer by
      unicast too, as on a network that filters multicast; it does not rest on multicast alone.
    - No profile files, no ROS_LOCALHOST_ONLY (rcl still honours it, over all of the above),
      and the test's own ROS_DOMAIN_ID (`ros_env`).
    """
    env = node_env(ros_env)
    for variable in ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE',
                     'ROS_LOCALHOST_ONLY', 'RMW_FASTRTPS_USE_QOS_FROM_XML'):
        env.pop(variable, None)
    env['RMW_IMPLEMENTATION'] = 'rmw_fastrtps_cpp'
    env['FASTDDS_BUILTIN_TRANSPORTS'] = 'UDPv4'
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SUBNET'
    env['ROS_STATIC_PEERS'] = peer.address
    return env


def node_executable(name: str) -> Path:
    """Return the node executable `name` of this Python environment (.venv/bin)."""
    executable = Path(sys.executable).with_name(name)
    assert executable.is_file(), f'{executable} is missing: run tools/setup.sh'
    return executable


def start_node(processes: list[NamespacedProcess], name: str, host: Host, executable: str,
               params: Path, arguments: Sequence[str], env: dict[str, str],
               log_dir: Path) -> NamespacedProcess:
    """Start a node executable inside `host` with `--ros-args --params-file params ...`."""
    program = [str(node_executable(executable)), '--ros-args', '--params-file', str(params),
               *arguments]
    node = NamespacedProcess(name, host, program, env, log_dir)
    processes.append(node)
    return node


def start_plant(processes: list[NamespacedProcess], hosts: TwoHosts, params: Path,
                arguments: Sequence[str], ros_env: dict[str, str],
                log_dir: Path) -> NamespacedProcess:
    """Start the plant on the first host; return once its participant exists.

    Its Fast DDS participant is made before the node logs that it waits for its subscribers:
    from then on it has every transport it will have, and none may be shared memory.
    """
    plant = start_node(processes, 'plant', hosts.first, PLANT_EXECUTABLE, params, arguments,
                       udp_between_hosts_env(ros_env, hosts.second), log_dir)
    assert plant.wait_for_output('waiting for', START_TIMEOUT), plant.output()
    assert fastdds_shared_memory(plant.pid) == [], plant.output()
    return plant


def wait_for_plant(plant: NamespacedProcess) -> PlantDone:
    """Wait for the plant to exit 0; return its final report."""
    try:
        code = plant.process.wait(RUN_TIMEOUT)
    except subprocess.TimeoutExpired:
        raise AssertionError(f'the plant did not finish in {RUN_TIMEOUT:g} s:\n'
                             f'{plant.output()}') from None
    output = plant.output()
    reports = [report for report in map(parse_done_line, output.splitlines()) if report]
    assert code == 0 and reports and reports[-1].exit_code == 0, f'exit {code}:\n{output}'
    assert 'controller found: starting' in output, output
    return reports[-1]


def payload_bytes(message: JointState) -> int:
    """Return the size of `message` serialized (CDR, as it goes into an RTPS DATA) [bytes]."""
    return len(serialize_message(message))


JOINTS = ['joint1', 'joint2']
STATE_PAYLOAD = payload_bytes(JointState(name=JOINTS, position=[0.0] * 2, velocity=[0.0] * 2,
                                         effort=[0.0] * 2))
"""Bytes of one joint_states message, built as the plant builds it (stamp, names, 3 x 2)."""
COMMAND_PAYLOAD = payload_bytes(JointState(name=JOINTS, effort=[0.0] * 2))
"""Bytes of one joint_commands message, built as the controller builds it."""


def check_link_carried(grown: LinkBytes, states: int, answers: int) -> str:
    """Assert the plant's veth end carried at least the run's payload; return the figures.

    Sent: every state went to the other host; received: every answer came from it. The RTPS
    and UDP/IP headers, the acknowledgements and discovery come on top.
    """
    figures = (f'veth of the plant: sent {grown.sent} B (payload of {states} states: '
               f'{states * STATE_PAYLOAD} B), received {grown.received} B (payload of '
               f'{answers} answers: {answers * COMMAND_PAYLOAD} B)')
    assert grown.sent >= states * STATE_PAYLOAD, figures
    assert grown.received >= answers * COMMAND_PAYLOAD, figures
    return figures


def bits(values: Sequence[float]) -> list[str]:
    """Return the doubles as their exact hexadecimal text (-0.0 differs from 0.0 here)."""
    return [float(value).hex() for value in values]


def tapped_states(output: str, sample_time: float) -> dict[int, tuple[float, ...]]:
    """Return {sample: (q1, q2, dq1, dq2, effort1, effort2)} from the tap's output.

    A state the plant published twice (its lockstep watchdog re-publishes) must be the same.
    """
    states: dict[int, tuple[float, ...]] = {}
    for line in output.splitlines():
        if not line.startswith('state '):
            continue
        sec, nanosec, *values = line.split()[1:]
        sample = round((int(sec) + int(nanosec) * 1e-9) / sample_time)
        state = tuple(float(value) for value in values)
        assert bits(states.setdefault(sample, state)) == bits(state), (sample, line)
    return states


def wait_for_tapped_state(tap: NamespacedProcess, sample: int,
                          sample_time: float) -> dict[int, tuple[float, ...]]:
    """Wait until the tap has printed state `sample` (TAP_TIMEOUT); return every tapped state."""
    deadline = time.monotonic() + TAP_TIMEOUT
    while True:
        states = tapped_states(tap.output(), sample_time)
        if sample in states or not tap.running or time.monotonic() > deadline:
            return states
        time.sleep(0.05)


UDP_ERRORS = ('InErrors', 'RcvbufErrors', 'SndbufErrors')
"""UDP counters of a namespace that count datagrams lost in it (a full socket buffer)."""


def udp_errors_text(before: Sequence[dict[str, int]], after: Sequence[dict[str, int]]) -> str:
    """Return the growth of each host's UDP error counters over the run, as text.

    A reliable sample lost on the way holds back every later one of its writer until the
    writer resends it: for a loop that misses deadlines, these say whether the link lost any.
    """
    return 'UDP errors ' + ', '.join(
        f'host {label}: ' + ' '.join(f'{name}={after[index][name] - before[index][name]}'
                                     for name in UDP_ERRORS)
        for index, label in enumerate('ab'))


def load_average() -> str:
    return 'load average ' + ' '.join(f'{value:.2f}' for value in os.getloadavg())


# --- 1. lockstep ----------------------------------------------------------------------------

def test_lockstep_across_two_hosts_equals_dsmc_sim(
        hosts: TwoHosts, processes: list[NamespacedProcess], ros_env: dict[str, str],
        tmp_path: Path) -> None:
    plant_config, controller_config = load_scenario(PAPER)
    result = simulate(plant_config, controller_config, duration=LOCKSTEP_DURATION)
    samples = len(result.trajectory.t)
    before = hosts.first.link_bytes()
    # start_subscribers:=2: the plant also waits for the tap, so the tap sees every state
    plant = start_plant(processes, hosts, PAPER, [
        '-p', f'duration:={LOCKSTEP_DURATION}', '-p', 'start_subscribers:=2'], ros_env, tmp_path)
    # the tap is on the controller's host: it takes the states from the link, as the controller
    # does (the pytest process is on neither host and cannot listen)
    tap = NamespacedProcess('tap', hosts.second, [sys.executable, str(STATE_TAP)],
                            udp_between_hosts_env(ros_env, hosts.first), tmp_path)
    processes.append(tap)
    controller = start_node(processes, 'controller', hosts.second, CONTROLLER_EXECUTABLE,
                            PAPER, [], udp_between_hosts_env(ros_env, hosts.first), tmp_path)

    done = wait_for_plant(plant)
    assert done.samples == samples, done
    assert done.count('states') == samples + 1, done  # states 0..N
    # the plant waited until the tap acknowledged every state; the tap may still be printing
    states = wait_for_tapped_state(tap, samples, plant_config.sample_time)
    grown = hosts.first.link_bytes() - before
    for process in (controller, tap):
        assert fastdds_shared_memory(process.pid) == [], process.name

    assert sorted(states) == list(range(samples + 1)), 'a state is missing'
    # bit for bit: the plant and the controller run dsmc_sim's float operations in its order
    assert bits(states[samples][:4]) == bits(result.final_state), (
        states[samples], result.final_state)
    trajectory = result.trajectory
    assert np.array_equal([states[k][0:2] for k in range(samples)], trajectory.q)
    assert np.array_equal([states[k][2:4] for k in range(samples)], trajectory.dq)
    # the effort of state k+1 is the controller's answer to state k, held over [t_k, t_k+1)
    assert np.array_equal([states[k + 1][4:6] for k in range(samples)], trajectory.tau)
    figures = check_link_carried(grown, done.count('states'), samples)
    print(f'\ntwo hosts, lockstep: {samples} samples in {done.wall_time:.2f} s, answer latency '
          f'p50 {done.fields.get("latency_p50_us")} us, every state equal to dsmc_sim; '
          f'{figures}; {load_average()}')


# --- 2. realtime --------------------------------------------------------------------------

def test_realtime_across_two_hosts_keeps_up_and_reports_its_timing(
        hosts: TwoHosts, processes: list[NamespacedProcess], ros_env: dict[str, str],
        tmp_path: Path, realtime_rate: RealtimeRate) -> None:
    params = realtime_rate.params  # the Ts this machine keeps (harness.realtime_rate)
    plant_config, _ = load_scenario(params)
    ticks = round(REALTIME_DURATION / plant_config.sample_time)
    period_us = plant_config.sample_time * 1e6
    before = hosts.first.link_bytes()
    udp_before = [host.udp_counters() for host in hosts]
    plant = start_plant(processes, hosts, params, [
        '-p', f'duration:={REALTIME_DURATION}', '-p', f'start_timeout:={START_TIMEOUT}'],
        ros_env, tmp_path)
    controller = start_node(processes, 'controller', hosts.second, CONTROLLER_EXECUTABLE,
                            params, [], udp_between_hosts_env(ros_env, hosts.first), tmp_path)

    done = wait_for_plant(plant)
    grown = hosts.first.link_bytes() - before
    udp_errors = udp_errors_text(udp_before, [host.udp_counters() for host in hosts])
    assert fastdds_shared_memory(controller.pid) == [], controller.output()
    missing = [name for name in TIMING_FIELDS if name not in done.fields]
    assert not missing, f'{PLANT_NODE} final line without {missing}: {done}'
    timing = {name: done.fields[name] for name in TIMING_FIELDS}
    misses = done.count('deadline_misses')
    answered = done.samples - misses  # each in time, so each came over the link
    figures = (f'two hosts, realtime at Ts = {period_us:.0f} us: {done.samples} samples '
               f'in {done.wall_time:.2f} s, deadline misses {misses} '
               f'({100.0 * misses / max(done.samples, 1):.1f} %), '
               + ' '.join(f'{name}={value}' for name, value in timing.items())
               + f'; {check_link_carried(grown, done.count("states"), answered)}; '
               f'{udp_errors}; {load_average()}; {realtime_rate.note}')
    print(f'\n{figures}')

    assert done.fields['mode'] == 'realtime', figures
    assert done.samples == ticks, figures
    assert done.count('states') == done.samples + 1, figures  # states 0..N, each once
    # the answer latency is a real measurement over the veth, and below one period: a median
    # answer later than Ts would mean the loop lives on held torques
    latency_p50 = float(timing['latency_p50_us'])
    assert 0.0 < latency_p50 < period_us, figures
    assert float(timing['latency_max_us']) >= float(timing['latency_p99_us']) >= latency_p50, (
        figures)
    assert 0.0 <= float(timing['jitter_p50_us']) <= float(timing['jitter_max_us']), figures
    assert int(timing['late_answers']) >= 0 and int(timing['overruns']) >= 0, figures
    assert timing['realtime'] in ('off', 'granted', 'denied'), figures
    # Kept up in the plain sense. A miss is a tick whose answer had not come: on this shared
    # 2-core machine a preempted Python process misses a few ticks in a row now and then, and
    # one stall of 100 ms is 5 % of this run; a loop that cannot keep up (answers slower than
    # Ts) misses nearly every tick. 20 % lies far from both; tighter bounds are benchmarks'.
    assert misses <= MAX_DEADLINE_MISS_SHARE * done.samples, figures
