"""Two hosts on one machine: two Linux network namespaces joined by a veth pair.

Each namespace has its own interfaces, addresses, routes and UDP ports, so two processes in
two of them talk as two hosts on one link do: over the veth pair, never over a shared loopback.
`TwoHosts.create` makes the pair (root needed: `ip netns add` mounts the namespace), `remove`
takes it down again; `NamespacedProcess` runs a program inside one host. Needs iproute2's `ip`,
nothing else; nothing here imports rclpy.
"""
from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
import itertools
import json
import os
from pathlib import Path
import shutil
import subprocess
import time

from harness.processes import LoggedProcess

IP_TIMEOUT = 30.0
"""Longest wait for one `ip` command [s] (a loaded machine)."""
LINK_UP_TIMEOUT = 30.0
"""Longest wait for the veth ends to be running once they are set up [s]."""
SUBNET = '10.231.0'
"""The link's /24 (RFC 1918). It need not differ between runs at the same time: each pair of
namespaces has routing tables of its own, and the root namespace gets no route to it."""

_hosts_made = itertools.count()


class NamespacesNotPermitted(RuntimeError):
    """`ip netns add` was refused (not root, or no CAP_SYS_ADMIN): the message says why."""


def _ip_executable() -> str:
    found = shutil.which('ip') or next(
        (path for path in ('/usr/sbin/ip', '/sbin/ip') if os.access(path, os.X_OK)), None)
    if found is None:
        raise RuntimeError('the `ip` command (iproute2) is missing: install the Debian package '
                           'iproute2 (apt-get install iproute2)')
    return found


def ip(*arguments: str) -> str:
    """Run `ip ARGUMENTS...`; return its stdout; raise RuntimeError with its stderr if it fails."""
    command = [_ip_executable(), *arguments]
    result = subprocess.run(command, capture_output=True, text=True, timeout=IP_TIMEOUT,
                            stdin=subprocess.DEVNULL)
    if result.returncode != 0:
        raise RuntimeError(f'{" ".join(command)} failed ({result.returncode}): '
                           f'{result.stderr.strip()}')
    return result.stdout


def namespaces() -> set[str]:
    """Return the names of the network namespaces `ip netns` knows."""
    return {line.split()[0] for line in ip('netns', 'list').splitlines() if line.strip()}


@dataclass(frozen=True)
class LinkBytes:
    """Byte counters of an interface, as the kernel counts them at the interface."""

    received: int
    sent: int

    def __sub__(self, earlier: LinkBytes) -> LinkBytes:
        return LinkBytes(self.received - earlier.received, self.sent - earlier.sent)


@dataclass(frozen=True)
class Host:
    """One end of the link: a network namespace, its veth interface and address."""

    namespace: str
    interface: str
    address: str
    """IPv4 address on the link, without the prefix length."""

    def command(self, program: Sequence[str]) -> list[str]:
        """Return the command line that runs `program` inside this host's namespace.

        `ip netns exec` enters the namespace and execs the program (no process in between),
        so the child's pid is the program's and signals reach it directly.
        """
        return [_ip_executable(), 'netns', 'exec', self.namespace, *program]

    def link_bytes(self) -> LinkBytes:
        """Return the veth interface's received and sent bytes so far."""
        [link] = json.loads(ip('-json', '-statistics', '-netns', self.namespace, 'link', 'show',
                               'dev', self.interface))
        return LinkBytes(link['stats64']['rx']['bytes'], link['stats64']['tx']['bytes'])

    def udp_counters(self) -> dict[str, int]:
        """Return the namespace's UDP counters (/proc/net/snmp: InDatagrams, RcvbufErrors, ...)."""
        result = subprocess.run(self.command(['cat', '/proc/net/snmp']), capture_output=True,
                                text=True, timeout=IP_TIMEOUT, stdin=subprocess.DEVNULL,
                                check=True)
        names, values = [line.split()[1:] for line in result.stdout.splitlines()
                         if line.startswith('Udp:')]
        return dict(zip(names, map(int, values)))

    def operstate(self) -> str:
        """Return the veth interface's operational state as the namespace's sysfs has it."""
        # sysfs must be read inside the namespace (ip netns exec mounts that namespace's sysfs).
        # `ip link` is no help here: it hides IFF_RUNNING, and its operstate can say UP before it.
        result = subprocess.run(
            self.command(['cat', f'/sys/class/net/{self.interface}/operstate']),
            capture_output=True, text=True, timeout=IP_TIMEOUT, stdin=subprocess.DEVNULL)
        return result.stdout.strip()


@dataclass(frozen=True)
class TwoHosts:
    """Two network namespaces `first` and `second`, joined by a veth pair on SUBNET.0/24."""

    first: Host
    second: Host

    @classmethod
    def create(cls, tag: str = 'dsmc') -> TwoHosts:
        """Create the namespaces, the veth pair, their addresses; bring lo and the link up.

        Names are unique per process and call (`<tag>_a_<pid>_<n>`), so a run never meets the
        namespaces of another run or an earlier test. Whatever was made is removed again if a
        later step fails or is interrupted.

        Raises:
            NamespacesNotPermitted: `ip netns add` was refused (EPERM or EACCES).
            RuntimeError: any other step failed (`ip` missing, or an `ip` command failed).
        """
        number = next(_hosts_made)
        pid = os.getpid()
        # interface names: at most 15 characters; each lives in its own namespace
        hosts = cls(Host(f'{tag}_a_{pid}_{number}', f'{tag}a{pid}', f'{SUBNET}.1'),
                    Host(f'{tag}_b_{pid}_{number}', f'{tag}b{pid}', f'{SUBNET}.2'))
        try:
            for host in hosts:
                try:
                    ip('netns', 'add', host.namespace)
                except RuntimeError as error:
                    refused = ('Operation not permitted', 'Permission denied')
                    if any(reason in str(error) for reason in refused):
                        raise NamespacesNotPermitted(str(error)) from error
                    raise
            first, second = hosts
            # made directly inside the two namespaces: the root namespace never has it
            ip('link', 'add', first.interface, 'netns', first.namespace, 'type', 'veth',
               'peer', 'name', second.interface, 'netns', second.namespace)
            for host in hosts:
                ip('-netns', host.namespace, 'address', 'add', f'{host.address}/24', 'dev',
                   host.interface)
                ip('-netns', host.namespace, 'link', 'set', 'lo', 'up')
                ip('-netns', host.namespace, 'link', 'set', host.interface, 'up')
            hosts.wait_until_running()
        except BaseException:
            hosts.remove()
            raise
        return hosts

    def __iter__(self) -> Iterator[Host]:
        """Iterate over `first` and `second` (so that `first, second = hosts` works)."""
        return iter((self.first, self.second))

    def wait_until_running(self, timeout: float = LINK_UP_TIMEOUT) -> None:
        """Wait until both veth ends are operationally up (IFF_RUNNING).

        `ip link set up` returns before that: the kernel's linkwatch applies carrier changes
        at most once a second, and here they come in quick succession (seen: 0.8 s for the
        second end). A Fast DDS participant created meanwhile finds no usable interface (it
        opens no socket on the veth address), and the peer on the other host discovers it but
        never matches its endpoints: the plant waits for a controller forever.
        """
        deadline = time.monotonic() + timeout
        states: list[str] = []
        while time.monotonic() < deadline:
            states = [host.operstate() for host in self]
            if states == ['up', 'up']:
                return
            time.sleep(0.05)
        raise RuntimeError(f'the veth pair is not up after {timeout:g} s: operstates {states}')

    def remove(self) -> None:
        """Delete the veth pair and both namespaces; raise RuntimeError if any of them is left.

        Stop the processes inside first: a namespace with a process in it lives on (unnamed)
        until that process ends. The veth pair is deleted on its own for that case too.
        """
        errors: list[str] = []
        known = namespaces()
        first = self.first
        if first.namespace in known:
            links = ip('-netns', first.namespace, '-oneline', 'link', 'show')
            if f' {first.interface}@' in links:  # deleting one end deletes both
                try:
                    ip('-netns', first.namespace, 'link', 'delete', first.interface)
                except RuntimeError as error:
                    errors.append(str(error))
        for host in self:
            if host.namespace in known:
                try:
                    ip('netns', 'delete', host.namespace)
                except RuntimeError as error:
                    errors.append(str(error))
        left = sorted({host.namespace for host in self} & namespaces())
        if left or errors:
            raise RuntimeError(f'network namespaces left: {left}; errors: {errors}')


class NamespacedProcess(LoggedProcess):
    """A program run inside a host's namespace, output to a file; stopped and reaped in `stop`."""

    def __init__(self, name: str, host: Host, program: Sequence[str], env: dict[str, str],
                 log_dir: Path) -> None:
        super().__init__(name, host.command(program), log_dir, env, log_dir)
        self.host = host

    def wait_for_output(self, text: str, timeout: float) -> bool:
        """Wait until `text` is in the output; return False on timeout or if the program ended."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in self.output():
                return True
            if not self.running:
                return text in self.output()
            time.sleep(0.05)
        return False


FASTDDS_SHARED_MEMORY = '/dev/shm/fast'
"""Prefix of Fast DDS's shared-memory files: segments and port queues (`fastrtps_*`), data
sharing (`fast_datasharing_*`). Others in /dev/shm are not a transport (`lttng-ust-wait-*`:
LTTng's tracing, which rcl loads)."""


def fastdds_shared_memory(pid: int) -> list[str]:
    """Return the Fast DDS shared-memory files that process `pid` has open or mapped."""
    paths: set[str] = set()
    proc = Path(f'/proc/{pid}')
    for descriptor in (proc / 'fd').iterdir():
        try:
            target = os.readlink(descriptor)
        except OSError:  # closed meanwhile
            continue
        if target.startswith(FASTDDS_SHARED_MEMORY):
            paths.add(target)
    for line in (proc / 'maps').read_text().splitlines():
        fields = line.split(maxsplit=5)
        if len(fields) == 6 and fields[5].startswith(FASTDDS_SHARED_MEMORY):
            paths.add(fields[5])
    return sorted(paths)
