"""Small bags that look recorded: joint_states and commands on the 0.1 ms grid (no ROS).

`write_run_bag` writes one with our BagWriter, flushed every `FLUSH_EVERY` samples (so an MCAP
file has several chunks), closed or left as a killed recorder leaves it.
"""
from __future__ import annotations

from pathlib import Path

from dsmc_ros import bag
from harness.cdr import FLOAT64_ARRAY, JOINT_STATE, TYPESTORE
import numpy as np

SAMPLES = 300
"""Samples of `write_run_bag` (one joint_states and one command each)."""
FLUSH_EVERY = 50
"""Samples per flush: per MCAP chunk."""


def state_cdr(k: int) -> bytes:
    """Return the JointState of sample k on the 0.1 ms grid, as the plant publishes it."""
    types = TYPESTORE.types
    nanoseconds = k * 100_000
    message = types[JOINT_STATE](
        header=types['std_msgs/msg/Header'](
            stamp=types['builtin_interfaces/msg/Time'](sec=nanoseconds // 10**9,
                                                       nanosec=nanoseconds % 10**9),
            frame_id=''),
        name=['joint1', 'joint2'], position=np.array([1.0 + 0.001 * k, 0.8]),
        velocity=np.array([0.1, 0.0]), effort=np.array([1.0, -1.0]))
    return bytes(TYPESTORE.serialize_cdr(message, JOINT_STATE))


def command_cdr() -> bytes:
    types = TYPESTORE.types
    message = types[FLOAT64_ARRAY](
        layout=types['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0),
        data=np.array([1.0, -1.0]))
    return bytes(TYPESTORE.serialize_cdr(message, FLOAT64_ARRAY))


def write_run_bag(path: Path, storage: str, samples: int = SAMPLES,
                  close: bool = True) -> None:
    """Write a bag analysis can read: joint_states and commands, flushed every 50 samples."""
    writer = bag.BagWriter(path, storage)
    writer.open()
    states = writer.add_topic('/joint_states', JOINT_STATE)
    commands = writer.add_topic('/effort_controller/commands', FLOAT64_ARRAY)
    command = command_cdr()
    for k in range(samples):
        writer.write(states, 10**18 + 2 * k, state_cdr(k))
        writer.write(commands, 10**18 + 2 * k + 1, command)
        if k % FLUSH_EVERY == FLUSH_EVERY - 1:
            writer.flush()
    if close:
        writer.close()
    else:  # as a killed recorder leaves it: no index, no metadata.yaml
        writer._writer.abort()  # noqa: SLF001 (the test stands in for SIGKILL)


def storage_file(path: Path) -> Path:
    return next(p for p in path.iterdir() if p.suffix in ('.mcap', '.db3'))
