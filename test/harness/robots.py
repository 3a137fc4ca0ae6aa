"""URDF robots in the plant and controller nodes, in-process: scenarios, nodes, a fake plant.

Until the parameter table knows `robot_description` (the params loader's part of issue 16),
a URDF robot reaches the nodes through their configuration builders: `urdf_plant` and
`urdf_controller` make node classes whose `_configure` takes every setting the parameters give
(sample time, duration, mode, ...) from the loader's `plant_config` / `controller_config` and
puts the robot, its joints, initial state, limits, gains and reference of a Python scenario in.
That is the nodes' seam to their configuration: the code under test is the node's, exactly
as it runs with a configuration the loader built. `ur5_scenario` is the UR5 of
benchmarks/robot_model_speed.py (all six joints on sinusoids, per-joint gains, 2 kg at tool0).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
import math
from typing import Any

from dsmc_ros.core.laws import ControllerGains, Law
from dsmc_ros.core.model import ArmParameters
from dsmc_ros.core.reference import SinusoidReference
from dsmc_ros.core.robot_model import load_urdf_model, MassChange, PointPayload, RobotModel
from dsmc_ros.core.scenario import ControllerConfig, PlantConfig
from dsmc_ros.interface import PLANT_PARAMETER_CHANGES, ROBOT_DESCRIPTION_SHA256
from dsmc_ros.nodes.authentication import NodeKey, PLANT_PARAMETERS
from dsmc_ros.nodes.controller import DsmcController
from dsmc_ros.nodes.parameter_record import ParameterRecord
from dsmc_ros.nodes.plant import DsmcPlant
from dsmc_ros.nodes.robot_description import DESCRIPTION_QOS, description_sha256
from dsmc_ros.params import controller_config, plant_config
from harness.paths import PAPER_ARM_URDF, UR5_URDF
from rclpy.node import Node
from std_msgs.msg import String

UR5_TEXT = UR5_URDF.read_text()
PAPER_ARM_TEXT = PAPER_ARM_URDF.read_text()
UR5_REFERENCE = SinusoidReference(
    offset=(0.0, -1.2, 1.2, -1.5, -1.57, 0.0), amplitude=(0.3,) * 6,
    frequency=(0.5, 0.4, 0.5, 0.6, 0.5, 0.7), phase=(0.0, 1.0, 2.0, 3.0, 4.0, 5.0))
"""All six joints on sinusoids around a bent pose [rad, Hz] (benchmarks/robot_model_speed.py)."""
UR5_ETA = (30.0, 60.0, 30.0, 4.0, 2.5, 0.25)
"""eta_eq = eta_sm per joint [N m]."""
SCENARIO_CONTROLLER_PARAMETERS = ('joints', 'torque_limit', 'lambda', 'reference_offset',
                                  'reference_amplitude', 'reference_frequency',
                                  'reference_phase')
"""What a `urdf_controller` takes from its scenario, not from the parameters (they are two
joints long in the parameter table of today)."""


def ur5_scenario(law: Law = Law.DSMC, sample_time: float = 1e-3, duration: float = 0.3,
                 mass_change_time: float = 0.15,
                 robot: RobotModel | None = None) -> tuple[PlantConfig, ControllerConfig]:
    """Return the UR5 scenario: the plant and the controller as dsmc_sim would run them."""
    robot = robot or load_urdf_model(UR5_TEXT)
    position, velocity, _ = UR5_REFERENCE.evaluate(0.0)
    plant = PlantConfig(
        joints=robot.joint_names, arm=ArmParameters(), sample_time=sample_time, substeps=1,
        initial_position=tuple(position.tolist()), initial_velocity=tuple(velocity.tolist()),
        duration=duration, mode='lockstep', command_timeout=0.5,
        mass_change_time=mass_change_time, mass_change_m1=1.0, mass_change_m2=1.0,
        torque_limit=robot.effort_limits, robot=robot,  # type: ignore[arg-type]
        mass_change=MassChange(payloads=(PointPayload('tool0', 2.0),)))
    gains = ControllerGains(law=law, eta_eq=UR5_ETA, eta_sm=UR5_ETA, epsilon=(0.01,) * 6,
                            lambdas=(-0.7,) * 6, torque_limit=robot.effort_limits)
    controller = ControllerConfig(joints=robot.joint_names, gains=gains,
                                  sample_time=sample_time, reference=UR5_REFERENCE,
                                  nominal=robot, state_timeout=1.0)
    return plant, controller


def paper_arm_scenario(duration: float = 0.3) -> tuple[PlantConfig, ControllerConfig]:
    """Return the paper's scenario with its arm from config/robots/paper_arm.urdf."""
    from dsmc_ros.params import load_scenario
    from harness.paths import PAPER
    robot = load_urdf_model(PAPER_ARM_TEXT)
    plant, controller = load_scenario(PAPER)
    return (replace(plant, robot=robot, duration=duration, mass_change_time=duration / 2),
            replace(controller, nominal=robot))


def urdf_plant(scenario: PlantConfig, text: str) -> type[DsmcPlant]:
    """Return a plant node class that runs `scenario`'s robot, publishing `text` as its URDF.

    Everything else comes from the node's parameters, as the loader builds it.
    """

    class UrdfPlant(DsmcPlant):
        """DsmcPlant with the scenario's robot."""

        def _configure(self, values: Mapping[str, Any]) -> PlantConfig:
            return replace(plant_config({k: v for k, v in values.items()
                                         if k not in ('joints', 'initial_position',
                                                      'initial_velocity', 'torque_limit')}),
                           robot=scenario.robot, joints=scenario.joints,
                           initial_position=scenario.initial_position,
                           initial_velocity=scenario.initial_velocity,
                           torque_limit=scenario.torque_limit,
                           mass_change=scenario.mass_change)

        def _describe(self, values: Mapping[str, Any]) -> str:
            return text

    return UrdfPlant


def urdf_controller(scenario: ControllerConfig, source: str = 'topic') -> type[DsmcController]:
    """Return a controller node class of `scenario`'s joints, gains and reference.

    `source` is where its nominal model comes from: 'topic' (the plant's robot_description,
    handed to `_configure` as `plant_robot`) or 'parameter' (the scenario's nominal).
    """

    class UrdfController(DsmcController):
        """DsmcController with the scenario's joints, gains and reference."""

        def _nominal_source(self, values: Mapping[str, Any]) -> str:
            return source

        def _configure(self, values: Mapping[str, Any],
                       plant_robot: RobotModel | None = None) -> ControllerConfig:
            base = controller_config({k: v for k, v in values.items()
                                      if k not in SCENARIO_CONTROLLER_PARAMETERS})
            return replace(base, joints=scenario.joints, gains=scenario.gains,
                           reference=scenario.reference,
                           nominal=scenario.nominal if plant_robot is None else plant_robot)

    return UrdfController


class FakePlantDescription:
    """What a plant publishes about its robot: robot_description and its parameter record.

    Published from `node` (named like the plant for the controller to take it), transient
    local as the plant does.
    """

    def __init__(self, node: Node, text: str, gravity: float = 9.81,
                 record_sha256: str | None = None, key: NodeKey | None = None) -> None:
        self.publisher = node.create_publisher(String, 'robot_description', DESCRIPTION_QOS)
        self.record = ParameterRecord(
            node, PLANT_PARAMETER_CHANGES, key or NodeKey(None), PLANT_PARAMETERS, 1e-3,
            {'g': gravity}, {ROBOT_DESCRIPTION_SHA256: description_sha256(text)
                             if record_sha256 is None else record_sha256})
        self.publisher.publish(String(data=text))

    def publish(self, text: str) -> None:
        """Publish another text (a plant whose robot changed)."""
        self.publisher.publish(String(data=text))


def torques(sample: int, limits: tuple[float, ...]) -> tuple[float, ...]:
    """Return a torque for sample k: different per joint and sample, within the limits."""
    return tuple(0.3 * limit * math.sin(0.7 * sample + joint)
                 for joint, limit in enumerate(limits))
