"""The plant's and the controller's configuration from their parameter values, for any robot.

`plant_config(values)` and `controller_config(values, plant_robot)` are what dsmc_sim, the
sweep, the studies and the nodes build their run from: the same values give the same
configuration everywhere. `values` are the values given (a params file's, the overrides of a
node); what they lack is the table's default, or the robot's where it has one:

- plant, URDF robot (`robot_description` / `robot_description_file`): `joints` the URDF's
  moving joints in file order (minus `locked_joints`), `initial_position` and
  `initial_velocity` zeros, `torque_limit` the URDF's effort limits (1e6 where there is none);
- controller, `nominal_model: robot_description`: `joints` the model's, `torque_limit` its
  effort limits, `lambda` -0.4 for every joint.

Per-joint parameters (`ParameterSpec.per_joint`) take one double for every joint or a list of
one per joint; joint vectors (`ParameterSpec.joint_vector`) a list of one per joint. Any other
length is refused, as is `joints` that are not the URDF's or the model's. `robot_defaults`
returns the robot's defaults as parameter values, for a node to declare them.

The payload change (`configured_change`): `mass_change_links` with `mass_change_link_masses`
and/or a point payload (`payload_frame`, `payload_mass`, `payload_offset`) for any robot; for
the closed form without them the paper's `mass_change_m1`, `mass_change_m2`. A URDF robot
without them has no payload change. The change is tried on the model at once, so an unknown
link or frame is refused before anything runs.

Every refusal is a one-line ConfigError; `load_scenario` puts the params file in front. No rclpy.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from .rcl_params import ConfigError
from .robots import effort_defaults, load_robot, locked_joints_of, robot_source
from .table import NOMINAL_MODELS, SPECS
from ..core.delay import DelayModel
from ..core.laws import ControllerGains, Gain, Law
from ..core.model import ArmParameters
from ..core.reference import SinusoidReference
from ..core.robot_model import (
    LinkMass, MassChange, PointPayload, RobotModel, RobotModelError)
from ..core.scenario import ControllerConfig, PlantConfig
from ..core.two_link_arm import TwoLinkArm
from ..interface import CONTROLLER_NODE, PLANT_NODE

CLOSED_FORM_JOINTS = 2
"""The joint count of the paper's arm."""
PAPER_ARM_PARAMETERS = ('m1', 'm2', 'l1', 'l2', 'mass_change_m1', 'mass_change_m2')
"""Plant parameters of the paper's closed-form arm only (refused in a URDF robot's file)."""
GENERAL_CHANGE_PARAMETERS = ('mass_change_links', 'mass_change_link_masses', 'payload_frame',
                             'payload_mass', 'payload_offset')
"""The payload change of any robot."""
NOMINAL_PARAMETERS = ('nominal_m1', 'nominal_m2', 'nominal_l1', 'nominal_l2')
"""Controller parameters of the closed-form nominal model only."""


def _defaults(node: str) -> dict[str, Any]:
    return {name: spec.default for name, spec in SPECS[node].items()}


def _validate(node: str, values: Mapping[str, Any]) -> dict[str, Any]:
    from .files import validate  # files re-exports this module's builders
    return validate(node, values)


def per_joint_value(value: Any, count: int, name: str) -> Gain:
    """Return a per-joint value as the laws take it: a double, or a tuple of `count`.

    Raises:
        ConfigError: A list of another length than `count`.
    """
    if isinstance(value, (int, float)):
        return float(value)
    values = tuple(float(v) for v in value)
    if len(values) != count:
        raise ConfigError(f'{name} needs one value or {count} (one per joint), got '
                          f'{len(values)}')
    return values


def per_joint_tuple(value: Any, count: int, name: str) -> tuple[float, ...]:
    """Return a per-joint value expanded to `count` joints (ConfigError for a wrong length)."""
    checked = per_joint_value(value, count, name)
    return (checked,) * count if isinstance(checked, float) else checked


def joint_vector(value: Sequence[Any], count: int, name: str, why: str = '') -> tuple[Any, ...]:
    """Return a joint vector as a tuple of `count` (ConfigError for another length)."""
    values = tuple(value)
    if len(values) != count:
        raise ConfigError(f'{name} needs {count} values (one per joint{why}), got '
                          f'{len(values)}')
    return values


def plant_robot(values: Mapping[str, Any]) -> RobotModel | None:
    """Return the plant's URDF robot for (merged) values, or None for the closed form."""
    source = robot_source(values)
    locked = locked_joints_of(values)
    if source is None:
        if locked:
            raise ConfigError('locked_joints needs a URDF (robot_description or '
                              'robot_description_file): the closed form has no joint to lock')
        return None
    return load_robot(source, locked, values['g'])


def configured_change(values: Mapping[str, Any], model: RobotModel) -> MassChange | None:
    """Return the payload change of the plant's values, tried on `model` (module docstring).

    None: the closed form's paper change (mass_change_m1, mass_change_m2), or no change for a
    URDF robot.

    Raises:
        ConfigError: mass_change_links and mass_change_link_masses differ in length, a link is
            named twice, or the model refuses the change (an unknown or immovable link or
            frame, a joint left without mass).
    """
    links = list(values['mass_change_links'])
    masses = list(values['mass_change_link_masses'])
    frame = values['payload_frame']
    if len(links) != len(masses):
        raise ConfigError(f'mass_change_links has {len(links)} link(s) and '
                          f'mass_change_link_masses {len(masses)} value(s): one mass per link')
    if not links and not frame:
        return None
    offset = tuple(float(v) for v in values['payload_offset'])
    try:
        if frame:  # the frame is checked even while the payload is 0 kg
            model.with_mass_change(MassChange(payloads=(PointPayload(frame, 1.0, offset),)))
        payloads = (PointPayload(frame, values['payload_mass'], offset),) if (
            frame and values['payload_mass'] > 0.0) else ()
        change = MassChange(links=tuple(LinkMass(link, float(mass))
                                        for link, mass in zip(links, masses)),
                            payloads=payloads)
        model.with_mass_change(change)
    except RobotModelError as error:
        raise ConfigError(f'{PLANT_NODE}: payload change: {error}') from None
    return change


def plant_config(values: Mapping[str, Any]) -> PlantConfig:
    """Build a PlantConfig from (a subset of) plant parameter values (module docstring)."""
    given = _validate(PLANT_NODE, values)
    merged = _defaults(PLANT_NODE)
    merged.update(given)
    robot = plant_robot(merged)
    arm = ArmParameters(m1=merged['m1'], m2=merged['m2'], l1=merged['l1'], l2=merged['l2'],
                        g=merged['g'])
    if robot is None:
        count = CLOSED_FORM_JOINTS
        joints = joint_vector(merged['joints'], count, 'joints', ' of the closed form')
        model: RobotModel = TwoLinkArm(arm, joints)
    else:
        count = robot.joint_count
        model = robot
        for name, value in robot_defaults(PLANT_NODE, merged, robot).items():
            if name not in given:
                merged[name] = value
        joints = tuple(merged['joints'])
        if joints != robot.joint_names:
            raise ConfigError(f'{PLANT_NODE}: joints [{", ".join(joints)}] are not the URDF\'s '
                              f'moving joints [{", ".join(robot.joint_names)}] (in file order, '
                              'locked ones left out)')
    why = '' if robot is None else ' of the URDF'
    change = configured_change(merged, model)
    mass_change_time = merged['mass_change_time']
    if robot is not None and change is None:
        mass_change_time = -1.0  # a URDF robot changes only what the file says
    return PlantConfig(
        joints=joints, arm=arm, sample_time=merged['sample_time'],
        substeps=merged['substeps'],
        initial_position=joint_vector(merged['initial_position'], count, 'initial_position',
                                      why),
        initial_velocity=joint_vector(merged['initial_velocity'], count, 'initial_velocity',
                                      why),
        duration=merged['duration'], mode=merged['mode'],
        command_timeout=merged['command_timeout'], mass_change_time=mass_change_time,
        mass_change_m1=merged['mass_change_m1'], mass_change_m2=merged['mass_change_m2'],
        torque_limit=per_joint_tuple(merged['torque_limit'], count, 'torque_limit'),
        start_subscribers=merged['start_subscribers'],
        delay=DelayModel(delay=merged['command_delay'],
                         miss_probability=merged['command_miss_probability'],
                         seed=merged['command_miss_seed']),
        robot=robot, mass_change=change,
        locked_joints=tuple(locked_joints_of(merged).items()))


def controller_gains(values: Mapping[str, Any], joint_count: int | None = None) -> ControllerGains:
    """Build ControllerGains from controller parameter values (law, eta_*, epsilon, ...).

    A double is one value for every joint, a list one per joint; with `joint_count` (default:
    the length of `values['joints']` if there is one) the lists must have that length and
    lambda is expanded to it.
    """
    if joint_count is None and 'joints' in values:
        joint_count = len(values['joints'])
    count = joint_count or 0

    def gain(name: str) -> Gain:
        value = values[name]
        if joint_count is not None:
            return per_joint_value(value, count, name)
        return float(value) if isinstance(value, (int, float)) else tuple(map(float, value))

    lambdas = values['lambda']
    if joint_count is not None:
        lambdas = per_joint_tuple(lambdas, count, 'lambda')
    elif not isinstance(lambdas, (int, float)):
        lambdas = tuple(float(v) for v in lambdas)
    return ControllerGains(
        law=Law(values['law']), eta_eq=gain('eta_eq'), eta_sm=gain('eta_sm'),
        epsilon=gain('epsilon'), lambdas=lambdas, torque_limit=gain('torque_limit'))


def reference_from(values: Mapping[str, Any], joint_count: int | None = None,
                   why: str = '') -> SinusoidReference:
    """Build the reference trajectory from controller parameter values (of `joint_count`).

    `joint_count` defaults to the length of `values['joints']` if there is one.
    """
    if joint_count is None and 'joints' in values:
        joint_count = len(values['joints'])
    names = ('reference_offset', 'reference_amplitude', 'reference_frequency',
             'reference_phase')
    if joint_count is not None:
        for name in names:
            joint_vector(values[name], joint_count, name, why)
    return SinusoidReference(
        offset=values['reference_offset'], amplitude=values['reference_amplitude'],
        frequency=values['reference_frequency'], phase=values['reference_phase'])


def nominal_from(values: Mapping[str, Any]) -> ArmParameters:
    """Build the closed-form nominal model of eq. (14) from controller parameter values."""
    return ArmParameters(m1=values['nominal_m1'], m2=values['nominal_m2'],
                         l1=values['nominal_l1'], l2=values['nominal_l2'],
                         g=values['nominal_g'])


def nominal_robot(values: Mapping[str, Any], plant_robot: Any = None,
                  locked_joints: Mapping[str, float] | None = None) -> Any:
    """Return the controller's nominal RobotModel for nominal_model robot_description.

    Its own URDF (robot_description / robot_description_file) with the plant's locked joints
    and nominal_g, else `plant_robot` (the plant's model, or a stand-in with its joints).

    Raises:
        ConfigError: Neither is there, or the URDF is refused.
    """
    source = robot_source(values)
    if source is not None:
        return load_robot(source, locked_joints, values['nominal_g'])
    if plant_robot is None:
        raise ConfigError(f'{CONTROLLER_NODE}: nominal_model robot_description needs a URDF: '
                          "set its robot_description(_file), or run it with the plant's")
    return plant_robot


def controller_config(values: Mapping[str, Any], plant_robot: Any = None,
                      locked_joints: Mapping[str, float] | None = None) -> ControllerConfig:
    """Build a ControllerConfig from (a subset of) controller parameter values.

    Args:
        values: The values given; the rest are the defaults (module docstring).
        plant_robot: The plant's RobotModel: the nominal model of `nominal_model:
            robot_description` when this node has no URDF of its own (a node that waits for
            the plant's robot_description may pass a stand-in with its joint names).
        locked_joints: The plant's locked joints, locked in this node's own URDF too.

    """
    given = _validate(CONTROLLER_NODE, values)
    merged = _defaults(CONTROLLER_NODE)
    merged.update(given)
    if merged['nominal_model'] == NOMINAL_MODELS[0]:
        if robot_source(merged) is not None:
            raise ConfigError(f'{CONTROLLER_NODE}: robot_description(_file) is the URDF of '
                              'nominal_model robot_description; this node has nominal_model '
                              'closed_form')
        count = CLOSED_FORM_JOINTS
        nominal: Any = nominal_from(merged)
        joints = tuple(merged['joints'])
        if len(joints) != count:
            raise ConfigError(f"{CONTROLLER_NODE}: nominal_model closed_form is the paper's "
                              f'two-link arm, and joints names {len(joints)}: set '
                              'nominal_model: robot_description for another arm')
    else:
        nominal = nominal_robot(merged, plant_robot, locked_joints)
        count = nominal.joint_count
        for name, value in robot_defaults(CONTROLLER_NODE, merged, nominal).items():
            if name not in given:
                merged[name] = value
        joints = tuple(merged['joints'])
        if joints != tuple(nominal.joint_names):
            raise ConfigError(f'{CONTROLLER_NODE}: joints [{", ".join(joints)}] are not the '
                              f'nominal model\'s [{", ".join(nominal.joint_names)}]')
    why = '' if merged['nominal_model'] == NOMINAL_MODELS[0] else ' of the nominal model'
    trajectory = None
    if merged['reference_type'] == 'joint_trajectory':  # the sinusoid's values are not used
        from .trajectory_settings import trajectory_settings  # it imports this module
        limits = None if merged['nominal_model'] == NOMINAL_MODELS[0] else tuple(
            zip(*nominal.position_limits))
        try:
            trajectory = trajectory_settings(merged, joints, limits)
        except ValueError as error:
            raise ConfigError(f'{CONTROLLER_NODE}: {error}') from None
        zeros = (0.0,) * count
        reference = SinusoidReference(zeros, zeros, zeros, zeros)
    else:
        reference = reference_from(merged, count, why)
    return ControllerConfig(
        joints=joints,
        gains=controller_gains(merged, count),
        sample_time=merged['sample_time'],
        reference=reference,
        nominal=nominal,
        state_timeout=merged['state_timeout'],
        start_subscribers=merged['start_subscribers'],
        trajectory=trajectory,
    )


def robot_defaults(node: str, values: Mapping[str, Any],
                   robot: Any = None) -> dict[str, Any]:
    """Return the defaults a robot gives a node's parameters, as parameter values.

    Plant: for a URDF robot joints, initial_position, initial_velocity, torque_limit (empty for
    the closed form, whose defaults are the table's). Controller with nominal_model
    robot_description: joints, torque_limit, lambda of the model (`robot`: the plant's
    model or a stand-in with its joints, used when the node has no URDF of its own).

    Raises:
        ConfigError: The robot cannot be built from the values.
    """
    merged = _defaults(node)
    merged.update(values)
    if node == PLANT_NODE:
        model = robot if robot is not None else plant_robot(merged)
        if model is None:
            return {}
        zeros = [0.0] * model.joint_count
        return {'joints': list(model.joint_names), 'initial_position': zeros,
                'initial_velocity': list(zeros), 'torque_limit': effort_defaults(model)}
    if merged['nominal_model'] == NOMINAL_MODELS[0]:
        return {}
    model = robot if robot is not None else nominal_robot(merged)
    count = model.joint_count
    return {'joints': list(model.joint_names), 'torque_limit': effort_defaults(model),
            'lambda': [float(SPECS[CONTROLLER_NODE]['lambda'].default[0])] * count}
