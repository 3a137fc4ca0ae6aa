"""The house rule of issue 9: no module of the package over 500 lines.

A module that grows past the limit is split along its subjects (see docs/development.md for
the layout), not allowed here; `ALLOWED_OVER_LIMIT` holds the few exceptions, each with the
reason and only until it is split.
"""
from pathlib import Path

from harness.paths import ROOT
import pytest

PACKAGE = 'dsmc_ros'
#: Most lines a module of the package may have.
MAX_LINES = 500
#: Modules allowed over MAX_LINES for now, relative to the repository root: path -> reason.
ALLOWED_OVER_LIMIT = {
    # Temporary: the batch simulator is being edited by someone else right now, who will
    # split it afterwards; remove this entry with that split.
    'dsmc_ros/core/batch.py': 'to be split after the ongoing batch-simulator work',
}

MODULES = sorted((ROOT / PACKAGE).rglob('*.py'))


def line_count(path: Path) -> int:
    """Return the number of lines of the file at `path`."""
    with path.open('rb') as stream:
        return sum(1 for _ in stream)


@pytest.mark.parametrize('path', MODULES, ids=[str(p.relative_to(ROOT)) for p in MODULES])
def test_module_is_at_most_500_lines(path: Path) -> None:
    name = path.relative_to(ROOT).as_posix()
    if name in ALLOWED_OVER_LIMIT:
        pytest.skip(f'{name} is allowed over {MAX_LINES} lines for now: '
                    f'{ALLOWED_OVER_LIMIT[name]}')
    lines = line_count(path)
    assert lines <= MAX_LINES, (f'{name} has {lines} lines, more than {MAX_LINES}: split it '
                                'along its subjects (docs/development.md)')


def test_every_allowed_module_still_needs_its_entry() -> None:
    """An entry whose module was split (or removed) must go: the limit applies to it again."""
    stale = [name for name in ALLOWED_OVER_LIMIT
             if not (ROOT / name).is_file() or line_count(ROOT / name) <= MAX_LINES]
    assert not stale, f'remove from ALLOWED_OVER_LIMIT: {stale}'
