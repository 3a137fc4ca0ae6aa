"""Bags of a simulated run of any arm, as the run's nodes publish and sign them (no ROS).

`write_robot_bag` runs `simulate` and writes what a recorder of that run holds: the plant's
joint_states (state k with the torque held over [t_k-1, t_k)), its mass_change events (m1, m2
for the closed form; the change's `links` / `payload` values for a URDF arm), both nodes'
initial parameter records (the plant's with `robot_description_sha256`), and the texts on
robot_description, a stranger's among them if asked. Signed with the run key, as dsmc_ros.runkey
signs them; the texts cannot carry a tag.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
import hashlib
import json
from pathlib import Path
from typing import Any

from dsmc_ros.core.scenario import ControllerConfig, PlantConfig
from dsmc_ros.core.simulation import simulate
from dsmc_ros.core.two_link_arm import TwoLinkArm
from dsmc_ros.runkey import purpose, Tagger
import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types
JOINT_STATE = 'sensor_msgs/msg/JointState'
DIAGNOSTICS = 'diagnostic_msgs/msg/DiagnosticArray'
STRING = 'std_msgs/msg/String'


def sha256(text: str) -> str:
    return hashlib.sha256(text.encode('utf-8')).hexdigest()


def _stamp(seconds: float):
    nanoseconds = round(seconds * 1e9)
    return T['builtin_interfaces/msg/Time'](sec=nanoseconds // 10**9,
                                            nanosec=nanoseconds % 10**9)


def _diagnostics(seconds: float, name: str, message: str, values: Mapping[str, str]):
    status = T['diagnostic_msgs/msg/DiagnosticStatus'](
        level=0, name=name, message=message, hardware_id='dsmc_ros',
        values=[T['diagnostic_msgs/msg/KeyValue'](key=key, value=value)
                for key, value in values.items()])
    return T[DIAGNOSTICS](header=T['std_msgs/msg/Header'](stamp=_stamp(seconds), frame_id=''),
                          status=[status])


def _mass_values(plant: PlantConfig, change: bool) -> dict[str, str]:
    """Return the values of a mass_change event: masses (closed form) or the change (URDF)."""
    model = plant.model
    if isinstance(model, TwoLinkArm):
        params = model.with_mass_change(plant.scheduled_change).params if change else (
            model.params)
        return {'m1': repr(params.m1), 'm2': repr(params.m2)}
    if not change:
        return {'links': '[]', 'payload': '[]'}
    return plant.scheduled_change.to_values()


def write_robot_bag(path: Path, plant: PlantConfig, controller: ControllerConfig,
                    plant_values: Mapping[str, Any], text: str, key: bytes,
                    texts: Sequence[str] | None = None, record_sha256: bool = True) -> Any:
    """Write the bag of the run of `plant` and `controller`; return simulate's result.

    Args:
        path: The bag directory to create.
        plant: The plant (its mass change at mass_change_time is in the run).
        controller: The controller.
        plant_values: Parameter values of the plant's initial record (besides sample_time
            and the SHA-256), e.g. its robot_description_file.
        text: The URDF text the plant publishes (its SHA-256 goes into the record).
        key: The run key the plant and controller sign with.
        texts: The robot_description messages in bag order (default: just `text`).
        record_sha256: Put robot_description_sha256 into the plant's record.

    """
    result = simulate(plant, controller)
    trajectory = result.trajectory
    tagger = Tagger(key)
    sample_time = plant.sample_time
    joints = list(plant.joints)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        topics = {
            name: writer.add_connection(name, msgtype, typestore=STORE)
            for name, msgtype in (('/joint_states', JOINT_STATE),
                                  ('/dsmc_plant/mass_change', DIAGNOSTICS),
                                  ('/dsmc_plant/parameter_changes', DIAGNOSTICS),
                                  ('/dsmc_controller/parameter_changes', DIAGNOSTICS),
                                  ('/robot_description', STRING))}
        clock = iter(range(1_700_000_000_000_000_000, 1_800_000_000_000_000_000, 1000))

        def write(topic: str, message: Any, role: str | None) -> None:
            if role is not None:
                tagger.sign(purpose(topic.lstrip('/'), role), message)
            writer.write(topics[topic], next(clock),
                         STORE.serialize_cdr(message, message.__msgtype__))

        for published in (texts if texts is not None else [text]):
            write('/robot_description', T[STRING](data=published), None)
        record = {'sample': '0', 'sample_time': json.dumps(sample_time),
                  **{name: json.dumps(value) for name, value in plant_values.items()}}
        if record_sha256:
            record['robot_description_sha256'] = json.dumps(sha256(text))
        write('/dsmc_plant/parameter_changes',
              _diagnostics(0.0, 'dsmc_plant/parameters', 'initial', record), 'plant')
        controller_record = {
            'sample': '0', 'joints': json.dumps(joints), 'sample_time': json.dumps(sample_time),
            'lambda': json.dumps(list(controller.gains.per_joint(len(joints)).lambdas)),
            'epsilon': json.dumps(controller.gains.layer_width),
            **{f'reference_{name}': json.dumps(list(getattr(controller.reference, name)))
               for name in ('offset', 'amplitude', 'frequency', 'phase')}}
        write('/dsmc_controller/parameter_changes', _diagnostics(
            0.0, 'dsmc_controller/parameters', 'initial', controller_record), 'controller')
        write('/dsmc_plant/mass_change', _diagnostics(0.0, 'dsmc_plant/payload', 'mass', {
            **_mass_values(plant, False), 'source': 'initial', 'sample': '0'}), 'plant')
        change = plant.mass_change_sample
        count = len(trajectory.t)
        for k in range(count + 1):
            if k == change:
                write('/dsmc_plant/mass_change', _diagnostics(
                    k * sample_time, 'dsmc_plant/payload', 'mass',
                    {**_mass_values(plant, True), 'source': 'scheduled', 'sample': str(k)}),
                    'plant')
            state = result.final_state if k == count else (*trajectory.q[k], *trajectory.dq[k])
            tau = trajectory.tau[k - 1] if k > 0 else np.zeros(len(joints))
            n = len(joints)
            message = T[JOINT_STATE](
                header=T['std_msgs/msg/Header'](stamp=_stamp(k * sample_time), frame_id=''),
                name=joints, position=np.array(state[:n], dtype=np.float64),
                velocity=np.array(state[n:], dtype=np.float64),
                effort=np.array(tau, dtype=np.float64))
            write('/joint_states', message, 'plant')
    return result


def shortened(plant: PlantConfig, duration: float, change: float) -> PlantConfig:
    """Return the plant with another duration and mass change time [s]."""
    return replace(plant, duration=duration, mass_change_time=change)
