"""The arm's URDF on `robot_description`: what the plant publishes, what the controller takes.

The plant publishes the text of its robot once at start on `robot_description`
(std_msgs/String, reliable, transient local, depth 1: as Jazzy's robot_state_publisher does,
so RViz, Foxglove or a controller_manager that starts later still gets it), and puts its
SHA-256 into its signed parameter record (`robot_description_sha256`,
dsmc_ros.nodes.parameter_record). The text is the params loader's `robot_description_text` of
the plant's values: its `robot_description` / `robot_description_file`, or for the paper's
closed form a URDF of the same arm (point masses at the link ends, as
config/robots/paper_arm.urdf).

A controller with `nominal_model: robot_description` and no URDF of its own takes its nominal
model of laws (13) and (16) from the topic (`DescriptionInput`):

- the first text from a publisher whose node is named like its plant (`plant_name`;
  dsmc_ros.nodes.binding): texts of other nodes are refused (`robot_description_publisher`);
- the plant's robot exactly: the plant's parameters from its initial parameter record
  (`dsmc_plant/parameter_changes`: the joints it locks, its g, or the closed form's m1, m2,
  l1, l2), whose `robot_description_sha256` the text must match, with the text as its URDF.
  With a run key that record is signed, so the text, which cannot carry a tag, is as
  authentic as the record. A text waits up to `RECORD_WAIT` for the record that names it (a
  restarted plant's new one may come after its text); then it is refused
  (`robot_description_auth`), unless there is no key and no record at all (a plant that is
  not a dsmc_plant): then it is taken alone;
- a text the model loader refuses, larger than `MAX_DESCRIPTION_BYTES`, or whose robot does
  not fit the controller's parameters (its `joints`, the length of its per-joint values) is
  refused (`robot_description_invalid`);
- once a model is taken, the same text again (a restarted plant) changes nothing, and a
  different one is refused, counted (`robot_description_changed`) and logged: the model is
  left as it is, never half-changed.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
import json
import time
from typing import Any, Final

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_msgs.msg import String

from .authentication import NodeKey, PLANT_PARAMETERS
from .binding import PeerBinding
from .glue import Diagnostics
from .parameter_record import INITIAL, SAMPLE_KEY
from .publisher_take import PublisherTake
from .waitset import ManualCallbackGroup
from ..interface import (
    description_sha256, PLANT_PARAMETER_CHANGES, ROBOT_DESCRIPTION, ROBOT_DESCRIPTION_SHA256)

DESCRIPTION_QOS: Final = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""The plant's publisher of `robot_description` (robot_state_publisher's QoS)."""
INPUT_QOS: Final = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""The controller's subscriptions: a stranger's text must not push the plant's out."""
MAX_DESCRIPTION_BYTES: Final = 16 * 1024 * 1024
"""A larger robot_description (or parameter record) is nobody's arm: dropped unread."""
RECORD_WAIT: Final = 3.0
"""How long a text waits for the plant's parameter record that names it [s]: longer than a
message of a publisher whose node is not known yet is held (dsmc_ros.nodes.binding)."""
COUNTERS: Final = ('robot_description_publisher', 'robot_description_invalid',
                   'robot_description_changed', 'robot_description_auth')
"""The controller's counters of refused robot_description texts."""


@dataclass(frozen=True)
class PlantRecord:
    """The plant's initial parameter record: its parameter values and its text's SHA-256.

    Attributes:
        sha256: The SHA-256 of the text it publishes ('' if the record has none).
        values: Its parameter values (the JSON of the record decoded), the SHA-256 left out.

    """

    sha256: str
    values: Mapping[str, Any]

    @classmethod
    def from_message(cls, message: DiagnosticArray) -> PlantRecord | None:
        """Return the initial record in `message`, or None if it is none (or malformed)."""
        for status in message.status:
            if status.message != INITIAL:
                continue
            values: dict[str, Any] = {}
            try:
                for pair in status.values:
                    if pair.key != SAMPLE_KEY:
                        values[str(pair.key)] = json.loads(pair.value)
            except ValueError:  # json's JSONDecodeError
                return None
            sha256 = values.pop(ROBOT_DESCRIPTION_SHA256, '')
            return cls(sha256, values) if isinstance(sha256, str) else None
        return None


class DescriptionInput:
    """The controller's robot_description input (module docstring): one model, once.

    Args:
        node: The controller.
        plant_name: The node whose texts count (`plant_name`; '' = any).
        key: The controller's run key (with one, the plant's record must be signed).
        diagnostics: Its counters (`COUNTERS`).
        build: build(text, record) -> the nominal model (raises ValueError, with the reason,
            for a text it cannot use); record is None when the plant published none.

    """

    def __init__(self, node: Node, plant_name: str, key: NodeKey, diagnostics: Diagnostics,
                 build: Callable[[str, PlantRecord | None], Any]) -> None:
        self._node = node
        self._key = key
        self._diagnostics = diagnostics
        self._build = build
        self._texts = node.create_subscription(
            String, ROBOT_DESCRIPTION.name, lambda message: None, INPUT_QOS,
            callback_group=ManualCallbackGroup())
        self._records = node.create_subscription(
            DiagnosticArray, PLANT_PARAMETER_CHANGES.name, lambda message: None, INPUT_QOS,
            callback_group=ManualCallbackGroup())
        self._text_take = PublisherTake.create(self._texts)
        self._record_take = PublisherTake.create(self._records)
        self._text_names = PeerBinding(node, self._texts.topic_name, plant_name,
                                       diagnostics.reject, 'robot_description_publisher')
        self._record_names = PeerBinding(node, self._records.topic_name, plant_name,
                                         lambda counter, reason: None, 'parameter_changes')
        self._pending: list[tuple[str, float]] = []  # (text, when it came), oldest first
        self.record: PlantRecord | None = None
        """The plant's latest initial parameter record."""
        self.model: Any = None
        """What `build` made of the text taken, once there is one."""
        self.sha256 = ''
        """The SHA-256 of the text it was built from."""

    def poll(self) -> Any:
        """Take what has come; return the model if one was taken just now, else None."""
        self._take_records()
        self._take_texts()
        if self.model is not None:
            for text, _ in self._pending:
                if description_sha256(text) != self.sha256:
                    self._diagnostics.reject(
                        'robot_description_changed', 'robot_description changed while running '
                        f'(SHA-256 {description_sha256(text)[:16]}..., the model in use is '
                        f'{self.sha256[:16]}...): refused, the nominal model is left as it is')
            self._pending.clear()
            return None
        while self._pending:
            text, received = self._pending[0]
            sha256 = description_sha256(text)
            record = self.record
            matches = record is not None and (
                record.sha256 == sha256 or not (record.sha256 or self._key.enabled))
            if not matches and time.monotonic() - received < RECORD_WAIT:
                return None  # the plant's record (a new one, if it restarted) is on its way
            self._pending.pop(0)
            if not matches and (record is not None or self._key.enabled):
                self._diagnostics.reject(
                    'robot_description_auth', f'robot_description (SHA-256 {sha256[:16]}...) '
                    "is not the text of the plant's parameter record "
                    f'({record.sha256[:16] + "..." if record else "none came"}): refused')
                continue
            try:
                model = self._build(text, record)
            except ValueError as error:  # RobotModelError is a ValueError
                self._diagnostics.reject('robot_description_invalid',
                                         f'robot_description refused: {error}')
                continue
            self.model, self.sha256 = model, sha256
            return model
        return None

    def _take_texts(self) -> None:
        for data, _ in self._admitted(self._texts, self._text_take, self._text_names, String,
                                      'robot_description_invalid'):
            self._pending.append((deserialize_message(data, String).data, time.monotonic()))

    def _take_records(self) -> None:
        for data, _ in self._admitted(self._records, self._record_take, self._record_names,
                                      DiagnosticArray, None):
            try:
                message = deserialize_message(data, DiagnosticArray)
            except Exception:  # noqa: B902 - rmw raises a bare RuntimeError on bad CDR
                continue
            if not self._key.verify(PLANT_PARAMETERS, message):
                continue  # not the run's plant: its record says nothing
            record = PlantRecord.from_message(message)
            if record is not None:
                self.record = record

    def _admitted(self, subscription: Any, take: PublisherTake | None, names: PeerBinding,
                  message_type: type, too_large: str | None) -> list[tuple[bytes, bytes]]:
        """Return the CDR of the queued messages from a node named like the plant."""
        admitted: list[tuple[bytes, bytes]] = []
        if take is None:  # no publisher identities: every publisher counts
            while (taken := subscription.handle.take_message(message_type, True)) is not None:
                admitted.append((taken[0], b''))
            return admitted
        held = names.held()
        while (raw := (held.pop(0) if held else take.take(MAX_DESCRIPTION_BYTES))) is not None:
            data, gid = raw
            verdict = names.admit(gid)
            if verdict is None and data is not None:
                names.hold(data, gid)
            elif verdict and data is None:
                if too_large is not None:
                    self._diagnostics.reject(too_large, 'robot_description larger than '
                                             f'{MAX_DESCRIPTION_BYTES} bytes: dropped unread')
            elif verdict:
                admitted.append((data, gid))
        return admitted

    def close(self) -> None:
        """Free the takers' buffers (before the subscriptions are destroyed)."""
        for take in (self._text_take, self._record_take):
            if take is not None:
                take.close()
