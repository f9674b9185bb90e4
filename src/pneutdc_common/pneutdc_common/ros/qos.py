"""QoS profiles of the pneutdc topics.

* :data:`CONTROL_QOS` for the 1 kHz loop topics;
* :data:`LATCHED_QOS` (transient local, depth 1) for state topics such as ``tdc/active``.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = ['CONTROL_QOS', 'LATCHED_QOS']

#: QoS of the 1 kHz control-loop topics: reliable (a lock-step run must not lose a sample),
#: keep last 5000 (five seconds: a subscriber such as the recorder may fall that far behind,
#: e.g. through a pause of the machine, without loss), volatile.
CONTROL_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    depth=5000,
    durability=DurabilityPolicy.VOLATILE,
)

#: QoS of state topics (e.g. tdc/active): the last value reaches late subscribers.
LATCHED_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
