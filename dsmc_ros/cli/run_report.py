"""What a dsmc run reports at its end: the bag's completeness and the loop's timing.

`dsmc_bringup` reads the final lines of its children (dsmc_ros.interface): the plant says how
many distinct states it published, the controller how many states it answered, the recorder
how many distinct stamps it wrote per topic. `bag_shortfall` compares them: a bag that lacks a
sample of a per-sample topic is a failed run (exit 1, one line per topic with the exact
shortfall), whatever the reason (a recorder too slow in realtime mode, a transport loss).
`timing_lines` turns the plant's timing fields into the summary's lines.
"""
from __future__ import annotations

from collections.abc import Mapping

from ..interface import (
    CONTROLLER_SAMPLE_TOPICS, ControllerDone, PLANT_SAMPLE_TOPICS, PlantDone, RecordedTopic)


def _absolute(topic: str) -> str:
    return topic if topic.startswith('/') else '/' + topic


def bag_shortfall(plant: PlantDone | None, controller: ControllerDone | None,
                  recorded: Mapping[str, RecordedTopic]) -> list[str]:
    """Return one line per per-sample topic whose bag has fewer samples than were published.

    Args:
        plant: The plant's final report (None: it gave none; nothing to compare with).
        controller: The controller's final report (None likewise).
        recorded: The recorder's report per (fully qualified) topic; an empty mapping means
            the recorder gave no report at all, which is itself a shortfall.

    """
    expected: dict[str, int] = {}
    if plant is not None and 'states' in plant.fields:
        expected.update({_absolute(topic): plant.count('states') for topic in PLANT_SAMPLE_TOPICS})
    if controller is not None:
        expected.update({_absolute(topic): controller.answered
                         for topic in CONTROLLER_SAMPLE_TOPICS})
    if not expected:
        return []
    if not recorded:
        return ['the recorder reported no topic: its bag cannot be checked']
    problems = []
    for topic, count in expected.items():
        report = recorded.get(topic)
        have = 0 if report is None or report.stamps is None else report.stamps
        if have < count:
            problems.append(f'{topic}: {have:,} of {count:,} samples in the bag '
                            f'({count - have:,} missing)')
    return problems


def timing_lines(plant: PlantDone | None) -> list[str]:
    """Return the summary's timing lines from the plant's final report ([] without one)."""
    if plant is None or 'jitter_p50_us' not in plant.fields:
        return []
    fields = plant.fields
    states = max(plant.count('states'), 1)
    misses = plant.count('deadline_misses')
    latency = (f'  answers     latency p50 / p99 / max {fields.get("latency_p50_us")} / '
               f'{fields.get("latency_p99_us")} / {fields.get("latency_max_us")} us')
    if fields.get('mode') != 'realtime':
        return [latency]
    return [
        latency,
        f'  ticks       jitter p50 / p99 / max {fields.get("jitter_p50_us")} / '
        f'{fields.get("jitter_p99_us")} / {fields.get("jitter_max_us")} us, '
        f'{plant.overruns} overruns, schedule slip {fields.get("slip_s")} s',
        f'  deadlines   {misses} missed ({100.0 * misses / states:.3f} % of the samples), '
        f'{plant.count("late_answers")} late answers, {plant.count("injected_misses")} '
        f'modelled misses, {plant.count("command_timeouts")} command timeouts',
        f'  real-time   scheduling {fields.get("realtime")}, memory {fields.get("memory")}',
    ]
