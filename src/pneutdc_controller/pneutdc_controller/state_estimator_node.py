"""``state_estimator``: Section 3.1 estimator as a ROS 2 node (thin shell around StateEstimator).

Subscribes ``payload/accel`` (sensor_msgs/Imu, ``linear_acceleration.z``) and
``chamber/pressure`` (sensor_msgs/FluidPressure, absolute), pairs them by header stamp
(:class:`~pneutdc_common.samples.StampPairer`: NaN, out-of-range and stale samples are
rejected and counted, lost ones held over) and publishes ``payload/state_estimate``
(sensor_msgs/JointState used as a stamped named vector, see :data:`STATE_NAMES`).
"""

from __future__ import annotations

import time

from rclpy.node import Node
from sensor_msgs.msg import FluidPressure, Imu, JointState

from pneutdc_common.cdr import NamedVectorCodec, decode_fluid_pressure, decode_imu_z
from pneutdc_common.errors import RecordError
from pneutdc_common.ros.diagnostics import Diagnostics
from pneutdc_common.ros.parameters import declare
from pneutdc_common.ros.qos import CONTROL_QOS
from pneutdc_common.ros.spin import run
from pneutdc_common.samples import StampPairer
from pneutdc_common.shared import SHARED_PARAMETERS
from pneutdc_common.timing import Watchdog
from pneutdc_common.topics import STATE_NAMES
from pneutdc_controller.config import ESTIMATOR_PARAMETERS, estimator_config
from pneutdc_controller.estimator import StateEstimator

__all__ = ['STATE_NAMES', 'StateEstimatorNode', 'main']


class StateEstimatorNode(Node):
    """State estimator node; see the module docstring."""

    def __init__(self, **kwargs: object) -> None:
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
        self._period_ns = period_ns
        self._arrival = {'accel': 0.0, 'pressure': 0.0}  # monotonic arrival per channel
        self.stale: str | None = None  # topic that went stale, until it is back
        self.stale_events = 0
        self.suppressed = 0
        self._last_rx = None  # monotonic time of the last input message
        self._jumps = 0
        self._topics = {'accel': 'payload/accel', 'pressure': 'chamber/pressure'}
        self.pub = self.create_publisher(JointState, 'payload/state_estimate', CONTROL_QOS)
        self.create_subscription(Imu, 'payload/accel', self._on_accel, CONTROL_QOS, raw=True)
        self.create_subscription(
            FluidPressure, 'chamber/pressure', self._on_pressure, CONTROL_QOS, raw=True
        )
        self.diagnostics = Diagnostics(self)
        self.create_timer(1.0, self._publish_diagnostics)
        self._watchdog = Watchdog(0.1)
        self.create_timer(self._watchdog.period, self._watch_silence)
        self._silent_reported = False
        self._codec = NamedVectorCodec('payload', STATE_NAMES)
        self.bad_messages = 0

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
        now = time.monotonic()
        self._last_rx = now
        newest = self.pairer.newest.get(channel)
        samples = self.pairer.push(channel, stamp, values)
        if self.pairer.newest.get(channel) != newest:
            self._arrival[channel] = now  # a new valid message, paired or arriving late
        # A channel is stale when the other has run more than stale_samples samples ahead of
        # it and nothing of it arrived for a period (a burst is not staleness): the samples
        # waiting for it are delivered with its last values, and the estimate is withheld.
        # Its late messages count as arrivals, so it recovers when they come again.
        stale = None
        for ch in self.pairer.behind(self.stale_limit):
            if now - self._arrival[ch] > self._period_ns / 1e9:
                stale = self._topics[ch]
        if stale:
            samples += self.pairer.flush()
        self._set_stale(stale)
        self._emit(samples)

    def _set_stale(self, stale: str | None) -> None:
        if stale and not self.stale:
            self.stale_events += 1
            self.get_logger().error(
                f'{stale} stale: more than {self.stale_limit} samples behind; the state '
                'estimate is withheld'
            )
            self.stale = stale
            self._publish_diagnostics()
        elif self.stale and not stale:
            self.get_logger().info(f'{self.stale} back: publishing the state estimate again')
        self.stale = stale

    def _emit(self, samples: list) -> None:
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
        if not self._watchdog.awake() or self._last_rx is None:
            return
        silent = time.monotonic() - self._last_rx > self.values['input_timeout']
        if silent and not self._silent_reported:
            self._publish_diagnostics()  # say it now, not at the next 1 Hz report
        self._silent_reported = silent

    def _publish_diagnostics(self) -> None:
        c = self.pairer.counters
        bad = c.rejected() or c.filled or c.jumps or self.bad_messages
        level = Diagnostics.WARN if bad else Diagnostics.OK
        message = 'rejected or lost input samples' if bad else 'running'
        silent = self._last_rx is not None and (
            time.monotonic() - self._last_rx > self.values['input_timeout']
        )
        if self.stale:
            level, message = Diagnostics.ERROR, f'{self.stale} stale: estimate withheld'
        elif silent:
            level = Diagnostics.ERROR
            message = (
                f'payload/accel and chamber/pressure: no sample for '
                f'{time.monotonic() - self._last_rx:.2f} s'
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
