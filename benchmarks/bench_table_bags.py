"""The whole table analysed from the lockstep graph's own bags, against the analytic top.

Issue 13 asks that the modal 3 x 3 H1 from a bag agree with the analytic MIMO transmissibility
of the passive top to 5 % where the multiple coherence exceeds 0.95. This records two bags
with ``pneutdc-launch --table`` (lockstep, recorder on, default table and floor, seed 0):
the passive table for ``--passive-seconds``, and the active one with ``--structure`` for
``--active-seconds``, and analyses them with ``pneutdc-transmissibility --table`` (the first
``--skip`` seconds left out). The floor record (``plant_sim.ground_period``) is made as long as
the longer run, so that nothing repeats within it, as ``pneutdc-sim table`` does: the passive
bag then holds the very samples of that command's passive run (the lockstep graph reproduces
the offline table bit for bit), and its check must give the offline figure.

It prints the command line's report: the band rms per mode, the
passive/active ratios, the warp of the measured chamber pressures, and the largest row error
of the passive 3 x 3 H1 against the analytic top (0.05 Hz, where the multiple coherence
> 0.95, 1-100 Hz), then the wall time of each step.

    .venv/bin/python benchmarks/bench_table_bags.py [--passive-seconds 610]
        [--active-seconds 70] [--structure modal|per-mount] [--skip 10] [--out DIR]

The lockstep graph runs at about 0.4x real time on this machine: the defaults take about
35 minutes. With 600 s after the skip the check has 87 averages at 0.05 Hz, as offline. A
first run over 290 s (41 averages, the default floor record) gave 5.6 % (heave), where the
offline 600 s check gives 3.0 %: the largest error over 1 981 bins per output grows as the
averages get fewer (H1's random error goes as one over their square root).
"""

from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
FLOOR_RECORD = 400.0  # plant_sim.ground_period's default [s]


def run(cmd: list[str], log: Path) -> float:
    """Run ``cmd`` with its output in ``log``; the wall time [s]. Exit on failure."""
    t0 = time.monotonic()
    with log.open('w') as f:
        code = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, cwd=ROOT).returncode
    wall = time.monotonic() - t0
    if code != 0:
        tail = log.read_text()[-2000:]
        sys.exit(f'bench_table_bags: {" ".join(cmd[:3])} ... exited {code}:\n{tail}')
    return wall


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--passive-seconds', type=float, default=610.0)
    p.add_argument('--active-seconds', type=float, default=70.0)
    p.add_argument('--structure', choices=('modal', 'per-mount'), default='modal')
    p.add_argument('--skip', type=float, default=10.0, help='seconds left out at the start')
    p.add_argument('--out', type=Path, default=None, help='keep the bags and results here')
    args = p.parse_args()
    if not 0.0 <= args.skip < 3600.0:
        p.error(f'--skip {args.skip}: must be in [0, 3600) s')
    for name in ('passive_seconds', 'active_seconds'):
        value = getattr(args, name)
        if not args.skip + 20.0 <= value <= 3600.0:
            p.error(
                f'--{name.replace("_", "-")} {value}: must be in [skip + 20, 3600] s '
                '(20 s of record at least)'
            )
    out = args.out or Path(tempfile.mkdtemp(prefix='table-bags-'))
    out.mkdir(parents=True, exist_ok=True)
    for name in ('passive', 'active', 'analysis'):
        if (out / name).exists():
            p.error(f'--out {out}: {out / name} exists; give a new directory')
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    floor = max(FLOOR_RECORD, math.ceil(max(args.passive_seconds, args.active_seconds)))
    launch = [str(BIN / 'pneutdc-launch'), '--table', '--domain-id', 'auto', '--set',
              f'plant_sim.ground_period={floor:g}']  # fmt: skip
    walls = {}
    walls['passive'] = run(
        [*launch, '--mode', 'passive', '--duration', f'{args.passive_seconds:g}',
         '--record', str(out / 'passive')],
        out / 'passive.log',
    )  # fmt: skip
    walls['active'] = run(
        [*launch, '--structure', args.structure, '--duration', f'{args.active_seconds:g}',
         '--record', str(out / 'active')],
        out / 'active.log',
    )  # fmt: skip
    t0 = time.monotonic()
    report = subprocess.run(
        [str(BIN / 'pneutdc-transmissibility'), '--table', '--passive', str(out / 'passive'),
         '--active', str(out / 'active'), '--skip', f'{args.skip:g}', '--out',
         str(out / 'analysis')],
        capture_output=True, text=True, cwd=ROOT,
    )  # fmt: skip
    walls['analysis'] = time.monotonic() - t0
    print(report.stdout, end='')
    print(report.stderr, end='', file=sys.stderr)
    if report.returncode != 0:
        print(f'bench_table_bags: the analysis exited {report.returncode}', file=sys.stderr)
        return 1
    summary = json.loads((out / 'analysis' / 'summary.json').read_text())
    check = summary['passive_vs_analytic']
    if check.get('max_relative_error') is not None:
        rows = ', '.join(
            f'{m} {e["max_relative_error"]:.2%} ({e["bins_compared"]} bins)'
            for m, e in check['outputs'].items()
        )
        worst = check['max_relative_error']
        print(
            f'passive 3 x 3 H1 from the bag against the analytic top: {rows}, '
            f'{check["averages"]} averages; largest {worst:.2%}: '
            + ('within 5 %' if worst <= 0.05 else 'NOT within 5 %')
        )
    flags = sorted({f['kind'] for f in summary['flags']})
    print(f'flags: {", ".join(flags) or "none"}')
    print(
        f'wall time: passive {walls["passive"]:.0f} s for {args.passive_seconds:g} s, active '
        f'{walls["active"]:.0f} s for {args.active_seconds:g} s, analysis '
        f'{walls["analysis"]:.1f} s; bags and results in {out}'
    )
    return 0


if __name__ == '__main__':
    sys.exit(main())
