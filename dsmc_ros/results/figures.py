"""The paper's Figure 2 (and a sliding-surface panel) from a Trajectory, with matplotlib (Agg).

A panel per quantity, one line per joint (any number of joints; the paper's two in blue and
red, more in matplotlib's tab10 colours).
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use('Agg')  # no display on our machines; the files are the product

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .timing import DurationHistogram  # noqa: E402
from ..core.record import Trajectory  # noqa: E402
from ..core.study_metrics import joint_norm  # noqa: E402

_JOINT_COLOURS = ('tab:blue', 'tab:red')
_MORE_COLOURS = ('tab:blue', 'tab:orange', 'tab:green', 'tab:red', 'tab:purple', 'tab:brown',
                 'tab:pink', 'tab:gray', 'tab:olive', 'tab:cyan')
_MAX_POINTS = 20_000


def joint_colours(count: int) -> tuple[str, ...]:
    """Return one colour per joint: the paper's blue and red for two, tab10 for more."""
    palette = _JOINT_COLOURS if count <= 2 else _MORE_COLOURS
    return tuple(palette[i % len(palette)] for i in range(count))


def _decimate(trajectory: Trajectory) -> slice:
    """Plot at most about _MAX_POINTS points per line; 120,000 samples are unreadable anyway."""
    return slice(None, None, max(1, len(trajectory.t) // _MAX_POINTS))


def _mark_events(axis: plt.Axes, trajectory: Trajectory, label: bool) -> None:
    mass_label = 'mass change' if label else None
    parameter_label = 'parameter change' if label else None
    for event in trajectory.events:
        if event.kind == 'mass' and event.values.get('source') == 'initial':
            continue
        if event.kind == 'mass':
            axis.axvline(event.time, color='k', linestyle='--', linewidth=1.0, label=mass_label)
            mass_label = None
        else:
            axis.axvline(event.time, color='tab:green', linestyle=':', linewidth=1.0,
                         label=parameter_label)
            parameter_label = None


def plot_figure2(
    trajectory: Trajectory, path: str | Path, sigma_panel: bool = False, title: str = '',
    dpi: int = 110,
) -> None:
    """Write the paper's Figure 2: (a) position errors, (b) control torques, (c) trajectories.

    With `sigma_panel`, a fourth panel (d) shows ||sigma(k)|| with the epsilon boundary layer.
    Mass changes are dashed black lines, parameter changes dotted green lines. One line per
    joint; with more than two joints the legends stand right of the panels and the
    references share one entry.
    """
    panels = 4 if sigma_panel else 3
    many = len(trajectory.joints) > 2
    figure, axes = plt.subplots(panels, 1, figsize=(11.5 if many else 9, 3.0 * panels),
                                sharex=True, constrained_layout=True)
    every = _decimate(trajectory)
    t = trajectory.t[every]
    error = trajectory.error[every]
    colours = joint_colours(len(trajectory.joints))
    for index, name in enumerate(trajectory.joints):
        colour = colours[index]
        axes[0].plot(t, error[:, index], color=colour, label=f'e{index + 1} ({name})')
        axes[1].plot(t, trajectory.tau[every, index], color=colour,
                     label=f'tau{index + 1} ({name})')
        axes[2].plot(t, trajectory.q[every, index], color=colour,
                     label=f'q{index + 1} ({name})')
        reference = f'qd{index + 1} (reference)' if not many else (
            'qd (references, dashed)' if index == 0 else None)
        axes[2].plot(t, trajectory.qd[every, index], color=colour, linestyle='--',
                     linewidth=1.0, label=reference)
    axes[0].set_ylabel('position error [rad]')
    axes[0].set_title('(a) position errors e = q - qd')
    axes[1].set_ylabel('torque [N m]')
    axes[1].set_title('(b) control torques')
    axes[2].set_ylabel('angle [rad]')
    axes[2].set_title('(c) link trajectories and reference')
    if sigma_panel:
        norm = joint_norm(trajectory.sigma[every].T)
        axes[3].plot(t, norm, color='black' if many else 'tab:purple', label='||sigma||')
        for index in range(trajectory.sigma.shape[1]):
            axes[3].plot(t, trajectory.sigma[every, index], linewidth=0.8,
                         color=colours[index], alpha=0.7, label=f'sigma{index + 1}')
        axes[3].axhspan(-trajectory.epsilon, trajectory.epsilon, color='tab:orange', alpha=0.2,
                        label=f'+/- epsilon = {trajectory.epsilon:g} rad')
        axes[3].set_ylabel('sliding surface [rad]')
        axes[3].set_title('(d) sliding surface sigma(k) = e(k) + Lambda e(k-1)')
    for index, axis in enumerate(axes):
        _mark_events(axis, trajectory, label=True)
        axis.grid(True, alpha=0.3)
        if many:
            axis.legend(loc='upper left', bbox_to_anchor=(1.01, 1.0), fontsize='small')
        else:
            axis.legend(loc='upper right', fontsize='small', ncol=2)
    axes[-1].set_xlabel('time [s]')
    if title:
        figure.suptitle(title)
    figure.savefig(path, dpi=dpi)
    plt.close(figure)


def plot_timing(histograms: dict[str, DurationHistogram], path: str | Path,
                title: str = '') -> None:
    """Write the loop's timing histograms: answer latency and tick jitter [us], log scale.

    Args:
        histograms: 'latency' and/or 'jitter' (dsmc_ros.results.timing), as the plant sent
            them on /diagnostics.
        path: The PNG to write.
        title: The figure's title.

    """
    names = [name for name in ('latency', 'jitter')
             if name in histograms and histograms[name].count]
    if not names:
        return
    labels = {'latency': 'answer latency (state published to its answer taken)',
              'jitter': 'tick jitter (how late each state was published)'}
    figure, axes = plt.subplots(len(names), 1, figsize=(9, 3.2 * len(names)),
                                constrained_layout=True, squeeze=False)
    for axis, name in zip(axes[:, 0], names):
        histogram = histograms[name]
        bins = list(histogram.bins())
        lows = np.array([max(low, 1e-7) for low, _, _ in bins]) * 1e6
        highs = np.array([min(high, 1e3) for _, high, _ in bins]) * 1e6
        counts = np.array([count for _, _, count in bins], dtype=float)
        axis.bar(lows, counts, width=highs - lows, align='edge', color='tab:blue',
                 edgecolor='none')
        for fraction, style in ((0.5, '--'), (0.99, ':')):
            axis.axvline(histogram.percentile(fraction) * 1e6, color='k', linestyle=style,
                         linewidth=1.0, label=f'p{round(fraction * 100)} '
                         f'{histogram.percentile(fraction) * 1e6:.0f} us')
        axis.axvline(histogram.maximum * 1e6, color='tab:red', linewidth=1.0,
                     label=f'max {histogram.maximum * 1e6:.0f} us')
        axis.set_xscale('log')
        axis.set_yscale('log')
        axis.set_xlabel('[us]')
        axis.set_ylabel('samples')
        axis.set_title(f'{labels[name]}: {histogram.count} samples')
        axis.grid(True, alpha=0.3)
        axis.legend(loc='upper right', fontsize='small')
    if title:
        figure.suptitle(title)
    figure.savefig(path, dpi=90)
    plt.close(figure)
