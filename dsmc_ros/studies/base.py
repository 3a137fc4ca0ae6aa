"""A study's base params file and the checks of what the study sets against its robot.

`base_values` reads the base file as dsmc_sim reads it and fills in the robot's defaults (a
URDF arm's joints, torque limits, initial state), so per-joint values are checked against its
joint count; it returns the plant's model too, against which `check_names` tries every link
and frame a study names (payload_frame, mass_change_links) when the file is loaded, naming the
key. `check_applies` refuses parameters that would change nothing for the base's robot.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from .parameters import study_error, StudyError, StudyParameter
from ..core.robot_model import (
    LinkMass, MassChange, PointPayload, RobotModel, RobotModelError, stack_models)
from ..interface import CONTROLLER_NODE, PLANT_NODE
from ..params import build_scenario, ConfigError, defaults, load_params_file, robot_defaults
from ..params import validate
from ..params.configs import NOMINAL_PARAMETERS, PAPER_ARM_PARAMETERS
from ..params.input_file import shown_path

NAMED_PARTS = ('payload_frame', 'mass_change_links')
"""Plant parameters that name links or frames of the robot (checked when a file is loaded)."""


def base_values(base: Path, path: Path) -> tuple[dict[str, dict[str, Any]], RobotModel]:
    """Return the base params file's values of both nodes over their defaults, and the arm.

    The file is checked as dsmc_sim checks it (`build_scenario`); the robot's defaults (a URDF
    arm's joints, torque limits, initial state) are filled in, so per-joint values can be
    checked against its joint count. A robot the batch simulator cannot run is refused, as is
    a URDF the loader refuses: one line naming the key `base` and the file.
    """
    try:
        nodes = load_params_file(base)
        given = {node: validate(node, nodes.get(node, {}))
                 for node in (PLANT_NODE, CONTROLLER_NODE)}
        plant, _ = build_scenario(shown_path(base), given)
        values = {}
        for node in (PLANT_NODE, CONTROLLER_NODE):
            merged = defaults(node)
            merged.update(given[node])
            for name, value in robot_defaults(node, merged, plant.model).items():
                if name not in given[node]:
                    merged[name] = value
            values[node] = merged
    except (ConfigError, ValueError) as error:
        raise study_error(path, 'base', ' '.join(str(error).split())) from None
    try:
        stack_models([plant.model])
    except RobotModelError as error:
        raise study_error(path, 'base', f'{shown_path(base)}: no batch dynamics for this '
                          f'arm ({error})') from None
    return values, plant.model


def check_names(path: Path, where: str, parameter: StudyParameter, value: Any,
                model: RobotModel) -> None:
    """Refuse a payload_frame or mass_change_links value that names no moving link or frame.

    Raises:
        StudyError: One line naming the file, the key and the link or frame.
    """
    if parameter.node != PLANT_NODE or parameter.name not in NAMED_PARTS or not value:
        return
    if parameter.name == 'payload_frame':
        change = MassChange(payloads=(PointPayload(str(value), 1.0),))
    else:
        change = MassChange(links=tuple(LinkMass(str(link)) for link in value))
    try:
        model.with_mass_change(change)
    except RobotModelError as error:
        raise study_error(path, where, f'{parameter.text}: {error}') from None


def check_applies(spec_path: Path, parameters: Sequence[StudyParameter],
                  values: Mapping[str, Mapping[str, Any]]) -> None:
    """Refuse a study parameter that would change nothing in the base's scenario.

    The paper's arm's m1 ... mass_change_m2 and nominal_m1 ... nominal_l2 on a URDF arm or a
    nominal model from a URDF; mass_change_m1/m2 when mass_change_links or payload_frame sets
    the change; a payload without payload_frame, link masses without mass_change_links.
    """
    plant, controller = values[PLANT_NODE], values[CONTROLLER_NODE]
    urdf = bool(plant['robot_description'] or plant['robot_description_file'])
    general = bool(plant['mass_change_links'] or plant['payload_frame'])
    for parameter in parameters:
        name = parameter.name
        if parameter.node == PLANT_NODE and urdf and name in PAPER_ARM_PARAMETERS:
            why = "is the paper's closed-form arm's; the base's arm is a URDF"
        elif parameter.node == PLANT_NODE and general and name in ('mass_change_m1',
                                                                   'mass_change_m2'):
            why = 'changes nothing: mass_change_links / payload_frame set the payload change'
        elif name in ('payload_mass', 'payload_offset') and not plant['payload_frame']:
            why = 'needs payload_frame (set it in the base file or in set)'
        elif name == 'mass_change_link_masses' and not plant['mass_change_links']:
            why = 'needs mass_change_links (set it in the base file or in set)'
        elif (parameter.node == CONTROLLER_NODE and name in NOMINAL_PARAMETERS
              and controller['nominal_model'] != 'closed_form'):
            why = ("is the closed-form nominal model's; the base has nominal_model "
                   'robot_description')
        else:
            continue
        raise StudyError(f'{spec_path}: {parameter.text} {why}')
