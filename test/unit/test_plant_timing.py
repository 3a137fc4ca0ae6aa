"""dsmc_ros.nodes.plant_timing: the realtime tick schedule and the timing figures (no ROS)."""
import math
import subprocess
import sys

from dsmc_ros.nodes.plant_timing import EXECUTOR_SLACK, FallbackRecord, PlantTiming
from dsmc_ros.nodes.process import RealtimeReport
from harness.paths import ROOT
import pytest

TS = 0.001


def test_ticks_keep_absolute_deadlines_and_an_overrun_moves_the_schedule_on() -> None:
    timing = PlantTiming(TS, kept_states=500)
    assert not timing.due(1e9)  # not started: no tick is ever due
    timing.start(10.0)
    assert timing.due(10.0) and not timing.due(10.0 - 1e-9)
    assert timing.advance(10.0002) == 0  # late, but within a period: no overrun
    assert timing.next_tick == 10.0 + TS and timing.slip == 0.0
    # Three and a half periods late: three missed, the schedule moves on by them.
    late_start = timing.next_tick + 3.5 * TS
    assert timing.advance(late_start) == 3
    assert timing.slip == 3 * TS
    assert math.isclose(timing.next_tick, 10.0 + 5 * TS)
    assert abs(timing.nanoseconds_left(timing.next_tick - 0.0005) - 500_000) <= 1


def test_the_executor_runs_only_with_its_slack_of_a_period_left() -> None:
    timing = PlantTiming(TS, kept_states=500)
    timing.start(1.0)
    assert timing.executor_allowed(1.0 - (EXECUTOR_SLACK + 0.1) * TS)
    assert not timing.executor_allowed(1.0 - (EXECUTOR_SLACK - 0.1) * TS)


def test_jitter_and_latency_and_their_fields() -> None:
    timing = PlantTiming(TS, kept_states=2)
    timing.start(1.0)
    timing.advance(1.0)
    timing.ticked(1.0 + 50e-6)  # the state of the tick due at 1.0 went out 50 us late
    assert timing.published(7, 2.0) and not timing.published(7, 2.5)  # the first one counts
    timing.answered(7, 2.0 + 300e-6)
    assert timing.published(8, 3.0) and timing.published(9, 4.0)  # 7 is no longer kept
    timing.answered(7, 5.0)
    assert timing.jitter.count == 1 and timing.latency.count == 1
    counts = {'deadline_misses': 1, 'late_answers': 2, 'injected_misses': 3,
              'command_timeouts': 4, 'republished_states': 5}
    fields = timing.fields('realtime', 3, counts, RealtimeReport('granted', 'denied: EPERM'))
    assert list(fields) == [
        'mode', 'states', 'deadline_misses', 'late_answers', 'injected_misses',
        'command_timeouts', 'republished_states', 'jitter_p50_us', 'jitter_p99_us',
        'jitter_max_us', 'latency_p50_us', 'latency_p99_us', 'latency_max_us', 'slip_s',
        'realtime', 'memory']
    assert fields['states'] == '3' and fields['late_answers'] == '2'
    assert fields['jitter_max_us'] == '50.0' and fields['latency_max_us'] == '300.0'
    assert (fields['slip_s'], fields['realtime'], fields['memory']) == (
        '0.000000', 'granted', 'denied')


def test_the_module_imports_no_rclpy() -> None:
    code = ('import sys, dsmc_ros.nodes.plant_timing; '
            "sys.exit(any(m.split('.')[0] == 'rclpy' for m in sys.modules))")
    assert subprocess.run([sys.executable, '-c', code], cwd=ROOT, timeout=60).returncode == 0


def test_the_fallback_record_counts_held_and_zero_torque_samples_and_the_longest_stretch():
    record = FallbackRecord(0.001)
    # answered, then 3 held samples (ticks 1 ms apart), answered, then a stretch that ends at
    # zero torque and lasts 0.5 s of wall time although an overrun skipped most of its ticks
    record.applied(False, False, 10.000)
    for tick in (10.001, 10.002, 10.003):
        record.applied(True, False, tick)
    record.applied(False, False, 10.004)
    assert (record.samples, record.zero_torque) == (3, 0)
    assert record.longest_seconds == pytest.approx(0.003)
    record.applied(True, False, 11.000)
    record.applied(True, True, 11.499)
    assert (record.samples, record.zero_torque) == (5, 1)
    assert record.longest_seconds == pytest.approx(0.5)
    assert record.fields() == {'fallback_samples': '5', 'zero_torque_samples': '1',
                               'longest_fallback_s': '0.500000'}
