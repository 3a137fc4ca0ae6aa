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

from collections.abc import Mapping
from dataclasses import dataclass, field
import hashlib
import os
import re
import stat
from typing import Final
import unicodedata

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
JOINT_COMMANDS: Final = Topic('joint_commands', 'sensor_msgs/msg/JointState')
"""Controller -> plant: tau(k) as effort, by joint name, stamped with state k's stamp.

The plant's default command input: the stamp names the state the command answers, so the plant
applies it to that state only."""
EFFORT_COMMANDS: Final = Topic('effort_controller/commands', 'std_msgs/msg/Float64MultiArray')
"""Controller -> plant: tau(k) in joint order (ros2_control forward_command_controller).

Unstamped: a plant that uses it (command_interface effort_commands) pairs a command with the
last state it published."""
REFERENCE: Final = Topic('dsmc_controller/reference', 'sensor_msgs/msg/JointState',
                         '~/reference')
"""Controller: qd(k), dqd(k), ddqd(k), stamped with the answered state's stamp."""
SLIDING_SURFACE: Final = Topic('dsmc_controller/sliding_surface', 'sensor_msgs/msg/JointState',
                               '~/sliding_surface')
"""Controller: sigma(k) of eq. (8) as position, stamped with the answered state's stamp."""
MASS_CHANGE: Final = Topic('dsmc_plant/mass_change', 'diagnostic_msgs/msg/DiagnosticArray',
                           '~/mass_change')
"""Plant: one message per payload change; reliable, transient local."""
PLANT_PARAMETER_CHANGES: Final = Topic('dsmc_plant/parameter_changes',
                                       'diagnostic_msgs/msg/DiagnosticArray',
                                       '~/parameter_changes')
"""Plant: its parameter values at the start, then each accepted change, stamped with the
simulation time it takes effect; signed with a run key (/parameter_events cannot carry a tag).
Reliable, transient local."""
CONTROLLER_PARAMETER_CHANGES: Final = Topic('dsmc_controller/parameter_changes',
                                            'diagnostic_msgs/msg/DiagnosticArray',
                                            '~/parameter_changes')
"""Controller: as PLANT_PARAMETER_CHANGES, for its parameters."""
JOINT_TRAJECTORY: Final = Topic('dsmc_controller/joint_trajectory',
                                'trajectory_msgs/msg/JointTrajectory', '~/joint_trajectory')
"""Anyone -> controller (reference_type joint_trajectory): a trajectory to follow, with JTC's
semantics (docs/trajectories.md)."""
CONTROLLER_STATE: Final = Topic('dsmc_controller/controller_state',
                                'trajectory_msgs/msg/JointTrajectory', '~/controller_state')
"""Controller (joint_trajectory): JTC's state per answered sample, points [reference,
feedback, error, output], stamped with the answered state's stamp."""
TRAJECTORY_OUTCOME: Final = Topic('dsmc_controller/trajectory_outcome',
                                  'diagnostic_msgs/msg/DiagnosticArray', '~/trajectory_outcome')
"""Controller (joint_trajectory): one message per trajectory event (accepted, rejected,
succeeded, aborted, failed, preempted); reliable, transient local."""
CLOCK: Final = Topic('/clock', 'rosgraph_msgs/msg/Clock')
"""Plant: simulation time t_k, before each joint_states."""
DIAGNOSTICS: Final = Topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray')
"""Plant, controller: status and counters, 1 Hz."""
PARAMETER_EVENTS: Final = Topic('/parameter_events', 'rcl_interfaces/msg/ParameterEvent')
"""Every node: parameter declarations and changes."""
ROBOT_DESCRIPTION: Final = Topic('robot_description', 'std_msgs/msg/String')
"""Plant: the arm's URDF text, once at start (reliable, transient local, depth 1: as Jazzy's
robot_state_publisher publishes it, a name relative to the node's namespace as its is); the
controller may take its nominal model from it, and a viewer draws the arm from it (a bag holds
it as '/robot_description'). Its SHA-256 is in the plant's signed parameter record
(`robot_description_sha256`)."""

# Viewer topics (docs/visualisation.md): what RViz and Foxglove draw the arm from, with
# ROBOT_DESCRIPTION.
TF: Final = Topic('/tf', 'tf2_msgs/msg/TFMessage')
"""The moving joints' parent -> child transforms at the joint states, at a viewer's rate."""
TF_STATIC: Final = Topic('/tf_static', 'tf2_msgs/msg/TFMessage')
"""The fixed (and locked) joints' transforms, once; transient local."""
VIEWER_TRACKING: Final = Topic('/dsmc_viewer/tracking', 'sensor_msgs/msg/JointState')
"""Viewer bag: e(k) = q(k) - qd(k) as position [rad], tau(k) as effort [N m], per joint."""
VIEWER_BAG_SUFFIX: Final = '_viewer'
"""The recorder's companion viewer bag of bag `DIR` is `DIR_viewer` (`viewer_bag_path`)."""


def viewer_bag_path(bag_path: str | os.PathLike[str]) -> str:
    """Return the recorder's viewer bag of a bag: the folder `<bag>_viewer` beside it.

    A bag's storage file (`<bag>/<bag>.mcap`, `.db3`) names its folder.
    """
    path = os.path.normpath(os.fspath(bag_path))
    if path.endswith(('.mcap', '.db3')) and not os.path.isdir(path):
        path = os.path.dirname(path) or '.'
    return path + VIEWER_BAG_SUFFIX


LOOP_TOPICS: Final = (JOINT_STATES, JOINT_COMMANDS, EFFORT_COMMANDS, REFERENCE, SLIDING_SURFACE,
                      PARAMETER_EVENTS, MASS_CHANGE, CLOCK, DIAGNOSTICS, PLANT_PARAMETER_CHANGES,
                      CONTROLLER_PARAMETER_CHANGES, ROBOT_DESCRIPTION, JOINT_TRAJECTORY,
                      CONTROLLER_STATE, TRAJECTORY_OUTCOME)
"""What the recorder records by default, in this order (the trajectory topics exist with
`reference_type: joint_trajectory` only)."""
STAMPED_TOPICS: Final = frozenset({JOINT_STATES.name, JOINT_COMMANDS.name, REFERENCE.name,
                                   SLIDING_SURFACE.name, CLOCK.name})
"""Per-sample topics whose messages begin with the sample's stamp (a header, or /clock's time):
the recorder counts their distinct stamps, so a bag's completeness can be checked."""
PLANT_SAMPLE_TOPICS: Final = (JOINT_STATES.name, CLOCK.name)
"""Per-sample topics of the plant: one distinct stamp per state it published."""
CONTROLLER_SAMPLE_TOPICS: Final = (JOINT_COMMANDS.name, REFERENCE.name, SLIDING_SURFACE.name)
"""Per-sample topics of the controller: one distinct stamp per state it answered."""
PLANT_LOOP_CONFIG: Final = Topic('dsmc_plant/loop_config', 'diagnostic_msgs/msg/DiagnosticArray',
                                 '~/loop_config')
"""Plant: what a controller must agree with (sample_time, joints, torque limit, mode); reliable,
transient local, once at start and after a live change (dsmc_ros.nodes.handshake)."""
CONTROLLER_LOOP_CONFIG: Final = Topic('dsmc_controller/loop_config',
                                      'diagnostic_msgs/msg/DiagnosticArray', '~/loop_config')
"""Controller: the same for the plant to check (sample_time, joints, torque limit)."""
TRANSIENT_LOCAL_TOPICS: Final = frozenset({MASS_CHANGE.name, PLANT_PARAMETER_CHANGES.name,
                                           CONTROLLER_PARAMETER_CHANGES.name,
                                           ROBOT_DESCRIPTION.name, TRAJECTORY_OUTCOME.name})
"""Topics whose publishers are transient local (a late subscriber still gets their history)."""
TOPIC_TYPES: Final = {topic.name: topic.msgtype for topic in LOOP_TOPICS}

ROLE_PLANT: Final = 'plant'
ROLE_CONTROLLER: Final = 'controller'
SIGNED_BY: Final = {
    JOINT_STATES.name: ROLE_PLANT, MASS_CHANGE.name: ROLE_PLANT,
    PLANT_PARAMETER_CHANGES.name: ROLE_PLANT, JOINT_COMMANDS.name: ROLE_CONTROLLER,
    EFFORT_COMMANDS.name: ROLE_CONTROLLER, REFERENCE.name: ROLE_CONTROLLER,
    SLIDING_SURFACE.name: ROLE_CONTROLLER, CONTROLLER_PARAMETER_CHANGES.name: ROLE_CONTROLLER}
"""With a run key (dsmc_ros.runkey): the topics whose messages carry a tag, and the role of the
node that signs them. /diagnostics carries tags too, of either role (each node signs its own
status); /clock and /parameter_events cannot carry one."""

APPLY_MASS_CHANGE_SERVICE: Final = '~/apply_mass_change'
"""Plant service (std_srvs/srv/Trigger): apply the configured payload change now (the paper's
arm: mass_change_m1, mass_change_m2)."""
ROBOT_DESCRIPTION_SHA256: Final = 'robot_description_sha256'
"""The value of the plant's initial parameter record that holds the SHA-256 (hex, as JSON text)
of the text it publishes on `robot_description` (`description_sha256`)."""


def description_sha256(text: str) -> str:
    """Return the SHA-256 of a robot_description text (its UTF-8 bytes), as hex."""
    return hashlib.sha256(text.encode('utf-8', 'surrogatepass')).hexdigest()


# Exit codes of the nodes (docs/exit-codes.md).
EXIT_OK: Final = 0
"""Done, or stopped by SIGINT / SIGTERM."""
EXIT_FAILURE: Final = 1
"""An unexpected error (the recorder: a bag error, e.g. a full disk)."""
EXIT_CONFIG: Final = 2
"""Bad parameters or params file."""
EXIT_DIVERGED: Final = 3
"""The plant's state diverged."""
EXIT_START_TIMEOUT: Final = 4
"""realtime plant: sample 0 was not answered within start_timeout."""
EXIT_DUPLICATE_NODE: Final = 5
"""Another live node has this node's name."""
EXIT_PEER_MISMATCH: Final = 6
"""The loop's peer (plant or controller) runs with another sample_time, other joints or a
torque limit this node cannot work with (the line names both values)."""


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
    """The plant's final report; `fields` holds every key=value of the line as text."""

    exit_code: int
    samples: int
    wall_time: float
    overruns: int = 0
    fields: Mapping[str, str] = field(default_factory=dict, compare=False)

    def count(self, name: str, default: int = 0) -> int:
        """Return the integer field `name` (e.g. 'states', 'deadline_misses')."""
        try:
            return int(self.fields.get(name, default))
        except ValueError:
            return default


@dataclass(frozen=True)
class ControllerDone:
    """The controller's final report."""

    answered: int
    """Distinct states answered: one stamp on each of its per-sample topics."""
    resent: int
    """Answers sent again for a re-published state."""
    fields: Mapping[str, str] = field(default_factory=dict, compare=False)


@dataclass(frozen=True)
class RecordedTopic:
    """What the recorder wrote for one topic, printed when it closes the bag."""

    topic: str
    messages: int
    stamps: int | None
    """Distinct stamps of a stamped topic (None for the others); with a run key, of the
    messages whose tag is right only."""
    unauthenticated: int | None = None
    """With a run key: the messages whose tag is missing or wrong (None: no key, or a topic
    that cannot carry a tag)."""


@dataclass(frozen=True)
class NodeError:
    """A node's one-line account of why it is about to exit with an error."""

    node: str
    message: str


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
_FIELD: Final = re.compile(r'(?P<key>[a-z_0-9]+)=(?P<value>\S*)')
_CONTROLLER_DONE: Final = re.compile(rf'{CONTROLLER_NODE}: done (?P<fields>[^\n]*)')
_RECORDED: Final = re.compile(
    rf'{RECORDER_NODE}: recorded (?P<topic>\S+) messages=(?P<messages>\d+)'
    r'(?: stamps=(?P<stamps>\d+))?(?: unauthenticated=(?P<unauthenticated>\d+))?')
_ERROR: Final = re.compile(r'(?P<node>dsmc_[a-z_]+): error (?P<message>.+)$', re.MULTILINE)
_MATCHED: Final = re.compile(rf'{RECORDER_NODE}: matched (?P<topic>\S+) publishers=(?P<count>\d+)')

RECORDER_READY_PREFIX: Final = f'{RECORDER_NODE}: ready'
"""What `dsmc_bringup` waits for before it starts the other nodes."""


def format_progress_line(time: float, total: float, samples_per_second: float) -> str:
    """Return the plant's progress line."""
    return (f'{PLANT_NODE}: progress t={time:.4f}/{total:.4f} s '
            f'samples_per_s={samples_per_second:.1f}')


def _fields_text(fields: Mapping[str, object]) -> str:
    return ' '.join(f'{key}={value}' for key, value in fields.items())


def format_done_line(exit_code: int, samples: int, wall_time: float, overruns: int,
                     fields: Mapping[str, object] | None = None) -> str:
    """Return the plant's final line; `fields` adds key=value pairs (values without spaces)."""
    line = (f'{PLANT_NODE}: done exit={exit_code} samples={samples} wall_s={wall_time:.3f} '
            f'overruns={overruns}')
    return f'{line} {_fields_text(fields)}' if fields else line


def format_controller_done_line(answered: int, resent: int,
                                fields: Mapping[str, object] | None = None) -> str:
    """Return the controller's final line."""
    line = f'{CONTROLLER_NODE}: done answered={answered} resent={resent}'
    return f'{line} {_fields_text(fields)}' if fields else line


def format_recorded_line(topic: str, messages: int, stamps: int | None,
                         unauthenticated: int | None = None) -> str:
    """Return the recorder's line about one topic of the closed bag.

    `unauthenticated` (with a run key) is added last, so older readers still read the line.
    """
    line = f'{RECORDER_NODE}: recorded {topic} messages={messages}'
    if stamps is not None:
        line = f'{line} stamps={stamps}'
    return line if unauthenticated is None else f'{line} unauthenticated={unauthenticated}'


def format_error_line(node: str, message: str) -> str:
    """Return a node's one-line error (the message on one line, control characters escaped)."""
    return f'{node}: error ' + escape_text(' '.join(message.split()))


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


def _rest_of_line(text: str, match: re.Match[str]) -> str:
    """Return the text from the match's start to the end of its line."""
    end = text.find('\n', match.start())
    return text[match.start():] if end < 0 else text[match.start():end]


def parse_done_line(line: str) -> PlantDone | None:
    """Return the plant's final report in `line`, or None."""
    match = _DONE.search(line)
    if match is None:
        return None
    try:
        fields = {m['key']: m['value'] for m in _FIELD.finditer(_rest_of_line(line, match))}
        return PlantDone(int(match['exit']), int(match['samples']), float(match['wall']),
                         int(match['overruns'] or 0), fields)
    except ValueError:
        return None


def parse_controller_done_line(line: str) -> ControllerDone | None:
    """Return the controller's final report in `line`, or None."""
    match = _CONTROLLER_DONE.search(line)
    if match is None:
        return None
    fields = {m['key']: m['value'] for m in _FIELD.finditer(match['fields'])}
    try:
        return ControllerDone(int(fields['answered']), int(fields['resent']), fields)
    except (KeyError, ValueError):
        return None


def parse_recorded_line(line: str) -> RecordedTopic | None:
    """Return the recorder's report about one topic in `line`, or None."""
    match = _RECORDED.search(line)
    if match is None:
        return None
    stamps, unauthenticated = match['stamps'], match['unauthenticated']
    return RecordedTopic(match['topic'], int(match['messages']),
                         None if stamps is None else int(stamps),
                         None if unauthenticated is None else int(unauthenticated))


def parse_error_line(line: str) -> NodeError | None:
    """Return a node's error report in `line`, or None."""
    match = _ERROR.search(line)
    return None if match is None else NodeError(match['node'], match['message'].strip())


def parse_ready_line(line: str) -> RecorderReady | None:
    """Return the recorder's ready report in `line`, or None."""
    match = _READY.search(line)
    return None if match is None else RecorderReady(int(match['pid']))


def parse_matched_line(line: str) -> RecorderMatched | None:
    """Return the recorder's matched report in `line`, or None."""
    match = _MATCHED.search(line)
    return None if match is None else RecorderMatched(match['topic'], int(match['count']))


# --- text and files from outside -----------------------------------------------------------

CONTROL_CATEGORIES: Final = frozenset({'Cc', 'Cf', 'Cs', 'Zl', 'Zp'})
"""Unicode categories `escape_text` escapes: controls (C0, DEL, C1: newline, ESC, BEL, ...),
format characters (bidi overrides, zero-width), lone surrogates, line and paragraph separators."""


def _is_control(character: str) -> bool:
    return unicodedata.category(character) in CONTROL_CATEGORIES


def escape_text(text: str) -> str:
    r"""Return `text` with every control or format character shown as an escape, e.g. ``\x1b``.

    For text from outside (a child's output line, a name or host from a message, a file name)
    before it reaches a terminal: ESC, BEL, a carriage return or a bidi override could
    otherwise rewrite what the terminal shows. ``\x..`` below U+0100, ``\u....`` or
    ``\U........`` above; everything else, backslashes included, stays as it is (the result is
    for reading, not for decoding back).
    """
    if text.isprintable():  # the common case, fast: nothing to escape
        return text
    return ''.join(repr(character)[1:-1] if _is_control(character) else character
                   for character in text)


def control_characters(text: str) -> str:
    r"""Return the control characters of `text`, escaped and in order of appearance ('' if none).

    E.g. ``'\n, \x1b'`` for a name with a newline and an ESC; what `escape_text` escapes.
    """
    seen: list[str] = []
    for character in text:
        if _is_control(character) and character not in seen:
            seen.append(character)
    return ', '.join(escape_text(character) for character in seen)


_FILE_TYPES: Final = (
    (stat.S_ISDIR, 'a directory'), (stat.S_ISFIFO, 'a FIFO (named pipe)'),
    (stat.S_ISCHR, 'a character device'), (stat.S_ISBLK, 'a block device'),
    (stat.S_ISSOCK, 'a socket'), (stat.S_ISREG, 'a regular file'))


def file_type_name(mode: int) -> str:
    """Return what a file of this `st_mode` is: 'a directory', 'a FIFO (named pipe)', ..."""
    return next((name for test, name in _FILE_TYPES if test(mode)), 'not a regular file')


def not_a_regular_file(path: str | os.PathLike[str]) -> str | None:
    """Return why `path` cannot be read as a file, or None for a regular file (links followed).

    E.g. 'it does not exist', 'it is a FIFO (named pipe), not a regular file'. Reading a FIFO
    blocks until someone writes to it and a device like /dev/zero never ends, so a tool checks
    this before it opens an input file.
    """
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return 'it does not exist'
    except OSError as error:
        return f'it cannot be read: {error.strerror or error}'
    if stat.S_ISREG(mode):
        return None
    return f'it is {file_type_name(mode)}, not a regular file'
