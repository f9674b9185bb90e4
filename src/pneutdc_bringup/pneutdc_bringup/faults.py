"""Fault injection into a running graph: bad samples on any loop topic.

``python -m pneutdc_bringup.faults TOPIC KIND [--count N] [--rate HZ]`` joins the graph (same
domain and namespace rules as the nodes), follows the stamps on TOPIC, and publishes ``N``
bad messages on it:

=============  ==============================================================================
``nan``        the value is NaN (stamp of the newest real sample + 1 period)
``inf``        the value is +inf
``range``      the value is 10x the sensor range (100 m/s^2, 1.2 MPa, 50 V)
``backwards``  a valid value with a stamp 100 ms in the past
``jump``       a valid value with a stamp 10 s in the future
``garbage``    bytes that are not a CDR message of the topic's type
=============  ==============================================================================

The nodes must reject every one of them at their boundary (NaN, inf, out of range, stale or
jumping stamps) and count it on /diagnostics; none may reach the valve. Used by
``tests/graph/test_faults.py`` and ``benchmarks/bench_faults.py``; labs can point it at their own
rig to check the same.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import math
import sys
import time
from typing import Any

from pneutdc_common import cdr, topics
from pneutdc_common.errors import ConfigurationError
from pneutdc_common.topics import DEMAND_NAMES, STATE_NAMES

__all__ = ['FAULT_KINDS', 'TOPIC_CODECS', 'FaultInjector', 'main']

#: Kinds of fault (see the module docstring).
FAULT_KINDS = ('nan', 'inf', 'range', 'backwards', 'jump', 'garbage')

_STATIC = 3.51e5
#: Loop topic -> (message type name, decoder returning (stamp, value), encoder(stamp, value),
#: an out-of-range value).
TOPIC_CODECS: dict[str, tuple[str, Any, Any, float]] = {
    topics.PAYLOAD_ACCEL: ('Imu', cdr.decode_imu_z, cdr.ImuCodec('payload', 0.0).encode, 100.0),
    topics.BASE_ACCEL: ('Imu', cdr.decode_imu_z, cdr.ImuCodec('base', 0.0).encode, 100.0),
    topics.CHAMBER_PRESSURE: (
        'FluidPressure',
        cdr.decode_fluid_pressure,
        cdr.PressureCodec('chamber', 0.0).encode,
        _STATIC + 1.2e6,
    ),
    topics.STATE_ESTIMATE: (
        'JointState',
        lambda raw: _first(cdr.decode_named(raw, STATE_NAMES)),
        lambda stamp, v: cdr.NamedVectorCodec('payload', STATE_NAMES).encode(
            stamp, (v, 0.0, 0.0, 0.0)
        ),
        1e9,
    ),
    topics.PRESSURE_DEMAND: (
        'JointState',
        lambda raw: _first(cdr.decode_named(raw, DEMAND_NAMES)),
        lambda stamp, v: cdr.NamedVectorCodec('chamber', DEMAND_NAMES).encode(stamp, (v, 1.0)),
        1.2e6,
    ),
    topics.VALVE_COMMAND: ('Float64', None, lambda stamp, v: cdr.FloatCodec.encode(v), 50.0),
}


def _first(decoded: Any) -> tuple[int, float]:
    stamp, values = decoded
    return stamp, values[0]


class FaultInjector:
    """Publishes bad messages on one loop topic of a running graph.

    Parameters
    ----------
    node : rclpy.node.Node
        A node of the caller's (the injector adds a publisher and a subscription to it).
    topic : str
        One of :data:`TOPIC_CODECS` (relative; the node's namespace applies).
    period_ns : int
        Sample period of the graph [ns].
    lazy : bool
        Create the publisher only at :meth:`arm` (or the first :meth:`inject`): the real
        stream can be followed first, before the loop sees a foreign publisher.
    """

    def __init__(
        self, node: Any, topic: str, period_ns: int = 1_000_000, lazy: bool = False
    ) -> None:
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import FluidPressure, Imu, JointState
        from std_msgs.msg import Float64

        if topic not in TOPIC_CODECS:
            raise ConfigurationError(
                f'cannot inject into {topic!r}; topics: {", ".join(TOPIC_CODECS)}'
            )
        types = {
            'Imu': Imu,
            'FluidPressure': FluidPressure,
            'JointState': JointState,
            'Float64': Float64,
        }
        name, self._decode, self._encode, self._out_of_range = TOPIC_CODECS[topic]
        qos = QoSProfile(
            reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=100
        )
        self.topic = topic
        self.period = int(period_ns)
        self.last_stamp: int | None = None
        self.last_value = 0.0
        self.sent: list[tuple[float, str, int]] = []  # (wall time, kind, stamp)
        self._own: set[int] = set()  # stamps of our own messages, which come back to us
        self._node, self._type, self._qos = node, types[name], qos
        self._pub: Any = None
        if not lazy:
            self.arm()
        if self._decode is not None:
            node.create_subscription(types[name], topic, self._follow, qos, raw=True)

    def arm(self) -> None:
        """Create the publisher (at once unless ``lazy``).

        From now on the loop sees a second publisher on its topic (and rightly refuses to
        drive the valve).
        """
        if self._pub is None:
            self._pub = self._node.create_publisher(self._type, self.topic, self._qos)

    def disarm(self, timeout: float = 2.0) -> None:
        """Destroy the publisher: the loop's topic has its one publisher again.

        First every subscriber gets ``timeout`` [s] to acknowledge what was sent: a writer
        destroyed at once takes its last messages with it.
        """
        if self._pub is not None:
            from rclpy.duration import Duration

            self._pub.wait_for_all_acked(Duration(nanoseconds=int(timeout * 1e9)))
            self._node.destroy_publisher(self._pub)
            self._pub = None

    @property
    def armed(self) -> bool:
        """The publisher exists and the graph's subscriber has matched it.

        A message sent before that would be lost.
        """
        return self._pub is not None and self._pub.get_subscription_count() > 0

    def _follow(self, raw: bytes) -> None:
        try:
            stamp, value = self._decode(raw)
        except Exception:  # our own garbage comes back too
            return
        if stamp in self._own:  # our own bad message, not the stream's (an out-of-range
            return  # value followed would make every later fault out of range)
        if math.isfinite(value) and (self.last_stamp is None or stamp > self.last_stamp):
            self.last_stamp, self.last_value = stamp, value

    @property
    def ready(self) -> bool:
        """True once a real sample was seen (or the topic has no stamps)."""
        return self._decode is None or self.last_stamp is not None

    def inject(self, kind: str) -> int:
        """Publish one bad message of ``kind``; return the stamp it carried [ns]."""
        if kind not in FAULT_KINDS:
            raise ConfigurationError(f'unknown fault {kind!r}; kinds: {", ".join(FAULT_KINDS)}')
        self.arm()
        base = (self.last_stamp or 0) + self.period
        stamp, value = base, self.last_value
        if kind == 'nan':
            value = math.nan
        elif kind == 'inf':
            value = math.inf
        elif kind == 'range':
            value = self._out_of_range
        elif kind == 'backwards':
            stamp = max(0, base - 100 * self.period)
        elif kind == 'jump':
            stamp = base + 10_000 * self.period
        if kind == 'garbage':
            self._pub.publish(b'\x00\x01\x00\x00\x07')
        else:
            self._pub.publish(self._encode(stamp, value))
        self.sent.append((time.monotonic(), kind, stamp))
        self._own.add(stamp)
        return stamp


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m pneutdc_bringup.faults``: inject faults into a running graph."""
    p = argparse.ArgumentParser(prog='python -m pneutdc_bringup.faults', description=__doc__)
    p.add_argument('topic', choices=tuple(TOPIC_CODECS))
    p.add_argument('kind', choices=FAULT_KINDS)
    p.add_argument('--count', type=int, default=10)
    p.add_argument('--rate', type=float, default=20.0, help='faults per second')
    p.add_argument('--wait', type=float, default=20.0, help='seconds to wait for real samples')
    args, ros = p.parse_known_args(argv)
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    rclpy.init(args=['faults', *ros])
    node = rclpy.create_node('fault_injector')
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    try:
        injector = FaultInjector(node, args.topic)
        t_end = time.monotonic() + args.wait
        while not injector.ready:
            ex.spin_once(timeout_sec=0.05)
            if time.monotonic() > t_end:
                print(f'faults: no sample on {args.topic} within {args.wait} s', file=sys.stderr)
                return 2
        for _ in range(args.count):
            stamp = injector.inject(args.kind)
            print(f'injected {args.kind} on {args.topic} (stamp {stamp})', flush=True)
            t_next = time.monotonic() + 1.0 / args.rate
            while time.monotonic() < t_next:
                ex.spin_once(timeout_sec=max(0.0, t_next - time.monotonic()))
        return 0
    except KeyboardInterrupt:
        return 130
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
