"""Benchmark: write a 130 s, 1 kHz bag with BagWriter, then time read_series on all topics.

Eight topics as on the rig: two Imu (base and payload accelerometers), two FluidPressure
(chamber and supply), three Float64 (valve command, desired pressure, TDC blend) and one
JointState with four joints, all at 1 kHz with realistic headers (increasing stamps, frame_ids
of different lengths). Prints the write rate and the median of three read_series runs in
messages per second, for MCAP and sqlite3. Figures only, no assertions.

Run: ``.venv/bin/python benchmarks/bench_bag_read.py [--seconds 130]``
"""

from __future__ import annotations

import argparse
from pathlib import Path
import statistics
import struct
import tempfile
import time
import warnings

import numpy as np
from rosbags.typesys import Stores, get_typestore

from pneutdc_analysis.bags import BagWriter, QosSpec, TopicSpec, read_series
from pneutdc_analysis.transmissibility import analyse_bags

TS = get_typestore(Stores.ROS2_JAZZY)
RATE = 1000
T0_NS = 1_760_000_000_000_000_000
JOINTS = ['valve_spool', 'payload_lift', 'base_lift', 'chamber_piston']

# topic -> (message type, frame_id, selector)
TOPICS = {
    '/base/accel': ('sensor_msgs/msg/Imu', 'base_accel_link', 'imu.z'),
    '/payload/accel': ('sensor_msgs/msg/Imu', 'payload_accelerometer', 'imu.z'),
    '/chamber/pressure': ('sensor_msgs/msg/FluidPressure', 'chamber', 'fluid_pressure'),
    '/supply/pressure': ('sensor_msgs/msg/FluidPressure', 'supply_line', 'fluid_pressure'),
    '/valve/command': ('std_msgs/msg/Float64', '', 'float64'),
    '/tdc/desired_pressure': ('std_msgs/msg/Float64', '', 'float64'),
    '/tdc/blend': ('std_msgs/msg/Float64', '', 'float64'),
    '/actuator/joint_states': ('sensor_msgs/msg/JointState', 'actuator', 'joint:payload_lift'),
}


SENTINEL = 1234.5678125


def _template(msgtype: str, frame_id: str) -> tuple[bytearray, int]:
    """Serialise one message with rosbags, the selected field set to a sentinel.

    Returns the CDR bytes and the byte offset of the sentinel, where the benchmark patches
    each sample's value (the header stamp is patched at offset 4).
    """
    t = TS.types
    header = t['std_msgs/msg/Header'](
        stamp=t['builtin_interfaces/msg/Time'](sec=0, nanosec=0), frame_id=frame_id
    )
    if msgtype == 'sensor_msgs/msg/Imu':
        z = t['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=SENTINEL)
        v = t['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0)
        q = t['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0)
        cov = np.zeros(9)
        msg = t[msgtype](header, q, cov, v, cov, z, cov)
    elif msgtype == 'sensor_msgs/msg/FluidPressure':
        msg = t[msgtype](header, SENTINEL, 1.0)
    elif msgtype == 'std_msgs/msg/Float64':
        msg = t[msgtype](SENTINEL)
    else:
        n = len(JOINTS)
        position = np.zeros(n)
        position[JOINTS.index('payload_lift')] = SENTINEL
        msg = t[msgtype](header, JOINTS, position, np.zeros(n), np.zeros(n))
    raw = bytearray(TS.serialize_cdr(msg, msgtype))
    return raw, raw.find(struct.pack('<d', SENTINEL))


def write_bag(path: Path, storage: str, seconds: float) -> tuple[float, int, dict]:
    """Write the bag; return (seconds taken, messages, expected values of a few samples)."""
    specs = [
        TopicSpec(name, msgtype, QosSpec('best_effort', depth=5))
        for name, (msgtype, _, _) in TOPICS.items()
    ]
    templates = {
        name: (*_template(msgtype, frame), msgtype != 'std_msgs/msg/Float64')
        for name, (msgtype, frame, _) in TOPICS.items()
    }
    n = int(seconds * RATE)
    rng = np.random.default_rng(1)
    signals = {name: rng.standard_normal(n) for name in TOPICS}
    count = 0
    start = time.perf_counter()
    with BagWriter(path, specs, storage=storage, flush_period=1.0) as writer:
        for k in range(n):
            stamp = T0_NS + k * 1_000_000
            sec, nsec = divmod(stamp, 1_000_000_000)
            for j, (name, (buf, off, has_header)) in enumerate(templates.items()):
                if has_header:
                    struct.pack_into('<iI', buf, 4, sec, nsec)
                struct.pack_into('<d', buf, off, signals[name][k])
                writer.write(name, stamp + 40_000 + 3_000 * j, bytes(buf))
                count += 1
    return time.perf_counter() - start, count, signals


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=130.0, help='bag length, s')
    parser.add_argument('--runs', type=int, default=3, help='read runs (median is printed)')
    args = parser.parse_args()
    selectors = {name: sel for name, (_, _, sel) in TOPICS.items()}
    print(f'bag: {args.seconds:g} s at {RATE} Hz, {len(TOPICS)} topics')
    for storage in ('mcap', 'sqlite3'):
        with tempfile.TemporaryDirectory(prefix='bench-bag-') as tmp:
            path = Path(tmp) / f'run_{storage}'
            dt, count, signals = write_bag(path, storage, args.seconds)
            size = sum(f.stat().st_size for f in path.iterdir())
            print(
                f'[{storage}] write: {count} messages in {dt:.2f} s = {count / dt:,.0f} msg/s '
                f'({size / 1e6:.1f} MB)'
            )
            times = []
            for _ in range(args.runs):
                t0 = time.perf_counter()
                with warnings.catch_warnings():
                    warnings.simplefilter('error')
                    series = read_series(path, selectors)
                times.append(time.perf_counter() - t0)
            n_read = sum(len(s) for s in series.values())
            med = statistics.median(times)
            stamps = T0_NS + np.arange(len(signals['/base/accel'])) * 1_000_000
            same = all(
                np.array_equal(s.values, signals[k])
                and (s.stamp_ns is None or np.array_equal(s.stamp_ns, stamps))
                for k, s in series.items()
            )
            slow = sum(s.fallback_count for s in series.values())
            print(
                f'[{storage}] read_series: {n_read} messages, median {med:.3f} s of '
                f'{args.runs} runs = {n_read / med:,.0f} messages per second '
                f'(values and stamps identical: {same}, slow-path messages: {slow})'
            )
            # The whole bag analysis (pneutdc-transmissibility without plots): read base and
            # payload, align them by stamp, H1, coherence, band figures, 1/3 octaves.
            times = []
            for _ in range(args.runs):
                t0 = time.perf_counter()
                analyse_bags(None, path, Path(tmp) / 'analysis', plots=False)
                times.append(time.perf_counter() - t0)
            med = statistics.median(times)
            n_acc = 2 * len(signals['/base/accel'])
            print(
                f'[{storage}] analyse_bags (2 accelerometer topics, {n_acc} messages): median '
                f'{med:.3f} s = {n_acc / med:,.0f} messages per second (target >= 300,000)'
            )


if __name__ == '__main__':
    main()
