#!/usr/bin/env python3
"""The recorded lockstep loop's CPU, process by process, for variants of trees and params files.

    python benchmarks/recorded_cpu.py [--duration 3] [--rounds 3] [--variant TREE:PARAMS ...]

A variant is a tree (`.` for this checkout, or another checkout with its own `.venv`, e.g. a
`git worktree` of 2faeeb0 after its `bash tools/setup.sh`) and a params file (relative to the
tree, or absolute). Each round runs every variant once, the order rotated from round to round
so a drift of the machine's load hits all alike, as a user runs it:
`TREE/.venv/bin/dsmc_bringup --params PARAMS --duration D --no-analyze --output DIR`
(recorded; the paper's Ts = 0.1 ms makes 10,000 samples per simulated second). While it runs,
the CPU time (user and system, every thread) of each node process of that run (`plant_node`,
`controller_node`, `recorder_node` with the run's ROS_DOMAIN_ID) is read from /proc every
0.2 s; the last reading counts, start-up included.

Printed per run: the plant's samples/s, bringup's wall time, each process's CPU time and its
main thread's [s]; then each variant's medians. Without `--variant`: this checkout with
config/paper.yaml (the recorder over UDP, its default) and with its recorder on shared memory
(config/paper.yaml plus `dsmc_recorder: shared_memory: true`, written to a scratch folder).
Linux only (/proc). docs/performance.md "The recorded loop" has its figures.
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

from dsmc_ros.interface import parse_done_line

ROOT = Path(__file__).resolve().parents[1]
NODES = ('plant_node', 'controller_node', 'recorder_node')
"""The node processes' names (their console scripts, as bringup starts them from a .venv)."""
SHARED_MEMORY_RECORDER = '@recorder-on-shared-memory'
"""The params 'file' of the default second variant: config/paper.yaml, recorder on shared
memory."""
TICK = os.sysconf('SC_CLK_TCK')


def cpu_of(pid: str) -> tuple[float, float] | None:
    """Return (all threads, main thread) CPU seconds of a process, or None once it is gone.

    The process's own stat counts the threads that have ended too (Fast DDS's end before the
    process does).
    """
    seconds = []
    for path in (f'/proc/{pid}/stat', f'/proc/{pid}/task/{pid}/stat'):
        try:
            with open(path) as stat:
                fields = stat.read().rsplit(')', 1)[1].split()
        except OSError:
            return None
        seconds.append((int(fields[11]) + int(fields[12])) / TICK)  # utime + stime
    return seconds[0], seconds[1]


def node_processes(domain: int) -> dict[str, str]:
    """Return {node: pid} of the node processes running on ROS_DOMAIN_ID `domain`."""
    found = {}
    for pid in filter(str.isdigit, os.listdir('/proc')):
        try:
            with open(f'/proc/{pid}/comm') as comm:
                name = comm.read().strip()
            if name not in NODES:
                continue
            with open(f'/proc/{pid}/environ', 'rb') as environ:
                variables = environ.read().split(b'\0')
        except OSError:
            continue
        if f'ROS_DOMAIN_ID={domain}'.encode() in variables:
            found[name] = pid
    return found


def recorded_run(tree: Path, params: Path, duration: float, domain: int,
                 scratch: Path) -> dict[str, float]:
    """Run one recorded bringup of `tree`; return its figures (see the module docstring)."""
    output = scratch / f'run{domain}'
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    env.pop('PYTHONPATH', None)
    log_path = scratch / f'bringup{domain}.log'
    readings: dict[str, tuple[float, float]] = {}
    started = time.perf_counter()
    with open(log_path, 'w') as log:
        bringup = subprocess.Popen(
            [str(tree / '.venv' / 'bin' / 'dsmc_bringup'), '--params', str(params),
             '--duration', repr(duration), '--no-analyze', '--domain-id', str(domain),
             '--output', str(output)],
            env=env, cwd=tree, stdout=log, stderr=subprocess.STDOUT)
        try:
            deadline = started + 600 + 60 * duration
            while bringup.poll() is None and time.perf_counter() < deadline:
                for name, pid in node_processes(domain).items():
                    reading = cpu_of(pid)
                    if reading is not None:
                        readings[name] = reading
                time.sleep(0.2)
        finally:
            if bringup.poll() is None:
                bringup.kill()
            bringup.wait()
    wall = time.perf_counter() - started
    text = log_path.read_text()
    shutil.rmtree(output, ignore_errors=True)
    done = parse_done_line(text)  # the plant's final line, of any commit since the start
    if bringup.returncode != 0 or done is None:
        raise RuntimeError(f'{tree}: bringup failed ({bringup.returncode}): {text[-2000:]}')
    figures = {'samples/s': done.samples / done.wall_time, 'wall': wall}
    for name in NODES:
        total, main = readings.get(name, (float('nan'), float('nan')))
        figures[name] = total
        figures[f'{name} main'] = main
    figures['all'] = sum(figures[name] for name in NODES)
    return figures


def variants_of(texts: list[str], scratch: Path) -> list[tuple[str, Path, Path]]:
    """Return (label, tree, params file) of each TREE:PARAMS text."""
    variants = []
    for text in texts:
        tree_text, _, params_text = text.partition(':')
        tree = ROOT if tree_text in ('', '.') else Path(tree_text).resolve()
        if params_text == SHARED_MEMORY_RECORDER:
            params = scratch / 'recorder_on_shared_memory.yaml'
            params.write_text((tree / 'config' / 'paper.yaml').read_text()
                              + '\ndsmc_recorder:\n  ros__parameters:\n'
                              '    shared_memory: true\n')
        else:
            params = Path(params_text or 'config/paper.yaml')
            params = params if params.is_absolute() else tree / params
        if not (tree / '.venv' / 'bin' / 'dsmc_bringup').exists():
            raise SystemExit(f'{tree}: no .venv/bin/dsmc_bringup (run bash tools/setup.sh '
                             'there)')
        variants.append((text, tree, params))
    return variants


def main() -> int:
    """Run the variants in turn and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--duration', type=float, default=3.0, help='simulated seconds')
    parser.add_argument('--rounds', type=int, default=3)
    parser.add_argument('--variant', action='append', metavar='TREE:PARAMS',
                        help='a tree and its params file (repeat; default: this checkout '
                        f'with config/paper.yaml and with {SHARED_MEMORY_RECORDER})')
    parser.add_argument('--domain', type=int, default=120 + os.getpid() % 40)
    args = parser.parse_args()
    columns = ('samples/s', 'wall', *(f'{name}{part}' for name in NODES
                                      for part in ('', ' main')), 'all')
    with tempfile.TemporaryDirectory() as folder:
        scratch = Path(folder)
        variants = variants_of(args.variant or ['.:config/paper.yaml',
                                                f'.:{SHARED_MEMORY_RECORDER}'], scratch)
        results: dict[str, list[dict[str, float]]] = {label: [] for label, _, _ in variants}
        domain = args.domain
        for round_index in range(args.rounds):
            shift = round_index % len(variants)
            for label, tree, params in variants[shift:] + variants[:shift]:
                domain = domain % 200 + 1
                figures = recorded_run(tree, params, args.duration, domain, scratch)
                results[label].append(figures)
                print(f'round {round_index + 1}, {label}: ' + ', '.join(
                    f'{column} {figures[column]:.1f}' for column in columns), flush=True)
        print(f'medians of {args.rounds} rounds, recorded dsmc_bringup --duration '
              f'{args.duration:g} --no-analyze (CPU and wall time in s):')
        for label, runs in results.items():
            print(f'  {label}: ' + ', '.join(
                f'{column} {statistics.median(run[column] for run in runs):.1f}'
                for column in columns))
    return 0


if __name__ == '__main__':
    sys.exit(main())
