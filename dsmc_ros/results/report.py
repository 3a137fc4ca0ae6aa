"""One report page per run: report.html beside the figures, readable in any browser, offline.

`write_run_report` writes what the run was (params file, law, gains, robot, Ts, mode), its
warnings at the top (divergence, gaps in a recorded bag, deadline misses, a replay that does not
match), the metrics table, the figures and the animation, and the loop's timing for a realtime
run. The page is self-contained: one HTML file with its style inline and no script, the images
and the animation linked as relative files of the same folder (so the folder can be moved or
copied whole; decision: not data URIs, which would copy a GIF of megabytes into the page), no
network. `page`, `table`, `figure` and `warnings_block` are the building blocks the study's
report (dsmc_ros.studies.report) uses too.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
import html
import math
from pathlib import Path
from typing import Any

from ..core.scenario import ControllerConfig, PlantConfig
from ..core.two_link_arm import TwoLinkArm

REPORT_FILE = 'report.html'

_STYLE = """
body { font-family: sans-serif; margin: 1.5em auto; max-width: 1100px; color: #222;
       background: #fff; line-height: 1.4; }
h1 { font-size: 1.5em; margin-bottom: 0.2em; } h2 { font-size: 1.2em; margin-top: 1.6em; }
.subtitle { color: #555; margin-top: 0; }
.warnings { background: #fde2e1; border: 2px solid #b3261e; padding: 0.6em 1em;
            margin: 1em 0; }
.warnings h2 { margin: 0 0 0.3em 0; color: #b3261e; }
.ok { background: #e3f1e4; border: 1px solid #2e7d32; padding: 0.4em 1em; margin: 1em 0; }
table { border-collapse: collapse; margin: 0.5em 0; font-size: 0.92em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.6em; text-align: left; }
th { background: #eee; } td.number { text-align: right; font-family: monospace; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { color: #444; font-size: 0.92em; margin-top: 0.3em; }
"""


@dataclass(frozen=True)
class Figure:
    """An image of the page: a file beside report.html and one sentence on how to read it."""

    file: str
    caption: str
    title: str = ''


def plain(value: Any) -> str:
    """Return a value as text: floats in 4 significant digits, tuples joined, None as '-'."""
    if value is None:
        return '-'
    if isinstance(value, bool):
        return 'yes' if value else 'no'
    if isinstance(value, float):
        return 'inf' if math.isinf(value) else f'{value:.4g}'
    if isinstance(value, (tuple, list)):
        return ', '.join(plain(v) for v in value)
    return str(value)


def _text(value: Any) -> str:
    return html.escape(plain(value))


def table(rows: Sequence[Sequence[Any]], header: Sequence[str] = ()) -> str:
    """Return an HTML table; numbers are right-aligned, everything is escaped."""
    parts = ['<table>']
    if header:
        parts.append('<tr>' + ''.join(f'<th>{html.escape(h)}</th>' for h in header) + '</tr>')
    for row in rows:
        cells = []
        for value in row:
            number = isinstance(value, (int, float)) and not isinstance(value, bool)
            cells.append(f'<td class="number">{_text(value)}</td>' if number
                         else f'<td>{_text(value)}</td>')
        parts.append('<tr>' + ''.join(cells) + '</tr>')
    return '\n'.join(parts + ['</table>'])


def figure(item: Figure) -> str:
    """Return a figure element: the image (a relative file) and its caption."""
    title = f'<h2>{html.escape(item.title)}</h2>\n' if item.title else ''
    return (f'{title}<figure><img src="{html.escape(item.file, quote=True)}" '
            f'alt="{html.escape(item.title or item.file, quote=True)}">'
            f'<figcaption>{html.escape(item.caption)}</figcaption></figure>')


def warnings_block(warnings: Sequence[str],
                   none: str = 'no divergence, no gaps, no deadline misses') -> str:
    """Return the warnings box (or a short line saying what was checked and not found)."""
    if not warnings:
        return f'<div class="ok">No warnings: {html.escape(none)}.</div>'
    items = ''.join(f'<li>{html.escape(text)}</li>' for text in warnings)
    return f'<div class="warnings"><h2>Warnings</h2><ul>{items}</ul></div>'


def page(title: str, subtitle: str, body: Sequence[str]) -> str:
    """Return the whole HTML document."""
    return '\n'.join([
        '<!DOCTYPE html>', '<html lang="en">', '<head>', '<meta charset="utf-8">',
        f'<title>{html.escape(title)}</title>', f'<style>{_STYLE}</style>', '</head>', '<body>',
        f'<h1>{html.escape(title)}</h1>', f'<p class="subtitle">{html.escape(subtitle)}</p>',
        *body, '</body>', '</html>', ''])


def _gain(value: Any) -> Any:
    return value if isinstance(value, float) else tuple(value)


def describe_robot(plant: PlantConfig) -> str:
    """Return one line on the arm: the closed form's parameters, or the URDF's name."""
    model = plant.model
    if isinstance(model, TwoLinkArm):
        arm = model.params
        return (f"the paper's two-link arm, eq. (29) in closed form: m1 = {arm.m1:g} kg, "
                f'm2 = {arm.m2:g} kg, l1 = {arm.l1:g} m, l2 = {arm.l2:g} m, g = {arm.g:g} m/s^2')
    urdf = getattr(model, 'urdf', None)
    name = getattr(urdf, 'name', '') or type(model).__name__
    return f'{name} (URDF under pinocchio), {model.joint_count} joints'


def scenario_facts(plant: PlantConfig, controller: ControllerConfig, params: Path | None,
                   mode: str) -> list[tuple[str, Any]]:
    """Return the rows of 'what the run was' for a scenario."""
    gains = controller.gains
    change = (f'{plant.scheduled_change.describe()} at t = {plant.mass_change_time:g} s'
              if plant.mass_change_sample is not None else 'none')
    return [
        ('params file', str(params) if params is not None else 'none (defaults)'),
        ('mode', mode),
        ('law', f'{gains.law.value}, eq. {gains.law.equation}'),
        ('Lambda', _gain(gains.lambdas)),
        ('eta_eq; eta_sm [N m]',
         f'{plain(_gain(gains.eta_eq))}; {plain(_gain(gains.eta_sm))}'),
        ('epsilon [rad]', _gain(gains.epsilon)),
        ('torque limit [N m]', _gain(gains.torque_limit)),
        ('robot', describe_robot(plant)),
        ('joints', ', '.join(plant.joints)),
        ('Ts [s]', plant.sample_time),
        ('RK4 substeps', plant.substeps),
        ('payload change', change),
    ]


def run_warnings(metrics: Mapping[str, Any]) -> list[str]:
    """Return the warnings of a run's metrics.json: divergence, gaps, deadline misses, replay."""
    warnings = []
    if not metrics.get('finite', True):
        warnings.append('The state diverged (not finite): the figures show where.')
    study = metrics.get('study_metrics') or {}
    if study.get('diverged') and metrics.get('finite', True):
        warnings.append(f'|e| exceeded the divergence bound at t = {study.get("diverged_time")} '
                        's.')
    loop = metrics.get('loop') or {}
    for topic, gap in (loop.get('gaps') or {}).items():
        first = ', '.join(str(k) for k in gap.get('first_missing', []))
        warnings.append(f'The bag has gaps: {topic} lacks {gap.get("missing")} sample(s) '
                        f'(first: {first}).')
    timing = loop.get('timing') or {}
    misses = timing.get('deadline_misses')
    if isinstance(misses, (int, float)) and misses > 0:
        warnings.append(f'{misses:g} deadline miss(es) in the realtime loop.')
    replay = loop.get('replay_max_deviation')
    if isinstance(replay, (int, float)) and replay > 1e-9:
        warnings.append(f'Replay check: a recorded state differs from one RK4 step of the state '
                        f'before by {replay:.3g} (rad, rad/s): the plant did not do what '
                        "dsmc_sim's plant does.")
    return warnings


def metrics_rows(metrics: Mapping[str, Any]) -> tuple[list[str], list[list[Any]]]:
    """Return the per-joint metrics table (header, rows) and the run-wide rows under it."""
    header = ['joint', 'RMS e before change [rad]', 'max |e| before [rad]',
              'RMS e after change [rad]', 'max |e| after [rad]', 'max |tau| [N m]',
              'tau total variation [N m]', 'control energy [N^2 m^2 s]']
    rows = [[name, joint['rms_error_before_change'], joint['max_abs_error_before_change'],
             joint['rms_error_after_change'], joint['max_abs_error_after_change'],
             joint['max_abs_torque'], joint['torque_total_variation'], joint['control_energy']]
            for name, joint in metrics.get('joints', {}).items()]
    return header, rows


def write_run_report(output: Path, title: str, facts: Sequence[tuple[str, Any]],
                     metrics: Mapping[str, Any], figures: Sequence[Figure],
                     subtitle: str = '', extra_warnings: Sequence[str] = ()) -> Path:
    """Write output/report.html for one run; return its path.

    Args:
        output: The folder of the run's files (the figures are files in it).
        title: The page's heading.
        facts: (label, value) rows of what the run was (`scenario_facts`).
        metrics: The run's metrics.json content (its `loop` section for a recorded run).
        figures: The images to show, in order (only those whose file exists are shown).
        subtitle: One line under the heading.
        extra_warnings: More warnings for the top of the page.

    """
    warnings = [*extra_warnings, *run_warnings(metrics)]
    header, rows = metrics_rows(metrics)
    overall = [('samples', metrics.get('samples')), ('duration [s]', metrics.get('duration')),
               ('max ||sigma|| after the transient [rad]',
                metrics.get('max_sigma_norm_after_transient')),
               ('share of samples with ||sigma|| <= epsilon',
                metrics.get('fraction_sigma_within_epsilon')),
               ('control energy, all joints [N^2 m^2 s]', metrics.get('control_energy_total'))]
    study = metrics.get('study_metrics') or {}
    overall += [(f'{name}', value) for name, value in study.items()
                if name in ('rms_error', 'max_abs_error', 'reaching_time', 'diverged')]
    body = [warnings_block(warnings), '<h2>The run</h2>', table(facts),
            '<h2>Metrics</h2>', table(rows, header), table(overall)]
    events = metrics.get('events') or []
    if events:
        body += ['<h2>Events</h2>', table([(e.get('time'), e.get('kind'), e.get('description'))
                                           for e in events], ('t [s]', 'kind', 'what'))]
    timing = (metrics.get('loop') or {}).get('timing')
    if timing:
        body += ['<h2>The loop&rsquo;s timing</h2>',
                 table(sorted((key, value) for key, value in timing.items()),
                       ('figure', 'value'))]
    body += [figure(item) for item in figures if (output / item.file).is_file()]
    target = output / REPORT_FILE
    target.write_text(page(title, subtitle, body), encoding='utf-8')
    return target
