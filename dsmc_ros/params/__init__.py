"""Node parameters: the one table, params-file loading, and parameter values as text (no rclpy).

The names most callers need are re-exported here: `load_scenario`, `load_params_file`,
`check_node_arguments` (the nodes' check of their command line), `ConfigError`, the builders
of the scenario objects (`plant_config`, `controller_config`, `robot_defaults`), the text a
plant publishes on robot_description (`robot_description_text`) and the tables.
"""
from .arguments import check_node_arguments
from .configs import robot_defaults
from .files import (
    build_scenario, controller_config, controller_gains, defaults, load_params_file,
    load_scenario, node_values, NODES, nominal_from, plant_config, reference_from, validate)
from .rcl_params import ConfigError
from .robots import robot_description_text
from .spec import ParameterSpec
from .table import (
    CONTROLLER_PARAMETERS, DEFAULT_JOINTS, MODES, PAPER_INITIAL_VELOCITY, PLANT_PARAMETERS,
    RCLPY_PARAMETERS, RECORDER_PARAMETERS, SPECS)

__all__ = [
    'CONTROLLER_PARAMETERS', 'ConfigError', 'DEFAULT_JOINTS', 'MODES', 'NODES',
    'PAPER_INITIAL_VELOCITY', 'PLANT_PARAMETERS', 'ParameterSpec', 'RCLPY_PARAMETERS',
    'RECORDER_PARAMETERS', 'SPECS', 'build_scenario', 'check_node_arguments',
    'controller_config', 'controller_gains', 'defaults', 'load_params_file', 'load_scenario',
    'node_values', 'nominal_from', 'plant_config', 'reference_from', 'robot_defaults',
    'robot_description_text', 'validate',
]
