"""The payload of the plant's arm: m1 and m2, changed live through one path, and its events.

m1, m2 are live parameters of the plant; `~/apply_mass_change` (std_srvs/Trigger) applies
`mass_change_m1`, `mass_change_m2` now, and the scheduled change at `mass_change_time` goes
through the same path (`Payload.change`: the parameters, atomically). Every change is logged,
appears on /parameter_events and is published on `~/mass_change`
(diagnostic_msgs/DiagnosticArray, stamp = simulation time).
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from .authentication import MASS_EVENT, NodeKey
from .glue import CountedParametersNode, EVENT_QOS, seconds_to_stamp
from ..core.simulation import ArmPlant
from ..interface import MASS_CHANGE, PLANT_NODE


class Payload:
    """Change the arm's masses through the parameters m1, m2; publish and log every change.

    Args:
        node: The plant node, whose parameters m1, m2 are the payload.
        plant: The simulated arm.
        values: The node's parameter values (kept up to date by the node).
        key: The plant's run key: it signs the events.

    """

    def __init__(self, node: CountedParametersNode, plant: ArmPlant,
                 values: Mapping[str, Any], key: NodeKey | None = None) -> None:
        self._node = node
        self._key = key or NodeKey(None)
        self._plant = plant
        self._values = values
        self._source = 'parameter'
        self.publisher = node.create_publisher(DiagnosticArray, MASS_CHANGE.published_as,
                                               EVENT_QOS)
        """`~/mass_change`."""

    def on_apply_mass_change(self, request: Trigger.Request,
                             response: Trigger.Response) -> Trigger.Response:
        """Serve `~/apply_mass_change`: apply mass_change_m1, mass_change_m2 now."""
        result = self.change(self._values['mass_change_m1'],
                             self._values['mass_change_m2'], 'service')
        response.success = result.successful
        response.message = (
            f'm1 = {self._plant.arm.m1:g} kg, m2 = {self._plant.arm.m2:g} kg from sample '
            f'{self._plant.sample} (t = {self._plant.time:.4f} s)' if result.successful
            else result.reason)
        return response

    def change(self, m1: float, m2: float, source: str) -> SetParametersResult:
        """Change the payload (the one path of all changes): parameters, plant, event, log."""
        self._source = source
        try:
            return self._node.set_parameters_atomically(
                [Parameter('m1', value=m1), Parameter('m2', value=m2)])
        finally:
            self._source = 'parameter'

    def changed(self) -> None:
        """Give the arm the m1, m2 just set, publish the event and log it."""
        self._plant.set_masses(self._values['m1'], self._values['m2'])
        self.publish_event(self._source)
        self._node.get_logger().info(
            f'payload changed ({self._source}): m1 = {self._plant.arm.m1:g} kg, '
            f'm2 = {self._plant.arm.m2:g} kg from sample {self._plant.sample} '
            f'(t = {self._plant.time:.4f} s)')

    def publish_event(self, source: str) -> None:
        """Publish the current payload on `~/mass_change`, stamped with simulation time."""
        arm = self._plant.arm
        status = DiagnosticStatus(
            level=DiagnosticStatus.OK, name=f'{PLANT_NODE}/payload',
            message=f'mass change ({source})', hardware_id='dsmc_ros',
            values=[KeyValue(key='m1', value=repr(arm.m1)),
                    KeyValue(key='m2', value=repr(arm.m2)),
                    KeyValue(key='source', value=source),
                    KeyValue(key='sample', value=str(self._plant.sample)),
                    KeyValue(key='sim_time', value=repr(self._plant.time))])
        event = DiagnosticArray(status=[status])
        event.header.stamp = seconds_to_stamp(self._plant.time)
        self._key.sign(MASS_EVENT, event)
        self.publisher.publish(event)
