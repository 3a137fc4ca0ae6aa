"""A recorded run rebuilt from a rosbag2 bag, on the sample grid (what `dsmc_analyze` writes).

`read_run` decodes a bag of either storage (mcap, sqlite3) with `read_bag(views=True)`;
`build_trajectory` rebuilds per sample k the state, reference, torque and sliding surface, and
the payload and parameter changes, as the same `Trajectory` the offline simulator produces.

How the bag maps onto samples (simulation time comes from the messages, never from the bag's
receive-time stamps):

- `joint_states` gives q(k), dq(k) at k = round(stamp / Ts); a state re-published by the
  plant's watchdog (same stamp) counts once. tau(k) is the effort of state k+1 (the plant
  publishes the torque it held over [t_k, t_k+1)); where states carry no effort, the commands
  are paired with the states in order (the lockstep protocol).
- `dsmc_controller/reference` and `dsmc_controller/sliding_surface` give qd(k), sigma(k) by
  stamp. A bag without them (e.g. one with joint_states only) gets qd from the params file's
  reference and sigma(k) = e(k) + Lambda e(k-1) from its Lambda, with e(-1) = e(0).
- Ts, Lambda, epsilon and the nominal parameters come from the nodes' own records on
  `dsmc_plant/parameter_changes` and `dsmc_controller/parameter_changes` (their values at the
  start, and each change at the simulation time it takes effect), else from their declarations
  on `/parameter_events` (a bag of an older recorder), over `--params`, over the paper's
  defaults; Ts can also be given with `--sample-time`.
- `dsmc_plant/mass_change` gives the payload changes at their simulation time; a parameter
  change seen only on `/parameter_events` is placed at the last state received before it.
- Any number of joints: the controller's `joints` (from its record, the params file or the
  defaults), else the names of the first state; `robot_description` gives a URDF plant's
  model for the replay check (dsmc_ros.analysis.robot).

With the run's key (`read_run(..., key=...)`) only the messages its nodes signed are used, and
never /parameter_events; without one, conflicting messages are found and counted
(dsmc_ros.analysis.provenance).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
import json
from pathlib import Path
from typing import Any

import numpy as np

from .provenance import (
    authenticated_only, check_against_params, first_by_stamp, forged_parameter_events,
    Provenance)
from .robot import ROBOT_DESCRIPTION_TOPIC
from ..bag import BagError, cyclic_gc_paused, header_stamp_ns, IncompleteBagError, read_bag
from ..core.record import Event, Trajectory
from ..core.robot_model import MassChange, RobotModelError
from ..interface import (
    CONTROLLER_NODE, CONTROLLER_PARAMETER_CHANGES, CONTROLLER_STATE, DIAGNOSTICS,
    EFFORT_COMMANDS, JOINT_COMMANDS, JOINT_STATES, JOINT_TRAJECTORY, MASS_CHANGE,
    PARAMETER_EVENTS, PLANT_NODE, PLANT_PARAMETER_CHANGES, REFERENCE, SLIDING_SURFACE,
    TRAJECTORY_OUTCOME)
from ..params import ConfigError, defaults, load_params_file, reference_from, validate
from ..params.values import parameter_value
from ..runkey import Tagger

TOPICS = {
    'joint_states': JOINT_STATES.absolute,
    'joint_commands': JOINT_COMMANDS.absolute,
    'commands': EFFORT_COMMANDS.absolute,
    'reference': REFERENCE.absolute,
    'sliding_surface': SLIDING_SURFACE.absolute,
    'mass_change': MASS_CHANGE.absolute,
    'parameter_events': PARAMETER_EVENTS.absolute,
    'diagnostics': DIAGNOSTICS.absolute,
    'plant_parameters': PLANT_PARAMETER_CHANGES.absolute,
    'controller_parameters': CONTROLLER_PARAMETER_CHANGES.absolute,
    'robot_description': ROBOT_DESCRIPTION_TOPIC,
    'joint_trajectory': JOINT_TRAJECTORY.absolute,
    'controller_state': CONTROLLER_STATE.absolute,
    'trajectory_outcome': TRAJECTORY_OUTCOME.absolute,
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
    plant_statuses: list[dict[str, str]] = field(default_factory=list)
    """The values of every status of the plant, in bag order."""
    parameter_records: dict[str, list[tuple[int, str, dict[str, Any]]]] = field(
        default_factory=dict)
    """Node -> its parameter_changes records: (sample, 'initial' | 'changed', values)."""
    provenance: Provenance = field(default_factory=Provenance)
    robot_descriptions: list[str] = field(default_factory=list)
    """The texts on robot_description, in bag order (dsmc_ros.analysis.robot checks them)."""
    plant_urdf: str | None | bool = False
    """The URDF text the plant ran, once chosen (`analysis.robot.run_urdf`; False: not yet)."""
    trajectory_messages: list[tuple[int, Any]] = field(default_factory=list)
    """`~/joint_trajectory` as recorded (not signed: anyone may send one), in bag order."""
    trajectory_outcomes: list[Any] = field(default_factory=list)
    """`~/trajectory_outcome` messages, in bag order."""
    controller_states: dict[int, Any] = field(default_factory=dict)
    """`~/controller_state` by stamp (the first of each)."""


def read_run(bag: Path, topics: Mapping[str, str] = TOPICS, key: bytes | None = None) -> BagRun:
    """Decode the topics analysis needs from a bag (with `key`: the run's messages only).

    Raises:
        IncompleteRecordingError: The bag was not closed.
        AnalysisError: It cannot be read (damaged, not a bag) or has no joint_states.
    """
    with cyclic_gc_paused():  # the checks and indexes of 600,000 messages make no cycles
        return _read_run(bag, topics, key)


def _read_run(bag: Path, topics: Mapping[str, str], key: bytes | None) -> BagRun:
    try:
        data = read_bag(bag, topics=list(topics.values()), views=True)
    except IncompleteBagError as error:
        raise IncompleteRecordingError(f'cannot read bag {bag}: {error}') from None
    except (BagError, OSError) as error:
        raise AnalysisError(f'cannot read bag {bag}: {error}') from None
    provenance = Provenance(authenticated=key is not None)
    declarations = data.get(topics['parameter_events'], [])
    if key is not None:
        data = authenticated_only(data, topics, Tagger(key), provenance)
    raw_states = data.get(topics['joint_states'], [])
    if not raw_states:
        raise AnalysisError(f'{bag} has no {topics["joint_states"]} messages' + (
            ' signed with the run key (is it the key of this run?)' if key is not None else ''))

    def by_stamp(stream: str) -> dict[int, Any]:
        first = first_by_stamp(data.get(topics[stream], []), header_stamp_ns, topics[stream],
                               provenance)
        return {stamp: message for stamp, (_, message) in first.items()}

    # the lockstep watchdog re-publishes a held state unchanged: one per stamp
    first_states = first_by_stamp(raw_states, header_stamp_ns, topics['joint_states'],
                                  provenance)
    states = sorted((stamp, bag_ns, message)
                    for stamp, (bag_ns, message) in first_states.items())
    statuses = _statuses(data.get(topics['diagnostics'], []), PLANT_NODE)
    run = BagRun(
        states=states, commands=data.get(topics['commands'], []),
        references=by_stamp('reference'), sigmas=by_stamp('sliding_surface'),
        mass_events=[m for _, m in data.get(topics['mass_change'], [])],
        parameter_events=data.get(topics['parameter_events'], []),
        joint_commands=by_stamp('joint_commands') if topics['joint_commands'] in data else None,
        plant_status=statuses[-1] if statuses else None, plant_statuses=statuses,
        parameter_records={
            PLANT_NODE: _records(data.get(topics['plant_parameters'], [])),
            CONTROLLER_NODE: _records(data.get(topics['controller_parameters'], []))},
        provenance=provenance,
        robot_descriptions=[str(message.data) for _, message in
                            data.get(topics.get('robot_description', ''), [])
                            if isinstance(getattr(message, 'data', None), str)],
        trajectory_messages=data.get(topics.get('joint_trajectory', ''), []),
        trajectory_outcomes=[m for _, m in data.get(topics.get('trajectory_outcome', ''), [])],
        controller_states=_first_of_stamps(data.get(topics.get('controller_state', ''), [])))
    if key is not None:  # unused anyway; counted if they contradict the signed records
        provenance.ignore(topics['parameter_events'], forged_parameter_events(
            declarations, run.parameter_records, parameter_value),
            "the run's nodes (they disagree with their signed parameter records)")
    return run


def _first_of_stamps(messages: Sequence[tuple[int, Any]]) -> dict[int, Any]:
    first: dict[int, Any] = {}
    for _, message in messages:
        first.setdefault(header_stamp_ns(message), message)
    return first


def _statuses(messages: Sequence[tuple[int, Any]], node: str) -> list[dict[str, str]]:
    """Return the values of every DiagnosticStatus named `node` (or '.../node'), in order."""
    return [{str(kv.key): str(kv.value) for kv in status.values}
            for _, message in messages for status in getattr(message, 'status', ())
            if str(status.name).rsplit('/', 1)[-1] == node]


def _records(messages: Sequence[tuple[int, Any]]) -> list[tuple[int, str, dict[str, Any]]]:
    """Return the parameter records of one node: (sample, source, values), in sample order."""
    records = []
    for _, message in messages:
        for status in message.status:
            values = {}
            for pair in status.values:
                try:
                    values[str(pair.key)] = json.loads(str(pair.value))
                except ValueError:
                    continue
            sample = values.pop('sample', None)
            if isinstance(sample, int) and not isinstance(sample, bool):
                records.append((sample, str(status.message), values))
    records.sort(key=lambda record: (record[0], record[1] != 'initial'))
    return records


def check_conflicts(run: BagRun, params_file: Path | None,
                    topics: Mapping[str, str] = TOPICS) -> None:
    """Without a key: count what contradicts the params file or itself (run.provenance)."""
    file_values = load_params_file(params_file) if params_file else {}
    plant, controller = node_values(run, params_file)
    check_against_params(run, file_values, {PLANT_NODE: plant, CONTROLLER_NODE: controller},
                         topics, parameter_value)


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
    """Return the initial parameter values of our nodes.

    From a node's initial parameter record where the bag has it, else from its declarations
    on /parameter_events.
    """
    declared: dict[str, dict[str, Any]] = {PLANT_NODE: {}, CONTROLLER_NODE: {}}
    for node in declared:
        initial = [values for _, source, values in run.parameter_records.get(node, ())
                   if source == 'initial']
        if initial:
            declared[node].update(initial[0])
    for _, event in run.parameter_events:
        node = str(event.node).rsplit('/', 1)[-1]
        if node in declared and not run.parameter_records.get(node):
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
        joints = tuple(first_names)  # a bag without the controller's joints: the plant's
    count_joints = len(joints)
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
    q = np.empty((count, count_joints))
    dq = np.empty((count, count_joints))
    tau = np.full((count, count_joints), np.nan)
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
            tau[row] = np.asarray(run.commands[row][1].data)[:count_joints]

    qd = np.empty((count, count_joints))
    sigma = np.empty((count, count_joints))
    computed_qd, lambdas = _computed_reference(controller, t, count_joints)
    for row, k in enumerate(rows):
        stamp = by_sample[k][1].header.stamp
        key = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
        message = run.references.get(key)
        qd[row] = (np.asarray(message.position)[:count_joints] if message is not None
                   else computed_qd[row])
        message = run.sigmas.get(key)
        sigma[row] = (np.asarray(message.position)[:count_joints] if message is not None
                      else np.nan)
    missing = np.isnan(sigma[:, 0])
    if missing.any():
        error = q - qd
        previous = np.vstack((error[:1], error[:-1]))
        sigma[missing] = (error + lambdas * previous)[missing]

    events, mass_change_time = _events(run, by_sample, sample_time, t[0])
    return Trajectory(
        t=t, q=q, dq=dq, qd=qd, tau=tau, sigma=sigma, joints=joints, sample_time=sample_time,
        epsilon=_layer_width(_final_value(run, CONTROLLER_NODE, 'epsilon',
                                          controller['epsilon'])),
        mass_change_time=mass_change_time, events=tuple(events))


def _layer_width(epsilon: Any) -> float:
    """Epsilon, or the smallest per-joint epsilon (ControllerGains.layer_width)."""
    if isinstance(epsilon, (int, float)):
        return float(epsilon)
    return float(min(epsilon))


def _computed_reference(controller: Mapping[str, Any], t: np.ndarray,
                        joints: int) -> tuple[np.ndarray, np.ndarray]:
    """Return qd(t) from the controller's reference values and Lambda, for `joints` joints.

    nan where the values are not of that joint count (a bag of another arm, no params file).
    """
    try:
        reference = reference_from(controller, joints)
        computed, _, _ = reference.evaluate(t)
    except (ConfigError, ValueError):
        computed = np.full((len(t), joints), np.nan)
    value = controller['lambda']
    lambdas = np.full(joints, float(value)) if isinstance(value, (int, float)) else (
        np.asarray(value, dtype=np.float64))
    if lambdas.shape != (joints,):
        lambdas = np.full(joints, np.nan)
    return computed, lambdas


def _final_value(run: BagRun, node: str, name: str, initial: float) -> float:
    value = initial
    if run.parameter_records.get(node):
        for _, source, values in run.parameter_records[node]:
            if source != 'initial' and name in values:
                value = values[name]
        return value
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
        if 'm1' in values or 'links' not in values and 'payload' not in values:
            details: dict[str, Any] = {'m1': float(values.get('m1', 'nan')),
                                       'm2': float(values.get('m2', 'nan')), 'source': source}
            text = f'm1 = {details["m1"]:g} kg, m2 = {details["m2"]:g} kg'
        else:  # a URDF arm's event: the change it applied
            try:
                text = MassChange.from_values(values).describe()
            except RobotModelError:
                text = 'an unreadable change'
            details = {'change': text, 'source': source}
        events.append(Event(time, 'mass', f'{text} ({source})', details))
        if source != 'initial' and mass_change_time is None:
            mass_change_time = time
    receive_times = sorted((bag_ns, k) for k, (bag_ns, _, _) in by_sample.items())
    bag_times = np.array([bag_ns for bag_ns, _ in receive_times], dtype=np.int64)
    for node, records in run.parameter_records.items():
        for sample, source, values in records:
            changed = {name: value for name, value in values.items()
                       if source != 'initial' and not (node == PLANT_NODE
                                                       and name in ('m1', 'm2'))}
            if changed:
                text = ', '.join(f'{name} = {value}' for name, value in changed.items())
                events.append(Event(sample * sample_time, 'parameter', f'{node}: {text}',
                                    {'node': node, **changed}))
    for bag_ns, event in run.parameter_events:
        node = str(event.node).rsplit('/', 1)[-1]
        changed = [p for p in event.changed_parameters
                   if not (node == PLANT_NODE and p.name in ('m1', 'm2'))]
        if (node not in (PLANT_NODE, CONTROLLER_NODE) or not changed
                or run.parameter_records.get(node)):
            continue
        index = int(np.searchsorted(bag_times, bag_ns, side='right')) - 1
        time = receive_times[max(index, 0)][1] * sample_time if len(bag_times) else start
        text = ', '.join(f'{p.name} = {parameter_value(p.value)}' for p in changed)
        events.append(Event(time, 'parameter', f'{node}: {text}',
                            {'node': node, **{p.name: parameter_value(p.value)
                                              for p in changed}}))
    events.sort(key=lambda event: event.time)
    return events, mass_change_time
