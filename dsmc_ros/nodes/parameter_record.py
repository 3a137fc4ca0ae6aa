"""A node's parameter values on a signed, latched topic: the start, then each accepted change.

/parameter_events cannot carry a tag (rclpy publishes it, and anyone may publish on it), so the
plant and the controller also publish their own record on `~/parameter_changes`
(diagnostic_msgs/DiagnosticArray, reliable, transient local; dsmc_ros.interface): one message
with every parameter of the node's table at the start (status message 'initial'; the plant's
also holds `robot_description_sha256`, the SHA-256 of its robot_description), and one per
accepted change ('changed') with the changed parameters only. The header's stamp is the
simulation time from which the values are in force (the sample in the value `sample`); each
value is JSON text. With a run key the message is signed (dsmc_ros.nodes.authentication), and
`dsmc_analyze --key-file` takes parameter values from here and from the params file only.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
import json
from typing import Any, Final

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .authentication import NodeKey
from .glue import seconds_to_stamp
from ..interface import Topic

RECORD_QOS: Final = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                               reliability=ReliabilityPolicy.RELIABLE,
                               durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""Latched and deep: a recorder that joins late still gets the start and the changes."""
SAMPLE_KEY: Final = 'sample'
"""The value that holds the sample from which the values are in force."""
INITIAL: Final = 'initial'
CHANGED: Final = 'changed'


class ParameterRecord:
    """Publish a node's parameters on its `~/parameter_changes` topic, signed with its key.

    Args:
        node: The node.
        topic: Its parameter_changes topic (dsmc_ros.interface).
        key: The node's run key.
        prefix: The purpose bytes of the topic (dsmc_ros.nodes.authentication).
        sample_time: Ts [s], to stamp a sample.
        values: The node's parameter values (name -> plain value, kept up to date by the
            node): published at once, as in force from sample 0 on.
        facts: Further values of the initial record only (the plant's
            `robot_description_sha256`).

    """

    def __init__(self, node: Node, topic: Topic, key: NodeKey, prefix: bytes,
                 sample_time: float, values: Mapping[str, Any],
                 facts: Mapping[str, Any] | None = None) -> None:
        self._name = f'{node.get_name()}/parameters'
        self._key = key
        self._prefix = prefix
        self._sample_time = sample_time
        self._values = values
        self.publisher = node.create_publisher(DiagnosticArray, topic.published_as, RECORD_QOS)
        self.publish({**values, **(facts or {})}, 0, INITIAL)

    def changed(self, names: Iterable[str], sample: int) -> None:
        """Publish the current values of `names` as in force from `sample` on."""
        self.publish({name: self._values[name] for name in names if name in self._values},
                     sample)

    def publish(self, values: Mapping[str, Any], sample: int, source: str = CHANGED) -> None:
        """Publish `values` (name -> plain value) as in force from `sample` on."""
        pairs = [KeyValue(key=SAMPLE_KEY, value=str(sample))]
        pairs += [KeyValue(key=name, value=json.dumps(value)) for name, value in values.items()]
        status = DiagnosticStatus(level=DiagnosticStatus.OK, name=self._name, message=source,
                                  hardware_id='dsmc_ros', values=pairs)
        message = DiagnosticArray(status=[status])
        message.header.stamp = seconds_to_stamp(sample * self._sample_time)
        self._key.sign(self._prefix, message)
        self.publisher.publish(message)
