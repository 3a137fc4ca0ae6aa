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
  `replay_deviation`. The paper's closed form is rebuilt from m1, m2 of the events and l1,
  l2, g; a URDF plant from the bag's robot_description (checked against the plant's signed
  record, dsmc_ros.analysis.robot), its locked joints and g, with each event's change
  (`links`, `payload`) applied in order, as the plant applies them.
"""
from __future__ import annotations

from collections.abc import Mapping
import math
from typing import Any

import numpy as np

from .recorded import BagRun, TOPICS
from .robot import run_urdf
from ..core.integrator import make_plant_step
from ..core.model import ArmParameters
from ..core.record import Trajectory
from ..core.robot_model import MassChange, PlantStep, RobotModel, RobotModelError
from ..params.robots import is_urdf_plant, plant_model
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


def _change_schedule(run: BagRun) -> list[tuple[int, MassChange]] | None:
    """Return [(sample, change)] of a URDF plant's recorded changes (None: one unreadable)."""
    schedule = []
    for message in run.mass_events:
        for status in message.status:
            values = {str(kv.key): str(kv.value) for kv in status.values}
            if values.get('source') == 'initial':
                continue
            try:
                schedule.append((int(values['sample']), MassChange.from_values(values)))
            except (KeyError, ValueError):  # RobotModelError is a ValueError
                return None
    return sorted(schedule, key=lambda entry: entry[0])


def replay_deviation(run: BagRun, trajectory: Trajectory, plant: Mapping[str, Any],
                     topics: Mapping[str, str] = TOPICS) -> float | None:
    """Return max |recorded state k+1 - RK4(recorded state k, recorded torque)| [rad, rad/s].

    Over every sample whose successor is in the bag; None if there is none, or the bag lacks
    the masses (no mass-change events) or the arm's parameters make no plant; for a URDF
    plant None also when its URDF is not known (dsmc_ros.analysis.robot.run_urdf).

    Args:
        run: The decoded bag.
        trajectory: Its rows (the analysis' `build_trajectory`): state k and the torque held
            over [t_k, t_k+1).
        plant: The plant's parameter values (l1, l2, g, m1, m2, substeps, sample_time; a URDF
            plant's robot_description(_file), locked_joints, locked_positions).
        topics: The bag topic of each stream.

    """
    if len(trajectory.t) < 2:
        return None
    substeps = int(plant.get('substeps', 1))
    sample_time = trajectory.sample_time
    if is_urdf_plant(plant):
        text = run_urdf(run, plant, topics.get('robot_description',
                                               TOPICS['robot_description']))
        model = None if text is None else plant_model(text, plant)
        changes = _change_schedule(run)
        if model is None or changes is None or model.joint_names != tuple(trajectory.joints):
            return None
        return _replay(trajectory, model.make_plant_step(sample_time, substeps),
                       _model_steps(model, changes, sample_time, substeps))
    schedule = _mass_schedule(run)
    if not schedule:
        return None
    try:
        arm = ArmParameters(m1=schedule[0][1], m2=schedule[0][2], l1=plant['l1'],
                            l2=plant['l2'], g=plant['g'])
        steps = [(sample, make_plant_step(arm.with_masses(m1, m2), sample_time, substeps))
                 for sample, m1, m2 in schedule[1:]]
    except (KeyError, ValueError):
        return None
    return _replay(trajectory, make_plant_step(arm, sample_time, substeps), steps)


def _model_steps(model: RobotModel, changes: list[tuple[int, MassChange]], sample_time: float,
                 substeps: int) -> list[tuple[int, PlantStep]]:
    """Return the plant step from each change's sample on, the changes applied in order."""
    steps = []
    for sample, change in changes:
        try:
            model = model.with_mass_change(change)
        except RobotModelError:
            break  # the plant refused it too: it kept the model
        steps.append((sample, model.make_plant_step(sample_time, substeps)))
    return steps


def _replay(trajectory: Trajectory, step: PlantStep,
            changes: list[tuple[int, PlantStep]]) -> float:
    """Return the replay's largest deviation, switching to each change's step at its sample."""
    sample_time = trajectory.sample_time
    samples = np.rint(trajectory.t / sample_time).astype(np.int64)
    states = np.column_stack((trajectory.q, trajectory.dq))
    pending = iter(changes)
    change = next(pending, None)
    worst = 0.0
    for row in range(len(samples) - 1):
        k = int(samples[row])
        while change is not None and change[0] <= k:
            step = change[1]
            change = next(pending, None)
        if samples[row + 1] != k + 1 or not np.all(np.isfinite(trajectory.tau[row])):
            continue
        predicted = step(*states[row], *trajectory.tau[row])
        difference = max(abs(a - b) for a, b in zip(predicted, states[row + 1]))
        if not math.isfinite(difference):
            return math.inf
        worst = max(worst, difference)
    return worst
