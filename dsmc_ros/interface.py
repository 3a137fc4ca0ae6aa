"""Interface facts of dsmc_ros: node names, topics and their types, status lines, exit codes.

Every node and tool takes these names from here, so a name exists once. No rclpy, no NumPy:
this module is the bottom layer and imports nothing of the package.

Topic names are relative: they resolve in the namespace of the node that uses them (and can be
remapped). A publisher may name its topic privately (``~/reference`` in node
``dsmc_controller`` is ``dsmc_controller/reference`` in the root namespace); `Topic.name` is
the name every other node uses.

Status lines are what the nodes print on stdout for `dsmc_bringup` (and scripts): one line per
event, ``<node>: <word> key=value ...``. `format_*` writes them, `parse_*` reads them back.
"""
from __future__ import annotations

from dataclasses import dataclass
import re
from typing import Final

PACKAGE: Final = 'dsmc_ros'

PLANT_NODE: Final = 'dsmc_plant'
CONTROLLER_NODE: Final = 'dsmc_controller'
RECORDER_NODE: Final = 'dsmc_recorder'

# Executables (`ros2 run dsmc_ros <executable>`) and the module whose main() each runs.
PLANT_EXECUTABLE: Final = 'plant_node'
CONTROLLER_EXECUTABLE: Final = 'controller_node'
RECORDER_EXECUTABLE: Final = 'recorder_node'


@dataclass(frozen=True)
class Topic:
    """A topic of the dsmc loop.

    Attributes:
        name: Relative name, as subscribers (recorder, analysis) use it.
        msgtype: Message type, 'pkg/msg/Name'.
        publisher_name: The name its publisher uses, where that differs (a private name).

    """

    name: str
    msgtype: str
    publisher_name: str | None = None

    @property
    def absolute(self) -> str:
        """The name in the root namespace, e.g. '/joint_states' (as stored in a bag)."""
        return self.name if self.name.startswith('/') else '/' + self.name

    @property
    def published_as(self) -> str:
        """The name the publisher passes to create_publisher."""
        return self.publisher_name or self.name


JOINT_STATES: Final = Topic('joint_states', 'sensor_msgs/msg/JointState')
"""Plant -> controller: q(k), dq(k), the torque held over [t_k-1, t_k); stamp t_k."""
EFFORT_COMMANDS: Final = Topic('effort_controller/commands', 'std_msgs/msg/Float64MultiArray')
"""Controller -> plant: tau(k) in joint order (ros2_control forward_command_controller)."""
REFERENCE: Final = Topic('dsmc_controller/reference', 'sensor_msgs/msg/JointState',
                         '~/reference')
"""Controller: qd(k), dqd(k), ddqd(k), stamped with the answered state's stamp."""
SLIDING_SURFACE: Final = Topic('dsmc_controller/sliding_surface', 'sensor_msgs/msg/JointState',
                               '~/sliding_surface')
"""Controller: sigma(k) of eq. (8) as position, stamped with the answered state's stamp."""
MASS_CHANGE: Final = Topic('dsmc_plant/mass_change', 'diagnostic_msgs/msg/DiagnosticArray',
                           '~/mass_change')
"""Plant: one message per payload change; reliable, transient local."""
CLOCK: Final = Topic('/clock', 'rosgraph_msgs/msg/Clock')
"""Plant: simulation time t_k, before each joint_states."""
DIAGNOSTICS: Final = Topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray')
"""Plant, controller: status and counters, 1 Hz."""
PARAMETER_EVENTS: Final = Topic('/parameter_events', 'rcl_interfaces/msg/ParameterEvent')
"""Every node: parameter declarations and changes."""

LOOP_TOPICS: Final = (JOINT_STATES, EFFORT_COMMANDS, REFERENCE, SLIDING_SURFACE,
                      PARAMETER_EVENTS, MASS_CHANGE, CLOCK, DIAGNOSTICS)
"""What the recorder records by default, in this order."""
TRANSIENT_LOCAL_TOPICS: Final = frozenset({MASS_CHANGE.name})
"""Topics whose publishers are transient local (a late subscriber still gets their history)."""
TOPIC_TYPES: Final = {topic.name: topic.msgtype for topic in LOOP_TOPICS}

APPLY_MASS_CHANGE_SERVICE: Final = '~/apply_mass_change'
"""Plant service (std_srvs/srv/Trigger): apply mass_change_m1, mass_change_m2 now."""

# Exit codes of the plant (the node whose exit ends a run).
EXIT_OK: Final = 0
EXIT_DIVERGED: Final = 3


# --- status lines --------------------------------------------------------------------------

@dataclass(frozen=True)
class Progress:
    """The plant's progress, printed about once per wall second."""

    time: float
    total: float
    samples_per_second: float

    @property
    def fraction(self) -> float:
        """Simulated fraction of the duration, 0..1."""
        return min(max(self.time / self.total, 0.0), 1.0) if self.total > 0.0 else 0.0


@dataclass(frozen=True)
class PlantDone:
    """The plant's final report."""

    exit_code: int
    samples: int
    wall_time: float
    overruns: int = 0


@dataclass(frozen=True)
class RecorderReady:
    """The recorder's bag is open and its subscriptions exist."""

    pid: int


@dataclass(frozen=True)
class RecorderMatched:
    """The number of publishers a recorder subscription has matched changed."""

    topic: str
    publishers: int


_PROGRESS: Final = re.compile(
    rf'{PLANT_NODE}: progress t=(?P<time>\S+)/(?P<total>\S+) s samples_per_s=(?P<rate>\S+)')
_DONE: Final = re.compile(
    rf'{PLANT_NODE}: done exit=(?P<exit>-?\d+) samples=(?P<samples>\d+) wall_s=(?P<wall>\S+)'
    r'(?: overruns=(?P<overruns>\d+))?')
_READY: Final = re.compile(rf'{RECORDER_NODE}: ready pid=(?P<pid>\d+)')
_MATCHED: Final = re.compile(rf'{RECORDER_NODE}: matched (?P<topic>\S+) publishers=(?P<count>\d+)')

RECORDER_READY_PREFIX: Final = f'{RECORDER_NODE}: ready'
"""What `dsmc_bringup` waits for before it starts the other nodes."""


def format_progress_line(time: float, total: float, samples_per_second: float) -> str:
    """Return the plant's progress line."""
    return (f'{PLANT_NODE}: progress t={time:.4f}/{total:.4f} s '
            f'samples_per_s={samples_per_second:.1f}')


def format_done_line(exit_code: int, samples: int, wall_time: float, overruns: int) -> str:
    """Return the plant's final line."""
    return (f'{PLANT_NODE}: done exit={exit_code} samples={samples} wall_s={wall_time:.3f} '
            f'overruns={overruns}')


def format_ready_line(pid: int) -> str:
    """Return the recorder's ready line."""
    return f'{RECORDER_READY_PREFIX} pid={pid}'


def format_matched_line(topic: str, publishers: int) -> str:
    """Return the recorder's line when a subscription's matched publishers change."""
    return f'{RECORDER_NODE}: matched {topic} publishers={publishers}'


def parse_progress_line(line: str) -> Progress | None:
    """Return the progress in a plant line, or None if `line` is not one."""
    match = _PROGRESS.search(line)
    if match is None:
        return None
    try:
        return Progress(float(match['time']), float(match['total']), float(match['rate']))
    except ValueError:
        return None


def parse_done_line(line: str) -> PlantDone | None:
    """Return the plant's final report in `line`, or None."""
    match = _DONE.search(line)
    if match is None:
        return None
    try:
        return PlantDone(int(match['exit']), int(match['samples']), float(match['wall']),
                         int(match['overruns'] or 0))
    except ValueError:
        return None


def parse_ready_line(line: str) -> RecorderReady | None:
    """Return the recorder's ready report in `line`, or None."""
    match = _READY.search(line)
    return None if match is None else RecorderReady(int(match['pid']))


def parse_matched_line(line: str) -> RecorderMatched | None:
    """Return the recorder's matched report in `line`, or None."""
    match = _MATCHED.search(line)
    return None if match is None else RecorderMatched(match['topic'], int(match['count']))
