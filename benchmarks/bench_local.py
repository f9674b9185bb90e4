"""CPU per message: through DDS between processes vs in-process (``--intra-process``).

One publisher sends ``--messages`` sensor_msgs/Imu (the plant's accelerations, raw CDR as the
plant sends them, with CONTROL_QOS) in bursts of ten every millisecond (as the table's plant
publishes twelve per tick) to two subscriptions, and this prints the CPU time per message of
the publishing side and of each subscribing side:

* ``dds``: the subscriptions in two other processes (rclpy's EventsExecutor each), through
  Fast DDS on loopback (its default transports: shared memory and UDPv4);
* ``in-process``: the subscriptions in the publisher's process, delivered by
  :mod:`pneutdc_common.ros.local` (the publisher's process does all the work).

Usage::

    .venv/bin/python benchmarks/bench_local.py [--messages 20000]

Prints its figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

_SUB = r"""
import sys, time, rclpy
from rclpy.experimental import EventsExecutor
from sensor_msgs.msg import Imu
from pneutdc_common.ros.qos import CONTROL_QOS
n = int(sys.argv[1])
rclpy.init()
node = rclpy.create_node('bench_sub')
got = [0]
node.create_subscription(Imu, '/bench', lambda m: got.__setitem__(0, got[0] + 1), CONTROL_QOS,
                         raw=True)
ex = EventsExecutor()
ex.add_node(node)
print('ready', flush=True)
c0 = None
end = time.monotonic() + 120
while got[0] < n and time.monotonic() < end:
    ex.spin_once(timeout_sec=0.05)
    if c0 is None and got[0]:
        c0, g0 = time.process_time(), got[0]
print((time.process_time() - c0) / max(got[0] - g0, 1), got[0], flush=True)
"""


def _publish(pub, n: int) -> float:
    from pneutdc_common.cdr import ImuCodec

    codec = ImuCodec('payload', 1e-6)
    c0 = time.process_time()
    t0 = time.perf_counter()
    for i in range(n):
        pub.publish(codec.encode(i * 1_000_000, 0.001 * i))
        if i % 10 == 9:  # a burst of 10, then what is left of the millisecond
            time.sleep(max(0.0, t0 + (i + 1) * 1e-4 - time.perf_counter()))
    return (time.process_time() - c0) / n


def dds(n: int) -> tuple[float, list[float]]:
    """Publisher's and each subscriber process's CPU per message [s]."""
    import rclpy
    from sensor_msgs.msg import Imu

    from pneutdc_common.ros.qos import CONTROL_QOS

    subs = [
        subprocess.Popen([sys.executable, '-c', _SUB, str(n)], stdout=subprocess.PIPE, text=True)
        for _ in range(2)
    ]
    for s in subs:
        assert s.stdout.readline().strip() == 'ready'
    rclpy.init()
    node = rclpy.create_node('bench_pub')
    pub = node.create_publisher(Imu, '/bench', CONTROL_QOS)
    while pub.get_subscription_count() < 2:
        time.sleep(0.05)
    time.sleep(1.0)
    per_pub = _publish(pub, n)
    out = [float(s.communicate(timeout=120)[0].split()[0]) for s in subs]
    node.destroy_node()
    rclpy.shutdown()
    return per_pub, out


def in_process(n: int) -> float:
    """The one process's CPU per message [s]: the publish and both deliveries."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from sensor_msgs.msg import Imu

    from pneutdc_common.cdr import ImuCodec
    from pneutdc_common.ros import local
    from pneutdc_common.ros.qos import CONTROL_QOS
    from pneutdc_common.ros.spin import NodeShell

    local.enable()
    rclpy.init()
    a, b, c = (NodeShell(name) for name in ('bench_pub', 'bench_sub1', 'bench_sub2'))
    pub = a.create_publisher(Imu, '/bench', CONTROL_QOS)
    got = [0]
    for node in (b, c):
        node.create_subscription(
            Imu, '/bench', lambda m: got.__setitem__(0, got[0] + 1), CONTROL_QOS, raw=True
        )
    ex = EventsExecutor()
    for node in (a, b, c):
        ex.add_node(node)
    codec = ImuCodec('payload', 1e-6)
    c0 = time.process_time()
    t0 = time.perf_counter()
    for i in range(n):
        pub.publish(codec.encode(i * 1_000_000, 0.001 * i))
        if i % 10 == 9:  # a burst of 10, delivered in the executor's next turn
            ex.spin_once(timeout_sec=0.0)
            time.sleep(max(0.0, t0 + (i + 1) * 1e-4 - time.perf_counter()))
    per = (time.process_time() - c0) / n
    assert got[0] == 2 * n, got
    rclpy.shutdown()
    local.disable()
    return per


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--messages', type=int, default=20000)
    args = p.parse_args()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    from pneutdc_common.ros.domain import pick_domain_id

    os.environ['ROS_DOMAIN_ID'] = str(pick_domain_id())
    print(f'{args.messages} Imu messages, 10 per ms, to two subscriptions: CPU per message')
    pub, subs = dds(args.messages)
    total = pub + sum(subs)
    print(
        f'  dds (three processes): publisher {pub * 1e6:.1f} us, subscribers '
        + ', '.join(f'{s * 1e6:.1f} us' for s in subs)
        + f'; all {total * 1e6:.1f} us'
    )
    here = in_process(args.messages)
    print(f'  in-process (one process): publish and both deliveries {here * 1e6:.1f} us')
    print(f'  ratio dds / in-process: {total / here:.1f}')


if __name__ == '__main__':
    main()
