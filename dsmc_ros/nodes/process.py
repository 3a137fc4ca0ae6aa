"""Process-level set-up of a node process: stop signals and the Fast DDS profile.

rclpy 7.1.6 with its default `SignalHandlerOptions.ALL` handles SIGINT and SIGTERM by shutting
the context down and, for SIGINT, raising KeyboardInterrupt at any bytecode. A node process that
must stop cleanly (close a bag, finish a sample) initializes rclpy with
`SignalHandlerOptions.NO` and installs `StopRequest`, whose handlers only set a flag.
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
import signal
from types import FrameType
from typing import Final

#: Fast DDS participant profile of the recorder process: deeper receive queues.
FASTDDS_PROFILE: Final = Path(__file__).with_name('fastdds_recorder.xml')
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
    """Decide whether the recorder process loads `profile`; return (profile or None, why).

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
    return profile, f'Fast DDS profile {profile} (deeper receive queues).'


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
    def hurried(self) -> bool:
        """Return True after a second stop signal (skip draining)."""
        return self.signal_count > 1

    def install(self) -> None:
        """Install the handlers (main thread only)."""
        for signal_number in self.SIGNALS:
            signal.signal(signal_number, self._handle)

    def _handle(self, signal_number: int, frame: FrameType | None) -> None:
        self.signal_count += 1
        self.signal_number = signal_number
