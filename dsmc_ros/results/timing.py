"""Timing figures of a realtime loop: durations in a fixed histogram, percentiles, text form.

The plant measures, per sample, how late its tick ran (tick jitter) and how long the
controller took to answer a state (answer latency). A run of hours has millions of samples,
so they go into `DurationHistogram`: geometric bins 5 % wide from 1 us to 100 s (plus an
underflow and an overflow bin), with the exact count, sum and maximum. Percentiles are read
off the bins (the upper edge of the bin that holds the percentile: at most 5 % high). The
histogram travels on /diagnostics as text (`to_text` / `from_text`), so the analysis of a bag
can plot it and the run's summary can quote it.
"""
from __future__ import annotations

from collections.abc import Iterator
import math

BIN_RATIO = 1.05
"""Ratio of a bin's upper to its lower edge."""
LOWEST = 1e-6
"""Upper edge of the underflow bin [s]."""
BIN_COUNT = math.ceil(math.log(1e8) / math.log(BIN_RATIO))
"""Bins between LOWEST and 100 s."""


def _bin_of(seconds: float) -> int:
    """Bin index: 0 underflow (< 1 us), 1..BIN_COUNT geometric, BIN_COUNT + 1 overflow."""
    if not seconds >= LOWEST:  # also NaN
        return 0
    index = 1 + int(math.log(seconds / LOWEST) / math.log(BIN_RATIO))
    return min(index, BIN_COUNT + 1)


def bin_edges(index: int) -> tuple[float, float]:
    """Return (lower, upper) edge of bin `index` [s]; the overflow bin's upper edge is inf."""
    if index <= 0:
        return 0.0, LOWEST
    if index > BIN_COUNT:
        return LOWEST * BIN_RATIO ** BIN_COUNT, math.inf
    return LOWEST * BIN_RATIO ** (index - 1), LOWEST * BIN_RATIO ** index


class DurationHistogram:
    """Durations [s] in geometric bins, with exact count, sum and maximum."""

    __slots__ = ('counts', 'count', 'total', 'maximum')

    def __init__(self) -> None:
        self.counts: dict[int, int] = {}
        self.count = 0
        self.total = 0.0
        self.maximum = 0.0

    def add(self, seconds: float) -> None:
        """Count one duration [s] (negative ones count as 0)."""
        seconds = max(seconds, 0.0)
        index = _bin_of(seconds)
        self.counts[index] = self.counts.get(index, 0) + 1
        self.count += 1
        self.total += seconds
        if seconds > self.maximum:
            self.maximum = seconds

    def merge(self, other: DurationHistogram) -> None:
        """Add the counts of another histogram."""
        for index, count in other.counts.items():
            self.counts[index] = self.counts.get(index, 0) + count
        self.count += other.count
        self.total += other.total
        self.maximum = max(self.maximum, other.maximum)

    def percentile(self, fraction: float) -> float:
        """Return the duration [s] below which `fraction` (0..1) of the counts lie (0 if empty).

        The upper edge of the bin that holds it, capped at the exact maximum.
        """
        if self.count == 0:
            return 0.0
        wanted = fraction * self.count
        seen = 0
        for index in sorted(self.counts):
            seen += self.counts[index]
            if seen >= wanted:
                return min(bin_edges(index)[1], self.maximum)
        return self.maximum

    @property
    def mean(self) -> float:
        """Mean duration [s]; 0 when empty."""
        return self.total / self.count if self.count else 0.0

    def bins(self) -> Iterator[tuple[float, float, int]]:
        """Yield (lower edge, upper edge, count) of every non-empty bin, lowest first."""
        for index in sorted(self.counts):
            low, high = bin_edges(index)
            yield low, high, self.counts[index]

    def summary(self) -> dict[str, float]:
        """Return p50, p99 and max [us] and the count, for /diagnostics and metrics.json."""
        return {'p50_us': 1e6 * self.percentile(0.5), 'p99_us': 1e6 * self.percentile(0.99),
                'max_us': 1e6 * self.maximum, 'count': float(self.count)}

    def to_text(self) -> str:
        """Return the histogram as ``count=N;sum=S;max=M;bins=i:c,...`` (bin index: count)."""
        bins = ','.join(f'{index}:{count}' for index, count in sorted(self.counts.items()))
        return f'count={self.count};sum={self.total!r};max={self.maximum!r};bins={bins}'

    @classmethod
    def from_text(cls, text: str) -> DurationHistogram:
        """Read `to_text` back.

        Raises:
            ValueError: The text is not a histogram.

        """
        fields = dict(part.split('=', 1) for part in text.split(';') if '=' in part)
        try:
            histogram = cls()
            histogram.count = int(fields['count'])
            histogram.total = float(fields['sum'])
            histogram.maximum = float(fields['max'])
            for item in filter(None, fields['bins'].split(',')):
                index, count = item.split(':')
                histogram.counts[int(index)] = int(count)
        except (KeyError, ValueError) as error:
            raise ValueError(f'not a duration histogram: {text[:80]!r}') from error
        if sum(histogram.counts.values()) != histogram.count:
            raise ValueError(f'histogram bins do not add up to its count: {text[:80]!r}')
        return histogram
