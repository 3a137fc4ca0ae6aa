"""Plant and controller check each other's loop settings within seconds of meeting.

Two processes started by hand (`ros2 run`) can disagree on what the loop is: another
`sample_time` (the stamps of one are off the other's grid, or land on it 10 samples apart),
other `joints`, or a controller whose `torque_limit` is above the plant's (its larger commands
would be saturated by the plant). Each node therefore publishes its `LoopSettings` once on
`~/loop_config` (diagnostic_msgs/DiagnosticArray, reliable, transient local: a peer that
starts later still gets it) and reads its peer's. A disagreement ends both processes with
`EXIT_PEER_MISMATCH` and one line that names both values (`disagreements`).

Whose settings count: only those published by a node of the configured peer name
(`plant_name` / `controller_name`, the loop's binding rule, dsmc_ros.nodes.binding), and only
while exactly one such publisher is in the graph: two candidates are reported, never chosen
between, so a stranger that names its node like the peer cannot make a node exit by itself
(it would first have to be the only such node). The plant's `mode` tells the controller
whether the stream may legitimately run ahead of it (realtime) or never does (lockstep).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import json
import math
import os
import socket
import time
from typing import Any, Final

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message

from .binding import PeerBinding
from .publisher_take import gid_text, PublisherTake
from .waitset import ManualCallbackGroup
from ..interface import CONTROLLER_NODE, escape_text, PLANT_NODE, Topic

CONFIG_QOS: Final = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL)
MAX_CONFIG_BYTES: Final = 64 * 1024
"""A larger loop_config message is nobody's settings: it is dropped unread."""
LINGER: Final = 5.0
"""Longest wait, after a disagreement, for the peer to see it and stop too [s]."""
SAMPLE_TIME_TOLERANCE: Final = 1e-12
"""Relative difference of two sample times that still counts as equal (text round trips)."""


@dataclass(frozen=True)
class LoopSettings:
    """What one side of the loop runs with.

    Attributes:
        role: 'plant' or 'controller'.
        sample_time: Ts [s].
        joints: Joint names (matched by name: the order does not matter).
        torque_limits: Largest torque per joint [N m], in `joints` order.
        mode: The plant's mode (lockstep, realtime); '' for the controller.

    """

    role: str
    sample_time: float
    joints: tuple[str, ...]
    torque_limits: tuple[float, ...]
    mode: str = ''

    def to_status(self, name: str, stopping: bool = False) -> DiagnosticStatus:
        """Return the settings as the one status of a loop_config message.

        `stopping`: the node is about to exit because it disagrees with its peer.
        """
        values = {'role': self.role, 'sample_time': repr(self.sample_time),
                  'joints': json.dumps(list(self.joints)),
                  'torque_limits': json.dumps(list(self.torque_limits)), 'mode': self.mode,
                  'pid': str(os.getpid()), 'host': socket.gethostname(),
                  'stopping': 'true' if stopping else 'false'}
        return DiagnosticStatus(level=DiagnosticStatus.OK, name=name, message='loop config',
                                hardware_id='dsmc_ros',
                                values=[KeyValue(key=k, value=v) for k, v in values.items()])

    @classmethod
    def from_status(cls, status: Any) -> LoopSettings | None:
        """Read the settings of a loop_config status; None if it is not one."""
        values = {str(kv.key): str(kv.value) for kv in status.values}
        try:
            joints = tuple(str(name) for name in json.loads(values['joints']))
            limits = tuple(float(value) for value in json.loads(values['torque_limits']))
            settings = cls(values['role'], float(values['sample_time']), joints, limits,
                           values.get('mode', ''))
        except (KeyError, TypeError, ValueError):
            return None
        if (settings.role not in ('plant', 'controller') or len(limits) != len(joints)
                or not (math.isfinite(settings.sample_time) and settings.sample_time > 0.0)
                or any(math.isnan(limit) or limit <= 0.0 for limit in limits)):
            return None
        return settings

    def limits_by_joint(self) -> dict[str, float]:
        """Return {joint: torque limit}."""
        return dict(zip(self.joints, self.torque_limits))


def _names(joints: Sequence[str]) -> str:
    return '[' + ', '.join(joints) + ']'


def disagreements(plant: LoopSettings, controller: LoopSettings) -> list[str]:
    """Return one phrase per setting the two sides disagree on, naming both values."""
    problems = []
    scale = max(plant.sample_time, controller.sample_time)
    if abs(plant.sample_time - controller.sample_time) > SAMPLE_TIME_TOLERANCE * scale:
        problems.append(f'sample_time differs: {PLANT_NODE} {plant.sample_time:g} s, '
                        f'{CONTROLLER_NODE} {controller.sample_time:g} s')
    if set(plant.joints) != set(controller.joints):
        problems.append(f'joints differ: {PLANT_NODE} {_names(plant.joints)}, '
                        f'{CONTROLLER_NODE} {_names(controller.joints)}')
    else:
        plant_limits = plant.limits_by_joint()
        above = [(joint, limit, plant_limits[joint])
                 for joint, limit in controller.limits_by_joint().items()
                 if limit > plant_limits[joint]]
        if above:
            problems.append(
                'the controller may command more torque than the plant accepts: '
                + ', '.join(f'{joint} {CONTROLLER_NODE} torque_limit {mine:g} N m > '
                            f'{PLANT_NODE} torque_limit {theirs:g} N m'
                            for joint, mine, theirs in above))
    return problems


class Handshake:
    """Publish this node's loop settings and check the peer's.

    Args:
        node: The plant or the controller.
        mine: This node's settings.
        own_topic: The topic this node publishes on.
        peer_topic: The peer's topic.
        peer_name: The peer's node name (`plant_name` / `controller_name`; '' for any).

    """

    def __init__(self, node: Node, mine: LoopSettings, own_topic: Topic, peer_topic: Topic,
                 peer_name: str) -> None:
        self._node = node
        self.mine = mine
        self.peer: LoopSettings | None = None
        """The peer's settings, once known (the live checks of torque_limit use them)."""
        self._publisher = node.create_publisher(DiagnosticArray, own_topic.published_as,
                                                CONFIG_QOS)
        self._subscription = node.create_subscription(
            DiagnosticArray, peer_topic.name, lambda message: None, CONFIG_QOS,
            callback_group=ManualCallbackGroup())
        self._take = PublisherTake.create(self._subscription)
        # The binding's graph lookup names each publisher's node; nothing is ever bound.
        self._names = PeerBinding(node, self._subscription.topic_name, peer_name,
                                  lambda counter, reason: None, 'loop_config')
        self._peer_name = peer_name or 'the peer'
        self._pending: dict[bytes, LoopSettings] = {}  # by publisher GID, node not known yet
        self._from: dict[bytes, LoopSettings] = {}  # by GID, from nodes named like the peer
        self._reported: set[frozenset[bytes]] = set()
        self._stopping: set[bytes] = set()  # GIDs whose node said it stops (a disagreement)
        self.publish(mine)

    def publish(self, mine: LoopSettings, stopping: bool = False) -> None:
        """Publish (again: after a live change, or when stopping) this node's settings."""
        self.mine = mine
        array = DiagnosticArray(status=[mine.to_status(self._node.get_fully_qualified_name(),
                                                       stopping)])
        array.header.stamp = self._node.get_clock().now().to_msg()
        self._publisher.publish(array)

    def torque_limit_refusal(self, limits: Sequence[float]) -> str | None:
        """Return why this node may not set its torque limits to `limits` now (None: it may).

        `limits` are per joint, in this node's `joints` order. A controller's limit above the
        plant's would have its commands saturated, a plant's below the controller's likewise:
        refused while the peer's settings are known.
        """
        peer = self.peer
        if peer is None:
            return None
        theirs = peer.limits_by_joint()
        mine = dict(zip(self.mine.joints, limits))
        if self.mine.role == 'controller':
            wrong = [joint for joint, limit in theirs.items() if limit < mine.get(joint, 0.0)]
            where = "above the plant's"
        else:
            wrong = [joint for joint, limit in theirs.items()
                     if limit > mine.get(joint, math.inf)]
            where = "below the controller's"
        if not wrong:
            return None
        if all(limit == limits[0] for limit in limits):
            value = f'{limits[0]:g} N m'
        else:
            value = ', '.join(f'{joint} {mine[joint]:g} N m' for joint in wrong if joint in mine)
        shown = ', '.join(f'{joint} {theirs[joint]:g} N m' for joint in wrong)
        return (f'torque_limit {value} is {where} torque_limit ({shown}): its commands would be '
                'saturated')

    def linger(self, timeout: float = LINGER) -> None:
        """Before exiting on a disagreement: stay in the graph until the peer knows.

        The peer names our settings by our node's entry in its graph; if we left before it
        looked, it could not tell our settings from a stranger's and would run on (waiting
        forever in lockstep). So we say we are stopping, and wait until the peer says so too,
        or no node of the peer's name publishes settings any more, or `timeout` [s].
        """
        self.publish(self.mine, stopping=True)
        deadline = time.monotonic() + timeout
        while self._take is not None and time.monotonic() < deadline:
            self._read()
            peers = {gid for gid in self._names.publisher_gids()
                     if not (self._names.name_of(gid) or '!').startswith('!')}
            if not peers or peers & self._stopping:
                return
            time.sleep(0.05)

    def close(self) -> None:
        """Free the taker's buffer (before the node is destroyed)."""
        if self._take is not None:
            self._take.close()

    def _read(self) -> None:
        """Take every queued loop_config message into `_pending` by publisher GID."""
        while True:
            if self._take is None:
                taken = self._subscription.handle.take_message(DiagnosticArray, False)
                if taken is None:
                    return
                message, gid = taken[0], b''
            else:
                raw = self._take.take(MAX_CONFIG_BYTES)
                if raw is None:
                    return
                data, gid = raw
                if data is None:
                    continue  # larger than any settings: dropped unread
                try:
                    message = deserialize_message(data, DiagnosticArray)
                except Exception:  # noqa: B902 - rmw raises a bare RuntimeError on bad CDR
                    continue
            if gid:
                self._names.name_of(gid)  # looked up now, while the publisher is in the graph
            for status in message.status:
                settings = LoopSettings.from_status(status)
                if settings is not None:
                    self._pending[gid] = settings
                    if any(kv.key == 'stopping' and kv.value == 'true' for kv in status.values):
                        self._stopping.add(gid)

    def check(self) -> str | None:
        """Read the peer's settings; return the line to exit with if they disagree, else None.

        Settings count once the graph names their publisher's node as the peer; settings of
        other nodes are ignored; while two publishers in the graph are named like the peer,
        that is logged once and neither is chosen.
        """
        self._read()
        if self._take is None:  # no publisher identities: the latest settings count
            self._from = dict(self._pending)
            self._pending.clear()
        else:
            current = self._names.publisher_gids()
            candidates = {gid for gid in current
                          if not (self._names.name_of(gid) or '!').startswith('!')}
            for gid in list(self._pending):
                # the name is looked up (and kept) while the publisher is in the graph, so a
                # peer that disagreed and already stopped still counts
                name = self._names.name_of(gid)
                if name is not None:
                    settings = self._pending.pop(gid)
                    if not name.startswith('!'):
                        self._from[gid] = settings
            if any(gid in candidates for gid in self._from):
                self._from = {gid: s for gid, s in self._from.items() if gid in candidates}
            if len(candidates) > 1:
                if frozenset(candidates) not in self._reported:
                    self._reported.add(frozenset(candidates))
                    self._node.get_logger().error(
                        f'{len(candidates)} nodes named {self._peer_name} publish loop '
                        f'settings (gids {", ".join(gid_text(gid) for gid in candidates)}): '
                        'not choosing between them')
                return None
        if not self._from:
            return None
        settings = list(self._from.values())[-1]  # the latest
        if settings != self.peer:
            self.peer = settings
            self._node.get_logger().info(
                f'{self._peer_name} runs with Ts = {settings.sample_time:g} s, joints '
                f'{_names(settings.joints)}' + (f', {settings.mode}' if settings.mode else ''))
        plant, controller = ((self.mine, settings) if self.mine.role == 'plant'
                             else (settings, self.mine))
        if plant.role != 'plant' or controller.role != 'controller':
            return None  # not the peer's role: nothing to compare
        problems = disagreements(plant, controller)
        if not problems:
            return None
        return escape_text('; '.join(problems) + ': start both with the same params file')
