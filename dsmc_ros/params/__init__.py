"""Node parameters: the one table, params-file loading, and parameter values as text (no rclpy).

The names most callers need are re-exported here: `load_scenario`, `load_params_file`,
`ConfigError`, the builders of the scenario objects and the tables.
"""
from .files import (
    ConfigError, controller_config, controller_gains, defaults, load_params_file,
    load_scenario, nominal_from, plant_config, reference_from, validate)
from .spec import ParameterSpec
from .table import (
    CONTROLLER_PARAMETERS, DEFAULT_JOINTS, MODES, PAPER_INITIAL_VELOCITY, PLANT_PARAMETERS,
    SPECS)

__all__ = [
    'CONTROLLER_PARAMETERS', 'ConfigError', 'DEFAULT_JOINTS', 'MODES', 'PAPER_INITIAL_VELOCITY',
    'PLANT_PARAMETERS', 'ParameterSpec', 'SPECS', 'controller_config', 'controller_gains',
    'defaults', 'load_params_file', 'load_scenario', 'nominal_from', 'plant_config',
    'reference_from', 'validate',
]
