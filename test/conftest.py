"""Shared pytest fixtures: DDS isolation for every test that touches ROS.

Every test run gets its own ROS_DOMAIN_ID (unless the caller already set one, as `.ci/run`
does) and localhost-only discovery, so parallel runs on one machine never see each other.
Tests that start processes ask for `fresh_domain_id` so that a process of one test can never
talk to the next test's nodes.

This process (not its children) also loads test/fastdds_test_process.xml: its publishers hold a
burst of test messages and resend a dropped one within 0.1 s instead of Fast DDS's 3 s.
"""
import itertools
import os
from pathlib import Path

import pytest

# Domain ids 0..101 are valid for Fast DDS on Linux with the default port mapping.
_DOMAIN_BASE = int(os.environ.get('ROS_DOMAIN_ID', str(10 + os.getpid() % 60)))
_domains = itertools.count()

os.environ['ROS_DOMAIN_ID'] = str(_DOMAIN_BASE)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')

#: Fast DDS profile of this process: publishers that hold a burst (see the file's comment).
TEST_PROCESS_FASTDDS_PROFILE = Path(__file__).with_name('fastdds_test_process.xml')


def _load_test_process_fastdds_profile() -> bool:
    """Load TEST_PROCESS_FASTDDS_PROFILE into this process only; return whether it was.

    Fast DDS reads its profile file once per process, when the first participant is created
    (by the first node). So one node is created and destroyed here with the variable set, and
    the variable is removed again: child processes (the recorder with its own profile) start
    with the environment as it was. A Fast DDS configuration of the caller's own is kept.
    """
    try:
        import rclpy
        from rclpy.context import Context

        from dsmc_ros.nodes import process
    except ImportError:  # the pure math tests run without ROS
        return False
    profile, _ = process.fastdds_profile_to_use(
        os.environ, Path.cwd(), profile=TEST_PROCESS_FASTDDS_PROFILE)
    if profile is None:
        return False
    os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(profile)
    context = Context()
    try:
        rclpy.init(context=context, domain_id=_DOMAIN_BASE)
        rclpy.create_node('dsmc_ros_test_profile_loader', context=context).destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
        del os.environ['FASTRTPS_DEFAULT_PROFILES_FILE']
    return True


TEST_PROCESS_PROFILE_LOADED = _load_test_process_fastdds_profile()


@pytest.fixture
def fresh_domain_id() -> int:
    """Return a domain id no other test of this run uses (cycles within 40 ids)."""
    return (_DOMAIN_BASE + 1 + next(_domains) % 40) % 101


@pytest.fixture
def ros_env(fresh_domain_id: int) -> dict[str, str]:
    """Environment for a child process: isolated DDS on its own domain."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(fresh_domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    return env


@pytest.fixture(autouse=True)
def _test_process_keeps_normal_scheduling():
    """Fail the test that left this process real-time (SCHED_FIFO, locked memory).

    Every process a later test starts (busy loops, nodes, bringup) would inherit the policy
    and starve the machine: the suite would hang instead of failing. Nodes made in-process
    must leave process settings alone (`dsmc_ros.nodes.process.ProcessOwner`).
    """
    yield
    policy = os.sched_getscheduler(0)
    if policy != os.SCHED_OTHER:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        pytest.fail(f'the test left the test process with scheduling policy {policy}')


@pytest.fixture
def realtime_rate(tmp_path_factory):
    """Return config/realtime.yaml at the Ts this machine keeps now (harness.realtime_rate).

    Found right before each test that asks for it: the host's wake-ups change within minutes.
    """
    from harness.realtime_rate import find_realtime_rate

    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str((_DOMAIN_BASE + 1 + next(_domains) % 40) % 101)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    return find_realtime_rate(tmp_path_factory.mktemp('realtime_rate'), env)
