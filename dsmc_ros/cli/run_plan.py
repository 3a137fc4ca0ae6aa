"""The plan of one dsmc_bringup run, made from its command line; creates nothing.

`build_parser` is the command line of dsmc_bringup, `plan_from_arguments` turns it into a
`RunPlan`: the params file (default: the package's config/paper.yaml), the run folder (default:
``runs/<YYYYmmdd_HHMMSS>``), the bag, the domain id (default: $ROS_DOMAIN_ID). It refuses, before
anything is started or created, a params file that does not exist or is no regular file (a
FIFO, a device, a folder), a domain id or duration out of range, an --output or --bag whose
name has control characters (a newline would move the bag elsewhere), an --output folder that
exists (unless --overwrite), and with --overwrite a bag or analysis folder that holds more than
an earlier run wrote there. dsmc_ros.cli.bringup runs the
plan.
"""
from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
import os
from pathlib import Path
import sys
import time
from typing import Final

from .child_process import DEFAULT_READY_TIMEOUT, DEFAULT_STOP_TIMEOUT
from .common import output_path_problem
from ..interface import escape_text, not_a_regular_file, PACKAGE, PLANT_NODE
from ..params import SPECS
from ..runkey import KEY_FILE_NAME

PROG: Final = 'dsmc_bringup'
DEFAULT_DOMAIN_ID: Final = 0
DEFAULT_STORAGE: Final = 'mcap'
#: What a bag folder of an earlier run may hold (--overwrite deletes only such a folder).
BAG_FILE_PATTERNS: Final = ('metadata.yaml', 'metadata.yaml.tmp', '*.mcap', '*.db3',
                            '*.db3-journal', '*.db3-wal', '*.db3-shm', '.dsmc_repair')
#: What an analysis folder of an earlier run may hold.
ANALYSIS_FILES: Final = ('trajectory.csv', 'metrics.json', 'figure2.png', 'timing.png',
                         'animation.gif', 'report.html', 'viewer_bag', '.dsmc_write_probe')


@dataclass(frozen=True)
class RunPlan:
    """Everything one bringup run uses."""

    params_file: Path
    run_directory: Path
    bag: Path | None
    storage: str
    duration: float | None
    domain_id: int
    analyze: bool
    stop_timeout: float
    ready_timeout: float
    overwrite: bool = False

    @property
    def key_file(self) -> Path:
        """The run key the children are given (dsmc_ros.runkey), made before they start."""
        return self.run_directory / KEY_FILE_NAME


def _ament_share_directory() -> Path | None:
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory(PACKAGE))
    except (ImportError, LookupError, OSError, ValueError):
        return None


def default_params_file() -> Path | None:
    """Return config/paper.yaml of this package: source checkout, ament share or sys.prefix."""
    candidates = [Path(__file__).resolve().parents[2] / 'config' / 'paper.yaml']
    share = _ament_share_directory()
    if share is not None:
        candidates.append(share / 'config' / 'paper.yaml')
    candidates.append(Path(sys.prefix) / 'share' / PACKAGE / 'config' / 'paper.yaml')
    return next((path for path in candidates if path.is_file()), None)


def new_run_directory(root: Path, now: time.struct_time | None = None) -> Path:
    """Return ``root/<YYYYmmdd_HHMMSS>`` (with _1, _2, ... if taken); does not create it."""
    stamp = time.strftime('%Y%m%d_%H%M%S', now or time.localtime())
    candidate = root / stamp
    number = 0
    while candidate.exists():
        number += 1
        candidate = root / f'{stamp}_{number}'
    return candidate


def only_holds(folder: Path, patterns: Sequence[str]) -> bool:
    """Return True if every entry of `folder` matches one of `patterns`."""
    return all(any(entry.match(pattern) for pattern in patterns) for entry in folder.iterdir())


def build_parser() -> argparse.ArgumentParser:
    """Command-line interface of dsmc_bringup."""
    parser = argparse.ArgumentParser(
        prog=PROG, description='Run the DSMC plant, controller and recorder nodes as '
        'processes, then analyze the bag.')
    parser.add_argument('--params', type=Path, default=None, metavar='FILE',
                        help="ROS 2 params file for all nodes (default: the package's "
                        'config/paper.yaml)')
    parser.add_argument('--duration', type=float, default=None, metavar='SECONDS',
                        help="simulated time (default: the plant's duration parameter)")
    parser.add_argument('--domain-id', type=int, default=None, metavar='N',
                        help='ROS_DOMAIN_ID of the nodes (default: $ROS_DOMAIN_ID, else 0)')
    record = parser.add_mutually_exclusive_group()
    record.add_argument('--bag', type=Path, default=None, metavar='DIR',
                        help='bag directory to create (default: OUTPUT/bag)')
    record.add_argument('--no-record', action='store_true',
                        help='no recorder (and so no analysis)')
    parser.add_argument('--storage', choices=('mcap', 'sqlite3'), default=DEFAULT_STORAGE,
                        help='bag storage plugin (default %(default)s)')
    parser.add_argument('--no-analyze', action='store_true', help='do not analyze the bag')
    parser.add_argument('--output', type=Path, default=None, metavar='DIR',
                        help='run directory for the bag and analysis/, which must not exist '
                        '(default: runs/<YYYYmmdd_HHMMSS>)')
    parser.add_argument('--overwrite', action='store_true',
                        help='use an existing --output: its bag/ (or --bag) and analysis/ of '
                        'an earlier run are deleted first, nothing else')
    parser.add_argument('--stop-timeout', type=float, default=DEFAULT_STOP_TIMEOUT,
                        metavar='SECONDS', help='time each stop signal (SIGINT, SIGTERM) is '
                        'given before the next (default %(default)s)')
    parser.add_argument('--ready-timeout', type=float, default=DEFAULT_READY_TIMEOUT,
                        metavar='SECONDS', help="time to wait for the recorder's ready line "
                        '(default %(default)s)')
    return parser


def plan_from_arguments(args: argparse.Namespace,
                        environ: Mapping[str, str] = os.environ) -> RunPlan:
    """Turn the command line into a RunPlan (creates nothing).

    Raises:
        ValueError: An argument (or $ROS_DOMAIN_ID) is invalid, the --output folder exists
            (without --overwrite), or the bag path exists (with --overwrite: holds more than
            a bag).
    """
    params_file = args.params if args.params is not None else default_params_file()
    if params_file is None:
        raise ValueError('no config/paper.yaml found; give --params FILE')
    problem = not_a_regular_file(params_file)
    if problem is not None:  # the words of the loader (dsmc_ros.params.input_file)
        raise ValueError(f'cannot read params file {escape_text(str(params_file))}: {problem}')
    if args.domain_id is not None:
        domain_id = args.domain_id
    else:
        text = environ.get('ROS_DOMAIN_ID', '').strip()
        try:
            domain_id = int(text) if text else DEFAULT_DOMAIN_ID
        except ValueError:
            raise ValueError(f'ROS_DOMAIN_ID={text!r} is not an integer') from None
    if not 0 <= domain_id <= 232:
        raise ValueError(f'domain id {domain_id} is outside 0..232')
    reason = None if args.duration is None else SPECS[PLANT_NODE]['duration'].check(
        args.duration)
    if reason:
        raise ValueError(f'--duration: {reason}')
    if args.overwrite and args.output is None:
        raise ValueError('--overwrite needs --output')
    run_directory = (args.output if args.output is not None
                     else new_run_directory(Path('runs'))).resolve()
    problem = output_path_problem(run_directory)
    if problem is not None:
        raise ValueError(problem)
    if run_directory.exists() and not args.overwrite:
        raise ValueError(f'output folder {run_directory} exists; choose another --output, or '
                         'give --overwrite to replace the bag and analysis in it')
    if run_directory.exists() and not run_directory.is_dir():
        raise ValueError(f'output {run_directory} is not a folder')
    analysis = run_directory / 'analysis'
    if args.overwrite and analysis.exists() and not (
            analysis.is_dir() and only_holds(analysis, ANALYSIS_FILES)):
        raise ValueError(f'{analysis} holds more than an analysis; --overwrite does not '
                         'delete it')
    bag = None
    if not args.no_record:
        bag = (args.bag if args.bag is not None else run_directory / 'bag').resolve()
        problem = output_path_problem(bag, '--bag')
        if problem is not None:
            raise ValueError(problem)
        if bag.exists() and not args.overwrite:
            raise ValueError(f'bag path {bag} exists (the recorder creates it); choose '
                             'another --bag or --output')
        if bag.exists() and not (bag.is_dir() and only_holds(bag, BAG_FILE_PATTERNS)):
            raise ValueError(f'bag path {bag} holds more than a bag; --overwrite does not '
                             'delete it')
    return RunPlan(
        params_file=params_file.resolve(), run_directory=run_directory, bag=bag,
        storage=args.storage, duration=args.duration, domain_id=domain_id,
        analyze=bag is not None and not args.no_analyze, stop_timeout=args.stop_timeout,
        ready_timeout=args.ready_timeout, overwrite=args.overwrite)
