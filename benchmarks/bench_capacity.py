"""Isolator capacity: how many namespaced copies of the realtime graph one machine holds at 1 kHz.

1. **Machine baseline**: a busy loop pinned to every CPU at once (``--baseline-seconds``,
   default 5 s) counts the pauses > 1 ms that the machine itself imposes: pauses per second,
   the longest, the share of the time, split into what the host took (the vCPU paused) and
   what other processes took, and the pauses seen on every CPU at once.
2. **Copies**: 1, 2, 3 (``--copies``) copies of the realtime graph, each under its own
   namespace (``iso1``, ``iso2``, ...) with its own plant at 1 kHz, all in ONE DDS domain as
   on a real multi-isolator machine, 30 s each (``--seconds``); no recorder unless
   ``--record`` (one per copy). Per copy: loop latency (plant publishes a sample -> it
   receives the valve command) p50/p99/max, cycles whose command missed the 1 ms deadline,
   samples lost (the plant publishes a known number; each estimator's own count, read from
   a recorder of /diagnostics only), the CPU of every process (``/proc/<pid>/stat``, over
   the plant's run), the ERRORs the nodes logged (safety trips), and whether the targets
   are met.
3. ``--stress``: the same with :mod:`pneutdc_bringup.stress` spinning on every core during
   the run (``--stress-duty``), for comparison.

Targets (issue "Reliability", item 7): loop latency p99 < 1 ms, < 0.1 % of cycles missing
their deadline, no messages lost. Prints its figures and a final line
``isolators within targets on this machine: N (limit: ...)``; asserts nothing. The machine
should be otherwise idle (``--wait-idle S`` waits for that before each step; "rest of the
machine" in each heading is the CPU everything else used during the run).
Usage: ``.venv/bin/python benchmarks/bench_capacity.py [--seconds 30] [--copies 1 2 3]
[--record] [--stress] [--stress-duty 1.0] [--rt-priority 0] [--cpus LIST|spread]
[--set NODE.PARAM=VALUE]
[--wait-idle S] [--keep DIR]``
"""

from __future__ import annotations

import argparse
import ast
import math
import os
from pathlib import Path
import re
import tempfile

from _graphbench import GRAPH, GraphRun, machine_baseline, run_graphs, wait_until_idle

from pneutdc_analysis import bags
from pneutdc_analysis.graphvalues import default_config_path
from pneutdc_bringup.launcher import (
    GraphProcess,
    LaunchSpec,
    experiment_overrides,
    parse_overrides,
)
from pneutdc_bringup.stress import start_load
from pneutdc_common.ros.domain import pick_domain_id

P99_TARGET_MS = 1.0
MISSED_TARGET_PERCENT = 0.1
SHORT = {
    'plant_sim': 'plant',
    'state_estimator': 'estimator',
    'tdc_controller': 'tdc',
    'actuator_compensator': 'compensator',
    'recorder': 'recorder',
}


_LOG_LINE = re.compile(r'^\[(\w+)\] \[(\d+\.\d+)\] \[[^\]]*\]: (.*)$')


def errors_during_run(graph) -> dict[str, tuple[int, str]]:
    """``{node: (count, first message)}`` of the ERROR lines logged before the plant finished."""
    t_end = math.inf
    for line in graph.log('plant_sim').splitlines():
        m = _LOG_LINE.match(line)
        if m and m.group(3).startswith('finished:'):
            t_end = float(m.group(2))
    out = {}
    for node in graph.procs:
        lines = [_LOG_LINE.match(x) for x in graph.log(node).splitlines()]
        errors = [
            m.group(3)
            for m in lines
            if m and m.group(1) in ('ERROR', 'FATAL') and float(m.group(2)) <= t_end
        ]
        if errors:
            out[node] = (len(errors), errors[0])
    return out


def diagnostics_recorder(where: Path, domain: int) -> tuple[GraphProcess, Path]:
    """Start one recorder of /diagnostics only (1 Hz per node: no load) in ``domain``."""
    spec = LaunchSpec(
        nodes=['recorder'],
        params_file=default_config_path(),
        overrides={'recorder': {'path': str(where / 'bag'), 'topics': '/diagnostics'}},
        domain_id=domain,
        namespace='bench',
        log_dir=where / 'logs',
    )
    graph = GraphProcess(spec)
    graph.start()
    return graph, where / 'bag'


def estimator_reports(bag: Path) -> dict[str, dict]:
    """``{namespace: values}``: the last report of every state estimator in a /diagnostics bag."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out: dict[str, dict] = {}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = [c for c in reader.connections if c.topic == '/diagnostics']
        for conn, _, raw in reader.messages(connections=conns):
            for st in reader.deserialize(raw, conn.msgtype).status:
                node = st.name.split(':')[0].strip('/').split('/')
                if node[-1] != 'state_estimator':
                    continue
                values = {}
                for kv in st.values:
                    try:
                        values[kv.key] = ast.literal_eval(kv.value)
                    except (ValueError, SyntaxError):
                        values[kv.key] = kv.value
                ns = '/'.join(node[:-1])
                if values.get('delivered', -1) >= out.get(ns, {}).get('delivered', -1):
                    out[ns] = values
    return out


def samples_lost(report: dict | None, n: int) -> int | None:
    """Sample messages (n per topic) that the estimator never received, from its last report.

    Every sample it delivered without filling had both messages except for the channels it
    held; rejected and undecodable messages were received too.
    """
    if not report or 'delivered' not in report:
        return None
    real = int(report['delivered']) - int(report.get('filled_samples', 0))
    received = 2 * real - int(report.get('held_channels', 0))
    received += int(report.get('rejected', 0)) + int(report.get('bad_messages', 0))
    return max(0, 2 * n - received)


def copies_run(
    tmp: Path,
    copies: int,
    seconds: float,
    record: bool,
    stress_duty: float | None,
    extra: dict | None = None,
    rt_priority: int = 0,
    cpus: str | None = None,
) -> list[dict]:
    """Run ``copies`` namespaced graphs in one domain; return each plant's figures.

    ``cpus``: a taskset CPU list for every copy's loop nodes, or ``'spread'``: copy i on
    CPU (i - 1) mod N, one copy per CPU.
    """
    online = sorted(os.sched_getaffinity(0))
    domain = pick_domain_id()
    nodes = GRAPH + (['recorder'] if record else [])
    tag = f'{copies}{"_stress" if stress_duty is not None else ""}{"_rec" if record else ""}'
    runs = []
    for i in range(1, copies + 1):
        ns = f'iso{i}'
        where = tmp / f'{tag}_{ns}'
        overrides = experiment_overrides(
            'realtime',
            seconds,
            bag=where / 'bag' if record else None,
            stats_file=where / 'stats.json',
            extra=extra,
        )
        spec = LaunchSpec(
            nodes=nodes,
            params_file=default_config_path(),
            overrides=overrides,
            domain_id=domain,
            namespace=ns,
            log_dir=where / 'logs',
            rt_priority=rt_priority,
            cpus=str(online[(i - 1) % len(online)]) if cpus == 'spread' else cpus,
        )
        runs.append(GraphRun(ns, spec, where / 'stats.json'))

    def load():  # the plants have started: load every core for the run
        return start_load(seconds + 2.0, duty=stress_duty)

    diag, diag_bag = diagnostics_recorder(tmp / f'{tag}_diagnostics', domain)
    try:
        # drain: the estimators process what is queued and send their last 1 Hz report
        results = run_graphs(runs, drain=2.5, on_running=load if stress_duty is not None else None)
    finally:
        diag.stop()
    try:
        reports = estimator_reports(diag_bag)
    except Exception as exc:  # a figure is missing, the run is not lost
        print(f'  (no estimator diagnostics: {exc})')
        reports = {}
    for run, result in zip(runs, results, strict=True):
        result['namespace'] = run.name
        result['errors'] = errors_during_run(run.graph)
        result['samples_lost'] = samples_lost(reports.get(run.name), result['samples_published'])
        if record:
            bag = run.spec.overrides['recorder']['path']
            result['recorded'] = {t.name: t.count for t in bags.list_topics(bag)}
    return results


def figures(result: dict) -> dict:
    """The target figures of one copy."""
    n = result['samples_published']
    lat = result['latency_ms']
    # Messages lost are counted where the number sent is known exactly: the plant publishes
    # n samples per topic, and the estimator counts what it receives. (The valve commands
    # cannot be counted so: the compensator may send none for a sample, or extra ones.)
    lost = result.get('samples_lost')
    missed = 100.0 * result['missing_commands'] / n if n else math.nan
    fails = []
    if not lat.get('p99_ms', math.inf) < P99_TARGET_MS:
        fails.append('p99')
    if not missed < MISSED_TARGET_PERCENT:
        fails.append('missed')
    if lost:
        fails.append('lost')
    elif lost is None:
        fails.append('loss unknown')
    rec = result.get('recorded')
    recorder_lost = skipped = None
    if rec is not None:  # the plant published n of each sample topic; the recorder drains
        ns = result['namespace']
        topics = ('payload/accel', 'chamber/pressure', 'base/accel')
        recorder_lost = sum(max(0, n - rec.get(f'/{ns}/{t}', 0)) for t in topics)
        skipped = max(0, n - rec.get(f'/{ns}/valve/command', 0))
        if recorder_lost:
            fails.append('recorder lost samples')
    return {
        'n': n,
        'lat': lat,
        'lost': lost,
        'recorder_lost': recorder_lost,
        'skipped': skipped,
        'missed': missed,
        'late': result['late_commands'],
        'tick': result.get('tick_lateness_ms', {}),
        'cpu': result['cpu_percent_run'],
        'errors': result.get('errors', {}),
        'fails': fails,
    }


def print_run(label: str, results: list[dict]) -> list[dict]:
    """Print one run's figures per copy; return them."""
    others = max(r['others_cpu_percent'] for r in results)
    stress = max(r['extra_cpu_percent'] for r in results)
    head = f'{label}  (rest of the machine: {others:.0f} % CPU'
    head += f'; stress load: {stress:.0f} % CPU)' if stress else ')'
    print(head)
    out = []
    for r in results:
        f = figures(r)
        lat, tick = f['lat'], f['tick']
        cpu = ', '.join(f'{SHORT.get(k, k)} {v:.0f}' for k, v in f['cpu'].items())
        verdict = 'targets met' if not f['fails'] else 'NOT met: ' + ', '.join(f['fails'])
        rec = ''
        if f['recorder_lost'] is not None:
            rec = (
                f'; recorder lost {f["recorder_lost"]} samples; compensator published no '
                f'command for {f["skipped"]}'
            )
        print(
            f'  {r["namespace"]}: latency p50 {lat.get("p50_ms", math.nan):.3f} / '
            f'p99 {lat.get("p99_ms", math.nan):.3f} / max {lat.get("max_ms", math.nan):.1f} ms; '
            f'missed deadline {f["missed"]:.2f} % ({r["missing_commands"]} of {f["n"]}), '
            f'late {f["late"]}; tick lateness p99 {tick.get("p99_ms", math.nan):.2f} ms, '
            f'{100.0 * r.get("late_ticks", 0) / f["n"]:.1f} % of ticks > 1 ms late'
        )
        lost = '?' if f['lost'] is None else f['lost']
        print(
            f'        samples lost (plant -> estimator) {lost}; valve commands received by the '
            f'plant {r["commands_received"]} for {f["n"]} samples{rec}'
        )
        print(
            f'        CPU % (100 = one core): {cpu}; copy total '
            f'{sum(f["cpu"].values()):.0f} %  -> {verdict}'
        )
        for node, (count, first) in f['errors'].items():
            print(f'        {SHORT.get(node, node)} logged {count} ERROR(s), first: {first[:110]}')
        out.append(f)
    return out


def print_baseline(base: dict) -> None:
    print(
        f'machine baseline: busy loop pinned to each CPU at once, {base["seconds"]:g} s, '
        f'pauses > {base["threshold_ms"]:g} ms:'
    )
    for cpu, b in base['per_cpu'].items():
        print(
            f'  cpu{cpu}: {b["pauses_per_s"]:.1f} pauses per s, longest {b["longest_ms"]:.1f} ms, '
            f'{b["lost_percent"]:.1f} % of the time paused: {b["host_percent"]:.1f} % by the '
            f'host, {b["others_percent"]:.1f} % given to other processes'
        )
    a = base['all_cpus']
    print(
        f'  every CPU paused at once: {a["pauses_per_s"]:.1f} per s, '
        f'longest {a["longest_ms"]:.1f} ms, {a["lost_percent"]:.1f} % of the time'
    )
    others = max(b['others_percent'] for b in base['per_cpu'].values())
    if others > 2.0:
        print(
            f'  (other processes took up to {others:.0f} % of a CPU: the machine was not idle, '
            f'and a host pause during their turn is not seen, so the host share is a low bound)'
        )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--seconds', type=float, default=30.0, help='realtime run per step [s]')
    p.add_argument('--copies', type=int, nargs='+', default=[1, 2, 3])
    p.add_argument('--record', action='store_true', help='one recorder per copy')
    p.add_argument('--stress', action='store_true', help='repeat every step under CPU load')
    p.add_argument('--stress-duty', type=float, default=1.0)
    p.add_argument('--baseline-seconds', type=float, default=5.0)
    p.add_argument(
        '--rt-priority',
        type=int,
        default=0,
        help='SCHED_FIFO priority of the control-loop processes (0: normal scheduling)',
    )
    p.add_argument(
        '--cpus',
        default=None,
        help="taskset CPU list of every copy's loop nodes, or 'spread': one copy per CPU",
    )
    p.add_argument(
        '--wait-idle',
        type=float,
        default=0.0,
        metavar='S',
        help='before each step wait up to S s for the machine to be idle (< 10 %% CPU)',
    )
    p.add_argument('--keep', type=Path, help='keep the logs and stats of every run here')
    p.add_argument(
        '--set',
        action='append',
        default=[],
        metavar='NODE.PARAM=VALUE',
        help='parameter override for every copy (repeatable)',
    )
    args = p.parse_args()
    extra = parse_overrides(args.set)

    def idle() -> None:
        if args.wait_idle > 0:
            busy = wait_until_idle(args.wait_idle)
            if busy >= 10.0:
                print(f'(the machine is not idle: {busy:.0f} % CPU in use before this step)')

    idle()
    base = machine_baseline(args.baseline_seconds)
    print_baseline(base)
    rec = ' + recorder' if args.record else ''
    summary: dict[int, list[dict]] = {}
    stressed: dict[int, list[dict]] = {}
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = args.keep or Path(tmpdir)
        steps = [(k, None) for k in args.copies]
        if args.stress:
            steps += [(k, args.stress_duty) for k in args.copies]
        for k, duty in steps:
            label = f'{k} isolator(s), realtime {args.seconds:g} s at 1 kHz, one domain{rec}'
            if duty is not None:
                label += f', under stress (every core, duty {duty:g})'
            idle()
            try:
                results = copies_run(
                    tmp, k, args.seconds, args.record, duty, extra, args.rt_priority, args.cpus
                )
            except RuntimeError as exc:
                print(f'{label}: run failed: {exc}')
                continue
            (summary if duty is None else stressed)[k] = print_run(label + ':', results)
    if not summary:
        print('isolators within targets on this machine: 0 (limit: no run completed)')
        return
    # -- the figure ----------------------------------------------------------------------
    within = [k for k, fs in summary.items() if all(not f['fails'] for f in fs)]
    n_ok = max((k for k in within if all(j in within for j in summary if j <= k)), default=0)
    one = summary.get(min(summary))
    copy_cpu = sum(one[0]['cpu'].values()) if one else math.nan
    cores = os.cpu_count() or 1
    cpu_bound = math.floor(100.0 * cores / copy_cpu) if copy_cpu > 0 else 0
    host = base['all_cpus']
    # Copies that keep pace: median latency under 1 ms, nothing lost, and no more missed
    # deadlines than twice what one copy alone shows (the machine's own floor) + 0.1 %.
    floor = max(f['missed'] for f in one) if one else 0.0
    pace = [
        k
        for k, fs in summary.items()
        if all(
            f['lat'].get('p50_ms', math.inf) < 1.0
            and not f['lost']
            and f['missed'] <= 2.0 * floor + MISSED_TARGET_PERCENT
            for f in fs
        )
    ]
    n_pace = max((k for k in pace if all(j in pace for j in summary if j <= k)), default=0)
    if n_ok == 0 and base['host_percent'] > MISSED_TARGET_PERCENT:
        why = (
            f'the host pauses the vCPUs {base["host_percent"]:.1f} % of the time (every CPU at '
            f'once {host["pauses_per_s"]:.1f} times per second, up to {host["longest_ms"]:.0f} '
            f'ms); with this scheduling the loop misses the deadlines around every pause'
            + (
                ''
                if args.rt_priority
                else '; SCHED_FIFO lets the chain catch up with the plant after one: try '
                '--rt-priority 50 --cpus spread'
            )
        )
    elif n_ok == 0:
        why = 'one copy already fails on ' + ', '.join(
            sorted({x for f in one for x in f['fails']})
        )
    elif n_ok == max(summary):
        why = f'not reached: every run up to {n_ok} copies met the targets'
    else:
        failed = summary[min(k for k in summary if k > n_ok)]
        why = f'{n_ok + 1} copies fail on ' + ', '.join(
            sorted({x for f in failed for x in f['fails']})
        )
    if any(f['errors'] for fs in (*summary.values(), *stressed.values()) for f in fs):
        print(
            "note: the ERRORs are the nodes' safety checks reacting to late or stale inputs; "
            'a compensator in its safe state holds the valve at bias, so that copy no longer '
            'isolated actively from then on'
        )
    print(
        f'CPU: one copy uses {copy_cpu:.0f} % of {100 * cores} % ({cores} cores), so CPU alone '
        f'would hold about {cpu_bound}; copies that keep pace (p50 < 1 ms, none lost, missed '
        f'<= 2x one copy + 0.1 %): {n_pace}'
    )
    if stressed:
        worst = max(f['missed'] for fs in stressed.values() for f in fs)
        lost = sum(f['lost'] or 0 for fs in stressed.values() for f in fs)
        print(f'under stress: worst missed deadline {worst:.2f} %, samples lost {lost}')
    print(f'isolators within targets on this machine: {n_ok} (limit: {why})')


if __name__ == '__main__':
    main()
