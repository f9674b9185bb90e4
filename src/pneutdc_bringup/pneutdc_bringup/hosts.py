"""Two "hosts" on one machine: two network namespaces joined by a veth pair (Linux, root).

A lab runs the rig side (``plant_sim``, or ``sensor_bridge`` with its DAQ driver) on the PC
next to the table and the controller chain on another PC, joined by Ethernet. Here the two
PCs are two network namespaces, ``pneutdc-<pid>-<n>a`` and ``pneutdc-<pid>-<n>b``, each with
its own loopback and one end of a veth pair (``pneutdc0``) with an address from the
benchmarking range 198.18.0.0/15 (``198.18.<k>.1/24`` on host a, ``.2`` on host b) and a
route for multicast (DDS discovery). Nothing is added to the machine's own network: the
veth is created inside the namespaces, the addresses exist only there, and only namespaces
named ``pneutdc-<pid>-`` are ever deleted (ours, or those of a process that is gone).

Usage::

    from pneutdc_bringup.hosts import TwoHosts, unavailable

    reason = unavailable()          # None, or why it cannot run here (not root, no ip, ...)
    with TwoHosts() as hosts:       # the namespaces are deleted on leaving, whatever happens
        hosts.run('a', ['ping', '-c', '1', hosts.address('b')])
        hosts.set_link(False)       # pull the cable (host a's end down), then put it back
        hosts.set_link(True)
        hosts.rate_limit('a', '64kbit')   # tc tbf on host a's end: congestion
        hosts.clear_qdisc('a')

:meth:`TwoHosts.prefix` is the ``ip netns exec NS`` a command is started with on one host;
:meth:`TwoHosts.entered` moves the calling thread into a host's network for a while. An rclpy
context created there talks to that host's nodes only in a process that has not used DDS
before (Fast DDS keeps to the network it first started in, measured): a process that has,
such as the launcher or a test, runs its rclpy on the other host as a process of its own
(:class:`~pneutdc_bringup.chain.RemoteChainManager`).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
import contextlib
import ctypes
import ctypes.util
import os
import random
import re
import shutil
import subprocess
import sys
from typing import Any

from pneutdc_common.errors import ConfigurationError

__all__ = [
    'HOSTS',
    'LINK',
    'NETNS_PREFIX',
    'TwoHosts',
    'entered_netns',
    'remove_stale',
    'unavailable',
]

#: Every namespace this module creates is named ``NETNS_PREFIX<pid>-<n><host>``.
NETNS_PREFIX = 'pneutdc-'
#: The two hosts: a (the rig side) and b (the controller side).
HOSTS = ('a', 'b')
#: Name of the veth end inside each namespace.
LINK = 'pneutdc0'
#: CLONE_NEWNET (sched.h): setns(2) into a network namespace.
_CLONE_NEWNET = 0x40000000
_OWN = re.compile(re.escape(NETNS_PREFIX) + r'(\d+)-\d+[ab]$')
_counter = 0


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(['ip', *args], capture_output=True, text=True, timeout=10)
    if check and proc.returncode != 0:
        err = (proc.stderr or proc.stdout).strip().replace('\n', '; ')
        raise ConfigurationError(f'ip {" ".join(args)}: {err}')
    return proc


def unavailable() -> str | None:
    """Why two hosts cannot be made here (one line), or None when they can.

    Linux, root (``ip netns add`` needs CAP_SYS_ADMIN), the ``ip`` command of iproute2 and a
    kernel that lists network namespaces.
    """
    if not sys.platform.startswith('linux'):
        return f'network namespaces need Linux (this is {sys.platform})'
    if os.geteuid() != 0:
        return 'two hosts need root (ip netns add); run as root or with sudo'
    if shutil.which('ip') is None:
        return "no 'ip' command (iproute2) on PATH"
    try:
        proc = _ip('netns', 'list', check=False)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f'ip netns list failed: {exc}'
    if proc.returncode != 0:
        return f'ip netns list failed: {(proc.stderr or proc.stdout).strip()}'
    return None


def _netns_names() -> list[str]:
    out = _ip('netns', 'list', check=False).stdout
    return [line.split()[0] for line in out.splitlines() if line.strip()]


def remove_stale() -> list[str]:
    """Delete the ``pneutdc-<pid>-`` namespaces of processes that are gone; their names."""
    removed = []
    for name in _netns_names():
        m = _OWN.match(name)
        if m is None:
            continue
        pid = int(m.group(1))
        if pid == os.getpid() or os.path.exists(f'/proc/{pid}'):
            continue
        if _ip('netns', 'delete', name, check=False).returncode == 0:
            removed.append(name)
    return removed


def _libc() -> Any:
    return ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6', use_errno=True)


def _setns(fd: int) -> None:
    if _libc().setns(fd, _CLONE_NEWNET) != 0:
        err = ctypes.get_errno()
        raise ConfigurationError(f'setns(CLONE_NEWNET): {os.strerror(err)}')


@contextlib.contextmanager
def entered_netns(name: str) -> Iterator[None]:
    """The calling thread in network namespace ``name`` for the ``with`` block.

    Sockets opened inside stay in that namespace after the block (so an rclpy context
    initialised inside keeps talking to that host); threads started inside are in it too.
    """
    own = os.open('/proc/thread-self/ns/net', os.O_RDONLY)
    try:
        target = os.open(f'/run/netns/{name}', os.O_RDONLY)
        try:
            _setns(target)
        finally:
            os.close(target)
        try:
            yield
        finally:
            _setns(own)
    finally:
        os.close(own)


class TwoHosts:
    """Two network namespaces joined by a veth pair; see the module docstring.

    Parameters
    ----------
    mtu : int, optional
        MTU of the veth link (None: the kernel's default, 1500).
    subnet : int, optional
        ``k`` of ``198.18.<k>.0/24`` (None: chosen at random; every pair is a network of
        its own, so two pairs may share one).
    """

    def __init__(self, mtu: int | None = None, subnet: int | None = None) -> None:
        global _counter
        _counter += 1
        base = f'{NETNS_PREFIX}{os.getpid()}-{_counter}'
        self.names = {h: f'{base}{h}' for h in HOSTS}
        self.subnet = random.randrange(256) if subnet is None else int(subnet)
        if not 0 <= self.subnet <= 255:
            raise ConfigurationError(f'subnet {subnet}: must be 0..255 (198.18.<k>.0/24)')
        self.mtu = mtu
        self.created: list[str] = []

    # -- names ----------------------------------------------------------------------------
    def netns(self, host: str) -> str:
        """Namespace name of ``host`` ('a' or 'b')."""
        if host not in self.names:
            raise ConfigurationError(f'host {host!r}: must be one of {", ".join(HOSTS)}')
        return self.names[host]

    def address(self, host: str) -> str:
        """IPv4 address of ``host`` on the link."""
        self.netns(host)
        return f'198.18.{self.subnet}.{HOSTS.index(host) + 1}'

    def prefix(self, host: str) -> list[str]:
        """Command prefix that runs a program on ``host``."""
        return ['ip', 'netns', 'exec', self.netns(host)]

    # -- life -----------------------------------------------------------------------------
    def __enter__(self) -> TwoHosts:
        reason = unavailable()
        if reason is not None:
            raise ConfigurationError(f'two hosts: {reason}')
        remove_stale()
        try:
            self._create()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _create(self) -> None:
        a, b = self.names['a'], self.names['b']
        for ns in (a, b):
            _ip('netns', 'add', ns)
            self.created.append(ns)
            _ip('-n', ns, 'link', 'set', 'lo', 'up')
        _ip('-n', a, 'link', 'add', LINK, 'type', 'veth', 'peer', 'name', LINK, 'netns', b)
        for host, ns in self.names.items():
            if self.mtu is not None:
                _ip('-n', ns, 'link', 'set', LINK, 'mtu', str(self.mtu))
            _ip('-n', ns, 'addr', 'add', f'{self.address(host)}/24', 'dev', LINK)
            _ip('-n', ns, 'link', 'set', LINK, 'up')
            # DDS discovery (SPDP) goes to multicast 239.255.0.1: it needs a route
            _ip('-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', LINK)

    def close(self) -> None:
        """Delete the namespaces (their veth ends with them); safe to call twice."""
        while self.created:
            _ip('netns', 'delete', self.created.pop(), check=False)

    # -- running things -------------------------------------------------------------------
    def run(
        self, host: str, argv: Sequence[str], timeout: float = 30.0, check: bool = True
    ) -> subprocess.CompletedProcess[str]:
        """Run ``argv`` on ``host`` and wait for it (output captured)."""
        proc = subprocess.run(
            [*self.prefix(host), *argv], capture_output=True, text=True, timeout=timeout
        )
        if check and proc.returncode != 0:
            err = (proc.stderr or proc.stdout).strip().replace('\n', '; ')
            raise ConfigurationError(f'on host {host}: {" ".join(argv)}: {err}')
        return proc

    def entered(self, host: str) -> contextlib.AbstractContextManager[None]:
        """The calling thread on ``host``'s network for a ``with`` block."""
        return entered_netns(self.netns(host))

    # -- link faults ----------------------------------------------------------------------
    def set_link(self, up: bool, host: str = 'a') -> None:
        """``ip link set pneutdc0 up/down`` on ``host``'s end (down: the cable is pulled)."""
        _ip('-n', self.netns(host), 'link', 'set', LINK, 'up' if up else 'down')
        if up:  # the kernel drops the routes of a link that went down
            _ip('-n', self.netns(host), 'route', 'replace', '224.0.0.0/4', 'dev', LINK)

    def rate_limit(self, host: str, rate: str, burst: str = '4kb', latency: str = '20ms') -> None:
        """``tc qdisc replace ... tbf``: ``host`` sends at most ``rate`` (congestion)."""
        _ip_tc = ['tc', 'qdisc', 'replace', 'dev', LINK, 'root', 'tbf']
        self.run(host, [*_ip_tc, 'rate', rate, 'burst', burst, 'latency', latency])

    def qdisc_stats(self, host: str) -> str:
        """``tc -s qdisc show`` of ``host``'s link end."""
        return self.run(host, ['tc', '-s', 'qdisc', 'show', 'dev', LINK]).stdout

    def clear_qdisc(self, host: str) -> None:
        """Back to the default queueing discipline on ``host``'s link end."""
        self.run(host, ['tc', 'qdisc', 'del', 'dev', LINK, 'root'], check=False)
