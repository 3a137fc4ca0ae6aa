#!/usr/bin/env python3
"""The realtime loop's timing, quiet and loaded, with and without the recorder.

    python benchmarks/realtime.py [--params config/realtime.yaml] [--duration 12]
                                  [--smallest-ts] [--long 120]

Each run is `dsmc_bringup --params FILE` as a user starts it (plant, controller and, unless
--no-record, the recorder as processes), next to 0 or 2 busy loops (`while True: pass`, normal
priority). It prints per run:

- the plant's figures from its final line: deadline misses (share of the samples), answer
  latency and tick jitter p50 / p99 / max, overruns, whether SCHED_FIFO and mlockall were
  granted;
- with the recorder: RMS e per joint before / after the mass change from the bag's analysis,
  beside dsmc_sim's on the same file and duration, and the largest relative difference;
- the resident memory (VmRSS) of plant, controller and recorder, a few seconds after the start
  and at the end, and the growth.

--smallest-ts tries Ts = 1, 0.5, 0.25, 0.2, 0.1 ms (quiet, no recorder, --duration each) and
reports the smallest whose deadline misses stay under 1 %. --long S runs one recorded, loaded
run of S seconds and reports the growth of memory and whether the error stays bounded (worst
|e| per 6 s window, first and last).

Targets of the realtime issue on the 2-core machine at Ts = 1 ms, recording, two busy loops:
deadline misses at most 0.5 %, RMS errors within 10 % of dsmc_sim, no memory growth (within
5 MB), a 120 s run that stays bounded.
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dsmc_ros.core.simulation import simulate  # noqa: E402
from dsmc_ros.interface import parse_done_line, PlantDone  # noqa: E402
from dsmc_ros.params import load_scenario  # noqa: E402
from dsmc_ros.results.metrics import compute_metrics  # noqa: E402
import numpy as np  # noqa: E402
import yaml  # noqa: E402

NODES = {'plant': 'plant_node', 'controller': 'controller_node', 'recorder': 'recorder_node'}


def environment(domain: int) -> dict[str, str]:
    """Return the children's environment: their own DDS domain on localhost."""
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1', MPLBACKEND='Agg')
    return env


def descendants(pid: int) -> dict[int, str]:
    """Return {pid: command line} of every living descendant of `pid`."""
    children: dict[int, list[int]] = {}
    commands: dict[int, str] = {}
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / 'stat').read_text().rsplit(')', 1)[1].split()
            commands[int(entry.name)] = (entry / 'cmdline').read_bytes().replace(
                b'\0', b' ').decode(errors='replace')
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(entry.name))
    found: dict[int, str] = {}
    todo = [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            if child not in found:
                found[child] = commands.get(child, '')
                todo.append(child)
    return found


def rss_kib(pid: int) -> int | None:
    """Return VmRSS of `pid` [KiB], None if it is gone."""
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1])
    except OSError:
        return None
    return None


class MemoryWatch(threading.Thread):
    """Sample the nodes' resident memory once a second while a bringup runs."""

    def __init__(self, bringup: subprocess.Popen[str]) -> None:
        super().__init__(daemon=True)
        self.bringup = bringup
        self.samples: dict[str, list[tuple[float, int]]] = {name: [] for name in NODES}
        self.started = time.monotonic()

    def run(self) -> None:
        while self.bringup.poll() is None:
            for pid, command in descendants(self.bringup.pid).items():
                for name, executable in NODES.items():
                    if f'/{executable} ' in command + ' ' and '--ros-args' in command:
                        rss = rss_kib(pid)
                        if rss is not None:
                            self.samples[name].append((time.monotonic() - self.started, rss))
            time.sleep(1.0)

    def growth(self, name: str, settle: float = 5.0) -> tuple[int, int] | None:
        """Return (RSS after `settle` s, RSS at the end) [KiB] of a node, None if unseen."""
        samples = self.samples[name]
        settled = [rss for at, rss in samples if at >= settle]
        if len(settled) < 2:
            return None
        return settled[0], settled[-1]


def params_with_sample_time(params: Path, sample_time: float, folder: Path) -> Path:
    """Write a copy of `params` with another sample time for both nodes; return its path."""
    document = yaml.safe_load(params.read_text())
    for section in document.values():
        if isinstance(section, dict) and 'sample_time' in section.get('ros__parameters', {}):
            section['ros__parameters']['sample_time'] = sample_time
    path = folder / f'ts_{sample_time:g}.yaml'
    path.write_text(yaml.safe_dump(document))
    return path


def run(params: Path, duration: float, busy: int, record: bool, domain: int,
        folder: Path) -> dict[str, Any]:
    """Run dsmc_bringup once; return the plant's report, the analysis and the memory."""
    loops = [subprocess.Popen([sys.executable, '-c', 'while True: pass'])
             for _ in range(busy)]
    output = folder / f'run_{time.monotonic_ns()}'
    command = [str(Path(sys.executable).parent / 'dsmc_bringup'), '--params', str(params),
               '--duration', str(duration), '--output', str(output)]
    if not record:
        command.append('--no-record')
    try:
        bringup = subprocess.Popen(command, env=environment(domain), stdout=subprocess.PIPE,
                                   stderr=subprocess.STDOUT, text=True)
        watch = MemoryWatch(bringup)
        watch.start()
        log, _ = bringup.communicate(timeout=duration * 3 + 300)
        watch.join(timeout=5.0)
    finally:
        for loop in loops:
            loop.kill()
            loop.wait()
    done = parse_done_line(log)
    metrics = None
    if record and (output / 'analysis' / 'metrics.json').is_file():
        metrics = json.loads((output / 'analysis' / 'metrics.json').read_text())
    return {'code': bringup.returncode, 'done': done, 'metrics': metrics, 'memory': watch,
            'log': log, 'output': output}


def rms_figures(metrics: dict[str, Any]) -> list[float | None]:
    """Return RMS e [rad] per joint before and after the mass change."""
    figures = []
    for joint in metrics['joints'].values():
        figures += [joint['rms_error_before_change'], joint['rms_error_after_change']]
    return figures


def timing_text(done: PlantDone | None) -> str:
    """Return the plant's timing figures as one line."""
    if done is None:
        return 'no final line from the plant'
    states = max(done.count('states'), 1)
    fields = done.fields
    misses = done.count('deadline_misses')
    return (f'misses {misses} ({100 * misses / states:.2f} %), '
            f'latency p50/p99/max {fields.get("latency_p50_us")}/{fields.get("latency_p99_us")}'
            f'/{fields.get("latency_max_us")} us, jitter p50/p99/max '
            f'{fields.get("jitter_p50_us")}/{fields.get("jitter_p99_us")}/'
            f'{fields.get("jitter_max_us")} us, overruns {done.overruns}, '
            f'SCHED_FIFO {fields.get("realtime")}, memory {fields.get("memory")}')


def memory_text(watch: MemoryWatch) -> str:
    """Return the nodes' RSS after the start and at the end, and the growth."""
    parts = []
    for name in NODES:
        growth = watch.growth(name)
        if growth is not None:
            parts.append(f'{name} {growth[0] / 1024:.1f} -> {growth[1] / 1024:.1f} MiB '
                         f'({(growth[1] - growth[0]) / 1024:+.1f})')
    return ', '.join(parts) or 'not sampled'


def window_maxima(csv: Path, window: float) -> list[float]:
    """Return the worst |e| [rad] over both joints per window of a trajectory.csv."""
    table = np.loadtxt(csv, delimiter=',', skiprows=1)
    error = np.abs(table[:, 1:3] - table[:, 5:7]).max(axis=1)
    index = (table[:, 0] // window).astype(int)
    return [float(error[index == i].max()) for i in range(index.max() + 1)]


def main() -> int:
    """Run the benchmark and print its figures."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--params', type=Path, default=ROOT / 'config' / 'realtime.yaml')
    parser.add_argument('--duration', type=float, default=12.0, help='simulated s per run')
    parser.add_argument('--smallest-ts', action='store_true')
    parser.add_argument('--long', type=float, default=0.0, metavar='SECONDS')
    parser.add_argument('--domain', type=int, default=150 + os.getpid() % 50)
    args = parser.parse_args()
    plant, controller = load_scenario(args.params)
    print(f'{args.params.name}: Ts = {plant.sample_time * 1e3:g} ms, {args.duration:g} s per '
          f'run; load average {os.getloadavg()[0]:.2f}', flush=True)
    reference = rms_figures(compute_metrics(
        simulate(plant, controller, duration=args.duration).trajectory))
    print('dsmc_sim RMS e (joint 1 before/after, joint 2 before/after): '
          + ', '.join(f'{v:.4g}' if v is not None else '-' for v in reference), flush=True)
    failed = False
    with tempfile.TemporaryDirectory() as folder:
        for busy in (0, 2):
            for record in (False, True):
                result = run(args.params, args.duration, busy, record, args.domain,
                             Path(folder))
                label = f'{busy} busy loops, {"recording" if record else "no recorder"}'
                print(f'- {label}: exit {result["code"]}; {timing_text(result["done"])}',
                      flush=True)
                print(f'    memory: {memory_text(result["memory"])}', flush=True)
                if result['metrics'] is not None:
                    got = rms_figures(result['metrics'])
                    worst = max(abs(g - r) / r for g, r in zip(got, reference)
                                if g is not None and r)
                    print('    RMS e: ' + ', '.join(f'{v:.4g}' for v in got if v is not None)
                          + f'; largest difference from dsmc_sim {100 * worst:.1f} %',
                          flush=True)
                failed |= result['code'] != 0
        if args.smallest_ts:
            smallest = None
            for sample_time in (1e-3, 5e-4, 2.5e-4, 2e-4, 1e-4):
                path = params_with_sample_time(args.params, sample_time, Path(folder))
                result = run(path, min(args.duration, 5.0), 0, False, args.domain,
                             Path(folder))
                done = result['done']
                share = (done.count('deadline_misses') / max(done.count('states'), 1)
                         if done is not None else 1.0)
                print(f'- Ts = {sample_time * 1e3:g} ms, quiet, no recorder: '
                      f'{timing_text(done)}', flush=True)
                if share < 0.01 and result['code'] == 0:
                    smallest = sample_time
            print(f'smallest Ts with deadline misses under 1 %: '
                  f'{"none" if smallest is None else f"{smallest * 1e3:g} ms"}', flush=True)
        if args.long:
            reference_long = simulate(plant, controller, duration=args.long).trajectory
            result = run(args.params, args.long, 2, True, args.domain, Path(folder))
            print(f'- {args.long:g} s, 2 busy loops, recording: exit {result["code"]}; '
                  f'{timing_text(result["done"])}', flush=True)
            print(f'    memory: {memory_text(result["memory"])}', flush=True)
            csv = result['output'] / 'analysis' / 'trajectory.csv'
            if csv.is_file():
                windows = window_maxima(csv, 6.0)
                print('    worst |e| per 6 s window [rad]: '
                      + ', '.join(f'{v:.3g}' for v in windows), flush=True)
                simulated = abs(reference_long.error).max(axis=1)
                window_of = (reference_long.t // 6.0).astype(int)
                sim_windows = [float(simulated[window_of == i].max())
                               for i in range(window_of.max() + 1)]
                print('    dsmc_sim, same windows [rad]:  '
                      + ', '.join(f'{v:.3g}' for v in sim_windows), flush=True)
            failed |= result['code'] != 0
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
