"""A URDF read and checked before pinocchio sees it: links, inertials, joints, limits.

pinocchio's URDF parser accepts much that would make a plant silently wrong (a NaN mass, a
negative inertia, a floating base taken as fixed, a mimic joint moved on its own). `read_urdf`
refuses those with one line naming the joint or link (`RobotModelError`), and keeps what the
model layer needs besides pinocchio's model: the moving joints in the file's order, each
link's own inertial (for mass changes) and the <limit>s. No pinocchio here.

Accepted: a tree of links joined by revolute, continuous, prismatic and fixed joints, with one
root (the fixed base). Each moving joint must move some mass: its child link, or a link fixed
to it, has an <inertial>. Masses are finite and >= 0; rotational inertias are symmetric
positive semidefinite (a point mass, all zeros, is allowed). Effort limits missing or 0 mean
none (inf); position limits missing mean none; a continuous joint has none.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import xml.etree.ElementTree as ElementTree

import numpy as np

from .robot_model import RobotModelError

MOVING_TYPES = ('revolute', 'continuous', 'prismatic')
"""Joint types that become a degree of freedom (one coordinate each)."""


@dataclass(frozen=True)
class Inertial:
    """A link's <inertial>: mass [kg], centre of mass and rotational inertia in the link frame.

    Attributes:
        mass: [kg], >= 0.
        center_of_mass: <origin xyz> [m].
        rotation: Rotation matrix of <origin rpy> (the inertia's axes in the link frame).
        inertia: Rotational inertia about the centre of mass in the <origin> axes [kg m^2],
            shape (3, 3).

    """

    mass: float
    center_of_mass: tuple[float, float, float]
    rotation: np.ndarray
    inertia: np.ndarray

    def in_link_axes(self) -> np.ndarray:
        """Return the rotational inertia about the centre of mass in the link's axes."""
        return self.rotation @ self.inertia @ self.rotation.T


@dataclass(frozen=True)
class Joint:
    """A <joint> of the URDF.

    Attributes:
        name: Its name.
        kind: Its type: revolute, continuous, prismatic or fixed.
        parent: Parent link.
        child: Child link.
        effort: Effort limit [N m or N], inf if none.
        lower: Lower position limit [rad or m], -inf if none.
        upper: Upper position limit, inf if none.
        origin: <origin xyz>: where the child link's frame sits in the parent's [m].

    """

    name: str
    kind: str
    parent: str
    child: str
    effort: float = math.inf
    lower: float = -math.inf
    upper: float = math.inf
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def moving(self) -> bool:
        """True for a degree of freedom (not a fixed joint)."""
        return self.kind in MOVING_TYPES


@dataclass(frozen=True)
class Urdf:
    """A checked URDF: its name, its links' inertials, its joints in file order, its text."""

    name: str
    inertials: dict[str, Inertial | None]
    joints: tuple[Joint, ...]
    text: str = ''

    @property
    def moving_joints(self) -> tuple[Joint, ...]:
        """The degrees of freedom, in the file's order."""
        return tuple(joint for joint in self.joints if joint.moving)

    def joint(self, name: str) -> Joint:
        """Return the joint called `name` (KeyError if none)."""
        for joint in self.joints:
            if joint.name == name:
                return joint
        raise KeyError(name)


def _floats(text: str | None, count: int, what: str, default: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in (default if text is None else text).split())
    except ValueError:
        raise RobotModelError(f'{what}: {text!r} is not {count} numbers') from None
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise RobotModelError(f'{what}: {text!r} is not {count} finite numbers')
    return values


def _number(element: ElementTree.Element, key: str, what: str) -> float | None:
    text = element.get(key)
    if text is None:
        return None
    try:
        value = float(text)
    except ValueError:
        raise RobotModelError(f'{what}: {key}={text!r} is not a number') from None
    if not math.isfinite(value):
        raise RobotModelError(f'{what}: {key} is {text!r}, not finite')
    return value


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Return the URDF rotation Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch),
                              math.sin(pitch), math.cos(yaw), math.sin(yaw))
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _inertial(link: str, element: ElementTree.Element) -> Inertial:
    what = f'link {link}'
    origin = element.find('origin')
    xyz = _floats(None if origin is None else origin.get('xyz'), 3, f'{what} <inertial> origin',
                  '0 0 0')
    rpy = _floats(None if origin is None else origin.get('rpy'), 3, f'{what} <inertial> origin',
                  '0 0 0')
    mass_element = element.find('mass')
    mass = None if mass_element is None else mass_element.get('value')
    if mass is None:
        raise RobotModelError(f'{what}: <inertial> has no <mass value>')
    try:
        mass_value = float(mass)
    except ValueError:
        raise RobotModelError(f'{what}: mass {mass!r} is not a number') from None
    if not math.isfinite(mass_value) or mass_value < 0.0:
        raise RobotModelError(f'{what}: mass {mass!r} must be finite and >= 0')
    tensor = element.find('inertia')
    if tensor is None:
        raise RobotModelError(f'{what}: <inertial> has no <inertia>')
    entries = {}
    for key in ('ixx', 'ixy', 'ixz', 'iyy', 'iyz', 'izz'):
        value = _number(tensor, key, f'{what} <inertia>')
        entries[key] = 0.0 if value is None else value
    inertia = np.array([[entries['ixx'], entries['ixy'], entries['ixz']],
                        [entries['ixy'], entries['iyy'], entries['iyz']],
                        [entries['ixz'], entries['iyz'], entries['izz']]])
    eigenvalues = np.linalg.eigvalsh(inertia)
    if eigenvalues[0] < -1e-12 * max(1.0, float(np.abs(eigenvalues).max())):
        raise RobotModelError(f'{what}: the inertia is not positive semidefinite (principal '
                              f'moments {", ".join(f"{v:.3g}" for v in eigenvalues)} kg m^2)')
    return Inertial(mass_value, xyz, rpy_matrix(*rpy), inertia)  # type: ignore[arg-type]


def _joint(element: ElementTree.Element, links: dict[str, Inertial | None]) -> Joint:
    name = element.get('name')
    if not name:
        raise RobotModelError('a <joint> has no name')
    kind = element.get('type')
    if kind in ('floating', 'planar'):
        raise RobotModelError(f'joint {name} is {kind}: only fixed-base arms are supported '
                              '(revolute, continuous, prismatic and fixed joints)')
    if kind not in MOVING_TYPES + ('fixed',):
        raise RobotModelError(f'joint {name} has type {kind!r}: revolute, continuous, prismatic '
                              'or fixed expected')
    mimic = element.find('mimic')
    if mimic is not None:
        raise RobotModelError(f'joint {name} mimics joint {mimic.get("joint")}: mimic joints are '
                              'not supported (lock the joint instead)')
    ends = []
    for tag in ('parent', 'child'):
        end = element.find(tag)
        link = None if end is None else end.get('link')
        if link not in links:
            raise RobotModelError(f'joint {name}: its {tag} link {link!r} is not a <link>')
        ends.append(link)
    if kind in MOVING_TYPES:
        axis = element.find('axis')
        if axis is not None and not any(_floats(axis.get('xyz'), 3, f'joint {name} <axis>',
                                                '1 0 0')):
            raise RobotModelError(f'joint {name}: its <axis> is zero')
    limit = element.find('limit')
    if kind in ('revolute', 'prismatic') and limit is None:
        raise RobotModelError(f'joint {name} ({kind}) has no <limit> (lower, upper, effort)')
    effort, lower, upper = math.inf, -math.inf, math.inf
    if limit is not None and kind != 'fixed':
        what = f'joint {name} <limit>'
        for key in ('effort', 'velocity'):
            if limit.get(key) is None:
                raise RobotModelError(f'{what} has no {key} (the URDF needs effort and velocity)')
        given = _number(limit, 'effort', what)
        if given is not None and given < 0.0:
            raise RobotModelError(f'{what}: effort {given!r} must be >= 0')
        effort = given if given else math.inf
        if kind != 'continuous':
            low, high = _number(limit, 'lower', what), _number(limit, 'upper', what)
            lower = -math.inf if low is None else low
            upper = math.inf if high is None else high
            if lower > upper:
                raise RobotModelError(f'{what}: lower {lower!r} > upper {upper!r}')
    origin = element.find('origin')
    xyz = _floats(None if origin is None else origin.get('xyz'), 3, f'joint {name} <origin>',
                  '0 0 0')
    return Joint(name, kind, ends[0], ends[1], effort, lower, upper, xyz)  # type: ignore[arg-type]


def read_urdf(text: str) -> Urdf:
    """Parse and check URDF text (module docstring); raise RobotModelError with one line."""
    if not text or not text.strip():
        raise RobotModelError('the URDF is empty')
    try:
        root = ElementTree.fromstring(text)
    except ElementTree.ParseError as error:
        raise RobotModelError(f'malformed URDF: {error}') from None
    if root.tag != 'robot':
        raise RobotModelError(f'malformed URDF: the root element is <{root.tag}>, not <robot>')
    links: dict[str, Inertial | None] = {}
    for element in root.findall('link'):
        name = element.get('name')
        if not name:
            raise RobotModelError('a <link> has no name')
        if name in links:
            raise RobotModelError(f'link {name} is defined twice')
        inertial = element.find('inertial')
        links[name] = None if inertial is None else _inertial(name, inertial)
    if not links:
        raise RobotModelError('the URDF has no <link>')
    joints = [_joint(element, links) for element in root.findall('joint')]
    names = [joint.name for joint in joints]
    twice = sorted({name for name in names if names.count(name) > 1})
    if twice:
        raise RobotModelError(f'joint {twice[0]} is defined twice')
    parent_of: dict[str, str] = {}
    for joint in joints:
        if joint.child in parent_of:
            raise RobotModelError(f'link {joint.child} is the child of two joints '
                                  f'({parent_of[joint.child]}, {joint.name}): not a tree')
        parent_of[joint.child] = joint.name
    roots = [link for link in links if link not in parent_of]
    if len(roots) != 1:
        raise RobotModelError(f'the URDF needs one root link, got {len(roots)}'
                              + (f' ({", ".join(roots[:4])})' if roots else ' (a cycle)'))
    children: dict[str, list[str]] = {}
    for joint in joints:
        children.setdefault(joint.parent, []).append(joint.child)
    reached, pending = set(), [roots[0]]
    while pending:
        link = pending.pop()
        reached.add(link)
        pending.extend(children.get(link, ()))
    if len(reached) != len(links):
        stray = next(link for link in links if link not in reached)
        raise RobotModelError(f'link {stray} is not connected to the root link {roots[0]} '
                              '(a cycle)')
    urdf = Urdf(root.get('name', ''), links, tuple(joints), text)
    _check_moving_bodies(urdf)
    return urdf


def _check_moving_bodies(urdf: Urdf) -> None:
    """Refuse a moving joint whose body (child link and links fixed to it) has no <inertial>."""
    fixed_children: dict[str, list[str]] = {}
    for joint in urdf.joints:
        if not joint.moving:
            fixed_children.setdefault(joint.parent, []).append(joint.child)
    if not urdf.moving_joints:
        raise RobotModelError('the URDF has no moving joint')
    for joint in urdf.moving_joints:
        body, pending = [], [joint.child]
        while pending:
            link = pending.pop()
            body.append(link)
            pending.extend(fixed_children.get(link, ()))
        if all(urdf.inertials[link] is None for link in body):
            raise RobotModelError(f'joint {joint.name} moves link {joint.child}, which has no '
                                  '<inertial> (nor has any link fixed to it)')
