#!/usr/bin/env python3
"""What the recorder's live viewer bag costs it, per recorded sample (CPU time, one process).

    python benchmarks/recorder_viewer.py [--samples 20000] [--sample-time 1e-4] [--arm paper]

Feeds `LiveViewer` (dsmc_ros.nodes.recorder_viewer) the serialized joint states of a run at
Ts = --sample-time, as the recorder's hot loop does, and times separately:

- the hot path: `LiveViewer.state` per joint state (a stamp against the 50 Hz schedule) and
  `LiveViewer.reference` per reference (a dict look-up);
- the housekeeping: `write_pending` (q, qd and tau from the CDR, the forward kinematics, a
  TFMessage and a JointState of e and tau serialized and written), per /tf message and per
  sample;

against the recorder's own work per sample: 6 messages (joint_states, joint_commands,
effort commands, reference, sliding surface, /clock) written to an MCAP bag with
`BagWriter.write`, the bytes of the same joint state. The take from DDS (a few us per
message) is not in that yardstick, so the share printed is an upper bound.
"""
from __future__ import annotations

import argparse
from pathlib import Path
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dsmc_ros.bag import BagWriter  # noqa: E402
from dsmc_ros.interface import description_sha256, PLANT_NODE  # noqa: E402
from dsmc_ros.nodes.recorder_viewer import LiveViewer  # noqa: E402
from dsmc_ros.nodes.robot_description import PlantRecord  # noqa: E402
from dsmc_ros.params.files import defaults  # noqa: E402
from dsmc_ros.params.robots import plant_model, robot_description_text  # noqa: E402
import numpy as np  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

MESSAGES_PER_SAMPLE = 6


def states(joints: list[str], samples: int, sample_time: float) -> list[tuple[int, bytes]]:
    """Return (stamp, CDR) of a run's joint states."""
    rng = np.random.default_rng(1)
    result = []
    for k in range(samples):
        stamp = round(k * sample_time * 1e9)
        message = JointState(name=joints, position=rng.uniform(-3, 3, len(joints)).tolist(),
                             velocity=[0.0] * len(joints), effort=[0.0] * len(joints))
        message.header.stamp.sec, message.header.stamp.nanosec = divmod(stamp, 10**9)
        result.append((stamp, serialize_message(message)))
    return result


def main() -> int:
    """Print the costs."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--samples', type=int, default=20000)
    parser.add_argument('--sample-time', type=float, default=1e-4)
    parser.add_argument('--arm', choices=('paper', 'ur5'), default='paper')
    args = parser.parse_args()
    values = defaults(PLANT_NODE)
    if args.arm == 'ur5':
        values['robot_description_file'] = str(ROOT / 'config' / 'robots' / 'ur5.urdf')
    text = robot_description_text(values)
    record = PlantRecord(description_sha256(text), values)
    with tempfile.TemporaryDirectory() as folder:
        viewer = LiveViewer(Path(folder) / 'viewer', True, lambda data: text,
                            lambda data: record, lambda level, line: None)
        viewer.record(b'')
        viewer.description(b'')
        joints = list(plant_model(text, values).joint_names)
        run = states(joints, args.samples + 1, args.sample_time)
        first_stamp, first = run.pop(0)
        viewer.state(first, first_stamp)
        viewer.write_pending()  # loads the model, opens the bag (once, not timed)
        started = time.process_time()
        for stamp, data in run:
            viewer.state(data, stamp)
            viewer.reference(data, stamp)  # (the reference: a JointState of the same stamp)
        hot = time.process_time() - started
        started = time.process_time()
        viewer.write_pending(final=True)
        housekeeping = time.process_time() - started
        viewer.close()
        with BagWriter(Path(folder) / 'bag') as writer:
            connections = [writer.add_topic(f'/topic{i}', 'sensor_msgs/msg/JointState')
                           for i in range(MESSAGES_PER_SAMPLE)]
            started = time.process_time()
            for stamp, data in run:
                for connection in connections:
                    writer.write(connection, stamp, data)
            recording = time.process_time() - started
    samples = len(run)
    tf = viewer.tf_messages
    per_sample = 1e6 / samples
    print(f'{args.arm} arm, {samples} samples at Ts = {args.sample_time:g} s, {tf} /tf and '
          f'{viewer.tracking_messages} tracking messages')
    print(f'  recording (bag writes, {MESSAGES_PER_SAMPLE} messages): '
          f'{recording * per_sample:.2f} us/sample')
    print(f'  viewer, hot path:     {hot * per_sample:.3f} us/sample')
    print(f'  viewer, housekeeping: {housekeeping * per_sample:.3f} us/sample '
          f'({1e6 * housekeeping / max(tf, 1):.0f} us per /tf message)')
    print(f'  viewer / recording:   {100 * (hot + housekeeping) / recording:.2f} %')
    return 0


if __name__ == '__main__':
    sys.exit(main())
