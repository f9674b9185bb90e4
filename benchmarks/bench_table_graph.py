"""The four-mount table's node graph at 1 kHz, realtime: each process grouping measured.

For each ``--compose`` grouping (``none``: one process per node, ``per-mount``: one per mount,
``all``: the plant and every controller node in one process) the table's graph
(``pneutdc-launch --table``, :mod:`pneutdc_bringup.table_launch`) runs realtime for
``--seconds`` (60) with the recorder on, and this prints, per mount, the loop latency from the
plant publishing sample k to it receiving that mount's valve command (p50/p99/max), the
cycles whose command missed the next tick (the 1 ms deadline), commands lost, samples
recorded, and the CPU of every process over the run (100 % = one core) and of every other
process on the machine.

Targets (issue 13): with the recommended grouping and ``--rt-priority``, every mount's p99
< 1 ms, < 0.1 % of cycles missed, 0 samples lost over 60 s. Prints its figures; asserts
nothing.

Usage::

    .venv/bin/python benchmarks/bench_table_graph.py [--seconds 60] [--structure modal]
        [--compose none per-mount all] [--rt-priority 50 --cpus 1] [--intra-process]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import tempfile
import time

from _graphbench import CpuSampler, episodes_line, machine_busy_percent, wait_until_idle

from pneutdc_analysis import bags
from pneutdc_analysis.graphvalues import default_config_path
from pneutdc_analysis.trust import trip_records
from pneutdc_bringup.launcher import LaunchSpec
from pneutdc_bringup.table_launch import COMPOSE, STRUCTURES, TableGraph, TableSpec
from pneutdc_common import topics
from pneutdc_common.rigid import MOUNT_NAMES
from pneutdc_common.ros.domain import pick_domain_id

#: The realtime settings of the graph tests (tests/graph/graphutil.py): the staleness checks
#: tightened for SCHED_FIFO (a 5 ms silent demand is a dead node, not scheduling).
STALE = {'stale_samples': 5, 'stale_time': 0.005}


def run_grouping(
    tmp: Path,
    structure: str,
    compose: str,
    seconds: float,
    rt_priority: int,
    cpus: str | None,
    intra_process: bool = False,
) -> dict:
    """One realtime run; the plant's stats, the CPU per process, the recorded counts."""
    name = f'{structure}_{compose}{"_intra" if intra_process else ""}'
    stats = tmp / f'{name}_stats.json'
    user = {'actuator_compensator': dict(STALE)}
    if structure == 'per_mount':
        user['state_estimator'] = dict(STALE)
    else:
        user['table_controller'] = dict(STALE)
    spec = TableSpec(
        structure=structure,
        compose=compose,
        clock_mode='realtime',
        duration=seconds,
        launch=LaunchSpec(
            nodes=(),
            params_file=default_config_path(),
            domain_id=pick_domain_id(),
            log_dir=tmp / f'{name}_logs',
            rt_priority=rt_priority,
            cpus=cpus,
        ),
        bag=tmp / f'{name}_bag',
        stats_file=stats,
        user=user,
        intra_process=intra_process,
    )
    graph = TableGraph(spec)
    sampler = CpuSampler()
    plant_exit = None
    try:
        graph.start()
        for n, p in graph.procs.items():
            sampler.add(n, p.pid)
        plant = graph.procs[graph.plant_process]
        t_run = t_end = None
        give_up = time.monotonic() + 2.0 * seconds + 60.0
        unfinished = False
        while plant.poll() is None and t_end is None:
            sampler.sample()
            if graph.failed():
                raise RuntimeError(f'{name}: {graph.failed()}')
            if time.monotonic() > give_up:  # a starved plant: its last diagnostics are the figures
                unfinished = True
                break
            log = graph.log(graph.plant_process)
            if t_run is None and ' run, ' in log:
                t_run = time.monotonic()
            if 'finished: ' in log:
                t_end = time.monotonic()
            time.sleep(0.25)
        plant_exit = t_end or time.monotonic()
        if not unfinished:
            graph.wait_for(graph.plant_process, timeout=30.0)
        if graph.manager is not None:
            graph.manager.bring_down()
        time.sleep(2.0)  # the recorder drains
    finally:
        sampler.sample()
        graph.stop()
    if unfinished or not stats.exists():
        result = last_plant_diagnostics(tmp / f'{name}_bag')
        result['unfinished'] = True
        result['wall_time_s'] = (plant_exit or 0.0) - (t_run or plant_exit or 0.0)
    else:
        result = json.loads(stats.read_text())
    # the CPU over the plant's run: from its start to its last sample (seen in its log)
    t1 = plant_exit or time.monotonic()
    t0 = t1 - float(result.get('wall_time_s') or 0.0)
    result['cpu_percent_run'] = {n: sampler.percent(n, t0, t1) for n in graph.procs}
    result['others_cpu_percent'] = sampler.others_percent(t0, t1)
    result['recorded'] = {t.name: t.count for t in bags.list_topics(tmp / f'{name}_bag')}
    # a tripped controller leaves the valves at bias: a cheaper loop, not the active one
    result['trips'] = trip_records(tmp / f'{name}_bag') or []
    return result


def last_plant_diagnostics(bag: Path) -> dict:
    """The plant's last /diagnostics in ``bag`` as the stats file's layout (a run cut short)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    last: dict[str, str] = {}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = [c for c in reader.connections if c.topic == '/diagnostics']
        for conn, _, raw in reader.messages(connections=conns):
            for st in reader.deserialize(raw, conn.msgtype).status:
                if st.name.endswith('plant'):
                    last = {kv.key: kv.value for kv in st.values}
    n = int(last.get('samples_published', 0))
    mounts = {}
    for m in MOUNT_NAMES:
        p99 = last.get(f'{m} p99_ms')
        mounts[m] = {
            'commands_received': int(last.get(f'{m} commands_received', 0)),
            'missing_commands': int(last.get(f'{m} missing_commands', 0)),
            'late_commands': 0,
            'latency_ms': {
                'p50_ms': float(last.get('p50_ms', 'nan')),
                'p99_ms': float(p99) if p99 not in (None, 'None') else float('nan'),
                'max_ms': float(last.get('max_ms', 'nan')),
            },
        }
    return {'samples_published': n, 'mounts': mounts}


def report(structure: str, compose: str, r: dict, seconds: float) -> None:
    """Print one grouping's figures."""
    n = r['samples_published']
    cut = ''
    if r.get('unfinished'):
        cut = ' (cut short: the plant fell behind; its last diagnostics, p50 of the worst mount)'
    print(f'{structure}, --compose {compose}: {n} samples in {r["wall_time_s"]:.1f} s{cut}')
    for i, mount in enumerate(MOUNT_NAMES):
        m = r['mounts'][mount]
        lat = m['latency_ms']
        lost = n - m['commands_received']
        rec = r['recorded']
        recorded = min(
            rec.get('/' + topics.mount_topic(i, t), 0)
            for t in (topics.PAYLOAD_ACCEL, topics.VALVE_COMMAND)
        )
        print(
            f'  {mount}: latency p50 {lat["p50_ms"]:.3f} ms, p99 {lat["p99_ms"]:.3f} ms, '
            f'max {lat["max_ms"]:.1f} ms; missed {m["missing_commands"]} of {n} cycles '
            f'({100.0 * m["missing_commands"] / max(n, 1):.3f} %), late {m["late_commands"]}; '
            f'lost {lost}; recorded {recorded} of {n}'
        )
    tl = r.get('tick_lateness_ms', {})
    late = r.get('late_ticks', 0)
    print(
        f'  plant tick lateness p99 {tl.get("p99_ms", 0):.3f} ms, max {tl.get("max_ms", 0):.1f} '
        f'ms; ticks > 1 ms late: {late} of {n} ({100.0 * late / max(n, 1):.3f} %: samples taken '
        'more than a period after their time, a deadline missed even when every command came '
        'before the next tick)'
    )
    print(episodes_line(r))
    trips = r.get('trips') or []
    print(
        '  trips: '
        + (
            '; '.join(f'{t["node"]} at {t["time"]:.1f} s: {t["cause"]}' for t in trips[:3])
            if trips
            else 'none (the controllers active throughout)'
        )
    )
    cpu = r['cpu_percent_run']
    print(
        '  CPU per process: '
        + ', '.join(f'{k} {v:.0f} %' for k, v in cpu.items())
        + f'; total {sum(cpu.values()):.0f} %; other processes {r["others_cpu_percent"]:.0f} %'
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--seconds', type=float, default=60.0)
    p.add_argument('--structure', choices=tuple(STRUCTURES), default='modal')
    p.add_argument('--compose', nargs='+', choices=COMPOSE, default=list(COMPOSE))
    p.add_argument('--rt-priority', type=int, default=0, help='SCHED_FIFO priority (0: normal)')
    p.add_argument('--cpus', default=None, help="CPU list of the loop processes, e.g. '1'")
    p.add_argument(
        '--wait-idle',
        type=float,
        default=120.0,
        help='wait up to this long [s] for the machine to be quiet before each run (0: no wait)',
    )
    p.add_argument('--idle-below', type=float, default=30.0, help='quiet: below this CPU %%')
    p.add_argument(
        '--intra-process',
        action='store_true',
        help='messages between the nodes of a process in-process (pneutdc-launch '
        "--intra-process; the recorder in the plant's process)",
    )
    args = p.parse_args()
    structure = STRUCTURES[args.structure]
    rt = f', SCHED_FIFO {args.rt_priority}' if args.rt_priority else ''
    pinned = f', pinned to CPU {args.cpus}' if args.cpus else ''
    intra = ', in-process delivery' if args.intra_process else ''
    print(
        f'four-mount table, realtime {args.seconds:g} s at 1 kHz, recorder on{rt}{pinned}{intra}'
    )
    with tempfile.TemporaryDirectory() as tmpdir:
        for compose in args.compose:
            if args.wait_idle > 0:
                busy = wait_until_idle(args.wait_idle, below=args.idle_below)
            else:
                busy = machine_busy_percent()
            print(f'(machine busy before the run: {busy:.0f} % of one core)')
            r = run_grouping(
                Path(tmpdir),
                structure,
                compose,
                args.seconds,
                args.rt_priority,
                args.cpus,
                args.intra_process,
            )
            report(args.structure, compose, r, args.seconds)


if __name__ == '__main__':
    main()
