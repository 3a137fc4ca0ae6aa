"""Parameters of the plant and controller nodes, and the ROS 2 params YAML they come from.

One table (`PLANT_PARAMETERS`, `CONTROLLER_PARAMETERS`) names every node parameter with its
default, unit, range and whether it can change live. The nodes declare their ROS parameters
from it and validate live changes with `validate`; the offline simulator reads the same
params file (`load_params_file`) and builds the same configuration objects, so both run the
same scenario from one file. No rclpy here.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
import math
from pathlib import Path
from typing import Any

import yaml

from .laws import ControllerGains, Law, LAW_NAMES
from .model import ArmParameters, STANDARD_GRAVITY
from .trajectory import PAPER_AMPLITUDE, PAPER_FREQUENCY, PAPER_OFFSET, PAPER_PHASE
from .trajectory import SinusoidReference

PLANT_NODE = 'dsmc_plant'
CONTROLLER_NODE = 'dsmc_controller'
MODES = ('lockstep', 'realtime')
DEFAULT_JOINTS = ('joint1', 'joint2')
PAPER_INITIAL_VELOCITY = (0.2 * math.pi, 0.0)


@dataclass(frozen=True)
class ParameterSpec:
    """One node parameter: its default (whose type is the parameter's type) and its limits.

    Attributes:
        name: ROS parameter name.
        default: Default value: float, int, str, or a list of float/str.
        description: What it is, with its unit.
        minimum, maximum: Inclusive range for numbers (each element of a list), or None.
        exclusive_minimum: True if the minimum itself is not allowed (e.g. epsilon > 0).
        exclusive_maximum: True if the maximum itself is not allowed (e.g. |lambda| < 1).
        read_only: True where the value cannot change while the node runs.
        choices: Allowed strings, for string parameters.
        length: Required list length, or None.

    """

    name: str
    default: Any
    description: str
    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: bool = False
    exclusive_maximum: bool = False
    read_only: bool = False
    choices: tuple[str, ...] = ()
    length: int | None = None

    @property
    def kind(self) -> str:
        """'float', 'int', 'str', 'float_list' or 'str_list'."""
        if isinstance(self.default, bool):
            return 'bool'
        if isinstance(self.default, float):
            return 'float'
        if isinstance(self.default, int):
            return 'int'
        if isinstance(self.default, str):
            return 'str'
        if isinstance(self.default[0], str):
            return 'str_list'
        return 'float_list'

    def range_text(self) -> str:
        """Human-readable range for the README and descriptors."""
        if self.choices:
            return ' | '.join(self.choices)
        low = '' if self.minimum is None else (
            f'{self.minimum:g} <' if self.exclusive_minimum else f'{self.minimum:g} <=')
        high = '' if self.maximum is None else (
            f'< {self.maximum:g}' if self.exclusive_maximum else f'<= {self.maximum:g}')
        return f'{low} x {high}'.strip() if (low or high) else 'any'

    def check(self, value: Any) -> str | None:
        """Return why `value` is not acceptable for this parameter, or None if it is."""
        kind = self.kind
        if kind in ('float', 'int'):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                return f'{self.name} must be a number, got {type(value).__name__}'
            if kind == 'int' and not isinstance(value, int):
                return f'{self.name} must be an integer, got {value!r}'
            return self._check_number(float(value))
        if kind == 'str':
            if not isinstance(value, str):
                return f'{self.name} must be a string, got {type(value).__name__}'
            if self.choices and value not in self.choices:
                return f'{self.name} must be one of {", ".join(self.choices)}, got {value!r}'
            return None
        if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
            return f'{self.name} must be a list, got {type(value).__name__}'
        if self.length is not None and len(value) != self.length:
            return f'{self.name} needs {self.length} values, got {len(value)}'
        if kind == 'str_list':
            if not all(isinstance(v, str) and v for v in value):
                return f'{self.name} must be a list of non-empty strings'
            if len(set(value)) != len(value):
                return f'{self.name} must not repeat names'
            return None
        for element in value:
            if isinstance(element, bool) or not isinstance(element, (int, float)):
                return f'{self.name} must be a list of numbers'
            reason = self._check_number(float(element))
            if reason:
                return reason
        return None

    def _check_number(self, value: float) -> str | None:
        if not math.isfinite(value):
            return f'{self.name} must be finite, got {value!r}'
        if self.minimum is not None and (
                value < self.minimum or (self.exclusive_minimum and value == self.minimum)):
            return f'{self.name} must be {self.range_text()}, got {value!r}'
        if self.maximum is not None and (
                value > self.maximum or (self.exclusive_maximum and value == self.maximum)):
            return f'{self.name} must be {self.range_text()}, got {value!r}'
        return None


_MASS = dict(minimum=0.001, maximum=1000.0)
_LENGTH = dict(minimum=0.001, maximum=100.0)

PLANT_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec('joints', list(DEFAULT_JOINTS), 'Joint names, in the order of q1, q2',
                  read_only=True, length=2),
    ParameterSpec('m1', 1.0, 'Point mass at the end of link 1 [kg]', **_MASS),
    ParameterSpec('m2', 1.0, 'Point mass at the end of link 2 [kg]', **_MASS),
    ParameterSpec('l1', 1.0, 'Length of link 1 [m]', read_only=True, **_LENGTH),
    ParameterSpec('l2', 1.0, 'Length of link 2 [m]', read_only=True, **_LENGTH),
    ParameterSpec('g', STANDARD_GRAVITY, 'Gravitational acceleration [m/s^2]',
                  minimum=0.0, maximum=100.0, read_only=True),
    ParameterSpec('sample_time', 0.0001, 'Sample time Ts [s]; the torque is held over each '
                  'sample', minimum=1e-6, maximum=1.0, read_only=True),
    ParameterSpec('substeps', 1, 'RK4 steps per sample', minimum=1, maximum=1000,
                  read_only=True),
    ParameterSpec('initial_position', [1.0, 0.8], 'Initial joint angles q(0) [rad]',
                  minimum=-100.0, maximum=100.0, read_only=True, length=2),
    ParameterSpec('initial_velocity', list(PAPER_INITIAL_VELOCITY),
                  'Initial joint velocities dq(0) [rad/s]', minimum=-1000.0, maximum=1000.0,
                  read_only=True, length=2),
    ParameterSpec('duration', 12.0, 'Simulation time after which the plant exits [s]',
                  minimum=0.0, maximum=1e6, exclusive_minimum=True, read_only=True),
    ParameterSpec('mode', 'lockstep', 'lockstep: wait for the command answering each state; '
                  'realtime: wall-clock timer at 1/Ts applying the latest command',
                  read_only=True, choices=MODES),
    ParameterSpec('command_timeout', 0.5, 'Wall time without a valid command before the '
                  'watchdog applies zero torque (realtime) or re-publishes the state and '
                  'holds simulation time (lockstep) [s]', minimum=0.001, maximum=3600.0),
    ParameterSpec('mass_change_time', 6.0, 'Simulation time of the scheduled payload change '
                  '[s]; negative disables it', minimum=-1.0, maximum=1e6, read_only=True),
    ParameterSpec('mass_change_m1', 1.5, 'm1 after a payload change [kg]', **_MASS),
    ParameterSpec('mass_change_m2', 1.25, 'm2 after a payload change [kg]', **_MASS),
    ParameterSpec('torque_limit', 200.0, 'Largest accepted |effort command| per joint [N m]; '
                  'larger commands are rejected', minimum=0.0, maximum=1e6,
                  exclusive_minimum=True),
    ParameterSpec('start_subscribers', 1, 'Matched joint_states subscribers to wait for before '
                  'the first sample (the controller; 2 with a recorder, whose /clock and '
                  'mass_change subscriptions are awaited too)', minimum=1, maximum=100,
                  read_only=True),
)

CONTROLLER_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec('joints', list(DEFAULT_JOINTS), 'Joint names, in the order of q1, q2; '
                  'joint_states are matched by name', read_only=True, length=2),
    ParameterSpec('law', Law.MODEL_FREE_DSMC.value, 'Control law: model_free_dsmc = eq. (28), '
                  'dsmc = eq. (16), computed_torque = eq. (13)', choices=LAW_NAMES),
    ParameterSpec('eta_eq', 27.5, 'eta_eq of eq. (27) [N m]; eq. (28) uses eta_eq + eta_sm',
                  minimum=0.0, maximum=1e6),
    ParameterSpec('eta_sm', 27.5, 'eta_sm of eq. (17) [N m]', minimum=0.0, maximum=1e6),
    ParameterSpec('epsilon', 0.03, 'Boundary-layer width epsilon of eq. (17) [rad]',
                  minimum=0.0, maximum=100.0, exclusive_minimum=True),
    ParameterSpec('lambda', [0.5, 0.5], 'Diagonal of Lambda in sigma(k) = e(k) + Lambda '
                  'e(k-1), eq. (8), per joint (dimensionless)', minimum=-1.0, maximum=1.0,
                  exclusive_minimum=True, exclusive_maximum=True, length=2),
    ParameterSpec('sample_time', 0.0001, 'Sample time Ts [s]; must equal the plant\'s',
                  minimum=1e-6, maximum=1.0, read_only=True),
    ParameterSpec('reference_offset', list(PAPER_OFFSET), 'Reference offset per joint [rad]',
                  minimum=-100.0, maximum=100.0, length=2),
    ParameterSpec('reference_amplitude', list(PAPER_AMPLITUDE),
                  'Reference amplitude per joint [rad]', minimum=-100.0, maximum=100.0,
                  length=2),
    ParameterSpec('reference_frequency', list(PAPER_FREQUENCY),
                  'Reference frequency per joint [Hz]', minimum=0.0, maximum=1000.0, length=2),
    ParameterSpec('reference_phase', list(PAPER_PHASE), 'Reference phase per joint [rad]',
                  minimum=-100.0, maximum=100.0, length=2),
    ParameterSpec('nominal_m1', 1.0, 'Nominal m1 of the model in eq. (14) [kg]', **_MASS),
    ParameterSpec('nominal_m2', 1.0, 'Nominal m2 of the model in eq. (14) [kg]', **_MASS),
    ParameterSpec('nominal_l1', 1.0, 'Nominal l1 of the model in eq. (14) [m]', **_LENGTH),
    ParameterSpec('nominal_l2', 1.0, 'Nominal l2 of the model in eq. (14) [m]', **_LENGTH),
    ParameterSpec('nominal_g', STANDARD_GRAVITY, 'Nominal g of the model in eq. (14) '
                  '[m/s^2]', minimum=0.0, maximum=100.0),
    ParameterSpec('torque_limit', 150.0, 'Per-joint torque saturation of the command [N m]',
                  minimum=0.0, maximum=1e6, exclusive_minimum=True),
    ParameterSpec('state_timeout', 1.0, 'Wall time without a valid joint_states message '
                  'after which the controller stops commanding [s]',
                  minimum=0.001, maximum=3600.0),
    ParameterSpec('start_subscribers', 1, 'Matched subscribers of the command topic to wait '
                  'for before answering the first state (the plant; 2 with a recorder, which '
                  'must then also match reference and sliding_surface)', minimum=1,
                  maximum=100, read_only=True),
)

SPECS: dict[str, dict[str, ParameterSpec]] = {
    PLANT_NODE: {spec.name: spec for spec in PLANT_PARAMETERS},
    CONTROLLER_NODE: {spec.name: spec for spec in CONTROLLER_PARAMETERS},
}


class ConfigError(ValueError):
    """A params file or parameter value that cannot be used."""


def defaults(node: str) -> dict[str, Any]:
    """Default parameter values of a node."""
    return {name: spec.default for name, spec in SPECS[node].items()}


def validate(node: str, values: Mapping[str, Any]) -> dict[str, Any]:
    """Check values of a node's parameters; return them with ints widened to floats.

    Raises:
        ConfigError: With the reason of the first bad value (unknown names included).

    """
    specs = SPECS[node]
    clean: dict[str, Any] = {}
    for name, value in values.items():
        spec = specs.get(name)
        if spec is None:
            raise ConfigError(f'{node} has no parameter {name!r}')
        reason = spec.check(value)
        if reason:
            raise ConfigError(reason)
        if spec.kind == 'float':
            value = float(value)
        elif spec.kind == 'float_list':
            value = [float(v) for v in value]
        else:
            value = list(value) if spec.kind == 'str_list' else value
        clean[name] = value
    return clean


def load_params_file(path: str | Path) -> dict[str, dict[str, Any]]:
    """Read a ROS 2 params YAML file into {node name: {parameter: value}}.

    Supports the forms rcl accepts for our nodes: `node:`, `/node:`, `/namespace/node:` and the
    wildcard `/**:` (applied to every node, then overridden by the node's own section), each with
    a `ros__parameters:` mapping.

    Raises:
        ConfigError: If the file cannot be read or is not a params file.

    """
    try:
        document = yaml.safe_load(Path(path).read_text(encoding='utf-8'))
    except (OSError, yaml.YAMLError) as error:
        raise ConfigError(f'cannot read params file {path}: {error}') from error
    if not isinstance(document, dict):
        raise ConfigError(f'{path}: a params file is a mapping of node names')
    wildcard: dict[str, Any] = {}
    nodes: dict[str, dict[str, Any]] = {}
    for key, section in document.items():
        if not isinstance(section, dict) or not isinstance(
                section.get('ros__parameters'), dict):
            raise ConfigError(f'{path}: section {key!r} needs a ros__parameters mapping')
        parameters = section['ros__parameters']
        if key in ('/**', '**'):
            wildcard.update(parameters)
        else:
            nodes.setdefault(str(key).rstrip('/').rsplit('/', 1)[-1], {}).update(parameters)
    for node in SPECS:
        merged = {name: value for name, value in wildcard.items() if name in SPECS[node]}
        merged.update(nodes.get(node, {}))
        nodes[node] = merged
    return nodes


@dataclass(frozen=True)
class PlantConfig:
    """Everything the plant needs: the same fields as the plant node's parameters."""

    joints: tuple[str, str]
    arm: ArmParameters
    sample_time: float
    substeps: int
    initial_position: tuple[float, float]
    initial_velocity: tuple[float, float]
    duration: float
    mode: str
    command_timeout: float
    mass_change_time: float
    mass_change_m1: float
    mass_change_m2: float
    torque_limit: float
    start_subscribers: int = 1

    @property
    def sample_count(self) -> int:
        """Number of samples N = round(duration / Ts); states k = 0..N are produced."""
        return max(1, round(self.duration / self.sample_time))

    @property
    def payload(self) -> ArmParameters:
        """Arm parameters after the payload change."""
        return self.arm.with_masses(self.mass_change_m1, self.mass_change_m2)

    @property
    def mass_change_sample(self) -> int | None:
        """First sample k whose interval uses the changed masses, or None if disabled."""
        if self.mass_change_time < 0.0:
            return None
        return round(self.mass_change_time / self.sample_time)


@dataclass(frozen=True)
class ControllerConfig:
    """Everything the controller needs: the same fields as the controller node's parameters."""

    joints: tuple[str, str]
    gains: ControllerGains
    sample_time: float
    reference: SinusoidReference
    nominal: ArmParameters
    state_timeout: float
    start_subscribers: int = 1


def plant_config(values: Mapping[str, Any]) -> PlantConfig:
    """Build a PlantConfig from (a subset of) plant parameter values over the defaults."""
    merged = defaults(PLANT_NODE)
    merged.update(validate(PLANT_NODE, values))
    return PlantConfig(
        joints=tuple(merged['joints']),
        arm=ArmParameters(m1=merged['m1'], m2=merged['m2'], l1=merged['l1'], l2=merged['l2'],
                          g=merged['g']),
        sample_time=merged['sample_time'],
        substeps=merged['substeps'],
        initial_position=tuple(merged['initial_position']),
        initial_velocity=tuple(merged['initial_velocity']),
        duration=merged['duration'],
        mode=merged['mode'],
        command_timeout=merged['command_timeout'],
        mass_change_time=merged['mass_change_time'],
        mass_change_m1=merged['mass_change_m1'],
        mass_change_m2=merged['mass_change_m2'],
        torque_limit=merged['torque_limit'],
        start_subscribers=merged['start_subscribers'],
    )


def controller_gains(values: Mapping[str, Any]) -> ControllerGains:
    """Build ControllerGains from controller parameter values (law, eta_*, epsilon, ...)."""
    return ControllerGains(
        law=Law(values['law']), eta_eq=values['eta_eq'], eta_sm=values['eta_sm'],
        epsilon=values['epsilon'], lambdas=tuple(values['lambda']),
        torque_limit=values['torque_limit'])


def reference_from(values: Mapping[str, Any]) -> SinusoidReference:
    """Build the reference trajectory from controller parameter values."""
    return SinusoidReference(
        offset=values['reference_offset'], amplitude=values['reference_amplitude'],
        frequency=values['reference_frequency'], phase=values['reference_phase'])


def nominal_from(values: Mapping[str, Any]) -> ArmParameters:
    """Build the nominal model of eq. (14) from controller parameter values."""
    return ArmParameters(m1=values['nominal_m1'], m2=values['nominal_m2'],
                         l1=values['nominal_l1'], l2=values['nominal_l2'],
                         g=values['nominal_g'])


def controller_config(values: Mapping[str, Any]) -> ControllerConfig:
    """Build a ControllerConfig from (a subset of) controller parameter values."""
    merged = defaults(CONTROLLER_NODE)
    merged.update(validate(CONTROLLER_NODE, values))
    return ControllerConfig(
        joints=tuple(merged['joints']),
        gains=controller_gains(merged),
        sample_time=merged['sample_time'],
        reference=reference_from(merged),
        nominal=nominal_from(merged),
        state_timeout=merged['state_timeout'],
        start_subscribers=merged['start_subscribers'],
    )


def load_scenario(path: str | Path) -> tuple[PlantConfig, ControllerConfig]:
    """Read a params file into the plant and controller configurations.

    Raises:
        ConfigError: If a value is invalid or the two nodes disagree on the sample time.

    """
    nodes = load_params_file(path)
    plant = plant_config(nodes[PLANT_NODE])
    controller = controller_config(nodes[CONTROLLER_NODE])
    if plant.sample_time != controller.sample_time:
        raise ConfigError(
            f'{path}: sample_time differs between {PLANT_NODE} ({plant.sample_time}) and '
            f'{CONTROLLER_NODE} ({controller.sample_time})')
    if plant.joints != controller.joints:
        raise ConfigError(f'{path}: joints differ between {PLANT_NODE} and {CONTROLLER_NODE}')
    return plant, controller
