"""What a recorded run says about its loop: timing, gaps, and a replay of the plant.

- Timing: the plant's final status on /diagnostics carries its timing figures (tick jitter and
  answer latency p50 / p99 / max, deadline misses, overruns, real-time settings) and the whole
  latency and jitter histograms (dsmc_ros.results.timing): `plant_timing`.
- Gaps: samples missing from the bag's per-sample topics (a recorder that fell behind in
  realtime mode; the bringup check makes such a run fail, this says which samples):
  `sample_gaps`.
- Replay: integrating the plant offline from each recorded state k with the torque recorded as
  held over [t_k, t_k+1) (the effort of state k+1) must give the recorded state k+1, with the
  masses in force at that sample (the mass-change events). It does to the last bit for a
  lockstep and for a realtime run alike, so any difference between a realtime run and
  dsmc_sim is the timing alone (which answer was held when), never the plant:
  `replay_deviation`.
"""
from __future__ import annotations

from collections.abc import Mapping
import math
from typing import Any

import numpy as np

from .recorded import BagRun
from ..core.integrator import make_plant_step
from ..core.model import ArmParameters
from ..core.record import Trajectory
from ..results.timing import DurationHistogram

MAX_LISTED_GAPS = 10
"""Missing samples named per topic (the count is always complete)."""
REPLAY_TOLERANCE = 1e-9
"""Largest replay deviation [rad, rad/s] of a bag whose states are all the plant's: the replay
uses the plant's own RK4 step and is exact (0.0); a larger one means states (or torques, or
masses) that the plant did not produce, and dsmc_analyze warns."""


def _number(text: str) -> Any:
    try:
        value = float(text)
    except ValueError:
        return text
    return int(value) if value.is_integer() and 'e' not in text and '.' not in text else value


def plant_timing(run: BagRun) -> tuple[dict[str, Any] | None, dict[str, DurationHistogram]]:
    """Return the plant's final timing figures and its histograms (None, {} if not recorded).

    The figures are the plant's own status values (numbers as numbers); the histograms are
    'latency' and 'jitter' where the status carries them.
    """
    status = run.plant_status
    if status is None or 'latency_p50_us' not in status:
        return None, {}
    histograms = {}
    for name in ('latency', 'jitter'):
        text = status.get(f'{name}_histogram')
        if text:
            try:
                histogram = DurationHistogram.from_text(text)
            except ValueError:
                continue
            if histogram.count:  # lockstep has no ticks: no jitter
                histograms[name] = histogram
    figures = {key: _number(value) for key, value in status.items()
               if not key.endswith('_histogram')}
    return figures, histograms


def _missing(present: set[int], first: int, last: int) -> dict[str, Any]:
    missing = [k for k in range(first, last + 1) if k not in present]
    return {'missing': len(missing), 'first_missing': missing[:MAX_LISTED_GAPS]}


def sample_gaps(run: BagRun, sample_time: float) -> dict[str, dict[str, Any]]:
    """Return {topic: {'missing': n, 'first_missing': [k, ...]}} for topics with gaps.

    joint_states must hold every sample from its first to its last; the controller's stamped
    topics every state but the last (which the plant may end on unanswered).
    """
    step_ns = sample_time * 1e9
    states = {round(stamp / step_ns) for stamp, _, _ in run.states}
    if not states:
        return {}
    first, last = min(states), max(states)
    gaps = {'joint_states': _missing(states, first, last)}
    answered = {'reference': run.references, 'sliding_surface': run.sigmas}
    if run.joint_commands is not None:
        answered['joint_commands'] = run.joint_commands
    for topic, by_stamp in answered.items():
        if by_stamp:
            gaps[topic] = _missing({round(stamp / step_ns) for stamp in by_stamp}, first,
                                   last - 1)
    return {topic: gap for topic, gap in gaps.items() if gap['missing']}


def _mass_schedule(run: BagRun) -> list[tuple[int, float, float]]:
    """Return [(sample, m1, m2)] of the recorded payload changes, in sample order."""
    schedule = []
    for message in run.mass_events:
        for status in message.status:
            values = {str(kv.key): str(kv.value) for kv in status.values}
            try:
                schedule.append((int(values['sample']), float(values['m1']),
                                 float(values['m2'])))
            except (KeyError, ValueError):
                continue
    return sorted(schedule)


def replay_deviation(run: BagRun, trajectory: Trajectory,
                     plant: Mapping[str, Any]) -> float | None:
    """Return max |recorded state k+1 - RK4(recorded state k, recorded torque)| [rad, rad/s].

    Over every sample whose successor is in the bag; None if there is none, or the bag lacks
    the masses (no mass-change events) or the arm's parameters make no plant.

    Args:
        run: The decoded bag.
        trajectory: Its rows (the analysis' `build_trajectory`): state k and the torque held
            over [t_k, t_k+1).
        plant: The plant's parameter values (l1, l2, g, m1, m2, substeps, sample_time).

    """
    schedule = _mass_schedule(run)
    if len(trajectory.t) < 2 or not schedule:
        return None
    try:
        arm = ArmParameters(m1=schedule[0][1], m2=schedule[0][2], l1=plant['l1'],
                            l2=plant['l2'], g=plant['g'])
    except (KeyError, ValueError):
        return None
    sample_time = trajectory.sample_time
    samples = np.rint(trajectory.t / sample_time).astype(np.int64)
    states = np.column_stack((trajectory.q, trajectory.dq))
    step = make_plant_step(arm, sample_time, int(plant.get('substeps', 1)))
    changes = iter(schedule[1:])
    change = next(changes, None)
    worst = 0.0
    for row in range(len(samples) - 1):
        k = int(samples[row])
        while change is not None and change[0] <= k:
            arm = arm.with_masses(change[1], change[2])
            step = make_plant_step(arm, sample_time, int(plant.get('substeps', 1)))
            change = next(changes, None)
        if samples[row + 1] != k + 1 or not np.all(np.isfinite(trajectory.tau[row])):
            continue
        predicted = step(*states[row], *trajectory.tau[row])
        difference = max(abs(a - b) for a, b in zip(predicted, states[row + 1]))
        if not math.isfinite(difference):
            return math.inf
        worst = max(worst, difference)
    return worst
