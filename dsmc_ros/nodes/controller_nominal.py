"""Where the controller's nominal model of laws (13) and (16) comes from, and when it is there.

Three sources (`nominal_source` of the parameter values):

- `closed_form` (`nominal_model: closed_form`, the default): eq. (29) from `nominal_m1` ...
  `nominal_g`, live parameters;
- `parameter`: `nominal_model: robot_description` with the controller's own
  `robot_description` or `robot_description_file`: the URDF, built with its configuration;
- `topic`: `nominal_model: robot_description` without one: the plant's `robot_description`
  (dsmc_ros.nodes.robot_description). The model is the plant's robot exactly (the joints it
  locks and its gravity from its parameter record), handed to the configuration as
  `plant_robot`, as the offline tools hand it the plant's robot from the params file; its
  joints must be the controller's `joints`, in that order. Until it has come the nominal model
  is `PendingModel`: law (28) runs, laws (13) and (16) answer nothing, and switching to them is
  refused.

A URDF nominal model does not take the closed form's `nominal_m1` ... `nominal_g`: setting them
live is refused with the reason.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any, Final

from rclpy.node import Node

from .authentication import NodeKey
from .glue import Diagnostics
from .robot_description import (
    COUNTERS as DESCRIPTION_COUNTERS, DescriptionInput, PendingModel, PlantRecord)
from ..core.laws import Law
from ..core.robot_model import as_robot_model, load_urdf_model, RobotModel
from ..core.scenario import ControllerConfig

NOMINAL_NAMES: Final = frozenset({'nominal_m1', 'nominal_m2', 'nominal_l1', 'nominal_l2',
                                  'nominal_g'})
"""The closed form's nominal parameters."""
MODEL_LAWS: Final = frozenset({Law.COMPUTED_TORQUE.value, Law.DSMC.value})
"""The laws that need the nominal model: (13) and (16)."""

Configure = Callable[..., ControllerConfig]
"""configure(values, plant_robot=None) -> ControllerConfig (the loader's controller_config)."""


def nominal_source(values: Mapping[str, Any]) -> str:
    """Return 'closed_form', 'parameter' or 'topic' for a controller's parameter values."""
    if values.get('nominal_model', 'closed_form') != 'robot_description':
        return 'closed_form'
    if values.get('robot_description') or values.get('robot_description_file'):
        return 'parameter'
    return 'topic'


class NominalModel:
    """The controller's nominal model: its source, and (topic) the model once it has come.

    Args:
        node: The controller.
        source: `nominal_source` of its values.
        joints: Its joints, in the order of its math.
        values: Its parameter values (kept up to date by the node).
        configure: Its configuration builder (`Configure`).
        key: Its run key.
        diagnostics: Its counters (the robot_description ones are added for `topic`).

    """

    def __init__(self, node: Node, source: str, joints: Sequence[str],
                 values: Mapping[str, Any], configure: Configure, key: NodeKey,
                 diagnostics: Diagnostics) -> None:
        self.source = source
        self._joints = tuple(joints)
        self._values = values
        self._configure = configure
        self.input: DescriptionInput | None = None
        if source == 'topic':
            diagnostics.counts.update(dict.fromkeys(DESCRIPTION_COUNTERS, 0))
            self.input = DescriptionInput(node, values['plant_name'], key, diagnostics,
                                          self._build)

    @property
    def pending(self) -> PendingModel | None:
        """The placeholder to configure with before the plant's model has come (topic only)."""
        return PendingModel(self._joints) if self.source == 'topic' else None

    @property
    def ready(self) -> bool:
        """True once laws (13) and (16) have their model."""
        return self.input is None or self.input.model is not None

    def poll(self) -> Any:
        """Take what robot_description brought; return a model taken just now, else None."""
        return None if self.input is None else self.input.poll()

    def refusal(self, name: str, proposed: Mapping[str, Any]) -> str | None:
        """Return why parameter `name` may not take its proposed value (None: it may)."""
        if name in NOMINAL_NAMES and self.source != 'closed_form':
            return (f"{name} is the closed form's (nominal_model: closed_form); the nominal "
                    'model is the robot_description')
        if name == 'law' and proposed[name] in MODEL_LAWS and not self.ready:
            return (f'law {proposed[name]} needs the nominal model, and the plant'
                    "'s robot_description has not come yet (model_free_dsmc needs none)")
        return None

    def _build(self, text: str, record: PlantRecord | None) -> Any:
        """Return the nominal model for the plant's text (ValueError: not usable)."""
        locked = dict(record.locked_joints) if record is not None else {}
        gravity = (record.gravity if record is not None and record.gravity is not None
                   else float(self._values['nominal_g']))
        robot = load_urdf_model(text, locked_joints=locked, gravity=gravity)
        _same_joints(robot, self._joints, "the plant's robot_description")
        nominal = self._configure(self._values, plant_robot=robot).nominal
        _same_joints(as_robot_model(nominal), self._joints, 'its nominal model')
        return nominal


def _same_joints(model: RobotModel, joints: tuple[str, ...], what: str) -> None:
    if model.joint_names != joints:
        raise ValueError(f'{what} has the joints {", ".join(model.joint_names)}, the '
                         f'controller {", ".join(joints)}: they must be the same, in that order')
