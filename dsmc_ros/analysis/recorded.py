"""A recorded run rebuilt from a rosbag2 bag, on the sample grid (what `dsmc_analyze` writes).

`read_run` decodes a bag of either storage (mcap, sqlite3) with rosbags; `build_trajectory`
rebuilds per sample k the state, reference, torque and sliding surface, and the payload and
parameter changes, as the same `Trajectory` the offline simulator produces.

How the bag maps onto samples (simulation time comes from the messages, never from the bag's
receive-time stamps):

- `joint_states` gives q(k), dq(k) at k = round(stamp / Ts); a state re-published by the
  plant's watchdog (same stamp) counts once. tau(k) is the effort of state k+1 (the plant
  publishes the torque it held over [t_k, t_k+1)); where states carry no effort, the commands
  are paired with the states in order (the lockstep protocol).
- `dsmc_controller/reference` and `dsmc_controller/sliding_surface` give qd(k), sigma(k) by
  stamp. A bag without them (e.g. one with joint_states only) gets qd from the params file's
  reference and sigma(k) = e(k) + Lambda e(k-1) from its Lambda, with e(-1) = e(0).
- Ts, Lambda, epsilon and the nominal parameters come from the nodes' declarations on
  `/parameter_events` when the recorder saw them, else from `--params`, else from the paper's
  defaults; Ts can also be given with `--sample-time`.
- `dsmc_plant/mass_change` gives the payload changes at their simulation time; a parameter
  change on `/parameter_events` is placed at the last state received before it.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..bag import BagError, header_stamp_ns, IncompleteBagError, read_bag
from ..core.record import Event, Trajectory
from ..interface import (
    CONTROLLER_NODE, DIAGNOSTICS, EFFORT_COMMANDS, JOINT_COMMANDS, JOINT_STATES, MASS_CHANGE,
    PARAMETER_EVENTS, PLANT_NODE, REFERENCE, SLIDING_SURFACE)
from ..params import ConfigError, defaults, load_params_file, reference_from, validate
from ..params.values import parameter_value

TOPICS = {
    'joint_states': JOINT_STATES.absolute,
    'joint_commands': JOINT_COMMANDS.absolute,
    'commands': EFFORT_COMMANDS.absolute,
    'reference': REFERENCE.absolute,
    'sliding_surface': SLIDING_SURFACE.absolute,
    'mass_change': MASS_CHANGE.absolute,
    'parameter_events': PARAMETER_EVENTS.absolute,
    'diagnostics': DIAGNOSTICS.absolute,
}
"""Where the analysis finds each stream in a bag (dsmc_analyze's --<stream>-topic flags)."""


class AnalysisError(ValueError):
    """The bag does not hold a run that can be analysed; the message is one line."""


class IncompleteRecordingError(AnalysisError):
    """The bag was not closed (recorder killed, disk full): `dsmc_ros.bag.repair` it first."""


@dataclass
class BagRun:
    """Everything decoded from a bag, before it is put on the sample grid."""

    states: list[tuple[int, int, Any]]  # (stamp ns, bag ns, JointState), unique stamps
    commands: list[tuple[int, Any]]
    references: dict[int, Any]
    sigmas: dict[int, Any]
    mass_events: list[Any]
    parameter_events: list[tuple[int, Any]]
    joint_commands: dict[int, Any] | None = None
    """Stamped commands by stamp (None: the bag has no such topic)."""
    plant_status: dict[str, str] | None = None
    """The values of the plant's last /diagnostics status (its final one), if recorded."""


def read_run(bag: Path, topics: Mapping[str, str] = TOPICS) -> BagRun:
    """Decode the topics analysis needs from a bag.

    Raises:
        IncompleteRecordingError: The bag was not closed.
        AnalysisError: It cannot be read (damaged, not a bag) or has no joint_states.
    """
    try:
        data = read_bag(bag, topics=list(topics.values()))
    except IncompleteBagError as error:
        raise IncompleteRecordingError(f'cannot read bag {bag}: {error}') from None
    except (BagError, OSError) as error:
        raise AnalysisError(f'cannot read bag {bag}: {error}') from None
    raw_states = data.get(topics['joint_states'], [])
    if not raw_states:
        raise AnalysisError(f'{bag} has no {topics["joint_states"]} messages')
    states, seen = [], set()
    for bag_ns, message in raw_states:
        stamp = header_stamp_ns(message)
        if stamp not in seen:  # the lockstep watchdog re-publishes a held state unchanged
            seen.add(stamp)
            states.append((stamp, bag_ns, message))
    states.sort(key=lambda item: item[0])
    return BagRun(
        states=states,
        commands=data.get(topics['commands'], []),
        references={header_stamp_ns(m): m for _, m in data.get(topics['reference'], [])},
        sigmas={header_stamp_ns(m): m for _, m in data.get(topics['sliding_surface'], [])},
        mass_events=[m for _, m in data.get(topics['mass_change'], [])],
        parameter_events=data.get(topics['parameter_events'], []),
        joint_commands=({header_stamp_ns(m): m for _, m in data[topics['joint_commands']]}
                        if topics['joint_commands'] in data else None),
        plant_status=_last_status(data.get(topics['diagnostics'], []), PLANT_NODE))


def _last_status(messages: Sequence[tuple[int, Any]], node: str) -> dict[str, str] | None:
    """Return the values of the last DiagnosticStatus named `node` (or '.../node'), or None."""
    last = None
    for _, message in messages:
        for status in getattr(message, 'status', ()):
            if str(status.name).rsplit('/', 1)[-1] == node:
                last = {str(kv.key): str(kv.value) for kv in status.values}
    return last


def node_values(run: BagRun, params_file: Path | None) -> tuple[dict[str, Any], dict[str, Any]]:
    """Return the plant's and the controller's parameter values of a recorded run.

    The nodes' declarations on /parameter_events where the recorder saw them, else the params
    file, else the defaults.
    """
    file_values = load_params_file(params_file) if params_file else {}
    declared = declared_parameters(run)
    return (_node_values(PLANT_NODE, file_values.get(PLANT_NODE, {}), declared[PLANT_NODE]),
            _node_values(CONTROLLER_NODE, file_values.get(CONTROLLER_NODE, {}),
                         declared[CONTROLLER_NODE]))


def declared_parameters(run: BagRun) -> dict[str, dict[str, Any]]:
    """Return the initial parameter values of our nodes, declared on /parameter_events."""
    declared: dict[str, dict[str, Any]] = {PLANT_NODE: {}, CONTROLLER_NODE: {}}
    for _, event in run.parameter_events:
        node = str(event.node).rsplit('/', 1)[-1]
        if node in declared:
            for parameter in event.new_parameters:
                declared[node].setdefault(parameter.name, parameter_value(parameter.value))
    return declared


def _node_values(node: str, *sources: Mapping[str, Any]) -> dict[str, Any]:
    """Defaults, overridden by each source in turn (unknown names and bad values skipped)."""
    values = defaults(node)
    for source in sources:
        for name, value in source.items():
            try:
                values.update(validate(node, {name: value}))
            except ConfigError:
                continue
    return values


def _joint_indices(names: Sequence[str], joints: Sequence[str]) -> list[int] | None:
    try:
        return [list(names).index(joint) for joint in joints]
    except ValueError:
        return None


def build_trajectory(
    run: BagRun, params_file: Path | None = None, sample_time: float | None = None,
) -> Trajectory:
    """Put a decoded run on the sample grid: one row per k with a state k and a state k+1.

    Raises:
        AnalysisError: The messages do not form a run (wrong shapes, no two consecutive
            samples, a sample time that is not positive); one line.
        ConfigError: The params file cannot be read.
    """
    file_values = load_params_file(params_file) if params_file else {}
    try:
        return _build_trajectory(run, file_values, params_file is not None, sample_time)
    except AnalysisError:
        raise
    except (ArithmeticError, AttributeError, IndexError, KeyError, TypeError,
            ValueError) as error:
        # Messages that decode but make no sense (damaged bytes that still decode, another
        # tool's conventions): one line instead of a traceback.
        text = ' '.join(str(error).split()) or type(error).__name__
        raise AnalysisError(f'the messages do not form a run: {text}') from None


def _build_trajectory(run: BagRun, file_values: Mapping[str, Mapping[str, Any]],
                      has_params_file: bool, sample_time: float | None) -> Trajectory:
    declared = declared_parameters(run)
    plant = _node_values(PLANT_NODE, file_values.get(PLANT_NODE, {}), declared[PLANT_NODE])
    controller = _node_values(CONTROLLER_NODE, file_values.get(CONTROLLER_NODE, {}),
                              declared[CONTROLLER_NODE])
    joints = tuple(controller['joints'])
    first_names = list(run.states[0][2].name)
    if _joint_indices(first_names, joints) is None:
        joints = tuple(first_names[:2])
    if sample_time is None:
        if declared[PLANT_NODE].get('sample_time') or has_params_file:
            sample_time = float(plant['sample_time'])
        else:
            stamps = np.array([stamp for stamp, _, _ in run.states], dtype=np.int64)
            if len(stamps) < 2:
                raise AnalysisError('one state: give --sample-time')
            sample_time = float(np.median(np.diff(stamps))) * 1e-9
    if not (np.isfinite(sample_time) and sample_time > 0.0):
        raise AnalysisError(f'the sample time from the stamps is {sample_time!r} s: give '
                            '--sample-time')
    step_ns = sample_time * 1e9

    by_sample: dict[int, tuple[int, Any]] = {}
    for stamp, bag_ns, message in run.states:
        indices = _joint_indices(message.name, joints)
        if indices is None:
            continue
        by_sample.setdefault(round(stamp / step_ns), (bag_ns, message, indices))
    samples = sorted(by_sample)
    rows = [k for k in samples if k + 1 in by_sample]
    if not rows:
        raise AnalysisError('the bag needs states of at least two consecutive samples')
    count = len(rows)
    t = np.array(rows, dtype=np.float64) * sample_time
    q = np.empty((count, 2))
    dq = np.empty((count, 2))
    tau = np.full((count, 2), np.nan)
    for row, k in enumerate(rows):
        _, message, indices = by_sample[k]
        position, velocity = np.asarray(message.position), np.asarray(message.velocity)
        q[row] = position[indices]
        dq[row] = velocity[indices] if len(velocity) == len(position) else np.nan
        _, following, next_indices = by_sample[k + 1]
        effort = np.asarray(following.effort)
        if len(effort) == len(following.name):
            tau[row] = effort[next_indices]
    if np.isnan(tau).all() and run.commands:
        # No efforts in the states: the n-th command answers the n-th state (lockstep).
        for row in range(min(count, len(run.commands))):
            tau[row] = np.asarray(run.commands[row][1].data)[:2]

    reference = reference_from(controller)
    lambdas = np.asarray(controller['lambda'], dtype=np.float64)
    qd = np.empty((count, 2))
    sigma = np.empty((count, 2))
    computed_qd, _, _ = reference.evaluate(t)
    for row, k in enumerate(rows):
        stamp = by_sample[k][1].header.stamp
        key = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
        message = run.references.get(key)
        qd[row] = np.asarray(message.position)[:2] if message is not None else computed_qd[row]
        message = run.sigmas.get(key)
        sigma[row] = np.asarray(message.position)[:2] if message is not None else np.nan
    missing = np.isnan(sigma[:, 0])
    if missing.any():
        error = q - qd
        previous = np.vstack((error[:1], error[:-1]))
        sigma[missing] = (error + lambdas * previous)[missing]

    events, mass_change_time = _events(run, by_sample, sample_time, t[0])
    return Trajectory(
        t=t, q=q, dq=dq, qd=qd, tau=tau, sigma=sigma, joints=joints, sample_time=sample_time,
        epsilon=_final_value(run, CONTROLLER_NODE, 'epsilon', float(controller['epsilon'])),
        mass_change_time=mass_change_time, events=tuple(events))


def _final_value(run: BagRun, node: str, name: str, initial: float) -> float:
    value = initial
    for _, event in run.parameter_events:
        if str(event.node).rsplit('/', 1)[-1] == node:
            for parameter in event.changed_parameters:
                if parameter.name == name:
                    value = parameter_value(parameter.value)
    return value


def _events(run: BagRun, by_sample: Mapping[int, tuple[int, Any, Any]], sample_time: float,
            start: float) -> tuple[list[Event], float | None]:
    events: list[Event] = []
    mass_change_time = None
    for message in run.mass_events:
        values = {kv.key: kv.value for status in message.status for kv in status.values}
        time = header_stamp_ns(message) * 1e-9
        source = values.get('source', '')
        details = {'m1': float(values.get('m1', 'nan')), 'm2': float(values.get('m2', 'nan')),
                   'source': source}
        events.append(Event(time, 'mass', f'm1 = {details["m1"]:g} kg, '
                            f'm2 = {details["m2"]:g} kg ({source})', details))
        if source != 'initial' and mass_change_time is None:
            mass_change_time = time
    receive_times = sorted((bag_ns, k) for k, (bag_ns, _, _) in by_sample.items())
    bag_times = np.array([bag_ns for bag_ns, _ in receive_times], dtype=np.int64)
    for bag_ns, event in run.parameter_events:
        node = str(event.node).rsplit('/', 1)[-1]
        changed = [p for p in event.changed_parameters
                   if not (node == PLANT_NODE and p.name in ('m1', 'm2'))]
        if node not in (PLANT_NODE, CONTROLLER_NODE) or not changed:
            continue
        index = int(np.searchsorted(bag_times, bag_ns, side='right')) - 1
        time = receive_times[max(index, 0)][1] * sample_time if len(bag_times) else start
        text = ', '.join(f'{p.name} = {parameter_value(p.value)}' for p in changed)
        events.append(Event(time, 'parameter', f'{node}: {text}',
                            {'node': node, **{p.name: parameter_value(p.value)
                                              for p in changed}}))
    events.sort(key=lambda event: event.time)
    return events, mass_change_time
