"""The plant side's sensor topics: what ``plant_sim`` and ``sensor_bridge`` both publish."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from rclpy.node import Node
from sensor_msgs.msg import FluidPressure, Imu

from pneutdc_common import topics
from pneutdc_common.cdr import ImuCodec, PressureCodec
from pneutdc_common.ros.qos import CONTROL_QOS

__all__ = ['SensorPublishers']


class SensorPublishers:
    """The three sensor topics of an isolator, from the plant simulator or the rig bridge.

    ``base/accel``, ``payload/accel`` (sensor_msgs/Imu, vertical axis) and
    ``chamber/pressure`` (sensor_msgs/FluidPressure, absolute), with CONTROL_QOS.

    Messages are serialized by the raw CDR codecs of :mod:`pneutdc_common.cdr` (the same
    bytes as :func:`imu` and :func:`fluid_pressure`, at half the cost). Frame ids and
    variances come from the node's ``*_frame_id`` and ``*_noise`` parameters. ``prefix``
    puts the three topics under a namespace of their own (``'mount_fl/'``: one mount of the
    four-mount table).
    """

    def __init__(self, node: Node, values: Mapping[str, Any], prefix: str = '') -> None:
        self.base = node.create_publisher(Imu, prefix + topics.BASE_ACCEL, CONTROL_QOS)
        self.payload = node.create_publisher(Imu, prefix + topics.PAYLOAD_ACCEL, CONTROL_QOS)
        self.pressure = node.create_publisher(
            FluidPressure, prefix + topics.CHAMBER_PRESSURE, CONTROL_QOS
        )
        self._base = ImuCodec(values['base_frame_id'], values['base_accel_noise'] ** 2)
        self._payload = ImuCodec(values['payload_frame_id'], values['payload_accel_noise'] ** 2)
        self._pressure = PressureCodec(values['chamber_frame_id'], values['pressure_noise'] ** 2)

    @property
    def publishers(self) -> tuple[Any, Any, Any]:
        """(base, payload, pressure) publishers."""
        return self.base, self.payload, self.pressure

    def publish(
        self, stamp_ns: int, base_accel: float, payload_accel: float, chamber_pressure: float
    ) -> None:
        """Publish one sample: accelerations [m/s^2], absolute chamber pressure [Pa].

        The payload and the pressure go first: they are what the control loop waits for.
        """
        self.payload.publish(self._payload.encode(stamp_ns, payload_accel))
        self.pressure.publish(self._pressure.encode(stamp_ns, chamber_pressure))
        self.base.publish(self._base.encode(stamp_ns, base_accel))
