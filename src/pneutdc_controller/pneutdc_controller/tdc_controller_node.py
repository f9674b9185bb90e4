"""``tdc_controller``: Eq. (9) as a ROS 2 managed node (thin shell around TimeDelayController).

Subscribes ``payload/state_estimate`` (JointState named vector of the estimator) and the
compensator's latched ``valve/state``; publishes ``tdc/pressure_demand`` (JointState named
vector: ``desired_pressure`` [Pa, dynamic] and ``blend``, the bumpless ramp factor in
[0, 1]; the compensator drives the valve only while ``blend`` > 0) and the latched
``tdc/active`` (std_msgs/Bool).

One truth about "the valve is being driven": ``~/enable`` (std_srvs/SetBool) switches TDC on
only while the node is active, its input flows from one publisher, and the compensator
reports that it can drive the valve; otherwise it answers failure with the reason. While TDC
is on, a compensator that goes to its safe state (or stops driving) trips TDC off with that
reason, at once (no ramp: the valve is not driven any more), so ``tdc/active``, the
diagnostics and the valve agree. Every trip of the node (the input silent or stale, a second
publisher, the compensator safe) switches TDC off at once; ``enabled: false`` and
``~/enable false`` ramp it off over ``ramp_time``. While inactive (lifecycle)
the node publishes its demand with ``blend`` = 0. Gains, reference model, output limit and
ramp time can be set live; a rejected value answers with the reason (e.g. b outside
(0, 2 m/Ap)).
"""

from __future__ import annotations

from collections.abc import Mapping
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool

from pneutdc_common import topics
from pneutdc_common.cdr import NamedVectorCodec, decode_named
from pneutdc_common.errors import RecordError
from pneutdc_common.ros.diagnostics import Diagnostics
from pneutdc_common.ros.inputs import InputWatch, OutputWatch
from pneutdc_common.ros.parameters import LiveParameters, check_qos_overrides
from pneutdc_common.ros.qos import CONTROL_QOS, LATCHED_QOS
from pneutdc_common.ros.spin import run
from pneutdc_common.safety import SilenceWatchdog
from pneutdc_common.samples import StampPairer
from pneutdc_common.shared import SHARED_PARAMETERS
from pneutdc_controller.config import TDC_NODE_PARAMETERS, tdc_config
from pneutdc_controller.switched_node import SwitchedNode
from pneutdc_controller.tdc import TdcConfig, TimeDelayController

__all__ = ['TdcControllerNode', 'main']

#: Largest plausible |value| of each entry of the state estimate (m, m/s, m/s^2, Pa): an
#: estimate beyond these is rejected at the boundary.
STATE_LIMITS = (0.1, 1.0, 50.0, 1e6)
#: Compensator states in which TDC may drive the valve.
DRIVABLE = ('passive', 'warming', 'driving')
#: Seconds the compensator has, after TDC is switched on, to report that it drives the valve.
ENGAGE_TIME = 1.0


class TdcControllerNode(SwitchedNode):
    """TDC node; see the module docstring."""

    core: TimeDelayController

    def __init__(self, **kwargs: Any) -> None:
        specs = SHARED_PARAMETERS + TDC_NODE_PARAMETERS
        super().__init__('tdc_controller', specs, **kwargs)
        config = tdc_config(self.values)
        for warning in config.warnings:
            self.get_logger().warning(warning)
        self.core = TimeDelayController(config)
        self.live = LiveParameters(self, specs, self.values, self._build, self._apply)
        period_ns = int(round(1e9 / self.values['sample_rate']))
        self.stale_limit = int(self.values['stale_samples'])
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
        self.valve: dict[str, str] = {}  # the compensator's last valve/state values
        # when the compensator must drive the valve at the latest (set by the first sample
        # after TDC was switched on)
        self._engage_by: float | None = None
        self.out = OutputWatch()
        self.pub = self.create_publisher(
            JointState, topics.PRESSURE_DEMAND, CONTROL_QOS, event_callbacks=self.out.events()
        )
        self.pub_active = self.create_publisher(Bool, topics.TDC_ACTIVE, LATCHED_QOS)
        self.input = InputWatch(
            self, JointState, topics.STATE_ESTIMATE, self._on_state, CONTROL_QOS
        )
        self.create_subscription(
            DiagnosticStatus, topics.VALVE_STATE, self._on_valve_state, LATCHED_QOS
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
        """Start from rest: an empty delay line, TDC off."""
        self.core.reset()
        self.pairer.reset()

    def input_errors(self) -> list[str]:
        """The input must come from one publisher with a matching QoS."""
        return self.input.errors() + self.out.problems(topics.PRESSURE_DEMAND)

    def waiting_for(self) -> list[str]:
        """The input must flow (when activation requires it)."""
        v = self.values
        return self.input.waiting(v['input_timeout'] if v['activation_requires_input'] else None)

    def first_sample_pending(self) -> bool:
        """No estimate has arrived yet."""
        return self.input.messages == 0

    # -- parameters -----------------------------------------------------------------------
    def _build(self, values: Mapping[str, Any]) -> TdcConfig:
        return tdc_config(values)

    def _apply(self, config: TdcConfig) -> None:
        self.core.reconfigure(config)
        for warning in config.warnings:
            self.get_logger().warning(warning)
        if self.values['enabled'] and not self.core.enabled:
            refused = self.enable_problems()
            if refused:
                self.values['enabled'] = False
                self.get_logger().error(f'enabled: true refused: {refused}')
            else:
                self.switch_on()
        elif not self.values['enabled'] and self.core.enabled:
            self.core.disable()

    # -- on/off ---------------------------------------------------------------------------
    def enable_problems(self) -> str | None:
        """Why TDC cannot be switched on now (None: it can)."""
        if self.state != 'active':
            return f'tdc_controller is {self.state}: activate it first (lifecycle)'
        problems = self.input.problems(self.values['input_timeout'])
        if problems:
            return '; '.join(problems)
        state = self.valve.get('state')
        if state is None:
            return f'no {topics.VALVE_STATE} from actuator_compensator: it cannot drive the valve'
        if state not in DRIVABLE:
            return (
                f'actuator_compensator is {state}: it cannot drive the valve '
                f'({self.valve.get("message", "")})'
            )
        return None

    def _on_valve_state(self, msg: DiagnosticStatus) -> None:
        self.valve = {kv.key: kv.value for kv in msg.values}
        self.valve['message'] = msg.message
        self._follow_the_valve()

    def _follow_the_valve(self) -> None:
        """TDC on only while the compensator drives (or is about to drive) the valve."""
        if not self.core.enabled:
            return
        state = self.valve.get('state')
        if state == 'tripped':
            self.core.trip(
                f'actuator_compensator in its safe state: {self.valve.get("fault")}',
                immediately=True,
            )
        elif state in ('passive', 'inactive', 'unconfigured'):
            late = self._engage_by is not None and time.monotonic() > self._engage_by
            if late:
                self.core.trip(
                    f'actuator_compensator is {state}: the valve is not driven', immediately=True
                )
        self._report_trips()

    def _report_trips(self) -> None:
        """Log and report every trip of the core once: the one trip path of the node."""
        trips = self.core.latch.trips
        if len(trips) != self._reported_trips:
            for trip in trips[self._reported_trips :]:
                self.get_logger().error(f'TDC tripped off: {trip.reason}; re-arm with ~/enable')
            self._reported_trips = len(trips)
            self.values['enabled'] = False
            self.report()
        self.publish_active()

    def _watch(self) -> None:
        silent = self.watchdog.check()
        if silent is not None and self.core.enabled:
            self.core.trip(
                f'{topics.STATE_ESTIMATE}: no sample for {silent:.3f} s', immediately=True
            )
        if self.core.enabled and self.state == 'active':
            self._follow_the_valve()
        self._report_trips()

    def on_input_errors(self, errors: list[str]) -> None:
        """TDC on and an input error (a second publisher, a forger, QoS): trip off at once."""
        if self.core.enabled:
            self.core.trip('; '.join(errors), immediately=True)
            self._report_trips()

    # -- the loop -------------------------------------------------------------------------
    def _on_state(self, raw: bytes) -> None:
        if self.state == 'unconfigured':
            return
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
                    immediately=True,
                    stamp_ns=stamp,
                )
        for s in samples:
            x, v, a, p = s.values['state']
            u = self.core.step(x, v, a, p)
            self.pub.publish(self._codec.encode(s.stamp, (u, self.core.blend)))
        if samples and self.core.enabled and self._engage_by is None:
            self._engage_by = time.monotonic() + ENGAGE_TIME
        self._report_trips()

    def report(self) -> None:
        """The TDC's status on /diagnostics."""
        c = self.pairer.counters
        values = {
            'lifecycle': self.state,
            'activation_refused': self.activation_refused,
            'enabled': self.core.enabled,
            'blend': self.core.blend,
            'gain': self.core.config.gain,
            'output_limited': self.core.limited,
            'last_demand_pa': self.core.output,
            'bad_messages': self.bad_messages,
            'rejected_parameter_sets': self.live.rejected,
            'valve_state': self.valve.get('state'),
            'state_estimate_publishers': ','.join(self.input.publishers()),
            **c.as_dict(),
        }
        warn = c.rejected() or c.filled or self.bad_messages or self.core.config.warnings
        level = Diagnostics.WARN if warn else Diagnostics.OK
        message = 'TDC on' if self.core.enabled else 'TDC off (passive)'
        if self.state != 'active':
            level = Diagnostics.WARN
            message = f'{self.state}: TDC off'
            if self.activation_refused:
                message += f' ({self.activation_refused})'
        errors = self.input_errors()
        if errors:
            level, message = Diagnostics.ERROR, '; '.join(errors)
        if self.core.fault is not None:
            level, message = Diagnostics.ERROR, f'TRIPPED OFF: {self.core.fault}'
        values.update(trips=len(self.core.latch.trips), fault=self.core.fault)
        self.diagnostics.publish([(level, 'tdc', message, values)])


def main(args: list[str] | None = None) -> int:
    """Console script ``tdc_controller``."""
    return run([TdcControllerNode], args)


if __name__ == '__main__':  # pragma: no cover
    raise SystemExit(main())
