"""Does a killed node stall the plant? ``kill -9`` of one node, per Fast DDS transport.

Each run starts the realtime graph (as ``bench_freeze.py`` does: SCHED_FIFO, the chain one
level above the plant, all on one CPU, recorder on), lets it run 6 s, kills one node
(``--node``, the TDC by default) with SIGKILL, and lets the plant end its 12 s run.
The recorder's bag says when the plant's samples came: a plant blocked in ``publish``
for X ms (design.md F8: a process that dies holding a shared-memory port's lock) leaves a
gap of X ms between two of its samples. Printed per run: the longest gap in the 3 s before
the kill and in the 3 s after; then how many runs stalled the plant for more than 100 ms
after the kill. The host's vCPU pauses (up to ~56 ms here) make gaps too; ``--node none``
runs the same without a kill.

Usage: ``.venv/bin/python benchmarks/bench_kill_stall.py [--runs 20] [--node tdc_controller]
[--transport UDPv4]`` (UDPv4: every node with ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``, as
the transport needs). Figures only.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import signal
import subprocess
import tempfile
import time

from bench_freeze import GRAPH, start_graph
import numpy as np

from pneutdc_analysis import bags
from pneutdc_common.errors import PneutdcError

STALL_MS = 100.0
#: Seconds from the plant's start to the kill: past the start-up, when the plant catches up
#: on the time it lost while the chain came up (0.3-0.6 s behind at 3 s, measured).
KILL_AT = 6.0
#: Table seconds of each run.
SECONDS = 12.0


def one_run(node: str | None, transport: str | None) -> tuple[float, float] | str:
    """Longest gap between two of the plant's samples [ms], 3 s before the kill and after.

    Gaps as the recorder received them: a plant blocked for X ms publishes nothing for X.
    Returns a string saying why when the run gave no figure.
    """
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        graph = start_graph(tmp, SECONDS, transport)
        try:
            time.sleep(KILL_AT)
            kill_ns = time.time_ns()
            if node is not None:
                graph.procs[node].send_signal(signal.SIGKILL)
            try:  # the plant ends its run by itself
                graph.procs['plant_sim'].wait(timeout=SECONDS + 60)
            except subprocess.TimeoutExpired:
                return f'the plant did not end its {SECONDS:g} s run within {SECONDS + 60:g} s'
        finally:
            graph.stop()
        s = bags.read_series(tmp / 'bag', {'/chamber/pressure': 'fluid_pressure'})
        series = s['/chamber/pressure']
        rx = series.receive_ns
    window = 3_000_000_000
    before = rx[(rx >= kill_ns - window) & (rx < kill_ns)]
    after = rx[(rx >= kill_ns) & (rx < kill_ns + window)]
    if before.size < 1000 or after.size < 1000:
        return f'too few samples recorded around the kill ({before.size}, {after.size})'
    # the first gap after the kill is the one from the last sample before it
    after = np.concatenate([before[-1:], after])
    return float(np.diff(before).max() / 1e6), float(np.diff(after).max() / 1e6)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n', 1)[0])
    ap.add_argument('--runs', type=int, default=20)
    ap.add_argument(
        '--node',
        default='tdc_controller',
        choices=[*(n for n in GRAPH if n != 'plant_sim'), 'none'],
        help='the node to kill (none: the same runs without a kill, the baseline)',
    )
    ap.add_argument('--transport', default=None, help='e.g. UDPv4 (default: Fast DDS default)')
    args = ap.parse_args()
    before: list[float] = []
    after: list[float] = []
    for k in range(args.runs):
        try:
            result = one_run(None if args.node == 'none' else args.node, args.transport)
        except PneutdcError as exc:  # e.g. the chain did not come up: that run says so
            result = f'{type(exc).__name__}: {exc}'
        if isinstance(result, str):
            print(f'run {k + 1}/{args.runs}: no figure: {result}', flush=True)
            continue
        before.append(result[0])
        after.append(result[1])
        print(f'run {k + 1}/{args.runs}: longest gap between plant samples {result[0]:.1f} ms '
              f'in the 3 s before the kill, {result[1]:.1f} ms in the 3 s after',
              flush=True)  # fmt: skip
    print(f'transport: {args.transport or "Fast DDS default (shared memory + UDPv4)"}; '
          f'kill -9 {args.node}')  # fmt: skip
    if after:
        b, a = np.asarray(before), np.asarray(after)
        print(f'longest gap before the kill: median {np.median(b):.1f} ms, max '
              f'{b.max():.1f} ms; after: median {np.median(a):.1f} ms, max {a.max():.1f} ms; '
              f'runs with the plant stalled > {STALL_MS:g} ms after the kill: '
              f'{int((a > STALL_MS).sum())} of {len(a)} (before it: '
              f'{int((b > STALL_MS).sum())})')  # fmt: skip


if __name__ == '__main__':
    main()
