"""The live view: the ``transmissibility`` node with ``mode:=stream`` on a running graph.

While the graph runs (and the recorder records), the node subscribes to the base and payload
accelerations (sensor_msgs/Imu ``linear_acceleration.z``) and to the latched ``tdc/active``,
pairs the samples by header stamp, and averages the H1 segments (Eq. 11) as they complete
(:class:`~pneutdc_analysis.pooled.RunningTransmissibility`: the same segments, and to
rounding the same numbers, as the offline analysis of the same samples). Every
``publish_period`` seconds of table time (sample stamps) it publishes

* on ``/diagnostics`` a status ``<node>: live transmissibility`` with the running band rms
  (``rms_1.6-10Hz``, ``rms_1.6-100Hz``), the minimum coherence per band, the count of
  bins below ``coherence_threshold`` in 1.6-100 Hz, the averages, the TDC state, and the
  first and last stamp averaged (``first_stamp_s``, ``last_stamp_s``);
* on ``transmissibility/curves`` a std_msgs/Float64MultiArray of four rows over 0.5-100 Hz:
  frequency [Hz], |T|, phase [deg] and coherence (``layout.dim[0]`` labels the rows,
  ``dim[1]`` the bins).

When TDC is switched (``tdc/active``) the average starts again, ``ramp_time`` + ``settle``
seconds after the switch, so the operator sees the isolation of the new state alone. The
core (:class:`LiveTransmissibility`) is ROS-free; :class:`LiveView` is the node's shell.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
import math
from typing import Any

import numpy as np

from pneutdc_analysis import spectral
from pneutdc_analysis.plots import COHERENCE_THRESHOLD
from pneutdc_analysis.pooled import RunningTransmissibility
from pneutdc_analysis.report import BANDS
from pneutdc_common.errors import ConfigurationError, RecordError

__all__ = ['CURVE_ROWS', 'LiveStatus', 'LiveTransmissibility', 'LiveView']

#: Row labels of the ``transmissibility/curves`` array (``layout.dim[0].label``).
CURVE_ROWS = ('frequency_Hz', 'T_mag', 'T_phase_deg', 'coherence')
#: Frequency range of the published curves [Hz].
CURVE_BAND = (0.5, 100.0)


@dataclass(frozen=True)
class LiveStatus:
    """One publication of the live view.

    Attributes
    ----------
    values : dict
        The diagnostics values (numbers and text).
    curves : numpy.ndarray or None
        Shape (4, n): :data:`CURVE_ROWS` over :data:`CURVE_BAND` (None before the first
        complete segment).
    """

    values: dict[str, Any]
    curves: np.ndarray | None


class LiveTransmissibility:
    """Running transmissibility of paired base/payload samples, restarted at TDC switches.

    Parameters
    ----------
    sample_rate : float
        [Hz].
    resolution : float
        [Hz].
    publish_period : float
        Seconds of table time between publications.
    restart_after : float
        Seconds after a TDC switch before averaging again (ramp + settle).
    coherence_threshold : float
        Bins below it are counted in ``low_coherence_bins``.
    """

    def __init__(
        self,
        sample_rate: float,
        resolution: float = 0.2,
        publish_period: float = 5.0,
        restart_after: float = 2.1,
        coherence_threshold: float = COHERENCE_THRESHOLD,
    ) -> None:
        self.run = RunningTransmissibility(sample_rate, resolution)
        self.period_ns = int(round(1e9 / sample_rate))
        self.publish_ns = int(round(publish_period * 1e9))
        self.restart_ns = int(round(restart_after * 1e9))
        self.threshold = float(coherence_threshold)
        self.tdc: bool | None = None
        self._base: dict[int, float] = {}
        self._payload: dict[int, float] = {}
        self._last = -(1 << 62)  # last stamp fed
        self._newest = -(1 << 62)  # newest stamp received
        self._wait_until = -(1 << 62)
        self._first: int | None = None
        self._next: int | None = None
        self.switches = 0
        #: Samples without a partner inside the average being reported, and in all.
        self.dropped = self.dropped_total = 0

    #: Newest seconds of each stream held back from pairing (see :meth:`step`).
    HOLD = 0.1

    def add_base(self, stamp_ns: int, value: float) -> None:
        """A base sample (stamp [ns], acceleration [m/s^2])."""
        self._base[stamp_ns] = value
        self._newest = max(self._newest, stamp_ns)

    def add_payload(self, stamp_ns: int, value: float) -> None:
        """A payload sample."""
        self._payload[stamp_ns] = value
        self._newest = max(self._newest, stamp_ns)

    def set_tdc(self, active: bool) -> None:
        """TDC switched (or its first state): the average restarts after the settle time."""
        if self.tdc is not None and active != self.tdc:
            self.switches += 1
            self._wait_until = self._newest + self.restart_ns
            self.run.restart()
            self._first = self._next = None
            self.dropped = 0
        self.tdc = bool(active)

    def step(self) -> list[LiveStatus]:
        """Feed the pairs complete so far (in stamp order); return the publications due.

        The newest :attr:`HOLD` seconds of each stream wait (a sample of one topic may
        arrive a little after the other's); a sample older than what was fed that still has
        no partner is counted in ``dropped_samples_total`` and, when it falls inside the
        average being reported (after its first sample), in ``dropped_samples``: a sample of
        one topic that arrives before the other topic's subscription has matched is not a
        hole in the average.
        """
        out: list[LiveStatus] = []
        if not self._base or not self._payload:
            return out
        horizon = min(max(self._base), max(self._payload)) - int(self.HOLD * 1e9)
        common = sorted(k for k in self._base.keys() & self._payload.keys() if k <= horizon)
        stale = [k for d in (self._base, self._payload) for k in d if k <= horizon]
        ready = set(common)
        first = self._first  # of the average being reported (this step may start it)
        if first is None:
            first = next((k for k in common if k > self._last and k >= self._wait_until), None)
        for k in stale:
            if k not in ready:
                self._base.pop(k, None)
                self._payload.pop(k, None)
                self.dropped_total += 1
                self.dropped += first is not None and k > first
        if not common:
            return out
        stamps = np.asarray(common, dtype=np.int64)
        base = np.array([self._base.pop(k) for k in common])
        payload = np.array([self._payload.pop(k) for k in common])
        keep = (stamps > self._last) & (stamps >= self._wait_until)
        stamps, base, payload = stamps[keep], base[keep], payload[keep]
        if stamps.size == 0:
            return out
        if self._first is None:
            self._first = int(stamps[0])
            self._next = self._first + self.publish_ns
        while stamps.size:
            assert self._next is not None
            cut = int(np.searchsorted(stamps, self._next, side='left'))
            start = 0
            while start < cut:  # pieces without gaps: no segment across a gap
                if self._last > -(1 << 61) and stamps[start] - self._last > 1.5 * self.period_ns:
                    self.run.cut()
                gap = np.flatnonzero(np.diff(stamps[start:cut]) > 1.5 * self.period_ns)
                stop = start + int(gap[0]) + 1 if gap.size else cut
                self.run.add(base[start:stop], payload[start:stop])
                self._last = int(stamps[stop - 1])
                start = stop
            if cut == stamps.size:
                break
            out.append(self.status())
            self._next += self.publish_ns
            stamps, base, payload = stamps[cut:], base[cut:], payload[cut:]
        return out

    def status(self) -> LiveStatus:
        """The values and curves of the average so far."""
        values: dict[str, Any] = {
            'tdc': {None: 'unknown', True: 'on', False: 'off'}[self.tdc],
            'averages': self.run.averages,
            'samples': self.run.samples,
            'first_stamp_s': (self._first or 0) * 1e-9,
            'last_stamp_s': self._last * 1e-9,
            'switches': self.switches,
            'dropped_samples': self.dropped,
            'dropped_samples_total': self.dropped_total,
        }
        try:
            frf = self.run.result()
        except RecordError:
            for key in BANDS:
                values[f'rms_{key}'] = math.nan
                values[f'min_coherence_{key}'] = math.nan
            values['low_coherence_bins'] = 0
            return LiveStatus(values, None)
        for key, (lo, hi) in BANDS.items():
            values[f'rms_{key}'] = spectral.band_rms(frf, lo, hi)
            values[f'min_coherence_{key}'] = spectral.min_coherence(frf, lo, hi)
        band = frf.band(*BANDS['1.6-100Hz'])
        values['low_coherence_bins'] = int(np.count_nonzero(frf.coherence[band] < self.threshold))
        show = frf.band(*CURVE_BAND)
        curves = np.vstack(
            [
                frf.frequency[show],
                frf.magnitude[show],
                np.degrees(np.angle(frf.response[show])),
                frf.coherence[show],
            ]
        )
        return LiveStatus(values, curves)


class LiveView:
    """The streaming mode of the ``transmissibility`` node (the shell of the core above).

    Parameters
    ----------
    node : rclpy.node.Node
        The node (its parameters are already declared).
    values : mapping
        The declared parameter values (``TRANSMISSIBILITY_PARAMETERS``).
    """

    def __init__(self, node: Any, values: Mapping[str, Any]) -> None:
        from sensor_msgs.msg import Imu
        from std_msgs.msg import Bool, Float64MultiArray

        from pneutdc_common import topics
        from pneutdc_common.cdr import decode_imu_z
        from pneutdc_common.ros.diagnostics import Diagnostics
        from pneutdc_common.ros.qos import CONTROL_QOS, LATCHED_QOS

        for key in ('base_field', 'payload_field'):
            if values[key] not in ('linear_acceleration.z', 'imu.z'):
                raise ConfigurationError(
                    f'transmissibility: the live view reads sensor_msgs/Imu '
                    f'linear_acceleration.z; {key} {values[key]!r} is for bags'
                )
        if values['base_topic'] == values['payload_topic']:
            raise ConfigurationError(
                f'transmissibility: base and payload are the same topic '
                f'({values["base_topic"]}): T would be 1'
            )
        ramp = 0.1
        rate = 1000.0
        try:
            from pneutdc_analysis.graphvalues import graph_values

            graph = graph_values()
            ramp = float(graph['tdc_controller']['ramp_time'])
            rate = float(graph['plant_sim']['sample_rate'])
        except Exception:  # pragma: no cover (the defaults stand)
            pass
        self.core = LiveTransmissibility(
            rate,
            values['resolution'],
            values['publish_period'],
            ramp + values['settle'],
            values['coherence_threshold'],
        )
        self.node = node
        self._decode = decode_imu_z
        self._bad = 0

        def on(add: Any) -> Any:
            def callback(raw: bytes) -> None:
                try:
                    stamp, z = self._decode(raw)
                except Exception:
                    self._bad += 1
                    return
                add(stamp, z)

            return callback

        node.create_subscription(
            Imu, values['base_topic'], on(self.core.add_base), CONTROL_QOS, raw=True
        )
        node.create_subscription(
            Imu, values['payload_topic'], on(self.core.add_payload), CONTROL_QOS, raw=True
        )
        node.create_subscription(
            Bool, topics.TDC_ACTIVE, lambda m: self.core.set_tdc(bool(m.data)), LATCHED_QOS
        )
        self._curves = node.create_publisher(Float64MultiArray, topics.TRANSMISSIBILITY_CURVES, 10)
        self._array = Float64MultiArray
        self._diagnostics = Diagnostics(node)
        node.create_timer(0.2, self._tick)
        node.get_logger().info(
            f'live view of {values["base_topic"]} -> {values["payload_topic"]}: every '
            f'{values["publish_period"]:g} s of table time on /diagnostics and '
            f'{topics.TRANSMISSIBILITY_CURVES}'
        )

    def _tick(self) -> None:
        from std_msgs.msg import MultiArrayDimension

        from pneutdc_common.ros.diagnostics import Diagnostics

        for st in self.core.step():
            v = dict(st.values)
            v['bad_messages'] = self._bad
            level = Diagnostics.OK if st.curves is not None else Diagnostics.WARN
            text = (
                f'TDC {v["tdc"]}: rms 1.6-10 Hz {v["rms_1.6-10Hz"]:.4g} over '
                f'{v["averages"]} averages'
            )
            self._diagnostics.publish([(level, 'live transmissibility', text, v)])
            if st.curves is not None:
                msg = self._array()
                rows, n = st.curves.shape
                msg.layout.dim = [
                    MultiArrayDimension(label=','.join(CURVE_ROWS), size=rows, stride=rows * n),
                    MultiArrayDimension(label='bin', size=n, stride=n),
                ]
                msg.data = st.curves.ravel().tolist()
                self._curves.publish(msg)
