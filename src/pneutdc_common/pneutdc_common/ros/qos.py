"""QoS profiles of the pneutdc topics.

* :data:`CONTROL_QOS` for the 1 kHz loop topics;
* :data:`SENSOR_QOS` (best effort, keep last 5000) for the inputs a lab's own drivers may
  publish: a best-effort subscription receives from reliable and best-effort publishers
  (``qos_profile_sensor_data``, what most drivers use) alike;
* :data:`LATCHED_QOS` (transient local, depth 1) for state topics such as ``tdc/active``.

Every subscription of a loop node is created with
:class:`~rclpy.qos_overriding_options.QoSOverridingOptions`, so
``qos_overrides.<topic>.subscription.reliability`` (history, depth) in a parameter file
changes it, as for C++ nodes.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = ['CONTROL_QOS', 'LATCHED_QOS', 'SENSOR_QOS']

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

#: QoS of the sensor inputs (payload/accel, chamber/pressure at the estimator and the
#: compensator): best effort, so a driver publishing with ``qos_profile_sensor_data`` is
#: received as well as a reliable publisher (plant_sim, sensor_bridge). In lockstep at most
#: two samples are in flight, so nothing is lost on one machine; a sample lost on a network
#: is held over (``stale_samples``) and counted.
SENSOR_QOS = QoSProfile(
    reliability=ReliabilityPolicy.BEST_EFFORT,
    history=HistoryPolicy.KEEP_LAST,
    depth=5000,
    durability=DurabilityPolicy.VOLATILE,
)
