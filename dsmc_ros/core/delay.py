"""The command delay model: which of the controller's answers the plant applies at each sample.

The controller answers state k with tau(k). The paper's loop applies tau(k) over
[t_k, t_k+1). A loop that runs on a real clock applies an answer late, or not at all when it
misses its deadline; the offline simulator and the plant node model that with the same three
plant parameters:

- `command_delay` d [samples]: the plant applies the answer to state k - d over [t_k, t_k+1).
  d = 0 is the paper's loop; d = 1 gives the controller a whole extra sample to answer, as a
  hardware loop does that writes the command computed from the previous read.
- `command_miss_probability` p and `command_miss_seed`: the answer due at each sample misses
  independently with probability p, as a late answer does. The draws come from one PCG64
  stream seeded with the seed, one draw per sample in sample order, so the offline simulator,
  the batch simulator and the plant node miss exactly the same samples.

Fallback, when the answer due at sample k is missing (modelled or real): the plant holds the
torque it applied over the previous sample; before any answer is due (k < d) that is zero
torque. In `realtime` mode the plant also applies zero torque once no valid answer has come
for `command_timeout` (wall time), which has no offline counterpart.

So with u(k) the torque held over [t_k, t_k+1) and m(k) the miss draw of sample k:

    u(k) = tau(k - d)   if k >= d, m(k) is false and the answer to k - d is there,
    u(k) = u(k - 1)     otherwise, with u(-1) = 0.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import enum
import math

import numpy as np
from numpy.typing import NDArray

Torque = tuple[float, ...]
"""One torque per joint [N m]."""

MAX_COMMAND_DELAY = 1000
"""Largest modelled delay [samples]: the plant keeps this many answers at most."""


@dataclass(frozen=True)
class DelayModel:
    """The delay and random misses of the controller's answers.

    Attributes:
        delay: d, the answer to state k - d is applied at sample k [samples], 0..1000.
        miss_probability: p, probability that the answer due at a sample misses, 0 <= p <= 1.
        seed: Seed of the miss draws (PCG64), >= 0.

    """

    delay: int = 0
    miss_probability: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if isinstance(self.delay, bool) or not isinstance(self.delay, int) or not (
                0 <= self.delay <= MAX_COMMAND_DELAY):
            raise ValueError(
                f'command_delay must be an integer in 0..{MAX_COMMAND_DELAY}, got {self.delay!r}')
        probability = float(self.miss_probability)
        if not (math.isfinite(probability) and 0.0 <= probability <= 1.0):
            raise ValueError(
                f'command_miss_probability must be in [0, 1], got {self.miss_probability!r}')
        object.__setattr__(self, 'miss_probability', probability)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f'command_miss_seed must be an integer >= 0, got {self.seed!r}')

    @property
    def ideal(self) -> bool:
        """True for the paper's loop: no delay, no misses (u(k) = tau(k))."""
        return self.delay == 0 and self.miss_probability == 0.0


def miss_draws(model: DelayModel, count: int) -> NDArray[np.bool_]:
    """Return the miss draws m(0), ..., m(count - 1) of a run, shape (count,).

    The same values `MissSchedule` gives one sample at a time (both take consecutive doubles
    of one PCG64 stream); for the batch simulator.
    """
    if model.miss_probability == 0.0:
        return np.zeros(count, dtype=bool)
    generator = np.random.Generator(np.random.PCG64(model.seed))
    return generator.random(count) < model.miss_probability


class MissSchedule:
    """The miss draws of one run, sample by sample, drawn a block at a time.

    Args:
        model: The delay model.
        block: Draws per refill (any size gives the same draws).

    """

    def __init__(self, model: DelayModel, block: int = 4096) -> None:
        self._probability = model.miss_probability
        self._generator = np.random.Generator(np.random.PCG64(model.seed))
        self._block = block
        self._first = 0
        self._draws: list[bool] = []

    def missed(self, sample: int) -> bool:
        """Return m(sample); samples must be asked for in non-decreasing order."""
        if self._probability == 0.0:
            return False
        if sample < self._first:
            raise ValueError(f'sample {sample} was asked for after sample {self._first}')
        while sample >= self._first + len(self._draws):
            self._first += len(self._draws)
            self._draws = (self._generator.random(self._block) < self._probability).tolist()
        return self._draws[sample - self._first]


class Applied(enum.Enum):
    """Where the torque held over a sample came from."""

    ANSWER = 'answer'
    """The answer due at this sample (to state k - d)."""
    HOLD_MISSED = 'hold_missed'
    """Held: the due answer was missing (a real deadline miss)."""
    HOLD_INJECTED = 'hold_injected'
    """Held: the miss draw of this sample (the modelled miss)."""
    STARTUP = 'startup'
    """Zero torque: no answer is due yet (k < d)."""


class CommandPipeline:
    """The answers in flight between controller and plant, and the torque they give.

    `offer` hands over the answer to a state as it arrives; `apply` returns u(k) of the module
    docstring. The offline simulator offers every answer before it applies the sample; the
    plant node offers what arrived by the deadline, so a missing answer is a real miss.

    Args:
        model: The delay model.
        joint_count: Torques per answer.

    """

    def __init__(self, model: DelayModel, joint_count: int = 2) -> None:
        self.model = model
        self._misses = MissSchedule(model)
        self._answers: dict[int, Torque] = {}
        self._next_due = -model.delay  # the oldest state whose answer can still be applied
        self.applied: Torque = (0.0,) * joint_count
        self.injected_misses = 0
        self.missing_answers = 0

    def wanted(self, sample: int) -> bool:
        """Return True if the answer to state `sample` can still be applied (it is not late)."""
        return sample >= self._next_due

    def offer(self, sample: int, torque: Sequence[float]) -> bool:
        """Keep the answer to state `sample` until it is due; False if it came too late.

        A second answer to the same state is ignored (the first one counts).
        """
        if not self.wanted(sample):
            return False
        self._answers.setdefault(sample, tuple(torque))
        return True

    def apply(self, sample: int) -> tuple[Torque, Applied]:
        """Return u(sample), the torque to hold over [t_k, t_k+1), and where it came from.

        Call once per sample, in order.
        """
        due = sample - self.model.delay
        self._next_due = due + 1
        for stale in [key for key in self._answers if key < due]:
            del self._answers[stale]
        answer = self._answers.pop(due, None)
        if self._misses.missed(sample):
            if due >= 0:
                self.injected_misses += 1
                return self.applied, Applied.HOLD_INJECTED
        if due < 0:
            return self.applied, Applied.STARTUP
        if answer is None:
            self.missing_answers += 1
            return self.applied, Applied.HOLD_MISSED
        self.applied = answer
        return answer, Applied.ANSWER
