"""A node's robot from its parameters: the URDF's source, the model, the text a plant publishes.

The plant and the controller name their URDF with `robot_description` (the text, as Jazzy's
robot_state_publisher takes it) or `robot_description_file` (a file: absolute, relative to the
working directory, or ``package://dsmc_ros/<path>``); both set is refused, neither is the
paper's closed-form arm of eq. (29). `robot_source` resolves that, `load_robot` builds the
model (pinocchio, imported only then), `robot_description_text` is the text a plant publishes
on its `robot_description` topic: its URDF, or for the closed form a URDF of the same arm
generated from m1, m2, l1, l2 (the same text for the same values). Every refusal is a one-line
`ConfigError` naming where the URDF came from.

``package://<package>/<path>`` is looked up in the package's share directory of an ament
install (colcon), then for dsmc_ros in its source tree and under sys.prefix (pip). A path that
leaves the package (``..``) is refused.

No rclpy here.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
import functools
import math
from pathlib import Path, PurePosixPath
import sys
from typing import Any, Final

from .input_file import InputFileError, read_input_file, shown_path
from .rcl_params import ConfigError
from ..core.robot_model import load_urdf_model, RobotModel, RobotModelError
from ..interface import PACKAGE

PACKAGE_URL: Final = 'package://'
MAX_URDF_BYTES: Final = 16 * 1024 * 1024
"""The largest URDF file read [bytes] (the shipped ones are under 10 KiB; meshes are not read)."""
UNLIMITED_EFFORT: Final = 1e6
"""The torque limit of a joint whose URDF <limit> gives no effort [N m or N] (the table's
largest)."""
_MODELS_KEPT: Final = 16
"""Models `load_robot` keeps (a study builds one robot for thousands of scenarios)."""


@dataclass(frozen=True)
class RobotSource:
    """A node's URDF: its text and where it came from (for messages).

    Attributes:
        text: The URDF text.
        where: 'robot_description', or 'robot_description_file PATH'.

    """

    text: str
    where: str


def package_roots(package: str) -> list[Path]:
    """Return where ``package://<package>/`` may point, in the order they are tried."""
    roots: list[Path] = []
    try:
        from ament_index_python.packages import get_package_share_directory
        roots.append(Path(get_package_share_directory(package)))
    except (ImportError, LookupError, OSError, ValueError):
        pass  # not an ament install (or no such package in it)
    if package == PACKAGE:
        source = Path(__file__).resolve().parents[2]
        if (source / 'package.xml').is_file():
            roots.append(source)
        roots.append(Path(sys.prefix) / 'share' / PACKAGE)
    return roots


def resolve_robot_file(name: str) -> Path:
    """Return the file a `robot_description_file` value names (package:// resolved).

    Raises:
        ConfigError: A package:// URL that is malformed, leaves its package, or names a file
            that is in none of the package's places.
    """
    if not name.startswith(PACKAGE_URL):
        return Path(name)
    package, _, relative = name[len(PACKAGE_URL):].partition('/')
    parts = PurePosixPath(relative).parts
    if not package or not relative or relative.startswith('/') or '..' in parts:
        raise ConfigError(f'robot_description_file {shown_path(name)}: write '
                          f'{PACKAGE_URL}<package>/<path inside it>, without ..')
    roots = package_roots(package)
    for root in roots:
        candidate = root.joinpath(*parts)
        if candidate.is_file():
            return candidate
    where = ', '.join(shown_path(root) for root in roots) or 'no ament install has it'
    raise ConfigError(f'robot_description_file {shown_path(name)}: no such file in package '
                      f'{package} (looked in {where})')


def robot_source(values: Mapping[str, Any]) -> RobotSource | None:
    """Return a node's URDF from its robot_description(_file), or None for the closed form.

    Raises:
        ConfigError: Both are set, or the file cannot be read (it does not exist, is no
            regular file, is larger than MAX_URDF_BYTES, is not UTF-8).
    """
    text = values.get('robot_description', '') or ''
    name = values.get('robot_description_file', '') or ''
    if text and name:
        raise ConfigError('robot_description and robot_description_file are both set: give '
                          'one of them')
    if text:
        return RobotSource(text, 'robot_description')
    if not name:
        return None
    path = resolve_robot_file(name)
    try:
        contents = read_input_file(path, 'URDF file', MAX_URDF_BYTES)
    except InputFileError as error:
        raise ConfigError(f'robot_description_file: {error}') from None
    shown = shown_path(name) if name == str(path) else f'{shown_path(name)} ({shown_path(path)})'
    return RobotSource(contents, f'robot_description_file {shown}')


def _check_text(source: RobotSource) -> None:
    """Refuse text that is no XML before the model layer would take it for a path."""
    if not source.text.strip():
        raise ConfigError(f'{source.where}: the URDF is empty')
    if not source.text.lstrip().startswith('<'):
        raise ConfigError(f'{source.where}: malformed URDF: it does not start with <')


@functools.lru_cache(maxsize=_MODELS_KEPT)
def _model(text: str, locked: tuple[tuple[str, float], ...], gravity: float) -> RobotModel:
    # Models never change (a mass change makes a new one), so one is shared by every caller.
    return load_urdf_model(text, dict(locked), gravity)


def load_robot(source: RobotSource, locked_joints: Mapping[str, float] | None = None,
               gravity: float = 9.81) -> RobotModel:
    """Return the model of a URDF with joints locked at positions, gravity along -z.

    Raises:
        ConfigError: One line naming where the URDF came from and what the model layer
            refused (malformed or empty text, NaN or negative masses, an inertia that is not
            positive semidefinite, an unknown locked joint, ...).
    """
    _check_text(source)
    try:
        return _model(source.text, tuple((locked_joints or {}).items()), float(gravity))
    except RobotModelError as error:
        raise ConfigError(f'{source.where}: {error}') from None


def locked_joints_of(values: Mapping[str, Any]) -> dict[str, float]:
    """Return a plant's locked_joints with their locked_positions.

    Raises:
        ConfigError: The two lists differ in length.
    """
    names, positions = list(values['locked_joints']), list(values['locked_positions'])
    if len(names) != len(positions):
        raise ConfigError(f'locked_joints has {len(names)} joint(s) and locked_positions '
                          f'{len(positions)} value(s): one position per locked joint')
    return dict(zip(names, (float(p) for p in positions)))


def effort_defaults(model: RobotModel) -> list[float]:
    """Return a model's effort limits as torque_limit defaults (UNLIMITED_EFFORT for none)."""
    return [limit if math.isfinite(limit) and limit <= UNLIMITED_EFFORT else UNLIMITED_EFFORT
            for limit in model.effort_limits]


_PAPER_ARM_URDF: Final = """<?xml version="1.0"?>
<!-- The paper's two-link arm of eq. (29) as dsmc_plant runs it in closed form, generated by
     dsmc_ros from its parameters: point masses m1, m2 at the ends of massless links l1, l2,
     both joints about y, angles from the downward vertical, q2 relative to link 1
     (config/robots/paper_arm.urdf is the same arm for m1 = m2 = 1 kg, l1 = l2 = 1 m). -->
<robot name="paper_arm">
  <link name="base_link"/>
  <joint name="{joint1}" type="continuous">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="{effort1!r}" velocity="100"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0 0 {l1_end!r}" rpy="0 0 0"/>
      <mass value="{m1!r}"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <joint name="{joint2}" type="continuous">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 {l1_end!r}" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="{effort2!r}" velocity="100"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0 0 {l2_end!r}" rpy="0 0 0"/>
      <mass value="{m2!r}"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <joint name="tool_joint" type="fixed">
    <parent link="link2"/>
    <child link="tool"/>
    <origin xyz="0 0 {l2_end!r}" rpy="0 0 0"/>
  </joint>
  <link name="tool"/>
</robot>
"""


def paper_arm_urdf(joints: Sequence[str], m1: float, m2: float, l1: float, l2: float,
                   efforts: Sequence[float]) -> str:
    """Return the URDF of the paper's arm with these joint names, masses, lengths and limits."""
    joint1, joint2 = joints
    return _PAPER_ARM_URDF.format(
        joint1=joint1, joint2=joint2, m1=float(m1), m2=float(m2), l1_end=-float(l1),
        l2_end=-float(l2), effort1=float(efforts[0]), effort2=float(efforts[1]))


def robot_description_text(values: Mapping[str, Any]) -> str:
    """Return the URDF text a plant with these parameter values publishes on robot_description.

    Its robot_description or the text of its robot_description_file; for the closed form a
    URDF of the paper's arm from its joints, m1, m2, l1, l2 and torque_limit (the effort
    limits), the same text every time for the same values. Values it lacks are the table's
    defaults.

    Raises:
        ConfigError: The values name no readable URDF, or are not the plant's (one line).
    """
    from .files import defaults, validate  # files builds the configs from this module
    from ..interface import PLANT_NODE
    merged = defaults(PLANT_NODE)
    merged.update(validate(PLANT_NODE, values))
    source = robot_source(merged)
    if source is not None:
        return source.text
    limit = merged['torque_limit']
    efforts = [limit, limit] if isinstance(limit, float) else list(limit)
    if len(merged['joints']) != 2 or len(efforts) != 2:
        raise ConfigError('the closed form has 2 joints: joints and torque_limit need 2 values')
    return paper_arm_urdf(merged['joints'], merged['m1'], merged['m2'], merged['l1'],
                          merged['l2'], efforts)


def is_urdf_plant(plant: Mapping[str, Any]) -> bool:
    """Return True if the plant's values name a URDF (not the paper's closed form)."""
    return bool(plant.get('robot_description') or plant.get('robot_description_file'))


def plant_model(text: str, plant: Mapping[str, Any]) -> RobotModel | None:
    """Return the plant's model from its URDF text, locked joints and g (None if refused)."""
    try:
        return load_robot(RobotSource(text, 'robot_description'), locked_joints_of(plant),
                          float(plant.get('g', 9.81)))
    except (ConfigError, KeyError, TypeError, ValueError):
        return None
