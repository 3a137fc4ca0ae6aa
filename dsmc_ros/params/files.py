"""ROS 2 params YAML files, validated against the parameter table, and the scenario they hold.

The offline simulator, the sweep, the analysis and dsmc_bringup read a params file with
`load_params_file` / `load_scenario`; the nodes check their command line with the same code
(`dsmc_ros.params.arguments.check_node_arguments`), so every entry point runs the same
scenario from one file and refuses the same bad values with the same one-line message.

A file is read as rcl reads it (`dsmc_ros.params.rcl_params`), and each node gets the values
rclpy would give it. Every value is checked against the node's table (`node_values`):

- a name in the node's own section must be one of its parameters or one rclpy declares
  itself (``use_sim_time``, ``start_type_description_service``, ``qos_overrides.*``); a name
  in a wildcard section (``/**``) must be a parameter of some dsmc node (the others ignore
  it) or rclpy's;
- an integer where a double is expected is that double (``m1: 1`` is 1.0, ``lambda: [0, 0]``
  is [0.0, 0.0]); a list that mixes integers and doubles is refused, as rcl refuses it;
- a double where an integer is expected, a value out of range, a string for a number: refused.

No rclpy here.
"""
from __future__ import annotations

from collections.abc import Mapping
import difflib
from pathlib import Path
from typing import Any, Final

from .configs import (  # noqa: F401 (the builders are re-exported from here)
    controller_config, controller_gains, GENERAL_CHANGE_PARAMETERS, nominal_from,
    NOMINAL_PARAMETERS, PAPER_ARM_PARAMETERS, plant_config, reference_from)
from .rcl_params import (
    ConfigError, is_wildcard, ParameterSet, read_params_file, section_matches)
from .spec import ParameterSpec
from .table import (
    joint_constraint_spec, NOMINAL_MODELS, RCLPY_PARAMETER_PREFIXES, RCLPY_SPECS, SPECS)
from ..core.scenario import ControllerConfig, PlantConfig
from ..interface import CONTROLLER_NODE, PLANT_NODE, RECORDER_NODE

NODES: Final = (PLANT_NODE, CONTROLLER_NODE, RECORDER_NODE)
"""The dsmc nodes, in the order their parameters are checked."""


def defaults(node: str) -> dict[str, Any]:
    """Return the default parameter values of a node."""
    return {name: spec.default for name, spec in SPECS[node].items()}


def spec_of(node: str, name: str) -> ParameterSpec | None:
    """Return the spec of a node's parameter: its table's, or a controller's joint constraint."""
    spec = SPECS[node].get(name)
    if spec is None and node == CONTROLLER_NODE:
        spec = joint_constraint_spec(name)
    return spec


def widened(node: str, name: str, value: Any) -> Any:
    """Return a checked value as the node holds it: ints widened to floats where floats are due."""
    spec = spec_of(node, name)
    assert spec is not None
    kind = spec.kind
    if spec.per_joint:
        return float(value) if isinstance(value, (int, float)) else [float(v) for v in value]
    if kind == 'float':
        return float(value)
    if kind == 'float_list':
        return [float(v) for v in value]
    if kind == 'str_list':
        return list(value)
    return value


def validate(node: str, values: Mapping[str, Any]) -> dict[str, Any]:
    """Check values of a node's parameters; return them with ints widened to floats.

    Raises:
        ConfigError: With the reason of the first bad value (unknown names included).

    """
    specs = SPECS[node]
    clean: dict[str, Any] = {}
    for name, value in values.items():
        spec = spec_of(node, name)
        if spec is None:
            raise ConfigError(f'{node} has no parameter {name!r}{_did_you_mean(name, specs)}')
        reason = spec.check(value)
        if reason:
            raise ConfigError(reason)
        clean[name] = widened(node, name, value)
    return clean


def _did_you_mean(name: str, names: Any) -> str:
    close = difflib.get_close_matches(name, list(names), n=1, cutoff=0.75)
    return f' (did you mean {close[0]!r}?)' if close else ''


def is_rclpy_parameter(name: str) -> bool:
    """Return True for a parameter rclpy declares on every node (or for QoS overrides)."""
    return name in RCLPY_SPECS or name.startswith(RCLPY_PARAMETER_PREFIXES)


def _known_to_some_node(name: str) -> bool:
    return is_rclpy_parameter(name) or any(name in specs for specs in SPECS.values()) or (
        joint_constraint_spec(name) is not None)


def node_values(parameters: ParameterSet, node: str,
                fully_qualified_name: str | None = None) -> dict[str, Any]:
    """Check the values rclpy would give `node`; return its table's values, ints widened.

    Args:
        parameters: The sections of the params files and overrides, in rcl's order.
        node: A dsmc node name (a key of SPECS).
        fully_qualified_name: The node's name as rclpy matches sections against it
            (default ``/<node>``: the root namespace, where dsmc_sim and dsmc_bringup run it).

    Raises:
        ConfigError: One line: where the bad value is, the node, and why.
    """
    specs = SPECS[node]
    fully_qualified_name = fully_qualified_name or '/' + node
    for section, assignments in parameters.matching(fully_qualified_name):
        for name, assignment in assignments.items():
            if spec_of(node, name) is not None or is_rclpy_parameter(name):
                continue
            if not is_wildcard(section):
                raise ConfigError(f'{assignment.origin}: {node} has no parameter {name!r}'
                                  f'{_did_you_mean(name, [*specs, *RCLPY_SPECS])}')
            if not _known_to_some_node(name):
                every = [n for table in SPECS.values() for n in table] + list(RCLPY_SPECS)
                raise ConfigError(
                    f'{assignment.origin}: no dsmc node has a parameter {name!r} (section '
                    f'{section!r}){_did_you_mean(name, every)}')
    values: dict[str, Any] = {}
    for name, (assignment, _) in parameters.effective(fully_qualified_name).items():
        spec = spec_of(node, name) or RCLPY_SPECS.get(name)
        if spec is None:
            continue  # qos_overrides.*, or another dsmc node's parameter in a wildcard section
        reason = spec.check(assignment.value)
        if reason:
            raise ConfigError(f'{assignment.origin}: {node}: {reason}')
        if name not in RCLPY_SPECS:
            values[name] = widened(node, name, assignment.value)
    return values


def load_params_file(path: str | Path) -> dict[str, dict[str, Any]]:
    """Read a ROS 2 params YAML file into {node name: {parameter: value}} (values unchecked).

    Each dsmc node gets the values rclpy gives it in the root namespace: of every section that
    matches it (``node:``, ``/node:``, ``/**:``, ``/**/node:``, ``*:``), later sections over
    earlier ones; names of a wildcard section that are not the node's are left out.

    Raises:
        ConfigError: If the file cannot be read or is not a params file rcl accepts.

    """
    parameters = read_params_file(path)
    nodes: dict[str, dict[str, Any]] = {}
    for node in NODES:
        nodes[node] = {
            name: assignment.value
            for name, (assignment, section) in parameters.effective('/' + node).items()
            if spec_of(node, name) is not None or not is_wildcard(section)}
    return nodes


def check_sections(parameters: ParameterSet, nodes: tuple[str, ...] = NODES) -> None:
    """Refuse a section that applies to none of `nodes` in the root namespace.

    dsmc_sim and dsmc_bringup run exactly these nodes, there; a section for any other name
    (a typo, another namespace) would be silently ignored.

    Raises:
        ConfigError: Naming the section and where it starts.
    """
    names = ['/' + node for node in nodes]
    for section in parameters.sections:
        if not any(section_matches(section, name) for name in names):
            origin = parameters.first_origin[section]
            close = difflib.get_close_matches(section.rsplit('/', 1)[-1], list(nodes), n=1)
            hint = f' (did you mean {close[0]!r}?)' if close else ''
            raise ConfigError(
                f'{origin}: section {section!r} applies to none of the nodes '
                f'{", ".join(names)}{hint}')


def check_nodes_agree(where: str | Path, plant: PlantConfig,
                      controller: ControllerConfig) -> None:
    """Raise ConfigError (naming `where`) unless both nodes have one sample time and joint list.

    A plant and a controller on different Ts or joints would never pair a command with a state.
    """
    if plant.sample_time != controller.sample_time:
        raise ConfigError(
            f'{where}: sample_time differs between {PLANT_NODE} ({plant.sample_time}) and '
            f'{CONTROLLER_NODE} ({controller.sample_time})')
    if len(plant.joints) != len(controller.joints):
        raise ConfigError(
            f'{where}: the joint counts differ: {PLANT_NODE} has {len(plant.joints)} '
            f'({", ".join(plant.joints)}), {CONTROLLER_NODE} {len(controller.joints)} '
            f'({", ".join(controller.joints)})')
    if plant.joints != controller.joints:
        raise ConfigError(
            f'{where}: joints differ between {PLANT_NODE} ({", ".join(plant.joints)}) and '
            f'{CONTROLLER_NODE} ({", ".join(controller.joints)})')


def _refuse_given(path: str | Path, node: str, given: Mapping[str, Any],
                  names: tuple[str, ...], why: str) -> None:
    """Refuse a params file that sets any of `names` (they do not apply, `why`)."""
    found = [name for name in names if name in given]
    if found:
        raise ConfigError(f'{path}: {node}: {", ".join(found)} {why}')


def check_file_values(path: str | Path, values: Mapping[str, Mapping[str, Any]],
                      plant: PlantConfig) -> None:
    """Refuse parameters a params file sets for another kind of robot or change.

    For a URDF plant the paper's m1, m2, l1, l2, mass_change_m1, mass_change_m2; for the
    closed form mass_change_m1/m2 beside the general change that replaces them; for a
    nominal_model robot_description the closed form's nominal_m1 ... nominal_l2.
    """
    plant_values = values.get(PLANT_NODE, {})
    if plant.robot is not None:
        _refuse_given(path, PLANT_NODE, plant_values, PAPER_ARM_PARAMETERS,
                      "are the paper's closed-form arm's: a URDF arm takes its masses from the "
                      'URDF and its payload change from mass_change_links or payload_frame')
    elif any(name in plant_values for name in GENERAL_CHANGE_PARAMETERS):
        _refuse_given(path, PLANT_NODE, plant_values, ('mass_change_m1', 'mass_change_m2'),
                      'and mass_change_links / payload_frame both set the payload change: '
                      'give one of them')
    controller_values = values.get(CONTROLLER_NODE, {})
    if controller_values.get('nominal_model') == NOMINAL_MODELS[1]:
        _refuse_given(path, CONTROLLER_NODE, controller_values, NOMINAL_PARAMETERS,
                      "are the closed-form nominal model's: nominal_model robot_description "
                      'takes the masses and lengths from the URDF')


def build_scenario(path: str | Path, values: Mapping[str, Mapping[str, Any]]
                   ) -> tuple[PlantConfig, ControllerConfig]:
    """Build and cross-check the plant and controller of a params file's values.

    Raises:
        ConfigError: One line starting with `path`: a URDF that cannot be read or is refused,
            vectors of the wrong length, unknown payload links, joints or sample times that
            disagree, parameters of the other kind of robot.
    """
    try:
        plant = plant_config(values.get(PLANT_NODE, {}))
        check_file_values(path, values, plant)
        controller = controller_config(values.get(CONTROLLER_NODE, {}), plant.model,
                                       dict(plant.locked_joints))
    except ConfigError as error:
        text = str(error)
        raise ConfigError(text if text.startswith(f'{path}:') else f'{path}: {text}') from None
    check_nodes_agree(path, plant, controller)
    return plant, controller


def load_scenario(path: str | Path) -> tuple[PlantConfig, ControllerConfig]:
    """Read and check a params file; return the plant and controller configurations.

    Every section must apply to a dsmc node (`check_sections`) and every value of the three
    nodes must pass `node_values`, so what this accepts, dsmc_bringup's nodes accept. The
    robot and the cross-checks are `build_scenario`'s.

    Raises:
        ConfigError: One line naming the file (and line) and the reason: a bad or unknown
            value, a section for no dsmc node, a robot or payload that cannot be built, or
            plant and controller disagreeing on the sample time or the joints.

    """
    parameters = read_params_file(path)
    check_sections(parameters)
    values = {node: node_values(parameters, node) for node in NODES}
    return build_scenario(path, values)
