"""A 1 kHz loop-topic writer run the way every pneutdc node runs, and a reader that stalls.

:func:`measure` runs the pair and stops the reader for 1 s a few times (the test
``test_dds_profile.py`` and ``benchmarks/bench_repair.py``).

``python repair_pair.py writer N`` publishes N stamped JointState messages at 1 kHz on
``repair/x`` with the loop QoS, through :func:`pneutdc_common.ros.spin.run` (so with the DDS
profile every pneutdc node gets). ``python repair_pair.py reader OUT`` receives them with the
loop QoS, prints ``first`` at the first message and writes ``[[receive_ns, stamp_ns], ...]``
to OUT (JSON) when it gets SIGTERM or the writer's last message.
"""

from __future__ import annotations

from collections.abc import Mapping
import json
from pathlib import Path
import signal
import subprocess
import sys
import time

import numpy as np
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState

from pneutdc_common.ros.qos import CONTROL_QOS
from pneutdc_common.ros.spin import run

TOPIC = 'repair/x'


class Writer(Node):
    """Publishes ``count`` messages, 1 ms apart, stamped with the system time."""

    def __init__(self, count: int) -> None:
        super().__init__('repair_writer')
        self.done = False
        self.count = count
        self.sent = 0
        self.pub = self.create_publisher(JointState, TOPIC, CONTROL_QOS)
        self.msg = JointState(name=['x'], position=[0.0])
        self.start = time.monotonic() + 2.0  # discovery first
        self.create_timer(0.001, self._tick)

    drives_executor = False

    def spin_with(self, executor: object) -> None:  # pragma: no cover - not a driver
        raise NotImplementedError

    def _tick(self) -> None:
        due = int((time.monotonic() - self.start) * 1000) + 1
        while self.sent < min(due, self.count):  # a late timer catches up: 1 kHz on average
            self.sent += 1
            stamp = self.msg.header.stamp
            stamp.sec, stamp.nanosec = divmod(time.time_ns(), 10**9)
            self.msg.position[0] = float(self.sent)
            self.pub.publish(self.msg)
        if self.sent >= self.count:
            self.done = True

    def close(self) -> None:
        self.pub.wait_for_all_acked(rclpy.duration.Duration(seconds=5.0))


def reader(out: str) -> int:
    """Receive until SIGTERM or the last message (position = count); write what came."""
    rclpy.init()
    node = rclpy.create_node('repair_reader')
    got: list[tuple[int, int, float]] = []

    def on_message(msg: JointState) -> None:
        if not got:
            print('first', flush=True)
        got.append(
            (
                time.time_ns(),
                msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec,
                msg.position[0],
            )
        )

    node.create_subscription(JointState, TOPIC, on_message, CONTROL_QOS)
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    try:
        while not stop:
            rclpy.spin_once(node, timeout_sec=0.05)
    finally:
        with open(out, 'w') as f:
            json.dump([[rx, st] for rx, st, _ in got], f)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def measure(env: Mapping[str, str], stalls: int, out: Path) -> list[float]:
    """Run the pair in ``env``; stop the reader 1 s ``stalls`` times, 2.5 s apart.

    Returns the longest wait between two messages at the reader within 1.4 s after each
    thaw [ms]. Asserts that every message arrived, in order, and that each thaw was
    followed by the backlog and fresh samples.
    """
    count = 2000 + stalls * 2500
    procs = [
        subprocess.Popen(
            [sys.executable, __file__, role, arg],
            env=dict(env),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for role, arg in (('reader', str(out)), ('writer', str(count)))
    ]
    reader, writer = procs
    thawed = []
    try:
        assert reader.stdout.readline().strip() == 'first', reader.stderr.read()
        time.sleep(1.0)
        for _ in range(stalls):
            reader.send_signal(signal.SIGSTOP)
            time.sleep(1.0)
            reader.send_signal(signal.SIGCONT)
            thawed.append(time.time_ns())
            time.sleep(1.5)
        assert writer.wait(timeout=60) == 0, writer.stderr.read()
        time.sleep(0.5)
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGCONT)
                p.terminate()
        for p in procs:
            p.wait(timeout=30)
    got = np.array(json.loads(out.read_text()), dtype=np.int64)
    rx, stamps = got[:, 0], got[:, 1]
    assert np.all(np.diff(stamps) > 0)  # reliable: in order, no duplicate
    assert got.shape[0] == count  # and none lost in the end (the backlog fits the history)
    gaps = []
    for t in thawed:
        after = rx[(rx > t) & (rx < t + 1_400_000_000)]
        assert after.size > 1000, 'the stalled backlog and the fresh samples came after the thaw'
        gaps.append(float(np.max(np.diff(after))) / 1e6)
    return gaps


if __name__ == '__main__':
    if sys.argv[1] == 'writer':
        count = int(sys.argv[2])
        raise SystemExit(run([lambda: Writer(count)], sys.argv[:1]))
    raise SystemExit(reader(sys.argv[2]))
