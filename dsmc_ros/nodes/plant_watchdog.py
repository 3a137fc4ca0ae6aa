"""The plant's watchdog over its controller's answers, and the status it shows on /diagnostics.

No valid answer for `command_timeout` (wall time) trips it:

- realtime: the plant applies zero torque until answers return; the status turns ERROR at once
  (published then, not at the next 1 Hz status: the stretch may be short) and the binding is
  released, so a restarted controller is bound again;
- lockstep: the plant holds simulation time and re-publishes the state; the status turns WARN
  (a frozen simulation moves nothing).

The first valid answer ends a trip: the status is OK again. While the plant runs untripped its
status is WARN for commands from other publishers or a joint speed beyond
`velocity_warn_bound`, ERROR while two candidate controllers keep it from binding either.
"""
from __future__ import annotations

from collections.abc import Callable

from .binding import PeerBinding
from .glue import Diagnostics


class PlantWatchdog:
    """Trip, status and end of a trip, for the plant node.

    Args:
        node: The plant (its logger).
        diagnostics: Its counters and status.
        binding: The command input's binding (released at a trip).
        command_timeout: Returns the live `command_timeout` [s].

    """

    def __init__(self, node: object, diagnostics: Diagnostics, binding: PeerBinding,
                 command_timeout: Callable[[], float]) -> None:
        self._logger = node.get_logger()  # type: ignore[attr-defined]
        self._diagnostics = diagnostics
        self._binding = binding
        self._command_timeout = command_timeout
        self.tripped = False
        self._foreign_reported = 0

    def zero_torque(self, silent: float) -> None:
        """realtime: trip to zero torque (once per stretch), status ERROR at once."""
        if self.tripped:
            return
        self.tripped = True
        self._diagnostics.counts['command_timeouts'] += 1
        message = (f'no valid command for {silent:.2f} s (command_timeout '
                   f'{self._command_timeout():g} s): zero torque')
        self._diagnostics.set_status(Diagnostics.ERROR_LEVEL, message)
        self._diagnostics.publish()
        self._binding.release('no valid command within command_timeout')
        self._logger.error(f'{message} until answers return')

    def time_held(self, silent: float, sample: int) -> None:
        """lockstep: the answer to state `sample` is late: count the re-publication, WARN."""
        counts = self._diagnostics.counts
        counts['command_timeouts'] += 1
        counts['republished_states'] += 1
        if not self.tripped:
            self.tripped = True
            self._diagnostics.set_status(Diagnostics.WARN_LEVEL, 'no command: time held')
            self._binding.release('no valid command within command_timeout')
        self._logger.warning(
            f'no valid command for {silent:.2f} s at sample {sample}: holding simulation time '
            'and re-publishing the state', throttle_duration_sec=2.0)

    def answered(self) -> None:
        """End a trip: a valid answer came."""
        if self.tripped:
            self.tripped = False
            self._diagnostics.set_status(Diagnostics.OK_LEVEL, 'running')
            self._logger.info('answers are back: resuming')

    def update_status(self, running: bool, speed: float, speed_bound: float) -> None:
        """Set the status of the last period (the diagnostics' before_publish).

        Args:
            running: The plant's loop runs (not waiting, starting or finished).
            speed: The largest |dq| now [rad/s or m/s].
            speed_bound: `velocity_warn_bound`.

        """
        diagnostics = self._diagnostics
        foreign = diagnostics.counts['command_publisher'] - self._foreign_reported
        self._foreign_reported += foreign
        if running and not self.tripped:
            if foreign:
                diagnostics.set_status(
                    Diagnostics.WARN_LEVEL, f'rejected {foreign} command(s) from other '
                    f'publishers (bound to {self._binding.bound_name or "none yet"})')
            elif speed > speed_bound:
                diagnostics.set_status(
                    Diagnostics.WARN_LEVEL, f'joint speed {speed:.3g} rad/s beyond '
                    f'velocity_warn_bound {speed_bound:g} rad/s')
            else:
                diagnostics.set_status(Diagnostics.OK_LEVEL, 'running')
        if self._binding.ambiguous:  # no key, two controllers: neither is bound
            diagnostics.set_status(Diagnostics.ERROR_LEVEL, self._binding.ambiguity())
