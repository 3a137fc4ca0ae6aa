"""report.html of a run and of a study, opened in a real headless Chromium (Debian's package).

Each page must load with no console error, warning or failed resource, every image must have
loaded, and the screenshot must show the figures: the test looks at the pixels where each image
is (the joints' colours of Figure 2, a figure that is not blank) and at the warnings box at the
top. A page with a broken image and a console error shows that the check sees both. Without
Chromium the tests are skipped on a developer's machine and fail in CI (.ci/run installs it).
"""
import json
import os

from dsmc_ros.cli.sim import main as sim_main
from dsmc_ros.cli.study import main as study_main
from dsmc_ros.results.report import Figure, figure, page, write_run_report
from harness.chromium import CHROMIUM, load_page
from harness.paths import PAPER, REALTIME
import numpy as np
import pytest

BLUE, RED = (31, 119, 180), (214, 39, 40)  # tab:blue, tab:red: joints 1 and 2 of Figure 2
WARNING_BACKGROUND = (0xfd, 0xe2, 0xe1)
OK_BACKGROUND = (0xe3, 0xf1, 0xe4)
STUDY = f"""
study: tiny
base: {REALTIME}
set: {{dsmc_plant.duration: 0.2, dsmc_plant.mass_change_time: 0.1}}
grid:
  dsmc_controller.law: [model_free_dsmc, dsmc]
  dsmc_controller.lambda: [-0.3, 0.2]
monte_carlo:
  draws: 2
  seed: 3
  parameters:
    dsmc_plant.mass_change_m1: {{uniform: [1.0, 2.0]}}
metrics: [max_abs_error, rms_error]
figures:
  - {{kind: heatmap, metric: max_abs_error, x: dsmc_controller.lambda, y: dsmc_controller.law}}
  - {{kind: boxplot, metric: max_abs_error, by: dsmc_controller.law}}
  - {{kind: histogram, metric: rms_error}}
  - {{kind: scatter, metric: max_abs_error, x: dsmc_plant.mass_change_m1}}
"""


@pytest.fixture(autouse=True)
def chromium():
    if CHROMIUM is None:
        if os.environ.get('CI'):
            pytest.fail('chromium is missing: .ci/run installs it (apt-get install chromium)')
        pytest.skip('chromium is not installed (apt-get install -y chromium)')


def near(pixels, colour, tolerance=30):
    return int((np.abs(pixels.astype(int) - colour).sum(axis=-1) < tolerance).sum())


def outside_images(loaded):
    """Return the screenshot with every image blanked white: the page's own pixels."""
    page = loaded.screenshot.copy()
    for _, _, _, left, top, width, height in loaded.images:
        page[round(top):round(top + height), round(left):round(left + width)] = 255
    return page


def rows_with(pixels, colour):
    return np.flatnonzero((np.abs(pixels.astype(int) - colour).sum(axis=-1) < 6).any(axis=1))


@pytest.fixture(scope='module')
def run(tmp_path_factory):
    output = tmp_path_factory.mktemp('run')
    assert sim_main(['--params', str(PAPER), '--output', str(output), '--duration', '1.0',
                     '--animation', '--quiet']) == 0
    return output


def test_a_run_report_loads_without_errors_and_shows_its_figures(run):
    loaded = load_page(run / 'report.html')
    assert loaded.errors == []
    assert {src for src, *_ in loaded.images} == {'figure2.png', 'animation.gif'}
    for src, complete, natural_width, *_ in loaded.images:
        assert complete and natural_width > 0, src
    figure2 = loaded.pixels_of('figure2.png')
    assert near(figure2, BLUE) > 2000 and near(figure2, RED) > 2000
    gif = loaded.pixels_of('animation.gif')
    assert near(gif, (38, 38, 38), 40) > 300  # the arm's dark line in the animation's frame
    outside = outside_images(loaded)
    assert near(outside, BLUE) == 0  # the colours are the figures', not the page's
    ok = rows_with(outside, OK_BACKGROUND)
    assert ok.size and ok[0] < 200 and rows_with(outside, WARNING_BACKGROUND).size == 0


def test_warnings_are_at_the_top_of_the_page(run, tmp_path):
    metrics = json.loads((run / 'metrics.json').read_text())
    metrics['finite'] = False
    metrics['loop'] = {'gaps': {'joint_states': {'missing': 3, 'first_missing': [7, 8, 9]}},
                       'timing': {'deadline_misses': 4, 'mode': 'realtime'},
                       'replay_max_deviation': 0.0}
    for name in ('figure2.png', 'animation.gif'):
        (tmp_path / name).write_bytes((run / name).read_bytes())
    write_run_report(tmp_path, 'a bad run', [('mode', 'realtime')], metrics,
                     [Figure('figure2.png', 'Figure 2.', 'Figure 2')])
    text = (tmp_path / 'report.html').read_text()
    assert 'lacks 3 sample(s) (first: 7, 8, 9)' in text and '4 deadline miss(es)' in text
    assert 'diverged' in text and 'deadline_misses' in text  # the loop's timing table
    loaded = load_page(tmp_path / 'report.html')
    assert loaded.errors == []
    warning = rows_with(outside_images(loaded), WARNING_BACKGROUND)
    _, _, _, _, figure_top, _, _ = loaded.image('figure2.png')
    assert warning.size > 40 and warning[0] < 120 and warning[-1] < figure_top


def test_a_study_report_shows_best_and_worst_and_every_figure(tmp_path):
    spec = tmp_path / 'tiny.yaml'
    spec.write_text(STUDY, encoding='utf-8')
    output = tmp_path / 'out'
    assert study_main([str(spec), '--output', str(output), '--quiet', '--workers', '1']) == 0
    text = (output / 'report.html').read_text()
    assert 'Best and worst scenario by max_abs_error' in text
    assert text.count('<figcaption>') == 4 and 'black cell had a scenario that diverged' in text
    loaded = load_page(output / 'report.html')
    assert loaded.errors == []
    assert len(loaded.images) == 4
    for src, complete, natural_width, *_ in loaded.images:
        assert complete and natural_width > 0, src
        pixels = loaded.pixels_of(src)
        ink = pixels.min(axis=-1) < 160  # axes, ticks, labels, data
        coloured = (pixels.max(axis=-1).astype(int) - pixels.min(axis=-1)) > 60
        assert ink.sum() > 2000 and coloured.sum() > 50, src  # a plot, not a blank box


def test_the_check_sees_a_broken_image_and_a_console_error(tmp_path):
    body = [figure(Figure('missing.png', 'gone')), '<script>console.error("boom")</script>']
    (tmp_path / 'bad.html').write_text(page('bad', '', body), encoding='utf-8')
    loaded = load_page(tmp_path / 'bad.html')
    assert any('boom' in error for error in loaded.errors)
    assert any('missing.png' in error for error in loaded.errors)
    assert loaded.image('missing.png')[2] == 0
