"""The robot model interface: what the plant, the paper's laws and the batch loop need of an arm.

The paper writes the arm as eq. (1), M(q) ddq + V(q, dq) dq + G(q) = tau, for n joints. A
`RobotModel` is one such arm with fixed parameters:

- `joint_names`, `joint_count`: the joints (n), in the model's order (a URDF's order of its
  moving joints); states, torques and gains are vectors in that order.
- `mass_matrix` M(q), `bias_forces` n(q, dq) = V(q, dq) dq + G(q), `forward_dynamics`
  ddq = M^-1 (tau - n), `inverse_dynamics` tau = M ddq + n, `mechanical_energy`.
- `effort_limits`, `position_limits`: from the URDF's <limit> (inf where there is none).
- `with_mass_change`: a new model with other link masses or a payload; the model it is called
  on is never changed, so a running loop never sees a half-changed arm.
- `make_plant_step`: the plant's one-sample step, classical RK4 with the torque held (zero-order
  hold), `substeps` RK4 steps per sample. `make_inverse_dynamics`: M ddq + n on Python floats,
  the controller's hot-path form of u_eq in eq. (14) (u_eq = M_hat a + n_hat is one inverse
  dynamics call).
- `stack` (class method): N models of one structure as one `BatchDynamics`, every quantity an
  array over the scenarios, shape (n, N), for the batch simulator.

Both hot-path callables take and return flat Python floats, so a two-joint step is
step(q1, q2, dq1, dq2, tau1, tau2) -> (q1, q2, dq1, dq2), as the paper's loop has always called
it, and an n-joint one step(*q, *dq, *tau) -> (*q, *dq).

Two implementations: `two_link_arm.TwoLinkArm`, the closed form of eq. (29) (the paper's arm,
the fast default), and `pinocchio_model.PinocchioModel`, any fixed-base arm from its URDF
(`load_urdf_model`; pinocchio is imported only then). docs/robot-models.md has the details.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
import json
import math
import os
from typing import Protocol, runtime_checkable, TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from .two_link_arm import ArmParameters

FloatArray = NDArray[np.float64]

PlantStep = Callable[..., tuple[float, ...]]
"""step(q_1..q_n, dq_1..dq_n, tau_1..tau_n) -> (q_1..q_n, dq_1..dq_n) one sample later."""

InverseDynamics = Callable[..., tuple[float, ...]]
"""inverse(q_1..q_n, dq_1..dq_n, ddq_1..ddq_n) -> (tau_1..tau_n) [N m], on Python floats."""


class RobotModelError(ValueError):
    """A robot model or a change of it was refused; the message is one line naming the cause."""


def _finite(value: float, what: str) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise RobotModelError(f'{what} must be finite, got {value!r}')
    return value


def _point(values: Sequence[float], what: str) -> tuple[float, float, float]:
    point = tuple(_finite(v, what) for v in values)
    if len(point) != 3:
        raise RobotModelError(f'{what} needs 3 coordinates (x, y, z), got {len(point)}')
    return point  # type: ignore[return-value]


@dataclass(frozen=True)
class LinkMass:
    """A new mass and/or centre of mass of one link (its <inertial>).

    Attributes:
        link: The link's name.
        mass: New mass [kg], >= 0 (None: keep it). The rotational inertia about the centre of
            mass scales with it (a link of the same shape, uniformly heavier).
        center_of_mass: New centre of mass in the link's frame [m] (None: keep it); the
            rotational inertia about the centre of mass is kept.

    """

    link: str
    mass: float | None = None
    center_of_mass: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if self.mass is not None:
            mass = _finite(self.mass, f'the mass of link {self.link!r}')
            if mass < 0.0:
                raise RobotModelError(f'the mass of link {self.link!r} must be >= 0, got {mass!r}')
            object.__setattr__(self, 'mass', mass)
        if self.center_of_mass is not None:
            object.__setattr__(self, 'center_of_mass', _point(
                self.center_of_mass, f'the centre of mass of link {self.link!r}'))


@dataclass(frozen=True)
class PointPayload:
    """A point mass fixed to a link or frame, e.g. a part picked up at the tool.

    Attributes:
        frame: A link or frame name (for a URDF: any link, fixed ones such as tool0 too).
        mass: Mass [kg], > 0.
        offset: Position in that frame [m].

    """

    frame: str
    mass: float
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        mass = _finite(self.mass, f'the payload mass at {self.frame!r}')
        if mass <= 0.0:
            raise RobotModelError(f'the payload mass at {self.frame!r} must be > 0, got {mass!r}')
        object.__setattr__(self, 'mass', mass)
        object.__setattr__(self, 'offset', _point(self.offset, f'the payload offset at '
                                                  f'{self.frame!r}'))


@dataclass(frozen=True)
class MassChange:
    """A change of an arm's masses: new link masses and added point payloads, applied at once.

    Attributes:
        links: New masses / centres of mass of named links (each link at most once).
        payloads: Point masses added at named links or frames.

    """

    links: tuple[LinkMass, ...] = ()
    payloads: tuple[PointPayload, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, 'links', tuple(self.links))
        object.__setattr__(self, 'payloads', tuple(self.payloads))
        names = [change.link for change in self.links]
        twice = sorted({name for name in names if names.count(name) > 1})
        if twice:
            raise RobotModelError(f'link {twice[0]!r} is changed twice in one mass change')

    @property
    def empty(self) -> bool:
        """True for a change that changes nothing."""
        return not self.links and not self.payloads

    def to_values(self) -> dict[str, str]:
        """Return the change as the values `links` and `payload` of a mass_change event (JSON).

        links: [{"link": name, "mass": kg or null, "center_of_mass": [x, y, z] or null}, ...];
        payload: [{"frame": name, "mass": kg, "offset": [x, y, z]}, ...]. `from_values` reads
        them back to an equal change (floats as JSON writes them: repr, exact).
        """
        links = [{'link': c.link, 'mass': c.mass,
                  'center_of_mass': None if c.center_of_mass is None else list(c.center_of_mass)}
                 for c in self.links]
        payloads = [{'frame': p.frame, 'mass': p.mass, 'offset': list(p.offset)}
                    for p in self.payloads]
        return {'links': json.dumps(links), 'payload': json.dumps(payloads)}

    @classmethod
    def from_values(cls, values: Mapping[str, str]) -> MassChange:
        """Read `to_values` back (missing values: nothing changed there).

        Raises:
            RobotModelError: The values are not such JSON, or not a valid change.
        """
        try:
            links = json.loads(values.get('links', '[]'))
            payloads = json.loads(values.get('payload', '[]'))
            return cls(
                links=tuple(LinkMass(str(item['link']), item.get('mass'),
                                     item.get('center_of_mass')) for item in links),
                payloads=tuple(PointPayload(str(item['frame']), item['mass'],
                                            item.get('offset', (0.0, 0.0, 0.0)))
                               for item in payloads))
        except (TypeError, ValueError, KeyError, AttributeError) as error:
            if isinstance(error, RobotModelError):
                raise
            raise RobotModelError(f'not a mass change: {error}') from None

    def describe(self) -> str:
        """Return the change as one line, e.g. 'link2 = 1.25 kg, 2 kg at tool0'."""
        parts = []
        for change in self.links:
            values = []
            if change.mass is not None:
                values.append(f'{change.mass:g} kg')
            if change.center_of_mass is not None:
                values.append('centre of mass ({:g}, {:g}, {:g}) m'.format(
                    *change.center_of_mass))
            parts.append(f'{change.link} = {", ".join(values) or "unchanged"}')
        for payload in self.payloads:
            offset = '' if payload.offset == (0.0, 0.0, 0.0) else ' + ({:g}, {:g}, {:g}) m'.format(
                *payload.offset)
            parts.append(f'{payload.mass:g} kg at {payload.frame}{offset}')
        return ', '.join(parts) or 'no change'


@runtime_checkable
class RobotModel(Protocol):
    """One arm with fixed parameters (module docstring). Vectors are in `joint_names` order."""

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The moving joints, in the model's order."""
        ...

    @property
    def joint_count(self) -> int:
        """n, the number of joints (degrees of freedom)."""
        ...

    @property
    def effort_limits(self) -> tuple[float, ...]:
        """Per-joint effort limit [N m or N], math.inf where none is given."""
        ...

    @property
    def position_limits(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(lower, upper) per joint [rad or m], -inf / inf where there is none."""
        ...

    def mass_matrix(self, q: ArrayLike) -> FloatArray:
        """M(q) of eq. (1), shape (n, n), symmetric positive definite."""
        ...

    def bias_forces(self, q: ArrayLike, dq: ArrayLike) -> FloatArray:
        """n(q, dq) = V(q, dq) dq + G(q) of eq. (1), shape (n,)."""
        ...

    def forward_dynamics(self, q: ArrayLike, dq: ArrayLike, tau: ArrayLike) -> FloatArray:
        """Ddq = M(q)^-1 (tau - n(q, dq)), shape (n,)."""
        ...

    def inverse_dynamics(self, q: ArrayLike, dq: ArrayLike, ddq: ArrayLike) -> FloatArray:
        """Tau = M(q) ddq + n(q, dq), shape (n,)."""
        ...

    def mechanical_energy(self, q: ArrayLike, dq: ArrayLike) -> float:
        """Kinetic plus potential energy [J] (potential from a fixed reference height)."""
        ...

    def with_mass_change(self, change: MassChange) -> RobotModel:
        """Return a new model with the change applied (raises RobotModelError, unchanged)."""
        ...

    def make_plant_step(self, sample_time: float, substeps: int = 1) -> PlantStep:
        """Return the one-sample RK4 zero-order-hold step (`PlantStep`)."""
        ...

    def make_inverse_dynamics(self) -> InverseDynamics:
        """Return M ddq + n on flat Python floats (`InverseDynamics`)."""
        ...

    @classmethod
    def stack(cls, models: Sequence[RobotModel]) -> BatchDynamics:
        """Return N models of this class and one structure as one `BatchDynamics`."""
        ...


class BatchPlantStep(Protocol):
    """The plant step over N scenarios, in place: state (2n, N), torque (n, N)."""

    def __call__(self, state: FloatArray, torque: FloatArray) -> None:
        """Advance state (rows q_1..q_n, dq_1..dq_n) by one sample with the torque held."""
        ...

    def set_dynamics(self, dynamics: BatchDynamics) -> None:
        """Use other models per scenario from the next call on (a payload change)."""
        ...


@runtime_checkable
class BatchDynamics(Protocol):
    """N models of one structure (one per scenario); every array has shape (n, N)."""

    @property
    def joint_count(self) -> int:
        """n, the joints of each model."""
        ...

    @property
    def count(self) -> int:
        """N, the number of scenarios."""
        ...

    def inverse_dynamics(self, q: FloatArray, dq: FloatArray, ddq: FloatArray) -> FloatArray:
        """Tau = M(q) ddq + n(q, dq) per scenario, shape (n, N)."""
        ...

    def forward_dynamics(self, q: FloatArray, dq: FloatArray, tau: FloatArray) -> FloatArray:
        """Ddq = M(q)^-1 (tau - n(q, dq)) per scenario, shape (n, N)."""
        ...

    def where(self, mask: NDArray[np.bool_], other: BatchDynamics) -> BatchDynamics:
        """Return the models of `other` where mask (shape (N,)) is true, these elsewhere."""
        ...

    def make_plant_step(self, sample_time: float, substeps: int = 1) -> BatchPlantStep:
        """Return the in-place batch plant step (RK4, torque held) over these models."""
        ...


def stack_models(models: Sequence[RobotModel]) -> BatchDynamics:
    """Return N models as one `BatchDynamics` (all of one class, one structure)."""
    if not models:
        raise RobotModelError('a batch needs at least one model')
    kinds = {type(model) for model in models}
    if len(kinds) != 1:
        raise RobotModelError('a batch needs models of one kind, got '
                              + ', '.join(sorted(kind.__name__ for kind in kinds)))
    return type(models[0]).stack(models)


def closed_form_model(params: ArmParameters,
                      joint_names: Sequence[str] = ('joint1', 'joint2')) -> RobotModel:
    """Return the paper's arm as the closed form of eq. (29) (`two_link_arm.TwoLinkArm`)."""
    from .two_link_arm import TwoLinkArm
    return TwoLinkArm(params, tuple(joint_names))


def as_robot_model(model: RobotModel | ArmParameters,
                   joint_names: Sequence[str] = ('joint1', 'joint2')) -> RobotModel:
    """Return `model` itself, or the closed form for ArmParameters (named `joint_names`)."""
    from .two_link_arm import ArmParameters
    if isinstance(model, ArmParameters):
        return closed_form_model(model, joint_names)
    return model


def load_urdf_model(urdf: str | os.PathLike[str], locked_joints: Mapping[str, float] | None = None,
                    gravity: float = 9.81) -> RobotModel:
    """Build a robot model from a URDF, with pinocchio (imported here, not before).

    Args:
        urdf: A path to a URDF file, or the URDF text itself (a string starting with '<').
        locked_joints: Joints to hold still at a position [rad or m] (pinocchio's
            buildReducedModel), e.g. a gripper's fingers; they leave the model's joints.
        gravity: Gravitational acceleration along -z [m/s^2], >= 0.

    Raises:
        RobotModelError: One line naming the file, joint or link: an unreadable file,
            malformed or empty URDF text, a floating base, a mimic joint, a moving link without
            <inertial>, a NaN or negative mass, an inertia that is not positive semidefinite,
            an unknown locked joint, a singular mass matrix.

    """
    text = _urdf_text(urdf)
    try:
        from .pinocchio_model import PinocchioModel
    except ImportError as error:
        raise RobotModelError(f'a URDF arm needs pinocchio, which cannot be imported ({error}): '
                              'pip install pin==4.1.0 (requirements.txt)') from None
    return PinocchioModel.from_urdf(text, locked_joints or {}, gravity)


def _urdf_text(urdf: str | os.PathLike[str]) -> str:
    if isinstance(urdf, str) and urdf.lstrip().startswith('<'):
        return urdf
    if isinstance(urdf, str) and not urdf.strip():
        raise RobotModelError('the URDF is empty')
    try:
        with open(urdf, encoding='utf-8') as stream:
            return stream.read()
    except (OSError, UnicodeDecodeError) as error:
        raise RobotModelError(f'{os.fspath(urdf)}: cannot read the URDF: '
                              f'{getattr(error, "strerror", None) or error}') from None
