"""The payload of the plant's arm: its one configured mass change, applied through one path.

The configured change (the plant configuration's `MassChange`, dsmc_ros.core.robot_model;
`configured_change`) is applied at `mass_change_time` and by `~/apply_mass_change`
(std_srvs/Trigger) to the model in force, as `ArmPlant.change_mass` and `dsmc_sim` apply it:
new link masses are set, a payload is added (each time the change is applied: calling the
service twice adds a point payload twice). The new model is built whole
(`RobotModel.with_mass_change`) and swapped in with its step at a sample boundary, so the loop
never sees a half-changed arm; a change the model refuses leaves it as it is.

- The paper's arm (closed form): the masses are the live parameters m1, m2, and every change
  goes through them (`Payload.change`: both at once, validated like any parameter, seen on
  /parameter_events). Its configured change follows the live `mass_change_m1`,
  `mass_change_m2` (the plant builds it again when they change).
- Any other robot: the change swaps the model directly; m1, m2, mass_change_m1 and
  mass_change_m2 are the paper's arm's and are refused there.

Every change is logged and published on `~/mass_change` (diagnostic_msgs/DiagnosticArray,
stamp = simulation time), values: `m1`, `m2` [kg] for the paper's arm, and for any robot
`links` and `payload`, the change this event applied (`MassChange.to_values`: JSON lists of
{"link", "mass", "center_of_mass"} and {"frame", "mass", "offset"}; the analysis replays them
in order), then `source` (initial, scheduled, service, parameter), `sample`, `sim_time`.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, Final

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from .authentication import MASS_EVENT, NodeKey
from .glue import CountedParametersNode, EVENT_QOS, seconds_to_stamp
from ..core.robot_model import LinkMass, MassChange, RobotModel
from ..core.scenario import PlantConfig
from ..core.simulation import ArmPlant
from ..core.two_link_arm import LINKS, TwoLinkArm
from ..interface import MASS_CHANGE, PLANT_NODE

PAPER_MASS_PARAMETERS: Final = ('m1', 'm2', 'mass_change_m1', 'mass_change_m2')
"""The paper's arm's mass parameters: refused for any other robot."""
NO_CHANGE: Final = MassChange()


def configured_change(config: PlantConfig, model: RobotModel) -> MassChange:
    """Return the change a plant's configuration applies to its robot (NO_CHANGE: none).

    The paper's mass_change_m1, mass_change_m2 are the closed form's: a URDF robot without a
    configured `mass_change` has no change at all.
    """
    if config.mass_change is None and not isinstance(model, TwoLinkArm):
        return NO_CHANGE
    return config.scheduled_change


class Payload:
    """Apply the plant's configured mass change; publish and log every change.

    Args:
        node: The plant node (its parameters m1, m2 are the paper's arm's masses).
        plant: The simulated arm.
        values: The node's parameter values (kept up to date by the node).
        configured: configured() -> the change the schedule and the service apply.
        key: The plant's run key: it signs the events.

    """

    def __init__(self, node: CountedParametersNode, plant: ArmPlant,
                 values: Mapping[str, Any], configured: Callable[[], MassChange],
                 key: NodeKey | None = None) -> None:
        self._node = node
        self._key = key or NodeKey(None)
        self._plant = plant
        self._values = values
        self._configured = configured
        self.closed_form = isinstance(plant.model, TwoLinkArm)
        """True for the paper's arm: its masses are the parameters m1, m2."""
        self.applied = NO_CHANGE
        """The change of the last event."""
        self._source = 'parameter'
        self.publisher = node.create_publisher(DiagnosticArray, MASS_CHANGE.published_as,
                                               EVENT_QOS)
        """`~/mass_change`."""
        self.check(configured())  # a change the robot refuses stops the start

    def check(self, change: MassChange) -> None:
        """Raise RobotModelError (a ValueError) if the robot refuses `change`."""
        self._plant.model.with_mass_change(change)

    def on_apply_mass_change(self, request: Trigger.Request,
                             response: Trigger.Response) -> Trigger.Response:
        """Serve `~/apply_mass_change`: apply the configured change now."""
        result = self.apply('service')
        response.success = result.successful
        response.message = (f'{self.describe()} from sample {self._plant.sample} '
                            f'(t = {self._plant.time:.4f} s)' if result.successful
                            else result.reason)
        return response

    def apply(self, source: str) -> SetParametersResult:
        """Apply the configured change (the schedule's and the service's one path)."""
        change = self._configured()
        if change == NO_CHANGE and not self.closed_form:
            return SetParametersResult(successful=False, reason='no payload change is '
                                       'configured (mass_change_links, payload_frame)')
        try:
            model = self._plant.model.with_mass_change(change)
        except ValueError as error:  # RobotModelError: nothing changes
            self._node.get_logger().error(f'payload change ({source}) refused: {error}')
            return SetParametersResult(successful=False, reason=str(error))
        if self.closed_form:
            arm = model.params  # type: ignore[attr-defined]
            return self.change(arm.m1, arm.m2, source)
        self._plant.use_model(model)
        self.applied = change
        self._changed(source)
        return SetParametersResult(successful=True)

    def change(self, m1: float, m2: float, source: str) -> SetParametersResult:
        """Change the paper's arm's masses through the parameters m1, m2, both at once."""
        self._source = source
        try:
            return self._node.set_parameters_atomically(
                [Parameter('m1', value=m1), Parameter('m2', value=m2)])
        finally:
            self._source = 'parameter'

    def changed(self) -> None:
        """Give the paper's arm the m1, m2 just set; publish the event and log it."""
        m1, m2 = self._values['m1'], self._values['m2']
        self._plant.set_masses(m1, m2)
        self.applied = MassChange(links=(LinkMass(LINKS[0], m1), LinkMass(LINKS[1], m2)))
        self._changed(self._source)

    def refusal(self, name: str) -> str | None:
        """Return why parameter `name` may not change on this robot (None: it may)."""
        if not self.closed_form and name in PAPER_MASS_PARAMETERS:
            return (f"{name} is the paper's two-link arm's; this plant runs a URDF robot: its "
                    'payload change is mass_change_links / payload_frame')
        return None

    def describe(self) -> str:
        """Return the payload now (the paper's arm) or the last change, for answers and logs."""
        arm = self._plant.arm
        if arm is not None:
            return f'm1 = {arm.m1:g} kg, m2 = {arm.m2:g} kg'
        return self.applied.describe()

    def _changed(self, source: str) -> None:
        self.publish_event(source)
        self._node.get_logger().info(
            f'payload changed ({source}): {self.describe()} from sample {self._plant.sample} '
            f'(t = {self._plant.time:.4f} s)')

    def publish_event(self, source: str) -> None:
        """Publish the current payload on `~/mass_change`, stamped with simulation time."""
        arm = self._plant.arm
        values = [] if arm is None else [KeyValue(key='m1', value=repr(arm.m1)),
                                         KeyValue(key='m2', value=repr(arm.m2))]
        values += [KeyValue(key=key, value=value)
                   for key, value in self.applied.to_values().items()]
        values += [KeyValue(key='source', value=source),
                   KeyValue(key='sample', value=str(self._plant.sample)),
                   KeyValue(key='sim_time', value=repr(self._plant.time))]
        status = DiagnosticStatus(
            level=DiagnosticStatus.OK, name=f'{PLANT_NODE}/payload',
            message=f'mass change ({source})', hardware_id='dsmc_ros', values=values)
        event = DiagnosticArray(status=[status])
        event.header.stamp = seconds_to_stamp(self._plant.time)
        self._key.sign(MASS_EVENT, event)
        self.publisher.publish(event)
