"""Reference trajectory: one sinusoid per joint, with analytic derivatives.

    qd_i(t) = offset_i + amplitude_i sin(2 pi frequency_i t + phase_i)

The paper's Section 6 uses qd1 = 1 + 0.2 sin(pi t) and qd2 = 1 - 0.2 cos(pi t), i.e. offsets
(1, 1) rad, amplitudes (0.2, 0.2) rad, frequencies (0.5, 0.5) Hz and phases (0, -pi/2) rad.
`evaluate` accepts a scalar time or an array of times, so the simulator can compute the whole
reference at once with the same formula the controller node evaluates per sample.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

PAPER_OFFSET = (1.0, 1.0)
PAPER_AMPLITUDE = (0.2, 0.2)
PAPER_FREQUENCY = (0.5, 0.5)
PAPER_PHASE = (0.0, -math.pi / 2.0)


def _floats(values: Sequence[float], name: str) -> tuple[float, ...]:
    result = tuple(float(v) for v in values)
    if not all(math.isfinite(v) for v in result):
        raise ValueError(f'{name} must be finite, got {result!r}')
    return result


@dataclass(frozen=True)
class SinusoidReference:
    """Per-joint sinusoidal reference.

    Attributes:
        offset: Mean angle per joint [rad].
        amplitude: Amplitude per joint [rad].
        frequency: Frequency per joint [Hz], >= 0.
        phase: Phase per joint [rad].

    """

    offset: tuple[float, ...] = PAPER_OFFSET
    amplitude: tuple[float, ...] = PAPER_AMPLITUDE
    frequency: tuple[float, ...] = PAPER_FREQUENCY
    phase: tuple[float, ...] = PAPER_PHASE

    def __post_init__(self) -> None:
        fields = {'offset': self.offset, 'amplitude': self.amplitude,
                  'frequency': self.frequency, 'phase': self.phase}
        for name, values in fields.items():
            object.__setattr__(self, name, _floats(values, name))
        if len({len(v) for v in fields.values()}) != 1:
            raise ValueError('offset, amplitude, frequency and phase need one value per joint')
        if any(f < 0.0 for f in self.frequency):
            raise ValueError(f'frequency must be >= 0, got {self.frequency!r}')

    @property
    def joint_count(self) -> int:
        """Number of joints."""
        return len(self.offset)

    def evaluate(
        self, t: ArrayLike,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Return qd [rad], dqd [rad/s], ddqd [rad/s^2] at time(s) t [s].

        Args:
            t: A time or an array of shape (N,).

        Returns:
            Three arrays of shape t.shape + (joints,).

        """
        time = np.asarray(t, dtype=np.float64)[..., np.newaxis]
        omega = 2.0 * np.pi * np.asarray(self.frequency)
        angle = omega * time + np.asarray(self.phase)
        amplitude = np.asarray(self.amplitude)
        sine = np.sin(angle)
        position = np.asarray(self.offset) + amplitude * sine
        velocity = amplitude * omega * np.cos(angle)
        acceleration = -amplitude * omega * omega * sine
        return position, velocity, acceleration


class ReferenceTable:
    """The reference on the sample grid t_k = k Ts, evaluated a block of samples at a time.

    The controller node needs qd(k), dqd(k), ddqd(k) and qd(k+1) once per sample; evaluating
    NumPy on one time costs about 25 us, on a block of 1,024 about as much in all. Blocks use
    the same `SinusoidReference.evaluate` call on an array of times that the simulator makes
    for a whole run, so both see bit-identical values.

    Args:
        reference: The trajectory.
        sample_time: Ts [s].
        block: Samples per evaluation.

    """

    def __init__(self, reference: SinusoidReference, sample_time: float,
                 block: int = 1024) -> None:
        self.reference = reference
        self.sample_time = sample_time
        self.block = block
        self._first = 0
        self._rows: list[tuple[float, ...]] = []

    def at(self, sample: int) -> tuple[float, ...]:
        """(qd_1, .., qd_n, dqd_1, .., dqd_n, ddqd_1, .., ddqd_n) at t = sample Ts."""
        index = sample - self._first
        if not 0 <= index < len(self._rows):
            self._first = sample - 1  # the controller also asks for k-1 when it (re)starts
            times = np.arange(self._first, self._first + self.block) * self.sample_time
            position, velocity, acceleration = self.reference.evaluate(times)
            self._rows = [tuple(row) for row in
                          np.hstack((position, velocity, acceleration)).tolist()]
            index = sample - self._first
        return self._rows[index]
