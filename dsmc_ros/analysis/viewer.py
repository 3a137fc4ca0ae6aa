"""The viewer bag of a run: a small MCAP bag that Foxglove and RViz show the arm moving in.

`write_viewer_bag` writes, from a `Trajectory` and the `Kinematics` of its model, a rosbag2
bag (MCAP, version 9) with /robot_description and /tf_static once, /tf and
/dsmc_viewer/tracking (e and tau) at `rate` per second of simulation time
(`dsmc_ros.bag.viewer`); a state that is not finite (a diverged run) is left out.

Decision (docs/visualisation.md): `dsmc_analyze` writes it beside the analysis as a companion
of the recorded bag, which is never modified, and on the simulation time axis: each message's
bag timestamp is its header stamp, t_k = k Ts (t = 0 as 1 ns: `FIRST_STAMP_NS`). Foxglove
plays a bag in bag-timestamp order and looks transforms up by header stamp at the playback
time, so the two must agree; in the recorded bag the timestamps are the wall-clock receive
times, which run at another pace than simulation time (lockstep runs slower or faster than
real time).
"""
from __future__ import annotations

from dataclasses import dataclass
import os
from pathlib import Path

import numpy as np

from ..bag import BagWriter, TIMESTAMP_KEY
from ..bag.viewer import (  # the constants: also what the recorder's viewer bag uses
    DEFAULT_RATE, FIRST_STAMP_NS, VIEWER_TIMESTAMP_MEANING, ViewerTopics)
from ..core.kinematics import Kinematics
from ..core.record import Trajectory
from ..interface import TF


@dataclass(frozen=True)
class ViewerBag:
    """What `write_viewer_bag` wrote."""

    path: Path
    tf_messages: int
    size_bytes: int


def model_columns(trajectory: Trajectory, kinematics: Kinematics) -> list[int]:
    """Return the trajectory's column of each of the model's joints (matched by name).

    Raises:
        ValueError: The trajectory lacks one of the model's joints.
    """
    missing = [name for name in kinematics.joint_names if name not in trajectory.joints]
    if missing:
        raise ValueError(f'the run has no joint {missing[0]!r} of the robot model (its joints: '
                         f'{", ".join(trajectory.joints)})')
    return [trajectory.joints.index(name) for name in kinematics.joint_names]


def viewer_rows(trajectory: Trajectory, rate: float = DEFAULT_RATE) -> np.ndarray:
    """Return the rows a viewer gets: the first of every 1/rate s of the run, and the last."""
    period = 1.0 / rate
    slots = np.floor(np.asarray(trajectory.t) / period + 1e-9).astype(np.int64)
    first = np.flatnonzero(np.r_[True, slots[1:] != slots[:-1]])
    if first[-1] != len(slots) - 1:
        first = np.r_[first, len(slots) - 1]
    return first


def write_viewer_bag(path: str | os.PathLike[str], trajectory: Trajectory,
                     kinematics: Kinematics, rate: float = DEFAULT_RATE) -> ViewerBag:
    """Write the viewer bag of a run into `path` (a new folder; BagError if it exists).

    Raises:
        BagError: The folder exists; BagWriteError: it cannot be written.
    """
    columns = model_columns(trajectory, kinematics)
    rows = viewer_rows(trajectory, rate)
    rows = rows[np.isfinite(trajectory.q[rows][:, columns]).all(axis=1)]  # no NaN on /tf
    if not rows.size:
        raise ValueError('the run has no finite state to show')
    stamps = np.rint(np.asarray(trajectory.t)[rows] * 1e9).astype(np.int64)
    # Foxglove's URDF layer puts every joint at q = 0 with stamp 0 and would replace a /tf
    # stamped 0: the first state is stamped 1 ns instead (docs/visualisation.md).
    stamps[stamps == 0] = FIRST_STAMP_NS
    error = trajectory.error
    with BagWriter(path, custom_data={TIMESTAMP_KEY: VIEWER_TIMESTAMP_MEANING}) as writer:
        topics = ViewerTopics(writer, rate=rate, tracking=True)
        first = int(stamps[0])
        topics.write_description(kinematics.description, first)
        topics.write_static(kinematics.static_transforms(), first, first)
        joints = kinematics.joint_names
        for row, stamp in zip(rows.tolist(), stamps.tolist()):
            topics.write_tf(kinematics.transforms(trajectory.q[row, columns]), stamp, stamp)
            topics.write_tracking(joints, error[row, columns].tolist(),
                                  trajectory.tau[row, columns].tolist(), stamp, stamp)
        storage = writer.storage_file
    return ViewerBag(Path(path), writer.message_counts.get(TF.absolute, 0),
                     storage.stat().st_size)
