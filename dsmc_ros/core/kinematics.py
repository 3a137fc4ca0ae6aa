"""Forward kinematics from the robot model: where each link is at q, for pictures and viewers.

`Kinematics.of(model)` gives, for the same model that the plant and the laws use:

- `link_frames(q)`: each URDF link's placement in the root link's frame, a 4x4 matrix;
- the URDF's tree (`parents`: child link -> parent link, one per joint), which joints move,
  the `tool` frame (the deepest leaf link: tool0 of the UR5, tool of the paper's arm);
- `transforms(q)` and `static_transforms()`: parent -> child placements as tf carries them
  (moving joints on /tf, fixed and locked ones on /tf_static, as robot_state_publisher does);
- `description`: the URDF text for /robot_description, with stick-figure <visual>s added to
  a URDF that has none (`add_stick_visuals`), so that RViz and Foxglove draw the arm.

Two sources, as for the dynamics:

- the paper's arm in closed form (`two_link_arm.TwoLinkArm`): `paper_arm_frames`, the planar
  link ends as eq. (29) measures the angles (from the downward vertical, q2 relative to link 1;
  docs/paper-decisions.md), in the frames of config/robots/paper_arm.urdf: both joints turn
  about +y, the arm hangs along -z at q = 0, so link 1 ends at l1 (-sin q1, 0, -cos q1) and
  the tool at that plus l2 (-sin(q1 + q2), 0, -cos(q1 + q2)). Its URDF text is
  `paper_arm_urdf` (the shipped file's structure for any ArmParameters).
- a URDF arm under pinocchio (`pinocchio_model.PinocchioModel.link_frames`:
  `framesForwardKinematics`).

No pinocchio is imported here: the paper's path stays free of it.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
import math
import xml.etree.ElementTree as ElementTree

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .robot_model import RobotModel, RobotModelError
from .two_link_arm import ArmParameters, TwoLinkArm
from .urdf import read_urdf, Urdf

Matrix = NDArray[np.float64]
"""A 4x4 homogeneous transform."""
Transform = tuple[str, str, Matrix]
"""(parent frame, child frame, the child's placement in the parent's frame), as tf has it."""

STICK_RADIUS = 0.02
"""Radius of the stick-figure cylinders [m] (`add_stick_visuals`), scaled by the arm's size."""


def _rotation_y(angle: float) -> Matrix:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _placement(rotation: Matrix, position: Sequence[float]) -> Matrix:
    matrix = np.eye(4)
    matrix[:3, :3] = rotation
    matrix[:3, 3] = position
    return matrix


def relative_placement(parent: Matrix, child: Matrix) -> Matrix:
    """Return the child's placement in the parent's frame: inverse(parent) child (rigid)."""
    rotation = parent[:3, :3].T
    return _placement(rotation @ child[:3, :3], rotation @ (child[:3, 3] - parent[:3, 3]))


def paper_arm_frames(params: ArmParameters, q: ArrayLike) -> dict[str, Matrix]:
    """Return base_link, link1, link2 and tool of the paper's arm at q (module docstring)."""
    q1, q2 = (float(v) for v in np.asarray(q, dtype=np.float64).reshape(2))
    absolute = q1 + q2  # link 2's angle from the downward vertical
    elbow = (-params.l1 * math.sin(q1), 0.0, -params.l1 * math.cos(q1))
    tool = (elbow[0] - params.l2 * math.sin(absolute), 0.0,
            elbow[2] - params.l2 * math.cos(absolute))
    distal = _rotation_y(absolute)
    return {'base_link': np.eye(4), 'link1': _placement(_rotation_y(q1), (0.0, 0.0, 0.0)),
            'link2': _placement(distal, elbow), 'tool': _placement(distal, tool)}


def paper_arm_urdf(params: ArmParameters, joint_names: Sequence[str] = ('joint1', 'joint2'),
                   name: str = 'paper_arm') -> str:
    """Return the paper's arm as URDF text: config/robots/paper_arm.urdf for any parameters.

    Point masses m1, m2 at the ends of massless links l1, l2, both joints continuous about y
    (no effort limits: the closed form has none). No <visual>s (`add_stick_visuals` adds them).
    """
    first, second = joint_names
    point = '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>'
    return f"""<?xml version="1.0"?>
<robot name="{name}">
  <link name="base_link"/>
  <joint name="{first}" type="continuous">
    <parent link="base_link"/><child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
  </joint>
  <link name="link1">
    <inertial><origin xyz="0 0 {-params.l1!r}"/><mass value="{params.m1!r}"/>{point}</inertial>
  </link>
  <joint name="{second}" type="continuous">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0 0 {-params.l1!r}" rpy="0 0 0"/><axis xyz="0 1 0"/>
  </joint>
  <link name="link2">
    <inertial><origin xyz="0 0 {-params.l2!r}"/><mass value="{params.m2!r}"/>{point}</inertial>
  </link>
  <joint name="tool_joint" type="fixed">
    <parent link="link2"/><child link="tool"/><origin xyz="0 0 {-params.l2!r}" rpy="0 0 0"/>
  </joint>
  <link name="tool"/>
</robot>
"""


def _cylinder_between(length: float, direction: Matrix, radius: float) -> ElementTree.Element:
    """Return a <visual> cylinder from a link's origin along `direction` (unit) for `length`."""
    pitch = math.acos(max(-1.0, min(1.0, float(direction[2]))))
    yaw = math.atan2(float(direction[1]), float(direction[0]))
    centre = direction * length / 2.0
    visual = ElementTree.Element('visual')
    ElementTree.SubElement(visual, 'origin', xyz=' '.join(f'{v!r}' for v in centre.tolist()),
                           rpy=f'0 {pitch!r} {yaw!r}')
    geometry = ElementTree.SubElement(visual, 'geometry')
    ElementTree.SubElement(geometry, 'cylinder', radius=f'{radius!r}', length=f'{length!r}')
    ElementTree.SubElement(visual, 'material', name='dsmc_link')
    return visual


def _sphere_at(position: Sequence[float], radius: float, material: str) -> ElementTree.Element:
    visual = ElementTree.Element('visual')
    ElementTree.SubElement(visual, 'origin', xyz=' '.join(f'{float(v)!r}' for v in position))
    geometry = ElementTree.SubElement(visual, 'geometry')
    ElementTree.SubElement(geometry, 'sphere', radius=f'{radius!r}')
    ElementTree.SubElement(visual, 'material', name=material)
    return visual


def add_stick_visuals(urdf: Urdf) -> str:
    """Return the URDF text with a stick figure for each link that has no <visual>.

    A link gets a cylinder from its origin to each child joint's origin, a sphere at each
    joint, and a larger sphere at its centre of mass when it has mass (the paper's point
    masses). A URDF in which any link has a <visual> is returned as it is. Decision: viewers
    draw only <visual> geometry, and the shipped URDFs have none (no meshes to ship), so the
    /robot_description written for viewers carries these primitives; the dynamics are the
    URDF's, untouched (pinocchio ignores <visual>).
    """
    parser = ElementTree.XMLParser(target=ElementTree.TreeBuilder(insert_comments=True))
    root = ElementTree.fromstring(urdf.text, parser=parser)
    if root.find('link/visual') is not None:
        return urdf.text
    reach = max([math.dist((0.0, 0.0, 0.0), joint.origin) for joint in urdf.joints] + [0.1])
    radius = STICK_RADIUS * min(1.0, max(0.25, reach / 0.5))
    children: dict[str, list[tuple[float, float, float]]] = {}
    for joint in urdf.joints:
        children.setdefault(joint.parent, []).append(joint.origin)
    for material, rgba in (('dsmc_link', '0.55 0.6 0.7 1'), ('dsmc_joint', '0.2 0.2 0.25 1'),
                           ('dsmc_mass', '0.85 0.45 0.1 1')):
        element = ElementTree.Element('material', name=material)
        ElementTree.SubElement(element, 'color', rgba=rgba)
        root.insert(0, element)
    for link in root.findall('link'):
        name = link.get('name', '')
        link.append(_sphere_at((0.0, 0.0, 0.0), 1.3 * radius, 'dsmc_joint'))
        for offset in children.get(name, ()):
            length = math.dist((0.0, 0.0, 0.0), offset)
            if length > 1e-9:
                link.append(_cylinder_between(length, np.array(offset) / length, radius))
        inertial = urdf.inertials.get(name)
        if inertial is not None and inertial.mass > 0.0:
            size = 2.5 * radius * min(2.0, max(0.5, inertial.mass ** (1.0 / 3.0)))
            link.append(_sphere_at(inertial.center_of_mass, size, 'dsmc_mass'))
    return '<?xml version="1.0"?>\n' + ElementTree.tostring(root, encoding='unicode') + '\n'


@dataclass(frozen=True)
class Kinematics:
    """Forward kinematics of one robot model (module docstring); build it with `of`.

    Attributes:
        urdf: The checked URDF of the arm (for the closed form: `paper_arm_urdf`).
        joint_names: The model's joints (the order of q).
        link_frames: link_frames(q) -> {link: 4x4 placement in the root link's frame}.
        tool: The tool frame: the deepest leaf link of the tree.

    """

    urdf: Urdf
    joint_names: tuple[str, ...]
    link_frames: Callable[[ArrayLike], dict[str, Matrix]]
    tool: str

    @classmethod
    def of(cls, model: RobotModel, tool: str | None = None) -> Kinematics:
        """Return the kinematics of a model: the closed form's, or a URDF model's.

        Raises:
            RobotModelError: The model has no forward kinematics, or `tool` is no link.
        """
        if isinstance(model, TwoLinkArm):
            params = model.params
            urdf = read_urdf(paper_arm_urdf(params, model.joint_names))

            def frames(q: ArrayLike) -> dict[str, Matrix]:
                return paper_arm_frames(params, q)
        else:
            urdf = getattr(model, 'urdf', None)
            frames = getattr(model, 'link_frames', None)
            if not isinstance(urdf, Urdf) or frames is None:
                raise RobotModelError(f'{type(model).__name__} has no forward kinematics '
                                      '(link_frames and a URDF)')
        leaf = tool or _deepest_leaf(urdf)
        if leaf not in urdf.inertials:
            raise RobotModelError(f'tool frame {leaf!r}: the URDF has no link of that name')
        return cls(urdf, tuple(model.joint_names), frames, leaf)

    @property
    def root(self) -> str:
        """The root link (the fixed base)."""
        children = {joint.child for joint in self.urdf.joints}
        return next(link for link in self.urdf.inertials if link not in children)

    @property
    def parents(self) -> dict[str, str]:
        """Child link -> parent link, one entry per URDF joint."""
        return {joint.child: joint.parent for joint in self.urdf.joints}

    @property
    def moving_links(self) -> frozenset[str]:
        """The child links of the model's joints (not of fixed or locked ones)."""
        moving = set(self.joint_names)
        return frozenset(joint.child for joint in self.urdf.joints if joint.name in moving)

    @property
    def description(self) -> str:
        """Return the URDF text that /robot_description carries: stick visuals added if none."""
        return add_stick_visuals(self.urdf)

    def _relative(self, frames: Mapping[str, Matrix], moving: bool) -> list[Transform]:
        links = self.moving_links
        joints = [joint for joint in self.urdf.joints if (joint.child in links) == moving]
        if not joints:
            return []
        # all at once (the recorder computes them live): inverse(parent) child of each joint
        parents = np.array([frames[joint.parent] for joint in joints])
        children = np.array([frames[joint.child] for joint in joints])
        turned = parents[:, :3, :3].transpose(0, 2, 1)
        relative = np.zeros_like(children)
        relative[:, :3, :3] = turned @ children[:, :3, :3]
        relative[:, :3, 3] = (turned @ (children[:, :3, 3] - parents[:, :3, 3])[:, :, None])[
            :, :, 0]
        relative[:, 3, 3] = 1.0
        return [(joint.parent, joint.child, relative[index])
                for index, joint in enumerate(joints)]

    def transforms(self, q: ArrayLike) -> list[Transform]:
        """Return the moving joints' parent -> child placements at q (what /tf carries)."""
        return self._relative(self.link_frames(q), moving=True)

    def static_transforms(self) -> list[Transform]:
        """Return the fixed (and locked) joints' placements (what /tf_static carries)."""
        return self._relative(self.link_frames(np.zeros(len(self.joint_names))), moving=False)

    def tool_pose(self, q: ArrayLike) -> Matrix:
        """Return the tool frame's placement in the root link's frame at q."""
        return self.link_frames(q)[self.tool]

    def points(self, q: ArrayLike) -> dict[str, Matrix]:
        """Return each link origin's position at q, shape (3,), for stick figures."""
        return {link: frame[:3, 3] for link, frame in self.link_frames(q).items()}


def _deepest_leaf(urdf: Urdf) -> str:
    """Return the leaf link farthest (in joints) from the root; the last in file order on ties."""
    parents = {joint.child: joint.parent for joint in urdf.joints}
    have_children = set(parents.values())
    best, best_depth = '', -1
    for link in urdf.inertials:
        if link in have_children:
            continue
        depth, node = 0, link
        while node in parents:
            node, depth = parents[node], depth + 1
        if depth >= best_depth:
            best, best_depth = link, depth
    return best
