"""The realtime plant's tick schedule, and the timing figures of the plant's loop in both modes.

Schedule (realtime). A tick every Ts of wall time on absolute deadlines (T_k = T_1 + (k - 1) Ts,
no drift), from T_1 = when sample 0 was answered. A tick that starts more than one period late
is an overrun: the schedule is moved on by the periods it missed (their sum is the slip)
instead of bursting to catch up. An executor round (a few hundred us) runs only with
`EXECUTOR_SLACK` of a period left before the next tick.

Figures. Tick jitter (how late each realtime state was published after its deadline) and answer
latency (a state's first publication to its answer taken) go into `DurationHistogram`s; `fields`
gives them, with the counters, as the text of /diagnostics and the plant's final line.

Fallback (realtime). `FallbackRecord` counts the samples the arm ran without the controller's
due answer: held over a real deadline miss, or zero torque once no answer came for
`command_timeout`; its longest stretch is what `dsmc_bringup` compares with `command_timeout`
(a modelled miss, and the zero torque before the first answer is due, are the experiment's, not
a fault, and are not counted).

No rclpy here: the plant node reads the wall clock (time.monotonic) and passes it in.
"""
from __future__ import annotations

from collections.abc import Mapping
import math
from typing import Final

from .process import RealtimeReport
from ..results.timing import DurationHistogram

EXECUTOR_SLACK: Final = 0.4
"""realtime: run the executor only with this much of a period left before the next tick."""


class FallbackRecord:
    """The samples the realtime arm ran on the fallback, and their longest stretch.

    Args:
        sample_time: Ts [s] (a realtime sample lasts Ts of wall time).

    """

    def __init__(self, sample_time: float) -> None:
        self.sample_time = sample_time
        self.samples = 0
        """Samples held over a real miss or at zero torque."""
        self.zero_torque = 0
        """Of those, the samples at zero torque (no answer for command_timeout)."""
        self.longest_seconds = 0.0
        """The longest stretch of consecutive fallback samples [s of wall time]: from the
        tick of its first sample to the end of its last (overruns count, as they last)."""
        self._since: float | None = None

    def applied(self, fallback: bool, zero_torque: bool, now: float) -> None:
        """Count one integrated sample, ticked at wall time `now` [s, time.monotonic]."""
        if not fallback:
            self._since = None
            return
        self.samples += 1
        self.zero_torque += zero_torque
        if self._since is None:
            self._since = now
        stretch = now - self._since + self.sample_time
        if stretch > self.longest_seconds:
            self.longest_seconds = stretch

    def fields(self) -> dict[str, str]:
        """Return the figures as text, for /diagnostics and the final line."""
        return {'fallback_samples': str(self.samples),
                'zero_torque_samples': str(self.zero_torque),
                'longest_fallback_s': f'{self.longest_seconds:.6f}'}


class PlantTiming:
    """The tick schedule (realtime) and the jitter and latency histograms of the plant.

    Args:
        sample_time: Ts [s], the period of the ticks.
        kept_states: How many of the latest states keep their publication time (an answer to
            an older state is not counted in the latency).

    """

    def __init__(self, sample_time: float, kept_states: int) -> None:
        self.sample_time = sample_time
        self.kept_states = kept_states
        self.next_tick = math.inf
        """Wall time the next tick is due [s, time.monotonic]; inf until the clock starts."""
        self.slip = 0.0
        """How far overruns moved the schedule on [s]."""
        self.jitter = DurationHistogram()
        self.latency = DurationHistogram()
        self._published_wall: dict[int, float] = {}

    def start(self, first_tick: float) -> None:
        """Start the realtime clock: the first tick (T_1) is due at `first_tick`."""
        self.next_tick = first_tick

    def due(self, now: float) -> bool:
        """Return True if the next tick is due at wall time `now`."""
        return now >= self.next_tick

    def nanoseconds_left(self, now: float) -> int:
        """Return the wall time from `now` to the next tick [ns]."""
        left = self.next_tick - now
        return int(left * 1e9)

    def executor_allowed(self, now: float) -> bool:
        """Return True if an executor round started at `now` keeps away from the next tick."""
        return self.next_tick - now > EXECUTOR_SLACK * self.sample_time

    def advance(self, now: float) -> int:
        """Move the schedule from the tick due now to the next one; return the overruns.

        Args:
            now: When the due tick started [s, time.monotonic].

        Returns:
            The periods the tick missed when it started more than one period late (0 else);
            the schedule is moved on by them.

        """
        sample_time = self.sample_time
        late = now - self.next_tick
        missed_periods = 0
        if late > sample_time:
            missed_periods = int(late / sample_time)
            self.slip += missed_periods * sample_time
            self.next_tick += missed_periods * sample_time
        self.next_tick += sample_time
        return missed_periods

    def ticked(self, now: float) -> None:
        """Count the jitter of the tick just run, whose state was published at `now`."""
        self.jitter.add(now - (self.next_tick - self.sample_time))

    def published(self, sample: int, now: float) -> bool:
        """Note that state `sample` was published at `now`; return False if it was before."""
        if sample in self._published_wall:
            return False
        self._published_wall[sample] = now
        self._published_wall.pop(sample - self.kept_states, None)
        return True

    def answered(self, sample: int, received: float) -> None:
        """Count the latency of the answer to state `sample`, taken at `received`."""
        published = self._published_wall.get(sample)
        if published is not None:
            self.latency.add(received - published)

    def fields(self, mode: str, states: int, counts: Mapping[str, int],
               realtime: RealtimeReport) -> dict[str, str]:
        """Return the timing figures as text (the final line's and /diagnostics' fields).

        Args:
            mode: The plant's mode (lockstep or realtime).
            states: The distinct states published.
            counts: The plant's counters (deadline misses, late answers, ...).
            realtime: What the OS granted of the real-time settings.

        """
        fields = {'mode': mode, 'states': str(states)}
        for name in ('deadline_misses', 'late_answers', 'injected_misses', 'command_timeouts',
                     'republished_states'):
            fields[name] = str(counts[name])
        for prefix, histogram in (('jitter', self.jitter), ('latency', self.latency)):
            summary = histogram.summary()
            for key in ('p50_us', 'p99_us', 'max_us'):
                fields[f'{prefix}_{key}'] = f'{summary[key]:.1f}'
        fields['slip_s'] = f'{self.slip:.6f}'
        fields['realtime'] = realtime.scheduling.split(':')[0]
        fields['memory'] = realtime.memory.split(':')[0]
        return fields
