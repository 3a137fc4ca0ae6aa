"""The recorder's companion viewer bag: the arm for Foxglove and RViz, written while recording.

`LiveViewer` gets, from the recorder's hot loop, the raw CDR of what counts (the recorder's
checks decide: with a run key only messages whose tag is right reach it):

- `description`: every /robot_description text (std_msgs/String cannot carry a tag);
- `record`: the plant's parameter_changes messages (signed with a key): the initial record
  names the SHA-256 of the plant's text and holds its locked joints and g;
- `state`: each new joint state; the hot path only compares its stamp with the viewer's
  schedule (`ViewerRate`, 50 Hz of simulation time) and keeps the bytes of a due one (and of
  the state after it, whose effort is tau(k));
- `reference`: each new reference of the controller, kept if its stamp is a due state's
  (qd(k), for e(k) = q(k) - qd(k)).

`write_pending` (the recorder's housekeeping, and `close`) does the rest outside the hot path:
it takes the model as the analysis does (dsmc_ros.analysis.robot): the text whose SHA-256 is
the plant record's; without a key and without a SHA-256 in a record, the first text once
`RECORD_WAIT` has passed. The text under pinocchio, with the record's locked joints and g;
for a plant whose record says it ran the paper's closed form, that closed form with the
record's m1, m2, l1, l2 (the same arm, without pinocchio). Then it opens the viewer bag
(MCAP, a new folder beside the recorded bag), writes /robot_description and /tf_static once
and /tf for every kept state: `Kinematics.of(model).transforms(q)`, q read from the state by
joint name, and /dsmc_viewer/tracking (e, tau) where its reference and next state came. As
in the viewer bag of `dsmc_analyze` (dsmc_ros.analysis.viewer), every bag timestamp is the
header stamp (simulation time; t = 0 as `FIRST_STAMP_NS`), so Foxglove's timeline is the
run's.

Nothing of this ever stops the recording: a viewer bag that cannot be written, a text that
does not load, a state without the model's joints are logged and skipped.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
import time
from typing import Any, Final

import numpy as np

from ..bag import BagError, BagWriter, TIMESTAMP_KEY
from ..bag.viewer import (
    DEFAULT_RATE, FIRST_STAMP_NS, VIEWER_TIMESTAMP_MEANING, ViewerRate, ViewerTopics)
from ..core.kinematics import Kinematics
from ..interface import description_sha256
from ..params import ConfigError, plant_config
from ..params.robots import is_urdf_plant, plant_model
from ..runkey.cdr import JointStateCdrReader

RECORD_WAIT: Final = 3.0
"""Without a key: how long a text waits for the plant's record that names it [s]."""
TRACKING_WAIT: Final = 3
"""Due states after a state that still lacks its reference or next state: then it is written
without /dsmc_viewer/tracking (60 ms of simulation time at 50 Hz)."""
MAX_PENDING: Final = 200_000
"""Most due states kept while the model is not known yet (40 min of a run at 50 Hz)."""
EARLY_REFERENCES: Final = 64
"""References kept that came before their state (on another socket: one or two at a time)."""


def _closed_form(values: Mapping[str, Any]) -> Any:
    """Return the paper's arm in closed form if the plant's record says it ran it, else None.

    Its text is the same arm as a URDF (dsmc_ros.params.robots.robot_description_text), but
    the closed form needs no pinocchio in the recorder (50 MiB, for kinematics it has).
    """
    if is_urdf_plant(values):
        return None
    try:
        return plant_config(values).model
    except (ConfigError, KeyError, TypeError, ValueError):
        return None


class LiveViewer:
    """Write the viewer bag of a recording as its messages come (module docstring).

    Args:
        path: The viewer bag's folder (created once the model is known; must not exist).
        authenticated: True with a run key: only a text the signed record names is used.
        decode_text: CDR of a std_msgs/String -> its text.
        decode_record: CDR of the plant's parameter_changes -> its initial record, or None.
        log: log(level, text) for what is skipped ('info', 'warning').
        rate: /tf messages per second of simulation time [Hz].

    """

    def __init__(self, path: Path, authenticated: bool, decode_text: Callable[[bytes], str],
                 decode_record: Callable[[bytes], Any], log: Callable[[str, str], None],
                 rate: float = DEFAULT_RATE) -> None:
        self.path = path
        self._authenticated = authenticated
        self._decode_text = decode_text
        self._decode_record = decode_record
        self._log = log
        self._rate = ViewerRate(rate)
        self._texts: list[tuple[str, float]] = []  # (text, when it came)
        self._record: Any = None
        # per due state: [stamp, its CDR, the reference of its stamp, the next state's CDR]
        self._pending: list[list[Any]] = []
        self._by_stamp: dict[int, list[Any]] = {}  # due states still without their reference
        self._early: dict[int, bytes] = {}  # references that came before their state (bounded)
        self._last: list[Any] | None = None  # the due state still without its next state
        self._reader = JointStateCdrReader()
        self._reference_reader = JointStateCdrReader()
        self._kinematics: Kinematics | None = None
        self._columns: dict[tuple[bytes, ...], list[int] | None] = {}
        self._writer: BagWriter | None = None
        self._topics: ViewerTopics | None = None
        self.failed = False
        """The viewer bag cannot be written (or no model loads): nothing more is done."""
        self.tf_messages = 0
        self.tracking_messages = 0
        self.skipped = 0
        """Due states without the model's joints or with a state that is not finite."""

    def state(self, data: bytes, stamp_ns: int) -> None:
        """Keep a joint state's CDR if a /tf message is due at its stamp (the hot path).

        The state after a due one is kept with it: its effort is the torque held after the due
        state (tau(k), as the analysis reads it: dsmc_ros.analysis.recorded).
        """
        if self._last is not None:
            self._last[3] = data
            self._last = None
        if self._rate.due(stamp_ns) and len(self._pending) < MAX_PENDING:
            entry = [stamp_ns, data, self._early.pop(stamp_ns, None), None]
            self._pending.append(entry)
            if entry[2] is None:
                self._by_stamp[stamp_ns] = entry
            self._last = entry

    def reference(self, data: bytes, stamp_ns: int) -> None:
        """Keep the controller's reference of a due state's stamp (qd(k), for e(k))."""
        entry = self._by_stamp.pop(stamp_ns, None)
        if entry is not None:
            entry[2] = data
        elif self._rate.may_be_due(stamp_ns):  # its state may still come (another socket)
            if len(self._early) >= EARLY_REFERENCES:
                del self._early[next(iter(self._early))]
            self._early[stamp_ns] = data

    def description(self, data: bytes) -> None:
        """Note a /robot_description text."""
        if self._kinematics is None:
            try:
                self._texts.append((self._decode_text(data), time.monotonic()))
            except Exception:  # noqa: B902 - rmw raises a bare RuntimeError on bad CDR
                pass

    def record(self, data: bytes) -> None:
        """Note a parameter record of the plant (its initial one names its text)."""
        if self._kinematics is None:
            try:
                record = self._decode_record(data)
            except Exception:  # noqa: B902 - bytes that do not decode: no record
                return
            if record is not None:
                self._record = record

    def _plant_text(self) -> str | None:
        """Return the plant's text once it is known (module docstring), else None."""
        record = self._record
        sha256 = getattr(record, 'sha256', '')
        for text, received in self._texts:
            if sha256 and description_sha256(text) == sha256:
                return text
            if not (sha256 or self._authenticated) and (
                    record is not None or time.monotonic() - received >= RECORD_WAIT):
                return text
        return None

    def _open(self, first_stamp: int) -> bool:
        """Load the model and open the viewer bag; False if not yet (or never: `failed`)."""
        text = self._plant_text()
        if text is None:
            return False
        values = (getattr(self._record, 'values', None)
                  or {'locked_joints': [], 'locked_positions': []})
        model = _closed_form(values) if self._record is not None else None
        if model is None:
            model = plant_model(text, values)
        try:
            if model is None:
                raise ValueError("the plant's robot_description does not load")
            kinematics = Kinematics.of(model)
            writer = BagWriter(self.path, custom_data={TIMESTAMP_KEY: VIEWER_TIMESTAMP_MEANING})
            writer.open()
        except (BagError, OSError, ValueError) as error:
            self._give_up(f'no viewer bag: {error}')
            return False
        self._writer, self._kinematics = writer, kinematics
        topics = self._topics = ViewerTopics(writer, rate=1e9 / self._rate.period_ns,
                                             tracking=True)
        topics.write_description(kinematics.description, first_stamp)
        topics.write_static(kinematics.static_transforms(), first_stamp, first_stamp)
        self._texts.clear()
        self._log('info', f'viewer bag {self.path}: the arm of {kinematics.urdf.name!r}, /tf at '
                  f'{1e9 / self._rate.period_ns:g} Hz of simulation time')
        return True

    def _give_up(self, reason: str) -> None:
        self.failed = True
        self._pending.clear()
        self._by_stamp.clear()
        self._last = None
        self._log('warning', reason)
        if self._writer is not None:
            writer, self._writer = self._writer, None
            try:
                writer.close()
            except BagError:
                pass

    def _q(self, data: bytes | None, reader: JointStateCdrReader | None = None,
           field: str = 'position') -> np.ndarray | None:
        """Return the model's q (or another field) from a JointState's CDR, else None.

        None: no message, the model's joints are not all in it, or a value is not finite.
        """
        view = None if data is None else (reader or self._reader).read(data)
        if view is None:
            return None
        columns = self._columns.get(view.name, ())
        if columns == ():
            assert self._kinematics is not None
            names = [name.decode('utf-8', 'replace') for name in view.name]
            wanted = self._kinematics.joint_names
            columns = ([names.index(n) for n in wanted] if all(n in names for n in wanted)
                       else None)
            self._columns[view.name] = columns
        values = np.frombuffer(getattr(view, field), dtype='<f8')
        if columns is None or len(values) != len(view.name):
            return None
        q = values[columns]
        return q if np.isfinite(q).all() else None

    def write_pending(self, final: bool = False) -> None:
        """Write /tf (and /dsmc_viewer/tracking) for the states kept so far.

        Once the model is known. A state waits for its reference and the next state (a few ms
        later) while fewer than `TRACKING_WAIT` due states came after it, unless `final`;
        then its /tf is written alone.
        """
        if self.failed or not self._pending:
            return
        if self._writer is None:
            first = self._pending[0][0] or FIRST_STAMP_NS
            if not self._open(first):
                return
        assert self._topics is not None and self._kinematics is not None
        pending = self._pending
        ready = len(pending)
        if not final:
            while ready and (pending[ready - 1][2] is None or pending[ready - 1][3] is None) \
                    and len(pending) - ready < TRACKING_WAIT:
                ready -= 1
        self._pending = pending[ready:]
        transforms = self._kinematics.transforms
        joints = self._kinematics.joint_names
        try:
            for stamp, data, reference, following in pending[:ready]:
                self._by_stamp.pop(stamp, None)
                q = self._q(data)
                if q is None:
                    self.skipped += 1
                    continue
                stamp = stamp or FIRST_STAMP_NS  # Foxglove's URDF layer owns stamp 0
                self._topics.write_tf(transforms(q), stamp, stamp)
                self.tf_messages += 1
                qd = self._q(reference, self._reference_reader)
                tau = self._q(following, field='effort')
                if qd is not None and tau is not None:
                    self._topics.write_tracking(joints, (q - qd).tolist(), tau.tolist(), stamp,
                                                stamp)
                    self.tracking_messages += 1
        except BagError as error:
            self._give_up(f'the viewer bag cannot be written: {error}')

    def flush(self) -> None:
        """Write the kept states and make them survive a SIGKILL (as the recorded bag)."""
        self.write_pending()
        if self._writer is not None:
            try:
                self._writer.flush()
            except BagError as error:
                self._give_up(f'the viewer bag cannot be written: {error}')

    def close(self) -> None:
        """Write what is kept and close the viewer bag (metadata.yaml, MCAP summary)."""
        self.write_pending(final=True)
        if self._writer is None:
            if not self.failed and self._pending:
                self._log('warning', "no viewer bag: the plant's robot_description (named by "
                          'its parameter record) did not come')
            return
        writer, self._writer = self._writer, None
        try:
            writer.close()
        except BagError as error:
            self._log('warning', f'the viewer bag cannot be closed: {error}')
            return
        skipped = (f" ({self.skipped} states without the model's joints skipped)"
                   if self.skipped else '')
        self._log('info', f'Closed the viewer bag {self.path} with {self.tf_messages} /tf '
                  f'and {self.tracking_messages} tracking messages{skipped}')
