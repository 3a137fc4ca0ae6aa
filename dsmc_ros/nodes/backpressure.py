"""The lockstep plant's backpressure: a subscriber too far behind in acknowledging holds the loop.

A reliable writer resends only what its history still holds (parameter publish_history, by
default 10,000 samples), so a subscriber that falls further behind (a paused or slow recorder)
would lose samples. In lockstep the plant looks at the acknowledgements of its state output
every `ACK_CHECK_PERIOD` samples (more often for a short history); once a subscriber is half
the history behind, the next state is held until every subscriber has caught up, in slices of
`ACK_WAIT` so that the loop stays responsive meanwhile. A slow subscriber slows the loop and
loses nothing.
"""
from __future__ import annotations

from collections.abc import Sequence
import time
from typing import Final

from rclpy.duration import Duration
from rclpy.impl.rcutils_logger import RcutilsLogger
from rclpy.publisher import Publisher

ACK_CHECK_PERIOD: Final = 500
"""lockstep: samples between two looks at the subscribers' acknowledgements."""
ACK_WAIT: Final = Duration(seconds=0.02)
"""One slice of that wait; the loop stays responsive in between."""
NO_WAIT: Final = Duration(seconds=0)


class Backpressure:
    """Hold the lockstep loop while a subscriber is `backlog` samples behind in acknowledging.

    Args:
        publishers: The state output whose subscribers must keep up (joint_states, /clock).
        logger: The plant's logger (a subscriber that holds the loop for 1 s is reported).
        history: Samples the publishers keep (publish_history), >= 1.

    """

    def __init__(self, publishers: Sequence[Publisher], logger: RcutilsLogger,
                 history: int) -> None:
        self._publishers = tuple(publishers)
        self._logger = logger
        self.backlog = max(1, history // 2)
        """Samples a subscriber may be behind before the plant waits for it."""
        self.check_period = max(1, min(ACK_CHECK_PERIOD, self.backlog // 2))
        """Samples between two looks at the acknowledgements."""
        self.held = False
        """True while a state waits for the subscribers' acknowledgements."""
        self._acknowledged_at = 0  # the last sample every subscriber had acknowledged
        self._held_since = 0.0
        self._slow_subscriber_logged = False

    def hold(self, sample: int) -> bool:
        """Return True (and hold) if state `sample` must wait for the subscribers."""
        if sample % self.check_period == 0:
            if self._acknowledged(NO_WAIT):
                self._acknowledged_at = sample
            elif sample - self._acknowledged_at >= self.backlog:
                # A writer always has unacknowledged samples while the loop runs (a reader
                # acknowledges a writer's heartbeat, every 50 ms): wait for one round, longer
                # only for a subscriber that is really behind (a paused recorder).
                self.held = True
                self._held_since = time.monotonic()
                return True
        return False

    def release(self, sample: int) -> bool:
        """Wait one `ACK_WAIT` slice; return True once the held state `sample` may be published."""
        if self._acknowledged(ACK_WAIT):
            self.held = False
            self._acknowledged_at = sample
            return True
        if time.monotonic() - self._held_since > 1.0 and not self._slow_subscriber_logged:
            self._slow_subscriber_logged = True
            self._logger.warning(
                f'a subscriber has not acknowledged the last {self.backlog} samples for 1 s: '
                'holding the loop until it does (lockstep loses nothing)')
        return False

    def _acknowledged(self, wait: Duration) -> bool:
        """Return True if every subscriber has acknowledged the states published so far."""
        return all(publisher.wait_for_all_acked(wait) for publisher in self._publishers)
