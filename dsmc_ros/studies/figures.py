"""The figures of a study, with matplotlib (Agg): what a person looks at first.

- heatmap: a metric over two grid parameters (one map per value of a third, `panels`),
  reduced over the cell's scenarios (`reduce`: max by default, the worst case over the draws);
  a cell where some scenario diverged is black and says so;
- histogram: the distribution of a metric over the scenarios (one per value of `by`);
- boxplot: a metric side by side for each value of a grid parameter (e.g. the laws);
- scatter: a metric against a varied parameter (coloured by `by`);
- joints: a per-joint metric, one box per joint, or with `x` against a varied parameter, one
  colour per joint (which joint fails, and where).

Diverged scenarios have no metrics; each figure counts them in its labels.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use('Agg')  # no display on our machines; the files are the product

from matplotlib.colors import LogNorm, Normalize  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from .scenarios import Scenario  # noqa: E402
from .spec import default_figure_file, FigureSpec, StudyParameter, StudySpec  # noqa: E402
from ..core.joint_metrics import joint_column  # noqa: E402
from ..core.study_metrics import metric_unit  # noqa: E402

_DPI = 90


def _label(value: Any) -> str:
    return f'{value:g}' if isinstance(value, float) else str(value)


def _metric_label(metric: str) -> str:
    unit = metric_unit(metric)
    return f'{metric} [{unit}]' if unit and unit != '1' else metric


def _column(spec: StudySpec, scenarios: Sequence[Scenario],
            parameter: StudyParameter) -> list[Any]:
    position = [p.text for p in spec.varied].index(parameter.text)
    return [s.values[position] for s in scenarios]


def _heatmap(figure: FigureSpec, spec: StudySpec, scenarios: Sequence[Scenario],
             metrics: Mapping[str, NDArray], path: Path) -> None:
    values = metrics[figure.metric]
    diverged = metrics['diverged']
    assert figure.x is not None and figure.y is not None
    xs, ys = spec.grid[figure.x], spec.grid[figure.y]
    panels = spec.grid[figure.panels] if figure.panels is not None else (None,)
    x_of = _column(spec, scenarios, figure.x)
    y_of = _column(spec, scenarios, figure.y)
    panel_of = _column(spec, scenarios, figure.panels) if figure.panels else [None] * len(x_of)
    reduce = {'max': np.max, 'mean': np.mean, 'min': np.min}[figure.reduce]
    maps = np.full((len(panels), len(ys), len(xs)), np.nan)
    broken = np.zeros(maps.shape, dtype=bool)
    cells: dict[tuple[int, int, int], list[int]] = {}
    for index, (x, y, panel) in enumerate(zip(x_of, y_of, panel_of)):
        key = (panels.index(panel), ys.index(y), xs.index(x))
        cells.setdefault(key, []).append(index)
    for key, rows in cells.items():
        if diverged[rows].any():
            broken[key] = True
        else:
            maps[key] = reduce(values[rows])
    finite = maps[np.isfinite(maps)]
    positive = finite[finite > 0]
    norm = (LogNorm(positive.min(), positive.max()) if positive.size and positive.size ==
            finite.size and positive.max() > 10 * positive.min()
            else Normalize(finite.min(), finite.max()) if finite.size else Normalize(0, 1))
    width = min(16.0, 1.2 + len(panels) * (1.0 + 0.55 * len(xs)))
    fig, axes = plt.subplots(1, len(panels), figsize=(width, 1.6 + 0.42 * len(ys)),
                             squeeze=False, constrained_layout=True)
    image = None
    for number, (axis, panel) in enumerate(zip(axes[0], panels)):
        data = np.ma.masked_invalid(maps[number])
        cmap = plt.get_cmap('viridis').with_extremes(bad='white')
        image = axis.imshow(data, origin='lower', aspect='auto', cmap=cmap, norm=norm)
        for (row, column), value in np.ndenumerate(maps[number]):
            if broken[number, row, column]:
                axis.add_patch(plt.Rectangle((column - 0.5, row - 0.5), 1, 1, color='black'))
                axis.text(column, row, 'div.', ha='center', va='center', color='white',
                          fontsize=7)
            elif np.isfinite(value) and len(xs) * len(ys) <= 200:
                shade = norm(value)
                axis.text(column, row, f'{value:.2g}', ha='center', va='center', fontsize=7,
                          color='black' if shade > 0.6 else 'white')
        axis.set_xticks(range(len(xs)), [_label(x) for x in xs], fontsize=8)
        axis.set_yticks(range(len(ys)), [_label(y) for y in ys], fontsize=8)
        axis.set_xlabel(figure.x.text)
        if number == 0:
            axis.set_ylabel(figure.y.text)
        if panel is not None and figure.panels is not None:
            axis.set_title(f'{figure.panels.text} = {_label(panel)}', fontsize=9)
    draws = f' over {spec.draws} draws' if spec.draws > 1 else ''
    fig.colorbar(image, ax=axes[0].tolist(),
                 label=f'{figure.reduce} {_metric_label(figure.metric)}{draws}')
    fig.suptitle(figure.title or f'{spec.name}: {figure.reduce} {figure.metric} '
                 f'(black: some scenario diverged)', fontsize=10)
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)


def _groups(figure: FigureSpec, spec: StudySpec,
            scenarios: Sequence[Scenario]) -> list[tuple[str, list[int]]]:
    if figure.by is None:
        return [('all', list(range(len(scenarios))))]
    of = _column(spec, scenarios, figure.by)
    return [(_label(value), [i for i, v in enumerate(of) if v == value])
            for value in spec.grid[figure.by]]


def _histogram(figure: FigureSpec, spec: StudySpec, scenarios: Sequence[Scenario],
               metrics: Mapping[str, NDArray], path: Path) -> None:
    values, diverged = metrics[figure.metric], metrics['diverged']
    fig, axis = plt.subplots(figsize=(7.0, 4.0), constrained_layout=True)
    finite = values[np.isfinite(values) & ~diverged]
    edges = np.histogram_bin_edges(finite, bins=figure.bins) if finite.size else figure.bins
    for label, rows in _groups(figure, spec, scenarios):
        group = values[rows][~diverged[rows]]
        group = group[np.isfinite(group)]
        failed = int(diverged[rows].sum())
        name = label if figure.by is not None else 'scenarios'
        axis.hist(group, bins=edges, histtype='step', linewidth=1.5,
                  label=f'{name} ({len(group)}' + (f', {failed} diverged)' if failed else ')'))
    axis.set_xlabel(_metric_label(figure.metric))
    axis.set_ylabel('scenarios')
    axis.legend(title=figure.by.text if figure.by else None, fontsize=8)
    axis.grid(alpha=0.3)
    axis.set_title(figure.title or f'{spec.name}: {figure.metric} over {len(values)} '
                   'scenarios', fontsize=10)
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)


def _boxplot(figure: FigureSpec, spec: StudySpec, scenarios: Sequence[Scenario],
             metrics: Mapping[str, NDArray], path: Path) -> None:
    values, diverged = metrics[figure.metric], metrics['diverged']
    groups = _groups(figure, spec, scenarios)
    fig, axis = plt.subplots(figsize=(max(7.0, 1.6 * len(groups)), 4.2),
                             constrained_layout=True)
    data, labels = [], []
    for label, rows in groups:
        group = values[rows][~diverged[rows]]
        data.append(group[np.isfinite(group)])
        failed = int(diverged[rows].sum())
        labels.append(label + (f'\n({failed} of {len(rows)} diverged)' if failed else ''))
    axis.boxplot(data, whis=(0, 100))
    axis.set_xticks(range(1, len(labels) + 1), labels, fontsize=8)
    positive = [d for d in data if d.size]
    if positive and min(d.min() for d in positive) > 0 and (
            max(d.max() for d in positive) > 20 * min(d.min() for d in positive)):
        axis.set_yscale('log')
    axis.set_xlabel(figure.by.text if figure.by else '')
    axis.set_ylabel(_metric_label(figure.metric))
    axis.grid(alpha=0.3, axis='y')
    axis.set_title(figure.title or f'{spec.name}: {figure.metric} (whiskers: min and max)',
                   fontsize=10)
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)


def _scatter(figure: FigureSpec, spec: StudySpec, scenarios: Sequence[Scenario],
             metrics: Mapping[str, NDArray], path: Path) -> None:
    values, diverged = metrics[figure.metric], metrics['diverged']
    assert figure.x is not None
    xs = np.asarray(_column(spec, scenarios, figure.x), dtype=float)
    fig, axis = plt.subplots(figsize=(7.0, 4.0), constrained_layout=True)
    for label, rows in _groups(figure, spec, scenarios):
        rows = np.asarray(rows)
        healthy = rows[~diverged[rows]]
        failed = int(diverged[rows].sum())
        name = label if figure.by is not None else 'scenarios'
        axis.scatter(xs[healthy], values[healthy], s=10,
                     label=name + (f' ({failed} diverged)' if failed else ''))
    axis.set_xlabel(figure.x.text)
    axis.set_ylabel(_metric_label(figure.metric))
    axis.legend(title=figure.by.text if figure.by else None, fontsize=8)
    axis.grid(alpha=0.3)
    axis.set_title(figure.title or f'{spec.name}: {figure.metric} against {figure.x.text}',
                   fontsize=10)
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)


def _joints(figure: FigureSpec, spec: StudySpec, scenarios: Sequence[Scenario],
            metrics: Mapping[str, NDArray], path: Path) -> None:
    diverged = metrics['diverged']
    columns = [metrics[joint_column(figure.metric, joint)] for joint in range(len(spec.joints))]
    failed = int(diverged.sum())
    note = f' ({failed} diverged, left out)' if failed else ''
    if figure.x is None:
        fig, axis = plt.subplots(figsize=(max(7.0, 1.1 * len(columns)), 4.2),
                                 constrained_layout=True)
        data = [values[~diverged & np.isfinite(values)] for values in columns]
        axis.boxplot(data, whis=(0, 100))
        axis.set_xticks(range(1, len(columns) + 1), list(spec.joints), fontsize=8,
                        rotation=20)
        axis.set_xlabel('joint' + note)
        title = f'{spec.name}: {figure.metric} per joint (whiskers: min and max)'
    else:
        xs = np.asarray(_column(spec, scenarios, figure.x), dtype=float)
        fig, axis = plt.subplots(figsize=(7.5, 4.2), constrained_layout=True)
        for name, values in zip(spec.joints, columns):
            axis.scatter(xs[~diverged], values[~diverged], s=6, label=name)
        axis.set_xlabel(figure.x.text + note)
        axis.legend(fontsize=7, markerscale=2, loc='best')
        title = f'{spec.name}: {figure.metric} per joint against {figure.x.text}'
    axis.set_ylabel(_metric_label(figure.metric))
    axis.grid(alpha=0.3)
    axis.set_title(figure.title or title, fontsize=10)
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)


_DRAWERS = {'heatmap': _heatmap, 'histogram': _histogram, 'boxplot': _boxplot,
            'scatter': _scatter, 'joints': _joints}


def draw_figures(spec: StudySpec, scenarios: Sequence[Scenario],
                 metrics: Mapping[str, NDArray], output: Path) -> list[Path]:
    """Draw every figure of the study into `output`; return their paths."""
    paths = []
    for figure in spec.figures:
        path = output / (figure.file or default_figure_file(figure))
        _DRAWERS[figure.kind](figure, spec, scenarios, metrics, path)
        paths.append(path)
    return paths
