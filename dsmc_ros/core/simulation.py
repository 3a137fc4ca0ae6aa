"""Closed-loop simulation without ROS: the arm of eq. (29) under the paper's controller.

`ArmPlant` is the plant the plant node runs too: state, sample counter and the one-sample RK4
step, rebuilt when the masses change. `simulate` runs plant and controller sample by sample,
exactly in the order of the lockstep ROS loop (state k -> tau(k) -> integrate), so a lockstep run
through ROS reproduces it to the last bit. With a delay model (`PlantConfig.delay`: a command
delay or modelled misses, dsmc_ros.core.delay) the torque held over [t_k, t_k+1) is the one the
`CommandPipeline` gives, as in the plant node.
"""
from __future__ import annotations

from array import array
from collections.abc import Callable
from dataclasses import dataclass, replace
import math

import numpy as np

from .delay import CommandPipeline
from .integrator import ArmState, make_plant_step, PlantStep
from .laws import DiscreteSlidingModeController
from .model import ArmParameters
from .record import Event, Trajectory
from .scenario import ControllerConfig, PlantConfig

ProgressCallback = Callable[[int, int], None]
"""progress(samples_done, samples_total)."""


class ArmPlant:
    """The simulated arm: state at t_k = k Ts and the step to t_k+1.

    Attributes:
        config: The plant configuration it was built from.
        arm: Current physical parameters (masses change at run time).
        state: (q1, q2, dq1, dq2) at t_k [rad, rad/s].
        sample: k.

    """

    def __init__(self, config: PlantConfig) -> None:
        self.config = config
        self.state: ArmState = (*config.initial_position, *config.initial_velocity)
        self.sample = 0
        self.arm = config.arm
        self._step = make_plant_step(config.arm, config.sample_time, config.substeps)

    @property
    def time(self) -> float:
        """Simulation time t_k = k Ts [s]."""
        return self.sample * self.config.sample_time

    @property
    def finished(self) -> bool:
        """True once t_k has reached the configured duration."""
        return self.sample >= self.config.sample_count

    @property
    def mass_change_due(self) -> bool:
        """True at the sample where the scheduled payload change applies."""
        return self.sample == self.config.mass_change_sample

    def set_masses(self, m1: float, m2: float) -> None:
        """Change the point masses [kg] from the current sample on (validated, > 0)."""
        self.arm = self.arm.with_masses(m1, m2)
        self._step = make_plant_step(self.arm, self.config.sample_time, self.config.substeps)

    @property
    def step(self) -> PlantStep:
        """The current one-sample step function (changes with the masses)."""
        return self._step

    def set_state(self, state: ArmState, sample: int) -> None:
        """Jump to `state` at sample k = `sample` (used after a run of raw `step` calls)."""
        self.state = state
        self.sample = sample

    def advance(self, tau1: float, tau2: float) -> ArmState:
        """Hold (tau1, tau2) [N m] over [t_k, t_k+1); return the state at t_k+1."""
        self.state = self._step(*self.state, tau1, tau2)
        self.sample += 1
        return self.state


def make_controller(config: ControllerConfig) -> DiscreteSlidingModeController:
    """Return the paper's controller for a controller configuration."""
    return DiscreteSlidingModeController(
        gains=config.gains, nominal=config.nominal, sample_time=config.sample_time)


@dataclass(frozen=True)
class SimulationResult:
    """Output of `simulate`."""

    trajectory: Trajectory
    final_state: ArmState
    final_arm: ArmParameters


def simulate(
    plant_config: PlantConfig, controller_config: ControllerConfig,
    duration: float | None = None, progress: ProgressCallback | None = None,
    progress_every: int = 10_000,
) -> SimulationResult:
    """Run the closed loop for `duration` [s] (default: the plant's) and record every sample.

    Row k of the trajectory holds the state and reference at t_k, the torque held over
    [t_k, t_k+1) and sigma(k); N = round(duration / Ts) rows. Without a delay model the torque
    held is tau(k), the answer to state k; with one it is u(k) of dsmc_ros.core.delay.
    """
    if duration is not None:
        if not (math.isfinite(duration) and duration > 0.0):
            raise ValueError(f'duration must be finite and > 0, got {duration!r}')
        plant_config = replace(plant_config, duration=duration)
    plant = ArmPlant(plant_config)
    controller = make_controller(controller_config)
    sample_time = plant_config.sample_time
    total = plant_config.sample_count
    # The reference is open loop: evaluate it for k = -1..N at once (same formula the
    # controller node evaluates per sample at t = k Ts).
    times = np.arange(-1, total + 1) * sample_time
    reference, _, _ = controller_config.reference.evaluate(times)
    qd1_all = reference[:, 0].tolist()
    qd2_all = reference[:, 1].tolist()
    q1, q2, dq1, dq2 = plant.state
    controller.start((q1, q2), (dq1, dq2), (qd1_all[0], qd2_all[0]))
    events = [Event(0.0, 'mass', f'm1 = {plant.arm.m1:g} kg, m2 = {plant.arm.m2:g} kg',
                    {'m1': plant.arm.m1, 'm2': plant.arm.m2, 'source': 'initial'})]
    # One flat buffer of C doubles, (q1, q2, dq1, dq2, tau1, tau2, sigma1, sigma2) per sample:
    # the floats are freed as they are stored, instead of living on as 960,000 objects.
    recorded = array('d')
    record = recorded.extend
    update = controller.update
    pipeline = None if plant_config.delay.ideal else CommandPipeline(plant_config.delay)
    change_sample = plant_config.mass_change_sample
    done = 0
    while done < total:
        if plant.mass_change_due:
            plant.set_masses(plant_config.mass_change_m1, plant_config.mass_change_m2)
            events.append(Event(
                plant.time, 'mass', f'm1 = {plant.arm.m1:g} kg, m2 = {plant.arm.m2:g} kg',
                {'m1': plant.arm.m1, 'm2': plant.arm.m2, 'source': 'scheduled'}))
        end = min(total, done + progress_every)
        if change_sample is not None and done < change_sample < end:
            end = change_sample
        # The hot loop: what plant.advance does, on local variables; qd(k), qd(k+1) for k in
        # [done, end) are entries k + 1 and k + 2 of the table, which starts at k = -1.
        step = plant.step
        q1, q2, dq1, dq2 = plant.state
        references = zip(qd1_all[done + 1:end + 1], qd2_all[done + 1:end + 1],
                         qd1_all[done + 2:end + 2], qd2_all[done + 2:end + 2])
        if pipeline is None:
            for qd1, qd2, next_qd1, next_qd2 in references:
                tau1, tau2, sigma1, sigma2 = update(q1, q2, qd1, qd2, next_qd1, next_qd2)
                record((q1, q2, dq1, dq2, tau1, tau2, sigma1, sigma2))
                q1, q2, dq1, dq2 = step(q1, q2, dq1, dq2, tau1, tau2)
        else:
            offer = pipeline.offer
            apply = pipeline.apply
            for sample, (qd1, qd2, next_qd1, next_qd2) in enumerate(references, done):
                tau1, tau2, sigma1, sigma2 = update(q1, q2, qd1, qd2, next_qd1, next_qd2)
                offer(sample, (tau1, tau2))
                (tau1, tau2), _ = apply(sample)
                record((q1, q2, dq1, dq2, tau1, tau2, sigma1, sigma2))
                q1, q2, dq1, dq2 = step(q1, q2, dq1, dq2, tau1, tau2)
        plant.set_state((q1, q2, dq1, dq2), end)
        done = end
        if progress is not None:
            progress(done, total)
    data = np.frombuffer(recorded, dtype=np.float64).reshape(total, 8)
    trajectory = Trajectory(
        t=times[1:total + 1], q=data[:, 0:2], dq=data[:, 2:4],
        qd=reference[1:total + 1], tau=data[:, 4:6], sigma=data[:, 6:8],
        joints=plant_config.joints, sample_time=sample_time,
        epsilon=controller_config.gains.epsilon,
        mass_change_time=plant_config.mass_change_time
        if plant_config.mass_change_sample is not None
        and plant_config.mass_change_sample < total else None,
        events=tuple(events))
    return SimulationResult(trajectory=trajectory, final_state=plant.state,
                            final_arm=plant.arm)
