"""How a dsmc_bringup run ends on a stop signal: the analysis stopped cleanly, and one line.

One SIGINT, SIGTERM or SIGHUP at any moment of a run gives the same stop (docs/exit-codes.md):
every child still running gets its SIGINT first (dsmc_ros.cli.supervisor), the recorder closes
the bag, bringup exits 128 + N, and its last line on stderr says what was left:

    dsmc_bringup: stopped by SIGTERM during the analysis: the bag runs/x/bag is closed; the
    partial analysis runs/x/analysis was removed; later: dsmc_analyze runs/x/bag --output ...

The analysis runs in bringup's own process, so a signal during it interrupts it
(`StopSignals.raising`), and what it had written is removed: a half-written analysis folder
would look like a result. A signal before the analysis starts skips it.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
import shutil

from .child_process import signal_name
from .stop_signals import StopRequested, StopSignals
from ..bag.layout import METADATA_FILE

Analysis = Callable[[Path, Path, Path | None], tuple[int, str]]
"""run_analysis(bag, output, params) -> (exit code, note)."""


@dataclass(frozen=True)
class AnalysisOutcome:
    """How the analysis of a run ended.

    Attributes:
        code: Its exit code (1 when it was stopped).
        note: What the summary says about it ('' when it was written).
        removed: True if a stop signal ended it early and what it had written was removed.
    """

    code: int
    note: str
    removed: bool = False


def analyze_unless_stopped(analyze: Analysis, bag: Path, output: Path, params: Path | None,
                           stops: StopSignals, key_file: Path | None = None) -> AnalysisOutcome:
    """Run `analyze` unless a stop signal comes first; one during it stops it cleanly.

    A stopped analysis leaves nothing behind: the folder it was writing is removed (bringup
    made the run folder, and with --overwrite deleted an earlier analysis, so the folder is
    this analysis's own).
    """
    finished: tuple[int, str] | None = None
    try:
        with stops.raising():
            finished = analyze(bag, output, params)
    except StopRequested as stop:
        if finished is not None:  # the signal came as the analysis returned: it is complete
            return AnalysisOutcome(*finished)
        shutil.rmtree(output, ignore_errors=True)
        return AnalysisOutcome(
            1, f'stopped by {signal_name(stop.signal_number)}; the partial analysis was '
            f'removed; later: {later_analysis(bag, output, key_file)}', removed=True)
    return AnalysisOutcome(finished[0], finished[1])


def later_analysis(bag: Path, output: Path, key_file: Path | None = None) -> str:
    """Return the command(s) that analyze `bag` into `output` later (repair first if needed)."""
    later = f'dsmc_analyze {bag} --output {output}'
    if key_file is not None:
        later += f' --key-file {key_file}'
    if bag.is_dir() and not (bag / METADATA_FILE).exists():
        later = f'dsmc_repair {bag}, then {later}'
    return later


def stop_line(prog: str, signal_number: int, phase: str, bag: Path | None, analysis: Path,
              analysis_state: str, key_file: Path | None = None) -> str:
    """Return the line that ends a stopped run: the signal, when, and what was left.

    Args:
        prog: 'dsmc_bringup'.
        signal_number: The first stop signal.
        phase: When it came, e.g. 'while the nodes ran', 'during the analysis'.
        bag: The run's bag folder (None: not recorded).
        analysis: The run's analysis folder.
        analysis_state: 'written', 'removed' (stopped), 'not run', 'off' (--no-analyze).
        key_file: The run key, for the later analysis.
    """
    parts = []
    if bag is None:
        parts.append('nothing was recorded')
    elif (bag / METADATA_FILE).is_file():
        parts.append(f'the bag {bag} is closed')
    elif bag.exists():
        parts.append(f'the bag {bag} was not closed (dsmc_repair {bag} makes it readable)')
    else:
        parts.append('no bag was written')
    if bag is not None and analysis_state == 'written':
        parts.append(f'the analysis {analysis} is complete')
    elif bag is not None and analysis_state == 'removed':
        parts.append(f'the partial analysis {analysis} was removed; later: '
                     f'{later_analysis(bag, analysis, key_file)}')
    elif bag is not None and bag.exists() and analysis_state == 'not run':
        parts.append(f'the analysis was not run; later: '
                     f'{later_analysis(bag, analysis, key_file)}')
    return f'{prog}: stopped by {signal_name(signal_number)} {phase}: ' + '; '.join(parts)
