#!/usr/bin/env python3
"""The lockstep loop of this checkout against the same loop at another commit, in one run.

    python benchmarks/compare_commit.py COMMIT [--samples 20000] [--pairs 5] [--bringup S]
    python benchmarks/compare_commit.py COMMIT --main-command [--pairs 2]

So a slowdown is seen the day it lands: the commit is checked out (read-only, `git worktree
add --detach`) into a scratch folder, and the two trees run alternately, the first of each pair
alternating too, so a drift of the machine's load hits both alike:

- the loop: `plant_node` and `controller_node` of each tree as separate processes (each tree on
  PYTHONPATH, this checkout's interpreter and packages), config/paper.yaml of that tree, for
  `--samples` samples; the figure is the plant's samples/s (samples / wall time of its run);
- with `--bringup S`: also `dsmc_bringup --duration S --no-record` of each tree (its wall time,
  start-up and stop included), as a user runs it: with the tree's own `.venv`, as below;
- with `--main-command` (alone): the README's main command of each tree, `dsmc_bringup --params
  config/paper.yaml --output DIR` (the whole run recorded, then analysed: what each tree's
  analysis writes), its wall time; each tree runs its own `.venv` (made by its
  `tools/setup.sh` first where missing, as on a fresh clone).

Printed: each pair, then per figure the median of each tree and the median of the paired ratios
(this checkout / the commit: above 1 is faster for samples/s, below 1 is faster for wall time).
The commit must run with this checkout's interpreter and packages (true for every commit since
the nodes took `--ros-args --params-file`); its modules are found where that commit has them
(`dsmc_ros.nodes.plant` today, `dsmc_ros.plant_node` in the flat layout of early commits), and
each must come from its own tree (this checkout's editable install must not fill a gap). Each
run has a ROS_DOMAIN_ID of its own.
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parents[1]
DONE = re.compile(r'dsmc_plant: done exit=(\d+) samples=(\d+) wall_s=([0-9.]+)')
MODULES = {'plant': ('dsmc_ros.nodes.plant', 'dsmc_ros.plant_node'),
           'controller': ('dsmc_ros.nodes.controller', 'dsmc_ros.controller_node')}
"""Where each program is, in today's layout and in the early flat one."""


def environment(tree: Path, domain: int) -> dict[str, str]:
    """Return a child's environment: `tree` importable first, its own DDS domain on localhost."""
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1', PYTHONPATH=str(tree))
    return env


def modules_of(tree: Path) -> dict[str, str]:
    """Return the module of each program in `tree`; raise if one is missing or not the tree's."""
    found = {}
    for program, candidates in MODULES.items():
        for module in candidates:
            check = subprocess.run(
                [sys.executable, '-c', 'import importlib.util, sys; spec = importlib.util.'
                 f'find_spec({module!r}); print(spec.origin if spec else "")'],
                env=environment(tree, 0), cwd=tree, capture_output=True, text=True)
            origin = check.stdout.strip()
            if origin and Path(origin).resolve().is_relative_to(tree.resolve()):
                found[program] = module
                break
        else:
            raise RuntimeError(f'{tree}: no {program} module of its own ({", ".join(candidates)})')
    return found


def loop_rate(tree: Path, modules: dict[str, str], samples: int, domain: int) -> float:
    """Run the lockstep loop of `tree` for `samples` samples; return the plant's samples/s."""
    env = environment(tree, domain)
    params = ['--ros-args', '--params-file', str(tree / 'config' / 'paper.yaml')]
    controller = subprocess.Popen([sys.executable, '-m', modules['controller']] + params,
                                  env=env, cwd=tree, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL)
    try:
        completed = subprocess.run(
            [sys.executable, '-m', modules['plant']] + params
            + ['-p', f'duration:={samples * 1e-4!r}'],
            env=env, cwd=tree, capture_output=True, text=True, timeout=1800)
    finally:
        controller.send_signal(2)
        try:
            controller.wait(timeout=15)
        except subprocess.TimeoutExpired:
            controller.kill()
            controller.wait()
    match = DONE.search(completed.stdout)
    if completed.returncode != 0 or match is None:
        raise RuntimeError(f'{tree}: plant failed ({completed.returncode}): '
                           f'{completed.stderr[-2000:]}')
    return int(match.group(2)) / float(match.group(3))


def bringup_wall(tree: Path, duration: float | None, domain: int, scratch: Path) -> float:
    """Run `dsmc_bringup` of `tree`; return its wall time [s].

    With a duration: `--duration D --no-record`; without: the README's main command (the whole
    paper run, recorded, then analysed), its output removed afterwards.
    """
    output = scratch / f'run{domain}'
    # As a user runs it, with the tree's own .venv (tools/setup.sh): bringup starts the nodes
    # by their console scripts, and this checkout's would run this checkout's modules (or
    # none, in the flat layout of early commits).
    program = [str(tree / '.venv' / 'bin' / 'dsmc_bringup')]
    options = [] if duration is None else ['--duration', repr(duration), '--no-record']
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    env.pop('PYTHONPATH', None)
    started = time.perf_counter()
    completed = subprocess.run(
        program + ['--params', str(tree / 'config' / 'paper.yaml'), *options, '--domain-id',
                   str(domain), '--output', str(output)],
        env=env, cwd=tree, capture_output=True, text=True, timeout=3600)
    wall = time.perf_counter() - started
    shutil.rmtree(output, ignore_errors=True)
    if completed.returncode != 0:
        raise RuntimeError(f'{tree}: bringup failed ({completed.returncode}): '
                           f'{completed.stdout[-2000:]}')
    return wall


def checkout(commit: str, scratch: Path) -> Path:
    """Check `commit` out into scratch (detached, read-only use); return the tree."""
    tree = scratch / 'commit'
    subprocess.run(['git', '-C', str(ROOT), 'worktree', 'add', '--detach', '--quiet',
                    str(tree), commit], check=True)
    return tree


def report(name: str, ours: list[float], theirs: list[float], unit: str) -> None:
    """Print the medians of a figure and of its paired ratios."""
    ratios = [a / b for a, b in zip(ours, theirs)]
    print(f'{name}: this checkout median {statistics.median(ours):.1f} {unit}, the commit '
          f'{statistics.median(theirs):.1f} {unit}; paired ratio this / commit: median '
          f'{statistics.median(ratios):.3f} (min {min(ratios):.3f}, max {max(ratios):.3f}, '
          f'{len(ratios)} pairs)')


def main() -> int:
    """Run both trees alternately and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('commit', help='the commit to compare with (e.g. HEAD~1, 2faeeb0)')
    parser.add_argument('--samples', type=int, default=20_000)
    parser.add_argument('--pairs', type=int, default=5)
    parser.add_argument('--bringup', type=float, default=None, metavar='SECONDS',
                        help='also dsmc_bringup --no-record --duration SECONDS')
    parser.add_argument('--main-command', action='store_true',
                        help="only the README's main command (dsmc_bringup --params "
                        'config/paper.yaml --output DIR: recorded and analysed), wall time')
    parser.add_argument('--domain', type=int, default=40 + os.getpid() % 20)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        scratch = Path(folder)
        other = checkout(args.commit, scratch)
        try:
            trees = {'this': ROOT, 'commit': other}
            if args.main_command or args.bringup is not None:  # each its own, as a clone
                for tree in trees.values():
                    if not (tree / '.venv' / 'bin' / 'dsmc_bringup').exists():
                        print(f'bash tools/setup.sh in {tree} ...', flush=True)
                        subprocess.run(['bash', 'tools/setup.sh'], cwd=tree, check=True,
                                       stdout=subprocess.DEVNULL)
            modules = {name: modules_of(tree) for name, tree in trees.items()}
            rates: dict[str, list[float]] = {'this': [], 'commit': []}
            walls: dict[str, list[float]] = {'this': [], 'commit': []}
            domain = args.domain
            for pair in range(args.pairs):
                order = ('this', 'commit') if pair % 2 == 0 else ('commit', 'this')
                for name in order:
                    domain = domain % 100 + 1
                    if args.main_command:
                        walls[name].append(bringup_wall(trees[name], None, domain, scratch))
                        continue
                    rates[name].append(loop_rate(trees[name], modules[name], args.samples,
                                                 domain))
                    if args.bringup is not None:
                        domain = domain % 100 + 1
                        walls[name].append(bringup_wall(trees[name], args.bringup, domain,
                                                        scratch))
                if args.main_command:
                    print(f'pair {pair + 1}: main command {walls["this"][-1]:.1f} / '
                          f'{walls["commit"][-1]:.1f} s (this / commit)', flush=True)
                    continue
                line = (f'pair {pair + 1}: loop {rates["this"][-1]:.0f} / '
                        f'{rates["commit"][-1]:.0f} samples/s')
                if args.bringup is not None:
                    line += (f', bringup {walls["this"][-1]:.1f} / {walls["commit"][-1]:.1f} s')
                print(line + ' (this / commit)', flush=True)
            if args.main_command:
                print(f'commit {args.commit} against this checkout, the README main command:')
                report('  dsmc_bringup --params config/paper.yaml --output DIR wall',
                       walls['this'], walls['commit'], 's')
                return 0
            print(f'commit {args.commit} against this checkout, {args.samples} samples of '
                  'config/paper.yaml in lockstep:')
            report('  loop samples/s', rates['this'], rates['commit'], 'samples/s')
            if args.bringup is not None:
                report(f'  dsmc_bringup --duration {args.bringup:g} --no-record wall',
                       walls['this'], walls['commit'], 's')
        finally:
            subprocess.run(['git', '-C', str(ROOT), 'worktree', 'remove', '--force',
                            str(other)], check=False)
    return 0


if __name__ == '__main__':
    sys.exit(main())
