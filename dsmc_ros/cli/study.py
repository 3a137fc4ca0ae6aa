"""`dsmc_study`: run a study (grids, Monte Carlo draws, law comparisons) in batches.

    dsmc_study SPEC --output DIR [--scheduler ADDRESS [--connect-timeout S]] [--workers N]
               [--quiet]

SPEC is a study file (config/studies/*.yaml, docs/studies.md). Writes DIR/results.csv (one row
per scenario), DIR/summary.json, the study's figures and DIR/report.html. The scenarios run
through the batch simulator in chunks: in local processes (--workers, default one per core),
or with --scheduler on a Dask distributed cluster. Exit status: 0 done (diverged scenarios are
results, counted in the summary), 1 the run failed (e.g. the cluster), 2 a bad study file or
option.
"""
from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
import sys
import time

from .common import output_path_problem, print_error
from ..studies.output import (
    RESULTS_FILE, summarize, SUMMARY_FILE, write_results_csv, write_summary_json)
from ..studies.runner import (
    collect, default_workers, make_chunks, Progress, run_dask, run_local, StudyRunError)
from ..studies.scenarios import generate
from ..studies.spec import load_study, StudyError


def build_parser() -> argparse.ArgumentParser:
    """Command-line interface of dsmc_study."""
    parser = argparse.ArgumentParser(
        prog='dsmc_study', description="Run a study of the DSMC paper's closed loop (grids, "
        'Monte Carlo draws, law comparisons) with the batch simulator; writes results.csv, '
        'summary.json and figures.')
    parser.add_argument('spec', type=Path, help='study file (YAML), e.g. '
                        'config/studies/payload_uncertainty.yaml')
    parser.add_argument('--output', required=True, type=Path, help='output directory')
    parser.add_argument('--scheduler', default=None, metavar='ADDRESS',
                        help='run on the Dask distributed cluster of this scheduler, e.g. '
                        'tcp://127.0.0.1:8786 (default: local processes)')
    parser.add_argument('--workers', type=int, default=None, metavar='N',
                        help='local worker processes (default: one per core); not with '
                        '--scheduler')
    parser.add_argument('--connect-timeout', type=float, default=30.0, metavar='SECONDS',
                        help='with --scheduler: how long to try to reach the scheduler and '
                        'wait for a worker (default: 30)')
    parser.add_argument('--quiet', action='store_true', help='no progress output')
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of dsmc_study."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.scheduler is not None and args.workers is not None:
        parser.error('--workers is for local runs; the Dask cluster has its own workers')
    if args.workers is not None and args.workers < 1:
        parser.error(f'--workers must be >= 1, got {args.workers}')
    problem = output_path_problem(args.output)
    if problem is not None:
        print_error('dsmc_study', problem)
        return 2
    try:
        spec = load_study(args.spec)
        scenarios = generate(spec)
    except StudyError as error:
        print_error('dsmc_study', str(error))
        return 2
    chunks = make_chunks(scenarios, spec.chunk_size, spec.divergence_bound, spec.joint_metrics)
    workers = args.workers or default_workers()
    where = f'on the Dask cluster at {args.scheduler}' if args.scheduler else (
        f'in {min(workers, len(chunks))} local process(es)')
    if not args.quiet:
        print(f'dsmc_study: {spec.name}: {len(scenarios)} scenarios in {len(chunks)} chunks, '
              f'{where}', file=sys.stderr)
    progress = None if args.quiet else Progress(len(scenarios), len(chunks))
    started = time.monotonic()
    try:
        results = (run_dask(chunks, args.scheduler, progress, args.connect_timeout)
                   if args.scheduler
                   else run_local(chunks, workers, progress))
        metrics = collect(results, len(scenarios))
    except StudyRunError as error:
        print_error('dsmc_study', str(error))
        return 1
    elapsed = time.monotonic() - started
    args.output.mkdir(parents=True, exist_ok=True)
    write_results_csv(args.output / RESULTS_FILE, spec, scenarios, metrics)
    summary = summarize(spec, metrics)
    write_summary_json(args.output / SUMMARY_FILE, summary)
    from ..studies.figures import draw_figures  # matplotlib only once the results are in
    figures = draw_figures(spec, scenarios, metrics, args.output)
    from ..studies.report import write_study_report
    report = write_study_report(args.output, spec, scenarios, metrics, summary, elapsed)
    samples = sum(s.plant.sample_count for s in scenarios)
    print(f'dsmc_study: {spec.name}: {len(scenarios)} scenarios ({samples:,} samples) in '
          f'{elapsed:.1f} s, {summary["diverged"]} diverged; wrote {args.output}/'
          f'{RESULTS_FILE}, {SUMMARY_FILE}' + ''.join(f', {p.name}' for p in figures)
          + f', {report.name}')
    best = summary.get('best')
    if best:
        point = ', '.join(f'{k} = {v}' for k, v in best['point'].items())
        first = next(iter(best['worst']))
        print(f'  best grid point ({best["by"]}): {point}: {first} <= {best["worst"][first]:.4g}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
