"""Timing histograms (dsmc_ros.results.timing): percentiles within a bin, text round trip."""
import math

from dsmc_ros.results.timing import BIN_RATIO, DurationHistogram
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(1e-6, 10.0), min_size=1, max_size=2000),
       st.sampled_from([0.5, 0.9, 0.99, 1.0]))
def test_percentile_is_the_exact_one_within_one_bin(values, fraction):
    histogram = DurationHistogram()
    for value in values:
        histogram.add(value)
    exact = float(np.quantile(values, fraction, method='inverted_cdf'))
    estimate = histogram.percentile(fraction)
    assert exact <= estimate * (1 + 1e-12)
    assert estimate <= exact * BIN_RATIO * (1 + 1e-12)
    assert histogram.maximum == max(values)
    assert histogram.count == len(values)
    assert math.isclose(histogram.mean, sum(values) / len(values), rel_tol=1e-9)


def test_text_round_trip_and_merge():
    first, second = DurationHistogram(), DurationHistogram()
    for value in (3e-4, 2e-4, 5e-7, 250.0):
        first.add(value)
    second.add(1e-3)
    copy = DurationHistogram.from_text(first.to_text())
    assert (copy.counts, copy.count, copy.total, copy.maximum) == (
        first.counts, first.count, first.total, first.maximum)
    first.merge(second)
    assert first.count == 5 and first.maximum == 250.0
    assert first.percentile(0.0) == pytest.approx(1e-6)  # the underflow bin's edge


def test_empty_histogram_and_bad_text():
    assert DurationHistogram().percentile(0.99) == 0.0
    assert DurationHistogram().summary()['count'] == 0.0
    with pytest.raises(ValueError):
        DurationHistogram.from_text('count=2;sum=1;max=1;bins=3:1')
    with pytest.raises(ValueError):
        DurationHistogram.from_text('nonsense')
