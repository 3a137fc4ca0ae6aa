"""A bag read back with Foxglove's MCAP libraries (mcap, mcap-ros2-support), not with rosbags.

`read_mcap` decodes every message of a bag's .mcap with the definitions it carries;
`pose_of` turns a geometry_msgs/Transform into a 4x4 matrix; `tool_in_root` composes a tf tree.
"""
from __future__ import annotations

from pathlib import Path

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np


def read_mcap(bag: Path) -> tuple[dict, dict]:
    """Return {topic: [(log time, decoded message)]} and {topic: (schema, channel)}."""
    storage = next(bag.glob('*.mcap'))
    messages, channels = {}, {}
    with storage.open('rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            messages.setdefault(channel.topic, []).append((message.log_time, decoded))
            channels[channel.topic] = (schema, channel)
    return messages, channels


def pose_of(transform) -> np.ndarray:
    """Return a geometry_msgs/Transform as a 4x4 matrix."""
    x, y, z, w = (transform.rotation.x, transform.rotation.y, transform.rotation.z,
                  transform.rotation.w)
    matrix = np.eye(4)
    matrix[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    matrix[:3, 3] = (transform.translation.x, transform.translation.y, transform.translation.z)
    return matrix


def tool_in_root(static, moving, root: str, tool: str) -> np.ndarray:
    """Compose the tf tree from the root frame to the tool frame."""
    edges = {t.child_frame_id: (t.header.frame_id, pose_of(t.transform))
             for t in [*static.transforms, *moving.transforms]}
    pose, node = np.eye(4), tool
    while node != root:
        parent, step = edges[node]
        pose, node = step @ pose, parent
    return pose
