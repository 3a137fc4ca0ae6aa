"""Process-level set-up of a node process: stop signals, the Fast DDS profile, real-time.

rclpy 7.1.6 with its default `SignalHandlerOptions.ALL` handles SIGINT and SIGTERM by shutting
the context down and, for SIGINT, raising KeyboardInterrupt at any bytecode. A node process that
must stop cleanly (close a bag, finish a sample) initializes rclpy with
`SignalHandlerOptions.NO` and installs `StopRequest`, whose handlers only set a flag.
"""
from __future__ import annotations

from collections.abc import Mapping
import ctypes
from dataclasses import dataclass
import os
from pathlib import Path
import signal
from types import FrameType
from typing import Final

#: Fast DDS profile of a dsmc node with shared_memory true: deeper queues, 50 ms heartbeats.
FASTDDS_PROFILE: Final = Path(__file__).with_name('fastdds_nodes.xml')
#: Profile of a node without shared memory (parameter shared_memory false): UDP on the loopback.
FASTDDS_UDP_PROFILE: Final = Path(__file__).with_name('fastdds_udp.xml')
#: Where a node without shared memory looks for its peers under LOCALHOST discovery.
LOOPBACK_PEER: Final = '127.0.0.1'
#: RMW implementations that read Fast DDS profiles.
FASTDDS_RMW_IMPLEMENTATIONS: Final = ('rmw_fastrtps_cpp', 'rmw_fastrtps_dynamic_cpp')
#: Environment variables through which a user configures Fast DDS themselves.
FASTDDS_USER_VARIABLES: Final = (
    'FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE',
    'FASTDDS_BUILTIN_TRANSPORTS')
#: Profile file Fast DDS loads from the working directory when no variable names one.
FASTDDS_WORKING_DIRECTORY_PROFILE: Final = 'DEFAULT_FASTRTPS_PROFILES.xml'


def fastdds_profile_to_use(
        environ: Mapping[str, str], working_directory: Path,
        profile: Path = FASTDDS_PROFILE) -> tuple[Path | None, str]:
    """Decide whether a dsmc node process loads `profile`; return (profile or None, why).

    The user's own Fast DDS configuration wins: a profile file named by a variable or found in
    the working directory, or FASTDDS_BUILTIN_TRANSPORTS. Other RMW implementations do not
    read Fast DDS profiles.
    """
    rmw = environ.get('RMW_IMPLEMENTATION') or 'rmw_fastrtps_cpp'
    if rmw not in FASTDDS_RMW_IMPLEMENTATIONS:
        return None, f'RMW_IMPLEMENTATION is {rmw}: Fast DDS receive queues not changed.'
    for variable in FASTDDS_USER_VARIABLES:
        if environ.get(variable):
            return None, (f'{variable} is set: using that Fast DDS configuration, not '
                          f'{profile.name} (messages beyond its receive queues may be lost '
                          'at stop).')
    if (working_directory / FASTDDS_WORKING_DIRECTORY_PROFILE).is_file():
        return None, (f'{FASTDDS_WORKING_DIRECTORY_PROFILE} in {working_directory} '
                      f'configures Fast DDS: not using {profile.name}.')
    if not profile.is_file():
        return None, f'{profile} is missing: Fast DDS receive queues not changed.'
    return profile, (f'Fast DDS profile {profile} (deeper receive queues, 50 ms writer '
                     'heartbeats).')


def use_fastdds_profile(environ: dict[str, str], working_directory: Path) -> str:
    """Give this process the packaged Fast DDS profile unless the user has one; return why.

    Call before rclpy.init: Fast DDS reads the file once, when the participant is created.
    """
    profile, note = fastdds_profile_to_use(environ, working_directory)
    if profile is not None:
        environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(profile)
    return note


def use_transport(environ: dict[str, str], working_directory: Path,
                  shared_memory: bool) -> str:
    """Choose a node process's Fast DDS transport (before rclpy.init); return why.

    With shared memory the node loads the nodes' profile. Without it (the recorder's default,
    the plant's and the controller's in realtime), it talks over UDP only (fastdds_udp.xml
    explains why a realtime loop needs that): under LOCALHOST discovery, where rmw_fastrtps
    would add its own shared-memory transport, the process runs as SUBNET with a loopback-only
    interface whitelist and 127.0.0.1 as static peer, so that nothing leaves the host; under
    SUBNET it uses Fast DDS's built-in UDPv4 transport. The user's own Fast DDS configuration
    still wins.
    """
    if shared_memory:
        return use_fastdds_profile(environ, working_directory)
    profile, note = fastdds_profile_to_use(environ, working_directory, FASTDDS_UDP_PROFILE)
    if profile is None:
        return f'shared_memory is false but not applied: {note}'
    discovery = environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE') or 'LOCALHOST'
    if discovery == 'LOCALHOST':
        environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(profile)
        environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SUBNET'
        environ.pop('ROS_LOCALHOST_ONLY', None)  # it would force LOCALHOST back
        peers = [peer for peer in environ.get('ROS_STATIC_PEERS', '').split(';') if peer]
        environ['ROS_STATIC_PEERS'] = ';'.join(peers + [LOOPBACK_PEER] * (
            LOOPBACK_PEER not in peers))
        return (f'Fast DDS profile {profile}: UDP on the loopback only, no shared memory (a '
                'stalled subscriber cannot hold up this process).')
    if discovery in ('SUBNET', 'SYSTEM_DEFAULT'):
        environ['FASTDDS_BUILTIN_TRANSPORTS'] = 'UDPv4'
        return ('FASTDDS_BUILTIN_TRANSPORTS=UDPv4: no shared memory (a stalled subscriber '
                'cannot hold up this process).')
    return ('shared_memory is false but not applied: ROS_AUTOMATIC_DISCOVERY_RANGE is '
            f'{discovery}.')


class StopRequest:
    """Set by SIGINT, SIGTERM or SIGHUP; the handler only counts (no I/O, no exception)."""

    SIGNALS: Final = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

    def __init__(self) -> None:
        """Create an unset request; `install` connects it to the signals."""
        self.signal_count = 0
        self.signal_number: int | None = None

    @property
    def requested(self) -> bool:
        """Return True once a stop signal arrived."""
        return self.signal_count > 0

    @property
    def signal_name(self) -> str:
        """Return the name of the first stop signal ('' before one came)."""
        if self.signal_number is None:
            return ''
        return signal.Signals(self.signal_number).name

    @property
    def hurried(self) -> bool:
        """Return True after a second stop signal (skip draining)."""
        return self.signal_count > 1

    def install(self) -> None:
        """Install the handlers (main thread only)."""
        for signal_number in self.SIGNALS:
            signal.signal(signal_number, self._handle)

    def _handle(self, signal_number: int, frame: FrameType | None) -> None:
        self.signal_count += 1
        if self.signal_number is None:
            self.signal_number = signal_number


@dataclass(frozen=True)
class RealtimeReport:
    """What the OS granted of the real-time settings a node asked for."""

    scheduling: str
    """'off' (not asked for), 'granted' (SCHED_FIFO), 'denied: <reason>' or NOT_OWN_PROCESS."""
    memory: str
    """'off', 'locked', 'denied: <reason>' or NOT_OWN_PROCESS."""

    @property
    def granted(self) -> bool:
        """True if everything that was asked for was granted."""
        return not (self.scheduling.startswith('denied') or self.memory.startswith('denied'))

    def describe(self, priority: int) -> str:
        """Return one log line."""
        scheduling = (f'SCHED_FIFO priority {priority} {self.scheduling}'
                      if self.scheduling != 'off' else 'normal scheduling')
        memory = {'off': 'memory not locked', 'locked': 'memory locked'}.get(
            self.memory, f'memory lock {self.memory}')
        return f'real-time settings: {scheduling}, {memory}'


_MCL_CURRENT: Final = 1
_MCL_FUTURE: Final = 2


class ProcessOwner:
    """Whether a node runs alone in its process (its executable), so may set process settings.

    Scheduling and locked memory belong to the whole process. A node that shares its process
    (a test, a composition of nodes) must not switch it: the process's other work, and every
    process it starts, would run at the node's priority. `run_node` claims the process before
    it makes the node.
    """

    claimed = False

    @classmethod
    def claim(cls) -> None:
        """Mark this process as a node's own (only node executables call this)."""
        cls.claimed = True


NOT_OWN_PROCESS: Final = ('skipped: the node shares its process (the settings apply to '
                          'plant_node and controller_node processes)')


def apply_realtime(priority: int, lock_memory: bool) -> RealtimeReport:
    """Ask for SCHED_FIFO at `priority` (0: leave the scheduling) for every thread, and mlockall.

    Every thread of the process is switched, not only the caller: the DDS receive threads that
    deliver the loop's messages exist by the time a node has read its parameters. Threads
    started later inherit the policy of the thread that starts them; processes started later do
    not (SCHED_RESET_ON_FORK). Call it again later to catch threads started meanwhile; it is
    idempotent. Nothing changes unless the node owns its process (`ProcessOwner`).
    """
    if not ProcessOwner.claimed:
        return RealtimeReport(NOT_OWN_PROCESS if priority > 0 else 'off',
                              NOT_OWN_PROCESS if lock_memory else 'off')
    scheduling = 'off'
    if priority > 0:
        scheduling = 'granted'
        try:
            parameters = os.sched_param(priority)
            # a child process (a tool the node starts) must not inherit the real-time policy
            policy = os.SCHED_FIFO | getattr(os, 'SCHED_RESET_ON_FORK', 0)
            for task in os.listdir('/proc/self/task'):
                try:
                    os.sched_setscheduler(int(task), policy, parameters)
                except ProcessLookupError:  # the thread ended meanwhile
                    continue
        except (OSError, AttributeError, ValueError) as error:
            scheduling = f'denied: {error}'
    memory = 'off'
    if lock_memory:
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
                memory = f'denied: {os.strerror(ctypes.get_errno())}'
            else:
                memory = 'locked'
        except (OSError, AttributeError) as error:
            memory = f'denied: {error}'
    return RealtimeReport(scheduling, memory)
