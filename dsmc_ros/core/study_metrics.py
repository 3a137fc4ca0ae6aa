"""Study metrics: the per-scenario figures of a study and of metrics.json's `study_metrics`.

The metric definitions live here, once (docs/studies.md documents each one):
`StudyMetricsAccumulator` adds them up while the batch simulator (`dsmc_ros.core.batch`) steps
its scenarios, and `dsmc_ros.results.metrics.compute_metrics` runs the same accumulator over a
recorded trajectory. Sums run sample after sample, so each scenario's figures do not depend on
the other scenarios of its batch.

For n joints every sum over the joints runs in joint order, e1 first (for the paper's two
exactly the operations of the two-joint formulas), and the RMS error divides by n N.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .joint_metrics import JOINT_METRICS, JointMetricsAccumulator

FloatArray = NDArray[np.float64]
ArrayLikeFloat = Sequence[float] | FloatArray
ArrayLikeInt = Sequence[int] | NDArray[np.int64]

DEFAULT_DIVERGENCE_BOUND = 10.0
"""|e_i(k)| beyond which a scenario counts as diverged [rad] (more than 1.5 turns off)."""
NO_CHANGE = np.iinfo(np.int64).max
"""Mass-change sample of a scenario without a payload change (never reached)."""

# Rows of one sample in the batch loop, shape (3n, N): e(k), sigma(k) of eq. (8), u(k) held,
# n rows each (`sample_rows`); for two joints these.
ROW_E1, ROW_E2, ROW_SIGMA1, ROW_SIGMA2, ROW_U1, ROW_U2 = range(6)


def sample_rows(joint_count: int) -> tuple[slice, slice, slice]:
    """Return the rows of e, sigma and u in one sample of the batch loop (shape (3n, N))."""
    n = joint_count
    return slice(0, n), slice(n, 2 * n), slice(2 * n, 3 * n)


def joint_sum(values: FloatArray) -> FloatArray:
    """Return values[0] + values[1] + ... (the joints, in order), shape values.shape[1:]."""
    total = values[0] + values[1] if len(values) > 1 else values[0].copy()
    for row in range(2, len(values)):
        total += values[row]
    return total


def joint_max(values: FloatArray) -> FloatArray:
    """Return the elementwise maximum over the joints (axis 0), in joint order."""
    largest = np.maximum(values[0], values[1]) if len(values) > 1 else values[0].copy()
    for row in range(2, len(values)):
        np.maximum(largest, values[row], out=largest)
    return largest


def joint_norm(values: FloatArray) -> FloatArray:
    """Return ||values|| over the joints (axis 0): hypot for two, else sqrt of the squares."""
    if len(values) == 2:
        return np.hypot(values[0], values[1])
    return np.sqrt(joint_sum(values * values))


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
    StudyMetric('rms_error', 'rad', 'sqrt(sum_k (e1^2 + ... + en^2) / (n N)), all N samples '
                'of n joints'),
    StudyMetric('max_abs_error', 'rad', 'max_k max_i |e_i(k)|, all samples'),
    StudyMetric('rms_error_before_change', 'rad', 'rms_error over the samples k < k_c'),
    StudyMetric('max_abs_error_before_change', 'rad', 'max_abs_error over k < k_c'),
    StudyMetric('rms_error_after_change', 'rad', 'rms_error over k >= k_c (nan without a '
                'change in the run)'),
    StudyMetric('max_abs_error_after_change', 'rad', 'max_abs_error over k >= k_c'),
    StudyMetric('ise', 'rad^2 s', 'Ts sum_k sum_i e_i(k)^2'),
    StudyMetric('iae', 'rad s', 'Ts sum_k sum_i |e_i(k)|'),
    StudyMetric('itae', 'rad s^2', 'Ts sum_k t_k sum_i |e_i(k)|'),
    StudyMetric('torque_total_variation', 'N m',
                'sum_{k>=1} sum_i |u_i(k) - u_i(k-1)|'),
    StudyMetric('control_energy', 'N^2 m^2 s', 'Ts sum_k sum_i u_i(k)^2'),
    StudyMetric('max_abs_torque', 'N m', 'max_k max_i |u_i(k)|'),
    StudyMetric('fraction_sigma_within_epsilon', '1',
                'share of the samples with ||sigma(k)|| <= epsilon'),
    StudyMetric('reaching_time', 's', 'first t_k with ||sigma(k)|| <= epsilon (inf if never)'),
    StudyMetric('diverged', '', '1 if some sample has a non-finite e, sigma or u, or '
                '|e_i| > the divergence bound; then every other metric is nan'),
    StudyMetric('diverged_time', 's', 't_k of the first such sample (nan if none)'),
)
STUDY_METRIC_NAMES = tuple(metric.name for metric in STUDY_METRICS)


def metric_unit(column: str) -> str:
    """Return the unit of a metric column: a study metric or a per-joint one, name[i]."""
    for metric in STUDY_METRICS:
        if metric.name == column:
            return metric.unit
    return JOINT_METRICS[column.split('[', 1)[0]][0]


def sample_terms(
    error: FloatArray, sigma: FloatArray, torque: FloatArray, previous_torque: FloatArray,
    time: float | FloatArray, epsilon: FloatArray,
) -> dict[str, FloatArray]:
    """Return the per-sample terms the study metrics are sums or maxima of.

    The one definition of each term, for one sample of a batch (arrays (n, S), a time t_k,
    epsilon (S,)) or for whole runs (arrays (n, S, L), times (L,), epsilon (S, 1)); the sums
    and maxima over the joints are in joint order (`joint_sum`, `joint_max`, `joint_norm`).

    Args:
        error: e(k) = q(k) - qd(k) [rad].
        sigma: sigma(k) of eq. (8) [rad].
        torque: u(k), the torque held over [t_k, t_k+1) [N m].
        previous_torque: u(k - 1) [N m].
        time: t_k [s].
        epsilon: Boundary-layer width [rad].

    Returns:
        squared sum_i e_i^2, absolute sum_i |e_i|, time_weighted t_k sum_i |e_i|, largest
        max_i |e_i|, variation sum_i |u_i(k) - u_i(k-1)|, power sum_i u_i^2, largest_torque
        max_i |u_i|, sigma_norm ||sigma|| (hypot for two joints), within sigma_norm <= epsilon.

    """
    if len(error) == 2:  # the paper's arm, written out: the batch's hot path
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
    absolute = np.abs(error)
    absolute_sum = joint_sum(absolute)
    sigma_norm = joint_norm(sigma)
    return {
        'squared': joint_sum(error * error),
        'absolute': absolute_sum,
        'time_weighted': time * absolute_sum,
        'largest': joint_max(absolute),
        'variation': joint_sum(np.abs(torque - previous_torque)),
        'power': joint_sum(torque * torque),
        'largest_torque': joint_max(np.abs(torque)),
        'sigma_norm': sigma_norm,
        'within': sigma_norm <= epsilon,
    }


def runaway_samples(error: FloatArray, sigma: FloatArray, torque: FloatArray,
                    divergence_bound: float) -> NDArray[np.bool_]:
    """Return which samples run away: a non-finite e, sigma or u, or |e_i| > the bound.

    Args:
        error: e [rad], shape (n, ...).
        sigma: sigma [rad], shape (n, ...).
        torque: u [N m], shape (n, ...).
        divergence_bound: The bound on |e_i| [rad].

    Returns:
        Shape (...).

    """
    finite = np.isfinite(error).all(axis=0) & np.isfinite(sigma).all(axis=0)
    finite &= np.isfinite(torque).all(axis=0)
    return ~finite | (joint_max(np.abs(error)) > divergence_bound)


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
        joint_metrics: Per-joint metrics to report too (`joint_metrics.JOINT_METRICS`), with
            `add_sample` only.

    """

    def __init__(self, sample_time: float, epsilon: ArrayLikeFloat,
                 sample_count: ArrayLikeInt, change_sample: ArrayLikeInt,
                 divergence_bound: float = DEFAULT_DIVERGENCE_BOUND,
                 window_samples: int | None = None,
                 joint_metrics: Sequence[str] = ()) -> None:
        self.sample_time = float(sample_time)
        self.epsilon = np.asarray(epsilon, dtype=np.float64)
        self.sample_count = np.asarray(sample_count, dtype=np.int64)
        self.change_sample = np.asarray(change_sample, dtype=np.int64)
        self.divergence_bound = float(divergence_bound)
        self.joint_count = 2
        """n, taken from the first samples added (the RMS error divides by n N)."""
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
        self.joint_metrics = tuple(joint_metrics)
        self._joints: JointMetricsAccumulator | None = None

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
            error: e(k) [rad], shape (n, S).
            sigma: sigma(k) [rad], shape (n, S).
            torque: u(k) [N m], shape (n, S); kept (not copied) as u(k - 1) of the next call.
            time: t_k [s].

        """
        self.joint_count = len(error)
        if sample in self._mask_samples:
            self._set_masks(sample)
        previous = torque if self._previous_torque is None else self._previous_torque
        terms = sample_terms(error, sigma, torque, previous, time, self.epsilon)
        counted, before, after = self._counted, self._before, self._after
        if self.joint_metrics:
            if self._joints is None:
                self._joints = JointMetricsAccumulator(self.joint_metrics, len(error),
                                                       len(self.epsilon))
            self._joints.add_sample(sample, error, torque, previous, counted, before, after)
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
            rows: The block's samples as the batch holds them: shape (L, 3n, S), rows e,
                sigma, u (n each, `sample_rows`) per sample.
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
        block = rows[:, :, suspect].transpose(1, 0, 2)  # (3n, L, m)
        errors, sigmas, torques = sample_rows(len(block) // 3)
        runaway = runaway_samples(block[errors], block[sigmas], block[torques],
                                  self.divergence_bound)
        samples = np.arange(first, first + len(rows))
        runaway &= samples[:, np.newaxis] < self.sample_count[suspect]
        found = runaway.any(axis=0)
        self._diverged_time[np.flatnonzero(suspect)[found]] = times[
            runaway[:, found].argmax(axis=0)]

    def add_runs(self, error: FloatArray, sigma: FloatArray, torque: FloatArray,
                 times: FloatArray) -> None:
        """Add whole runs at once, from sample 0 (instead of add_sample).

        Args:
            error: e [rad], shape (n, S, L).
            sigma: sigma [rad], shape (n, S, L).
            torque: u [N m], shape (n, S, L).
            times: t_k [s], shape (L,).

        """
        self.joint_count = len(error)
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
        n = self.joint_count
        squared = self._squared_before + self._squared_after
        with np.errstate(invalid='ignore', divide='ignore'):
            metrics: dict[str, NDArray] = {
                'rms_error': np.sqrt(squared / (n * count)),
                'max_abs_error': np.maximum(self._max_before, self._max_after),
                'rms_error_before_change': np.where(
                    before_count > 0, np.sqrt(self._squared_before / (n * before_count)),
                    np.nan),
                'max_abs_error_before_change': np.where(
                    before_count > 0, self._max_before, np.nan),
                'rms_error_after_change': np.where(
                    after_count > 0, np.sqrt(self._squared_after / (n * after_count)), np.nan),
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
        if self._joints is not None:
            metrics.update(self._joints.result(ts, count, before_count, diverged))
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
