"""``tdc_controller``: Eq. (9) as a ROS 2 node (thin shell around TimeDelayController).

Subscribes ``payload/state_estimate`` (JointState named vector of the estimator), publishes
``tdc/pressure_demand`` (JointState named vector: ``desired_pressure`` [Pa, dynamic] and
``blend``, the bumpless ramp factor in [0, 1]; the compensator drives the valve only while
``blend`` > 0) and the latched ``tdc/active`` (std_msgs/Bool). ``~/enable``
(std_srvs/SetBool) switches TDC on and off with the bumpless ramp; so does the ``enabled``
parameter. Gains, reference model, output limit and ramp time can be set live; a rejected
value answers with the reason (e.g. b outside (0, 2 m/Ap)).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import SetBool

from pneutdc_common import topics
from pneutdc_common.cdr import NamedVectorCodec, decode_named
from pneutdc_common.errors import RecordError
from pneutdc_common.ros.diagnostics import Diagnostics
from pneutdc_common.ros.parameters import LiveParameters, declare
from pneutdc_common.ros.qos import CONTROL_QOS, LATCHED_QOS
from pneutdc_common.ros.spin import NodeShell, run
from pneutdc_common.safety import SilenceWatchdog
from pneutdc_common.samples import StampPairer
from pneutdc_common.shared import SHARED_PARAMETERS
from pneutdc_controller.config import TDC_PARAMETERS, tdc_config
from pneutdc_controller.tdc import TdcConfig, TimeDelayController

__all__ = ['TdcControllerNode', 'main']

#: Largest plausible |value| of each entry of the state estimate (m, m/s, m/s^2, Pa): an
#: estimate beyond these is rejected at the boundary.
STATE_LIMITS = (0.1, 1.0, 50.0, 1e6)


class TdcControllerNode(NodeShell):
    """TDC node; see the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('tdc_controller', **kwargs)
        specs = SHARED_PARAMETERS + TDC_PARAMETERS
        self.values = declare(self, specs)
        config = tdc_config(self.values)
        for warning in config.warnings:
            self.get_logger().warning(warning)
        self.core = TimeDelayController(config)
        if self.values['enabled']:
            self.core.enable(immediately=True)
        self.live = LiveParameters(self, specs, self.values, self._build, self._apply)
        period_ns = int(round(1e9 / self.values['sample_rate']))
        self.stale_limit = int(self.values['stale_samples'])
        # plausibility bounds of the estimate [m, m/s, m/s^2, Pa]: far beyond any table
        self.pairer = StampPairer(
            ('state',),
            period_ns,
            limits={'state': STATE_LIMITS},
            max_fill=self.stale_limit,
        )
        self._jumps = 0
        self.watchdog = SilenceWatchdog(self.values['input_timeout'], 0.02)
        self._reported_trips = 0
        self.bad_messages = 0
        self.pub = self.create_publisher(JointState, topics.PRESSURE_DEMAND, CONTROL_QOS)
        self.pub_active = self.create_publisher(Bool, topics.TDC_ACTIVE, LATCHED_QOS)
        self.create_subscription(
            JointState, topics.STATE_ESTIMATE, self._on_state, CONTROL_QOS, raw=True
        )
        self._codec = NamedVectorCodec('chamber', topics.DEMAND_NAMES)
        self.create_service(SetBool, '~/enable', self._on_enable)
        self.diagnostics = Diagnostics(self)
        self.create_timer(1.0, self._publish_diagnostics)
        self.create_timer(self.watchdog.period, self._watch_silence)
        self._active: bool | None = None
        self._publish_active()

    def _build(self, values: Mapping[str, Any]) -> TdcConfig:
        return tdc_config(values)

    def _apply(self, config: TdcConfig) -> None:
        self.core.reconfigure(config)
        for warning in config.warnings:
            self.get_logger().warning(warning)
        if self.values['enabled'] and not self.core.enabled:
            self._enable()
        elif not self.values['enabled'] and self.core.enabled:
            self.core.disable()

    def _enable(self) -> None:
        fault = self.core.fault
        if fault is not None:
            self.get_logger().info(f're-armed after: {fault}')
        self.core.enable()
        self.watchdog.restart()  # the input gets a fresh timeout

    def _report_trips(self) -> None:
        """Log and report every trip of the core once: the one trip path of the node."""
        trips = self.core.latch.trips
        if len(trips) != self._reported_trips:
            for trip in trips[self._reported_trips :]:
                self.get_logger().error(f'TDC tripped off: {trip.reason}; re-arm with ~/enable')
            self._reported_trips = len(trips)
            self.values['enabled'] = False
            self._publish_diagnostics()
        self._publish_active()

    def _watch_silence(self) -> None:
        silent = self.watchdog.check()
        if silent is not None and self.core.enabled:
            self.core.trip(f'{topics.STATE_ESTIMATE}: no sample for {silent:.3f} s')
            self._report_trips()

    def _on_enable(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        if request.data:
            self._enable()
        else:
            self.core.disable()
        self.values['enabled'] = bool(request.data)
        response.success = True
        response.message = 'TDC ramping on' if request.data else 'TDC ramping off'
        self.get_logger().info(response.message)
        return response

    def _publish_active(self) -> None:
        active = self.core.active
        if active != self._active:
            self._active = active
            self.pub_active.publish(Bool(data=active))

    def _on_state(self, raw: bytes) -> None:
        try:
            decoded = decode_named(raw, topics.STATE_NAMES)
        except RecordError:
            decoded = None
        if decoded is None:
            self.bad_messages += 1
            return
        self.watchdog.arrived()
        stamp, values = decoded
        samples = self.pairer.push('state', stamp, values)
        if self.pairer.counters.jumps != self._jumps:
            self._jumps = self.pairer.counters.jumps
            if self.core.enabled:
                self.core.trip(
                    f'{topics.STATE_ESTIMATE} stale: a gap of more than {self.stale_limit} '
                    'samples',
                    stamp_ns=stamp,
                )
        for s in samples:
            x, v, a, p = s.values['state']
            u = self.core.step(x, v, a, p)
            self.pub.publish(self._codec.encode(s.stamp, (u, self.core.blend)))
        self._report_trips()

    def _publish_diagnostics(self) -> None:
        c = self.pairer.counters
        values = {
            'enabled': self.core.enabled,
            'blend': self.core.blend,
            'gain': self.core.config.gain,
            'output_limited': self.core.limited,
            'last_demand_pa': self.core.output,
            'bad_messages': self.bad_messages,
            'rejected_parameter_sets': self.live.rejected,
            **c.as_dict(),
        }
        warn = c.rejected() or c.filled or self.bad_messages or self.core.config.warnings
        level = Diagnostics.WARN if warn else Diagnostics.OK
        message = 'TDC on' if self.core.enabled else 'TDC off (passive)'
        if self.core.fault is not None:
            level, message = Diagnostics.ERROR, f'TRIPPED OFF: {self.core.fault}'
        values.update(trips=len(self.core.latch.trips), fault=self.core.fault)
        self.diagnostics.publish([(level, 'tdc', message, values)])


def main(args: list[str] | None = None) -> int:
    """Console script ``tdc_controller``."""
    return run([TdcControllerNode], args)


if __name__ == '__main__':  # pragma: no cover
    raise SystemExit(main())
