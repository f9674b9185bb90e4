"""``state_estimator``: Section 3.1 estimator as a ROS 2 node (thin shell around StateEstimator).

Subscribes ``payload/accel`` (sensor_msgs/Imu, ``linear_acceleration.z``) and
``chamber/pressure`` (sensor_msgs/FluidPressure, absolute), pairs them by header stamp
(:class:`~pneutdc_plant.samples.StampPairer`: NaN, out-of-range and stale samples are
rejected and counted, lost ones held over) and publishes ``payload/state_estimate``
(sensor_msgs/JointState used as a stamped named vector, see :data:`STATE_NAMES`).
"""

from __future__ import annotations

from rclpy.node import Node
from sensor_msgs.msg import FluidPressure, Imu, JointState

from pneutdc_controller.config import ESTIMATOR_PARAMETERS, estimator_config
from pneutdc_controller.estimator import StateEstimator
from pneutdc_plant.cdr import NamedVectorCodec, decode_fluid_pressure, decode_imu_z
from pneutdc_plant.config import SHARED_PARAMETERS
from pneutdc_plant.errors import RecordError
from pneutdc_plant.rosnode import CONTROL_QOS, Diagnostics, declare, run
from pneutdc_plant.samples import StampPairer

__all__ = ['STATE_NAMES', 'StateEstimatorNode', 'main']

#: Names in ``payload/state_estimate`` (values in ``position``, SI units, dynamic pressure).
STATE_NAMES = (
    'payload_displacement',
    'payload_velocity',
    'payload_accel_filtered',
    'chamber_pressure_filtered',
)


class StateEstimatorNode(Node):
    """State estimator node; see the module docstring."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__('state_estimator', **kwargs)
        self.values = declare(self, SHARED_PARAMETERS + ESTIMATOR_PARAMETERS)
        v = self.values
        self.core = StateEstimator(estimator_config(v))
        self.p0 = v['static_pressure']
        period_ns = int(round(1e9 / v['sample_rate']))
        self.pairer = StampPairer(
            ('accel', 'pressure'),
            period_ns,
            limits={'accel': v['accel_range'], 'pressure': v['pressure_range']},
        )
        self.pub = self.create_publisher(JointState, 'payload/state_estimate', CONTROL_QOS)
        self.create_subscription(Imu, 'payload/accel', self._on_accel, CONTROL_QOS, raw=True)
        self.create_subscription(
            FluidPressure, 'chamber/pressure', self._on_pressure, CONTROL_QOS, raw=True
        )
        self.diagnostics = Diagnostics(self)
        self.create_timer(1.0, self._publish_diagnostics)
        self._codec = NamedVectorCodec('payload', STATE_NAMES)
        self.bad_messages = 0

    def _on_accel(self, raw: bytes) -> None:
        try:
            stamp, accel = decode_imu_z(raw)
        except RecordError:
            self.bad_messages += 1
            return
        self._emit(self.pairer.push('accel', stamp, (accel,)))

    def _on_pressure(self, raw: bytes) -> None:
        try:
            stamp, absolute = decode_fluid_pressure(raw)
        except RecordError:
            self.bad_messages += 1
            return
        self._emit(self.pairer.push('pressure', stamp, (absolute - self.p0,)))

    def _emit(self, samples: list) -> None:
        for s in samples:
            est = self.core.step(s.values['accel'][0], s.values['pressure'][0])
            self.pub.publish(self._codec.encode(s.stamp, est))

    def _publish_diagnostics(self) -> None:
        c = self.pairer.counters
        bad = c.rejected() or c.filled or c.jumps or self.bad_messages
        level = Diagnostics.WARN if bad else Diagnostics.OK
        message = 'rejected or lost input samples' if bad else 'running'
        values = {'bad_messages': self.bad_messages, **c.as_dict()}
        self.diagnostics.publish([(level, 'estimator', message, values)])


def main(args: list[str] | None = None) -> int:
    """Console script ``state_estimator``."""
    return run([StateEstimatorNode], args)


if __name__ == '__main__':  # pragma: no cover
    raise SystemExit(main())
