"""Message helpers: stamps and the message objects the node shells build.

The 1 kHz hot path uses the raw CDR codecs of :mod:`pneutdc_common.cdr`, which produce the
same bytes as these builders (``tests/pneutdc_common/test_cdr.py`` checks it); these are for
tests, tools and the slower topics.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
import math

from builtin_interfaces.msg import Time
from sensor_msgs.msg import FluidPressure, Imu, JointState

__all__ = [
    'fluid_pressure',
    'imu',
    'named_values',
    'ns_from_stamp',
    'read_named',
    'stamp_from_ns',
]

_NS = 1_000_000_000


def stamp_from_ns(t_ns: int) -> Time:
    """builtin_interfaces/Time from integer nanoseconds."""
    return Time(sec=int(t_ns // _NS), nanosec=int(t_ns % _NS))


def ns_from_stamp(stamp: Time) -> int:
    """Integer nanoseconds from builtin_interfaces/Time."""
    return stamp.sec * _NS + stamp.nanosec


def imu(stamp_ns: int, frame_id: str, accel_z: float, variance: float) -> Imu:
    """sensor_msgs/Imu carrying a vertical acceleration only.

    Orientation and angular velocity are not measured (their covariance[0] is -1, as
    sensor_msgs/Imu specifies); x and y acceleration are not measured either (zero, with a
    variance of 1e6 (m/s^2)^2 meaning "unknown").
    """
    msg = Imu()
    msg.header.stamp = stamp_from_ns(stamp_ns)
    msg.header.frame_id = frame_id
    msg.orientation_covariance[0] = -1.0
    msg.angular_velocity_covariance[0] = -1.0
    msg.linear_acceleration.z = accel_z
    cov = msg.linear_acceleration_covariance
    cov[0] = cov[4] = 1e6
    cov[8] = variance
    return msg


def fluid_pressure(
    stamp_ns: int, frame_id: str, absolute: float, variance: float
) -> FluidPressure:
    """sensor_msgs/FluidPressure with the *absolute* pressure [Pa] (ROS convention)."""
    msg = FluidPressure()
    msg.header.stamp = stamp_from_ns(stamp_ns)
    msg.header.frame_id = frame_id
    msg.fluid_pressure = absolute
    msg.variance = variance
    return msg


def named_values(
    stamp_ns: int, frame_id: str, names: Sequence[str], values: Iterable[float]
) -> JointState:
    """sensor_msgs/JointState used as a stamped vector of named SI values (in ``position``).

    ``velocity`` and ``effort`` are as long as ``position`` and NaN (not measured), the layout
    of :class:`pneutdc_common.cdr.NamedVectorCodec` that every CDR reader decodes.
    """
    msg = JointState()
    msg.header.stamp = stamp_from_ns(stamp_ns)
    msg.header.frame_id = frame_id
    msg.name = list(names)
    msg.position = [float(v) for v in values]
    msg.velocity = [math.nan] * len(msg.name)
    msg.effort = [math.nan] * len(msg.name)
    return msg


def read_named(msg: JointState, names: Sequence[str]) -> tuple[float, ...] | None:
    """Values of ``names`` from a named-vector JointState, or None if one is missing."""
    if list(msg.name) == list(names):
        return tuple(msg.position)
    lookup = dict(zip(msg.name, msg.position, strict=False))
    try:
        return tuple(lookup[n] for n in names)
    except KeyError:
        return None
