"""The report page of a study: report.html beside results.csv, summary.json and the figures.

`write_study_report` shows the study (its file, base, what it varies, how many scenarios and
how many diverged, warnings at the top when some did), the statistics of each metric over the
scenarios that did not diverge, the best and the worst scenario by the study's first metric
with their parameters (and the best grid point of summary.json), and each figure with one
sentence on how to read it. The building blocks and the style are the run report's
(dsmc_ros.results.report): one HTML file, no script, images as relative files.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .scenarios import Scenario
from .spec import default_figure_file, FigureSpec, StudySpec
from ..results.report import Figure, figure, page, REPORT_FILE, table, warnings_block

_LISTED_DIVERGED = 5


def how_to_read(item: FigureSpec, spec: StudySpec) -> str:
    """Return one sentence on how to read a figure of the study."""
    draws = f' over the {spec.draws} draws of each cell' if spec.draws > 1 else ''
    if item.kind == 'heatmap':
        panels = f', one map per value of {item.panels.text}' if item.panels else ''
        return (f'Each cell is the {item.reduce} of {item.metric}{draws} at that '
                f'{item.x.text} (across) and {item.y.text} (up){panels}; lighter is larger, and '
                'a black cell had a scenario that diverged.')
    if item.kind == 'histogram':
        by = f', one outline per {item.by.text}' if item.by else ''
        return (f'How many scenarios gave each value of {item.metric}{by}: a narrow peak is a '
                'controller that behaves the same across the scenarios, a long tail its '
                'outliers.')
    if item.kind == 'boxplot':
        by = item.by.text if item.by else 'group'
        return (f'{item.metric} for each {by}: the box holds the middle half of the '
                'scenarios, the line in it the median, the whiskers the minimum and maximum; '
                'lower boxes track better.')
    if item.kind == 'joints':
        joints = ', '.join(spec.joints)
        if item.x is None:
            return (f'{item.metric} of each joint ({joints}) over the scenarios: a box holds '
                    'the middle half, the whiskers the minimum and maximum; the highest box is '
                    'the joint that limits the controller.')
        return (f'{item.metric} of each joint ({joints}) against {item.x.text}, one colour per '
                'joint: where a joint leaves the others is where its gain runs out.')
    return (f'{item.metric} of every scenario against {item.x.text if item.x else "its value"}'
            + (f', coloured by {item.by.text}' if item.by else '')
            + ': a trend is how much that parameter matters, the spread what the rest adds.')


def _ranked(spec: StudySpec, metrics: Mapping[str, NDArray]) -> tuple[str | None, NDArray]:
    """Return the ranking metric (the first reported one) and the scenarios it ranks."""
    reported = [name for name in spec.metrics if name != 'diverged']
    if not reported:
        return None, np.array([], dtype=np.intp)
    values = metrics[reported[0]]
    healthy = np.flatnonzero(~metrics['diverged'] & np.isfinite(values))
    return reported[0], healthy[np.argsort(values[healthy], kind='stable')]


def _scenario_rows(spec: StudySpec, scenarios: Sequence[Scenario],
                   metrics: Mapping[str, NDArray], picks: Sequence[tuple[str, int]]) -> str:
    by_index = {scenario.index: scenario for scenario in scenarios}
    names = [name for name in spec.metrics if name != 'diverged']
    header = ['', 'scenario', *(p.text for p in spec.varied), *names]
    rows = [[label, index, *by_index[index].values,
             *(float(metrics[name][index]) for name in names)] for label, index in picks]
    return table(rows, header)


def write_study_report(output: Path, spec: StudySpec, scenarios: Sequence[Scenario],
                       metrics: Mapping[str, NDArray], summary: Mapping[str, Any],
                       elapsed: float | None = None) -> Path:
    """Write output/report.html for a study; return its path."""
    diverged = np.flatnonzero(metrics['diverged'])
    warnings = []
    if diverged.size:
        listed = ', '.join(str(int(i)) for i in diverged[:_LISTED_DIVERGED])
        warnings.append(f'{diverged.size} of {len(scenarios)} scenarios diverged (|e| beyond '
                        f'{spec.divergence_bound:g} rad or not finite); their metrics are left '
                        f'out of the statistics. First: {listed}.')
    facts = [('study file', spec.path.name), ('description', spec.description or '-'),
             ('base params file', spec.base_text),
             ('joints', ', '.join(spec.joints) or '-'), ('scenarios', len(scenarios)),
             ('grid points x draws', f'{spec.grid_points} x {spec.draws}'),
             ('seed', spec.seed), ('diverged', int(diverged.size)),
             ('set', ', '.join(f'{p.text} = {v}' for p, v in spec.fixed.items()) or '-'),
             ('grid', '; '.join(f'{p.text}: {", ".join(map(str, v))}'
                                for p, v in spec.grid.items()) or '-'),
             ('Monte Carlo', '; '.join(f'{p.text}: {d.kind}{tuple(d.arguments)}'
                                       for p, d in spec.distributions.items()) or '-')]
    if elapsed is not None:
        facts.append(('wall time [s]', float(elapsed)))
    units = summary.get('units', {})
    statistics = [[name, units.get(name, ''), *(stats.get(key) for key in (
        'count', 'min', 'p05', 'median', 'mean', 'p95', 'max'))]
        for name, stats in summary.get('metrics', {}).items()]
    body = [warnings_block(warnings, 'no scenario diverged'), '<h2>The study</h2>',
            table(facts),
            '<h2>Metrics over the scenarios that did not diverge</h2>',
            table(statistics, ('metric', 'unit', 'count', 'min', 'p05', 'median', 'mean', 'p95',
                               'max'))]
    metric, order = _ranked(spec, metrics)
    if metric is not None and order.size:
        picks = [('best', int(order[0])), ('worst', int(order[-1]))]
        body += [f'<h2>Best and worst scenario by {metric}</h2>',
                 _scenario_rows(spec, scenarios, metrics, picks)]
    best = summary.get('best')
    if best:
        point = ', '.join(f'{k} = {v}' for k, v in best['point'].items())
        body += ['<h2>Best grid point</h2>',
                 table([(best['by'], point)], ('chosen by', 'grid point'))]
    for item in spec.figures:
        body.append(_figure(item, spec))
    body.append('<p>Every scenario with its parameters and metrics: <a href="results.csv">'
                'results.csv</a>; the statistics: <a href="summary.json">summary.json</a>.</p>')
    target = output / REPORT_FILE
    target.write_text(page(f'Study {spec.name}', f'{len(scenarios)} scenarios, '
                           f'{diverged.size} diverged', body), encoding='utf-8')
    return target


def _figure(item: FigureSpec, spec: StudySpec) -> str:
    file = item.file or default_figure_file(item)
    return figure(Figure(file, how_to_read(item, spec), item.title or f'{item.kind} of '
                         f'{item.metric}'))
