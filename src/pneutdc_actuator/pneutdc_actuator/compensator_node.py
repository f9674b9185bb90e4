"""``actuator_compensator``: Fig. 9 compensator as a ROS 2 node (thin shell).

Subscribes ``tdc/pressure_demand`` (JointState: ``desired_pressure`` [Pa, dynamic],
``blend``) and ``chamber/pressure`` (FluidPressure, absolute), pairs them by stamp, and
publishes ``valve/command`` (std_msgs/Float64 [V], clamped to the valve range): the bias
voltage while the TDC is off, feedforward + PD feedback while it is on. Gains, limits and
bias can be set live.
"""

from __future__ import annotations

from typing import Any

from rclpy.node import Node
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64

from pneutdc_actuator.compensator import CompensatorConfig, PressureCompensator
from pneutdc_actuator.config import COMPENSATOR_PARAMETERS, compensator_config
from pneutdc_plant.cdr import FloatCodec, decode_fluid_pressure, decode_named
from pneutdc_plant.config import SHARED_PARAMETERS
from pneutdc_plant.errors import RecordError
from pneutdc_plant.rosnode import CONTROL_QOS, Diagnostics, LiveParameters, declare, run
from pneutdc_plant.samples import StampPairer

__all__ = ['CompensatorNode', 'main']

DEMAND_NAMES = ('desired_pressure', 'blend')  # as published by tdc_controller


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
        self.pairer = StampPairer(
            ('demand', 'pressure'), period_ns, limits={'demand': limit, 'pressure': limit}
        )
        self.pub = self.create_publisher(Float64, 'valve/command', CONTROL_QOS)
        self.create_subscription(
            JointState, 'tdc/pressure_demand', self._on_demand, CONTROL_QOS, raw=True
        )
        self.create_subscription(
            FluidPressure, 'chamber/pressure', self._on_pressure, CONTROL_QOS, raw=True
        )
        self.diagnostics = Diagnostics(self)
        self.create_timer(1.0, self._publish_diagnostics)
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
        self._emit(self.pairer.push('demand', *decoded))

    def _on_pressure(self, raw: bytes) -> None:
        try:
            stamp, absolute = decode_fluid_pressure(raw)
        except RecordError:
            self.bad_messages += 1
            return
        self._emit(self.pairer.push('pressure', stamp, (absolute - self.p0,)))

    def _emit(self, samples: list) -> None:
        for s in samples:
            desired, blend = s.values['demand']
            volts = self.core.command(desired, s.values['pressure'][0], blend > 0.0)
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
        self.diagnostics.publish([(level, 'compensator', message, values)])


def main(args: list[str] | None = None) -> int:
    """Console script ``actuator_compensator``."""
    return run([CompensatorNode], args)


if __name__ == '__main__':  # pragma: no cover
    raise SystemExit(main())
