"""`dsmc_repair BAG [--output DIR]`: make a bag that was not closed, or is damaged, readable.

    dsmc_repair runs/paper/bag                      # in place
    dsmc_repair /full/disk/bag --output /other/bag  # into a new folder; BAG stays as it is

A bag whose recorder was killed, crashed or ran out of disk has no metadata.yaml (and, for
MCAP, no index and footer). This keeps every message the storage file holds completely and
that decodes, and writes a complete bag (`dsmc_ros.bag.repair`). BAG may be a renamed or
copied folder; with --output it may also be the .mcap or .db3 file alone. In place, a bag
that reads completely is left as it is. On a full disk, repair in place fails (the new file
needs room next to the old one): give --output on another disk.

Prints one line: what was done and the messages now readable.

Exit code: 0 repaired, or complete already; 1 the repaired bag cannot be written (a full
disk, a read-only folder: the message says where, and the bag is unchanged); 2 bad arguments,
or BAG holds no repairable bag (no such path, not a bag, a damaged SQLite file), or DIR exists.
Errors are one line on stderr: ``dsmc_repair: error: ...``.
"""
from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
import sys

from .common import EXIT_FAILED, EXIT_OK, EXIT_USAGE, output_path_problem, print_error
from ..bag import BagError, BagWriteError, repair, RepairReport

PROG = 'dsmc_repair'


def build_parser() -> argparse.ArgumentParser:
    """Command-line interface of dsmc_repair."""
    parser = argparse.ArgumentParser(
        prog=PROG, description='Make a rosbag2 bag (mcap or sqlite3) readable whose recorder '
        'was killed or ran out of disk, or that is damaged: keeps every complete message.')
    parser.add_argument('bag', type=Path, help='bag folder (with --output also its .mcap or '
                        '.db3 file)')
    parser.add_argument('--output', type=Path, default=None, metavar='DIR',
                        help='write the repaired bag into this new folder and leave BAG as it '
                        'is (for a bag on a full disk)')
    return parser


def report_line(report: RepairReport, source: Path) -> str:
    """Return the one line that says what `repair` did."""
    total = sum(report.message_counts.values())
    topics = len(report.message_counts)
    readable = f'{total} messages on {topics} topic{"s" if topics != 1 else ""}'
    if not report.wrote_metadata:
        return f'{PROG}: {source} is complete ({report.storage}, {readable}); nothing to do'
    notes = []
    if report.bytes_discarded:
        notes.append(f'{report.bytes_discarded} bytes of a cut-off record dropped')
    if report.records_skipped:
        notes.append(f'{report.records_skipped} unreadable records skipped')
    if report.messages_dropped:
        notes.append(f'{report.messages_dropped} messages that do not decode dropped')
    where = f' into {report.path}' if report.path != source else ''
    return (f'{PROG}: repaired {source}{where} ({report.storage}): {readable} readable'
            + (f'; {", ".join(notes)}' if notes else ''))


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of dsmc_repair."""
    args = build_parser().parse_args(argv)
    problem = None if args.output is None else output_path_problem(args.output)
    if problem is not None:
        print_error(PROG, problem)
        return EXIT_USAGE
    try:
        report = repair(args.bag, args.output)
    except BagWriteError as error:
        print_error(PROG, str(error))
        return EXIT_FAILED
    except BagError as error:
        print_error(PROG, str(error))
        return EXIT_USAGE
    print(report_line(report, args.bag))
    return EXIT_OK


if __name__ == '__main__':
    sys.exit(main())
