"""Node graph at 1 kHz: realtime latency and deadlines, lockstep real-time factor.

1. **Realtime**, 60 s (``--realtime-seconds``), the full graph as separate processes with the
   recorder: loop latency from the plant publishing sample k to it receiving the valve
   command for sample k (p50/p99/max), cycles whose command missed the next tick (the 1 ms
   deadline), messages lost (samples published minus commands received; recorded messages
   per topic), the command latency the loop really had (the plant replayed from the bag:
   :mod:`pneutdc_analysis.replay`), the plant's tick lateness, and the CPU of every node.
2. **Lockstep**, 20 simulated seconds, separate processes, with and without the recorder:
   real-time factor (simulated seconds per wall second).
3. **Lockstep, single process** (every node on one executor): real-time factor.

Targets (issue "ROS 2 node graph"): realtime p99 < 1 ms, < 0.1 % missed, none lost;
lockstep >= 2x real time over separate processes. Prints its figures; asserts nothing.
Usage: ``.venv/bin/python benchmarks/bench_graph.py [--realtime-seconds 60]``
``[--rt-priority 50 --cpus 1]``
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile

from _graphbench import (
    GRAPH,
    GraphRun,
    add_grouping_arguments,
    episodes_line,
    grouping_label,
    run_graphs,
)

from pneutdc_analysis import bags
from pneutdc_analysis.graphvalues import default_config_path, graph_values
from pneutdc_analysis.replay import bag_replay_errors, best_lag
from pneutdc_bringup.launcher import LaunchSpec, experiment_overrides
from pneutdc_common.ros.domain import pick_domain_id


def run_graph(
    tmp: Path,
    name: str,
    plant: dict,
    record: bool,
    rt_priority: int = 0,
    cpus: str | None = None,
    compose: str = 'none',
    intra_process: bool = False,
) -> dict:
    nodes = GRAPH + (['recorder'] if record else [])
    stats = tmp / f'{name}_stats.json'
    overrides = experiment_overrides(
        str(plant.pop('clock_mode')),
        plant.pop('duration'),
        bag=tmp / f'{name}_bag' if record else None,
        stats_file=stats,
    )
    spec = LaunchSpec(
        nodes=nodes,
        params_file=default_config_path(),
        overrides=overrides,
        domain_id=pick_domain_id(),
        log_dir=tmp / f'{name}_logs',
        rt_priority=rt_priority,
        cpus=cpus,
        compose=compose,
        intra_process=intra_process,
    )
    (result,) = run_graphs([GraphRun(name, spec, stats)])
    if record:
        result['recorded'] = {t.name: t.count for t in bags.list_topics(tmp / f'{name}_bag')}
    if record and overrides['plant_sim']['clock_mode'] == 'realtime':  # (lockstep: 1 by design)
        values = graph_values(default_config_path(), {'plant_sim': overrides['plant_sim']})
        result['replay'] = bag_replay_errors(tmp / f'{name}_bag', values['plant_sim'])
    return result


def single_process(tmp: Path, seconds: float) -> float:
    domain = pick_domain_id()
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    stats = tmp / 'single_stats.json'
    cmd = [
        sys.executable,
        '-m',
        'pneutdc_bringup.launcher',
        '--single-process',
        '--duration',
        str(seconds),
        '--domain-id',
        str(domain),
        '--set',
        f'plant_sim.stats_file={stats}',
        '--set',
        'plant_sim.start_delay=2.0',
    ]
    subprocess.run(cmd, env=env, check=True, capture_output=True, timeout=600)
    return json.loads(stats.read_text())['real_time_factor']


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--realtime-seconds', type=float, default=60.0)
    p.add_argument('--lockstep-seconds', type=float, default=20.0)
    p.add_argument(
        '--rt-priority',
        type=int,
        default=0,
        help='SCHED_FIFO priority of the control-loop processes (0: normal)',
    )
    p.add_argument(
        '--cpus',
        default=None,
        help="CPU list for the control-loop processes (taskset), e.g. '1'; recorder unpinned",
    )
    add_grouping_arguments(p)  # (of the realtime run)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        rt = run_graph(
            tmp,
            'realtime',
            {'clock_mode': 'realtime', 'duration': args.realtime_seconds},
            True,
            args.rt_priority,
            args.cpus,
            args.compose,
            args.intra_process,
        )
        n = rt['samples_published']
        lat = rt['latency_ms']
        lost = n - rt['commands_received']
        rec = rt['recorded']
        print(
            f'realtime {args.realtime_seconds:g} s at 1 kHz, '
            + grouping_label(args.compose, args.intra_process)
            + ', recorder'
            + f'{f", SCHED_FIFO {args.rt_priority}" if args.rt_priority else ""}'
            + f'{f", pinned to CPU {args.cpus}" if args.cpus else ""}:'
        )
        print(
            f'  loop latency (sample published -> command received): p50 {lat["p50_ms"]:.3f} ms, '
            f'p99 {lat["p99_ms"]:.3f} ms, max {lat["max_ms"]:.3f} ms  (target p99 < 1 ms)'
        )
        print(
            f'  missed 1 ms deadline: {rt["missing_commands"]} of {n} cycles '
            f'({100.0 * rt["missing_commands"] / n:.3f} %, target < 0.1 %); '
            f'late commands {rt["late_commands"]}'
        )
        recorded = min(rec.get(t, 0) for t in ('/payload/accel', '/valve/command'))
        print(f'  messages lost: {lost} commands; recorded {recorded} of {n} per loop topic')
        err = rt['replay']
        lag = best_lag(err)
        print(
            f'  command latency the loop had (the plant replayed from the bag, design.md F10): '
            f'{lag + 1} sample(s), rms {err[lag]:.3f} Pa; '
            + ', '.join(f'{k + 1}: {v:.3f} Pa' for k, v in err.items() if k != lag)
        )
        tl = rt.get('tick_lateness_ms', {})
        late = rt.get('late_ticks', 0)
        print(
            f'  plant tick lateness: p50 {tl.get("p50_ms", 0):.3f} ms, '
            f'p99 {tl.get("p99_ms", 0):.3f} ms, max {tl.get("max_ms", 0):.3f} ms; '
            f'{late} ticks ({100.0 * late / n:.2f} %) began > 1 ms late (the loop was held '
            f'off, then caught up in a burst)'
        )
        print(episodes_line(rt))
        print(f'  the plant kept {rt["real_time_factor"]:.3f}x real time (1: the wall clock)')
        print(
            '  CPU per node: ' + ', '.join(f'{k} {v:.0f} %' for k, v in rt['cpu_percent'].items())
        )
        for record in (False, True):
            ls = run_graph(
                tmp,
                f'lockstep_{record}',
                {'clock_mode': 'lockstep', 'duration': args.lockstep_seconds},
                record,
            )
            label = 'with recorder' if record else 'no recorder'
            print(
                f'lockstep, separate processes, {label}: {ls["real_time_factor"]:.2f}x real time '
                f'(target >= 2x); CPU '
                + ', '.join(f'{k} {v:.0f} %' for k, v in ls['cpu_percent'].items())
            )
        rtf = single_process(tmp, args.lockstep_seconds)
        print(f'lockstep, single process, one executor: {rtf:.2f}x real time')


if __name__ == '__main__':
    main()
