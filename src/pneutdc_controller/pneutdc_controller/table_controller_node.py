"""``table_controller``: the modal structure of the four-mount table as a ROS 2 managed node.

A thin shell around :class:`~pneutdc_controller.modal.ModalController` (``docs/table.md``),
the object the offline table simulator steps. It subscribes each mount's
``mount_xx/payload/accel`` (sensor_msgs/Imu) and ``mount_xx/chamber/pressure``
(sensor_msgs/FluidPressure, absolute; the dynamic pressure is the reading minus that mount's
``static_pressure_xx``), pairs the eight channels by stamp
(:class:`~pneutdc_common.samples.StampPairer`: NaN, out-of-range, off-grid and stale samples
are rejected and counted, lost ones held over), runs one estimator and one TDC (Eq. 9) per
mode (heave, pitch, roll about the centre of gravity) and publishes each mount's desired
dynamic chamber pressure, with no warp component, on ``mount_xx/tdc/pressure_demand``
(JointState named vector ``desired_pressure``, ``blend``), which that mount's unchanged
``actuator_compensator`` turns into its valve command. It follows the four compensators'
latched ``mount_xx/valve/state`` and publishes the latched ``tdc/active``.

Safety, as the single-mount chain's: the modes switch on only while the node is active, every
input flows from one publisher and all four compensators can drive their valves
(``~/enable``, std_srvs/SetBool, answers failure with the reason otherwise). One fault trips
all three modes at once (decision T6): a mode diverging, an input stale, silent, from a
second publisher, of a wrong frame or a wrong convention, any compensator in its safe state;
the demand then goes on with ``blend`` 0 (every valve at bias) until ``~/enable`` re-arms it.
While the node is inactive (lifecycle) it publishes the demand with ``blend`` 0.
"""

from __future__ import annotations

import math
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from sensor_msgs.msg import FluidPressure, Imu, JointState
from std_msgs.msg import Bool

from pneutdc_common import topics
from pneutdc_common.cdr import (
    NamedVectorCodec,
    decode_fluid_pressure,
    decode_imu_z,
    frame_prefix,
    header_frame,
)
from pneutdc_common.conventions import StepCheck, accel_check, input_conventions, pressure_check
from pneutdc_common.errors import ConfigurationError, ParameterError, RecordError
from pneutdc_common.rigid import MOUNT_NAMES
from pneutdc_common.ros.diagnostics import Diagnostics
from pneutdc_common.ros.inputs import InputWatch, OutputWatch
from pneutdc_common.ros.parameters import check_qos_overrides, given_parameters
from pneutdc_common.ros.qos import CONTROL_QOS, LATCHED_QOS, SENSOR_QOS
from pneutdc_common.ros.spin import run
from pneutdc_common.safety import SilenceWatchdog, StaleChannels
from pneutdc_common.samples import PairedSample, StampPairer
from pneutdc_common.shared import SHARED_PARAMETERS
from pneutdc_controller.modal import (
    TABLE_CONTROLLER_NODE_PARAMETERS,
    ModalController,
    build_modal_controller,
    structure_parameter_problem,
)
from pneutdc_controller.switched_node import SwitchedNode

__all__ = ['TableControllerNode', 'main']

#: Compensator states in which the modes may drive the valves.
DRIVABLE = ('passive', 'warming', 'driving')
#: Seconds the compensators have, after the modes are switched on, to report driving.
ENGAGE_TIME = 1.0
#: The eight input channels, in the order the pairer holds them (the first is the reference).
ACCEL_CHANNELS = tuple(f'accel_{m}' for m in MOUNT_NAMES)
PRESSURE_CHANNELS = tuple(f'pressure_{m}' for m in MOUNT_NAMES)


class TableControllerNode(SwitchedNode):
    """Modal controller node of the four-mount table; see the module docstring."""

    LABEL = 'modal TDC'
    core: ModalController

    def __init__(self, **kwargs: Any) -> None:
        specs = SHARED_PARAMETERS + TABLE_CONTROLLER_NODE_PARAMETERS
        super().__init__('table_controller', specs, **kwargs)
        v = self.values
        if v['structure'] != 'modal':
            raise ConfigurationError(
                f'table_controller: structure {v["structure"]!r}: this node runs the modal '
                'structure; per_mount is four state_estimator/tdc_controller chains '
                '(pneutdc-launch --table --structure per-mount)'
            )
        problem = structure_parameter_problem('modal', list(given_parameters(self)))
        if problem is not None:
            raise ConfigurationError(f'table_controller: {problem}')
        self.p0 = [v[f'static_pressure_{m}'] for m in MOUNT_NAMES]
        missing = [m for m, p0 in zip(MOUNT_NAMES, self.p0, strict=True) if p0 <= 0.0]
        if missing:
            raise ParameterError(
                'table_controller: '
                + ', '.join(f'static_pressure_{m}' for m in missing)
                + " not given: each mount's absolute static pressure P0_i is needed to read "
                'its chamber/pressure (pneutdc-launch --table sets them from the plant)'
            )
        self.core = build_modal_controller(v)
        for warning in sorted({w for t in self.core.tdcs for w in t.config.warnings}):
            self.get_logger().warning(warning)
        fs = v['sample_rate']
        self.period_ns = period_ns = int(round(1e9 / fs))
        base = input_conventions(v, static_pressure=self.p0[0])
        self.conventions = [base.with_static_pressure(p0) for p0 in self.p0]
        self.stale_limit = int(v['stale_samples'])
        offset = int(round(v['pressure_stamp_offset'] * 1e9))
        self.pairer = StampPairer(
            ACCEL_CHANNELS + PRESSURE_CHANNELS,
            period_ns,
            limits={
                **dict.fromkeys(ACCEL_CHANNELS, v['accel_range']),
                **dict.fromkeys(PRESSURE_CHANNELS, v['pressure_range']),
            },
            max_fill=self.stale_limit,
            max_pending=1000,
            tolerance_ns=int(round(v['pair_tolerance'] * period_ns)),
            offsets_ns=dict.fromkeys(PRESSURE_CHANNELS, offset),
        )
        self.inputs = StaleChannels(self.pairer, self.stale_limit, stale_time=v['stale_time'])
        self.watchdog = SilenceWatchdog(v['input_timeout'], 0.02)
        self.accel_dc = [accel_check(v, fs) for _ in MOUNT_NAMES]
        self.pressure_dc = [pressure_check(v, fs) for _ in MOUNT_NAMES]
        self.pressure_step = [
            StepCheck(topics.mount_topic(i, topics.CHAMBER_PRESSURE), v['pressure_step_limit'])
            for i in range(len(MOUNT_NAMES))
        ]
        self._frames = {
            'accel': base.payload_frame_id.encode(),
            'pressure': base.chamber_frame_id.encode(),
        }
        self._prefixes = {k: frame_prefix(f.decode()) for k, f in self._frames.items()}
        self.wrong_frame: dict[str, str] = {}  # channel -> the frame it came in
        self.bad_messages = 0
        self._jumps = 0
        self._reported_trips = 0
        self.valves: list[dict[str, str]] = [{} for _ in MOUNT_NAMES]
        self._engage_by: float | None = None
        self.out = [OutputWatch() for _ in MOUNT_NAMES]
        self.pubs = [
            self.create_publisher(
                JointState,
                topics.mount_topic(i, topics.PRESSURE_DEMAND),
                CONTROL_QOS,
                event_callbacks=self.out[i].events(),
            )
            for i in range(len(MOUNT_NAMES))
        ]
        self.pub_active = self.create_publisher(Bool, topics.TDC_ACTIVE, LATCHED_QOS)
        self.accel: list[InputWatch] = []
        self.pressure: list[InputWatch] = []
        for i in range(len(MOUNT_NAMES)):
            self.accel.append(
                InputWatch(
                    self,
                    Imu,
                    topics.mount_topic(i, topics.PAYLOAD_ACCEL),
                    self._accel_callback(i),
                    SENSOR_QOS,
                )
            )
            self.pressure.append(
                InputWatch(
                    self,
                    FluidPressure,
                    topics.mount_topic(i, topics.CHAMBER_PRESSURE),
                    self._pressure_callback(i),
                    SENSOR_QOS,
                )
            )
            self.create_subscription(
                DiagnosticStatus,
                topics.mount_topic(i, topics.VALVE_STATE),
                self._valve_callback(i),
                LATCHED_QOS,
            )
        check_qos_overrides(self)
        self._codec = NamedVectorCodec('chamber', topics.DEMAND_NAMES)
        self.create_enable_service()
        self.diagnostics = Diagnostics(self)
        self.create_timer(self.watchdog.period, self._watch)
        self.publish_active()
        self.start()

    # -- lifecycle ------------------------------------------------------------------------
    def configure(self) -> None:
        """Start from rest: estimators, delay lines and the pairing forget the past."""
        self.core.reset()
        self.pairer.reset()
        for check in self.pressure_step:
            check.reset()

    def _watches(self) -> list[InputWatch]:
        return self.accel + self.pressure

    def input_errors(self) -> list[str]:
        """What is wrong with the inputs now: publishers, QoS, frames, conventions."""
        out: list[str] = []
        for watch in self._watches():
            out += watch.errors()
        for channel, frame in sorted(self.wrong_frame.items()):
            kind, i = self._channel(channel)
            topic = topics.mount_topic(
                i, topics.PAYLOAD_ACCEL if kind == 'accel' else topics.CHAMBER_PRESSURE
            )
            problem = self.conventions[i].frame_problem(topic, frame, self._frames[kind].decode())
            if problem:
                out.append(problem)
        for i, ns in enumerate(topics.MOUNT_NAMESPACES):
            for check in (self.accel_dc[i], self.pressure_dc[i]):
                if check.problem:
                    out.append(f'{ns}/{check.problem}')
            if self.pressure_step[i].problem:
                out.append(str(self.pressure_step[i].problem))
            out += self.out[i].problems(topics.mount_topic(i, topics.PRESSURE_DEMAND))
        return out

    def waiting_for(self) -> list[str]:
        """Inputs not flowing yet (when activation requires them)."""
        v = self.values
        flowing = v['input_timeout'] if v['activation_requires_input'] else None
        out: list[str] = []
        for watch in self._watches():
            out += watch.waiting(flowing)
        if flowing is not None:  # (a lockstep plant starts once the chain is active)
            for i, ns in enumerate(topics.MOUNT_NAMESPACES):
                pending = (self.accel_dc[i].waiting, self.pressure_dc[i].waiting)
                out += [f'{ns}/{w}' for w in pending if w]
        return out

    def first_sample_pending(self) -> bool:
        """No mount sample has arrived yet."""
        return all(w.messages == 0 for w in self._watches())

    # -- on/off ---------------------------------------------------------------------------
    def enable_problems(self) -> str | None:
        """Why the modes cannot be switched on now (None: they can)."""
        if self.state != 'active':
            return f'table_controller is {self.state}: activate it first (lifecycle)'
        problems: list[str] = []
        for watch in self._watches():
            problems += watch.problems(self.values['input_timeout'])
        if problems:
            return '; '.join(problems)
        for ns, valve in zip(topics.MOUNT_NAMESPACES, self.valves, strict=True):
            state = valve.get('state')
            if state is None:
                return f'no {ns}/{topics.VALVE_STATE}: its compensator cannot drive the valve'
            if state not in DRIVABLE:
                return (
                    f'{ns}/actuator_compensator is {state}: it cannot drive the valve '
                    f'({valve.get("message", "")})'
                )
        return None

    def _valve_callback(self, i: int) -> Any:
        def callback(msg: DiagnosticStatus) -> None:
            valve = {kv.key: kv.value for kv in msg.values}
            valve['message'] = msg.message
            self.valves[i] = valve
            self._follow_the_valves()

        return callback

    def _follow_the_valves(self) -> None:
        """The modes on only while every compensator drives (or is about to drive) its valve."""
        if not self.core.enabled:
            return
        for ns, valve in zip(topics.MOUNT_NAMESPACES, self.valves, strict=True):
            state = valve.get('state')
            who = f'{ns}/actuator_compensator'
            if state == 'tripped':
                self.core.trip(f'{who} in its safe state: {valve.get("fault")}')
                break
            if state in ('passive', 'inactive', 'unconfigured'):
                if self._engage_by is not None and time.monotonic() > self._engage_by:
                    self.core.trip(f'{who} is {state}: the valve is not driven')
                    break
        self._report_trips()

    def _report_trips(self) -> None:
        """Log and report every trip once."""
        trips = self.core.trips
        if trips != self._reported_trips:
            if self.core.fault is not None:
                self.get_logger().error(
                    f'modal TDC tripped off: {self.core.fault}; re-arm with ~/enable'
                )
            self._reported_trips = trips
            self.values['enabled'] = False
            self.report()
        self.publish_active()

    def _watch(self) -> None:
        silent = self.watchdog.check()
        if silent is not None and self.core.enabled:
            self.core.trip(f'mount inputs: no sample for {silent:.3f} s')
        if self.core.enabled and self.state == 'active':
            self._follow_the_valves()
        self._report_trips()

    def on_input_errors(self, errors: list[str]) -> None:
        """The modes on and an input error (a second publisher, QoS, a convention): trip."""
        if self.core.enabled:
            self.core.trip('; '.join(errors))
            self._report_trips()

    # -- the loop -------------------------------------------------------------------------
    @staticmethod
    def _channel(channel: str) -> tuple[str, int]:
        kind, _, mount = channel.partition('_')
        return kind, MOUNT_NAMES.index(mount)

    def _frame_ok(self, channel: str, kind: str, raw: bytes) -> bool:
        if not self._frames[kind] or raw.startswith(self._prefixes[kind], 12):
            if self.wrong_frame:
                self.wrong_frame.pop(channel, None)
            return True
        self.pairer.count_rejected('wrong_frame', channel)
        self.wrong_frame[channel] = header_frame(raw).decode(errors='replace')
        return False

    def _accel_callback(self, i: int) -> Any:
        channel = ACCEL_CHANNELS[i]

        def callback(raw: bytes) -> None:
            if self.state == 'unconfigured':
                return
            try:
                stamp, reading = decode_imu_z(raw)
                ok = self._frame_ok(channel, 'accel', raw)
            except RecordError:
                self.bad_messages += 1
                return
            if not ok:
                return
            accel = self.conventions[i].accel(reading)
            self.accel_dc[i].add(accel)
            self._arrived(channel, stamp, accel)

        return callback

    def _pressure_callback(self, i: int) -> Any:
        channel = PRESSURE_CHANNELS[i]

        def callback(raw: bytes) -> None:
            if self.state == 'unconfigured':
                return
            try:
                stamp, reading = decode_fluid_pressure(raw)
                ok = self._frame_ok(channel, 'pressure', raw)
            except RecordError:
                self.bad_messages += 1
                return
            if not ok:
                return
            pressure = self.conventions[i].dynamic_pressure(reading)
            self.pressure_dc[i].add(pressure)
            in_range = self.pairer.value_reason(channel, (pressure,)) is None
            if in_range and not self.pressure_step[i].accept(pressure):
                self.pairer.count_rejected('steps', channel)
                return
            self._arrived(channel, stamp, pressure)

        return callback

    def _arrived(self, channel: str, stamp: int, value: float) -> None:
        self.watchdog.arrived()
        samples = self.inputs.push(channel, stamp, (value,))
        if self.inputs.stale is not None and self.core.enabled:
            kind, i = self._channel(self.inputs.stale)
            topic = topics.PAYLOAD_ACCEL if kind == 'accel' else topics.CHAMBER_PRESSURE
            self.core.trip(
                f'{topics.mount_topic(i, topic)} stale: more than {self.stale_limit} samples '
                'behind',
                stamp_ns=stamp,
            )
        if self.pairer.counters.jumps != self._jumps:  # the time base broke: start afresh
            self._jumps = self.pairer.counters.jumps
            if self.core.enabled:
                self.core.trip(
                    f'mount inputs: a gap of more than {self.stale_limit} samples', stamp_ns=stamp
                )
        if samples:
            self._emit(samples)
            if self.core.enabled and self._engage_by is None:
                self._engage_by = time.monotonic() + ENGAGE_TIME
        self._report_trips()

    def _emit(self, samples: list[PairedSample]) -> None:
        core = self.core
        if core.enabled:
            wrong = list(self.current_errors)
            wrong += [d.problem for d in (*self.accel_dc, *self.pressure_dc) if d.problem]
            if self.wrong_frame:
                wrong.append('an input of a wrong frame: ' + ', '.join(sorted(self.wrong_frame)))
            if wrong:  # a wrong input must not reach the valves, not even for 0.1 s
                core.trip('; '.join(dict.fromkeys(wrong)))
        for s in samples:
            values = s.values
            accels = [values[ch][0] for ch in ACCEL_CHANNELS]
            pressures = [values[ch][0] for ch in PRESSURE_CHANNELS]
            demand = core.step(accels, pressures)
            if not all(math.isfinite(u) for u in demand):  # never reaches a valve
                core.trip(f'non-finite modal demand {demand}', stamp_ns=s.stamp)
                demand = [0.0] * len(demand)
            blend = core.blends[0]
            for pub, u in zip(self.pubs, demand, strict=True):
                pub.publish(self._codec.encode(s.stamp, (u, blend)))

    def report(self) -> None:
        """The modal controller's status on /diagnostics."""
        c = self.pairer.counters
        core = self.core
        values: dict[str, Any] = {
            'lifecycle': self.state,
            'activation_refused': self.activation_refused,
            'enabled': core.enabled,
            'blend': core.blends[0],
            'gains': ','.join(f'{t.config.gain:.6g}' for t in core.tdcs),
            'modal_demand_pa': ','.join(f'{d:.4g}' for d in core.modal_demand),
            'output_limited': core.limited,
            'bad_messages': self.bad_messages,
            'stale_events': self.inputs.events,
            'valve_states': ','.join(v.get('state', 'unknown') for v in self.valves),
            'lost_messages': sum(w.lost for w in self._watches()),
            **c.as_dict(),
        }
        warn = c.rejected() or c.filled or self.bad_messages
        level = Diagnostics.WARN if warn else Diagnostics.OK
        message = 'modal TDC on' if core.enabled else 'modal TDC off (passive)'
        if self.state != 'active':
            level = Diagnostics.WARN
            message = f'{self.state}: modal TDC off'
            if self.activation_refused:
                message += f' ({self.activation_refused})'
        errors = self.input_errors()
        if errors:
            level, message = Diagnostics.ERROR, '; '.join(errors)
        if core.fault is not None:
            level, message = Diagnostics.ERROR, f'TRIPPED OFF: {core.fault}'
        values.update(trips=core.trips, fault=core.fault)
        self.diagnostics.publish([(level, 'modal', message, values)])


def main(args: list[str] | None = None) -> int:
    """Console script ``table_controller``."""
    return run([TableControllerNode], args)


if __name__ == '__main__':  # pragma: no cover
    raise SystemExit(main())
