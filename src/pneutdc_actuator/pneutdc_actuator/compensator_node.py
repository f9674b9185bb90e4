"""``actuator_compensator``: Fig. 9 compensator as a ROS 2 managed node (thin shell).

Subscribes ``tdc/pressure_demand`` (JointState: ``desired_pressure`` [Pa, dynamic],
``blend``) and ``chamber/pressure`` (FluidPressure, converted by the lab's conventions of
:mod:`pneutdc_common.conventions`), pairs them by stamp within ``pair_tolerance``, and
publishes, for every pressure sample, the valve command on ``valve/command``
(std_msgs/Float64 [V], clamped to the valve range) and on ``valve/command_stamped`` (the same
value stamped with the pressure sample it answers). Whether the valve may be driven (TDC on,
demand fresh, no fault) is decided by :class:`~pneutdc_actuator.supervisor.ValveSupervisor`,
the same object the offline simulator steps; while the node is inactive (lifecycle) every
command is the bias voltage. The state is published, latched, on ``valve/state``
(diagnostic_msgs/DiagnosticStatus), which the TDC follows. Gains and limits can be set live.
"""

from __future__ import annotations

from collections.abc import Mapping
import math
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64

from pneutdc_actuator.compensator import CompensatorConfig, PressureCompensator
from pneutdc_actuator.config import COMPENSATOR_NODE_PARAMETERS, compensator_config
from pneutdc_actuator.supervisor import (
    BIAS,
    PAIR,
    HoldDrift,
    ValveSupervisor,
    bias_change_problem,
)
from pneutdc_common import topics
from pneutdc_common.cdr import (
    FloatCodec,
    NamedVectorCodec,
    decode_fluid_pressure,
    decode_named,
    header_frame,
)
from pneutdc_common.conventions import StepCheck, input_conventions, pressure_check
from pneutdc_common.errors import ParameterError, RecordError
from pneutdc_common.ros.diagnostics import Diagnostics
from pneutdc_common.ros.inputs import InputWatch, OutputWatch
from pneutdc_common.ros.lifecycle import LoopNode
from pneutdc_common.ros.parameters import LiveParameters, check_qos_overrides
from pneutdc_common.ros.qos import CONTROL_QOS, LATCHED_QOS, SENSOR_QOS
from pneutdc_common.ros.spin import flush_reliable, run
from pneutdc_common.safety import Backlog
from pneutdc_common.samples import PairedSample, SkewCheck, StampPairer
from pneutdc_common.shared import SHARED_PARAMETERS

__all__ = ['CompensatorNode', 'main']

_LEVELS = {
    'driving': DiagnosticStatus.OK,
    'warming': DiagnosticStatus.OK,
    'passive': DiagnosticStatus.OK,
    'inactive': DiagnosticStatus.WARN,
    'unconfigured': DiagnosticStatus.WARN,
    'tripped': DiagnosticStatus.ERROR,
}


class CompensatorNode(LoopNode):
    """Compensator node; see the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        specs = SHARED_PARAMETERS + COMPENSATOR_NODE_PARAMETERS
        super().__init__('actuator_compensator', specs, **kwargs)
        v = self.values
        period_ns = int(round(1e9 / v['sample_rate']))
        self.period_ns = period_ns
        self.conventions = input_conventions(v)
        self.pressure_dc = pressure_check(v, v['sample_rate'])
        self.pressure_step = StepCheck(topics.CHAMBER_PRESSURE, v['pressure_step_limit'])
        self.hold = HoldDrift(
            v['hold_drift_band'], v['hold_drift_time'], v['sample_rate'], v['bias_voltage']
        )
        self._holding = False
        self.supervisor = ValveSupervisor(
            PressureCompensator(compensator_config(v)),
            period_ns,
            int(v['stale_samples']),
            v['input_timeout'],
            stale_time=v['stale_time'],
        )
        self.core = self.supervisor.core
        self.live = LiveParameters(self, specs, v, self._build, self._apply)
        limit = v['pressure_range']
        self.pairer = StampPairer(
            ('demand', 'pressure'),
            period_ns,
            limits={'demand': (limit, 1.0), 'pressure': limit},  # |blend| <= 1
            max_fill=0,  # a lost sample gets no command (the plant holds the last one)
            max_pending=int(v['stale_samples']) + 1,
            tolerance_ns=int(round(v['pair_tolerance'] * period_ns)),
            offsets_ns={'pressure': int(round(v['pressure_stamp_offset'] * 1e9))},
        )
        self.skew = SkewCheck(
            self.pairer,
            'pressure',
            topics.CHAMBER_PRESSURE,
            topics.PRESSURE_DEMAND,
            v['pair_tolerance'],
            self.pressure_dc.window,
        )
        self._frame = self.conventions.chamber_frame_id.encode()
        self.wrong_frame: str | None = None
        self._last_demand_epoch: int | None = None  # system time of the newest demand [ns]
        self._reported_trips = 0
        self.trip_wall_ns: int | None = None  # system time when the last trip was reported
        # how far behind the chamber pressure is taken (a stall of this process or of the
        # plant, and the burst after it), over the last 0.1 s
        self.backlog = Backlog(max(1, int(round(0.1e9 / period_ns))))
        self.trip_backlog: float | None = None  # the backlog when the last trip was reported
        self.bad_messages = 0
        self._state_sent: tuple[str, str | None] | None = None
        self.out = OutputWatch()
        self.pub = self.create_publisher(
            Float64, topics.VALVE_COMMAND, CONTROL_QOS, event_callbacks=self.out.events()
        )
        self.pub_stamped = self.create_publisher(
            JointState, topics.VALVE_COMMAND_STAMPED, CONTROL_QOS
        )
        self.pub_state = self.create_publisher(DiagnosticStatus, topics.VALVE_STATE, LATCHED_QOS)
        self._stamped = NamedVectorCodec(self.conventions.chamber_frame_id, topics.VALVE_NAMES)
        self.demand = InputWatch(
            self, JointState, topics.PRESSURE_DEMAND, self._on_demand, CONTROL_QOS
        )
        self.pressure = InputWatch(
            self, FluidPressure, topics.CHAMBER_PRESSURE, self._on_pressure, SENSOR_QOS
        )
        if math.isnan(self.conventions.static_pressure):
            self.create_subscription(
                Float64, topics.STATIC_PRESSURE, self._on_static_pressure, LATCHED_QOS
            )
        check_qos_overrides(self)
        self.diagnostics = Diagnostics(self)
        self.create_timer(self.supervisor.pressure_watchdog.period, self._check)
        self._publish_state()
        self.start()

    def _build(self, values: Mapping[str, Any]) -> CompensatorConfig:
        problem = bias_change_problem(
            self.core.config.bias_voltage,
            values['bias_voltage'],
            self.supervisor.engaged,
            values['bias_step_limit'],
        )
        if problem is not None:
            raise ParameterError(problem)
        return compensator_config(values)

    def _apply(self, config: CompensatorConfig) -> None:
        if config.bias_voltage != self.core.config.bias_voltage:
            self.hold.reset(config.bias_voltage)  # a new hold voltage: a new reference
        self.supervisor.reconfigure(config)

    # -- lifecycle ------------------------------------------------------------------------
    @property
    def valve_state(self) -> str:
        """'unconfigured', 'inactive', or the supervisor's state while active."""
        return self.supervisor.state if self.state == 'active' else self.state

    def configure(self) -> None:
        """Start passive: no fault, no demand, the valve at bias."""
        self._restart_pairing()
        self.pressure_step.reset()
        self._publish_state()

    def input_errors(self) -> list[str]:
        """What is wrong with the inputs now: publishers, QoS, the frame, the convention."""
        out = self.pressure.errors() + self.demand.errors()
        if self.wrong_frame is not None:
            out.append(
                self.conventions.frame_problem(
                    topics.CHAMBER_PRESSURE, self.wrong_frame, self._frame.decode()
                )
                or ''
            )
        out += [
            p
            for p in (self.pressure_dc.problem, self.pressure_step.problem, self.skew.problem)
            if p
        ]
        out += self.out.problems(self.pub.topic_name, sole=self)
        return [p for p in out if p]

    def waiting_for(self) -> list[str]:
        """Inputs not flowing yet (when activation requires them), P0 not known yet."""
        v = self.values
        flowing = v['input_timeout'] if v['activation_requires_input'] else None
        out = self.pressure.waiting(flowing) + self.demand.waiting(flowing)
        if math.isnan(self.conventions.static_pressure):
            out.append(f'waiting for the static pressure on {topics.STATIC_PRESSURE}')
        elif flowing is not None and self.pressure_dc.waiting:
            out.append(self.pressure_dc.waiting)  # (a lockstep plant starts once active)
        return out

    def activate(self) -> None:
        """Follow the TDC from now on (passive until its blend is above 0)."""
        self._restart_pairing()
        self._publish_state()

    def deactivate(self) -> None:
        """Back to the bias voltage on every sample."""
        self.core.hold()
        self._publish_state()

    # -- inputs ---------------------------------------------------------------------------
    def _on_static_pressure(self, msg: Float64) -> None:
        if math.isnan(self.conventions.static_pressure) and msg.data > 0:
            self.conventions = self.conventions.with_static_pressure(msg.data)
            self.get_logger().info(f'static pressure from the state estimator: {msg.data:.1f} Pa')

    def _on_demand(self, raw: bytes) -> None:
        if self.state != 'active':
            return
        try:
            decoded = decode_named(raw, topics.DEMAND_NAMES)
        except RecordError:
            decoded = None
        if decoded is None:
            self.bad_messages += 1
            return
        stamp, (desired, blend) = decoded
        reason = self.pairer.value_reason('demand', (desired, blend))
        if reason is None and blend < 0.0:  # blend is documented 0-1
            reason = 'out_of_range'
        if reason is not None:  # rejected and counted in every state, tripped or not
            self.pairer.count_rejected(reason, 'demand')
            return
        verdict = self.supervisor.demand(stamp, blend)
        if verdict == 'rearmed':
            self._restart_pairing()
            self.get_logger().info('re-armed: TDC seen off after the fault')
            self._publish_state()
        if verdict != PAIR:
            return
        accepted = self.pairer.counters.accepted.get('demand', 0)
        samples = self.pairer.push('demand', stamp, (desired, blend))
        if self.pairer.counters.accepted.get('demand', 0) > accepted:  # not a forged stamp
            self.supervisor.demand_taken(stamp)
            self._last_demand_epoch = time.time_ns()
        self._emit(samples)

    def _on_pressure(self, raw: bytes) -> None:
        if self.state == 'unconfigured':
            return
        try:
            stamp, reading = decode_fluid_pressure(raw)
            frame = header_frame(raw)
        except RecordError:
            self.bad_messages += 1
            return
        self.backlog.take(stamp)
        if self._frame and frame != self._frame:
            self.wrong_frame = frame.decode(errors='replace')
            self.pairer.count_rejected('wrong_frame', 'pressure')
            self._send(stamp, self.core.hold())  # not the chamber: bias
            return
        self.wrong_frame = None
        pressure = self.conventions.dynamic_pressure(reading)
        self.pressure_dc.add(pressure)  # NaN (P0 not known yet) is left out
        in_range = self.pairer.value_reason('pressure', (pressure,)) is None
        # (a value out of range is counted by the range check, not as a step)
        stepped = in_range and not self.pressure_step.accept(pressure)
        if stepped:
            self.pairer.count_rejected('steps', 'pressure')
        if in_range and not stepped:  # the drift of the hold from valid samples only: a NaN,
            self._watch_hold(pressure)  # an out-of-range value or a jump is no drift
        if self.state != 'active':
            self._send(stamp, self.core.hold())  # inactive: the valve at bias, every sample
            return
        problem = self.pressure_step.problem or self.pressure_dc.problem
        if problem is not None:  # a jump no valve makes, a wrong convention: never drive on it
            if self.supervisor.engaged:
                self.supervisor.trip(problem, stamp)
                self._report_trips()
            self._send(stamp, self.core.hold())
            return
        if self._plausible(stamp, pressure):
            verdict = self.supervisor.pressure(stamp)
            self._report_trips()
        else:  # rejected and counted by the pairer; it clocks nothing
            verdict = BIAS if self.supervisor.latch.tripped else PAIR
        if verdict == BIAS:
            self._send(stamp, self.core.hold())  # safe: bias, every sample
            return
        self._emit(self.pairer.push('pressure', stamp, (pressure,)))
        self.skew.update()

    def _watch_hold(self, pressure: float) -> None:
        """Feed :class:`HoldDrift` while the valve sits at bias; a hold starts afresh."""
        sup = self.supervisor
        holding = self.state != 'active' or not sup.engaged or sup.latch.tripped
        if holding and not self._holding:
            self.hold.reset()
        self._holding = holding
        if holding:
            had = self.hold.problem
            self.hold.add(pressure)
            if self.hold.problem and not had:
                self.get_logger().error(self.hold.problem)
                self.report()

    def _plausible(self, stamp: int, pressure: float) -> bool:
        """Whether this pressure sample may clock the staleness test.

        Not if the pairer will reject it: a bad value (a P0 not known yet is NaN) or a
        forged stamp far ahead must be counted, not trip the valve.
        """
        if self.pairer.value_reason('pressure', (pressure,)) is not None:
            return False
        newest = self.pairer.newest.get('pressure')
        return newest is None or stamp - newest <= self.pairer.max_ahead * self.period_ns

    def on_input_errors(self, errors: list[str]) -> None:
        """Driving the valve with an input error (second publisher, QoS): the safe state."""
        if self.supervisor.engaged:
            self.pub.publish(FloatCodec.encode(self.supervisor.trip('; '.join(errors))))
            self._report_trips()

    def _check(self) -> None:
        if self.state == 'active' and self.supervisor.check():
            self.pub.publish(FloatCodec.encode(self.core.hold()))
            self._report_trips()
        self._publish_state()

    def _restart_pairing(self) -> None:
        self.pairer.reset()
        self.supervisor.restart_pairing()

    def _emit(self, samples: list[PairedSample]) -> None:
        for s in samples:
            if self.supervisor.answered(s.stamp, 'pressure' in s.held):
                continue  # answered at bias already (its demand came late)
            desired, blend = s.values['demand']
            volts = self.supervisor.command(desired, s.values['pressure'][0], blend > 0.0)
            self._send(s.stamp, volts)
        self._report_trips()
        self._publish_state()

    def _send(self, stamp: int, volts: float) -> None:
        self.pub.publish(FloatCodec.encode(volts))
        self.pub_stamped.publish(self._stamped.encode(stamp, (volts,)))

    # -- reporting ------------------------------------------------------------------------
    def _publish_state(self) -> None:
        """``valve/state`` (latched) whenever the valve state or the fault changes."""
        state, fault = self.valve_state, self.supervisor.fault
        if (state, fault) == self._state_sent:
            return
        self._state_sent = (state, fault)
        message = {
            'driving': 'driving the valve',
            'warming': 'TDC on; the demand is being established (valve at bias)',
            'passive': 'valve at bias (TDC off)',
            'inactive': 'inactive: valve at bias',
            'unconfigured': 'unconfigured: not commanding the valve',
            'tripped': f'SAFE STATE, valve at bias: {fault}',
        }[state]
        status = DiagnosticStatus(
            level=_LEVELS[state],
            name=f'{self.get_fully_qualified_name()}: valve',
            message=message,
            hardware_id='pneutdc',
            values=[
                KeyValue(key='state', value=state),
                KeyValue(key='fault', value=fault or ''),
                KeyValue(key='lifecycle', value=self.state),
            ],
        )
        self.pub_state.publish(status)

    def _report_trips(self) -> None:
        """Log and report every trip of the supervisor once (the one trip path)."""
        trips = self.supervisor.latch.trips
        if len(trips) == self._reported_trips:
            return
        for trip in trips[self._reported_trips :]:
            self.get_logger().error(f'safe state, valve at bias: {trip.reason}')
        self._reported_trips = len(trips)
        self.trip_wall_ns = time.time_ns()
        self.trip_backlog = self.backlog.now
        self._restart_pairing()
        self._publish_state()
        self.report()

    def report(self) -> None:
        """The compensator's status on /diagnostics."""
        sup = self.supervisor
        c = self.pairer.counters
        last = sup.latch.last
        values = {
            'lifecycle': self.state,
            'activation_refused': self.activation_refused,
            'state': self.valve_state,
            'engaged': sup.engaged,
            'valve_voltage': self.core.output,
            'saturations': self.core.saturations,
            'rejected_non_finite': self.core.rejected,
            'bad_messages': self.bad_messages,
            'rejected_parameter_sets': self.live.rejected,
            'static_pressure_pa': self.conventions.static_pressure,
            'pressure_skew_ms': round(self.pairer.skew('pressure') * 1e3, 4),
            'demand_starved_longest_ms': round(sup.longest_starvation * 1e3, 1),
            'pressure_backlog_longest_ms': round(self.backlog.longest * 1e3, 1),
            'pressure_mean_pa': self.pressure_dc.mean,
            'pressure_demand_publishers': ','.join(self.demand.publishers()),
            'chamber_pressure_publishers': ','.join(self.pressure.publishers()),
            **c.as_dict(),
        }
        warn = c.rejected() or c.filled or self.core.saturations or self.bad_messages
        level = Diagnostics.WARN if warn else Diagnostics.OK
        message = 'driving the valve' if sup.engaged else 'valve at bias (passive)'
        errors, waiting = self.input_errors(), self.waiting_for()
        if self.state != 'active':
            level, message = Diagnostics.WARN, f'{self.state}: valve at bias'
            if waiting:
                message += ' (' + '; '.join(waiting) + ')'
        elif waiting:
            level, message = Diagnostics.ERROR, '; '.join(waiting)
        if errors:
            level, message = Diagnostics.ERROR, '; '.join(errors) + ': valve at bias'

        if self.hold.problem is not None:  # (beside an input error, which may be its cause)
            level = Diagnostics.ERROR
            message = f'{message}; {self.hold.problem}' if errors else self.hold.problem
        if sup.fault is not None:
            level, message = Diagnostics.ERROR, f'SAFE STATE, valve at bias: {sup.fault}'
        if sup.fault is not None and self.hold.problem is not None:
            message += f'; {self.hold.problem}'
        backlog = self.trip_backlog  # [s] when the last trip was reported
        values.update(
            hold_drift=self.hold.problem,
            trips=len(sup.latch.trips),
            safe_commands=sup.safe_commands,
            superseded_samples=self.supervisor.superseded,
            fault=sup.fault,
            trip_stamp_ns=last.stamp_ns if last is not None else None,
            trip_wall_ns=self.trip_wall_ns,
            trip_backlog_ms=None if backlog is None else round(backlog * 1e3, 2),
            last_demand_wall_ns=self._last_demand_epoch,
            last_demand_stamp_ns=sup.last_demand,
        )
        self.diagnostics.publish([(level, 'compensator', message, values)])

    def close(self) -> None:
        """The last command is the bias (called by :func:`~pneutdc_common.ros.spin.run`)."""
        if self.context.ok():
            self.pub.publish(FloatCodec.encode(self.core.hold()))
            self.get_logger().info('stopped: the last valve command was the bias')
            # a reliable subscriber that lags (the recorder of four mounts) gets every
            # command before the process ends
            flush_reliable(self, [self.pub], timeout=2.0)


def main(args: list[str] | None = None) -> int:
    """Console script ``actuator_compensator``."""
    return run([CompensatorNode], args)


if __name__ == '__main__':  # pragma: no cover
    raise SystemExit(main())
