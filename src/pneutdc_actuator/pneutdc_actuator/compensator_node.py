"""``actuator_compensator``: Fig. 9 compensator as a ROS 2 node (thin shell).

Subscribes ``tdc/pressure_demand`` (JointState: ``desired_pressure`` [Pa, dynamic],
``blend``) and ``chamber/pressure`` (FluidPressure, absolute), pairs them by stamp, and
publishes ``valve/command`` (std_msgs/Float64 [V], clamped to the valve range): the bias
voltage while the TDC is off, feedforward + PD feedback while it is on. Whether the valve
may be driven (TDC on, demand fresh, no fault) is decided by
:class:`~pneutdc_actuator.supervisor.ValveSupervisor`, the same object the offline simulator
steps. Gains, limits and bias can be set live.
"""

from __future__ import annotations

from collections.abc import Mapping
import time
from typing import Any

from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64

from pneutdc_actuator.compensator import CompensatorConfig, PressureCompensator
from pneutdc_actuator.config import COMPENSATOR_PARAMETERS, compensator_config
from pneutdc_actuator.supervisor import BIAS, PAIR, ValveSupervisor
from pneutdc_common import topics
from pneutdc_common.cdr import FloatCodec, decode_fluid_pressure, decode_named
from pneutdc_common.errors import RecordError
from pneutdc_common.ros.diagnostics import Diagnostics
from pneutdc_common.ros.parameters import LiveParameters, declare
from pneutdc_common.ros.qos import CONTROL_QOS
from pneutdc_common.ros.spin import NodeShell, run
from pneutdc_common.samples import PairedSample, StampPairer
from pneutdc_common.shared import SHARED_PARAMETERS

__all__ = ['CompensatorNode', 'main']


class CompensatorNode(NodeShell):
    """Compensator node; see the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('actuator_compensator', **kwargs)
        specs = SHARED_PARAMETERS + COMPENSATOR_PARAMETERS
        self.values = declare(self, specs)
        v = self.values
        period_ns = int(round(1e9 / v['sample_rate']))
        self.p0 = v['static_pressure']
        self.period_ns = period_ns
        self.supervisor = ValveSupervisor(
            PressureCompensator(compensator_config(v)),
            period_ns,
            int(v['stale_samples']),
            v['input_timeout'],
        )
        self.core = self.supervisor.core
        self.live = LiveParameters(self, specs, v, self._build, self.supervisor.reconfigure)
        limit = v['pressure_range']
        self.pairer = StampPairer(
            ('demand', 'pressure'),
            period_ns,
            limits={'demand': limit, 'pressure': limit},
            max_fill=0,  # a lost sample gets no command (the plant holds the last one)
            max_pending=int(v['stale_samples']) + 1,
        )
        self._last_demand_epoch: int | None = None  # system time of the newest demand [ns]
        self._reported_trips = 0
        self.trip_wall_ns: int | None = None  # system time when the last trip was reported
        self.bad_messages = 0
        self.pub = self.create_publisher(Float64, topics.VALVE_COMMAND, CONTROL_QOS)
        self.create_subscription(
            JointState, topics.PRESSURE_DEMAND, self._on_demand, CONTROL_QOS, raw=True
        )
        self.create_subscription(
            FluidPressure, topics.CHAMBER_PRESSURE, self._on_pressure, CONTROL_QOS, raw=True
        )
        self.diagnostics = Diagnostics(self)
        self.create_timer(1.0, self._publish_diagnostics)
        self.create_timer(self.supervisor.pressure_watchdog.period, self._check)

    def _build(self, values: Mapping[str, Any]) -> CompensatorConfig:
        return compensator_config(values)

    # -- inputs ---------------------------------------------------------------------------
    def _on_demand(self, raw: bytes) -> None:
        try:
            decoded = decode_named(raw, topics.DEMAND_NAMES)
        except RecordError:
            decoded = None
        if decoded is None:
            self.bad_messages += 1
            return
        stamp, (desired, blend) = decoded
        reason = self.pairer.value_reason('demand', (desired, blend))
        if reason is not None:  # rejected and counted in every state, tripped or not
            self.pairer.count_rejected(reason, 'demand')
            return
        verdict = self.supervisor.demand(stamp, blend)
        if verdict == 'rearmed':
            self.pairer.reset()
            self.get_logger().info('re-armed: TDC seen off after the fault')
        if verdict != PAIR:
            return
        accepted = self.pairer.counters.accepted.get('demand', 0)
        samples = self.pairer.push('demand', stamp, (desired, blend))
        if self.pairer.counters.accepted.get('demand', 0) > accepted:  # not a forged stamp
            self.supervisor.demand_taken(stamp)
            self._last_demand_epoch = time.time_ns()
        self._emit(samples)

    def _on_pressure(self, raw: bytes) -> None:
        try:
            stamp, absolute = decode_fluid_pressure(raw)
        except RecordError:
            self.bad_messages += 1
            return
        pressure = absolute - self.p0
        if self._plausible(stamp, pressure):
            verdict = self.supervisor.pressure(stamp)
            self._report_trips()
        else:  # rejected and counted by the pairer; it clocks nothing
            verdict = BIAS if self.supervisor.latch.tripped else PAIR
        if verdict == BIAS:
            self.pub.publish(FloatCodec.encode(self.core.hold()))  # safe: bias, every sample
            return
        self._emit(self.pairer.push('pressure', stamp, (pressure,)))

    def _plausible(self, stamp: int, pressure: float) -> bool:
        """Whether this pressure sample may clock the staleness test.

        Not if the pairer will reject it: a bad value or a forged stamp far ahead must be
        counted, not trip the valve.
        """
        if self.pairer.value_reason('pressure', (pressure,)) is not None:
            return False
        newest = self.pairer.newest.get('pressure')
        return newest is None or stamp - newest <= self.pairer.max_ahead * self.period_ns

    def _check(self) -> None:
        if self.supervisor.check():
            self.pub.publish(FloatCodec.encode(self.core.hold()))
            self._report_trips()

    def _emit(self, samples: list[PairedSample]) -> None:
        for s in samples:
            desired, blend = s.values['demand']
            volts = self.supervisor.command(desired, s.values['pressure'][0], blend > 0.0)
            self.pub.publish(FloatCodec.encode(volts))
        self._report_trips()

    # -- reporting ------------------------------------------------------------------------
    def _report_trips(self) -> None:
        """Log and report every trip of the supervisor once (the one trip path)."""
        trips = self.supervisor.latch.trips
        if len(trips) == self._reported_trips:
            return
        for trip in trips[self._reported_trips :]:
            self.get_logger().error(f'safe state, valve at bias: {trip.reason}')
        self._reported_trips = len(trips)
        self.trip_wall_ns = time.time_ns()
        self.pairer.reset()
        self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        sup = self.supervisor
        c = self.pairer.counters
        last = sup.latch.last
        values = {
            'state': sup.state,
            'engaged': sup.engaged,
            'valve_voltage': self.core.output,
            'saturations': self.core.saturations,
            'rejected_non_finite': self.core.rejected,
            'bad_messages': self.bad_messages,
            'rejected_parameter_sets': self.live.rejected,
            **c.as_dict(),
        }
        warn = c.rejected() or c.filled or self.core.saturations or self.bad_messages
        level = Diagnostics.WARN if warn else Diagnostics.OK
        message = 'driving the valve' if sup.engaged else 'valve at bias (passive)'
        if sup.fault is not None:
            level, message = Diagnostics.ERROR, f'SAFE STATE, valve at bias: {sup.fault}'
        values.update(
            trips=len(sup.latch.trips),
            safe_commands=sup.safe_commands,
            fault=sup.fault,
            trip_stamp_ns=last.stamp_ns if last is not None else None,
            trip_wall_ns=self.trip_wall_ns,
            last_demand_wall_ns=self._last_demand_epoch,
            last_demand_stamp_ns=sup.last_demand,
        )
        self.diagnostics.publish([(level, 'compensator', message, values)])


def main(args: list[str] | None = None) -> int:
    """Console script ``actuator_compensator``."""
    return run([CompensatorNode], args)


if __name__ == '__main__':  # pragma: no cover
    raise SystemExit(main())
