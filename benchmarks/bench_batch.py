"""Benchmark: many bags with ``pneutdc-transmissibility DIR --jobs N``, 1 job against 2.

Writes ``--bags`` bags (default 50) of ``--seconds`` (default 130 s) at 1 kHz into a
temporary directory, as the recorder writes them (BagWriter, the plant's CDR codecs): base
and payload acceleration (sensor_msgs/Imu), the TDC's pressure demand (JointState named
vector with the blend) and the latched ``tdc/active``, what the analysis reads; the
payload is a known filter of a random base so every bag has an answer. The bags are not
kept (about 120 MB each). Then it runs the real command line
(``python -m pneutdc_analysis.transmissibility``) over the directory with ``--jobs 1`` and
``--jobs 2`` and prints, for each, the wall time, the throughput (bags/s, messages/s,
recorded seconds analysed per wall second), the single-bag speed per core (wall time per
bag x jobs), the load average, and the speed-up. Figures only, no assertions.

Run: ``.venv/bin/python benchmarks/bench_batch.py [--bags 50] [--seconds 130]``
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

import numpy as np
from scipy import signal

from pneutdc_analysis.bags import BagWriter, TopicSpec
from pneutdc_common import topics
from pneutdc_common.cdr import ImuCodec, NamedVectorCodec

RATE = 1000
T0 = 1_760_000_000_000_000_000
MS = 1_000_000


def write_bag(path: Path, seconds: float, seed: int, hour: int) -> int:
    """One bag; returns the number of messages in it."""
    rng = np.random.default_rng(seed)
    n = int(seconds * RATE)
    base = rng.standard_normal(n) * 1e-3
    wn = 2 * np.pi * 2.5
    b, a = signal.bilinear([2 * 0.1 * wn, wn**2], [1, 2 * 0.1 * wn, wn**2], RATE)
    payload = signal.lfilter(b, a, base) * (0.1 if seed % 2 else 1.0)
    specs = [
        TopicSpec('/base/accel', 'sensor_msgs/msg/Imu'),
        TopicSpec('/payload/accel', 'sensor_msgs/msg/Imu'),
        TopicSpec('/tdc/pressure_demand', 'sensor_msgs/msg/JointState'),
        TopicSpec('/tdc/active', 'std_msgs/msg/Bool'),
    ]
    imu_b, imu_p = ImuCodec('base', 2.5e-11), ImuCodec('payload', 2.5e-11)
    demand = NamedVectorCodec('chamber', topics.DEMAND_NAMES)
    on = b'\x00\x01\x00\x00' + (b'\x01' if seed % 2 else b'\x00') + b'\x00\x00\x00'
    wall = T0 + hour * 3600 * 10**9
    with BagWriter(path, specs, min_free_bytes=0, flush_period=60.0) as w:
        w.write('/tdc/active', wall, on)
        for k in range(n):
            stamp, rx = k * MS, wall + k * MS
            w.write('/base/accel', rx, imu_b.encode(stamp, base[k]))
            w.write('/payload/accel', rx, imu_p.encode(stamp, payload[k]))
            w.write('/tdc/pressure_demand', rx, demand.encode(stamp, (0.0, float(seed % 2))))
    return 3 * n + 1


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--bags', type=int, default=50)
    p.add_argument('--seconds', type=float, default=130.0)
    args = p.parse_args()
    with tempfile.TemporaryDirectory(prefix='pneutdc-batch-') as tmp:
        root = Path(tmp) / 'week'
        root.mkdir()
        t0 = time.perf_counter()
        messages = sum(
            write_bag(root / f'run{k:02d}', args.seconds, k, k) for k in range(args.bags)
        )
        print(
            f'wrote {args.bags} bags of {args.seconds:g} s ({messages} messages, '
            f'{sum(f.stat().st_size for f in root.rglob("*")) / 1e6:.0f} MB) in '
            f'{time.perf_counter() - t0:.0f} s; machine: {os.cpu_count()} CPUs, load '
            f'{os.getloadavg()[0]:.2f}'
        )
        results = {}
        for jobs in (1, 2):
            out = Path(tmp) / f'out{jobs}'
            t0 = time.perf_counter()
            proc = subprocess.run(
                [sys.executable, '-m', 'pneutdc_analysis.transmissibility', str(root),
                 '--jobs', str(jobs), '--out', str(out)],
                capture_output=True, text=True, env=dict(os.environ, MPLBACKEND='Agg'),
            )  # fmt: skip
            wall = time.perf_counter() - t0
            if proc.returncode != 0:
                print(proc.stderr)
                raise SystemExit(f'--jobs {jobs} failed with status {proc.returncode}')
            rows = (out / 'runs.csv').read_text().count('\n') - 1
            results[jobs] = wall
            print(
                f'--jobs {jobs}: {wall:6.1f} s for {rows} bags: {rows / wall:.2f} bags/s, '
                f'{messages / wall:,.0f} messages/s, {args.bags * args.seconds / wall:,.0f} '
                f'recorded s per s; per core {wall * jobs / rows:.2f} s per bag '
                f'(load {os.getloadavg()[0]:.2f})'
            )
        print(f'speed-up --jobs 2 / --jobs 1: {results[1] / results[2]:.2f}x')


if __name__ == '__main__':
    main()
