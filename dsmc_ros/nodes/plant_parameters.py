"""The plant's live parameters: what may change while it runs, and what a change does.

Every value is first checked against the parameter table (`check_parameters`); then, for this
plant:

- `torque_limit`: one value for every joint or one per joint (another count is refused); not
  below the controller's limits while its settings are known (dsmc_ros.nodes.handshake). From
  the next command on it saturates each joint's effort, and the new settings are published.
- `m1`, `m2`: the paper's arm's masses, changed together through one path
  (dsmc_ros.nodes.payload); on a URDF robot they are refused, as are `mass_change_m1`,
  `mass_change_m2`.
- The payload change (`mass_change_m1`, `mass_change_m2`, `mass_change_links`,
  `mass_change_link_masses`, `payload_frame`, `payload_mass`, `payload_offset`): the
  configured change they make is built as the params loader builds it and tried on the model
  in force before it is accepted; the schedule and the service apply it from then on.
- Every accepted change goes into the signed parameter record from the current sample on.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter

from .glue import check_parameters, plain_value
from .payload import configured_change
from ..core.robot_model import MassChange
from ..params.configs import per_joint_tuple

MASS_CHANGE_PARAMETERS = ('mass_change_m1', 'mass_change_m2', 'mass_change_links',
                          'mass_change_link_masses', 'payload_frame', 'payload_mass',
                          'payload_offset')
"""The live parameters of the configured payload change."""


class PlantParameters:
    """The on-set and post-set callbacks of DsmcPlant (its live parameters, module docstring).

    A mixin of the plant node: it uses the node's table (`_specs`), values (`_values`),
    `joint_count`, `torque_limits`, `payload`, `handshake`, `parameter_record`, `plant` and
    `_configure`.
    """

    _proposed_change: MassChange | None = None

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        result = check_parameters(self._specs, parameters)  # type: ignore[attr-defined]
        if not result.successful:
            return result
        proposed = dict(self._values)  # type: ignore[attr-defined]
        proposed.update({p.name: plain_value(p.value) for p in parameters})
        for parameter in parameters:
            refusal = self._refusal(parameter.name, proposed)
            if refusal:
                return SetParametersResult(successful=False, reason=refusal)
        return result

    def _refusal(self, name: str, proposed: Mapping[str, Any]) -> str | None:
        """Return why `name` may not take its proposed value on this plant (None: it may)."""
        node: Any = self
        refusal = node.payload.refusal(name)
        if refusal is None and name == 'torque_limit':
            try:
                limits = per_joint_tuple(proposed[name], node.joint_count, name)
            except ValueError as error:
                return str(error)
            refusal = node.handshake.torque_limit_refusal(limits)
        elif refusal is None and name in MASS_CHANGE_PARAMETERS:
            try:  # the change it makes, checked as the schedule will apply it
                change = configured_change(node._configure(proposed), node.plant.model)
                node.payload.check(change)
            except ValueError as error:
                return str(error)
            self._proposed_change = change
        return refusal

    def _after_set_parameters(self, parameters: list[Parameter]) -> None:
        node: Any = self
        node._values.update({p.name: plain_value(p.value) for p in parameters
                             if p.name in node._specs})
        names = {p.name for p in parameters}
        node.parameter_record.changed(names, node.plant.sample)
        if names & {'m1', 'm2'}:
            node.payload.changed()
        if names & set(MASS_CHANGE_PARAMETERS) and self._proposed_change is not None:
            node.mass_change = self._proposed_change
        if 'torque_limit' in names:
            node.torque_limits = per_joint_tuple(node._values['torque_limit'],
                                                 node.joint_count, 'torque_limit')
            node.handshake.publish(node._loop_settings())
