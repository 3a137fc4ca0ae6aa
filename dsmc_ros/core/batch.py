"""Batch simulator: N closed-loop scenarios advanced together, one array operation per step.

`simulate_batch` runs N scenarios (each a `PlantConfig` and a `ControllerConfig`, as
`simulation.simulate` takes them) on one sample time Ts: every quantity of the loop is an
array over the scenarios, and each sample is one pass of NumPy operations over all of them.
The equations are those of the scalar path, in the same order of floating-point operations:

- the plant step (`BatchPlantStep`) is `integrator.make_plant_step`: classical RK4 over one
  sample with the torque held, eq. (29) solved for ddq in closed form at each stage;
- the nominal torque u_eq of eq. (14) (`batch_equivalent_control`) is
  `laws.equivalent_control` over `model.make_dynamics_terms`;
- the boundary-layer switching law of eqs. (17), (27), (28) (`batch_switching_torque`) is
  `laws.switching_torque`, with sigma of eq. (8) and phi of eq. (10);
- the delay model is `delay.CommandPipeline`: u(k) = tau(k - d), held on a modelled miss, zero
  before k = d, the misses drawn from each scenario's own PCG64 stream as `delay.miss_draws`.

test/unit/test_batch.py holds each batch form equal to its scalar form at random states, and
every scenario of random batches equal to `simulate` (trajectory to 1e-9 rad, metrics to 1e-9
relative). Each scenario's numbers depend only on its own parameters, not on the other
scenarios of its batch: every operation is elementwise, and each scenario's metric sums run
sample after sample.

Scenarios may mix laws, gains, payloads, nominal models, references, delays, miss
probabilities and durations; the batch runs to the longest duration and each scenario stops
counting at its own end. 10,000 scenarios of 120,000 samples cannot be stored, so the metrics
are computed while stepping (`StudyMetricsAccumulator`); the full trajectories are kept only
on request, for small batches. A scenario whose state runs away (a non-finite value, or a
tracking error beyond `divergence_bound`) is flagged as diverged; the others go on unaffected.
With `window_samples`, the batch also keeps the worst |e| of each window of that many samples
(`BatchResult.window_max_abs_error`): how the error grows over a long run.

The metric definitions live here, once: `StudyMetricsAccumulator` is also what
`dsmc_ros.results.metrics.compute_metrics` runs over a recorded trajectory for the
`study_metrics` of metrics.json. docs/studies.md documents each one.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import NDArray

from .laws import Law
from .model import arm_coefficients, ArmParameters
from .record import Event, Trajectory
from .scenario import ControllerConfig, PlantConfig

FloatArray = NDArray[np.float64]
ArrayLikeFloat = Sequence[float] | FloatArray
ArrayLikeInt = Sequence[int] | NDArray[np.int64]
BatchProgress = Callable[[int, int], None]
"""progress(samples_done, samples_total) of the longest scenario."""

METRIC_BLOCK = 64
"""Samples per block of the batch loop: the divergence check and the progress run per block."""
MISS_BLOCK = 1024
"""Miss draws taken per scenario at a time (any size gives the same draws)."""
DEFAULT_DIVERGENCE_BOUND = 10.0
"""|e_i(k)| beyond which a scenario counts as diverged [rad] (more than 1.5 turns off)."""
MAX_RECORDED_VALUES = 200_000_000
"""Most float64 values `simulate_batch(record=True)` stores (1.6 GB): samples x 8 x N."""
NO_CHANGE = np.iinfo(np.int64).max
"""Mass-change sample of a scenario without a payload change (never reached)."""

# Rows of one sample in the batch loop, shape (6, N): e(k), sigma(k) of eq. (8), u(k) held.
_E1, _E2, _SIGMA1, _SIGMA2, _U1, _U2 = range(6)


@dataclass(frozen=True)
class StudyMetric:
    """One per-scenario metric of a study (and of metrics.json's `study_metrics`).

    Attributes:
        name: Column name in results.csv and key in metrics.json.
        unit: Its unit ('1' for a ratio, '' for a flag).
        definition: Formula and which samples count, for docs/studies.md.

    """

    name: str
    unit: str
    definition: str


STUDY_METRICS: tuple[StudyMetric, ...] = (
    StudyMetric('rms_error', 'rad', 'sqrt(sum_k (e1^2 + e2^2) / (2 N)), all N samples'),
    StudyMetric('max_abs_error', 'rad', 'max_k max_i |e_i(k)|, all samples'),
    StudyMetric('rms_error_before_change', 'rad', 'rms_error over the samples k < k_c'),
    StudyMetric('max_abs_error_before_change', 'rad', 'max_abs_error over k < k_c'),
    StudyMetric('rms_error_after_change', 'rad', 'rms_error over k >= k_c (nan without a '
                'change in the run)'),
    StudyMetric('max_abs_error_after_change', 'rad', 'max_abs_error over k >= k_c'),
    StudyMetric('ise', 'rad^2 s', 'Ts sum_k (e1(k)^2 + e2(k)^2)'),
    StudyMetric('iae', 'rad s', 'Ts sum_k (|e1(k)| + |e2(k)|)'),
    StudyMetric('itae', 'rad s^2', 'Ts sum_k t_k (|e1(k)| + |e2(k)|)'),
    StudyMetric('torque_total_variation', 'N m',
                'sum_{k>=1} (|u1(k) - u1(k-1)| + |u2(k) - u2(k-1)|)'),
    StudyMetric('control_energy', 'N^2 m^2 s', 'Ts sum_k (u1(k)^2 + u2(k)^2)'),
    StudyMetric('max_abs_torque', 'N m', 'max_k max_i |u_i(k)|'),
    StudyMetric('fraction_sigma_within_epsilon', '1',
                'share of the samples with hypot(sigma1, sigma2) <= epsilon'),
    StudyMetric('reaching_time', 's', 'first t_k with ||sigma(k)|| <= epsilon (inf if never)'),
    StudyMetric('diverged', '', '1 if some sample has a non-finite e, sigma or u, or '
                '|e_i| > the divergence bound; then every other metric is nan'),
    StudyMetric('diverged_time', 's', 't_k of the first such sample (nan if none)'),
)
STUDY_METRIC_NAMES = tuple(metric.name for metric in STUDY_METRICS)


def sample_terms(
    error: FloatArray, sigma: FloatArray, torque: FloatArray, previous_torque: FloatArray,
    time: float | FloatArray, epsilon: FloatArray,
) -> dict[str, FloatArray]:
    """Return the per-sample terms the study metrics are sums or maxima of.

    The one definition of each term, for one sample of a batch (arrays (2, S), a time t_k,
    epsilon (S,)) or for whole runs (arrays (2, S, L), times (L,), epsilon (S, 1)).

    Args:
        error: e(k) = q(k) - qd(k) [rad].
        sigma: sigma(k) of eq. (8) [rad].
        torque: u(k), the torque held over [t_k, t_k+1) [N m].
        previous_torque: u(k - 1) [N m].
        time: t_k [s].
        epsilon: Boundary-layer width [rad].

    Returns:
        squared e1^2 + e2^2, absolute |e1| + |e2|, time_weighted t_k (|e1| + |e2|), largest
        max(|e1|, |e2|), variation |u1(k) - u1(k-1)| + |u2(k) - u2(k-1)|, power u1^2 + u2^2,
        largest_torque max(|u1|, |u2|), sigma_norm hypot(sigma1, sigma2), within
        sigma_norm <= epsilon.

    """
    squared = error * error
    absolute = np.abs(error)
    absolute_sum = absolute[0] + absolute[1]
    step = np.abs(torque - previous_torque)
    power = torque * torque
    magnitude = np.abs(torque)
    sigma_norm = np.hypot(sigma[0], sigma[1])
    return {
        'squared': squared[0] + squared[1],
        'absolute': absolute_sum,
        'time_weighted': time * absolute_sum,
        'largest': np.maximum(absolute[0], absolute[1]),
        'variation': step[0] + step[1],
        'power': power[0] + power[1],
        'largest_torque': np.maximum(magnitude[0], magnitude[1]),
        'sigma_norm': sigma_norm,
        'within': sigma_norm <= epsilon,
    }


def runaway_samples(error: FloatArray, sigma: FloatArray, torque: FloatArray,
                    divergence_bound: float) -> NDArray[np.bool_]:
    """Return which samples run away: a non-finite e, sigma or u, or |e_i| > the bound.

    Args:
        error: e [rad], shape (2, ...).
        sigma: sigma [rad], shape (2, ...).
        torque: u [N m], shape (2, ...).
        divergence_bound: The bound on |e_i| [rad].

    Returns:
        Shape (...).

    """
    finite = np.isfinite(error).all(axis=0) & np.isfinite(sigma).all(axis=0)
    finite &= np.isfinite(torque).all(axis=0)
    return ~finite | (np.maximum(np.abs(error[0]), np.abs(error[1])) > divergence_bound)


class StudyMetricsAccumulator:
    """The study metrics of S scenarios, accumulated while they run or over recorded runs.

    The batch simulator calls `add_sample` once per sample (all scenarios at once) and
    `check_divergence` after each block of samples; compute_metrics calls `add_runs` once with
    whole runs. Both add the terms of `sample_terms` in sample order (sums run sample after
    sample, so each scenario's sums are the same whatever its batch), and `result` gives the
    metrics of STUDY_METRICS, one array of shape (S,) per name. Samples at or past a
    scenario's count do not count, nor does the pair (k - 1, k) of the torque variation at
    k = 0. k_c is the first sample with the changed masses.

    Args:
        sample_time: Ts [s].
        epsilon: Boundary-layer width per scenario [rad], shape (S,).
        sample_count: Samples N of each scenario, shape (S,).
        change_sample: k_c per scenario, shape (S,); a value >= N means no change in the run.
        divergence_bound: Error beyond which a scenario diverged [rad].
        window_samples: With a value W >= 1, also keep max_i |e_i(k)| over each window
            w W <= k < (w + 1) W (`window_maxima`); None keeps none.

    """

    def __init__(self, sample_time: float, epsilon: ArrayLikeFloat,
                 sample_count: ArrayLikeInt, change_sample: ArrayLikeInt,
                 divergence_bound: float = DEFAULT_DIVERGENCE_BOUND,
                 window_samples: int | None = None) -> None:
        self.sample_time = float(sample_time)
        self.epsilon = np.asarray(epsilon, dtype=np.float64)
        self.sample_count = np.asarray(sample_count, dtype=np.int64)
        self.change_sample = np.asarray(change_sample, dtype=np.int64)
        self.divergence_bound = float(divergence_bound)
        count = len(self.epsilon)
        self._squared_before = np.zeros(count)
        self._squared_after = np.zeros(count)
        self._max_before = np.full(count, -np.inf)
        self._max_after = np.full(count, -np.inf)
        self._absolute = np.zeros(count)
        self._time_weighted = np.zeros(count)
        self._variation = np.zeros(count)
        self._energy = np.zeros(count)
        self._max_torque = np.full(count, -np.inf)
        self._max_sigma = np.zeros(count)  # non-finite once a sigma was (divergence check)
        self._within = np.zeros(count, dtype=np.int64)
        self._reaching_time = np.full(count, np.inf)
        self._diverged_time = np.full(count, np.nan)
        self._unreached = count
        self._window_max: FloatArray | None = None
        self.window_samples = window_samples
        if window_samples is not None:
            if isinstance(window_samples, bool) or int(window_samples) != window_samples or (
                    window_samples < 1):
                raise ValueError(f'window_samples must be an integer >= 1, got '
                                 f'{window_samples!r}')
            self.window_samples = int(window_samples)
            windows = -(-int(self.sample_count.max(initial=1)) // self.window_samples)
            self._window_max = np.full((windows, count), -np.inf)
        # Masks of add_sample, changed only at the samples where some scenario ends or has
        # its payload change.
        self._mask_samples = {int(k) for k in np.concatenate(
            (self.sample_count, self.change_sample)) if 0 < k < NO_CHANGE}
        self._set_masks(0)
        self._previous_torque: FloatArray | None = None

    def _set_masks(self, sample: int) -> None:
        self._counted = sample < self.sample_count
        after = sample >= self.change_sample
        self._before = self._counted & ~after
        self._after = self._counted & after

    def add_sample(self, sample: int, error: FloatArray, sigma: FloatArray,
                   torque: FloatArray, time: float) -> None:
        """Add sample k of every scenario (call for k = 0, 1, ... in order).

        Args:
            sample: k.
            error: e(k) [rad], shape (2, S).
            sigma: sigma(k) [rad], shape (2, S).
            torque: u(k) [N m], shape (2, S); kept (not copied) as u(k - 1) of the next call.
            time: t_k [s].

        """
        if sample in self._mask_samples:
            self._set_masks(sample)
        previous = torque if self._previous_torque is None else self._previous_torque
        terms = sample_terms(error, sigma, torque, previous, time, self.epsilon)
        counted, before, after = self._counted, self._before, self._after
        squared, largest = terms['squared'], terms['largest']
        np.add(self._squared_before, squared, out=self._squared_before, where=before)
        np.add(self._squared_after, squared, out=self._squared_after, where=after)
        np.maximum(self._max_before, largest, out=self._max_before, where=before)
        np.maximum(self._max_after, largest, out=self._max_after, where=after)
        if self._window_max is not None:
            window = self._window_max[sample // self.window_samples]
            np.maximum(window, largest, out=window, where=counted)
        np.add(self._absolute, terms['absolute'], out=self._absolute, where=counted)
        np.add(self._time_weighted, terms['time_weighted'], out=self._time_weighted,
               where=counted)
        if sample > 0:
            np.add(self._variation, terms['variation'], out=self._variation, where=counted)
        self._previous_torque = torque
        np.add(self._energy, terms['power'], out=self._energy, where=counted)
        np.maximum(self._max_torque, terms['largest_torque'], out=self._max_torque,
                   where=counted)
        np.maximum(self._max_sigma, terms['sigma_norm'], out=self._max_sigma, where=counted)
        within = terms['within']
        within &= counted
        np.add(self._within, within, out=self._within)
        if self._unreached:
            reached = within & np.isinf(self._reaching_time)
            if reached.any():
                self._reaching_time[reached] = time
                self._unreached -= int(reached.sum())

    def check_divergence(self, rows: FloatArray, first: int, times: FloatArray) -> None:
        """Find the first runaway sample of the scenarios whose sums show one.

        A runaway sample leaves a non-finite or too large running figure, so only those
        scenarios are searched sample by sample, in the block just added.

        Args:
            rows: The block's samples as the batch holds them: shape (L, 6, S), rows e1, e2,
                sigma1, sigma2, u1, u2 per sample.
            first: Sample index of the block's first row.
            times: t_k of those samples [s], shape (L,).

        """
        suspect = ~(np.isfinite(self._squared_before) & np.isfinite(self._squared_after)
                    & np.isfinite(self._energy) & np.isfinite(self._max_sigma)
                    & (self._max_before <= self.divergence_bound)
                    & (self._max_after <= self.divergence_bound))
        suspect &= np.isnan(self._diverged_time)
        if not suspect.any():
            return
        block = rows[:, :, suspect].transpose(1, 0, 2)  # (6, L, m)
        runaway = runaway_samples(block[_E1:_E2 + 1], block[_SIGMA1:_SIGMA2 + 1],
                                  block[_U1:_U2 + 1], self.divergence_bound)
        samples = np.arange(first, first + len(rows))
        runaway &= samples[:, np.newaxis] < self.sample_count[suspect]
        found = runaway.any(axis=0)
        self._diverged_time[np.flatnonzero(suspect)[found]] = times[
            runaway[:, found].argmax(axis=0)]

    def add_runs(self, error: FloatArray, sigma: FloatArray, torque: FloatArray,
                 times: FloatArray) -> None:
        """Add whole runs at once, from sample 0 (instead of add_sample).

        Args:
            error: e [rad], shape (2, S, L).
            sigma: sigma [rad], shape (2, S, L).
            torque: u [N m], shape (2, S, L).
            times: t_k [s], shape (L,).

        """
        samples = np.arange(error.shape[2])
        counted = samples < self.sample_count[:, np.newaxis]
        after = samples >= self.change_sample[:, np.newaxis]
        before = counted & ~after
        after &= counted
        previous = np.concatenate((torque[:, :, :1], torque[:, :, :-1]), axis=2)
        terms = sample_terms(error, sigma, torque, previous, times,
                             self.epsilon[:, np.newaxis])
        squared, largest = terms['squared'], terms['largest']
        self._squared_before = _sequential_sum(self._squared_before, squared, before)
        self._squared_after = _sequential_sum(self._squared_after, squared, after)
        self._max_before = np.maximum(self._max_before, _masked_max(largest, before))
        self._max_after = np.maximum(self._max_after, _masked_max(largest, after))
        if self._window_max is not None:
            width = self.window_samples
            for window in range(min(len(self._window_max), -(-len(samples) // width))):
                part = slice(window * width, (window + 1) * width)
                np.maximum(self._window_max[window],
                           _masked_max(largest[:, part], counted[:, part]),
                           out=self._window_max[window])
        self._absolute = _sequential_sum(self._absolute, terms['absolute'], counted)
        self._time_weighted = _sequential_sum(self._time_weighted, terms['time_weighted'],
                                              counted)
        self._variation = _sequential_sum(self._variation, terms['variation'],
                                          counted & (samples >= 1))
        self._energy = _sequential_sum(self._energy, terms['power'], counted)
        self._max_torque = np.maximum(self._max_torque,
                                      _masked_max(terms['largest_torque'], counted))
        within = terms['within'] & counted
        self._within += within.sum(axis=1)
        reached = within.any(axis=1) & np.isinf(self._reaching_time)
        self._reaching_time[reached] = times[within[reached].argmax(axis=1)]
        runaway = runaway_samples(error, sigma, torque, self.divergence_bound) & counted
        fresh = runaway.any(axis=1) & np.isnan(self._diverged_time)
        self._diverged_time[fresh] = times[runaway[fresh].argmax(axis=1)]

    def result(self) -> dict[str, NDArray]:
        """Return the metrics of STUDY_METRICS, each of shape (S,) (`diverged` is bool)."""
        count = self.sample_count
        before_count = np.minimum(np.maximum(self.change_sample, 0), count)
        after_count = count - before_count
        ts = self.sample_time
        squared = self._squared_before + self._squared_after
        with np.errstate(invalid='ignore', divide='ignore'):
            metrics: dict[str, NDArray] = {
                'rms_error': np.sqrt(squared / (2 * count)),
                'max_abs_error': np.maximum(self._max_before, self._max_after),
                'rms_error_before_change': np.where(
                    before_count > 0, np.sqrt(self._squared_before / (2 * before_count)),
                    np.nan),
                'max_abs_error_before_change': np.where(
                    before_count > 0, self._max_before, np.nan),
                'rms_error_after_change': np.where(
                    after_count > 0, np.sqrt(self._squared_after / (2 * after_count)), np.nan),
                'max_abs_error_after_change': np.where(after_count > 0, self._max_after, np.nan),
                'ise': squared * ts,
                'iae': self._absolute * ts,
                'itae': self._time_weighted * ts,
                'torque_total_variation': self._variation.copy(),
                'control_energy': self._energy * ts,
                'max_abs_torque': self._max_torque.copy(),
                'fraction_sigma_within_epsilon': self._within / count,
                'reaching_time': self._reaching_time.copy(),
            }
        diverged = ~np.isnan(self._diverged_time)
        for values in metrics.values():
            values[diverged] = np.nan
        metrics['diverged'] = diverged
        metrics['diverged_time'] = self._diverged_time.copy()
        return metrics

    def window_maxima(self) -> FloatArray | None:
        """Return max_k max_i |e_i(k)| per scenario and window [rad], shape (S, windows).

        Window w holds the samples w W <= k < (w + 1) W (W = window_samples); the last one
        may be shorter. nan for a window without counted samples (past a scenario's end) and,
        for a diverged scenario, from the window of its first runaway sample on. None without
        window_samples.
        """
        if self._window_max is None:
            return None
        maxima = np.where(np.isneginf(self._window_max), np.nan, self._window_max).T.copy()
        for index in np.flatnonzero(~np.isnan(self._diverged_time)):
            runaway = round(self._diverged_time[index] / self.sample_time)
            maxima[index, runaway // self.window_samples:] = np.nan
        return maxima


def _sequential_sum(total: FloatArray, values: FloatArray,
                    counted: NDArray[np.bool_]) -> FloatArray:
    """Return total + the counted values of each row, added in sample order (as add_sample)."""
    if values.shape[1] == 0:
        return total
    return total + np.cumsum(np.where(counted, values, 0.0), axis=1)[:, -1]


def _masked_max(values: FloatArray, counted: NDArray[np.bool_]) -> FloatArray:
    return np.where(counted, values, -np.inf).max(axis=1, initial=-np.inf)


def batch_sliding_surface(error: FloatArray, previous_error: FloatArray,
                          lambdas: FloatArray) -> FloatArray:
    """Eq. (8) over a batch: sigma(k) = e(k) + Lambda e(k-1) [rad], shape (2, N).

    Args:
        error: e(k) [rad], shape (2, N).
        previous_error: e(k-1) [rad], shape (2, N).
        lambdas: Diagonal of Lambda per scenario, shape (2, N).

    """
    return error + lambdas * previous_error


def batch_switching_torque(sigma: FloatArray, gain: FloatArray,
                           epsilon: FloatArray) -> FloatArray:
    """Boundary-layer switching law of eqs. (17), (27), (28) over a batch [N m], shape (2, N).

    `laws.switching_torque` elementwise: u = -phi(k) gain sigma / max(||sigma||, epsilon),
    phi(k) = 1 + ||sigma|| + ||sigma||^2 of eq. (10).

    Args:
        sigma: sigma(k) [rad], shape (2, N).
        gain: eta per scenario [N m], shape (N,).
        epsilon: Boundary-layer width per scenario [rad], shape (N,).

    """
    squared = sigma * sigma
    norm = np.sqrt(squared[0] + squared[1])
    phi = 1.0 + norm + norm * norm
    return (-phi * gain / np.maximum(norm, epsilon)) * sigma


def batch_dynamics_terms(coefficients: FloatArray, q: FloatArray,
                         dq: FloatArray) -> tuple[FloatArray, ...]:
    """Evaluate the inverse form of eq. (29) over a batch: `model.make_dynamics_terms`.

    Args:
        coefficients: `model.arm_coefficients` per scenario, shape (5, N).
        q: Joint angles [rad], shape (2, N).
        dq: Joint velocities [rad/s], shape (2, N).

    Returns:
        (M11, M12, M22, n1, n2), each shape (N,): M(q) [kg m^2] and n = V dq + G [N m].

    """
    inertia_distal, coupling, inertia_proximal, gravity_proximal, gravity_distal = coefficients
    q1, q2 = q
    dq1, dq2 = dq
    coupling_cos = coupling * np.cos(q2)
    coupling_sin = coupling * np.sin(q2)
    gravity_12 = gravity_distal * np.sin(q1 + q2)
    m12 = inertia_distal + coupling_cos
    return (m12 + coupling_cos + inertia_proximal, m12, inertia_distal,
            gravity_12 + gravity_proximal * np.sin(q1) - coupling_sin * dq2 * (dq1 + dq1 + dq2),
            coupling_sin * dq1 * dq1 + gravity_12)


def batch_equivalent_control(
    q: FloatArray, previous_q: FloatArray, error: FloatArray, previous_error: FloatArray,
    next_reference: FloatArray, lambdas: FloatArray, nominal: FloatArray, sample_time: float,
) -> FloatArray:
    """Eq. (14) over a batch: u_eq(k) [N m], shape (2, N); `laws.equivalent_control` elementwise.

    Args:
        q: q(k) [rad], shape (2, N).
        previous_q: q(k-1) [rad], shape (2, N).
        error: e(k) [rad], shape (2, N).
        previous_error: e(k-1) [rad], shape (2, N).
        next_reference: qd(k+1) [rad], shape (2, N) or (2, 1).
        lambdas: Diagonal of Lambda per scenario, shape (2, N).
        nominal: `arm_coefficients` of each nominal model, shape (5, N).
        sample_time: Ts [s].

    """
    velocity = (q - previous_q) / sample_time
    m11, m12, m22, n1, n2 = batch_dynamics_terms(nominal, q, velocity)
    inverse_ts2 = 1.0 / (sample_time * sample_time)
    target = (next_reference + (1.0 - lambdas) * error + lambdas * previous_error
              - 2.0 * q + previous_q) * inverse_ts2
    return np.stack((m11 * target[0] + m12 * target[1] + n1,
                     m12 * target[0] + m22 * target[1] + n2))


class BatchPlantStep:
    """The plant step of `integrator.make_plant_step` over N scenarios, in place.

    Classical RK4 over one sample (or `substeps` steps of Ts / substeps) with the torque held,
    eq. (29) solved for ddq in closed form at each stage (the forward form of dsmc_ros.model),
    in the scalar step's order of operations. Work arrays are allocated once.

    Args:
        coefficients: `model.arm_coefficients` per scenario, shape (5, N).
        sample_time: Ts [s], > 0.
        substeps: RK4 steps per sample, >= 1.

    """

    def __init__(self, coefficients: FloatArray, sample_time: float, substeps: int = 1) -> None:
        if not (math.isfinite(sample_time) and sample_time > 0.0):
            raise ValueError(f'sample_time must be finite and > 0, got {sample_time!r}')
        if substeps < 1:
            raise ValueError(f'substeps must be >= 1, got {substeps!r}')
        h = sample_time / substeps
        # (distance from the step's start to the next stage point, weight of this stage)
        self._tableau = ((0.5 * h, h / 6.0), (0.5 * h, h / 3.0), (h, h / 3.0), (0.0, h / 6.0))
        self.substeps = substeps
        count = np.asarray(coefficients).shape[1]
        self._stage = np.empty((4, count))
        self._rates = np.empty((4, count))
        self._sum = np.empty((4, count))
        self._weighted = np.empty((4, count))
        self._sines = np.empty((2, count))
        self._cosine = np.empty(count)
        self._distal = np.empty(count)
        self._difference = np.empty(count)
        self._absolute_rate = np.empty(count)
        self._work = np.empty(count)
        self._torque_difference = np.empty(count)
        self.set_coefficients(coefficients)

    def set_coefficients(self, coefficients: FloatArray) -> None:
        """Use new arm parameters per scenario (the payload change), shape (5, N)."""
        (self._inertia_distal, self._coupling, inertia_proximal, self._gravity_proximal,
         self._gravity_distal) = np.array(coefficients, dtype=np.float64)
        self._determinant_at_c2_zero = self._inertia_distal * inertia_proximal
        self._inverse_inertia_distal = 1.0 / self._inertia_distal

    def __call__(self, state: FloatArray, torque: FloatArray) -> None:
        """Advance `state` (rows q1, q2, dq1, dq2, shape (4, N)) by one sample, in place.

        Args:
            state: (q1, q2, dq1, dq2) at t_k [rad, rad/s]; becomes the state at t_k+1.
            torque: (tau1, tau2) held over the sample [N m], shape (2, N).

        """
        np.subtract(torque[0], torque[1], out=self._torque_difference)
        for _ in range(self.substeps):
            self._rk4(state, torque[1])

    def _rk4(self, state: FloatArray, tau2: FloatArray) -> None:
        stage, rates, total, weighted = state, self._rates, self._sum, self._weighted
        sines, coupling_cos, work = self._sines, self._cosine, self._work
        distal, difference, absolute_rate = self._distal, self._difference, self._absolute_rate
        coupling = self._coupling
        inertia_distal = self._inertia_distal
        for index, (advance, weight) in enumerate(self._tableau):
            # Eq. (29) solved for ddq at the stage point (forward form, dsmc_ros.model).
            np.cos(stage[1], out=coupling_cos)
            coupling_cos *= coupling
            np.sin(stage[0:2], out=sines)  # sin q1, sin q2
            coupling_sin = sines[1]
            coupling_sin *= coupling
            # r_2 = tau2 - S dq1^2 - m2 l2 g s12 (right-hand side of row 2)
            np.add(stage[0], stage[1], out=work)
            np.sin(work, out=work)
            work *= self._gravity_distal
            np.multiply(coupling_sin, stage[2], out=distal)
            distal *= stage[2]
            np.subtract(tau2, distal, out=distal)
            distal -= work
            # r_d = tau1 - tau2 - (m1 + m2) l1 g s1 + S (dq1 + dq2)^2 (row 1 - row 2)
            np.add(stage[2], stage[3], out=absolute_rate)
            np.multiply(coupling_sin, absolute_rate, out=work)
            work *= absolute_rate
            np.multiply(sines[0], self._gravity_proximal, out=difference)
            np.subtract(self._torque_difference, difference, out=difference)
            difference += work
            ddq1, ddq2 = rates[2], rates[3]
            np.multiply(inertia_distal, difference, out=ddq1)
            np.multiply(coupling_cos, distal, out=work)
            ddq1 -= work
            np.multiply(coupling_cos, coupling_cos, out=work)
            np.subtract(self._determinant_at_c2_zero, work, out=work)
            ddq1 /= work
            np.add(inertia_distal, coupling_cos, out=work)
            work *= ddq1
            np.subtract(distal, work, out=ddq2)
            ddq2 *= self._inverse_inertia_distal
            rates[0:2] = stage[2:4]
            if index == 0:
                np.multiply(rates, weight, out=total)
            else:
                np.multiply(rates, weight, out=weighted)
                total += weighted
            if advance:
                np.multiply(rates, advance, out=weighted)
                np.add(state, weighted, out=self._stage)
                stage = self._stage
        state += total


@dataclass(frozen=True)
class BatchResult:
    """Output of `simulate_batch`.

    Attributes:
        metrics: STUDY_METRIC_NAMES -> values per scenario, shape (N,) (`diverged` bool).
        trajectories: Each scenario's `Trajectory` as `simulate` records it, with
            `record=True`; else None.
        window_max_abs_error: With `window_samples` W, max_i |e_i(k)| over each window
            w W <= k < (w + 1) W [rad], shape (N, windows), nan from a diverged scenario's
            first runaway window on (`window_maxima`); else None.

    """

    metrics: dict[str, NDArray]
    trajectories: tuple[Trajectory, ...] | None = None
    window_max_abs_error: FloatArray | None = None

    def scenario_metrics(self, index: int) -> dict[str, float | bool]:
        """Return the metrics of one scenario as Python values."""
        return {name: (bool(values[index]) if values.dtype == bool else float(values[index]))
                for name, values in self.metrics.items()}


def _column(values: Sequence[float]) -> FloatArray:
    return np.asarray(values, dtype=np.float64)


def simulate_batch(
    plants: Sequence[PlantConfig], controllers: Sequence[ControllerConfig], *,
    divergence_bound: float = DEFAULT_DIVERGENCE_BOUND, record: bool = False,
    progress: BatchProgress | None = None, window_samples: int | None = None,
) -> BatchResult:
    """Run N closed loops together, as `simulate` runs each, and return their metrics.

    Args:
        plants: One plant configuration per scenario; one sample time and one `substeps`.
        controllers: One controller configuration per scenario, on the same sample time.
        divergence_bound: |e_i| beyond which a scenario counts as diverged [rad], > 0.
        record: Also return every scenario's trajectory (small batches only).
        progress: Called after each block of METRIC_BLOCK samples.
        window_samples: Also return the worst |e| per window of this many samples (>= 1).

    Returns:
        The metrics of STUDY_METRICS per scenario (and the trajectories with `record`, the
        per-window maxima with `window_samples`).

    Raises:
        ValueError: On an empty or mismatched batch, several sample times or substeps, a
            recording larger than MAX_RECORDED_VALUES, or window_samples < 1.

    """
    count = len(plants)
    if count == 0 or len(controllers) != count:
        raise ValueError(f'a batch needs as many controllers as plants (>= 1), got '
                         f'{count} plants and {len(controllers)} controllers')
    sample_time = plants[0].sample_time
    substeps = plants[0].substeps
    if any(p.sample_time != sample_time for p in plants) or any(
            c.sample_time != sample_time for c in controllers):
        raise ValueError('a batch runs on one sample time: every plant and controller needs '
                         f'sample_time = {sample_time!r}')
    if any(p.substeps != substeps for p in plants):
        raise ValueError(f'a batch runs with one substeps value, got '
                         f'{sorted({p.substeps for p in plants})}')
    if not (math.isfinite(divergence_bound) and divergence_bound > 0.0):
        raise ValueError(f'divergence_bound must be finite and > 0, got {divergence_bound!r}')
    sample_counts = np.array([p.sample_count for p in plants], dtype=np.int64)
    total = int(sample_counts.max())
    if record and total * 8 * count > MAX_RECORDED_VALUES:
        raise ValueError(f'recording {count} scenarios of {total} samples needs '
                         f'{total * 8 * count:,} values, more than {MAX_RECORDED_VALUES:,}: '
                         'record fewer scenarios or shorter runs')
    changes = np.array([NO_CHANGE if p.mass_change_sample is None else p.mass_change_sample
                        for p in plants], dtype=np.int64)
    before = np.array([arm_coefficients(p.arm) for p in plants], dtype=np.float64).T
    after = np.array([arm_coefficients(p.payload) for p in plants], dtype=np.float64).T
    with np.errstate(all='ignore'):
        loop = _BatchLoop(plants, controllers, sample_time, total)
        accumulator = StudyMetricsAccumulator(
            sample_time, [c.gains.epsilon for c in controllers], sample_counts, changes,
            divergence_bound, window_samples)
        step = BatchPlantStep(np.where(changes <= 0, after, before), sample_time, substeps)
        change_samples = {int(k) for k in changes if 0 < k < total}
        recorded = np.empty((total, 8, count)) if record else None
        # The samples of the current block, rows e1, e2, sigma1, sigma2, u1, u2: the loop
        # writes each sample's row in place, the metrics read it, and the divergence check
        # searches the block's rows.
        block = np.zeros((METRIC_BLOCK, 6, count))
        for first in range(0, total, METRIC_BLOCK):
            length = min(METRIC_BLOCK, total - first)
            for row in range(length):
                sample = first + row
                if sample in change_samples:
                    step.set_coefficients(np.where(changes <= sample, after, before))
                values = block[row]
                loop.control(sample, values)
                torque = values[_U1:_U2 + 1]
                accumulator.add_sample(sample, values[_E1:_E2 + 1],
                                       values[_SIGMA1:_SIGMA2 + 1], torque,
                                       sample * sample_time)
                if recorded is not None:
                    recorded[sample, 0:4] = loop.state
                    recorded[sample, 4:6] = torque
                    recorded[sample, 6:8] = values[_SIGMA1:_SIGMA2 + 1]
                step(loop.state, torque)
            accumulator.check_divergence(
                block[:length], first, np.arange(first, first + length) * sample_time)
            if progress is not None:
                progress(first + length, total)
    trajectories = None
    if recorded is not None:
        trajectories = tuple(_trajectory(plants[i], controllers[i], recorded[:, :, i])
                             for i in range(count))
    return BatchResult(metrics=accumulator.result(), trajectories=trajectories,
                       window_max_abs_error=accumulator.window_maxima())


class _BatchLoop:
    """The controller side of a batch: reference, laws, saturation, delay model, state.

    `control(sample, row)` writes e(k), sigma(k) and the torque u(k) held over [t_k, t_k+1)
    into `row` (shape (6, N)), as one sample of `simulate` does before its plant step.
    """

    def __init__(self, plants: Sequence[PlantConfig], controllers: Sequence[ControllerConfig],
                 sample_time: float, total: int) -> None:
        count = len(plants)
        self.sample_time = sample_time
        self.state = np.array([(*p.initial_position, *p.initial_velocity) for p in plants],
                              dtype=np.float64).T.copy()
        gains = [c.gains for c in controllers]
        laws = [g.law for g in gains]
        self.lambdas = np.array([g.lambdas for g in gains], dtype=np.float64).T.copy()
        self.epsilon = _column([g.epsilon for g in gains])
        # One switching gain per scenario: eta_eq + eta_sm for (28), eta_sm for (16), none
        # for (13) (a zero gain adds a signed zero to u_eq, which leaves it unchanged).
        self.gain = _column([g.switching_gain if law is Law.MODEL_FREE_DSMC else
                             g.eta_sm if law is Law.DSMC else 0.0
                             for g, law in zip(gains, laws)])
        self.uses_model = np.array([law is not Law.MODEL_FREE_DSMC for law in laws])
        self.any_model = bool(self.uses_model.any())
        self.all_model = bool(self.uses_model.all())
        self.nominal = np.array([arm_coefficients(c.nominal) for c in controllers],
                                dtype=np.float64).T.copy()
        limits = _column([g.torque_limit for g in gains])
        self.limit = limits if np.isfinite(limits).any() else None
        self.negative_limit = -limits
        # The reference: one table for the run when all scenarios share one (the common
        # case), else the sinusoids evaluated per sample, with the formula of
        # SinusoidReference.evaluate.
        references = [c.reference for c in controllers]
        if all(r == references[0] for r in references):
            table, _, _ = references[0].evaluate(np.arange(-1, total + 1) * sample_time)
            self._table: FloatArray | None = table[:, :, np.newaxis]
        else:
            self._table = None
            self._offset = np.array([r.offset for r in references], dtype=np.float64).T
            self._amplitude = np.array([r.amplitude for r in references], dtype=np.float64).T
            self._omega = 2.0 * np.pi * np.array([r.frequency for r in references],
                                                 dtype=np.float64).T
            self._phase = np.array([r.phase for r in references], dtype=np.float64).T
        # Controller start (DiscreteSlidingModeController.start): q(-1) = q(0) - Ts dq(0).
        self.previous_q = self.state[0:2] - sample_time * self.state[2:4]
        self.previous_error = self.previous_q - self.reference(-1)
        self._next_reference = self.reference(0)
        self._torque = np.empty((2, count))
        # The delay model (dsmc_ros.core.delay), unless every scenario has the ideal loop.
        models = [p.delay for p in plants]
        self.ideal = all(m.ideal for m in models)
        if not self.ideal:
            self.delays = np.array([m.delay for m in models], dtype=np.int64)
            self._ring = np.zeros((int(self.delays.max()) + 1, 2, count))
            self._columns = np.arange(count)
            self.applied = np.zeros((2, count))
            self._probability = _column([m.miss_probability for m in models])
            self._generators = {i: np.random.Generator(np.random.PCG64(m.seed))
                                for i, m in enumerate(models) if m.miss_probability > 0.0}
            self._misses = np.zeros((MISS_BLOCK, count), dtype=bool)

    def reference(self, sample: int) -> FloatArray:
        """Return qd(sample) [rad], shape (2, 1) for a shared reference, else (2, N)."""
        if self._table is not None:
            return self._table[sample + 1]
        angle = self._omega * (sample * self.sample_time) + self._phase
        return self._offset + self._amplitude * np.sin(angle)

    def control(self, sample: int, row: FloatArray) -> None:
        """Compute sample k's e, sigma and held torque into `row` (rows of a metric block)."""
        reference = self._next_reference
        self._next_reference = self.reference(sample + 1)
        q = self.state[0:2]
        error = row[_E1:_E2 + 1]
        sigma = row[_SIGMA1:_SIGMA2 + 1]
        np.subtract(q, reference, out=error)
        np.multiply(self.lambdas, self.previous_error, out=sigma)
        np.add(error, sigma, out=sigma)
        torque = row[_U1:_U2 + 1] if self.ideal else self._torque
        switching = batch_switching_torque(sigma, self.gain, self.epsilon)
        if self.any_model:
            equivalent = batch_equivalent_control(
                q, self.previous_q, error, self.previous_error, self._next_reference,
                self.lambdas, self.nominal, self.sample_time)
            equivalent += switching
            if self.all_model:
                torque[:] = equivalent
            else:
                np.copyto(torque, switching)
                np.copyto(torque, equivalent, where=self.uses_model)
            self.previous_q = q.copy()
        else:
            torque[:] = switching
        if self.limit is not None:
            np.minimum(torque, self.limit, out=torque)
            np.maximum(torque, self.negative_limit, out=torque)
        self.previous_error = error  # a view of this sample's row, read before it is reused
        if not self.ideal:
            self._delay(sample, torque, row[_U1:_U2 + 1])

    def _delay(self, sample: int, answer: FloatArray, applied: FloatArray) -> None:
        """u(k) = tau(k - d) if k >= d and m(k) is false, else u(k - 1); u(-1) = 0."""
        slots = len(self._ring)
        self._ring[sample % slots] = answer
        if sample % MISS_BLOCK == 0:
            for index, generator in self._generators.items():
                self._misses[:, index] = (generator.random(MISS_BLOCK)
                                          < self._probability[index])
        take = (sample >= self.delays) & ~self._misses[sample % MISS_BLOCK]
        due = self._ring[(sample - self.delays) % slots, :, self._columns].T
        np.copyto(applied, self.applied)
        np.copyto(applied, due, where=take)
        self.applied = applied


def _trajectory(plant: PlantConfig, controller: ControllerConfig,
                recorded: FloatArray) -> Trajectory:
    """Build one scenario's Trajectory as `simulate` does, from its rows (total, 8)."""
    sample_time = plant.sample_time
    total = plant.sample_count
    data = recorded[:total]
    times = np.arange(-1, total + 1) * sample_time
    reference, _, _ = controller.reference.evaluate(times)
    arm: ArmParameters = plant.arm
    events = [Event(0.0, 'mass', f'm1 = {arm.m1:g} kg, m2 = {arm.m2:g} kg',
                    {'m1': arm.m1, 'm2': arm.m2, 'source': 'initial'})]
    change = plant.mass_change_sample
    if change is not None and change < total:
        payload = plant.payload
        events.append(Event(change * sample_time, 'mass',
                            f'm1 = {payload.m1:g} kg, m2 = {payload.m2:g} kg',
                            {'m1': payload.m1, 'm2': payload.m2, 'source': 'scheduled'}))
    return Trajectory(
        t=times[1:total + 1], q=data[:, 0:2].copy(), dq=data[:, 2:4].copy(),
        qd=reference[1:total + 1], tau=data[:, 4:6].copy(), sigma=data[:, 6:8].copy(),
        joints=plant.joints, sample_time=sample_time, epsilon=controller.gains.epsilon,
        mass_change_time=plant.mass_change_time if change is not None and change < total
        else None, events=tuple(events))
