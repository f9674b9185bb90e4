"""``plant_sim``: the simulated table as a ROS 2 node (a thin shell around the plant objects).

``plant: single`` (default) runs :class:`~pneutdc_plant.plant.PlantSimulator`, the paper's one
isolator; ``plant: table`` runs :class:`~pneutdc_plant.table.TablePlant`, the rigid top on four
isolators (``docs/table.md``), the same object the offline table simulator steps. The table's
topics are each mount's, under ``mount_fl``, ``mount_fr``, ``mount_rl``, ``mount_rr``
(:data:`pneutdc_common.topics.MOUNT_NAMESPACES`): ``mount_fl/payload/accel`` and so on, and it
takes one ``mount_xx/valve/command`` per mount. The chamber pressure of mount i is published
about its own static pressure P0_i (decision T1). A ``table_*``, ``floor_*`` or
``atmospheric_pressure`` parameter given to the one-isolator plant is refused (exit 2).

Publishes, per sample k and mount, with ``header.stamp`` = the sample time:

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
  scheduled sample times. With no command for more than ``command_timeout_samples``
  samples (and as long in wall time) the valve input goes to its bias until commands
  return (:class:`~pneutdc_plant.pacing.CommandTimeout`, per mount): the rig side goes safe
  on its own when the link to the controller is lost; ERROR on ``/diagnostics`` while it
  lasts.
"""

from __future__ import annotations

from collections.abc import Sequence
import math
import os
import time
from typing import Any

from rosgraph_msgs.msg import Clock
from std_msgs.msg import Bool, Float64

from pneutdc_common import topics
from pneutdc_common.cdr import decode_float64
from pneutdc_common.errors import ParameterError, RecordError
from pneutdc_common.rigid import MOUNT_NAMES
from pneutdc_common.ros.diagnostics import Diagnostics
from pneutdc_common.ros.inputs import publisher_names, takes_part
from pneutdc_common.ros.lifecycle import ERROR_LATENCY, ActiveWatch
from pneutdc_common.ros.local import run_pending
from pneutdc_common.ros.messages import stamp_from_ns
from pneutdc_common.ros.parameters import declare, given_parameters
from pneutdc_common.ros.qos import CONTROL_QOS, LATCHED_QOS
from pneutdc_common.ros.spin import NodeShell, flush_reliable, run, running
from pneutdc_common.shared import SHARED_PARAMETERS
from pneutdc_common.timing import LatencyHistogram
from pneutdc_plant.commanders import CommanderWatch
from pneutdc_plant.config import (
    PLANT_PARAMETERS,
    build_plant,
    build_table,
    table_parameter_problem,
)
from pneutdc_plant.pacing import (
    CommandTimeout,
    LockstepPacer,
    RealtimeTicks,
    StartGate,
)
from pneutdc_plant.parameters import absolute_static_pressure
from pneutdc_plant.plant import PlantSample
from pneutdc_plant.sensor_topics import SensorPublishers

__all__ = ['PlantSimNode', 'main']


class _Mount:
    """One isolator's side of ``plant_sim``: its sensor topics, its valve command, its pacing.

    Parameters
    ----------
    node : PlantSimNode
        The node.
    prefix : str
        Namespace of the mount's topics ('' for the one isolator, ``'mount_fl/'``...).
    p0 : float
        Its static pressure [Pa, absolute]: the chamber pressure is published as P0 + p.
    """

    def __init__(self, node: PlantSimNode, prefix: str, p0: float) -> None:
        v = node.values
        self.node = node
        self.p0 = p0
        self.sensors = SensorPublishers(node, v, prefix)
        sub = node.create_subscription(
            Float64, prefix + topics.VALVE_COMMAND, self._on_command, CONTROL_QOS, raw=True
        )
        self.command_topic = sub.topic_name
        self.pacer = LockstepPacer(int(v['command_latency']), node.idle, v['command_timeout'])
        self.ticks = RealtimeTicks(node.period_ns)
        self.guard = CommandTimeout(v['command_timeout_samples'], node.period_ns, node.idle)
        self.commanders = CommanderWatch(node, self.command_topic, node.idle)
        self.sole = self.commanders.sole
        self.loop_latency = LatencyHistogram()
        self.non_finite_commands = 0
        self.received_rt = 0  # realtime: commands received
        self.applied = node.idle  # realtime: the latest command received
        self.publish_wall: dict[int, int] = {}  # lockstep: sample -> publish time
        self.last_publish_ns: int | None = None  # realtime: newest sample's publish time

    @property
    def commands_received(self) -> int:
        """Commands received (in lockstep, a held missing command counts as received)."""
        return self.pacer.received if self.node.lockstep else self.received_rt

    @property
    def missing_commands(self) -> int:
        """Commands that never came in time: held (lockstep) or missed deadlines (realtime)."""
        return self.pacer.missing if self.node.lockstep else self.ticks.missing

    def ready(self, recorders: frozenset[tuple[str, str]]) -> bool:
        """The estimator (or modal controller) and the compensator are there and matched.

        A recorder subscribes to the sensor topics too, so the subscribers of the nodes in
        ``recorders`` (namespace, name) do not count: counted with them, a recorder that came
        up first let the run start before the estimator was there, whose first samples were
        then lost. Nor do a lab's own observers (nodes that publish nothing of the loop).
        Every subscriber the graph shows must also be matched by the publisher (discovered is
        not yet matched: a sample published then reaches no one).
        """
        node = self.node
        return (
            self._consumers(self.sensors.payload, recorders) > 0
            and self._consumers(self.sensors.pressure, recorders) > 1
            and node.count_publishers(self.command_topic) > 0
        )

    def _consumers(self, pub: Any, recorders: frozenset[tuple[str, str]]) -> int:
        """Subscribers of ``pub``'s topic that take part in the loop, once all are matched.

        Not counted: the nodes in ``recorders``, and every node that publishes nothing but
        what an observer does (:func:`~pneutdc_common.ros.inputs.takes_part`: a lab's own
        ``ros2 bag record`` or plotter, which would stand in for the estimator as pneutdc's
        recorder once did). 0 while a subscriber the graph shows is not matched yet.
        """
        node = self.node
        subs = node.get_subscriptions_info_by_topic(pub.topic_name)
        if pub.get_subscription_count() < len(subs):
            return 0
        return sum(
            (s.node_namespace, s.node_name) not in recorders
            and takes_part(node, s.node_namespace, s.node_name)
            for s in subs
        )

    def publish(self, t_ns: int, meas: PlantSample) -> None:
        """Publish one sample of this mount."""
        self.sensors.publish(
            t_ns, meas.base_accel, meas.payload_accel, self.p0 + meas.chamber_pressure
        )
        now = time.perf_counter_ns()
        if self.node.lockstep:
            self.publish_wall[meas.index] = now
            self.pacer.published()
        else:
            self.last_publish_ns = now

    def _on_command(self, raw: bytes) -> None:
        now = time.perf_counter_ns()
        node = self.node
        if self.commanders.on_command():
            node.commanders_changed()
        try:
            value = decode_float64(raw)
        except RecordError:
            value = math.nan
        if not math.isfinite(value):
            self.non_finite_commands += 1
            value = self.pacer.latest if node.lockstep else self.applied  # never NaN
        if node.lockstep:
            # Lockstep delivers every command, in order: the n-th answers sample n.
            sent = self.publish_wall.pop(self.pacer.received, None)
            if sent is not None:
                self.loop_latency.add(now - sent)
            self.pacer.command(value)
            if node.gate.started:
                node.advance_ready()
        else:
            # Realtime: a command answers the newest sample published before it arrived
            # (exact while the loop latency is below one period; a lower bound beyond).
            if self.last_publish_ns is not None:
                self.loop_latency.add(now - self.last_publish_ns)
            self.received_rt += 1
            self.ticks.arrived()
            self.guard.command()
            self.applied = value

    def guarded(self) -> float:
        """Realtime: the latest command, or the bias (CommandTimeout, SoleCommander).

        The bias once commands stopped, or while a second node publishes them.
        """
        was = self.guard.timed_out
        out = self.guard.tick(self.applied)
        if self.guard.timed_out and not was:
            self.node.get_logger().error(
                f'{self.command_topic}: none for {self.guard.samples} samples: valve at bias '
                f'{self.node.idle:g} until commands return'
            )
        return self.sole.output(out)

    def stats(self, saturations: int) -> dict[str, object]:
        """The run statistics of the mount."""
        return {
            'commands_received': self.commands_received,
            'missing_commands': self.missing_commands,
            'late_commands': self.ticks.late,
            'non_finite_commands': self.non_finite_commands,
            'latency_ms': self.loop_latency.summary_ms(),
            'valve_saturations': saturations,
            'command_timeouts': self.guard.events,
            'bias_on_command_timeout': self.guard.bias_outputs,
        }


#: Seconds the plant waits, after its last sample, for the chain to answer the deactivation.
END_DEACTIVATE_TIMEOUT = 5.0
#: Realtime: the most executor events run before a tick to take the commands waiting (a
#: flood of commands cannot hold the loop off its clock).
DRAIN_EVENTS = 64


class PlantSimNode(NodeShell):
    """Simulated plant node; see the module docstring for topics and clock modes."""

    drives_executor = True

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('plant_sim', **kwargs)
        self.values = declare(self, SHARED_PARAMETERS + PLANT_PARAMETERS)
        v = self.values
        problem = table_parameter_problem(v['plant'], given_parameters(self))
        if problem is not None:
            raise ParameterError(problem)
        fs = v['sample_rate']
        period_ns = 1e9 / fs
        if abs(period_ns - round(period_ns)) > 1e-6:
            raise ParameterError(f'sample_rate {fs} Hz does not give a whole number of ns')
        self.period_ns = int(round(period_ns))
        self.table = v['plant'] == 'table'
        self.idle = v['valve_bias_voltage'] if v['actuator'] == 'valve' else 0.0
        p0 = absolute_static_pressure(v['static_pressure'], 'plant_sim')
        self.lockstep = v['clock_mode'] == 'lockstep'
        if not self.lockstep and int(v['command_latency']) != 1:
            self.get_logger().warning('realtime mode holds the latest command: latency is 1')
        self.n_total = int(round(v['duration'] * fs)) if v['duration'] > 0 else None
        self.gate = StartGate(v['start_delay'])
        if self.table:
            self.table_plant = build_table(v)
            self.actuators = self.table_plant.actuators
            self.description = self.table_plant.floor.description
            self.mounts = [
                _Mount(self, f'{ns}/', p0_i)
                for ns, p0_i in zip(
                    topics.MOUNT_NAMESPACES, self.table_plant.params.static_pressures, strict=True
                )
            ]
        else:
            self.plant = build_plant(v)
            self.actuators = [self.plant.actuator]
            self.description = self.plant.ground.description
            self.mounts = [_Mount(self, '', p0)]
        mount = self.mounts[0]
        self.sensors = mount.sensors  # the one isolator's (the first mount's with the table)
        self.pacer = mount.pacer
        self.ticks = mount.ticks
        self.loop_latency = mount.loop_latency
        self.p0 = mount.p0
        self.pub_clock = self.create_publisher(Clock, topics.CLOCK, 10) if self.lockstep else None
        self._recorder_ready = False
        self._recorder_ready_topic = self.resolve_topic_name(topics.RECORDER_READY)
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
        self.published = 0
        self.applied_min = self.applied_max = self.idle
        self._t0_ns = 0
        self._t_run = 0.0
        self.create_timer(1.0, self._publish_diagnostics)
        self.create_timer(ERROR_LATENCY, self._check_commanders)
        if self.lockstep:
            self.create_timer(0.02, self._lockstep_watchdog)
        self._start_timer = self.create_timer(0.05, self._try_start)

    @property
    def time(self) -> float:
        """Simulated time of the current sample [s]."""
        return self.table_plant.time if self.table else self.plant.time

    @property
    def commands_received(self) -> int:
        """Commands received (the fewest of any mount)."""
        return min(m.commands_received for m in self.mounts)

    @property
    def missing_commands(self) -> int:
        """Commands that never came in time (the most of any mount)."""
        return max(m.missing_commands for m in self.mounts)

    @property
    def late_commands(self) -> int:
        """Realtime: commands that came after their deadline (the most of any mount)."""
        return max(m.ticks.late for m in self.mounts)

    @property
    def non_finite_commands(self) -> int:
        """Non-finite commands received (replaced by the last good one), all mounts."""
        return sum(m.non_finite_commands for m in self.mounts)

    def _saturations(self) -> list[int]:
        return [a.saturations for a in self.actuators]

    # -- start-up -------------------------------------------------------------------------
    def _on_recorder_ready(self, msg: Bool) -> None:
        self._recorder_ready = bool(msg.data)

    def _graph_ready(self) -> bool:
        # Per mount: the estimator (or the modal controller) reads payload/accel; the
        # compensator publishes valve/command (and reads chamber/pressure, as the estimator
        # does); the recorder, when waited for, says when every recorded topic has a publisher.
        if self.values['wait_for_recorder'] and not self._recorder_ready:
            return False
        if self.chain is not None and not self.chain.poll():
            return False
        recorders = frozenset(
            (p.node_namespace, p.node_name)
            for p in self.get_publishers_info_by_topic(self._recorder_ready_topic)
        )
        return all(m.ready(recorders) for m in self.mounts)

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
        what = 'four-mount table, ' if self.table else ''
        self.get_logger().info(
            f'{self.values["clock_mode"]} run, {self.values["sample_rate"]:g} Hz, '
            f'{what}ground: {self.description}'
        )
        if self.lockstep:
            for m in self.mounts:
                m.pacer.restart_wait()
            self.advance_ready()

    # -- publishing -----------------------------------------------------------------------
    def _measure(self) -> Sequence[PlantSample]:
        return self.table_plant.measure() if self.table else (self.plant.measure(),)

    def _publish_sample(self) -> None:
        samples = self._measure()
        k = samples[0].index
        t_ns = k * self.period_ns
        if not self.lockstep:
            t_ns += self._t0_ns
        for mount, meas in zip(self.mounts, samples, strict=True):
            mount.publish(t_ns, meas)
        if self.pub_clock is not None and k % self.values['clock_period'] == 0:
            self.pub_clock.publish(Clock(clock=stamp_from_ns(t_ns)))
        self.published += 1

    def stats(self) -> dict[str, object]:
        """Run statistics (also written to ``stats_file`` at the end).

        With the table, ``mounts`` holds each mount's figures; the top-level ones are the
        worst mount's (fewest commands, most missing, highest percentiles).
        """
        wall = time.monotonic() - self._t_run if self.gate.started else 0.0
        saturations = self._saturations()
        out: dict[str, object] = {
            'clock_mode': self.values['clock_mode'],
            'plant': self.values['plant'],
            'samples_published': self.published,
            'commands_received': self.commands_received,
            'missing_commands': self.missing_commands,
            'late_commands': self.late_commands,
            'non_finite_commands': self.non_finite_commands,
            'wall_time_s': wall,
            'sim_time_s': self.time,
            'real_time_factor': self.time / wall if wall > 0 else None,
            'latency_ms': self.latency_stats(),
            'applied_command_min': self.applied_min,
            'applied_command_max': self.applied_max,
            'valve_saturations': saturations[0] if not self.table else sum(saturations),
            # valve inputs held at the bias while a second node commanded the valve
            'second_commander_events': sum(m.sole.events for m in self.mounts),
            'bias_on_second_commander': sum(m.sole.bias_outputs for m in self.mounts),
        }
        if self.table:
            out['mounts'] = {
                name: m.stats(sat)
                for name, m, sat in zip(MOUNT_NAMES, self.mounts, saturations, strict=True)
            }
        if not self.lockstep:
            out['command_timeouts'] = sum(m.guard.events for m in self.mounts)
            out['bias_on_command_timeout'] = sum(m.guard.bias_outputs for m in self.mounts)
            # monotonic ns of the last command, of the timeout, of the command that ended it
            # (None: none came), of the first 100 timeouts (the first mount's)
            out['command_timeout_history_ns'] = self.mounts[0].guard.history
        lateness = self.ticks.lateness
        if lateness.count:
            out['tick_lateness_ms'] = lateness.summary_ms()
            # ticks that began more than a period after their wall-clock time: the machine
            # (or the host of a VM) held the loop off; the samples then come in a burst
            out['late_ticks'] = lateness.count_above(self.period_ns)
            # how often it fell behind and how fast it caught up (the spare time per sample)
            out['tick_episodes'] = self.ticks.episode_summary()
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
                f'({self.time / wall:.2f}x real time), {self.commands_received} commands, '
                f'{self.missing_commands} missing, {self.late_commands} late, '
                f'latency {self.latency_stats()}'
            )
        self.done = True

    # -- commands -------------------------------------------------------------------------
    def _advance(self, applied: Sequence[float]) -> None:
        for a in applied:
            if a < self.applied_min:
                self.applied_min = a
            elif a > self.applied_max:
                self.applied_max = a
        if self.table:
            self.table_plant.advance(applied)
        else:
            self.plant.advance(applied[0])

    def advance_ready(self) -> None:
        """Lockstep: advance and publish as long as every mount's command is there."""
        while not self.done:
            if self.n_total is not None and self.published >= self.n_total:
                # the run is over once every mount's last sample is answered (or its command
                # timed out): only then may the chain be deactivated, or its last command
                # would be the bias instead of the answer
                if all(m.pacer.answered for m in self.mounts):
                    self._finish()
                return
            if self.published:
                commands = [m.pacer.next_command() for m in self.mounts]
                held = [c for c in commands if c is not None]
                if len(held) < len(commands):
                    return
                self._advance([m.sole.output(c) for m, c in zip(self.mounts, held, strict=True)])
            self._publish_sample()

    def _lockstep_watchdog(self) -> None:
        if not self.gate.started or self.done:
            return
        if self.n_total is not None and self.published >= self.n_total:
            for prefix, m in zip(topics.MOUNT_NAMESPACES, self.mounts, strict=False):
                if m.pacer.hold_last_if_late():
                    where = f' ({prefix})' if self.table else ''
                    self.get_logger().warning(
                        f'no valve command{where} for the last sample within '
                        f'{self.values["command_timeout"]} s: the run ends without it'
                    )
            self.advance_ready()
            return
        held = False
        for prefix, m in zip(topics.MOUNT_NAMESPACES, self.mounts, strict=False):
            if m.pacer.hold_if_late():
                held = True
                where = f' ({prefix})' if self.table else ''
                self.get_logger().warning(
                    f'no valve command{where} for sample {m.pacer.received - 1} within '
                    f'{self.values["command_timeout"]} s: holding {m.pacer.latest:.4f}',
                    throttle_duration_sec=5.0,
                )
        if held:
            self.advance_ready()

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
        mounts = self.mounts
        ticks = self.ticks
        for m in mounts:
            m.ticks.start()
        k = 0
        while running() and (self.n_total is None or k < self.n_total):
            # Let this process's DDS threads run: under SCHED_FIFO they have the loop's own
            # priority, and a loop catching up after a pause (never blocking) would otherwise
            # keep them, and the commands they deliver, off the CPU.
            os.sched_yield()
            self._take_commands(executor)  # every command already here, even when late
            run_pending()  # in-process: the answers to the last sample, before the next
            while True:
                remaining = ticks.remaining_ns(k)
                if remaining <= 0:
                    break
                executor.spin_once(timeout_sec=remaining / 1e9)
            for m in mounts:
                m.ticks.tick(k)
            if k > 0:
                self._advance([m.guarded() for m in mounts])
            self._publish_sample()
            k += 1
        # duration reached: collect the commands still in flight for the last samples, so
        # that only a command that never came counts as lost
        t_end = time.monotonic() + 0.2
        while running() and self.commands_received < self.published and time.monotonic() < t_end:
            executor.spin_once(timeout_sec=0.01)
        if running():
            self._finish()

    def _take_commands(self, executor: Any) -> None:
        """Realtime: run the executor until no more commands are waiting (bounded).

        ``spin_once`` runs one executor event. A loop behind its clock never waits for its
        deadline, so with one event per tick any extra event (a second answer to a sample, an
        event of another kind ahead of a command) left the commands behind it queued for good:
        the valve acted on commands a standing number of samples old (10, and 470 after a
        burst, in the realtime graph test, found by replaying the plant from the bag), while
        the loop latency still read 0.08 ms.
        """
        mounts = self.mounts
        taken = sum(m.received_rt for m in mounts)
        for _ in range(DRAIN_EVENTS):
            executor.spin_once(timeout_sec=0.0)
            now = sum(m.received_rt for m in mounts)
            if now == taken:
                return
            taken = now

    def close(self) -> None:
        """Before the process exits: let every subscriber acknowledge the last samples.

        Only after a normal end (``duration`` reached); after Ctrl-C/SIGTERM rclpy has
        already shut the context down (:func:`~pneutdc_common.ros.spin.run` absorbs the
        error of a signal that comes while waiting).
        """
        if not self.context.ok():
            return
        flush_reliable(self, [pub for m in self.mounts for pub in m.sensors.publishers])

    # -- diagnostics ----------------------------------------------------------------------
    def latency_stats(self) -> dict[str, float]:
        """Loop latency percentiles [ms], sample published to its command received.

        With the table: each figure is the worst mount's.
        """
        if len(self.mounts) == 1:
            return self.loop_latency.summary_ms()
        per = [m.loop_latency.summary_ms() for m in self.mounts]
        if not all(per):
            return {}
        return {key: max(p[key] for p in per) for key in per[0]}

    def _check_commanders(self) -> None:
        changed = [m.commanders.check() for m in self.mounts]
        if any(changed):
            self._publish_diagnostics()  # within ERROR_LATENCY of the change

    def commanders_changed(self) -> None:
        """A mount's command topic has a second publisher (seen on a command): report now."""
        self._publish_diagnostics()

    def _command_publishers(self) -> list[str]:
        """Fully qualified names of the nodes publishing any mount's valve command."""
        return publisher_names(self, [m.command_topic for m in self.mounts])

    def _publish_diagnostics(self) -> None:
        level = Diagnostics.OK
        message = 'running' if self.gate.started else 'waiting for the controller'
        if self.missing_commands or self.non_finite_commands:
            level = Diagnostics.WARN
            message = 'commands missing or non-finite'
        late_ticks = None
        if not self.lockstep and self.gate.started:
            behind = self.ticks.behind()
            late_ticks = self.ticks.lateness.count_above(self.period_ns)
            if behind is not None:  # beside a WARN of its own, not instead of it
                message = behind if level == Diagnostics.OK else f'{message}; {behind}'
                level = Diagnostics.WARN
        timed_out = [m.command_topic for m in self.mounts if m.guard.timed_out]
        if not self.lockstep and timed_out:
            level = Diagnostics.ERROR
            message = f'no valve/command ({", ".join(timed_out)}): valve at bias (command timeout)'
        crowded = [m.sole.message(m.command_topic) for m in self.mounts if m.sole.blocked]
        if crowded:
            level = Diagnostics.ERROR
            message = '; '.join(str(c) for c in crowded)
        saturations = self._saturations()
        values = {
            'clock_mode': self.values['clock_mode'],
            'plant': self.values['plant'],
            'samples_published': self.published,
            'commands_received': self.commands_received,
            'missing_commands': self.missing_commands,
            'late_commands': self.late_commands,
            'non_finite_commands': self.non_finite_commands,
            'valve_saturations': sum(saturations),
            'command_timeouts': sum(m.guard.events for m in self.mounts),
            'bias_on_command_timeout': sum(m.guard.bias_outputs for m in self.mounts),
            'second_commander_events': sum(m.sole.events for m in self.mounts),
            'bias_on_second_commander': sum(m.sole.bias_outputs for m in self.mounts),
            'sim_time_s': self.time,
            # who commands the valve: one node, the compensator (a second is a forger)
            'command_publishers': ','.join(self._command_publishers()),
            **self.latency_stats(),
        }
        if late_ticks is not None:
            values['late_ticks'] = late_ticks
            values.update(self.ticks.episode_summary())
        if self.table:
            for name, m, sat in zip(MOUNT_NAMES, self.mounts, saturations, strict=True):
                values[f'{name} commands_received'] = m.commands_received
                values[f'{name} missing_commands'] = m.missing_commands
                values[f'{name} valve_saturations'] = sat
                values[f'{name} p99_ms'] = m.loop_latency.summary_ms().get('p99_ms')
        self.diagnostics.publish([(level, 'plant', message, values)])


def main(args: list[str] | None = None) -> int:
    """Console script ``plant_sim``."""
    return run([PlantSimNode], args)


if __name__ == '__main__':  # pragma: no cover
    raise SystemExit(main())
