"""Stop signals of a supervising process: one handler, from the first line to the last.

A run of dsmc_bringup has phases (checks, children, the bag check, the analysis, the summary),
and a SIGINT or SIGTERM may come in any of them, or between two. `StopSignals` is installed
once for all of them: every signal is recorded in the order it came (`received`) and passed to
the listeners (the supervisor's `request_stop`, so its children are stopped in order), and
inside `raising` the first one also interrupts the work in progress (`StopRequested`: the
analysis, which runs in this process). Nothing is lost between two phases, and nothing is
counted twice: the first signal is the stop, any later one asks to hurry.

Generic: nothing here knows about dsmc.
"""
from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
import contextlib
import signal
from types import FrameType
from typing import Final

STOP_SIGNALS: Final = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class StopRequested(BaseException):
    """The first stop signal, raised inside `StopSignals.raising`.

    A BaseException, not an Exception: no ``except Exception`` of the interrupted work
    catches it.
    """

    def __init__(self, signal_number: int) -> None:
        """Remember which signal it was."""
        super().__init__(signal_number)
        self.signal_number = signal_number


class StopSignals:
    """Record stop signals while `installed`; pass them on; interrupt work inside `raising`."""

    def __init__(self, signals: Sequence[int] = STOP_SIGNALS) -> None:
        """Prepare the handler for `signals`; nothing is installed before `installed`."""
        self.signals = tuple(signals)
        self.received: list[int] = []
        self._listeners: list[Callable[[int], None]] = []
        self._raising = False
        self._raised = False
        self._installed = False

    @property
    def first(self) -> int | None:
        """The first stop signal received, or None."""
        return self.received[0] if self.received else None

    def forward(self, listener: Callable[[int], None]) -> None:
        """Pass every stop signal to `listener`, those already received included (in order).

        `listener` runs inside the signal handler: it must only record (append to a list).
        """
        self._listeners.append(listener)
        for number in list(self.received):
            listener(number)

    def _handle(self, signal_number: int, frame: FrameType | None) -> None:
        self.received.append(signal_number)
        for listener in self._listeners:
            listener(signal_number)
        if self._raising and not self._raised:
            self._raised = True
            raise StopRequested(signal_number)

    @contextlib.contextmanager
    def installed(self) -> Iterator[StopSignals]:
        """Within the block, the stop signals are handled here; outside, as they were before.

        Re-entrant: a block inside another one of the same object changes nothing.
        """
        if self._installed:
            yield self
            return
        previous = {number: signal.signal(number, self._handle) for number in self.signals}
        self._installed = True
        try:
            yield self
        finally:
            self._installed = False
            for number, handler in previous.items():
                signal.signal(number, handler)

    @contextlib.contextmanager
    def raising(self) -> Iterator[None]:
        """Within the block, the first stop signal raises `StopRequested` (once).

        A signal that came before the block raises at once, as it enters. Later signals only
        are recorded, so the clean-up after the first is not interrupted.

        Raises:
            StopRequested: The first stop signal, from wherever the block is.
        """
        self._raising = True
        try:
            if self.received and not self._raised:
                self._raised = True
                raise StopRequested(self.received[0])
            yield
        finally:
            self._raising = False
