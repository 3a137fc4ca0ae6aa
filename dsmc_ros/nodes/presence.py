"""One live node per name: each dsmc node announces itself and looks for others of its name.

ROS 2 does not stop a second node with the same name from joining the graph: both run, a
parameter call reaches either, and both answer the loop's messages. The graph alone cannot
tell a live duplicate from the ghost of a killed process (Fast DDS keeps a SIGKILLed node in
the graph for its 20 s participant lease). So every dsmc node publishes a small announcement on
its hidden topic ``~/_presence`` (std_msgs/String, reliable, transient local) once a
`HEARTBEAT_PERIOD`, and reads the announcements of every other instance on that topic: only a
running process can send one, so an instance heard within `LIVE_FOR` seconds is live.

When two live instances share a name, the one that started later gives way (ties: the larger
instance id): `Presence.check` returns the older rival, and the node exits with
`EXIT_DUPLICATE_NODE` and a clear error. The older one keeps running and reports the
newcomer. `dsmc_param` reads the same topic to refuse acting on an ambiguous name.
"""
from __future__ import annotations

from dataclasses import dataclass
import os
import socket
import time
from typing import Any, Final
import uuid

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from .waitset import ManualCallbackGroup

PRESENCE_TOPIC: Final = '~/_presence'
HEARTBEAT_PERIOD: Final = 1.0
"""Seconds between two announcements of one instance."""
LIVE_FOR: Final = 3.5 * HEARTBEAT_PERIOD
"""An instance not heard for this long [s] counts as gone."""
PRESENCE_QOS: Final = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL)


@dataclass(frozen=True)
class Instance:
    """One running instance of a node name."""

    instance: str
    pid: int
    host: str
    started: float
    """Wall clock time the node started [s since the epoch]."""

    def to_text(self) -> str:
        """Return the announcement text."""
        return (f'instance={self.instance} pid={self.pid} host={self.host} '
                f'started={self.started!r}')

    @classmethod
    def from_text(cls, text: str) -> Instance | None:
        """Read an announcement; None if it is not one."""
        fields = dict(item.split('=', 1) for item in text.split() if '=' in item)
        try:
            return cls(fields['instance'], int(fields['pid']), fields['host'],
                       float(fields['started']))
        except (KeyError, ValueError):
            return None

    def older_than(self, other: Instance) -> bool:
        """Return True if this instance has precedence over `other` (started first)."""
        return (self.started, self.instance) < (other.started, other.instance)

    def describe(self) -> str:
        """E.g. 'pid 1234 on host robot, started 3.2 s ago'."""
        return (f'pid {self.pid} on host {self.host}, started '
                f'{max(time.time() - self.started, 0.0):.1f} s ago')


def read_instances(subscription: Any, heard: dict[str, tuple[Instance, float]]) -> None:
    """Take every queued announcement into `heard` ({instance id: (instance, monotonic)})."""
    while (taken := subscription.handle.take_message(String, False)) is not None:
        instance = Instance.from_text(taken[0].data)
        if instance is not None:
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

    """

    def __init__(self, node: Node) -> None:
        self.me = Instance(uuid.uuid4().hex, os.getpid(), socket.gethostname(), time.time())
        self._node = node
        self._publisher = node.create_publisher(String, PRESENCE_TOPIC, PRESENCE_QOS)
        self._subscription = node.create_subscription(
            String, PRESENCE_TOPIC, lambda message: None, PRESENCE_QOS,
            callback_group=ManualCallbackGroup())
        self._heard: dict[str, tuple[Instance, float]] = {}
        self._message = String(data=self.me.to_text())
        self._reported: set[str] = set()
        self.announce()
        self._timer = node.create_timer(HEARTBEAT_PERIOD, self.announce)

    def announce(self) -> None:
        """Publish this instance's announcement."""
        self._publisher.publish(self._message)

    def others(self) -> list[Instance]:
        """Return the other live instances of this node's name, oldest first."""
        read_instances(self._subscription, self._heard)
        return [instance for instance in live(self._heard)
                if instance.instance != self.me.instance]

    def check(self) -> Instance | None:
        """Return an older live instance of this name (this node must stop), else None.

        Newer instances are logged once (they will stop by themselves).
        """
        rival = None
        for other in self.others():
            if other.older_than(self.me):
                rival = rival or other
            elif other.instance not in self._reported:
                self._reported.add(other.instance)
                self._node.get_logger().error(
                    f'another node named {self._node.get_fully_qualified_name()} started '
                    f'({other.describe()}); it will stop, this one keeps running')
        return rival

    def duplicate_error(self, rival: Instance) -> str:
        """Return the error a newcomer prints before it exits."""
        return (f'another node named {self._node.get_fully_qualified_name()} is running '
                f'({rival.describe()}); refusing to run a second one (stop it, or give this '
                'one another name: --ros-args -r __node:=NAME)')
