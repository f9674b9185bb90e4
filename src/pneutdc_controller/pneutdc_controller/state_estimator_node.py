"""``state_estimator``: Section 3.1 estimator as a ROS 2 managed node (a thin shell).

Subscribes ``payload/accel`` (sensor_msgs/Imu, ``linear_acceleration.z``) and
``chamber/pressure`` (sensor_msgs/FluidPressure), converts them by the lab's conventions
(:mod:`pneutdc_common.conventions`: gravity, gauge or absolute pressure, offsets, frame ids),
pairs them by stamp within ``pair_tolerance`` (:class:`~pneutdc_common.samples.StampPairer`:
NaN, out-of-range, off-grid and stale samples are rejected and counted, lost ones held over)
and publishes ``payload/state_estimate`` (sensor_msgs/JointState used as a stamped named
vector, :data:`pneutdc_common.topics.STATE_NAMES`) while active.

The inputs default to best-effort QoS, which receives from reliable and best-effort
publishers alike (``qos_overrides.<topic>.subscription.*`` change it). With
``static_pressure`` 0 the node measures P0 as the mean over its first second and publishes
it, latched, on ``chamber/static_pressure`` for the compensator.

ERROR on ``/diagnostics`` names what is wrong: a stale input, no input, a publisher with
incompatible QoS, more than one publisher, a wrong frame, stamps further apart than the
tolerance, a mean that says a convention is wrong (gravity on z, a gauge sensor read as
absolute). The estimate is withheld while that holds, so the chain downstream goes safe.
"""

from __future__ import annotations

import math
from typing import Any

from sensor_msgs.msg import FluidPressure, Imu, JointState
from std_msgs.msg import Float64

from pneutdc_common import topics
from pneutdc_common.cdr import (
    NamedVectorCodec,
    decode_fluid_pressure,
    decode_imu_z,
    frame_prefix,
    header_frame,
)
from pneutdc_common.conventions import (
    StepCheck,
    accel_check,
    input_conventions,
    pressure_check,
)
from pneutdc_common.errors import RecordError
from pneutdc_common.ros.diagnostics import Diagnostics
from pneutdc_common.ros.inputs import InputWatch, OutputWatch
from pneutdc_common.ros.lifecycle import LoopNode
from pneutdc_common.ros.parameters import check_qos_overrides
from pneutdc_common.ros.qos import CONTROL_QOS, LATCHED_QOS, SENSOR_QOS
from pneutdc_common.ros.spin import run
from pneutdc_common.safety import SilenceWatchdog, StaleChannels
from pneutdc_common.samples import PairedSample, SkewCheck, StampPairer
from pneutdc_common.shared import SHARED_PARAMETERS
from pneutdc_controller.config import ESTIMATOR_NODE_PARAMETERS, estimator_config
from pneutdc_controller.estimator import StateEstimator

__all__ = ['StateEstimatorNode', 'main']

#: Seconds over which the static pressure is measured when it is not given.
P0_WINDOW_S = 1.0


class StateEstimatorNode(LoopNode):
    """State estimator node; see the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(
            'state_estimator', SHARED_PARAMETERS + ESTIMATOR_NODE_PARAMETERS, **kwargs
        )
        v = self.values
        self.core = StateEstimator(estimator_config(v))
        fs = v['sample_rate']
        self.period_ns = period_ns = int(round(1e9 / fs))
        self.conventions = input_conventions(v)
        self.stale_limit = int(v['stale_samples'])
        self.pairer = StampPairer(
            ('accel', 'pressure'),
            period_ns,
            limits={'accel': v['accel_range'], 'pressure': v['pressure_range']},
            max_fill=self.stale_limit,
            max_pending=1000,  # a burst (one topic's backlog before the other's) still pairs
            tolerance_ns=int(round(v['pair_tolerance'] * period_ns)),
            offsets_ns={'pressure': int(round(v['pressure_stamp_offset'] * 1e9))},
        )
        self.inputs = StaleChannels(self.pairer, self.stale_limit, stale_time=v['stale_time'])
        self.watchdog = SilenceWatchdog(v['input_timeout'], 0.1)
        self.accel_dc = accel_check(v, fs)
        self.pressure_dc = pressure_check(v, fs)
        self.pressure_step = StepCheck(topics.CHAMBER_PRESSURE, v['pressure_step_limit'])
        self._p0_sum, self._p0_n = 0.0, 0
        self._p0_window = max(1, int(round(P0_WINDOW_S * fs)))
        self._frames = {
            'accel': self.conventions.payload_frame_id.encode(),
            'pressure': self.conventions.chamber_frame_id.encode(),
        }
        self._prefixes = {ch: frame_prefix(f.decode()) for ch, f in self._frames.items()}
        self.wrong_frame: dict[str, str] = {}  # channel -> the frame it came in
        self.stale: str | None = None  # topic that went stale, until it is back
        self.suppressed = 0
        self.bad_messages = 0
        self._jumps = 0
        self._silent_reported = False
        self.skew = SkewCheck(
            self.pairer,
            'pressure',
            topics.CHAMBER_PRESSURE,
            topics.PAYLOAD_ACCEL,
            v['pair_tolerance'],
            self.accel_dc.window,
        )
        self.out = OutputWatch()
        self.pub = self.create_publisher(
            JointState, topics.STATE_ESTIMATE, CONTROL_QOS, event_callbacks=self.out.events()
        )
        self.pub_p0 = self.create_publisher(Float64, topics.STATIC_PRESSURE, LATCHED_QOS)
        self.accel = InputWatch(self, Imu, topics.PAYLOAD_ACCEL, self._on_accel, SENSOR_QOS)
        self.pressure = InputWatch(
            self, FluidPressure, topics.CHAMBER_PRESSURE, self._on_pressure, SENSOR_QOS
        )
        check_qos_overrides(self)
        self._topics = {'accel': topics.PAYLOAD_ACCEL, 'pressure': topics.CHAMBER_PRESSURE}
        self.diagnostics = Diagnostics(self)
        self.create_timer(self.watchdog.period, self._watch_silence)
        self._codec = NamedVectorCodec('payload', topics.STATE_NAMES)
        if not math.isnan(self.conventions.static_pressure):
            self.pub_p0.publish(Float64(data=self.conventions.static_pressure))
        self.start()

    @property
    def stale_events(self) -> int:
        """Times an input went stale."""
        return self.inputs.events

    # -- lifecycle ------------------------------------------------------------------------
    def configure(self) -> None:
        """Start from rest: filters, integrators and the pairing forget the past."""
        self.core.reset()
        self.pairer.reset()
        self.pressure_step.reset()

    def input_errors(self) -> list[str]:
        """What is wrong with the inputs now: publishers, QoS, frames, conventions, stamps."""
        out = self.accel.errors() + self.pressure.errors()
        out += [
            self.conventions.frame_problem(self._topics[ch], frame, self._frames[ch].decode())
            or ''
            for ch, frame in self.wrong_frame.items()
        ]
        out += [
            p
            for p in (self.accel_dc.problem, self.pressure_dc.problem, self.pressure_step.problem)
            if p
        ]
        if self.skew.problem:
            out.append(self.skew.problem)
        out += self.out.problems(topics.STATE_ESTIMATE)
        return [p for p in out if p]

    def waiting_for(self) -> list[str]:
        """Inputs not flowing yet (when activation requires them), P0 being measured."""
        v = self.values
        flowing = v['input_timeout'] if v['activation_requires_input'] else None
        out = self.accel.waiting(flowing) + self.pressure.waiting(flowing)
        if flowing is not None:  # (a lockstep plant starts once the chain is active)
            out += [w for w in (self.accel_dc.waiting, self.pressure_dc.waiting) if w]
        if math.isnan(self.conventions.static_pressure):
            out.append(
                f'measuring the static pressure: {self._p0_n} of {self._p0_window} samples '
                'of chamber/pressure'
            )
        return out

    def deactivate(self) -> None:
        """Stop publishing the estimate."""

    # -- inputs ---------------------------------------------------------------------------
    def _frame_ok(self, channel: str, raw: bytes) -> bool:
        if not self._frames[channel] or raw.startswith(self._prefixes[channel], 12):
            if self.wrong_frame:
                self.wrong_frame.pop(channel, None)
            return True
        frame = header_frame(raw)
        self.pairer.count_rejected('wrong_frame', channel)
        self.wrong_frame[channel] = frame.decode(errors='replace')
        return False

    def _on_accel(self, raw: bytes) -> None:
        if self.state == 'unconfigured':
            return
        try:
            stamp, reading = decode_imu_z(raw)
            ok = self._frame_ok('accel', raw)
        except RecordError:
            self.bad_messages += 1
            return
        if not ok:
            return
        accel = self.conventions.accel(reading)
        self.accel_dc.add(accel)
        self._arrived('accel', stamp, (accel,))

    def _on_pressure(self, raw: bytes) -> None:
        if self.state == 'unconfigured':
            return
        try:
            stamp, reading = decode_fluid_pressure(raw)
            ok = self._frame_ok('pressure', raw)
        except RecordError:
            self.bad_messages += 1
            return
        if not ok:
            return
        c = self.conventions
        if math.isnan(c.static_pressure):
            self._measure_static_pressure(c.absolute_pressure(reading))
            return
        pressure = c.dynamic_pressure(reading)
        self.pressure_dc.add(pressure)
        in_range = self.pairer.value_reason('pressure', (pressure,)) is None
        # (a value out of range is counted by the range check, not as a step)
        if in_range and not self.pressure_step.accept(pressure):
            self.pairer.count_rejected('steps', 'pressure')
            return
        self._arrived('pressure', stamp, (pressure,))

    def _measure_static_pressure(self, absolute: float) -> None:
        if not math.isfinite(absolute):
            return
        self._p0_sum += absolute
        self._p0_n += 1
        if self._p0_n < self._p0_window:
            return
        p0 = self._p0_sum / self._p0_n
        self.conventions = self.conventions.with_static_pressure(p0)
        self.pub_p0.publish(Float64(data=p0))
        self.get_logger().info(f'static pressure measured: {p0:.1f} Pa (absolute)')

    def _arrived(self, channel: str, stamp: int, values: tuple[float, ...]) -> None:
        self.watchdog.arrived()
        samples = self.inputs.push(channel, stamp, values)
        if channel == 'pressure':
            self.skew.update()
        self._set_stale(self._topics[self.inputs.stale] if self.inputs.stale else None)
        self._emit(samples)

    def _set_stale(self, stale: str | None) -> None:
        if stale and not self.stale:
            self.get_logger().error(
                f'{stale} stale: more than {self.stale_limit} samples behind; the state '
                'estimate is withheld'
            )
            self.stale = stale
            self.report()
        elif self.stale and not stale:
            self.get_logger().info(f'{self.stale} back: publishing the state estimate again')
        self.stale = stale

    def _emit(self, samples: list[PairedSample]) -> None:
        if self.pairer.counters.jumps != self._jumps:  # time base broken: restart the filters
            self._jumps = self.pairer.counters.jumps
            self.core.reset()
        publish = self.state == 'active' and not (
            self.current_errors
            or self.accel_dc.problem
            or self.pressure_dc.problem
            or self.pressure_step.problem
            or self.wrong_frame
        )
        for s in samples:
            est = self.core.step(s.values['accel'][0], s.values['pressure'][0])
            if self.stale or s.held or not publish:
                self.suppressed += 1  # withheld: a held channel, a wrong input, inactive
                continue
            self.pub.publish(self._codec.encode(s.stamp, est))

    def _watch_silence(self) -> None:
        silent = self.watchdog.check() is not None
        if silent and not self._silent_reported:
            self.report()  # say it now, not at the next 1 Hz report
        self._silent_reported = silent

    def report(self) -> None:
        """The estimator's status on /diagnostics."""
        c = self.pairer.counters
        bad = c.rejected() or c.filled or c.jumps or c.unpaired or self.bad_messages
        level = Diagnostics.WARN if bad else Diagnostics.OK
        message = 'rejected or lost input samples' if bad else 'estimating'
        errors, waiting = self.input_errors(), self.waiting_for()
        silence = self.watchdog.silence()
        if self.state != 'active':
            level = Diagnostics.WARN
            message = f'{self.state}: not publishing the estimate'
            if waiting:
                message += ' (' + '; '.join(waiting) + ')'
        if errors:
            level, message = Diagnostics.ERROR, '; '.join(errors)
            if self.state != 'active':
                message += f' ({self.state}: not publishing the estimate)'
        elif self.stale:
            level, message = Diagnostics.ERROR, f'{self.stale} stale: estimate withheld'
        elif self.watchdog.started and silence > self.watchdog.timeout:
            level = Diagnostics.ERROR
            message = (
                f'{topics.PAYLOAD_ACCEL} and {topics.CHAMBER_PRESSURE}: no sample for '
                f'{silence:.2f} s'
            )
        elif waiting and self.state == 'active':
            level, message = Diagnostics.ERROR, '; '.join(waiting)
        elif self.state == 'active' and self.pub.get_subscription_count() and not c.delivered:
            level, message = Diagnostics.ERROR, 'active, but no sample has paired yet'
        values = {
            'lifecycle': self.state,
            'activation_refused': self.activation_refused,
            'bad_messages': self.bad_messages,
            'stale_events': self.stale_events,
            'estimates_withheld': self.suppressed,
            'static_pressure_pa': self.conventions.static_pressure,
            'pressure_skew_ms': round(self.pairer.skew('pressure') * 1e3, 4),
            'accel_mean': self.accel_dc.mean,
            'pressure_mean_pa': self.pressure_dc.mean,
            'payload_accel_publishers': ','.join(self.accel.publishers()),
            'chamber_pressure_publishers': ','.join(self.pressure.publishers()),
            'lost_messages': self.accel.lost + self.pressure.lost,
            'incompatible_qos_since': min(
                (
                    t
                    for t in (self.accel.incompatible_since, self.pressure.incompatible_since)
                    if t is not None
                ),
                default=None,
            ),
            **c.as_dict(),
        }
        self.diagnostics.publish([(level, 'estimator', message, values)])


def main(args: list[str] | None = None) -> int:
    """Console script ``state_estimator``."""
    return run([StateEstimatorNode], args)


if __name__ == '__main__':  # pragma: no cover
    raise SystemExit(main())
