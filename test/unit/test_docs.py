"""The documentation agrees with the code and the repository.

README.md and docs/*.md: the generated parameter tables, the README's size, relative links and
the test names they cite. No ROS: file reads and the table generator only.
"""
from __future__ import annotations

from pathlib import Path
import re

from dsmc_ros.params import docs as params_docs
import pytest

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / 'README.md'
DOCS = ROOT / 'docs'
ROS_INTERFACE = DOCS / 'ros-interface.md'
README_MAX_BYTES = 8192

_FENCED_CODE = re.compile(r'^```.*?^```', re.MULTILINE | re.DOTALL)
_INLINE_CODE = re.compile(r'`[^`\n]*`')
_LINK = re.compile(r'!?\[[^\]\n]*\]\(([^()\s]+)\)')
_CITED_TEST = re.compile(r'`(test_[A-Za-z0-9_]+)`')
_TEST_FUNCTION = re.compile(r'^\s*(?:async\s+)?def\s+(test_[A-Za-z0-9_]+)\s*\(', re.MULTILINE)
_HEADING = re.compile(r'^#{1,6}\s+(.+?)\s*#*\s*$', re.MULTILINE)


def documents() -> list[Path]:
    """Return README.md and every Markdown file in docs/."""
    return [README] + sorted(DOCS.glob('*.md'))


def prose(text: str) -> str:
    """Return Markdown without code blocks and inline code (their brackets are no links)."""
    return _INLINE_CODE.sub('', _FENCED_CODE.sub('', text))


def heading_anchors(text: str) -> set[str]:
    """Return the anchors GitHub gives the headings of a Markdown text."""
    anchors = set()
    for heading in _HEADING.findall(_FENCED_CODE.sub('', text)):
        slug = re.sub(r'[^\w\- ]', '', heading.replace('`', '').lower())
        anchors.add(slug.replace(' ', '-'))
    return anchors


def relative_links(path: Path) -> list[str]:
    """Return the link and image targets in a Markdown file that are not URLs."""
    targets = _LINK.findall(prose(path.read_text(encoding='utf-8')))
    return [t for t in targets if not re.match(r'^[a-z][a-z0-9+.-]*:', t, re.IGNORECASE)]


def test_ros_interface_has_the_parameter_tables_of_the_code():
    text = ROS_INTERFACE.read_text(encoding='utf-8')
    assert params_docs.parameter_tables() in text, (
        'the parameter tables in docs/ros-interface.md differ from dsmc_ros/params/table.py; '
        'run: python -m dsmc_ros.params.docs --write docs/ros-interface.md')


def test_readme_is_at_most_8_kib():
    size = README.stat().st_size
    assert size <= README_MAX_BYTES, (
        f'README.md has {size} bytes, at most {README_MAX_BYTES}: move detail into docs/')


def test_every_relative_link_points_to_an_existing_file_and_heading():
    broken = []
    for path in documents():
        for target in relative_links(path):
            file_part, _, anchor = target.partition('#')
            linked = (path.parent / file_part).resolve() if file_part else path
            if not linked.exists():
                broken.append(f'{path.relative_to(ROOT)}: {target} (no such file)')
            elif anchor and linked.suffix == '.md' and anchor not in heading_anchors(
                    linked.read_text(encoding='utf-8')):
                broken.append(f'{path.relative_to(ROOT)}: {target} (no such heading)')
    assert not broken, '\n'.join(broken)


def test_every_cited_test_exists_under_test():
    defined = set()
    for source in (ROOT / 'test').rglob('*.py'):
        defined.update(_TEST_FUNCTION.findall(source.read_text(encoding='utf-8')))
    missing = []
    for path in documents():
        for name in _CITED_TEST.findall(path.read_text(encoding='utf-8')):
            if name not in defined:
                missing.append(f'{path.relative_to(ROOT)}: {name}')
    assert not missing, 'cited tests that do not exist:\n' + '\n'.join(missing)


def test_the_checks_see_links_and_test_names(tmp_path):
    # The scanners above must find what they are meant to find, or they pass vacuously.
    assert 'docs/figures/figure2.png' in relative_links(README)
    assert any(_CITED_TEST.search(path.read_text(encoding='utf-8')) for path in documents())
    assert 'transport-a-decision' in heading_anchors('## Transport (a decision)\n')
    page = tmp_path / 'page.md'
    page.write_text('[a](b.md) ![c](d.png) [web](https://example.org) `[e](f.md)`\n'
                    '```\n[g](h.md)\n```\n', encoding='utf-8')
    assert relative_links(page) == ['b.md', 'd.png']


def test_write_puts_the_tables_between_the_markers_and_check_finds_them(tmp_path, capsys):
    page = tmp_path / 'page.md'
    page.write_text(f'# Page\n\n{params_docs.BEGIN_MARKER}\nold table\n'
                    f'{params_docs.END_MARKER}\n\nafter\n', encoding='utf-8')
    assert params_docs.main(['--check', str(page)]) == 1
    assert f'--write {page}' in capsys.readouterr().err
    assert params_docs.main(['--write', str(page)]) == 0
    assert 'updated' in capsys.readouterr().out
    text = page.read_text(encoding='utf-8')
    assert 'old table' not in text
    assert text.startswith(f'# Page\n\n{params_docs.BEGIN_MARKER}\n\n')
    assert text.endswith(f'\n\n{params_docs.END_MARKER}\n\nafter\n')
    assert params_docs.main(['--check', str(page)]) == 0
    assert params_docs.main(['--write', str(page)]) == 0
    assert 'unchanged' in capsys.readouterr().out
    assert page.read_text(encoding='utf-8') == text


@pytest.mark.parametrize('text', [
    'no markers\n',
    f'{params_docs.END_MARKER}\n{params_docs.BEGIN_MARKER}\n',
    f'{params_docs.BEGIN_MARKER}\n{params_docs.BEGIN_MARKER}\n{params_docs.END_MARKER}\n',
])
def test_write_refuses_a_file_without_one_pair_of_markers(tmp_path, capsys, text):
    page = tmp_path / 'page.md'
    page.write_text(text, encoding='utf-8')
    assert params_docs.main(['--write', str(page)]) == 2
    assert 'expected one line' in capsys.readouterr().err
    assert page.read_text(encoding='utf-8') == text


def test_table_cells_escape_pipes():
    tables = params_docs.parameter_tables()
    assert 'lockstep \\| realtime' in tables
    assert '\\|effort command\\|' in tables
