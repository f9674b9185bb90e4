"""The realtime loop per DDS transport, on one host and across two hosts, and link faults.

Two hosts are two network namespaces joined by a veth pair (:mod:`pneutdc_bringup.hosts`,
needs root): ``plant_sim`` on host a, the chain and the recorder on host b.

1. **Transports** (realtime, 1 kHz, ``--rt-priority 50 --cpus 1``, ``--seconds`` each):
   Fast DDS default, UDPv4 only and shared memory only on one host, UDPv4 across the hosts.
   The runs on one host with a chosen transport run every node in host b (SUBNET discovery:
   with the LOCALHOST range rmw_fastrtps ignores ``FASTDDS_BUILTIN_TRANSPORTS``).
   Loop latency p50/p99 (plant publishes sample k -> receives its valve command), missed
   cycles (no command before the next tick), lost samples (no command ever), samples
   recorded, CPU per node (over its lifetime, start-up included).
2. **Link faults across hosts** (realtime, 12 s each, the fault from second 4): a ``tbf``
   rate limit below the loop's traffic for 3 s (congestion), and the link down/up every
   200 ms for 5 s (flapping). Held samples (the plant held the valve one more sample),
   samples without any command, trips on ``/diagnostics`` (compensator, TDC), and the
   commands the valve got: non-finite (replaced by the bias) and the applied range.
3. **Link down 1 s** (3 runs): time from the link going down to the plant putting the valve
   at bias on its own command timeout (the plant's clock), from the link coming back to
   commands reaching the plant again (DDS retransmits the outage first), and the trips.

Prints its figures; asserts nothing. Usage (as root):
``.venv/bin/python benchmarks/bench_hosts.py [--seconds 60] [--repeats N]``
``[--only transports|faults|down] [--compose per-mount [--intra-process]]``
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
import tempfile
import threading
import time
from typing import Any

from _graphbench import (
    GRAPH,
    GraphRun,
    add_grouping_arguments,
    cpu_seconds,
    grouping_label,
    run_graphs,
)

from pneutdc_analysis import bags
from pneutdc_analysis.graphvalues import default_config_path
from pneutdc_bringup.hosts import TwoHosts, unavailable
from pneutdc_bringup.launcher import GraphProcess, LaunchSpec, experiment_overrides
from pneutdc_common.ros.domain import pick_domain_id

RT, CPUS = 50, '1'
#: The process grouping of every run (``--compose``, ``--intra-process``; set by main).
GROUPING: dict[str, Any] = {'compose': 'none', 'intra_process': False}
NODES = [*GRAPH, 'recorder']
#: As the realtime graph tests: with the chain at SCHED_FIFO, 5 samples / 5 ms of staleness.
STALE = {'stale_samples': 5, 'stale_time': 0.005}


def realtime_spec(
    tmp: Path,
    name: str,
    seconds: float,
    hosts: TwoHosts | None,
    transport: str | None,
    one_host: bool = False,
) -> tuple[LaunchSpec, Path]:
    """The realtime graph and its stats file.

    Across ``hosts`` (plant on a, the rest on b); with ``one_host``, every node on host b
    (SUBNET discovery, so that ``transport`` takes effect: with this machine's LOCALHOST
    range rmw_fastrtps chooses the transports itself); with ``hosts`` None, on this machine
    with Fast DDS's default transports.
    """
    stats = tmp / f'{name}_stats.json'
    overrides = experiment_overrides(
        'realtime',
        seconds,
        bag=tmp / f'{name}_bag',
        stats_file=stats,
        extra={'actuator_compensator': STALE},
    )
    where: dict[str, str] = {}
    if hosts is not None:
        where = {n: hosts.netns('a' if n == 'plant_sim' and not one_host else 'b') for n in NODES}
    spec = LaunchSpec(
        nodes=NODES,
        params_file=default_config_path(),
        overrides=overrides,
        domain_id=pick_domain_id(),
        log_dir=tmp / f'{name}_logs',
        rt_priority=RT,
        cpus=CPUS,
        hosts=where,
        transport=transport,
        **GROUPING,
    )
    return spec, stats


def diag_trips(bag: Path) -> dict[str, list[str]]:
    """ERROR messages of the compensator and the TDC on /diagnostics (each new one once)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out: dict[str, list[str]] = {'compensator': [], 'tdc': []}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = [c for c in reader.connections if c.topic == '/diagnostics']
        for conn, _t, raw in reader.messages(connections=conns):
            for st in reader.deserialize(raw, conn.msgtype).status:
                level = st.level[0] if isinstance(st.level, bytes | bytearray) else int(st.level)
                key = st.name.rsplit(': ', 1)[-1]
                if key in out and level == 2:
                    values = {kv.key: kv.value for kv in st.values}
                    cause = values.get('fault') or st.message
                    if not out[key] or out[key][-1] != cause:
                        out[key].append(cause)
    return out


def summary(result: dict[str, Any], bag: Path) -> str:
    n = result['samples_published']
    lat = result['latency_ms']
    lost = n - result['commands_received']
    rec = {t.name: t.count for t in bags.list_topics(bag)}
    recorded = min(rec.get(t, 0) for t in ('/payload/accel', '/valve/command'))
    cpu = ', '.join(f'{k} {v:.0f} %' for k, v in result['cpu_percent'].items())
    return (
        f'latency p50 {lat["p50_ms"]:.3f} ms, p99 {lat["p99_ms"]:.3f} ms, max '
        f'{lat["max_ms"]:.1f} ms; missed {result["missing_commands"]} of {n} '
        f'({100.0 * result["missing_commands"] / n:.3f} %); lost {lost}; recorded '
        f'{recorded} of {n}; {result["real_time_factor"]:.2f}x real time, '
        f'{100.0 * result.get("late_ticks", 0) / n:.2f} % of ticks > 1 ms late; CPU {cpu}'
    )


def run_one(spec: LaunchSpec, stats: Path, seconds: float) -> dict[str, Any] | str:
    """Run one realtime graph; its stats with the CPU per node, or why there are none."""
    graph = GraphProcess(spec)
    t0 = time.monotonic()
    cpu: dict[str, float] = {}
    try:
        graph.start()
        code = graph.wait_for('plant_sim', timeout=3 * seconds + 60)
        wall = time.monotonic() - t0
        for n, p in graph.procs.items():
            c = cpu_seconds(p.pid)  # (None: the process has ended, the plant at its end)
            if c is not None:
                cpu[n] = 100.0 * c / wall
        time.sleep(1.5)  # the recorder drains
    finally:
        graph.stop()
    if code != 0 or not stats.exists():
        tail = ' | '.join(graph.log('plant_sim').strip().splitlines()[-2:])[:300]
        return f'no result: the plant did not finish ({code}, failed {graph.failed()}): {tail}'
    result = json.loads(stats.read_text())
    result['cpu_percent'] = cpu
    return result


def transports(tmp: Path, seconds: float, repeats: int) -> None:
    grouping = grouping_label(GROUPING['compose'], GROUPING['intra_process'])
    print(
        f'== realtime loop, {seconds:g} s at 1 kHz, SCHED_FIFO {RT}, CPU {CPUS}, recorder, '
        f'{grouping}'
    )
    for i in range(repeats):
        for label, across, transport in (
            ('one host, Fast DDS default (SHM + UDPv4)', False, None),
            ('one host, UDPv4', False, 'UDPv4'),
            ('across hosts, UDPv4', True, None),
            ('one host, shared memory only (SHM)', False, 'SHM'),
        ):
            name = f'tr{i}_{"across" if across else "one"}_{transport}'
            with TwoHosts() as hosts:
                spec, stats = realtime_spec(
                    tmp,
                    name,
                    seconds,
                    hosts if across or transport else None,
                    transport,
                    one_host=not across,
                )
                result = run_one(spec, stats, seconds)
            text = result if isinstance(result, str) else summary(result, tmp / f'{name}_bag')
            print(f'  {label}: {text}', flush=True)


class Fault:
    """Runs ``inject(hosts)`` in a thread once the plant runs (``run_graphs``'s on_running)."""

    def __init__(self, hosts: TwoHosts, inject: Any) -> None:
        self.hosts, self.inject = hosts, inject
        self.log: list[str] = []
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        self.inject(self.hosts, self.log)

    def stop(self) -> None:
        """Wait for the injection to end."""
        self.thread.join(timeout=30)


def congestion(hosts: TwoHosts, log: list[str]) -> None:
    time.sleep(4.0)
    # the loop sends ~1000 samples/s of ~100-200 B each way (plus DDS acknowledgements):
    # 200 kbit/s is well below it
    for h in ('a', 'b'):
        hosts.rate_limit(h, '200kbit', burst='4kb', latency='50ms')
    time.sleep(3.0)
    for h in ('a', 'b'):
        log.append(f'tbf on {h}: ' + ' '.join(hosts.qdisc_stats(h).split('\n')[1].split()))
        hosts.clear_qdisc(h)


def flapping(hosts: TwoHosts, log: list[str]) -> None:
    time.sleep(4.0)
    t_end = time.monotonic() + 5.0
    flips = 0
    while time.monotonic() < t_end:
        hosts.set_link(False)
        time.sleep(0.2)
        hosts.set_link(True)
        time.sleep(0.2)
        flips += 1
    log.append(f'{flips} down/up cycles of 200 ms + 200 ms')


def faults(tmp: Path) -> None:
    print('== link faults across hosts (realtime, 12 s, plant_sim on a, chain on b)')
    for label, inject in (
        ('tbf 200 kbit/s on both ends for 3 s (congestion)', congestion),
        ('link down/up every 200 ms for 5 s (flapping)', flapping),
    ):
        name = inject.__name__
        with TwoHosts() as hosts:
            spec, stats = realtime_spec(tmp, name, 12.0, hosts, None)
            fault: list[Fault] = []

            def start(
                hosts: TwoHosts = hosts, inject: Any = inject, fault: list[Fault] = fault
            ) -> Fault:
                fault.append(Fault(hosts, inject))
                return fault[0]

            (result,) = run_graphs([GraphRun(name, spec, stats)], on_running=start)
        bag = tmp / f'{name}_bag'
        trips = diag_trips(bag)
        n = result['samples_published']
        print(f'  {label}:')
        for line in fault[0].log if fault else []:
            print(f'    {line}')
        print(
            f'    held samples (no command before the next tick): {result["missing_commands"]} '
            f'of {n}; without any command: {n - result["commands_received"]}'
        )
        print(
            f'    valve got: {result["non_finite_commands"]} non-finite commands (bias sent '
            f'instead), applied range {result["applied_command_min"]:.3f} .. '
            f'{result["applied_command_max"]:.3f} V (valve range 0 .. 5 V)'
        )
        for node, causes in trips.items():
            shown = '; '.join(c[:90] for c in causes[:3])
            print(f'    {node} trips: {len(causes)}{": " + shown if causes else ""}')
        rec = {t.name: t.count for t in bags.list_topics(bag)}
        print(
            f'    recorder: {min(rec.get(t, 0) for t in ("/payload/accel", "/valve/command"))} '
            f'of {n} samples recorded (payload/accel, valve/command)'
        )


def link_down(tmp: Path, repeats: int) -> None:
    print('== link down 1 s (realtime, 10 s, plant_sim on a, chain + recorder on b)')
    for i in range(repeats):
        name = f'down{i}'
        marks: dict[str, int] = {}

        def cut(hosts: TwoHosts, log: list[str], marks: dict[str, int] = marks) -> None:
            time.sleep(3.0)
            marks['asked'] = time.monotonic_ns()
            hosts.set_link(False)  # (starting ip takes milliseconds: the link is down after)
            marks['down'] = time.monotonic_ns()
            time.sleep(1.0)
            hosts.set_link(True)
            marks['up'] = time.monotonic_ns()

        with TwoHosts() as hosts:
            spec, stats = realtime_spec(tmp, name, 10.0, hosts, None)
            started: list[Fault] = []

            def start(hosts: TwoHosts = hosts, started: list[Fault] = started) -> Fault:
                started.append(Fault(hosts, cut))
                return started[0]

            (result,) = run_graphs([GraphRun(name, spec, stats)], on_running=start)
        events = [e for e in result['command_timeout_history_ns'] if e[1] > marks['asked']]
        trips = diag_trips(tmp / f'{name}_bag')
        if not events:
            print(f'  run {i + 1}: the plant never timed out after the link went down')
            continue
        last, tripped, _ = events[0]
        # the timeout the link's return ends: the first to end after the link is up (a later
        # one, e.g. after a pause of the host, is not the recovery and is counted apart)
        ending = [e for e in events if e[2] and e[2] > marks['up']]
        back = ending[0][2] if ending else None
        back_s = f'{(back - marks["up"]) / 1e9:.2f} s' if back else 'never'
        later = ending[1:]
        longest = max(((e[2] - e[1]) / 1e6 for e in later), default=0.0)
        later_s = (
            f'{len(later)} later timeout(s), longest {longest:.1f} ms' if later else 'none later'
        )
        print(
            f'  run {i + 1}: link down (ip link set returned) -> valve at bias on the rig side '
            f'{(tripped - marks["down"]) / 1e6:.1f} ms; last command -> bias '
            f'{(tripped - last) / 1e6:.1f} ms; link up -> commands steady at the rig again '
            f'{back_s} ({later_s}); bias samples {result["bias_on_command_timeout"]}; timeouts '
            f'{result["command_timeouts"]} ({len(events)} after the cut); compensator trips '
            f'{len(trips["compensator"])}, TDC trips {len(trips["tdc"])}; applied '
            f'{result["applied_command_min"]:.3f} .. {result["applied_command_max"]:.3f} V, '
            f'{result["non_finite_commands"]} non-finite',
            flush=True,
        )


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--seconds', type=float, default=20.0, help='length of each transport run')
    p.add_argument('--repeats', type=int, default=1)
    p.add_argument('--only', choices=('transports', 'faults', 'down'))
    add_grouping_arguments(p)
    args = p.parse_args()
    GROUPING.update(compose=args.compose, intra_process=args.intra_process)
    reason = unavailable()
    if reason is not None:
        print(f'bench_hosts: two hosts: {reason}', file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix='bench_hosts_') as tmpdir:
        tmp = Path(tmpdir)
        if args.only in (None, 'transports'):
            transports(tmp, args.seconds, args.repeats)
        if args.only in (None, 'faults'):
            faults(tmp)
        if args.only in (None, 'down'):
            link_down(tmp, max(3, args.repeats))
    return 0


if __name__ == '__main__':
    sys.exit(main())
