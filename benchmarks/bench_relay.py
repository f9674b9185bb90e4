"""Cost of one DDS hop between node processes: raw CDR bytes vs rclpy message objects.

A source in this process publishes sensor_msgs/Imu at 1 kHz on ``relay_0``; ``--relays``
relay processes each take ``relay_i`` and republish on ``relay_{i+1}``; a sink in this
process takes the last topic. Every message carries its publish time in the stamp, so the
sink measures the end-to-end latency; per hop = end-to-end / (relays + 1). Both ways of
handling a message are measured in one run, in alternation:

* ``raw``: ``create_subscription(..., raw=True)`` and publishing the received bytes (what
  the pneutdc nodes do, with the codecs of ``pneutdc_common.cdr``);
* ``objects``: rclpy deserialises into a message object and serialises it again.

Prints the median and p99 per hop and the CPU time of the relays per message. Asserts
nothing.

    .venv/bin/python benchmarks/bench_relay.py --relays 3 --seconds 10
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import time

import numpy as np


def relay(index: int, mode: str, domain: int) -> None:
    """One relay process: relay_<index> -> relay_<index + 1>."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.experimental import EventsExecutor
    from sensor_msgs.msg import Imu

    from pneutdc_common.ros.qos import CONTROL_QOS

    rclpy.init(domain_id=domain)
    node = rclpy.create_node(f'relay_{index}')
    pub = node.create_publisher(Imu, f'relay_{index + 1}', CONTROL_QOS)
    raw = mode == 'raw'
    node.create_subscription(Imu, f'relay_{index}', pub.publish, CONTROL_QOS, raw=raw)
    ex = EventsExecutor()
    ex.add_node(node)
    try:
        while rclpy.ok():
            ex.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        usage = resource.getrusage(resource.RUSAGE_SELF)
        print(f'cpu {usage.ru_utime + usage.ru_stime:.6f}', flush=True)
        rclpy.try_shutdown()


def measure(mode: str, relays: int, seconds: float, domain: int) -> dict[str, float]:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Imu

    from pneutdc_common.cdr import ImuCodec, decode_imu_z
    from pneutdc_common.ros.qos import CONTROL_QOS

    env = {**os.environ, 'ROS_DOMAIN_ID': str(domain), 'PYTHONUNBUFFERED': '1'}
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    procs = [
        subprocess.Popen(
            [sys.executable, __file__, '--relay', str(i), '--mode', mode, '--domain', str(domain)],
            env=env,
            stdout=subprocess.PIPE,
            text=True,
        )
        for i in range(1, relays + 1)
    ]
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('relay_source_sink', context=ctx)
    pub = node.create_publisher(Imu, 'relay_1', CONTROL_QOS)
    latencies: list[int] = []

    def on_last(raw: bytes) -> None:
        stamp, _ = decode_imu_z(raw)
        latencies.append(time.monotonic_ns() - stamp)

    sub = node.create_subscription(Imu, f'relay_{relays + 1}', on_last, CONTROL_QOS, raw=True)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    codec = ImuCodec('payload', 0.0)
    t_end = time.monotonic() + 30.0
    while (pub.get_subscription_count() < 1 or sub.get_publisher_count() < 1) and (
        time.monotonic() < t_end
    ):
        ex.spin_once(timeout_sec=0.05)
    time.sleep(1.0)  # let the chain match end to end
    start = time.monotonic_ns()
    k = 0
    n = int(seconds * 1000)
    while k < n:
        due = start + k * 1_000_000
        while time.monotonic_ns() < due:
            ex.spin_once(timeout_sec=max(0.0, (due - time.monotonic_ns()) / 1e9))
        pub.publish(codec.encode(time.monotonic_ns(), 0.0))
        k += 1
    t_end = time.monotonic() + 2.0
    while len(latencies) < n and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.01)
    cpu = []
    for p in procs:
        p.send_signal(2)
        out, _ = p.communicate(timeout=10)
        cpu += [float(line.split()[1]) for line in out.splitlines() if line.startswith('cpu')]
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    hops = relays + 1
    lat = np.asarray(latencies[n // 10 :]) / 1e6 / hops  # first 10 %: warm-up
    return {
        'received': len(latencies),
        'sent': n,
        'hop_p50_ms': float(np.percentile(lat, 50)),
        'hop_p99_ms': float(np.percentile(lat, 99)),
        'relay_cpu_us_per_msg': 1e6 * float(np.mean(cpu)) / max(1, len(latencies)),
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--relays', type=int, default=3)
    p.add_argument('--seconds', type=float, default=10.0)
    p.add_argument('--repeats', type=int, default=2)
    p.add_argument('--relay', type=int, help=argparse.SUPPRESS)
    p.add_argument('--mode', default='raw', help=argparse.SUPPRESS)
    p.add_argument('--domain', type=int, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.relay is not None:
        relay(args.relay, args.mode, args.domain)
        return 0
    from pneutdc_common.ros.domain import pick_domain_id

    domain = pick_domain_id()
    print(f'{args.relays} relay processes, sensor_msgs/Imu at 1 kHz, {args.seconds:g} s each')
    header = ('mode', 'received', 'hop p50 ms', 'hop p99 ms', 'relay CPU us/msg')
    print(f'{header[0]:8} {header[1]:>9} {header[2]:>11} {header[3]:>11} {header[4]:>17}')
    for _ in range(args.repeats):
        for mode in ('raw', 'objects'):
            r = measure(mode, args.relays, args.seconds, domain)
            print(
                f'{mode:8} {r["received"]:>5}/{r["sent"]:<4} {r["hop_p50_ms"]:>10.3f} '
                f'{r["hop_p99_ms"]:>11.3f} {r["relay_cpu_us_per_msg"]:>17.0f}'
            )
    return 0


if __name__ == '__main__':
    sys.exit(main())
