"""Where the controller's nominal model of laws (13) and (16) comes from, and when it is there.

Three sources (`nominal_source` of the parameter values):

- `closed_form` (`nominal_model: closed_form`, the default): eq. (29) from `nominal_m1` ...
  `nominal_g`, live parameters;
- `parameter`: `nominal_model: robot_description` with the controller's own
  `robot_description` or `robot_description_file`: the URDF, built with its configuration;
- `topic`: `nominal_model: robot_description` without one: the plant's `robot_description`
  (dsmc_ros.nodes.robot_description). The model is the plant's robot exactly: the params
  loader's `plant_config` of the plant's parameter values in its initial record, the text as
  its URDF (a closed-form plant: eq. (29) of its m1, m2, l1, l2, g), handed to
  `controller_config` as `plant_robot` with its locked joints, as the offline tools hand it the
  plant's robot from the params file. The robot also gives the controller's joints, torque
  limits and lambdas their defaults, so the controller configures itself (its loop and the
  rest of its parameters) only once the text has come: until then it answers nothing.

A URDF nominal model does not take the closed form's `nominal_m1` ... `nominal_g`: setting them
live is refused with the reason.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, Final

from rclpy.node import Node

from .authentication import NodeKey
from .glue import Diagnostics
from .robot_description import COUNTERS as DESCRIPTION_COUNTERS, DescriptionInput, PlantRecord
from ..core.robot_model import load_urdf_model, RobotModel
from ..core.scenario import ControllerConfig
from ..interface import PLANT_NODE
from ..params import plant_config, SPECS

NOMINAL_NAMES: Final = frozenset({'nominal_m1', 'nominal_m2', 'nominal_l1', 'nominal_l2',
                                  'nominal_g'})
"""The closed form's nominal parameters."""

Configure = Callable[..., ControllerConfig]
"""configure(values, plant_robot=None, locked_joints=None) -> ControllerConfig (the loader's
controller_config)."""


def nominal_source(values: Mapping[str, Any]) -> str:
    """Return 'closed_form', 'parameter' or 'topic' for a controller's parameter values."""
    if values.get('nominal_model', 'closed_form') != 'robot_description':
        return 'closed_form'
    if values.get('robot_description') or values.get('robot_description_file'):
        return 'parameter'
    return 'topic'


def plant_robot(text: str, record: PlantRecord | None, gravity: float
                ) -> tuple[RobotModel, dict[str, float]]:
    """Return the plant's robot (before any payload change) and the joints it locks.

    From the plant's parameter values in its record, with `text` as its URDF (the closed form
    when the plant has none of its own); a plant without a record: the text alone, with
    `gravity`.

    Raises:
        ValueError: The text or the record's values make no robot (ConfigError,
            RobotModelError).
    """
    if record is None:
        return load_urdf_model(text, gravity=gravity), {}
    values = {name: value for name, value in record.values.items()
              if name in SPECS[PLANT_NODE]}
    urdf = bool(values.get('robot_description') or values.get('robot_description_file'))
    values.update(robot_description=text if urdf else '', robot_description_file='')
    config = plant_config(values)
    return config.model, dict(config.locked_joints)


class NominalModel:
    """The controller's nominal model: its source, and (topic) its configuration once it came.

    Args:
        node: The controller.
        source: `nominal_source` of its values.
        values: values() -> the values to configure with (its parameter values).
        configure: Its configuration builder (`Configure`).
        key: Its run key.
        diagnostics: Its counters (the robot_description ones are added for `topic`).

    """

    def __init__(self, node: Node, source: str, values: Callable[[], Mapping[str, Any]],
                 configure: Configure, key: NodeKey, diagnostics: Diagnostics) -> None:
        self.source = source
        self._values = values
        self._configure = configure
        self.input: DescriptionInput | None = None
        self.robot: RobotModel | None = None
        """The plant's robot, once taken from its robot_description (topic)."""
        if source == 'topic':
            diagnostics.counts.update(dict.fromkeys(DESCRIPTION_COUNTERS, 0))
            self.input = DescriptionInput(node, values()['plant_name'], key, diagnostics,
                                          self._build)

    def poll(self) -> ControllerConfig | None:
        """Take what robot_description brought; return the configuration if it came just now."""
        return None if self.input is None else self.input.poll()

    def refusal(self, name: str) -> str | None:
        """Return why parameter `name` may not change live (None: it may)."""
        if name in NOMINAL_NAMES and self.source != 'closed_form':
            return (f"{name} is the closed form's (nominal_model: closed_form); the nominal "
                    'model is the robot_description')
        return None

    def _build(self, text: str, record: PlantRecord | None) -> ControllerConfig:
        """Return the configuration with the plant's robot of `text` (ValueError: unusable)."""
        values = self._values()
        robot, locked = plant_robot(text, record, float(values['nominal_g']))
        config = self._configure(values, plant_robot=robot, locked_joints=locked)
        self.robot = robot
        return config
