"""The controller's live parameters: gains, reference and nominal model, checked as used.

Every value is first checked against the parameter table (`check_parameters`), then as the
next sample will use it, so a refused value leaves the old one in force and says why:

- the gains (`law`, `eta_eq`, `eta_sm`, `epsilon`, `lambda`, `torque_limit`): one value for
  every joint or one per joint (another count is refused, `ControllerGains.per_joint`); the
  torque limit not above the plant's while its settings are known (dsmc_ros.nodes.handshake);
- the reference: n values each;
- `nominal_m1` ... `nominal_g`: the closed form's only.

Accepted changes take effect from the next sample and go into the signed parameter record.
Before the controller is configured (it waits for the plant's robot_description, whose robot
gives the joint count) a value is checked against the table only; the configuration checks
them all once the robot has come.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Final

from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter

from .controller_nominal import NOMINAL_NAMES
from .glue import check_parameters, plain_value
from ..core.reference import ReferenceTable
from ..params import controller_gains, nominal_from, reference_from
from ..params.configs import per_joint_tuple
from ..params.trajectory_settings import uses_trajectories

GAIN_NAMES: Final = frozenset({'law', 'eta_eq', 'eta_sm', 'epsilon', 'lambda', 'torque_limit'})
REFERENCE_NAMES: Final = frozenset({'reference_offset', 'reference_amplitude',
                                    'reference_frequency', 'reference_phase'})


class ControllerParameters:
    """The on-set and post-set callbacks of DsmcController (module docstring).

    A mixin of the controller node: it uses the node's table (`_specs`), values (`_values`),
    `joint_count`, `controller`, `nominal`, `handshake`, `parameter_record` and the reference.
    """

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        node: Any = self
        result = check_parameters(node._specs, parameters)
        if not result.successful:
            return result
        proposed = dict(node._values)
        proposed.update({p.name: plain_value(p.value) for p in parameters})
        for parameter in parameters:
            refusal = self._refusal(parameter.name, proposed)
            if refusal:
                return SetParametersResult(successful=False, reason=refusal)
        if not node.configured:
            return result
        try:  # cross-field checks, exactly as the next sample will use them
            controller_gains(proposed).per_joint(node.joint_count)
            reference = None if uses_trajectories(proposed) else reference_from(proposed)
            if reference is not None and reference.joint_count != node.joint_count:
                raise ValueError(f'the reference needs {node.joint_count} values per array '
                                 f'(one per joint), got {reference.joint_count}')
            if node.nominal.source == 'closed_form':
                nominal_from(proposed)
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return result

    def _refusal(self, name: str, proposed: Mapping[str, Any]) -> str | None:
        node: Any = self
        refusal = node.nominal.refusal(name)
        if refusal is None and name in REFERENCE_NAMES and uses_trajectories(node._values):
            refusal = (f'{name}: reference_type is joint_trajectory, the sinusoid is not used '
                       '(send a trajectory to ~/joint_trajectory)')
        if refusal is None and name == 'torque_limit' and node.configured:
            try:
                limits = per_joint_tuple(proposed[name], node.joint_count, name)
            except ValueError as error:
                return str(error)
            refusal = node.handshake.torque_limit_refusal(limits)
        return refusal

    def _after_set_parameters(self, parameters: list[Parameter]) -> None:
        node: Any = self
        names = {p.name for p in parameters}
        node._values.update({p.name: plain_value(p.value) for p in parameters
                             if p.name in node._specs})
        if not node.configured:  # the configuration will take them
            return
        if names & GAIN_NAMES:
            node.controller.gains = controller_gains(node._values)
        if names & REFERENCE_NAMES:
            node.reference = reference_from(node._values)
            node.reference_table = ReferenceTable(node.reference, node.sample_time)
        if names & NOMINAL_NAMES:  # the closed form's (refused for any other nominal model)
            node.controller.set_nominal(nominal_from(node._values))
        if 'state_timeout' in names:
            node.state_timeout = float(node._values['state_timeout'])
        if 'torque_limit' in names:
            node.handshake.publish(node._loop_settings())
        node.parameter_record.changed(
            names, 0 if node._last_sample is None else node._last_sample + 1)
        changed = ', '.join(f'{p.name} = {plain_value(p.value)}' for p in parameters)
        node.get_logger().info(f'parameters changed: {changed} (from the next sample on)')
