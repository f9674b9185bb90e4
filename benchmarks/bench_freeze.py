"""A stopped process can stall the others' publishing: Fast DDS's shared-memory port lock.

Runs the realtime graph (separate processes, SCHED_FIFO, the chain one level above the
plant, all on one CPU, as the fault tests run it) and stops one node (SIGSTOP, ``--node``,
the TDC by default) ``--freezes`` times for ``--ms`` ms each, ``--gap`` s apart. For each
stop it reads the CPU time of every other loop node from ``/proc``: a node that used no CPU
at all over the stop was blocked, or idle because its input was (each uses 15-25 % of a
CPU when it runs). It prints how many stops idled each node, what the plant's valve got
(its own command timeout sends the valve to the bias when commands stop), and, when
``py-spy`` is on the PATH, where the main thread of the first such node was
(``py-spy dump --native``).

Finding F8 of docs/design.md: the nodes write the same shared-memory ports (e.g. the TDC and
the plant both write the compensator's and the recorder's); a port's ring is guarded by an
interprocess mutex; a process stopped while it holds one blocks the others' next ``publish``
until it runs again. ``--transport UDPv4`` runs the same with Fast DDS's UDP transport only;
rmw_fastrtps honours a transport choice only with ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``
(with ``LOCALHOST`` it sets shared memory + UDPv4 itself), so that run discovers on the
subnet, in a domain of its own.

Usage: ``.venv/bin/python benchmarks/bench_freeze.py [--node tdc_controller] [--freezes 150]
[--ms 250] [--gap 0.4] [--transport UDPv4]``. Figures only.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import shutil
import signal
import subprocess
import tempfile
import time

from pneutdc_analysis.graphvalues import default_config_path
from pneutdc_bringup.launcher import GraphProcess, LaunchSpec, experiment_overrides
from pneutdc_common.ros.domain import pick_domain_id

GRAPH = ['plant_sim', 'state_estimator', 'tdc_controller', 'actuator_compensator', 'recorder']


def process_ticks(pid: int) -> int:
    """User + system clock ticks of every thread of a process."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return int(fields[11]) + int(fields[12])


def start_graph(tmp: Path, seconds: float, transport: str | None) -> GraphProcess:
    """The realtime graph as the fault tests run it, started; returns once the plant runs.

    ``transport`` (e.g. ``'UDPv4'``) needs ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``: it is
    set in this process's environment (inherited by the nodes), in a domain of its own.
    """
    if transport:
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SUBNET'
    spec = LaunchSpec(
        nodes=GRAPH,
        params_file=default_config_path(),
        overrides=experiment_overrides(
            'realtime', seconds, bag=tmp / 'bag', stats_file=tmp / 'stats.json'
        ),
        domain_id=pick_domain_id(),
        log_dir=tmp / 'logs',
        rt_priority=50,
        cpus='1',
        transport=transport,
    )
    graph = GraphProcess(spec)
    try:
        graph.start()
    except BaseException:
        graph.stop()  # no process of a graph that did not come up is left running
        raise
    t_end = time.monotonic() + 60
    log = tmp / 'logs' / 'plant_sim.log'
    while 'realtime run' not in (log.read_text() if log.exists() else ''):
        if time.monotonic() > t_end or graph.failed():
            graph.stop()
            raise SystemExit(f'the plant never started: {graph.failed()}')
        time.sleep(0.1)
    return graph


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n', 1)[0])
    ap.add_argument('--node', default='tdc_controller', choices=GRAPH)
    ap.add_argument('--freezes', type=int, default=150)
    ap.add_argument('--ms', type=float, default=250.0)
    ap.add_argument('--gap', type=float, default=0.4)
    ap.add_argument('--transport', default=None, help='e.g. UDPv4 (default: Fast DDS default)')
    args = ap.parse_args()
    seconds = args.freezes * (args.ms / 1e3 + args.gap) + 10.0
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        graph = start_graph(tmp, seconds, args.transport)
        stalls: dict[str, list[int]] = {}
        stack, stats, ended = '', {}, ''
        try:
            time.sleep(2.0)
            stopped = graph.procs[args.node]
            others = {n: p.pid for n, p in graph.procs.items() if n != args.node}
            stalls = {n: [] for n in others}
            for k in range(args.freezes):
                before = {n: process_ticks(pid) for n, pid in others.items()}
                stopped.send_signal(signal.SIGSTOP)
                time.sleep(args.ms / 1e3)
                for n, pid in others.items():
                    if process_ticks(pid) == before[n]:
                        stalls[n].append(k)
                        if not stack and shutil.which('py-spy'):
                            out = subprocess.run(
                                ['py-spy', 'dump', '--native', '--pid', str(pid)],
                                capture_output=True, text=True, timeout=60,
                            )  # fmt: skip
                            stack = f'{n}: ' + out.stdout
                stopped.send_signal(signal.SIGCONT)
                time.sleep(args.gap)
                hit = sum(1 for v in stalls.values() if k in v)
                print(f'\r{k + 1}/{args.freezes} stops, {hit} node(s) blocked in this one',
                      end='', flush=True)  # fmt: skip
            if args.node != 'plant_sim':  # the plant ends its run and writes its stats file
                try:
                    graph.procs['plant_sim'].wait(timeout=90)
                    stats = json.loads((tmp / 'stats.json').read_text())
                except (subprocess.TimeoutExpired, OSError) as exc:
                    ended = f'the plant did not end its run ({type(exc).__name__}): ' + ' | '.join(
                        graph.log('plant_sim').strip().splitlines()[-3:]
                    )
                    if shutil.which('py-spy'):
                        pid = str(graph.procs['plant_sim'].pid)
                        out = subprocess.run(
                            ['py-spy', 'dump', '--native', '--pid', pid],
                            capture_output=True, text=True, timeout=60,
                        )  # fmt: skip
                        ended += '\nthe plant, still running:\n' + out.stdout
        finally:
            graph.stop()
    print()
    print(f'transport: {args.transport or "Fast DDS default (shared memory + UDPv4)"}')
    print(f'{args.node} stopped {args.freezes} times for {args.ms:g} ms; the stops during '
          'which a node used no CPU at all (blocked, or idle because its input was):')  # fmt: skip
    for n, ks in stalls.items():
        print(f'  {n:22s} {len(ks):4d} ({100.0 * len(ks) / args.freezes:.1f} %)'
              f'{"  stops " + ", ".join(map(str, ks)) if ks else ""}')  # fmt: skip
    if stats:
        print(
            'plant: the valve sent to bias by its own command timeout '
            f'{stats["command_timeouts"]} time(s) ({stats["bias_on_command_timeout"]} samples); '
            'commands applied '
            f'{stats["applied_command_min"]:.3f}-{stats["applied_command_max"]:.3f} V, '
            f'{stats["non_finite_commands"]} non-finite; table time '
            f'{stats["sim_time_s"]:.1f} s in {stats["wall_time_s"]:.1f} s of wall time'
        )
    if ended:
        print(ended[:6000])
    if stack:
        name, dump = stack.split(': ', 1)
        main_thread = dump.split('Thread ', 2)[1] if 'Thread ' in dump else dump
        lines = [ln.strip() for ln in main_thread.splitlines()[1:14]]
        print(f'{name} main thread, innermost first:\n  ' + '\n  '.join(lines))
    elif any(stalls.values()):
        print('(install py-spy to see where it was blocked)')


if __name__ == '__main__':
    main()
