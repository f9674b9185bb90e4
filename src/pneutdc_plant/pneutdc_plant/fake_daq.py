"""``fake_daq``: the simulated plant behind a DAQ interface, to run the rig path without a rig.

Run with ``python -m pneutdc_plant.fake_daq --ros-args ...``. It runs the same
:class:`~pneutdc_plant.plant.PlantSimulator` as ``plant_sim`` (built by
:func:`~pneutdc_plant.config.build_plant` from the plant parameters) and talks to the
``sensor_bridge`` the way a DAQ driver does:

* per sample, one scan on ``daq/analog_in`` (std_msgs/Float64MultiArray): the three sensor
  readings converted to volts with the bridge's calibrations (the same
  :data:`~pneutdc_plant.bridge.BRIDGE_PARAMETERS`, so the bridge's output equals what
  ``plant_sim`` publishes, to float rounding), laid out by the bridge's channel map, plus the
  sample counter on ``counter_channel`` (``counter_start`` + sample index);
* the valve voltage from ``daq/analog_out`` (std_msgs/Float64 [V]) is held over the
  following sample intervals.

Clock modes (``clock_mode``, as ``plant_sim``):

* **lockstep**: the plant advances one sample per reply on ``daq/analog_out``; with
  ``command_latency`` = L, L + 1 scans are in flight (the latest reply is applied), as in
  ``plant_sim``. A reply missing for ``command_timeout`` is counted and the last value held.
* **realtime**: scans at the sample rate on the wall clock; the latest reply is held.

Fault injection for tests (sample index k > 0, k a multiple of the period; the first listed
wins when two coincide): ``fault_skip_every`` loses the scan (the plant advances, nothing is
published, the counter skips the value), ``fault_nan_every`` puts NaN on the pressure channel,
``fault_out_of_range_every`` puts twice the full scale on the base accelerometer channel.
With ``reference_topic`` set, the SI readings of every sample are published there for
checking (:data:`REFERENCE_FIELDS`).

The run starts (``start_delay`` at the latest) once the bridge is matched with the DAQ topics,
a controller reads ``payload/accel`` and writes ``valve/command``, and, with a reference
topic, someone subscribes to it.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension

from pneutdc_common import topics
from pneutdc_common.errors import ParameterError
from pneutdc_common.paramspec import ParamSpec
from pneutdc_common.ros.diagnostics import Diagnostics
from pneutdc_common.ros.parameters import declare
from pneutdc_common.ros.qos import CONTROL_QOS
from pneutdc_common.ros.spin import NodeShell, run
from pneutdc_common.shared import SHARED_PARAMETERS
from pneutdc_plant.bridge import BRIDGE_PARAMETERS, bridge_config
from pneutdc_plant.config import PLANT_PARAMETERS, build_plant
from pneutdc_plant.pacing import LockstepPacer, RealtimeTicks, StartGate
from pneutdc_plant.plant import PlantSample

__all__ = [
    'FAKE_DAQ_PARAMETERS',
    'FAULT_LOST',
    'FAULT_NAN',
    'FAULT_NONE',
    'FAULT_OUT_OF_RANGE',
    'REFERENCE_FIELDS',
    'FakeDaqNode',
    'fake_daq_parameters',
    'fault_at',
    'main',
]

#: Fault codes (last field of a reference message).
FAULT_NONE, FAULT_OUT_OF_RANGE, FAULT_NAN, FAULT_LOST = 0, 1, 2, 3
#: Fields of a reference message (Float64MultiArray), SI units, dynamic chamber pressure.
REFERENCE_FIELDS = ('counter', 'payload_accel', 'base_accel', 'chamber_pressure', 'fault')

S = ParamSpec

#: Parameters of the fake DAQ on top of the plant's and the bridge's.
FAKE_DAQ_PARAMETERS: tuple[ParamSpec, ...] = (
    S(
        'fault_out_of_range_every',
        0,
        'put 2x full scale on the base accelerometer channel every N-th scan (0: never)',
        'scans',
        0.0,
        1e9,
        read_only=True,
    ),
    S(
        'fault_nan_every',
        0,
        'put NaN on the pressure channel every M-th scan (0: never)',
        'scans',
        0.0,
        1e9,
        read_only=True,
    ),
    S(
        'fault_skip_every',
        0,
        'lose every K-th scan: not published, the counter skips its value (0: never)',
        'scans',
        0.0,
        1e9,
        read_only=True,
    ),
    S('counter_start', 0, 'counter value of the first scan', '', 0.0, 2.0**52, read_only=True),
    S(
        'reference_topic',
        '',
        'if set, publish each sample in SI here for checking '
        '(Float64MultiArray: counter, payload_accel, base_accel, chamber_pressure, fault)',
        read_only=True,
    ),
)


def fake_daq_parameters() -> tuple[ParamSpec, ...]:
    """Every parameter of the node: shared, plant, bridge (those not in the plant), faults.

    Names the plant and the bridge share (valve range, frame ids, sensor noise, duration)
    are declared once, with the plant's declaration.
    """
    plant = SHARED_PARAMETERS + PLANT_PARAMETERS
    names = {s.name for s in plant}
    return plant + tuple(s for s in BRIDGE_PARAMETERS if s.name not in names) + FAKE_DAQ_PARAMETERS


def fault_at(k: int, skip_every: int, nan_every: int, out_of_range_every: int) -> int:
    """Fault code of sample ``k`` (see the module docstring for the precedence).

    Examples
    --------
    >>> [fault_at(k, 0, 2, 3) for k in range(7)]
    [0, 0, 2, 1, 2, 0, 2]
    """
    if k <= 0:
        return FAULT_NONE
    if skip_every and k % skip_every == 0:
        return FAULT_LOST
    if nan_every and k % nan_every == 0:
        return FAULT_NAN
    if out_of_range_every and k % out_of_range_every == 0:
        return FAULT_OUT_OF_RANGE
    return FAULT_NONE


class FakeDaqNode(NodeShell):
    """Fake DAQ node; see the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('fake_daq', **kwargs)
        self.values = declare(self, fake_daq_parameters())
        v = self.values
        fs = v['sample_rate']
        self.period_ns = int(round(1e9 / fs))
        self.config = bridge_config(v)
        self.plant = build_plant(v)
        if v['actuator'] != 'valve':
            raise ParameterError(
                f"parameter 'actuator' must be valve for the fake DAQ (the DAQ output is a "
                f'valve voltage), got {v["actuator"]!r}'
            )
        self.idle = v['valve_bias_voltage']
        self.lockstep = v['clock_mode'] == 'lockstep'
        self.n_total = int(round(v['duration'] * fs)) if v['duration'] > 0 else None
        self._faults = (v['fault_skip_every'], v['fault_nan_every'], v['fault_out_of_range_every'])
        ch = self.config.channels
        self._width = ch.width
        self._layout = [MultiArrayDimension(label='channel', size=ch.width, stride=ch.width)]
        self.pub_scan = self.create_publisher(Float64MultiArray, v['daq_input_topic'], CONTROL_QOS)
        self.pub_ref = None
        if v['reference_topic']:
            self.pub_ref = self.create_publisher(
                Float64MultiArray, v['reference_topic'], CONTROL_QOS
            )
        self._sub = self.create_subscription(
            Float64, v['daq_output_topic'], self._on_reply, CONTROL_QOS
        )
        self._output_topic = self._sub.topic_name
        self.diagnostics = Diagnostics(self, hardware_id='pneutdc-fake-daq')
        self.gate = StartGate(v['start_delay'])
        self.pacer = LockstepPacer(int(v['command_latency']), self.idle, v['command_timeout'])
        self.ticks = RealtimeTicks(self.period_ns)
        self.samples = 0  # samples produced (published or lost)
        self.non_finite_replies = 0
        self.faults = {FAULT_OUT_OF_RANGE: 0, FAULT_NAN: 0, FAULT_LOST: 0}
        self._latest = self.idle  # the valve voltage held now
        self._finishing = False
        self._lock = threading.Lock()
        self._t_run = 0.0
        self.create_timer(1.0, self._publish_diagnostics)
        self.create_timer(0.05, self._try_start)
        if self.lockstep:
            self.create_timer(0.02, self._watchdog)
        else:
            self._thread = threading.Thread(target=self._realtime_loop, daemon=True)

    @property
    def published(self) -> int:
        """Scans published (lost ones are not)."""
        return self.pacer.sent

    @property
    def replies(self) -> int:
        """Replies on the DAQ output (in lockstep, a held missing one counts)."""
        return self.pacer.received

    @property
    def missing_replies(self) -> int:
        """Replies that did not come in time (held: lockstep; missed deadlines: realtime)."""
        return self.pacer.missing if self.lockstep else self.ticks.missing

    # -- start-up -------------------------------------------------------------------------
    def _graph_ready(self) -> bool:
        # The bridge is matched with our endpoints (reads the scans, writes the DAQ output),
        # a controller is behind it (reads payload/accel, writes valve/command), and someone
        # listens to the reference topic if there is one.
        return (
            self.pub_scan.get_subscription_count() > 0
            and self._sub.get_publisher_count() > 0
            and self.count_subscribers(topics.PAYLOAD_ACCEL) > 0
            and self.count_publishers(topics.VALVE_COMMAND) > 0
            and (self.pub_ref is None or self.pub_ref.get_subscription_count() > 0)
        )

    def _try_start(self) -> None:
        outcome = self.gate.poll(self._graph_ready())
        if outcome is None:
            return
        if outcome == 'timeout':
            self.get_logger().warning(
                f'no bridge and controller after {self.gate.waited:.1f} s: starting anyway'
            )
        else:
            time.sleep(0.5)  # let the remaining endpoint matching settle
        self._t_run = time.monotonic()
        self.get_logger().info(
            f'{self.values["clock_mode"]} run, {self.values["sample_rate"]:g} Hz, '
            f'ground: {self.plant.ground.description}'
        )
        if self.lockstep:
            with self._lock:
                self.pacer.restart_wait()
                self._produce()
                self._advance_ready()
        else:
            self._thread.start()

    # -- one sample -----------------------------------------------------------------------
    def _produce(self) -> None:
        """Publish (or lose) the scan of the current plant sample."""
        meas: PlantSample = self.plant.measure()
        k = meas.index
        fault = fault_at(k, *self._faults)
        counter = self.values['counter_start'] + k
        if self.pub_ref is not None:
            ref = Float64MultiArray()
            ref.data = [
                float(counter),
                meas.payload_accel,
                meas.base_accel,
                meas.chamber_pressure,
                float(fault),
            ]
            self.pub_ref.publish(ref)
        self.samples += 1
        if fault != FAULT_NONE:
            self.faults[fault] += 1
        if fault != FAULT_LOST:
            cfg = self.config
            ch = cfg.channels
            scan = [0.0] * self._width
            scan[ch.payload_accel] = cfg.payload_accel.to_volts(meas.payload_accel)
            scan[ch.base_accel] = cfg.base_accel.to_volts(meas.base_accel)
            scan[ch.pressure] = cfg.pressure.to_volts(meas.chamber_pressure)
            if ch.has_counter:
                scan[ch.counter] = float(counter)
            if fault == FAULT_NAN:
                scan[ch.pressure] = math.nan
            elif fault == FAULT_OUT_OF_RANGE:
                scan[ch.base_accel] = 2.0 * cfg.base_accel.full_scale
            msg = Float64MultiArray(data=scan)
            msg.layout.dim = self._layout
            self.pub_scan.publish(msg)
            self.pacer.published()
        if self.n_total is not None and self.samples >= self.n_total:
            self._finishing = True

    def _finish(self) -> None:
        if not self.done:
            wall = time.monotonic() - self._t_run
            self.get_logger().info(
                f'finished: {self.samples} samples ({self.published} scans published) in '
                f'{wall:.2f} s wall, {self.replies} replies, {self.missing_replies} missing'
            )
        self.done = True

    # -- lockstep -------------------------------------------------------------------------
    def _on_reply(self, msg: Float64) -> None:
        with self._lock:
            value = msg.data
            if not math.isfinite(value):  # the bridge never sends one; hold the last value
                self.non_finite_replies += 1
                value = self._latest
            self._latest = value
            if not self.lockstep:
                self.ticks.arrived()
                return
            self.pacer.command(value)
            if self.gate.started:
                self._advance_ready()

    def _advance_ready(self) -> None:
        """Advance while the replies in hand allow it (caller holds the lock)."""
        while not self.done:
            if self._finishing:
                if self.pacer.received >= self.pacer.sent:
                    self._finish()
                return
            command = self.pacer.next_command()
            if command is None:
                return
            self.plant.advance(command)
            self._produce()

    def _watchdog(self) -> None:
        with self._lock:
            if not self.gate.started or self.done:
                return
            if self._finishing:
                if self.pacer.stalled():  # e.g. a bridge with a duration stops first
                    self.get_logger().info(
                        f'no reply to the last {self.pacer.sent - self.pacer.received} '
                        'scan(s): done'
                    )
                    self._finish()
                return
            if self.pacer.hold_if_late():
                self.get_logger().warning(
                    f'no reply on {self._output_topic} within '
                    f'{self.values["command_timeout"]} s: holding {self.pacer.latest:.4f} V',
                    throttle_duration_sec=5.0,
                )
                self._advance_ready()

    # -- realtime -------------------------------------------------------------------------
    def _realtime_loop(self) -> None:
        ticks = self.ticks
        ticks.start()
        k = 0
        while not self.done:
            delay = ticks.remaining_ns(k)
            if delay > 0:
                time.sleep(delay / 1e9)
            with self._lock:
                ticks.tick(k)
                if k > 0:
                    self.plant.advance(self._latest)
                self._produce()
                if self._finishing:
                    self._finish()
            k += 1

    # -- diagnostics ----------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        values: dict[str, Any] = {
            'clock_mode': self.values['clock_mode'],
            'samples': self.samples,
            'scans_published': self.published,
            'replies': self.replies,
            'missing_replies': self.missing_replies,
            'non_finite_replies': self.non_finite_replies,
            'faults_out_of_range': self.faults[FAULT_OUT_OF_RANGE],
            'faults_nan': self.faults[FAULT_NAN],
            'faults_lost': self.faults[FAULT_LOST],
            'valve_voltage': self._latest,
            'sim_time_s': self.plant.time,
        }
        level = Diagnostics.WARN if self.missing_replies else Diagnostics.OK
        message = 'running' if self.gate.started else 'waiting for the bridge and a controller'
        if not self.lockstep and self.gate.started:
            with self._lock:  # the scan loop's thread counts the ticks
                behind = self.ticks.behind()
                values.update(self.ticks.episode_summary())
            if behind is not None:
                message = behind if level == Diagnostics.OK else f'{message}; {behind}'
                level = Diagnostics.WARN
        self.diagnostics.publish([(level, 'fake_daq', message, values)])


def main(args: list[str] | None = None) -> int:
    """Entry point of ``python -m pneutdc_plant.fake_daq``."""
    return run([FakeDaqNode], args)


if __name__ == '__main__':  # pragma: no cover
    raise SystemExit(main())
