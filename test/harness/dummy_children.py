"""Dummy children for the supervisor and bringup tests: small Python processes, no ROS.

A dummy stands in for a node: `python -c DUMMY NAME BEHAVIOUR [LOG] [--ros-args ...]`.
BEHAVIOUR is one of: serve (run until a signal), ignore-int, ignore-all, exit:CODE,
die:SECONDS:CODE:TEXT, finish:SECONDS:CODE (the plant), record (the recorder: a real bag,
closed on SIGINT or SIGTERM, so a test can tell a clean stop from a SIGKILL).
"""
from __future__ import annotations

from pathlib import Path
import sys
import textwrap

from dsmc_ros.cli.supervisor import ChildSpec

# The dummy appends "<CLOCK_MONOTONIC> <name> <event>" lines to LOG (one clock for all
# processes), so tests can check what happened and in which order. Once its signal handlers
# are in place it prints "dsmc_<name>: ready pid=<pid>" (for the recorder, that contains
# bringup's ready line).
DUMMY = textwrap.dedent("""\
    import os, signal, sys, time
    name, behaviour = sys.argv[1], sys.argv[2]
    log = sys.argv[3] if len(sys.argv) > 3 and sys.argv[3] != '--ros-args' else None

    def note(event):
        if log:
            with open(log, 'a') as stream:
                stream.write(f'{time.monotonic():.6f} {name} {event}\\n')

    def exit_on(number, frame):
        note('got ' + signal.Signals(number).name)
        sys.exit(0)

    print(f"env ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID')} "
          f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE')}",
          flush=True)
    if behaviour == 'record':  # a recorder: writes the bag -p bag_path:=... names until stopped
        from pathlib import Path
        from dsmc_ros import bag
        path = next(a.split(':=', 1)[1] for a in sys.argv if a.startswith('bag_path:='))
        if path.startswith("'"):
            path = path[1:-1].replace("''", "'")
        writer = bag.BagWriter(Path(path), 'mcap')
        writer.open()
        topic = writer.add_topic('/chatter', 'std_msgs/msg/String')
        stops = []
        def stop_on(number, frame):  # as the recorder: a flag, the bag is closed by the loop
            note('got ' + signal.Signals(number).name)
            stops.append(number)
        signal.signal(signal.SIGINT, stop_on)
        signal.signal(signal.SIGTERM, stop_on)
        print(f'dsmc_{name}: ready pid={os.getpid()}', flush=True)
        note('ready')
        text = b'recorded'
        data = b'\\x00\\x01\\x00\\x00' + (len(text) + 1).to_bytes(4, 'little') + text + b'\\x00'
        while not stops:
            writer.write(topic, time.time_ns(), data)
            writer.flush()
            time.sleep(0.01)
        writer.close()
        note('closed')
        sys.exit(0)
    if behaviour.startswith('exit:'):
        sys.exit(int(behaviour.split(':')[1]))
    signal.signal(signal.SIGINT, signal.SIG_IGN if behaviour.startswith('ignore') else exit_on)
    signal.signal(signal.SIGTERM, signal.SIG_IGN if behaviour == 'ignore-all' else exit_on)
    print(f'dsmc_{name}: ready pid={os.getpid()}', flush=True)
    note('ready')
    if behaviour.startswith('die:'):  # die:SECONDS:CODE:TEXT, TEXT as its last stderr line
        _, seconds, code, text = behaviour.split(':', 3)
        time.sleep(float(seconds))
        print('a log line before the error', file=sys.stderr, flush=True)
        print(text, file=sys.stderr, flush=True)
        note('died')
        sys.exit(int(code))
    if behaviour.startswith('finish:'):  # finish:SECONDS:CODE, printing progress like the plant
        _, seconds, code = behaviour.split(':')
        for step in range(1, 4):
            time.sleep(float(seconds) / 3)
            total = float(seconds)
            print(f'dsmc_plant: progress t={step * total / 3:.4f}/{total:.4f} s '
                  f'samples_per_s=1000.0', flush=True)
        print(f'dsmc_plant: done exit={code} samples=300 wall_s={total:.3f} overruns=0',
              flush=True)
        print('some stderr output', file=sys.stderr, flush=True)
        note('finished')
        sys.exit(int(code))
    while True:
        time.sleep(0.05)
""")


def dummy(name: str, behaviour: str, log: Path | None = None,
          stop_timeout: float = 2.0, ready: bool = True) -> ChildSpec:
    """Return the ChildSpec of a dummy `name` that behaves as `behaviour` says (see DUMMY)."""
    command = [sys.executable, '-c', DUMMY, name, behaviour] + ([str(log)] if log else [])
    return ChildSpec(name, command, ready_line='ready' if ready else None,
                     ready_timeout=10.0, stop_timeout=stop_timeout)


def read_log(log: Path) -> list[tuple[float, str, str]]:
    """Return the (time, name, event) lines the dummies appended to `log`, in order."""
    if not log.exists():
        return []
    entries = []
    for line in log.read_text().splitlines():
        stamp, name, event = line.split(' ', 2)
        entries.append((float(stamp), name, event))
    return entries
