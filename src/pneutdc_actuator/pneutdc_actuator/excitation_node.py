"""``valve_excitation``: the identification excitation as a ROS 2 managed node (thin shell).

Answers every ``chamber/pressure`` sample (sensor_msgs/FluidPressure) with one command,
stamped with that sample, from :class:`~pneutdc_actuator.excitation.ExcitationRun`:

* target ``valve``: the valve voltage on ``valve/command`` (std_msgs/Float64 [V]) and on
  ``valve/command_stamped`` (the named vector ``valve_voltage``), so a bag pairs each
  command with the pressure sample it answers (FRF_VP, Eq. 13);
* target ``pressure_demand``: a desired pressure on ``tdc/pressure_demand`` (named vector
  ``desired_pressure``, ``blend`` 1 while the run is on) for ``actuator_compensator``
  (FRF_DP, Eq. 16, Figs. 10-12).

It runs with ``plant_sim`` (lockstep or realtime) or ``sensor_bridge`` (the rig) in place of
the controller chain. Safety, all leading to the idle command (the bias voltage, or no
demand) for the rest of the run, latched:

* it refuses to activate while ``tdc/active`` is true, while another node publishes its
  output topic (the compensator or the TDC), or while another node of its namespace has an
  ERROR on ``/diagnostics``; any of these during the run stops it at once (the next sample
  gets the idle command);
* the chamber pressure moving more than ``pressure_limit`` from its value at the start, a
  stamp jump beyond ``max_gap``, a pressure sample in a foreign frame stop it too;
* Ctrl-C or SIGTERM send the idle command once more before the node exits (rclpy's own
  signal handlers are replaced, so the context is still usable for that);
* while inactive (lifecycle) every pressure sample is answered with the idle command, unless
  another node publishes the output topic (then it publishes nothing).

Nothing re-arms by itself: a new run starts only with an explicit activation.
"""

from __future__ import annotations

import json
import math
import signal
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Bool, Float64

from pneutdc_actuator.excitation import ExcitationConfig, ExcitationRun
from pneutdc_actuator.excitation_config import EXCITATION_NODE_PARAMETERS, excitation_config
from pneutdc_common import topics
from pneutdc_common.cdr import (
    FloatCodec,
    NamedVectorCodec,
    decode_fluid_pressure,
    header_frame,
)
from pneutdc_common.errors import RecordError
from pneutdc_common.ros.diagnostics import Diagnostics
from pneutdc_common.ros.inputs import InputWatch, OutputWatch
from pneutdc_common.ros.lifecycle import LoopNode
from pneutdc_common.ros.parameters import check_qos_overrides
from pneutdc_common.ros.qos import CONTROL_QOS, LATCHED_QOS, SENSOR_QOS
from pneutdc_common.ros.spin import flush_reliable, run
from pneutdc_common.shared import SHARED_PARAMETERS

__all__ = ['ValveExcitationNode', 'main']

_ERROR = 2  # diagnostic_msgs/DiagnosticStatus.ERROR


def _level(value: Any) -> int:
    return value[0] if isinstance(value, bytes | bytearray) else int(value)


class ValveExcitationNode(LoopNode):
    """Excitation node; see the module docstring.

    Parameters
    ----------
    handle_signals : bool
        Replace rclpy's SIGINT/SIGTERM handlers so that Ctrl-C sends the idle command before
        the context goes down (:func:`main` does; a node built in someone else's process
        leaves the process's handlers alone).
    """

    def __init__(self, handle_signals: bool = False, **kwargs: Any) -> None:
        specs = SHARED_PARAMETERS + EXCITATION_NODE_PARAMETERS
        super().__init__('valve_excitation', specs, **kwargs)
        v = self.values
        self.config: ExcitationConfig = excitation_config(v)
        self.run: ExcitationRun | None = None
        self._frame = v['chamber_frame_id'].encode()
        self._valve = self.config.target == 'valve'
        self.output_topic = topics.VALVE_COMMAND if self._valve else topics.PRESSURE_DEMAND
        self.out = OutputWatch()
        if self._valve:
            self.pub = self.create_publisher(
                Float64, topics.VALVE_COMMAND, CONTROL_QOS, event_callbacks=self.out.events()
            )
            self.pub_stamped = self.create_publisher(
                JointState, topics.VALVE_COMMAND_STAMPED, CONTROL_QOS
            )
            self._codec = NamedVectorCodec(v['chamber_frame_id'], topics.VALVE_NAMES)
        else:
            self.pub = self.create_publisher(
                JointState, topics.PRESSURE_DEMAND, CONTROL_QOS, event_callbacks=self.out.events()
            )
            self._codec = NamedVectorCodec(v['chamber_frame_id'], topics.DEMAND_NAMES)
        self._output_resolved = self.pub.topic_name
        self.pressure = InputWatch(
            self, FluidPressure, topics.CHAMBER_PRESSURE, self._on_pressure, SENSOR_QOS
        )
        self.tdc_active = False
        self.create_subscription(Bool, topics.TDC_ACTIVE, self._on_tdc_active, LATCHED_QOS)
        self.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics, 100)
        self._namespace = self.get_namespace().rstrip('/')
        self._me = self.get_fully_qualified_name()
        self.errors_seen: dict[str, str] = {}  # node status name -> its ERROR message
        self.others: list[str] = []  # other publishers of the output topic
        self.wrong_frame: str | None = None
        self.bad_messages = 0
        self.commands = 0
        self._reported_end = False
        self._interrupted = False
        self.diagnostics = Diagnostics(self)
        check_qos_overrides(self)
        if handle_signals:  # the process is this node's (``main``)
            self._install_signal_handlers()
        self.create_timer(0.1, self._supervise)
        self.start()

    # -- signals --------------------------------------------------------------------------
    def _install_signal_handlers(self) -> None:
        """Replace rclpy's SIGINT/SIGTERM handlers, which shut the context down at once.

        With them, nothing could be published after Ctrl-C; this handler first stops the run
        and sends the idle command, then ends the spin (a second signal interrupts at once).
        """
        from rclpy.signals import uninstall_signal_handlers

        uninstall_signal_handlers()
        signal.signal(signal.SIGINT, self._on_signal)
        signal.signal(signal.SIGTERM, self._on_signal)

    def _on_signal(self, signum: int, frame: Any) -> None:
        if self._interrupted:
            raise KeyboardInterrupt
        self._interrupted = True
        name = signal.Signals(signum).name
        self._halt(f'interrupted ({name})')
        self.done = True

    def _halt(self, reason: str) -> None:
        """Stop the run (if any) and send the idle command once, unsolicited."""
        if self.run is not None and self.run.active:
            self.run.stop(reason)
            self.get_logger().warning(f'stopped, idle command: {reason}')
            self._end_of_run()
        if self.context.ok() and not self.others:
            stamp = self.run.newest_ns if self.run is not None and self.run.newest_ns else 0
            self._send(stamp, self.config.idle, blend=0.0)

    # -- lifecycle ------------------------------------------------------------------------
    def configure(self) -> None:
        """Build the excitation (a signal that would leave the valve range is refused)."""
        self.run = ExcitationRun(
            self.config, self.values['max_gap'], self.values['pressure_limit']
        )
        self._reported_end = False

    def input_errors(self) -> list[str]:
        """Why the excitation must not run: TDC on, another driver, an ERROR, bad input."""
        out = self.pressure.errors()
        if self.tdc_active:
            out.append(
                f'{topics.TDC_ACTIVE} is true: the TDC drives the valve; switch it off '
                '(tdc_controller/enable false) before exciting'
            )
        self.others = self._other_publishers()
        if self.others:
            out.append(
                f'{self._output_resolved} is also published by {", ".join(self.others)}: stop '
                'it (one driver of the valve at a time)'
            )
        if self.values['stop_on_error']:
            out += [f'ERROR on /diagnostics from {n}: {m}' for n, m in self.errors_seen.items()]
        if self.wrong_frame is not None:
            out.append(
                f'{topics.CHAMBER_PRESSURE} comes in frame {self.wrong_frame!r}, expected '
                f'{self._frame.decode()!r}'
            )
        out += self.out.problems(self._output_resolved)
        return out

    def waiting_for(self) -> list[str]:
        """The pressure input not there yet (not flowing, when activation requires it)."""
        v = self.values
        return self.pressure.waiting(1.0 if v['activation_requires_input'] else None)

    def activate(self) -> None:
        """A new run, starting at the next pressure sample (an explicit activation)."""
        self.run = ExcitationRun(
            self.config, self.values['max_gap'], self.values['pressure_limit']
        )
        self._reported_end = False
        c = self.config
        amp = f'{c.amplitude:g} {c.unit} rms'
        self.get_logger().info(
            f'excitation armed: {c.signal} {amp}, {c.band_low:g}-{c.band_high:g} Hz, '
            f'{c.duration:g} s after a {c.lead_in:g} s lead-in, on {self._output_resolved}'
        )

    def deactivate(self) -> None:
        """Stop the run; the idle command from now on."""
        if self.run is not None and self.run.active:
            self.run.stop('deactivated')
            self._end_of_run()

    # -- inputs ---------------------------------------------------------------------------
    def _other_publishers(self) -> list[str]:
        out = []
        for info in self.get_publishers_info_by_topic(self._output_resolved):
            name = f'{info.node_namespace.rstrip("/")}/{info.node_name}'
            if name != self._me:
                out.append(name)
        return sorted(set(out))

    def _on_tdc_active(self, msg: Bool) -> None:
        self.tdc_active = bool(msg.data)
        if self.tdc_active:
            self._stop_if_running(f'{topics.TDC_ACTIVE} became true: the TDC drives the valve')

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            node = status.name.split(':', 1)[0]
            if node == self._me:
                continue
            if self._namespace and not node.startswith(self._namespace + '/'):
                continue
            if _level(status.level) == _ERROR:
                self.errors_seen[node] = status.message
                if self.values['stop_on_error']:
                    self._stop_if_running(f'ERROR on /diagnostics from {node}: {status.message}')
            else:
                self.errors_seen.pop(node, None)

    def _supervise(self) -> None:
        """Every 0.1 s: an input error (a second driver appeared...) stops a running run."""
        if self.state == 'active' and self.run is not None and self.run.active:
            errors = self.input_errors()
            if errors:
                self._stop_if_running('; '.join(errors))

    def _stop_if_running(self, reason: str) -> None:
        if self.state == 'active' and self.run is not None and self.run.active:
            self.run.stop(reason)
            self.get_logger().error(f'stopped, idle command: {reason}')
            self._end_of_run()

    def _on_pressure(self, raw: bytes) -> None:
        if self.state == 'unconfigured' or self._interrupted:
            return
        try:
            stamp, reading = decode_fluid_pressure(raw)
            frame = header_frame(raw)
        except RecordError:
            self.bad_messages += 1
            return
        if self._frame and frame != self._frame:
            self.wrong_frame = frame.decode(errors='replace')
            self._stop_if_running(
                f'{topics.CHAMBER_PRESSURE} came in frame {self.wrong_frame!r}, expected '
                f'{self._frame.decode()!r}'
            )
        run_ = self.run
        if self.state != 'active' or run_ is None:
            if not self.others:  # inactive: the idle command, unless someone else drives
                self._send(stamp, self.config.idle, blend=0.0)
            return
        if run_.state == 'idle':
            run_.start(stamp)
        run_.check_pressure(reading)
        value = run_.command(stamp)
        self._send(stamp, value, blend=1.0 if run_.active else 0.0)
        if not run_.active and not self._reported_end:
            if run_.state == 'stopped':
                self.get_logger().error(f'stopped, idle command: {run_.reason}')
            else:
                self.get_logger().info(
                    f'excitation done: {run_.samples_excited} samples, {run_.clamped} clamped'
                )
            self._end_of_run()

    def _send(self, stamp: int, value: float, blend: float) -> None:
        if not math.isfinite(value):  # cannot happen (ExcitationRun); never NaN to a valve
            value = self.config.idle
        self.commands += 1
        if self._valve:
            self.pub.publish(FloatCodec.encode(value))
            self.pub_stamped.publish(self._codec.encode(stamp, (value,)))
        else:
            self.pub.publish(self._codec.encode(stamp, (value, blend)))

    # -- reporting ------------------------------------------------------------------------
    def outcome(self) -> dict[str, Any]:
        """What the run did: state, reason, samples, clamps (the stats file)."""
        run_ = self.run
        c = self.config
        out: dict[str, Any] = {
            'lifecycle': self.state,
            'state': run_.state if run_ is not None else 'unconfigured',
            'reason': run_.reason if run_ is not None else None,
            'target': c.target,
            'signal': c.signal,
            'amplitude': c.amplitude,
            'unit': c.unit,
            'band': [c.band_low, c.band_high],
            'duration_s': c.duration,
            'lead_in_s': c.lead_in,
            'seed': c.seed,
            'bias_voltage': c.bias_voltage,
            'commands': self.commands,
        }
        if run_ is not None:
            out.update(
                samples_excited=run_.samples_excited,
                samples_total=run_.total_samples,
                clamped=run_.clamped,
                rejected_stamps=run_.rejected,
                start_stamp_ns=run_.start_ns,
                excitation_start_stamp_ns=(
                    None
                    if run_.start_ns is None
                    else run_.start_ns + int(round(c.lead_in * c.sample_rate)) * c.period_ns
                ),
            )
        return out

    def _end_of_run(self) -> None:
        self._reported_end = True
        path = self.values['stats_file']
        if path:
            with open(path, 'w') as f:
                json.dump(self.outcome(), f, indent=1)
        self.report()

    def report(self) -> None:
        """The excitation's status on /diagnostics."""
        run_ = self.run
        state = run_.state if run_ is not None else 'unconfigured'
        level, message = Diagnostics.OK, state
        if self.state != 'active':
            level, message = Diagnostics.WARN, f'{self.state}: idle command'
        elif state == 'stopped' and run_ is not None:
            level, message = Diagnostics.ERROR, f'STOPPED, idle command: {run_.reason}'
        elif state == 'exciting' and run_ is not None:
            message = f'exciting ({100 * run_.progress:.0f} %)'
        errors = self.input_errors() if self.state != 'unconfigured' else []
        if errors and level != Diagnostics.ERROR:
            level = Diagnostics.ERROR if self.state == 'active' else Diagnostics.WARN
            message = '; '.join(errors)
        values = {
            'activation_refused': self.activation_refused,
            'bad_messages': self.bad_messages,
            'pressure_publishers': ','.join(self.pressure.publishers()),
            **{k: v for k, v in self.outcome().items() if not isinstance(v, list)},
        }
        self.diagnostics.publish([(level, 'excitation', message, values)])

    def close(self) -> None:
        """Before the process exits: stop, the idle command once more, wait for it to arrive."""
        if not self.context.ok():
            return
        self._halt('shut down')
        flush_reliable(self, [self.pub], timeout=1.0)


def main(args: list[str] | None = None) -> int:
    """Console script ``valve_excitation``."""
    return run([lambda: ValveExcitationNode(handle_signals=True)], args)


if __name__ == '__main__':  # pragma: no cover
    raise SystemExit(main())
