"""One live node per name: each dsmc node announces itself and looks for others of its name.

ROS 2 does not stop a second node with the same name from joining the graph: both run, a
parameter call reaches either, and both answer the loop's messages. The graph alone cannot
tell a live duplicate from the ghost of a killed process (Fast DDS keeps a SIGKILLed node in
the graph for its 20 s participant lease). So every dsmc node publishes a small announcement on
its hidden topic ``~/_presence`` (reliable, transient local) once a `HEARTBEAT_PERIOD`, and
reads the announcements of every other instance on that topic: only a running process can send
one, so an instance heard within `LIVE_FOR` seconds is live.

When two live instances share a name, the one that started later gives way (ties: the larger
instance id): during its start-up (`STARTUP_WINDOW` seconds), `Presence.check` returns the older
rival and the node exits with `EXIT_DUPLICATE_NODE` and a clear error. The older one keeps
running and reports the newcomer. `dsmc_param` reads the same topic to refuse acting on an
ambiguous name.

What a stranger on the domain cannot do with it (docs/fault-tolerance.md):

- Kill a running node: after its start-up window a node never exits because of an
  announcement (a rival is logged, and shown on /diagnostics).
- Stop a node from starting with one forged message: a rival counts only if its announcement
  comes from a publisher whose node the graph names exactly like this one (the message's
  publisher GID, read with `PublisherTake`), or carries a valid tag of the run key
  (`signer`). To be refused, a stranger must really run a node of that name.
- Flood it: the announcement travels in a message type of fixed size
  (geometry_msgs/msg/PoseWithCovariance, 43 doubles, 344 bytes: the announcement's bytes six to
  a double), so DDS itself never delivers more; a writer of another type (a 50 MB
  std_msgs/String) never matches. Announced text (the host name) is shown escaped.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import os
import socket
import struct
import time
from typing import Any, Final, Protocol
import uuid

from geometry_msgs.msg import PoseWithCovariance
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message

from .binding import PeerBinding
from .publisher_take import PublisherTake
from .waitset import ManualCallbackGroup
from ..interface import escape_text

PRESENCE_TOPIC: Final = '~/_presence'
ANNOUNCEMENT_TYPE: Final = PoseWithCovariance
"""The fixed-size carrier of an announcement (see the module docstring)."""
HEARTBEAT_PERIOD: Final = 1.0
"""Seconds between two announcements of one instance."""
LIVE_FOR: Final = 3.5 * HEARTBEAT_PERIOD
"""An instance not heard for this long [s] counts as gone."""
STARTUP_WINDOW: Final = 10.0
"""A node gives way to an older rival only this long after it started [s]; later, never."""
PRESENCE_QOS: Final = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL)

_MAGIC: Final = float(0x44534D43)  # 'DSMC': the first double of an announcement
_LAYOUT: Final = struct.Struct('<16sIdB64s')  # instance, pid, started, host length, host
_TAG_BYTES: Final = 16
_CHUNK: Final = 6  # bytes per double: integers below 2^48 are exact
_DOUBLES: Final = 43


class Signer(Protocol):
    """Signs and checks announcements with the run key (dsmc_ros.runkey)."""

    def tag(self, data: bytes) -> bytes:
        """Return the tag of `data`."""

    def valid(self, data: bytes, tag: bytes) -> bool:
        """Return True if `tag` is the tag of `data`."""


def _to_doubles(data: bytes) -> list[float]:
    data += b'\0' * (-len(data) % _CHUNK)
    return [float(int.from_bytes(data[i:i + _CHUNK], 'little'))
            for i in range(0, len(data), _CHUNK)]


def _from_doubles(values: list[float]) -> bytes | None:
    chunks = []
    for value in values:
        if not (math.isfinite(value) and value == int(value) and 0 <= value < 2.0 ** 48):
            return None
        chunks.append(int(value).to_bytes(_CHUNK, 'little'))
    return b''.join(chunks)


def _flat(message: PoseWithCovariance) -> list[float]:
    position, orientation = message.pose.position, message.pose.orientation
    return [position.x, position.y, position.z, orientation.x, orientation.y, orientation.z,
            orientation.w, *message.covariance]


def _message(values: list[float]) -> PoseWithCovariance:
    values = values + [0.0] * (_DOUBLES - len(values))
    message = PoseWithCovariance()
    position, orientation = message.pose.position, message.pose.orientation
    (position.x, position.y, position.z, orientation.x, orientation.y, orientation.z,
     orientation.w) = values[:7]
    message.covariance = values[7:]
    return message


@dataclass(frozen=True)
class Instance:
    """One running instance of a node name."""

    instance: str
    pid: int
    host: str
    started: float
    """Wall clock time the node started [s since the epoch]."""

    def payload(self) -> bytes:
        """Return the announcement's bytes (what a tag signs)."""
        host = self.host.encode('utf-8', 'replace')[:64]
        return _LAYOUT.pack(bytes.fromhex(self.instance), self.pid & 0xFFFFFFFF, self.started,
                            len(host), host)

    def to_message(self, signer: Signer | None = None) -> PoseWithCovariance:
        """Return the announcement message, tagged with the run key if there is one."""
        payload = self.payload()
        tag = signer.tag(payload)[:_TAG_BYTES] if signer is not None else b''
        return _message([_MAGIC, *_to_doubles(payload + tag.ljust(_TAG_BYTES, b'\0'))])

    @classmethod
    def from_message(cls, message: PoseWithCovariance) -> tuple[Instance, bytes] | None:
        """Read an announcement: (instance, its tag; b'' for none), or None if it is not one."""
        values = _flat(message)
        if values[0] != _MAGIC:
            return None
        data = _from_doubles(values[1:1 + math.ceil((_LAYOUT.size + _TAG_BYTES) / _CHUNK)])
        if data is None:
            return None
        raw_instance, pid, started, length, host = _LAYOUT.unpack_from(data)
        tag = data[_LAYOUT.size:_LAYOUT.size + _TAG_BYTES]
        if length > 64 or not math.isfinite(started):
            return None
        instance = cls(raw_instance.hex(), pid, host[:length].decode('utf-8', 'replace'),
                       started)
        return instance, (b'' if not any(tag) else tag)

    def older_than(self, other: Instance) -> bool:
        """Return True if this instance has precedence over `other` (started first)."""
        return (self.started, self.instance) < (other.started, other.instance)

    def describe(self) -> str:
        """E.g. 'pid 1234 on host robot, started 3.2 s ago' (the host escaped)."""
        return (f'pid {self.pid} on host {escape_text(self.host)}, started '
                f'{max(time.time() - self.started, 0.0):.1f} s ago')


def read_instances(subscription: Any, heard: dict[str, tuple[Instance, float]],
                   corroborated: Any = None) -> None:
    """Take every queued announcement into `heard` ({instance id: (instance, monotonic)}).

    Args:
        subscription: A subscription of ANNOUNCEMENT_TYPE, or a `PublisherTake` of one.
        heard: Updated in place.
        corroborated: corroborated(instance, tag, gid) -> bool, for a `PublisherTake`: only
            the announcements it accepts are heard.

    """
    while True:
        if isinstance(subscription, PublisherTake):
            taken = subscription.take()
            if taken is None:
                return
            data, gid = taken
            try:
                message = deserialize_message(data, ANNOUNCEMENT_TYPE)
            except Exception:  # noqa: B902 - rmw raises a bare RuntimeError on bad CDR
                continue
        else:
            taken = subscription.handle.take_message(ANNOUNCEMENT_TYPE, False)
            if taken is None:
                return
            message, gid = taken[0], None
        read = Instance.from_message(message)
        if read is None:
            continue
        instance, tag = read
        if corroborated is None or corroborated(instance, tag, gid):
            heard[instance.instance] = (instance, time.monotonic())


def live(heard: dict[str, tuple[Instance, float]], now: float | None = None) -> list[Instance]:
    """Return the instances heard within LIVE_FOR, oldest first."""
    now = time.monotonic() if now is None else now
    instances = [instance for instance, seen in heard.values() if now - seen <= LIVE_FOR]
    return sorted(instances, key=lambda instance: (instance.started, instance.instance))


class Presence:
    """Announce this node on ~/_presence and watch for other live instances of its name.

    Args:
        node: The node (its timers run the announcements; create this before the node's hot
            wait set is built).
        signer: Tags this node's announcements and checks others' (the run key), or None.

    """

    def __init__(self, node: Node, signer: Signer | None = None) -> None:
        self.me = Instance(uuid.uuid4().hex, os.getpid(), socket.gethostname(), time.time())
        self._node = node
        self._signer = signer
        self._since = time.monotonic()
        self._publisher = node.create_publisher(ANNOUNCEMENT_TYPE, PRESENCE_TOPIC,
                                                PRESENCE_QOS)
        self._subscription = node.create_subscription(
            ANNOUNCEMENT_TYPE, PRESENCE_TOPIC, lambda message: None, PRESENCE_QOS,
            callback_group=ManualCallbackGroup())
        self._take = PublisherTake.create(self._subscription)
        self._names = PeerBinding(node, self._subscription.topic_name,
                                  node.get_fully_qualified_name(),
                                  lambda counter, reason: None, 'presence')
        self._heard: dict[str, tuple[Instance, float]] = {}
        self._message = self.me.to_message(signer)
        self._reported: set[str] = set()
        self.announce()
        self._timer = node.create_timer(HEARTBEAT_PERIOD, self.announce)

    def announce(self) -> None:
        """Publish this instance's announcement."""
        self._publisher.publish(self._message)

    def _corroborated(self, instance: Instance, tag: bytes, gid: bytes | None) -> bool:
        """Return True if an announcement is a real node of this name's (not one message's)."""
        if instance.instance == self.me.instance:
            return True  # our own, which comes back to us
        if self._signer is not None and tag and self._signer.valid(instance.payload(), tag):
            return True
        if gid is None:
            return True  # no publisher identities here: announcements count as they come
        name = self._names.name_of(gid)
        return name is not None and not name.startswith('!')

    def others(self) -> list[Instance]:
        """Return the other live instances of this node's name, oldest first."""
        read_instances(self._take or self._subscription, self._heard, self._corroborated)
        return [instance for instance in live(self._heard)
                if instance.instance != self.me.instance]

    @property
    def starting(self) -> bool:
        """True during the start-up window, the only time this node gives way to a rival."""
        return time.monotonic() - self._since < STARTUP_WINDOW

    def check(self) -> Instance | None:
        """Return an older live instance of this name (this node must stop), else None.

        Only during the start-up window: a running node never stops because of an
        announcement. Other instances are logged once.
        """
        rival = None
        starting = self.starting
        for other in self.others():
            if other.older_than(self.me) and starting:
                rival = rival or other
            elif other.instance not in self._reported:
                self._reported.add(other.instance)
                name = self._node.get_fully_qualified_name()
                if other.older_than(self.me):
                    self._node.get_logger().error(
                        f'another node named {name} is running ({other.describe()}), started '
                        'before this one; this one keeps running: it is past its start-up')
                else:
                    self._node.get_logger().error(
                        f'another node named {name} started ({other.describe()}); it will '
                        'stop, this one keeps running')
        return rival

    def duplicate_error(self, rival: Instance) -> str:
        """Return the error a newcomer prints before it exits."""
        return (f'another node named {self._node.get_fully_qualified_name()} is running '
                f'({rival.describe()}); refusing to run a second one (stop it, or give this '
                'one another name: --ros-args -r __node:=NAME)')

    def close(self) -> None:
        """Free the taker's buffer (before the node is destroyed)."""
        if self._take is not None:
            self._take.close()
