"""``sensor_bridge``: the rig's DAQ as the plant of the graph (thin shell around SensorBridge).

A DAQ driver (the lab's, or :mod:`pneutdc_plant.fake_daq`) publishes one scan per sample on
``daq/analog_in`` (std_msgs/Float64MultiArray, every channel in volts; the counter channel,
if configured, carries the DAQ sample counter). The bridge publishes what ``plant_sim``
publishes, with ``header.stamp = t0 + n * period`` (n the DAQ sample number since the first
scan, from the counter or by counting scans; t0 the wall time of that first scan):

* ``base/accel``, ``payload/accel`` (sensor_msgs/Imu, ``linear_acceleration.z`` [m/s^2]);
* ``chamber/pressure`` (sensor_msgs/FluidPressure, *absolute*: ``static_pressure`` + the
  dynamic pressure the sensor measures [Pa]).

It subscribes ``valve/command`` (std_msgs/Float64 [V]) and publishes ``daq/analog_out``
(std_msgs/Float64, clamped to the valve range; NaN/inf -> bias). While more than one node
publishes ``valve/command`` the output is the bias, with an ERROR naming them
(:class:`~pneutdc_plant.pacing.SoleCommander`). A scan that is rejected
(NaN, beyond full scale, short, repeated counter) is never forwarded; with
``hold_on_reject`` the held valve output is written back for it. Counts are on
``/diagnostics`` once a second. Calibration offsets and the valve range can be set live.
"""

from __future__ import annotations

import sys
import time
from typing import Any

from std_msgs.msg import Float64, Float64MultiArray

from pneutdc_common import topics
from pneutdc_common.errors import ParameterError
from pneutdc_common.ros.diagnostics import Diagnostics
from pneutdc_common.ros.lifecycle import ERROR_LATENCY
from pneutdc_common.ros.parameters import LiveParameters, declare
from pneutdc_common.ros.qos import CONTROL_QOS
from pneutdc_common.ros.spin import NodeShell, run
from pneutdc_common.shared import SHARED_PARAMETERS
from pneutdc_plant.bridge import BRIDGE_PARAMETERS, Rejection, SensorBridge, bridge_config
from pneutdc_plant.commanders import CommanderWatch
from pneutdc_plant.pacing import CommandTimeout
from pneutdc_plant.parameters import absolute_static_pressure
from pneutdc_plant.sensor_topics import SensorPublishers

__all__ = ['SensorBridgeNode', 'main']

#: Seconds without a scan (after the first) before the diagnostics report an ERROR.
SCAN_TIMEOUT = 1.0


class SensorBridgeNode(NodeShell):
    """Sensor bridge node; see the module docstring for topics and parameters."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('sensor_bridge', **kwargs)
        specs = SHARED_PARAMETERS + BRIDGE_PARAMETERS
        self.values = declare(self, specs)
        v = self.values
        fs = v['sample_rate']
        period_ns = 1e9 / fs
        if abs(period_ns - round(period_ns)) > 1e-6:
            raise ParameterError(f'sample_rate {fs} Hz does not give a whole number of ns')
        self.period_ns = int(round(period_ns))
        self.bridge = SensorBridge(bridge_config(v))
        self.live = LiveParameters(
            self, specs, self.values, bridge_config, self.bridge.reconfigure
        )
        self.p0 = absolute_static_pressure(v['static_pressure'], 'sensor_bridge')
        self.hold_on_reject = v['hold_on_reject']
        self.n_total = int(round(v['duration'] * fs)) if v['duration'] > 0 else None
        self.sensors = SensorPublishers(self, v)
        self.pub_out = self.create_publisher(Float64, v['daq_output_topic'], CONTROL_QOS)
        sub = self.create_subscription(
            Float64MultiArray, v['daq_input_topic'], self._on_scan, CONTROL_QOS
        )
        self._input_topic = sub.topic_name
        command = self.create_subscription(
            Float64, topics.VALVE_COMMAND, self._on_command, CONTROL_QOS
        )
        self._command_topic = command.topic_name
        #: the valve follows one commander: with two, the DAQ output holds the bias
        self.commanders = CommanderWatch(
            self, self._command_topic, self.bridge.config.valve_bias_voltage
        )
        self.sole = self.commanders.sole
        self.diagnostics = Diagnostics(self, hardware_id='pneutdc-daq')
        self.create_timer(1.0, self._publish_diagnostics)
        self.create_timer(ERROR_LATENCY, self._check_commanders)
        self.t0_ns: int | None = None
        self.last_index: int | None = None
        self._last_scan: float | None = None
        self._reported: dict[str, int] = {}
        #: no command for command_timeout_scans scans and as long in wall time: bias on every
        #: scan, from the first scan on (a DAQ's output need not be the bias at power-on)
        self.guard = CommandTimeout(
            v['command_timeout_scans'],
            self.period_ns,
            self.bridge.config.valve_bias_voltage,
            armed=True,
        )

    # -- DAQ -> graph ---------------------------------------------------------------------
    def _on_scan(self, msg: Float64MultiArray) -> None:
        if not self.context.ok():  # a callback still queued at shutdown
            return
        now_ns = time.time_ns()
        self._last_scan = time.monotonic()
        was = self.guard.timed_out
        out = self.guard.tick(self.bridge.last_output)
        if self.guard.timed_out:
            # the controller stopped commanding the valve: passive, every scan
            if not was:
                self.get_logger().error(
                    f'valve/command: none for {self.guard.samples} scans: valve output at '
                    'bias until commands return'
                )
            self.pub_out.publish(Float64(data=out))
        result = self.bridge.convert(msg.data)
        if isinstance(result, Rejection):
            self.get_logger().warning(result.describe(), throttle_duration_sec=5.0)
            if self.hold_on_reject:
                self.pub_out.publish(Float64(data=self.bridge.hold_output()))
            self._check_done(result.index)
            return
        if self.t0_ns is None:
            self.t0_ns = now_ns - result.index * self.period_ns
        if result.lost:
            self.get_logger().warning(
                f'DAQ counter skipped {result.lost} sample(s) before sample {result.index}',
                throttle_duration_sec=5.0,
            )
        t_ns = self.t0_ns + result.index * self.period_ns
        self.sensors.publish(
            t_ns, result.base_accel, result.payload_accel, self.p0 + result.chamber_pressure
        )
        self._check_done(result.index)

    def _check_done(self, index: int | None) -> None:
        if index is None:
            return
        self.last_index = index if self.last_index is None else max(index, self.last_index)
        if self.n_total is not None and not self.done and self.last_index + 1 >= self.n_total:
            self.get_logger().info(f'finished: {self.last_index + 1} DAQ samples')
            self.done = True

    # -- graph -> DAQ ---------------------------------------------------------------------
    def _on_command(self, msg: Float64) -> None:
        if not self.context.ok():
            return
        self.guard.command()
        if self.commanders.on_command():  # (on every command too: not one forged gets out)
            self._commanders_changed()
        out = self.bridge.valve_output(msg.data)  # (counted, clamped, never NaN)
        self.pub_out.publish(Float64(data=self.sole.output(out)))

    def _check_commanders(self) -> None:
        if self.commanders.check():
            self._commanders_changed()

    def _commanders_changed(self) -> None:
        if self.sole.blocked:
            self.pub_out.publish(Float64(data=self.sole.bias))  # at once, not at the next one
        self._publish_diagnostics()

    # -- diagnostics ----------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        counters = self.bridge.counters
        values: dict[str, object] = {
            **counters.as_dict(),
            'last_sample_index': self.last_index if self.last_index is not None else -1,
            'last_command_v': self.bridge.last_command,
            'last_output_v': self.bridge.last_output,
            'bias_outputs_on_command_timeout': self.guard.bias_outputs,
            'command_timeouts': self.guard.events,
            'second_commander_events': self.sole.events,
            'bias_outputs_on_second_commander': self.sole.bias_outputs,
            'command_publishers': ','.join(self.sole.names),
            'rejected_parameter_sets': self.live.rejected,
        }
        faults = {
            'scans rejected': counters.total_rejected(),
            'scans lost': counters.lost_samples,
            'commands clamped': counters.clamps(),
            'commands non-finite': counters.non_finite_commands,
        }
        new = [name for name, n in faults.items() if n > self._reported.get(name, 0)]
        self._reported = faults
        level, message = Diagnostics.OK, 'forwarding DAQ scans'
        if self._last_scan is None:
            level, message = Diagnostics.WARN, f'waiting for DAQ scans on {self._input_topic}'
        elif time.monotonic() - self._last_scan > SCAN_TIMEOUT:
            age = time.monotonic() - self._last_scan
            level, message = Diagnostics.ERROR, f'no DAQ scan for {age:.1f} s'
        elif self.sole.blocked:
            level, message = Diagnostics.ERROR, str(self.sole.message(self._command_topic))
        elif self.guard.timed_out:
            level, message = Diagnostics.ERROR, 'no valve/command: valve output held at bias'
        elif new:
            level, message = Diagnostics.WARN, ', '.join(new) + ' in the last second'
        self.diagnostics.publish([(level, 'bridge', message, values)])

    def close(self) -> None:
        """Bias to the DAQ, then the final counts (called by ``run``)."""
        if self.context.ok():
            self.pub_out.publish(Float64(data=self.bridge.config.valve_bias_voltage))
        c = self.bridge.counters
        summary = (
            f'{c.scans} scans, {c.accepted} forwarded, {c.total_rejected()} rejected, '
            f'{c.counter_gaps} counter gaps ({c.lost_samples} samples lost), '
            f'{c.commands} commands, {c.clamps()} clamped, {c.non_finite_commands} non-finite'
        )
        if self.context.ok():
            self._publish_diagnostics()
            self.get_logger().info(summary)
        else:  # after Ctrl-C the context is shut down: no /diagnostics, no /rosout
            print(f'[sensor_bridge] {summary}', file=sys.stderr, flush=True)


def main(args: list[str] | None = None) -> int:
    """Console script ``sensor_bridge``."""
    return run([SensorBridgeNode], args)


if __name__ == '__main__':  # pragma: no cover
    raise SystemExit(main())
