"""`colcon build` of this repository gives the install layout that `ros2 run` expects.

The package is built with the colcon of the Python running the tests (`sys.executable -m
colcon`: colcon-core + colcon-ros from requirements.txt, or the system colcon on a ROS 2
machine) into a temporary directory; build/, install/ and log/ all go there and the repository
is left as it was. The test then checks the installed files and starts an installed executable.
"""
from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys

from harness.paths import ROOT as REPO_ROOT
import pytest

PACKAGE = 'dsmc_ros'
EXECUTABLES = (
    'plant_node',
    'controller_node',
    'recorder_node',
    'dsmc_sim',
    'dsmc_bringup',
    'dsmc_param',
    'dsmc_analyze',
    'dsmc_repair',
)
CONFIG_FILES = ('paper.yaml', 'realtime.yaml')
EXEC_DEPENDS = (
    'rclpy', 'std_msgs', 'sensor_msgs', 'std_srvs', 'rcl_interfaces', 'rosgraph_msgs',
    'diagnostic_msgs', 'builtin_interfaces',
)
# Per-step limits [s]; together well under the two minutes the whole test may take.
BUILD_TIMEOUT = 75.0
RUN_TIMEOUT = 20.0
# Directories that other tools (pytest, hypothesis, tools/setup.sh, git) may write while the
# test runs; everything else in the repository must be the same before and after the build.
_SNAPSHOT_SKIP = {'.git', '.venv', '__pycache__', '.pytest_cache', '.hypothesis'}


def _snapshot(root: Path) -> set[str]:
    """Return the relative paths under root, skipping directories in _SNAPSHOT_SKIP."""
    paths: set[str] = set()
    for directory, subdirectories, files in os.walk(root):
        subdirectories[:] = [name for name in subdirectories if name not in _SNAPSHOT_SKIP]
        relative = Path(directory).relative_to(root)
        paths.update(str(relative / name) for name in subdirectories + files)
    return paths


def _site_packages(prefix: Path) -> Path:
    """Return the site-packages directory colcon installed the package's modules into."""
    version = f'python{sys.version_info.major}.{sys.version_info.minor}'
    candidates = [prefix / 'lib' / version / 'site-packages', prefix / 'lib' / version /
                  'dist-packages', prefix / 'local' / 'lib' / version / 'dist-packages']
    for candidate in candidates:
        if (candidate / PACKAGE / '__init__.py').is_file():
            return candidate
    found = sorted(str(path.parent) for path in prefix.rglob(f'{PACKAGE}/__init__.py'))
    raise AssertionError(f'{PACKAGE}/__init__.py not installed under {prefix}; found {found}')


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Build the package with colcon into a temporary workspace; return the install base."""
    workspace = tmp_path_factory.mktemp('colcon_ws')
    before = _snapshot(REPO_ROOT)
    env = dict(os.environ)
    env['COLCON_HOME'] = str(workspace / 'colcon_home')  # no user defaults (e.g. symlinks)
    env.pop('COLCON_DEFAULTS_FILE', None)
    command = [
        sys.executable, '-m', 'colcon',
        '--log-base', str(workspace / 'log'),
        'build',
        '--base-paths', str(REPO_ROOT),
        '--build-base', str(workspace / 'build'),
        '--install-base', str(workspace / 'install'),
        '--event-handlers', 'console_direct+',
    ]
    result = subprocess.run(command, cwd=workspace, env=env, stdin=subprocess.DEVNULL,
                            capture_output=True, text=True, timeout=BUILD_TIMEOUT, check=False)
    output = f'$ {" ".join(command)}\n{result.stdout}\n{result.stderr}'
    assert result.returncode == 0, output
    assert f'Finished <<< {PACKAGE}' in result.stdout, output
    assert _snapshot(REPO_ROOT) == before, 'colcon build wrote into the repository'
    return workspace / 'install'


def test_package_built_as_ament_python(colcon_install: Path) -> None:
    """colcon-ros read package.xml: ament hooks and the exec_depends are recorded."""
    prefix = colcon_install / PACKAGE
    # Only ROS (ament) packages get the hook that adds the prefix to AMENT_PREFIX_PATH.
    assert (prefix / 'share' / PACKAGE / 'hook' / 'ament_prefix_path.dsv').is_file()
    recorded = (prefix / 'share' / 'colcon-core' / 'packages' / PACKAGE).read_text()
    assert set(EXEC_DEPENDS) <= set(recorded.strip().split(':')), recorded


def test_install_layout(colcon_install: Path) -> None:
    """Executables in lib/<pkg>, ament index marker, package.xml and configs in share/."""
    prefix = colcon_install / PACKAGE
    for name in EXECUTABLES:
        executable = prefix / 'lib' / PACKAGE / name
        assert executable.is_file(), executable
        assert os.access(executable, os.X_OK), f'{executable} is not executable'
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PACKAGE).is_file()
    assert (prefix / 'share' / PACKAGE / 'package.xml').is_file()
    for name in CONFIG_FILES:
        assert (prefix / 'share' / PACKAGE / 'config' / name).is_file(), name
    # The scripts are not also left in bin/, where `ros2 run` would not look.
    assert not (prefix / 'bin').exists()
    # Package data the recorder hands to Fast DDS by path: installed as a plain file.
    assert (_site_packages(prefix) / PACKAGE / 'nodes' / 'fastdds_nodes.xml').is_file()


def test_installed_executable_starts(colcon_install: Path, tmp_path: Path) -> None:
    """install/dsmc_ros/lib/dsmc_ros/dsmc_sim --help runs the installed copy of the package."""
    prefix = colcon_install / PACKAGE
    site_packages = _site_packages(prefix)
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(
        [str(site_packages)] + [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p])
    env['AMENT_PREFIX_PATH'] = str(prefix)
    env['MPLBACKEND'] = 'Agg'

    # With that PYTHONPATH the installed modules, not the repository's, are the ones imported.
    where = subprocess.run(
        [sys.executable, '-c', 'import dsmc_ros.cli.sim; print(dsmc_ros.cli.sim.__file__)'],
        cwd=tmp_path, env=env, stdin=subprocess.DEVNULL, capture_output=True, text=True,
        timeout=RUN_TIMEOUT, check=False)
    assert where.returncode == 0, where.stderr
    assert Path(where.stdout.strip()).resolve().is_relative_to(site_packages.resolve()), \
        where.stdout

    result = subprocess.run(
        [str(prefix / 'lib' / PACKAGE / 'dsmc_sim'), '--help'], cwd=tmp_path, env=env,
        stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=RUN_TIMEOUT,
        check=False)
    assert result.returncode == 0, f'{result.stdout}\n{result.stderr}'
    assert '--params' in result.stdout, result.stdout


def test_ros2_run_resolution(colcon_install: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Find the executable as `ros2 run dsmc_ros plant_node` does, through the ament index."""
    from ament_index_python.packages import get_package_prefix, get_package_share_directory

    prefix = colcon_install / PACKAGE
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(prefix))
    found = Path(get_package_prefix(PACKAGE))
    assert found.resolve() == prefix.resolve()
    executable = found / 'lib' / PACKAGE / 'plant_node'
    assert executable.is_file() and os.access(executable, os.X_OK), executable
    share = Path(get_package_share_directory(PACKAGE))
    assert (share / 'config' / 'paper.yaml').is_file()
