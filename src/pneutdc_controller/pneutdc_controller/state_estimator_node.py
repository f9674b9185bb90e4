"""``state_estimator``: Section 3.1 estimator as a ROS 2 node (thin shell around StateEstimator).

Subscribes ``payload/accel`` (sensor_msgs/Imu, ``linear_acceleration.z``) and
``chamber/pressure`` (sensor_msgs/FluidPressure, absolute), pairs them by header stamp
(:class:`~pneutdc_common.samples.StampPairer`: NaN, out-of-range and stale samples are
rejected and counted, lost ones held over) and publishes ``payload/state_estimate``
(sensor_msgs/JointState used as a stamped named vector, see :data:`STATE_NAMES`).
"""

from __future__ import annotations

from typing import Any

from sensor_msgs.msg import FluidPressure, Imu, JointState

from pneutdc_common import topics
from pneutdc_common.cdr import NamedVectorCodec, decode_fluid_pressure, decode_imu_z
from pneutdc_common.errors import RecordError
from pneutdc_common.ros.diagnostics import Diagnostics
from pneutdc_common.ros.parameters import declare
from pneutdc_common.ros.qos import CONTROL_QOS
from pneutdc_common.ros.spin import NodeShell, run
from pneutdc_common.safety import SilenceWatchdog, StaleChannels
from pneutdc_common.samples import PairedSample, StampPairer
from pneutdc_common.shared import SHARED_PARAMETERS
from pneutdc_controller.config import ESTIMATOR_PARAMETERS, estimator_config
from pneutdc_controller.estimator import StateEstimator

__all__ = ['StateEstimatorNode', 'main']


class StateEstimatorNode(NodeShell):
    """State estimator node; see the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('state_estimator', **kwargs)
        self.values = declare(self, SHARED_PARAMETERS + ESTIMATOR_PARAMETERS)
        v = self.values
        self.core = StateEstimator(estimator_config(v))
        self.p0 = v['static_pressure']
        period_ns = int(round(1e9 / v['sample_rate']))
        self.stale_limit = int(v['stale_samples'])
        self.pairer = StampPairer(
            ('accel', 'pressure'),
            period_ns,
            limits={'accel': v['accel_range'], 'pressure': v['pressure_range']},
            max_fill=self.stale_limit,
            max_pending=1000,  # a burst (one topic's backlog before the other's) still pairs
        )
        self.inputs = StaleChannels(self.pairer, self.stale_limit)
        self.watchdog = SilenceWatchdog(v['input_timeout'], 0.1)
        self._topics = {'accel': topics.PAYLOAD_ACCEL, 'pressure': topics.CHAMBER_PRESSURE}
        self.stale: str | None = None  # topic that went stale, until it is back
        self.suppressed = 0
        self._jumps = 0
        self._silent_reported = False
        self.bad_messages = 0
        self.pub = self.create_publisher(JointState, topics.STATE_ESTIMATE, CONTROL_QOS)
        self.create_subscription(Imu, topics.PAYLOAD_ACCEL, self._on_accel, CONTROL_QOS, raw=True)
        self.create_subscription(
            FluidPressure, topics.CHAMBER_PRESSURE, self._on_pressure, CONTROL_QOS, raw=True
        )
        self.diagnostics = Diagnostics(self)
        self.create_timer(1.0, self._publish_diagnostics)
        self.create_timer(self.watchdog.period, self._watch_silence)
        self._codec = NamedVectorCodec('payload', topics.STATE_NAMES)

    @property
    def stale_events(self) -> int:
        """Times an input went stale."""
        return self.inputs.events

    def _on_accel(self, raw: bytes) -> None:
        try:
            stamp, accel = decode_imu_z(raw)
        except RecordError:
            self.bad_messages += 1
            return
        self._arrived('accel', stamp, (accel,))

    def _on_pressure(self, raw: bytes) -> None:
        try:
            stamp, absolute = decode_fluid_pressure(raw)
        except RecordError:
            self.bad_messages += 1
            return
        self._arrived('pressure', stamp, (absolute - self.p0,))

    def _arrived(self, channel: str, stamp: int, values: tuple[float, ...]) -> None:
        self.watchdog.arrived()
        samples = self.inputs.push(channel, stamp, values)
        self._set_stale(self._topics[self.inputs.stale] if self.inputs.stale else None)
        self._emit(samples)

    def _set_stale(self, stale: str | None) -> None:
        if stale and not self.stale:
            self.get_logger().error(
                f'{stale} stale: more than {self.stale_limit} samples behind; the state '
                'estimate is withheld'
            )
            self.stale = stale
            self._publish_diagnostics()
        elif self.stale and not stale:
            self.get_logger().info(f'{self.stale} back: publishing the state estimate again')
        self.stale = stale

    def _emit(self, samples: list[PairedSample]) -> None:
        if self.pairer.counters.jumps != self._jumps:  # time base broken: restart the filters
            self._jumps = self.pairer.counters.jumps
            self.core.reset()
        for s in samples:
            est = self.core.step(s.values['accel'][0], s.values['pressure'][0])
            if self.stale or s.held:
                self.suppressed += 1  # a held channel: the estimate is withheld
                continue
            self.pub.publish(self._codec.encode(s.stamp, est))

    def _watch_silence(self) -> None:
        silent = self.watchdog.check() is not None
        if silent and not self._silent_reported:
            self._publish_diagnostics()  # say it now, not at the next 1 Hz report
        self._silent_reported = silent

    def _publish_diagnostics(self) -> None:
        c = self.pairer.counters
        bad = c.rejected() or c.filled or c.jumps or c.unpaired or self.bad_messages
        level = Diagnostics.WARN if bad else Diagnostics.OK
        message = 'rejected or lost input samples' if bad else 'running'
        silence = self.watchdog.silence()
        if self.stale:
            level, message = Diagnostics.ERROR, f'{self.stale} stale: estimate withheld'
        elif self.watchdog.started and silence > self.watchdog.timeout:
            level = Diagnostics.ERROR
            message = (
                f'{topics.PAYLOAD_ACCEL} and {topics.CHAMBER_PRESSURE}: no sample for '
                f'{silence:.2f} s'
            )
        values = {
            'bad_messages': self.bad_messages,
            'stale_events': self.stale_events,
            'estimates_withheld': self.suppressed,
            **c.as_dict(),
        }
        self.diagnostics.publish([(level, 'estimator', message, values)])


def main(args: list[str] | None = None) -> int:
    """Console script ``state_estimator``."""
    return run([StateEstimatorNode], args)


if __name__ == '__main__':  # pragma: no cover
    raise SystemExit(main())
