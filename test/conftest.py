"""Shared pytest fixtures: DDS isolation for every test that touches ROS.

Every test run gets its own ROS_DOMAIN_ID (unless the caller already set one, as `.ci/run`
does) and localhost-only discovery, so parallel runs on one machine never see each other.
Tests that start processes ask for `fresh_domain_id` so that a process of one test can never
talk to the next test's nodes.
"""
import itertools
import os

import pytest

# Domain ids 0..101 are valid for Fast DDS on Linux with the default port mapping.
_DOMAIN_BASE = int(os.environ.get('ROS_DOMAIN_ID', str(10 + os.getpid() % 60)))
_domains = itertools.count()

os.environ['ROS_DOMAIN_ID'] = str(_DOMAIN_BASE)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')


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
