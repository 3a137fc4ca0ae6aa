"""The house rule of issue 9: no module of the package over 500 lines.

A module that grows past the limit is split along its subjects (see docs/development.md for
the layout), not allowed here: there are no exceptions.
"""
from pathlib import Path

from harness.paths import ROOT
import pytest

PACKAGE = 'dsmc_ros'
#: Most lines a module of the package may have.
MAX_LINES = 500

MODULES = sorted((ROOT / PACKAGE).rglob('*.py'))


def line_count(path: Path) -> int:
    """Return the number of lines of the file at `path`."""
    with path.open('rb') as stream:
        return sum(1 for _ in stream)


@pytest.mark.parametrize('path', MODULES, ids=[str(p.relative_to(ROOT)) for p in MODULES])
def test_module_is_at_most_500_lines(path: Path) -> None:
    name = path.relative_to(ROOT).as_posix()
    lines = line_count(path)
    assert lines <= MAX_LINES, (f'{name} has {lines} lines, more than {MAX_LINES}: split it '
                                'along its subjects (docs/development.md)')
