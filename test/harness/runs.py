"""Short closed-loop runs for the visual layer's tests: the paper's arm and the UR5 (no ROS).

`paper_run` is config/paper.yaml cut short, its payload change moved into the run;
`ur5_run` the UR5 on sinusoids at all six joints with 2 kg picked up at tool0 (the scenario of
test_robot_simulation); `ur5_dh` Universal Robots' own forward kinematics of the UR5.
"""
from __future__ import annotations

from dataclasses import replace
import math

from dsmc_ros.core.laws import ControllerGains, Law
from dsmc_ros.core.record import Trajectory
from dsmc_ros.core.reference import SinusoidReference
from dsmc_ros.core.robot_model import load_urdf_model, MassChange, PointPayload, RobotModel
from dsmc_ros.core.scenario import ControllerConfig, PlantConfig
from dsmc_ros.core.simulation import simulate
from dsmc_ros.core.two_link_arm import ArmParameters
from dsmc_ros.params import load_scenario
from harness.paths import PAPER, UR5_URDF
import numpy as np

UR5_REFERENCE = SinusoidReference(offset=(0.0, -1.2, 1.2, -1.5, -1.57, 0.0),
                                  amplitude=(0.3,) * 6, frequency=(0.5, 0.4, 0.5, 0.6, 0.5, 0.7),
                                  phase=(0.0, 1.0, 2.0, 3.0, 4.0, 5.0))
UR5_ETA = (30.0, 60.0, 30.0, 4.0, 2.5, 0.25)


def paper_run(duration: float = 1.0, change_time: float = 0.5) -> tuple[Trajectory, PlantConfig]:
    """Return config/paper.yaml run offline for `duration` s, the payload change at change_time."""
    plant, controller = load_scenario(PAPER)
    plant = replace(plant, duration=duration, mass_change_time=change_time)
    return simulate(plant, controller).trajectory, plant


def ur5_model() -> RobotModel:
    """Return config/robots/ur5.urdf under pinocchio."""
    return load_urdf_model(UR5_URDF)


def ur5_run(robot: RobotModel, duration: float = 1.0,
            change_time: float = 0.5) -> tuple[Trajectory, PlantConfig]:
    """Return the UR5 at Ts = 1 ms on sinusoids, law (28), 2 kg at tool0 at change_time."""
    position, velocity, _ = UR5_REFERENCE.evaluate(0.0)
    plant = PlantConfig(
        joints=robot.joint_names, arm=ArmParameters(), sample_time=1e-3, substeps=1,
        initial_position=tuple(position.tolist()), initial_velocity=tuple(velocity.tolist()),
        duration=duration, mode='lockstep', command_timeout=1.0, mass_change_time=change_time,
        mass_change_m1=1.0, mass_change_m2=1.0, torque_limit=math.inf, robot=robot,
        mass_change=MassChange(payloads=(PointPayload('tool0', 2.0),)))
    gains = ControllerGains(law=Law.MODEL_FREE_DSMC, eta_eq=UR5_ETA, eta_sm=UR5_ETA,
                            epsilon=(0.01,) * 6, lambdas=(-0.7,) * 6,
                            torque_limit=robot.effort_limits)
    controller = ControllerConfig(joints=robot.joint_names, gains=gains, sample_time=1e-3,
                                  reference=UR5_REFERENCE, nominal=robot, state_timeout=1.0)
    return simulate(plant, controller).trajectory, plant


# Universal Robots' DH parameters of the UR5 ("DH Parameters for calculations of kinematics
# and dynamics"), the source config/robots/ur5.urdf cites.
UR5_D = (0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823)
UR5_A = (0.0, -0.425, -0.39225, 0.0, 0.0, 0.0)
UR5_ALPHA = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)


def ur5_dh(q):
    """Return UR's forward kinematics T_0^6(q), A_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)."""
    pose = np.eye(4)
    for angle, d, a, alpha in zip(q, UR5_D, UR5_A, UR5_ALPHA):
        c, s, ca, sa = math.cos(angle), math.sin(angle), math.cos(alpha), math.sin(alpha)
        pose = pose @ np.array([[c, -s * ca, s * sa, a * c], [s, c * ca, -c * sa, a * s],
                                [0.0, sa, ca, d], [0.0, 0.0, 0.0, 1.0]])
    return pose
