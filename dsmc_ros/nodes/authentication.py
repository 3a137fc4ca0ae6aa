"""A node's run key: tags on what it publishes, checks on what it takes (dsmc_ros.runkey).

`NodeKey.from_parameter` reads the node's `key_file` parameter ('' = no key: nothing is signed
and every check passes, the first-comer binding of dsmc_ros.nodes.binding decides alone). With
a key, the plant signs joint_states, its /diagnostics status and its mass_change and
parameter_changes events, and applies only commands whose tag is right; the controller signs
its commands, reference, sliding surface, status and parameter changes, and answers only
states whose tag is right. The tag covers the message's content, its topic and the role of the
publishing node (dsmc_ros.runkey: the canonical bytes), so a state is never taken for a
command, nor a reference for a state.

`RecordedTags` are the recorder's checks of the raw messages it writes (it never deserializes
the per-sample ones: dsmc_ros.runkey reads their CDR).
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Final

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.serialization import deserialize_message

from ..interface import (
    CONTROLLER_PARAMETER_CHANGES, DIAGNOSTICS, EFFORT_COMMANDS, JOINT_COMMANDS, JOINT_STATES,
    MASS_CHANGE, PLANT_PARAMETER_CHANGES, REFERENCE, ROLE_CONTROLLER, ROLE_PLANT, SIGNED_BY,
    SLIDING_SURFACE)
from ..runkey import (
    effort_command_from_cdr, joint_state_bytes, JointStateCdrReader, purpose, read_key_file,
    Tagger)

PREFIXES: Final = {topic: purpose(topic, role) for topic, role in SIGNED_BY.items()}
"""The purpose bytes of every signed topic (DIAGNOSTICS: `STATUS_PREFIXES`)."""
STATE: Final = PREFIXES[JOINT_STATES.name]
COMMAND: Final = PREFIXES[JOINT_COMMANDS.name]
EFFORT_COMMAND: Final = PREFIXES[EFFORT_COMMANDS.name]
REFERENCE_OUT: Final = PREFIXES[REFERENCE.name]
SIGMA_OUT: Final = PREFIXES[SLIDING_SURFACE.name]
MASS_EVENT: Final = PREFIXES[MASS_CHANGE.name]
PLANT_PARAMETERS: Final = PREFIXES[PLANT_PARAMETER_CHANGES.name]
CONTROLLER_PARAMETERS: Final = PREFIXES[CONTROLLER_PARAMETER_CHANGES.name]
PLANT_STATUS: Final = purpose(DIAGNOSTICS.name, ROLE_PLANT)
CONTROLLER_STATUS: Final = purpose(DIAGNOSTICS.name, ROLE_CONTROLLER)
STATUS_PREFIXES: Final = (PLANT_STATUS, CONTROLLER_STATUS)
JOINT_STATE_TOPICS: Final = frozenset({JOINT_STATES.name, JOINT_COMMANDS.name, REFERENCE.name,
                                       SLIDING_SURFACE.name})


class NodeKey:
    """Sign and check loop messages with a run key, or do nothing without one.

    Args:
        key: The run key, or None (no key).

    """

    def __init__(self, key: bytes | None) -> None:
        self.tagger = None if key is None else Tagger(key)

    @classmethod
    def from_parameter(cls, key_file: str) -> NodeKey:
        """Return the key of the `key_file` parameter ('' = none).

        Raises:
            KeyFileError: (a ValueError) The file cannot be used; one line.

        """
        return cls(read_key_file(key_file) if key_file else None)

    @property
    def enabled(self) -> bool:
        """True with a key."""
        return self.tagger is not None

    def sign(self, prefix: bytes, message: Any, stamp: tuple[int, int] | None = None) -> None:
        """Put the tag into `message` (nothing without a key)."""
        if self.tagger is not None:
            self.tagger.sign(prefix, message, stamp)

    def verify(self, prefix: bytes, message: Any) -> bool:
        """Return True if `message` carries the right tag (always True without a key)."""
        return self.tagger is None or self.tagger.verify(prefix, message)

    def joint_state_tag(self, prefix: bytes, sec: int, nanosec: int, names: Sequence[str],
                        position: Sequence[float], velocity: Sequence[float],
                        effort: Sequence[float]) -> str:
        """Return the frame_id that signs a JointState of these fields ('' without a key).

        The tag `sign` puts into the message itself, for one written as CDR bytes.
        """
        if self.tagger is None:
            return ''
        return self.tagger.tag(joint_state_bytes(prefix, sec, nanosec, names, position,
                                                 velocity, effort))

    def effort_label(self, prefix: bytes, sec: int, nanosec: int,
                     data: Sequence[float]) -> str:
        """Return the first dimension's label that signs a Float64MultiArray ('' without a key).

        What `sign` puts into the message itself, for one written as CDR bytes.
        """
        return '' if self.tagger is None else self.tagger.effort_label(prefix, sec, nanosec,
                                                                       data)

    def describe(self) -> str:
        """Return what the log says about the key."""
        return ('run key: loop messages are signed, untagged ones rejected' if self.enabled
                else 'no run key (key_file empty): the first peer of the configured name is '
                'bound')


class RecordedTags:
    """The recorder's check of a message's tag, from its CDR bytes, per topic.

    Args:
        tagger: The run key's tagger.

    """

    def __init__(self, tagger: Tagger) -> None:
        self._tagger = tagger

    def checker(self, topic: str) -> Callable[[bytes], bool] | None:
        """Return check(cdr) -> tag right, for a topic of dsmc_ros.interface, or None.

        None for a topic that carries no tag (/clock, /parameter_events, others'); /diagnostics
        has `status_role`.
        """
        prefix = PREFIXES.get(topic)
        if prefix is None:
            return None
        verify = self._tagger.verify
        if topic in JOINT_STATE_TOPICS:
            reader = JointStateCdrReader()
            read, signed_parts = reader.read, reader.signed_parts
            check_text_bytes = self._tagger.check_text_bytes

            def check_joint_state(data: bytes) -> bool:
                parts = signed_parts(data)  # a message of the layout last seen: no view
                if parts is not None:
                    return check_text_bytes(prefix + parts[1], parts[0])
                view = read(data)
                return view is not None and verify(prefix, view)
            return check_joint_state
        if topic == EFFORT_COMMANDS.name:
            def check_effort(data: bytes) -> bool:
                view = effort_command_from_cdr(data)
                return view is not None and verify(prefix, view)
            return check_effort

        def check_event(data: bytes) -> bool:
            try:
                message = deserialize_message(data, DiagnosticArray)
            except Exception:  # noqa: B902 - bytes that do not decode: no tag
                return False
            return verify(prefix, message)
        return check_event

    def status_role(self, message: DiagnosticArray) -> str | None:
        """Return the role that signed a /diagnostics message, or None (not the run's)."""
        for prefix, role in ((PLANT_STATUS, ROLE_PLANT), (CONTROLLER_STATUS, ROLE_CONTROLLER)):
            if self._tagger.verify(prefix, message):
                return role
        return None
