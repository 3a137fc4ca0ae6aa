"""URDF robots in the plant and controller nodes, in-process: params files, a fake plant.

`ur5_params` writes the shipped UR5 scenario (config/ur5.yaml) with a few values changed (a
short run, law (16) by default), for the nodes (`--params-file`) and for `load_scenario`, so a
test compares the nodes with exactly what dsmc_sim runs. `FakePlantDescription` publishes what
a plant publishes about its robot: robot_description and its initial parameter record.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from dsmc_ros.interface import (
    description_sha256, PLANT_PARAMETER_CHANGES, ROBOT_DESCRIPTION_SHA256)
from dsmc_ros.nodes.authentication import NodeKey, PLANT_PARAMETERS
from dsmc_ros.nodes.parameter_record import ParameterRecord
from dsmc_ros.nodes.robot_description import DESCRIPTION_QOS
from harness.paths import CONFIG, PAPER_ARM_URDF, UR5_URDF
from rclpy.node import Node
from std_msgs.msg import String
import yaml

UR5_TEXT = UR5_URDF.read_text()
PAPER_ARM_TEXT = PAPER_ARM_URDF.read_text()
UR5_PARAMS = CONFIG / 'ur5.yaml'
UR5_SAMPLE_TIME = 1e-3
"""Ts of config/ur5.yaml [s]."""


def ur5_params(folder: Path, plant: dict[str, Any] | None = None,
               controller: dict[str, Any] | None = None, name: str = 'ur5.yaml') -> Path:
    """Write config/ur5.yaml with changes to `folder`; return its path.

    Defaults changed: 0.3 s with the 2 kg payload at 0.15 s, law (16) (dsmc: the nominal
    model from the plant's robot_description). `plant`, `controller`: more values.
    """
    data = yaml.safe_load(UR5_PARAMS.read_text())
    data['dsmc_plant']['ros__parameters'].update(
        {'duration': 0.3, 'mass_change_time': 0.15, **(plant or {})})
    data['dsmc_controller']['ros__parameters'].update({'law': 'dsmc', **(controller or {})})
    path = folder / name
    path.write_text(yaml.safe_dump(data))
    return path


def ur5_section(node: str) -> dict[str, Any]:
    """Return a node's values of config/ur5.yaml."""
    return dict(yaml.safe_load(UR5_PARAMS.read_text())[node]['ros__parameters'])


class FakePlantDescription:
    """What a plant publishes about its robot: robot_description and its parameter record.

    Published from `node` (named like the plant for the controller to take it), transient
    local as the plant does. The record holds `values` (default: a URDF plant's
    robot_description_file and g) and the text's SHA-256 (or `record_sha256`).
    """

    def __init__(self, node: Node, text: str, values: dict[str, Any] | None = None,
                 record_sha256: str | None = None, key: NodeKey | None = None) -> None:
        self.publisher = node.create_publisher(String, 'robot_description', DESCRIPTION_QOS)
        values = {'robot_description_file': str(UR5_URDF), 'g': 9.81} if values is None else (
            values)
        self.record = ParameterRecord(
            node, PLANT_PARAMETER_CHANGES, key or NodeKey(None), PLANT_PARAMETERS, 1e-3,
            values, {ROBOT_DESCRIPTION_SHA256: description_sha256(text)
                     if record_sha256 is None else record_sha256})
        self.publisher.publish(String(data=text))

    def publish(self, text: str) -> None:
        """Publish another text (a plant whose robot changed)."""
        self.publisher.publish(String(data=text))


def torques(sample: int, limits: tuple[float, ...]) -> tuple[float, ...]:
    """Return a torque for sample k: different per joint and sample, within the limits."""
    return tuple(0.3 * limit * math.sin(0.7 * sample + joint)
                 for joint, limit in enumerate(limits))
