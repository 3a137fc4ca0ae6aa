"""Lint as part of the test suite: ament_flake8 and ament_pep257 over the Python files.

flake8 runs with the ament configuration (ament_flake8/configuration/ament_flake8.ini: 99
columns, single quotes, google import order, flake8-docstrings, -builtins, -comprehensions,
...), as `ros2 pkg create` sets up test_flake8.py.

Docstrings: the code uses Google-style docstrings (Args:/Returns:/Raises: sections), which
ament_pep257's default convention `ament` rejects (D213, D406, D407, ...). So ament_pep257 runs
with `--convention google --add-ignore D100 D101 D102 D103 D104 D105 D106 D107`: pydocstyle's
google convention, less the missing-docstring checks that the ament convention ignores too.
ament_pep257 0.17.3 (main.py) hands exactly these to pydocstyle: the ament ignore list only
applies when the convention is `ament`, and without --ignore/--select it passes `--convention
google --add-ignore D100,...,D107`. The paths go before the options: --add-ignore takes one or
more values and would swallow the paths after it.
"""
from ament_flake8.main import main_with_errors
from ament_pep257.main import main as pep257_main
from harness.paths import ROOT
import pytest

#: What is linted, relative to the repository root: the package, the tests, the benchmarks,
#: the tools, the examples (their Python files) and setup.py.
LINTED_PATHS = ('dsmc_ros', 'test', 'benchmarks', 'tools', 'examples', 'setup.py')
#: The missing-docstring checks (public module, class, method, function, package, magic
#: method, nested class, __init__), which the ament convention ignores as well.
MISSING_DOCSTRING_CHECKS = ('D100', 'D101', 'D102', 'D103', 'D104', 'D105', 'D106', 'D107')


@pytest.fixture
def in_repository_root(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Change to the repository root (the linters report relative paths); return the paths.

    ament_flake8 also looks for AMENT_IGNORE markers under the working directory.
    """
    monkeypatch.chdir(ROOT)
    return [path for path in LINTED_PATHS if (ROOT / path).exists()]


@pytest.mark.flake8
def test_flake8(in_repository_root: list[str]) -> None:
    code, errors = main_with_errors(argv=in_repository_root)
    assert code == 0, f'Found {len(errors)} code style errors / warnings:\n' + '\n'.join(errors)


@pytest.mark.pep257
def test_pep257(in_repository_root: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    code = pep257_main(argv=[*in_repository_root, '--convention', 'google',
                             '--add-ignore', *MISSING_DOCSTRING_CHECKS])
    findings = capsys.readouterr().err  # ament_pep257 prints each finding on stderr
    assert code == 0, f'Found docstring style errors:\n{findings}'
