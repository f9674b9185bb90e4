"""How often a freshly started realtime loop trips in its first seconds, and on what.

Issue 9 (item 3a) asks that start-up not trip. This starts the single-mount graph the way a
lab would, ``pneutdc-launch --mode active --clock realtime`` with the recommended
``--rt-priority 50 --cpus 1`` (or ``--ordinary``: normal scheduling), ``--starts`` times for
``--seconds`` each, each in a domain of its own, one after another, and counts the runs whose
launcher reported a trip (exit status 3, one line per trip: node, time after the start,
cause). It prints every trip and, at the end, the share of starts that tripped with a 95 %
interval (Wilson), and the trips by node and cause.

    .venv/bin/python benchmarks/bench_startup.py [--starts 20] [--seconds 5] [--ordinary]
        [--compose]
"""

from __future__ import annotations

import argparse
from collections import Counter
import math
import os
from pathlib import Path
import re
import subprocess
import sys
import time

BIN = Path(sys.executable).parent
TRIP = re.compile(r'^pneutdc-launch: (\S+) tripped ([0-9.]+) s after the start: (.*)$')


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % interval of a share k / n."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, mid - half), min(1.0, mid + half))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--starts', type=int, default=20)
    p.add_argument('--seconds', type=float, default=5.0, help='run length after the start')
    p.add_argument('--ordinary', action='store_true', help='normal scheduling, no --cpus')
    p.add_argument(
        '--compose',
        action='store_true',
        help='the recommended grouping: --compose per-mount --intra-process (the chain in one '
        'process)',
    )
    args = p.parse_args()
    if not 1 <= args.starts <= 1000:
        p.error(f'--starts {args.starts}: must be in 1..1000')
    if not 1.0 <= args.seconds <= 600.0:
        p.error(f'--seconds {args.seconds}: must be in [1, 600]')
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    cmd = [str(BIN / 'pneutdc-launch'), '--mode', 'active', '--clock', 'realtime',
           '--duration', f'{args.seconds:g}', '--domain-id', 'auto']  # fmt: skip
    if not args.ordinary:
        cmd += ['--rt-priority', '50', '--cpus', '1']
    if args.compose:
        cmd += ['--compose', 'per-mount', '--intra-process']
    print(f'{args.starts} starts of: {" ".join(cmd[1:])}', flush=True)
    tripped = 0
    causes: Counter[str] = Counter()
    other = 0
    t_start = time.monotonic()
    for i in range(args.starts):
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=args.seconds + 120)
        trips = [m.groups() for m in map(TRIP.match, done.stderr.splitlines()) if m]
        if done.returncode == 3:
            tripped += 1
            for node, at, cause in trips:
                print(f'  start {i + 1}: {node} tripped {at} s after the start: {cause}')
                causes[f'{node}: {re.sub(r"[0-9.]+", "N", cause)[:90]}'] += 1
        elif done.returncode != 0:
            other += 1
            tail = done.stderr.strip().splitlines()[-1:] or ['']
            print(f'  start {i + 1}: exit status {done.returncode}: {tail[0][:200]}')
        print(f'  start {i + 1}/{args.starts}: exit {done.returncode}', flush=True)
    lo, hi = wilson(tripped, args.starts)
    print(
        f'tripped in {tripped} of {args.starts} starts ({tripped / args.starts:.0%}; 95 % '
        f'interval {lo:.0%}-{hi:.0%}); other failures {other}; '
        f'{time.monotonic() - t_start:.0f} s'
    )
    for what, n in causes.most_common():
        print(f'  {n} x {what}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
