"""Which messages of a bag are the run's: authenticated with its key, or checked for conflicts.

With the run's key (`dsmc_analyze --key-file`, which dsmc_bringup passes) the analysis takes
states, commands, references, sigmas, mass-change events, parameter records and the plant's
/diagnostics status only from messages whose tag is right (dsmc_ros.runkey: one check for the
nodes, the recorder and here), and `/parameter_events` not at all: parameter values come from
the params file and the nodes' signed `parameter_changes` records. What it leaves out is
counted per topic (`Provenance.ignored`): the bag keeps everything as evidence. A
/parameter_events message that disagrees with the signed records is counted too; /clock is
never used.

Without a key nothing can be authenticated, and the analysis says so. It still finds messages
that contradict each other or the params file (`Provenance.conflicts`): two different messages
with one stamp on a per-sample topic, parameter declarations or records that disagree with the
params file or with each other, mass-change events that disagree with it or that no parameter
change of the plant confirms, a plant status whose mode is not the file's.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
import math
from typing import Any, Final

from ..interface import (
    CONTROLLER_NODE, CONTROLLER_PARAMETER_CHANGES, DIAGNOSTICS, EFFORT_COMMANDS, JOINT_COMMANDS,
    JOINT_STATES, MASS_CHANGE, PLANT_NODE, PLANT_PARAMETER_CHANGES, REFERENCE, ROLE_CONTROLLER,
    ROLE_PLANT, SIGNED_BY, SLIDING_SURFACE)
from ..runkey import effort_command_stamp, purpose, Tagger

STREAM_TOPICS: Final = {
    'joint_states': JOINT_STATES.name, 'joint_commands': JOINT_COMMANDS.name,
    'commands': EFFORT_COMMANDS.name, 'reference': REFERENCE.name,
    'sliding_surface': SLIDING_SURFACE.name, 'mass_change': MASS_CHANGE.name,
    'plant_parameters': PLANT_PARAMETER_CHANGES.name,
    'controller_parameters': CONTROLLER_PARAMETER_CHANGES.name}
"""The analysis' streams that carry tags, and the topic (as dsmc_ros.interface names it) whose
purpose their tag has, whatever they are called in the bag."""
PUBLISHERS: Final = {ROLE_PLANT: "the run's plant", ROLE_CONTROLLER: "the run's controller"}
USED_PARAMETERS: Final = {
    PLANT_NODE: ('sample_time', 'l1', 'l2', 'g', 'm1', 'm2', 'substeps', 'mode',
                 'mass_change_time', 'mass_change_m1', 'mass_change_m2', 'robot_description',
                 'robot_description_file', 'locked_joints', 'locked_positions'),
    CONTROLLER_NODE: ('joints', 'lambda', 'epsilon', 'sample_time', 'reference_offset',
                      'reference_amplitude', 'reference_frequency', 'reference_phase')}
"""The parameters the analysis uses, checked against the params file without a key."""
MAX_EXAMPLES: Final = 3


@dataclass
class Provenance:
    """What the analysis knows of where the bag's messages came from."""

    authenticated: bool = False
    """True: a key was given, and only messages signed with it were used."""
    ignored: dict[str, int] = field(default_factory=dict)
    """With a key: bag topic -> messages not from the run's nodes (left out)."""
    publishers: dict[str, str] = field(default_factory=dict)
    """bag topic -> whose messages it should hold (for the warning)."""
    conflicts: dict[str, int] = field(default_factory=dict)
    """Without a key: bag topic -> messages that contradict others or the params file."""
    examples: dict[str, list[str]] = field(default_factory=dict)

    def ignore(self, topic: str, count: int, publisher: str) -> None:
        """Count `count` messages of `topic` that are not `publisher`'s."""
        if count:
            self.ignored[topic] = self.ignored.get(topic, 0) + count
            self.publishers[topic] = publisher

    def conflict(self, topic: str, text: str) -> None:
        """Count one conflicting message of `topic`; keep a few descriptions."""
        self.conflicts[topic] = self.conflicts.get(topic, 0) + 1
        examples = self.examples.setdefault(topic, [])
        if len(examples) < MAX_EXAMPLES:
            examples.append(text)

    def to_json(self) -> dict[str, Any]:
        """Return metrics.json's `authentication` section."""
        return {'key': self.authenticated, 'ignored': dict(sorted(self.ignored.items())),
                'conflicts': {topic: {'messages': count, 'examples': self.examples[topic]}
                              for topic, count in sorted(self.conflicts.items())}}

    def warnings(self) -> list[str]:
        """Return the warning lines of dsmc_analyze (without its prefix)."""
        lines = []
        if not self.authenticated:
            lines.append('no run key (--key-file): the bag cannot be authenticated; every '
                         "message on its topics is taken as the run's")
        for topic, count in sorted(self.ignored.items()):
            lines.append(f'{count} message(s) on {topic} not from '
                         f'{self.publishers[topic]} were ignored')
        for topic, count in sorted(self.conflicts.items()):
            lines.append(f'{topic}: {count} conflicting message(s): '
                         + '; '.join(self.examples[topic]))
        return lines


def authenticated_only(data: Mapping[str, list[tuple[int, Any]]], topics: Mapping[str, str],
                       tagger: Tagger, provenance: Provenance) -> dict[str, list[tuple[int, Any]]]:
    """Return `data` (bag topic -> [(bag ns, message)]) with the run's messages only.

    Counts the rest in `provenance`. /diagnostics keeps the statuses the plant or the
    controller signed; /parameter_events is emptied (it cannot carry a tag; see
    `forged_parameter_events`).
    """
    kept = dict(data)
    for stream, topic_name in STREAM_TOPICS.items():
        topic = topics.get(stream)
        if topic not in data:
            continue
        prefix = purpose(topic_name, SIGNED_BY[topic_name])
        good = [(bag_ns, message) for bag_ns, message in data[topic]
                if tagger.verify(prefix, message)]
        provenance.ignore(topic, len(data[topic]) - len(good), PUBLISHERS[SIGNED_BY[topic_name]])
        kept[topic] = good
    topic = topics.get('diagnostics')
    if topic in data:
        prefixes = [purpose(DIAGNOSTICS.name, role) for role in PUBLISHERS]
        good = [(bag_ns, message) for bag_ns, message in data[topic]
                if any(tagger.verify(prefix, message) for prefix in prefixes)]
        provenance.ignore(topic, len(data[topic]) - len(good), "the run's nodes")
        kept[topic] = good
    topic = topics.get('parameter_events')
    if topic in data:
        kept[topic] = []
    return kept


def _plain(value: Any) -> Any:
    """Return a value as plain Python for comparisons (NumPy arrays and scalars too)."""
    if hasattr(value, 'tolist'):
        return value.tolist()
    if isinstance(value, tuple):
        return list(value)
    return value


def _content(message: Any) -> tuple[Any, ...]:
    """Return what a per-sample message says (its tag aside), for comparisons."""
    if hasattr(message, 'position'):
        return (tuple(message.name), tuple(_plain(message.position)),
                tuple(_plain(message.velocity)), tuple(_plain(message.effort)))
    return (effort_command_stamp(message), tuple(_plain(message.data)))


def first_by_stamp(messages: Sequence[tuple[int, Any]], stamp_of: Any, topic: str,
                   provenance: Provenance) -> dict[int, tuple[int, Any]]:
    """Return {stamp: (bag ns, message)}, the first of each stamp; count differing repeats.

    A repeat with the same content (the lockstep watchdog re-publishes a held state) is no
    conflict.
    """
    first: dict[int, tuple[int, Any]] = {}
    for bag_ns, message in messages:
        stamp = stamp_of(message)
        if stamp not in first:
            first[stamp] = (bag_ns, message)
        elif _content(first[stamp][1]) != _content(message):
            provenance.conflict(topic, f'two different messages stamped {stamp * 1e-9:.4f} s')
    return first


def forged_parameter_events(events: Sequence[tuple[int, Any]],
                            records: Mapping[str, Sequence[tuple[int, str, dict[str, Any]]]],
                            value_of: Any) -> int:
    """Return how many /parameter_events messages of the loop's nodes contradict their records.

    A declaration must give the value the node's signed initial record holds, a change a value
    one of its signed records gives that parameter. Parameters the records do not hold
    (rclpy's own) are not compared.
    """
    forged = 0
    for _, event in events:
        node = str(event.node).rsplit('/', 1)[-1]
        node_records = records.get(node)
        if not node_records:
            continue
        initial = next((values for _, source, values in node_records if source == 'initial'),
                       {})
        seen: dict[str, list[Any]] = {}
        for _, _, values in node_records:
            for name, value in values.items():
                seen.setdefault(name, []).append(value)
        bad = any(parameter.name in initial
                  and _plain(value_of(parameter.value)) != initial[parameter.name]
                  for parameter in event.new_parameters)
        bad = bad or any(parameter.name in seen
                         and _plain(value_of(parameter.value)) not in seen[parameter.name]
                         for parameter in event.changed_parameters)
        forged += bad
    return forged


def _differs(value: Any, expected: Any) -> bool:
    value, expected = _plain(value), _plain(expected)
    if isinstance(value, list) != isinstance(expected, list):
        # a per-joint value: one number is that number for every joint
        values, number = (value, expected) if isinstance(value, list) else (expected, value)
        return not values or any(_differs(v, number) for v in values)
    if isinstance(value, float) and isinstance(expected, (int, float)):
        return not math.isclose(value, float(expected), rel_tol=1e-12, abs_tol=0.0)
    return value != expected


def check_against_params(run: Any, file_values: Mapping[str, Mapping[str, Any]],
                         values: Mapping[str, Mapping[str, Any]], topics: Mapping[str, str],
                         value_of: Any) -> None:
    """Without a key: count what contradicts the params file or itself in `run.provenance`.

    Args:
        run: The decoded bag (dsmc_ros.analysis.recorded.BagRun).
        file_values: The params file's own values per node (what it sets).
        values: The values per node the run used (defaults and file).
        topics: The bag topic of each stream.
        value_of: ParameterValue -> plain value (dsmc_ros.params.values.parameter_value).

    """
    provenance = run.provenance
    declared: dict[tuple[str, str], Any] = {}
    for _, event in run.parameter_events:
        node = str(event.node).rsplit('/', 1)[-1]
        for parameter in event.new_parameters if node in USED_PARAMETERS else ():
            name = parameter.name
            if name not in USED_PARAMETERS[node]:
                continue
            value = _plain(value_of(parameter.value))
            if name in file_values.get(node, {}) and _differs(value, file_values[node][name]):
                provenance.conflict(topics['parameter_events'], f'{node} declares {name} = '
                                    f'{value}, the params file {file_values[node][name]}')
            elif (node, name) in declared and _differs(value, declared[node, name]):
                provenance.conflict(topics['parameter_events'], f'{node} declares {name} = '
                                    f'{value} and {declared[node, name]}')
            declared.setdefault((node, name), value)
    for node, stream in ((PLANT_NODE, 'plant_parameters'),
                         (CONTROLLER_NODE, 'controller_parameters')):
        initials = [values_ for _, source, values_ in run.parameter_records.get(node, ())
                    if source == 'initial']
        for record in initials:
            for name in USED_PARAMETERS[node]:
                if (name in record and name in file_values.get(node, {})
                        and _differs(record[name], file_values[node][name])):
                    provenance.conflict(topics[stream], f'{name} = {record[name]}, the params '
                                        f'file {file_values[node][name]}')
        if any(record != initials[0] for record in initials[1:]):
            provenance.conflict(topics[stream], 'two different initial records')
    _check_mass_events(run, values.get(PLANT_NODE, {}), topics['mass_change'])
    mode = values.get(PLANT_NODE, {}).get('mode')
    for status in run.plant_statuses:
        if mode is not None and status.get('mode', mode) != mode:
            provenance.conflict(topics['diagnostics'], f'a plant status in {status["mode"]} '
                                f'mode, the params file says {mode}')


def _check_mass_events(run: Any, plant: Mapping[str, Any], topic: str) -> None:
    """Count mass-change events that disagree with the plant's values or its records."""
    provenance = run.provenance
    sample_time = float(plant.get('sample_time', 1e-4))
    changes = [(sample, values) for sample, source, values in
               run.parameter_records.get(PLANT_NODE, ()) if source != 'initial']
    for message in run.mass_events:
        for status in message.status:
            found = {str(kv.key): str(kv.value) for kv in status.values}
            if 'm1' not in found and ('links' in found or 'payload' in found):
                _check_change_event(run, plant, topic, found)
                continue
            try:
                m1, m2 = float(found['m1']), float(found['m2'])
                sample = int(found.get('sample', '-1'))
            except (KeyError, ValueError):
                provenance.conflict(topic, 'an event without its masses')
                continue
            source = found.get('source', '')
            if source == 'initial':
                expected = (plant.get('m1'), plant.get('m2'))
                if expected[0] is not None and (_differs(m1, expected[0])
                                                or _differs(m2, expected[1])):
                    provenance.conflict(topic, f'initial m1 = {m1:g}, m2 = {m2:g} kg, the '
                                        f'params file {expected[0]:g}, {expected[1]:g} kg')
                continue
            if source == 'scheduled' and 'mass_change_time' in plant and (
                    abs(sample * sample_time - plant['mass_change_time']) > sample_time / 2
                    or _differs(m1, plant.get('mass_change_m1', m1))
                    or _differs(m2, plant.get('mass_change_m2', m2))):
                provenance.conflict(topic, f'a scheduled change to m1 = {m1:g}, m2 = {m2:g} kg '
                                    f'at sample {sample}, not the one of the params file')
            elif run.parameter_records.get(PLANT_NODE) and not any(
                    at == sample and not _differs(values.get('m1', m1), m1)
                    and not _differs(values.get('m2', m2), m2) and {'m1', 'm2'} & set(values)
                    for at, values in changes):
                provenance.conflict(topic, f'm1 = {m1:g}, m2 = {m2:g} kg at sample {sample}: '
                                    'no parameter change of the plant says so')


def _check_change_event(run: Any, plant: Mapping[str, Any], topic: str,
                        found: Mapping[str, str]) -> None:
    """Count a URDF plant's scheduled mass-change event not at its mass_change_time.

    (A change by the service changes no parameter, so no record can confirm it.)
    """
    source = found.get('source', '')
    try:
        sample = int(found.get('sample', '-1'))
    except ValueError:
        run.provenance.conflict(topic, 'an event without its sample')
        return
    sample_time = float(plant.get('sample_time', 1e-4))
    if source == 'scheduled' and 'mass_change_time' in plant and (
            abs(sample * sample_time - plant['mass_change_time']) > sample_time / 2):
        run.provenance.conflict(topic, f'a scheduled change at sample {sample}, not at the '
                                "params file's mass_change_time")
