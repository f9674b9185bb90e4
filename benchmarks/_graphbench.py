"""Helpers shared by the node-graph benchmarks (``bench_graph.py``, ``bench_capacity.py``).

* :func:`cpu_seconds`, :class:`CpuSampler`: CPU time of a process from ``/proc/<pid>/stat``.
* :func:`run_graphs`: start one or more graphs (e.g. namespaced copies in one domain), wait
  for every plant to finish, stop them, and return the plant's stats file with the CPU of
  every node.
* :func:`machine_baseline`: how often the machine itself stops a busy loop for > 1 ms.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
import json
import multiprocessing as mp
import os
from pathlib import Path
import time
from typing import Any

from pneutdc_bringup.launcher import GraphProcess, LaunchSpec

GRAPH = ['plant_sim', 'state_estimator', 'tdc_controller', 'actuator_compensator']
CLK = os.sysconf('SC_CLK_TCK')


def add_grouping_arguments(p: Any) -> None:
    """``--compose none|per-mount`` and ``--intra-process`` of the single-mount graph."""
    p.add_argument(
        '--compose',
        choices=('none', 'per-mount'),
        default='none',
        help='one process per node, or the chain (estimator, TDC, compensator) in one',
    )
    p.add_argument(
        '--intra-process',
        action='store_true',
        help="with --compose per-mount: the chain's messages in-process, not through DDS",
    )


def grouping_label(compose: str, intra_process: bool) -> str:
    """How the single-mount graph's nodes are grouped, in words."""
    if compose == 'none':
        return 'one process per node'
    return 'the chain in one process' + (' (in-process delivery)' if intra_process else '')


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU seconds of a process (None once it is gone)."""
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / CLK


def system_cpu_seconds() -> float:
    """CPU seconds every CPU of the machine has been busy since boot (all processes)."""
    fields = Path('/proc/stat').read_text().split('\n', 1)[0].split()[1:]
    user, nice, system, _idle, _iowait, irq, softirq, steal = (int(f) for f in fields[:8])
    return (user + nice + system + irq + softirq + steal) / CLK


def machine_busy_percent(seconds: float = 2.0) -> float:
    """CPU percent the whole machine used over the next ``seconds`` (100 = one core)."""
    t0, c0 = time.monotonic(), system_cpu_seconds()
    time.sleep(seconds)
    return 100.0 * (system_cpu_seconds() - c0) / (time.monotonic() - t0)


def wait_until_idle(timeout: float, below: float = 10.0, window: float = 2.0) -> float:
    """Wait up to ``timeout`` s for the machine to use < ``below`` % CPU; return its last use."""
    t_end = time.monotonic() + timeout
    busy = machine_busy_percent(window)
    while busy >= below and time.monotonic() < t_end:
        busy = machine_busy_percent(window)
    return busy


def episodes_line(stats: dict[str, Any]) -> str:
    """The plant's episodes of lateness (``tick_episodes`` of its stats), as one line.

    How often the loop fell more than a period behind the clock, the longest episode (its
    length in ticks and its peak), and the spare time per sample that its catch-up shows
    (:meth:`pneutdc_plant.pacing.RealtimeTicks.episode_summary`).
    """
    ep = stats.get('tick_episodes') or {}
    if not ep.get('late_episodes'):
        return '  episodes of lateness: none'
    behind = (
        f'; still behind at the end by {ep["behind_now_ticks"]} ticks'
        if ep.get('behind_now_ticks')
        else ''
    )
    if 'longest_late_episode_ticks' not in ep:  # none has ended: it never caught up
        return (
            f'  episodes of lateness: {ep["late_episodes"]}, none ended: the loop never '
            f'caught up (no time to spare){behind}'
        )
    return (
        f'  episodes of lateness: {ep["late_episodes"]}; the longest '
        f'{ep["longest_late_episode_ticks"]} ticks after falling '
        f'{ep["longest_late_episode_peak_ms"]:.1f} ms behind: it caught up with about '
        f'{100.0 * ep["spare_fraction_estimate"]:.0f} % of a period to spare per sample'
        f'{behind}'
    )


class CpuSampler:
    """Samples of the CPU time of named processes, for CPU percent over any window."""

    def __init__(self) -> None:
        self.pids: dict[str, int] = {}
        self.samples: dict[str, list[tuple[float, float]]] = {}
        self.system: list[tuple[float, float]] = []

    def add(self, name: str, pid: int) -> None:
        """Follow process ``pid`` under ``name``."""
        self.pids[name] = pid
        self.samples.setdefault(name, [])

    def sample(self) -> None:
        """Read every followed process (and the machine's total) now."""
        t = time.monotonic()
        for name, pid in self.pids.items():
            value = cpu_seconds(pid)
            if value is not None:
                self.samples[name].append((t, value))
        self.system.append((t, system_cpu_seconds()))

    def last(self, name: str) -> float:
        """Latest CPU seconds of ``name`` (0 if never read)."""
        s = self.samples.get(name)
        return s[-1][1] if s else 0.0

    @staticmethod
    def _at(series: Sequence[tuple[float, float]], t: float) -> float:
        if not series:
            return 0.0
        if t <= series[0][0]:
            return series[0][1]
        for (t0, v0), (t1, v1) in zip(series, series[1:], strict=False):
            if t <= t1:
                return v0 + (v1 - v0) * (t - t0) / (t1 - t0) if t1 > t0 else v1
        return series[-1][1]

    def percent(self, name: str, t0: float, t1: float) -> float:
        """CPU percent of ``name`` (100 = one core) between monotonic times t0 and t1."""
        s = self.samples.get(name, [])
        return 100.0 * (self._at(s, t1) - self._at(s, t0)) / (t1 - t0) if t1 > t0 else 0.0

    def others_percent(self, t0: float, t1: float) -> float:
        """CPU percent of every process not followed here, between t0 and t1."""
        if t1 <= t0:
            return 0.0
        total = 100.0 * (self._at(self.system, t1) - self._at(self.system, t0)) / (t1 - t0)
        return max(0.0, total - sum(self.percent(n, t0, t1) for n in self.pids))


@dataclass
class GraphRun:
    """One graph to run: its name, launch spec and the plant's ``stats_file``."""

    name: str
    spec: LaunchSpec
    stats_file: Path
    graph: GraphProcess | None = None
    started: dict[str, float] = field(default_factory=dict)
    plant_exit: float | None = None


def plant_started(graph: GraphProcess) -> bool:
    """True once the plant has logged the start of its run (needs a log directory)."""
    return ' run, ' in graph.log('plant_sim')


def run_graphs(
    runs: Sequence[GraphRun],
    poll: float = 0.5,
    drain: float = 1.5,
    on_running: Callable[[], Any] | None = None,
    start_timeout: float = 90.0,
) -> list[dict[str, Any]]:
    """Start every graph, wait for all plants to finish, stop the graphs, read the stats.

    Parameters
    ----------
    runs : sequence of GraphRun
        The graphs; all are started before any plant is waited for.
    poll : float
        Seconds between CPU samples.
    drain : float
        Seconds between the last plant finishing and the nodes being stopped.
    on_running : callable, optional
        Called once every plant has started its run (seen in its log); what it returns is
        ``.stop()``-ed at the end, and its ``.pids`` (if any) are sampled too.
    start_timeout : float
        Longest wait for the plants to start [s].

    Returns
    -------
    list of dict
        Per run, the plant's stats file, plus ``cpu_percent`` (per node, over the node's
        lifetime), ``cpu_percent_run`` (per node, over the plant's realtime run),
        ``others_cpu_percent`` (every other process on the machine, over the same window)
        and ``extra_cpu_percent`` (the processes of ``on_running``'s result).
    """
    sampler = CpuSampler()
    extra = None
    t_begin = time.monotonic()
    try:
        for run in runs:
            run.graph = GraphProcess(run.spec)
            run.graph.start()
            run.started = {n: time.monotonic() for n in run.graph.procs}
            for n, p in run.graph.procs.items():
                sampler.add(f'{run.name}/{n}', p.pid)
        waiting = on_running is not None
        while any(r.graph.procs['plant_sim'].poll() is None for r in runs):
            sampler.sample()
            for r in runs:
                if r.graph.failed():
                    raise RuntimeError(f'{r.name}: {r.graph.failed()}')
                if r.plant_exit is None and r.graph.procs['plant_sim'].poll() is not None:
                    r.plant_exit = time.monotonic()
            if waiting and all(plant_started(r.graph) for r in runs):
                waiting = False
                extra = on_running()
                for i, pid in enumerate(getattr(extra, 'pids', ())):
                    sampler.add(f'extra/{i}', pid)
            elif waiting and time.monotonic() - t_begin > start_timeout:
                raise RuntimeError(f'the plants did not start within {start_timeout:g} s')
            time.sleep(poll)
        now = time.monotonic()
        for r in runs:
            r.plant_exit = r.plant_exit or now
        time.sleep(drain)  # the recorder drains
    finally:
        sampler.sample()
        if extra is not None and hasattr(extra, 'stop'):
            extra.stop()
        for r in runs:
            if r.graph is not None:
                r.graph.stop()
    results = []
    for r in runs:
        if not r.stats_file.exists():
            tail = r.graph.log('plant_sim').strip().splitlines()[-5:] if r.graph else []
            code = r.graph.procs['plant_sim'].returncode if r.graph else None
            msg = f'{r.name}: the plant (exit status {code}) wrote no stats file; its log ends:'
            raise RuntimeError('\n    '.join([msg, *tail]))
        result = json.loads(r.stats_file.read_text())
        nodes = list(r.started)  # the processes (a composed chain is one)
        wall = {n: time.monotonic() - t for n, t in r.started.items()}
        result['cpu_percent'] = {n: 100.0 * sampler.last(f'{r.name}/{n}') / wall[n] for n in nodes}
        t1 = r.plant_exit
        t0 = t1 - float(result.get('wall_time_s') or 0.0)
        result['cpu_percent_run'] = {n: sampler.percent(f'{r.name}/{n}', t0, t1) for n in nodes}
        result['others_cpu_percent'] = sampler.others_percent(t0, t1)
        result['extra_cpu_percent'] = sum(
            sampler.percent(n, t0, t1) for n in sampler.pids if n.startswith('extra/')
        )
        result['run_window'] = (t0, t1)
        results.append(result)
    return results


# -- machine baseline ----------------------------------------------------------------------


def _pause_worker(cpu: int, seconds: float, threshold_ns: int, queue: Any) -> None:
    os.sched_setaffinity(0, {cpu})
    clock = time.monotonic_ns
    start = last = clock()
    cpu0 = time.process_time()
    t_end = start + int(seconds * 1e9)
    gaps = []
    while last < t_end:
        now = clock()
        if now - last > threshold_ns:
            gaps.append((last, now))
        last = now
    queue.put((cpu, gaps, (last - start) / 1e9, time.process_time() - cpu0))


def machine_baseline(seconds: float = 5.0, threshold_ms: float = 1.0) -> dict[str, Any]:
    """Busy loops pinned to every CPU at once: how often and how long the machine stops them.

    A gap of more than ``threshold_ms`` between two consecutive clock reads of a busy loop
    is a pause: the vCPU was taken away (by the hypervisor, an interrupt, or another
    process). The loop's own CPU time tells the two apart: time given to another process in
    the VM is not the loop's, while a vCPU paused by the host is (this VM reports no steal
    time), so ``others_percent`` = wall - own CPU time, and the rest of the paused time is
    the host's (``host_percent``). Pauses that overlap on every CPU are counted too: the
    host pauses all vCPUs at once.

    Returns
    -------
    dict
        ``per_cpu``: {cpu: {'pauses_per_s', 'longest_ms', 'lost_percent', 'others_percent',
        'host_percent'}}; ``all_cpus``: 'pauses_per_s', 'longest_ms', 'lost_percent' of
        the pauses seen on every CPU at once (their overlap); ``host_percent``: the smallest
        host share over the CPUs; ``seconds``, ``threshold_ms``.
    """
    cpus = sorted(os.sched_getaffinity(0))
    ctx = mp.get_context('spawn')
    queue = ctx.Queue()
    procs = [
        ctx.Process(target=_pause_worker, args=(c, seconds, int(threshold_ms * 1e6), queue))
        for c in cpus
    ]
    for p in procs:
        p.start()
    got = [queue.get(timeout=seconds + 60) for _ in procs]
    for p in procs:
        p.join()
    gaps = {c: g for c, g, _, _ in got}
    per_cpu = {}
    for c, g, wall, own in sorted(got):
        lengths = [(b - a) / 1e6 for a, b in g]
        lost = 100.0 * sum(lengths) / 1e3 / wall
        others = min(lost, max(0.0, 100.0 * (wall - own) / wall))
        per_cpu[c] = {
            'pauses_per_s': len(g) / wall,
            'longest_ms': max(lengths, default=0.0),
            'lost_percent': lost,
            'others_percent': others,
            'host_percent': lost - others,
        }
    # Intervals where every CPU was paused at once.
    common = gaps[cpus[0]]
    for c in cpus[1:]:
        common = [
            (max(a, c0), min(b, c1)) for a, b in common for c0, c1 in gaps[c] if c0 < b and a < c1
        ]
    overlaps = [(b - a) / 1e6 for a, b in common]
    return {
        'seconds': seconds,
        'threshold_ms': threshold_ms,
        'per_cpu': per_cpu,
        'host_percent': min(v['host_percent'] for v in per_cpu.values()),
        'all_cpus': {
            'pauses_per_s': sum(1 for o in overlaps if o > threshold_ms) / seconds,
            'longest_ms': max(overlaps, default=0.0),
            'lost_percent': 100.0 * sum(overlaps) / 1e3 / seconds,
        },
    }
