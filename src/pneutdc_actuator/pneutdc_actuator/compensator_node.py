"""``actuator_compensator``: Fig. 9 compensator as a ROS 2 node (thin shell).

Subscribes ``tdc/pressure_demand`` (JointState: ``desired_pressure`` [Pa, dynamic],
``blend``) and ``chamber/pressure`` (FluidPressure, absolute), pairs them by stamp, and
publishes ``valve/command`` (std_msgs/Float64 [V], clamped to the valve range): the bias
voltage while the TDC is off, feedforward + PD feedback while it is on. Gains, limits and
bias can be set live.
"""

from __future__ import annotations

import time
from typing import Any

from rclpy.node import Node
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64

from pneutdc_actuator.compensator import CompensatorConfig, PressureCompensator
from pneutdc_actuator.config import COMPENSATOR_PARAMETERS, compensator_config
from pneutdc_common.cdr import FloatCodec, decode_fluid_pressure, decode_named
from pneutdc_common.errors import RecordError
from pneutdc_common.ros.diagnostics import Diagnostics
from pneutdc_common.ros.parameters import LiveParameters, declare
from pneutdc_common.ros.qos import CONTROL_QOS
from pneutdc_common.ros.spin import run
from pneutdc_common.samples import StampPairer
from pneutdc_common.shared import SHARED_PARAMETERS
from pneutdc_common.timing import Watchdog
from pneutdc_common.topics import DEMAND_NAMES

__all__ = ['CompensatorNode', 'main']

#: Demands that must have arrived (since start or re-arm) before a stale demand latches a
#: fault; before that, a missing demand only holds the valve at bias (start-up of the graph).
WARM_UP = 200


class CompensatorNode(Node):
    """Compensator node; see the module docstring."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__('actuator_compensator', **kwargs)
        specs = SHARED_PARAMETERS + COMPENSATOR_PARAMETERS
        self.values = declare(self, specs)
        self.core = PressureCompensator(compensator_config(self.values))
        self.live = LiveParameters(self, specs, self.values, self._build, self.core.reconfigure)
        self.p0 = self.values['static_pressure']
        period_ns = int(round(1e9 / self.values['sample_rate']))
        limit = self.values['pressure_range']
        self.period_ns = period_ns
        self.stale_samples = int(self.values['stale_samples'])
        self.stale_ns = self.stale_samples * period_ns
        self.pairer = StampPairer(
            ('demand', 'pressure'),
            period_ns,
            limits={'demand': limit, 'pressure': limit},
            max_fill=0,  # a lost sample gets no command (the plant holds the last one)
            max_pending=int(self.values['stale_samples']) + 1,
        )
        self._last_demand: int | None = None  # stamp of the newest demand received
        self._last_demand_wall = 0.0  # monotonic time it arrived
        self._last_demand_epoch: int | None = None  # and in system time [ns]
        self._first_pressure = 0
        self._demands_seen = 0  # since start or re-arm
        self._last_rx: float | None = None
        self.trips = 0
        self.trip_stamp: int | None = None  # sample stamp at which the last trip happened
        self.trip_wall_ns: int | None = None  # wall clock (system time) of the last trip
        self.safe_commands = 0
        self.pub = self.create_publisher(Float64, 'valve/command', CONTROL_QOS)
        self.create_subscription(
            JointState, 'tdc/pressure_demand', self._on_demand, CONTROL_QOS, raw=True
        )
        self.create_subscription(
            FluidPressure, 'chamber/pressure', self._on_pressure, CONTROL_QOS, raw=True
        )
        self.diagnostics = Diagnostics(self)
        self.create_timer(1.0, self._publish_diagnostics)
        self._watchdog = Watchdog(0.01)
        self.create_timer(self._watchdog.period, self._watch_silence)
        self.bad_messages = 0

    def _build(self, values: dict[str, Any]) -> CompensatorConfig:
        return compensator_config(values)

    def _on_demand(self, raw: bytes) -> None:
        try:
            decoded = decode_named(raw, DEMAND_NAMES)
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
        if self.core.fault is not None:
            if self._last_demand is None or stamp > self._last_demand:
                self._last_demand = stamp
                self._last_demand_wall = time.monotonic()
            if blend == 0.0:  # the TDC is off: re-armed, the next enable engages the valve
                self.core.command(0.0, 0.0, False)
                self.pairer.reset()
                self._demands_seen = 0
                self.get_logger().info('re-armed: TDC seen off after the fault')
            return
        accepted = self.pairer.counters.accepted.get('demand', 0)
        samples = self.pairer.push('demand', stamp, (desired, blend))
        if self.pairer.counters.accepted.get('demand', 0) > accepted:  # not a forged stamp
            self._last_demand = stamp
            self._last_demand_wall = time.monotonic()
            self._last_demand_epoch = time.time_ns()
            self._demands_seen += 1
        self._emit(samples)

    def _on_pressure(self, raw: bytes) -> None:
        self._last_rx = time.monotonic()
        try:
            stamp, absolute = decode_fluid_pressure(raw)
        except RecordError:
            self.bad_messages += 1
            return
        if not self._first_pressure:
            self._first_pressure = stamp
        pressure = absolute - self.p0
        if self.core.fault is None and self._plausible(stamp, pressure):
            if self._demand_stale(stamp):
                if self._demands_seen < WARM_UP:
                    # not established yet (start-up, or no TDC at all): stay passive, clocked
                    # by the pressure samples, without latching a fault
                    self.pub.publish(FloatCodec.encode(self.core.hold()))
                    self.safe_commands += 1
                    return
                lag = (stamp - self._last_demand) // self.period_ns
                self._trip(
                    f'tdc/pressure_demand stale: the newest is {lag} samples older than '
                    f'chamber/pressure (limit {self.stale_samples})',
                    stamp,
                )
        if self.core.fault is not None:
            self.pub.publish(FloatCodec.encode(self.core.hold()))  # safe: bias, every sample
            self.safe_commands += 1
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

    def _demand_stale(self, stamp: int) -> bool:
        """True when the desired pressure is more than ``stale_samples`` samples old.

        Measured in sample time (stamps), so the reaction is the same however the machine
        schedules the nodes: a demand that stops is found stale at the 6th pressure sample
        with the default 5. A burst of samples (the plant catching up after a pause, the
        controller close behind) is not staleness: a demand that arrived within the last
        sample period is fresh, even a few samples behind.
        """
        if self._last_demand is None:
            return stamp - self._first_pressure > self.stale_ns
        if stamp - self._last_demand <= self.stale_ns:
            return False
        return time.monotonic() - self._last_demand_wall > self.period_ns / 1e9

    def _trip(self, reason: str, stamp: int | None = None) -> None:
        self.core.trip(reason)
        self.trips += 1
        self.trip_stamp = stamp
        self.trip_wall_ns = time.time_ns()
        self.pairer.reset()
        self.get_logger().error(f'safe state, valve at bias: {reason}')
        self._publish_diagnostics()

    def _watch_silence(self) -> None:
        if not self._watchdog.awake() or self._last_rx is None or self.core.fault is not None:
            return
        silent = time.monotonic() - self._last_rx
        if silent > self.values['input_timeout']:
            self._trip(f'chamber/pressure: no sample for {silent:.3f} s')
            self.pub.publish(FloatCodec.encode(self.core.hold()))

    def _emit(self, samples: list) -> None:
        for s in samples:
            desired, blend = s.values['demand']
            before = self.core.fault
            volts = self.core.command(desired, s.values['pressure'][0], blend > 0.0)
            if before is None and self.core.fault is not None:  # the saturation watchdog
                self.trips += 1
                self.get_logger().error(f'safe state, valve at bias: {self.core.fault}')
            self.pub.publish(FloatCodec.encode(volts))

    def _publish_diagnostics(self) -> None:
        c = self.pairer.counters
        values = {
            'engaged': self.core.engaged,
            'valve_voltage': self.core.output,
            'saturations': self.core.saturations,
            'rejected_non_finite': self.core.rejected,
            'bad_messages': self.bad_messages,
            'rejected_parameter_sets': self.live.rejected,
            **c.as_dict(),
        }
        warn = c.rejected() or c.filled or self.core.saturations or self.bad_messages
        level = Diagnostics.WARN if warn else Diagnostics.OK
        message = 'driving the valve' if self.core.engaged else 'valve at bias (passive)'
        if self.core.fault is not None:
            level, message = Diagnostics.ERROR, f'SAFE STATE, valve at bias: {self.core.fault}'
        values.update(
            trips=self.trips,
            safe_commands=self.safe_commands,
            fault=self.core.fault,
            trip_stamp_ns=self.trip_stamp,
            trip_wall_ns=self.trip_wall_ns,
            last_demand_wall_ns=self._last_demand_epoch,
            last_demand_stamp_ns=self._last_demand,
        )
        self.diagnostics.publish([(level, 'compensator', message, values)])


def main(args: list[str] | None = None) -> int:
    """Console script ``actuator_compensator``."""
    return run([CompensatorNode], args)


if __name__ == '__main__':  # pragma: no cover
    raise SystemExit(main())
