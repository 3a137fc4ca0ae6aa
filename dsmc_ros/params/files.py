"""ROS 2 params YAML files, validated against the parameter table, and the scenario they hold.

The offline simulator, the sweep, the analysis and dsmc_bringup read a params file with
`load_params_file` / `load_scenario`; the nodes validate their values with the same table, so
every entry point runs the same scenario from one file and refuses the same bad values.
No rclpy here.
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from .table import SPECS
from ..core.delay import DelayModel
from ..core.laws import ControllerGains, Law
from ..core.model import ArmParameters
from ..core.reference import SinusoidReference
from ..core.scenario import ControllerConfig, PlantConfig
from ..interface import CONTROLLER_NODE, PLANT_NODE


class ConfigError(ValueError):
    """A params file or parameter value that cannot be used."""


def defaults(node: str) -> dict[str, Any]:
    """Return the default parameter values of a node."""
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
        delay=DelayModel(delay=merged['command_delay'],
                         miss_probability=merged['command_miss_probability'],
                         seed=merged['command_miss_seed']),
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
