"""``plant_sim``: the simulated table as a ROS 2 node (a thin shell around PlantSimulator).

Publishes, per sample k, with ``header.stamp`` = the sample time:

* ``base/accel``, ``payload/accel`` (sensor_msgs/Imu, vertical acceleration in
  ``linear_acceleration.z`` [m/s^2]);
* ``chamber/pressure`` (sensor_msgs/FluidPressure, *absolute* pressure P0 + dynamic [Pa]);
* ``/clock`` (rosgraph_msgs/Clock) in lockstep mode;

and holds the latest ``valve/command`` (std_msgs/Float64 [V]; [Pa] with the ideal actuator)
over each sample interval.

Clock modes:

* **lockstep**: sample k+1 is published only once the command it depends on has arrived
  (the command computed from sample j acts from sample j + ``command_latency``), so a run is
  deterministic, reproduces the offline simulator bit for bit, and goes as fast as the graph
  allows. Stamps are simulated time from 0. With latency 1, two samples are in flight.
* **realtime**: a 1 kHz wall-clock loop (like a DAQ): the latest command received is held
  over each interval (zero-order hold); late and missing commands are counted, and the loop
  latency from publishing sample k to receiving its command is measured. Stamps are the
  scheduled sample times.
"""

from __future__ import annotations

import math
import os
import time
from typing import Any

from rosgraph_msgs.msg import Clock
from std_msgs.msg import Bool, Float64

from pneutdc_common import topics
from pneutdc_common.cdr import decode_float64
from pneutdc_common.errors import ParameterError, RecordError
from pneutdc_common.ros.diagnostics import Diagnostics
from pneutdc_common.ros.lifecycle import ActiveWatch
from pneutdc_common.ros.messages import stamp_from_ns
from pneutdc_common.ros.parameters import declare
from pneutdc_common.ros.qos import CONTROL_QOS, LATCHED_QOS
from pneutdc_common.ros.spin import NodeShell, run, running
from pneutdc_common.shared import SHARED_PARAMETERS
from pneutdc_common.timing import LatencyHistogram
from pneutdc_plant.config import PLANT_PARAMETERS, build_plant
from pneutdc_plant.pacing import LockstepPacer, RealtimeTicks, StartGate
from pneutdc_plant.parameters import absolute_static_pressure
from pneutdc_plant.sensor_topics import SensorPublishers

__all__ = ['PlantSimNode', 'main']


#: Seconds the plant waits, after its last sample, for the chain to answer the deactivation.
END_DEACTIVATE_TIMEOUT = 5.0


class PlantSimNode(NodeShell):
    """Simulated plant node; see the module docstring for topics and clock modes."""

    drives_executor = True

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('plant_sim', **kwargs)
        self.values = declare(self, SHARED_PARAMETERS + PLANT_PARAMETERS)
        v = self.values
        fs = v['sample_rate']
        period_ns = 1e9 / fs
        if abs(period_ns - round(period_ns)) > 1e-6:
            raise ParameterError(f'sample_rate {fs} Hz does not give a whole number of ns')
        self.period_ns = int(round(period_ns))
        self.plant = build_plant(v)
        self.idle = v['valve_bias_voltage'] if v['actuator'] == 'valve' else 0.0
        self.p0 = absolute_static_pressure(v['static_pressure'], 'plant_sim')
        self.lockstep = v['clock_mode'] == 'lockstep'
        if not self.lockstep and int(v['command_latency']) != 1:
            self.get_logger().warning('realtime mode holds the latest command: latency is 1')
        self.n_total = int(round(v['duration'] * fs)) if v['duration'] > 0 else None
        self.sensors = SensorPublishers(self, v)
        self.pub_clock = self.create_publisher(Clock, topics.CLOCK, 10) if self.lockstep else None
        sub = self.create_subscription(
            Float64, topics.VALVE_COMMAND, self._on_command, CONTROL_QOS, raw=True
        )
        self._command_topic = sub.topic_name
        self._recorder_ready = False
        if v['wait_for_recorder']:
            self.create_subscription(
                Bool, topics.RECORDER_READY, self._on_recorder_ready, LATCHED_QOS
            )
        names = [n.strip() for n in v['wait_for_active'].split(',') if n.strip()]
        self.chain = ActiveWatch(self, names) if names and self.lockstep else None
        names = [n.strip() for n in v['deactivate_at_end'].split(',') if n.strip()]
        self.end_chain = ActiveWatch(self, names) if names else None
        self._end_order = names
        self.diagnostics = Diagnostics(self)
        self.gate = StartGate(v['start_delay'])
        self.pacer = LockstepPacer(int(v['command_latency']), self.idle, v['command_timeout'])
        self.ticks = RealtimeTicks(self.period_ns)
        self.published = 0
        self.non_finite_commands = 0
        self._received_rt = 0  # realtime: commands received
        self._applied = self.idle  # realtime: the latest command received
        self.applied_min = self.applied_max = self.idle
        self._publish_wall: dict[int, int] = {}  # lockstep: sample -> publish time
        self._last_publish_ns: int | None = None  # realtime: newest sample's publish time
        self._t0_ns = 0
        self._t_run = 0.0
        self.loop_latency = LatencyHistogram()
        self.create_timer(1.0, self._publish_diagnostics)
        if self.lockstep:
            self.create_timer(0.02, self._lockstep_watchdog)
        self._start_timer = self.create_timer(0.05, self._try_start)

    @property
    def commands_received(self) -> int:
        """Commands received (in lockstep, a held missing command counts as received)."""
        return self.pacer.received if self.lockstep else self._received_rt

    @property
    def missing_commands(self) -> int:
        """Commands that never came in time: held (lockstep) or missed deadlines (realtime)."""
        return self.pacer.missing if self.lockstep else self.ticks.missing

    @property
    def late_commands(self) -> int:
        """Realtime: commands that came after their deadline."""
        return self.ticks.late

    # -- start-up -------------------------------------------------------------------------
    def _on_recorder_ready(self, msg: Bool) -> None:
        self._recorder_ready = bool(msg.data)

    def _graph_ready(self) -> bool:
        # The estimator reads payload/accel; the compensator publishes valve/command (and
        # reads chamber/pressure, as the estimator does); the recorder, when waited for,
        # says when every recorded topic has a publisher.
        if self.values['wait_for_recorder'] and not self._recorder_ready:
            return False
        if self.chain is not None and not self.chain.poll():
            return False
        return (
            self.count_subscribers(self.sensors.payload.topic_name) > 0
            and self.count_subscribers(self.sensors.pressure.topic_name) > 1
            and self.count_publishers(self._command_topic) > 0
        )

    def _try_start(self) -> None:
        outcome = self.gate.poll(self._graph_ready())
        if outcome is None:
            return
        if outcome == 'timeout':
            waiting = ''
            if self.chain is not None and not self.chain.all_active:
                waiting = (
                    ' (not active: '
                    + ', '.join(f'{n} {s}' for n, s in self.chain.states.items() if s != 'active')
                    + ')'
                )
            self.get_logger().warning(
                f'no controller after {self.gate.waited:.1f} s{waiting}: starting anyway '
                '(commands held at bias)'
            )
        else:
            time.sleep(0.5)  # let the remaining endpoint matching settle
        self._start_timer.cancel()
        self._t_run = time.monotonic()
        self.get_logger().info(
            f'{self.values["clock_mode"]} run, {self.values["sample_rate"]:g} Hz, '
            f'ground: {self.plant.ground.description}'
        )
        if self.lockstep:
            self.pacer.restart_wait()
            self._advance_ready()

    # -- publishing -----------------------------------------------------------------------
    def _publish_sample(self) -> None:
        meas = self.plant.measure()
        k = meas.index
        t_ns = k * self.period_ns
        if not self.lockstep:
            t_ns += self._t0_ns
        self.sensors.publish(
            t_ns, meas.base_accel, meas.payload_accel, self.p0 + meas.chamber_pressure
        )
        now = time.perf_counter_ns()
        if self.lockstep:
            self._publish_wall[k] = now
            self.pacer.published()
        else:
            self._last_publish_ns = now
        if self.pub_clock is not None and k % self.values['clock_period'] == 0:
            self.pub_clock.publish(Clock(clock=stamp_from_ns(t_ns)))
        self.published += 1

    def stats(self) -> dict[str, object]:
        """Run statistics (also written to ``stats_file`` at the end)."""
        wall = time.monotonic() - self._t_run if self.gate.started else 0.0
        out: dict[str, object] = {
            'clock_mode': self.values['clock_mode'],
            'samples_published': self.published,
            'commands_received': self.commands_received,
            'missing_commands': self.missing_commands,
            'late_commands': self.late_commands,
            'non_finite_commands': self.non_finite_commands,
            'wall_time_s': wall,
            'sim_time_s': self.plant.time,
            'real_time_factor': self.plant.time / wall if wall > 0 else None,
            'latency_ms': self.latency_stats(),
            'applied_command_min': self.applied_min,
            'applied_command_max': self.applied_max,
            'valve_saturations': self.plant.actuator.saturations,
        }
        lateness = self.ticks.lateness
        if lateness.count:
            out['tick_lateness_ms'] = lateness.summary_ms()
            # ticks that began more than a period after their wall-clock time: the machine
            # (or the host of a VM) held the loop off; the samples then come in a burst
            out['late_ticks'] = lateness.count_above(self.period_ns)
        return out

    def _finish(self) -> None:
        if not self.done and self.end_chain is not None:
            # the run is over: not a silence fault downstream; in the order given (the TDC
            # first, so that it never sees its compensator go inactive under it)
            self.end_chain.deactivate(self._end_order)
        if not self.done and self.values['stats_file']:
            import json

            with open(self.values['stats_file'], 'w') as f:
                json.dump(self.stats(), f, indent=1)
        if not self.done:
            wall = time.monotonic() - self._t_run
            self.get_logger().info(
                f'finished: {self.published} samples in {wall:.2f} s wall '
                f'({self.plant.time / wall:.2f}x real time), {self.commands_received} commands, '
                f'{self.missing_commands} missing, {self.late_commands} late, '
                f'latency {self.latency_stats()}'
            )
        self.done = True

    # -- commands -------------------------------------------------------------------------
    def _on_command(self, raw: bytes) -> None:
        now = time.perf_counter_ns()
        try:
            value = decode_float64(raw)
        except RecordError:
            value = math.nan
        if not math.isfinite(value):
            self.non_finite_commands += 1
            value = self.pacer.applied if self.lockstep else self._applied  # never NaN
        if self.lockstep:
            # Lockstep delivers every command, in order: the n-th answers sample n.
            sent = self._publish_wall.pop(self.pacer.received, None)
            if sent is not None:
                self.loop_latency.add(now - sent)
            self.pacer.command(value)
            if self.gate.started:
                self._advance_ready()
        else:
            # Realtime: a command answers the newest sample published before it arrived
            # (exact while the loop latency is below one period; a lower bound beyond).
            if self._last_publish_ns is not None:
                self.loop_latency.add(now - self._last_publish_ns)
            self._received_rt += 1
            self.ticks.arrived()
            self._applied = value

    def _advance(self, applied: float) -> None:
        if applied < self.applied_min:
            self.applied_min = applied
        elif applied > self.applied_max:
            self.applied_max = applied
        self.plant.advance(applied)

    def _advance_ready(self) -> None:
        while not self.done:
            if self.n_total is not None and self.published >= self.n_total:
                # the run is over once the last sample is answered (or its command timed
                # out): only then may the chain be deactivated, or its last command would be
                # the bias instead of the answer
                if self.pacer.answered:
                    self._finish()
                return
            if self.published:
                command = self.pacer.next_command()
                if command is None:
                    return
                self._advance(command)
            self._publish_sample()

    def _lockstep_watchdog(self) -> None:
        if not self.gate.started or self.done:
            return
        if self.n_total is not None and self.published >= self.n_total:
            if self.pacer.hold_last_if_late():
                self.get_logger().warning(
                    f'no valve command for the last sample within '
                    f'{self.values["command_timeout"]} s: the run ends without it'
                )
            self._advance_ready()
            return
        if self.pacer.hold_if_late():
            self.get_logger().warning(
                f'no valve command for sample {self.pacer.received - 1} within '
                f'{self.values["command_timeout"]} s: holding {self.pacer.applied:.4f}',
                throttle_duration_sec=5.0,
            )
            self._advance_ready()

    # -- realtime -------------------------------------------------------------------------
    def spin_with(self, executor: Any) -> None:
        """Drive the process's executor (realtime mode): one thread, ticks at 1 kHz.

        Between ticks the executor handles incoming commands (``spin_once`` with a timeout up
        to the next tick), so a command is taken the moment it arrives and no lock or second
        Python thread competes with the tick for the GIL. In lockstep mode the plant is
        driven by its callbacks and the ordinary spin loop is used.
        """
        while not self.gate.started and running():
            executor.spin_once(timeout_sec=0.05)
        if not self.lockstep:
            self._realtime_loop(executor)
        while running() and not self.done:
            executor.spin_once(timeout_sec=0.1)
        # the chain's deactivation at the end, one node after the other (bounded)
        t_end = time.monotonic() + END_DEACTIVATE_TIMEOUT
        while (
            running()
            and self.end_chain is not None
            and self.end_chain.deactivating
            and time.monotonic() < t_end
        ):
            executor.spin_once(timeout_sec=0.05)

    def _realtime_loop(self, executor: Any) -> None:
        self._t0_ns = time.time_ns()
        ticks = self.ticks
        ticks.start()
        k = 0
        while running() and (self.n_total is None or k < self.n_total):
            # Let this process's DDS threads run: under SCHED_FIFO they have the loop's own
            # priority, and a loop catching up after a pause (never blocking) would otherwise
            # keep them, and the commands they deliver, off the CPU.
            os.sched_yield()
            executor.spin_once(timeout_sec=0.0)  # a command that is already here, even when late
            while True:
                remaining = ticks.remaining_ns(k)
                if remaining <= 0:
                    break
                executor.spin_once(timeout_sec=remaining / 1e9)
            ticks.tick(k)
            if k > 0:
                self._advance(self._applied)
            self._publish_sample()
            k += 1
        # duration reached: collect the commands still in flight for the last samples, so
        # that only a command that never came counts as lost
        t_end = time.monotonic() + 0.2
        while running() and self.commands_received < self.published and time.monotonic() < t_end:
            executor.spin_once(timeout_sec=0.01)
        if running():
            self._finish()

    def close(self) -> None:
        """Before the process exits: let every subscriber acknowledge the last samples.

        Only after a normal end (``duration`` reached); after Ctrl-C/SIGTERM rclpy has
        already shut the context down (:func:`~pneutdc_common.ros.spin.run` absorbs the
        error of a signal that comes while waiting).
        """
        from rclpy.duration import Duration

        if not self.context.ok():
            return
        for pub in self.sensors.publishers:
            pub.wait_for_all_acked(Duration(seconds=1.0))

    # -- diagnostics ----------------------------------------------------------------------
    def latency_stats(self) -> dict[str, float]:
        """Loop latency percentiles [ms], sample published to its command received."""
        return self.loop_latency.summary_ms()

    def _publish_diagnostics(self) -> None:
        level = Diagnostics.OK
        message = 'running' if self.gate.started else 'waiting for the controller'
        if self.missing_commands or self.non_finite_commands:
            level = Diagnostics.WARN
            message = 'commands missing or non-finite'
        values = {
            'clock_mode': self.values['clock_mode'],
            'samples_published': self.published,
            'commands_received': self.commands_received,
            'missing_commands': self.missing_commands,
            'late_commands': self.late_commands,
            'non_finite_commands': self.non_finite_commands,
            'valve_saturations': self.plant.actuator.saturations,
            'sim_time_s': self.plant.time,
            **self.latency_stats(),
        }
        self.diagnostics.publish([(level, 'plant', message, values)])


def main(args: list[str] | None = None) -> int:
    """Console script ``plant_sim``."""
    return run([PlantSimNode], args)


if __name__ == '__main__':  # pragma: no cover
    raise SystemExit(main())
