"""The rig's sensor bridge without ROS: DAQ volts -> SI samples, valve command -> DAQ volts.

On the real table (paper Section 3) a DAQ samples the payload accelerometer, the base
accelerometer and the dynamic pressure sensor at 1 kHz and drives the valve with an analog
output. The ``sensor_bridge`` node (:mod:`pneutdc_plant.sensor_bridge_node`) receives one DAQ
*scan* per sample (every channel, in volts) and publishes the same topics as ``plant_sim``;
this module is everything that node computes, so it can be tested without a DDS graph.

Per scan, :meth:`SensorBridge.convert`:

1. picks the channels named by a :class:`ChannelMap` (``-1`` for the optional sample-counter
   channel means the DAQ has none);
2. checks the DAQ sample counter: a repeated or backwards counter is **rejected**; a counter
   that skips values is accepted and the skip is counted as a *gap* (lost scans);
3. rejects the whole scan when any sensor reads NaN/inf or beyond its full scale
   (the sensor electronics saturate there, so the value is not a measurement);
4. converts volts to SI with each sensor's :class:`~pneutdc_plant.sensors.Calibration`
   (``value = sign * volts / sensitivity + offset``).

A rejected scan is never forwarded; every rejection is counted by reason in
:class:`BridgeCounters`. :meth:`SensorBridge.valve_output` clamps the valve command to the
valve's input range (0-5 V, paper Section 3.2) and replaces NaN/inf by the bias voltage.

:data:`BRIDGE_PARAMETERS` declares the node's parameters (used by the node and the YAML
generator); :func:`bridge_config` builds the frozen :class:`BridgeConfig` from their values.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
import math
from typing import Any, NamedTuple

from pneutdc_common import topics
from pneutdc_common.calibration import (
    ACCELEROMETER_SENSITIVITY,
    PRESSURE_SENSITIVITY,
    Calibration,
    accelerometer_calibration,
    pressure_calibration,
)
from pneutdc_common.errors import ParameterError
from pneutdc_common.paramspec import ParamSpec
from pneutdc_common.shared import FRAME_ID_PARAMETERS
from pneutdc_common.validation import as_finite, as_positive
from pneutdc_plant.actuator import ValveParameters

__all__ = [
    'BRIDGE_PARAMETERS',
    'REJECTION_REASONS',
    'SENSORS',
    'BridgeConfig',
    'BridgeCounters',
    'BridgeSample',
    'ChannelMap',
    'Rejection',
    'SensorBridge',
    'bridge_config',
]

#: The three sensors of the rig, in the order they are checked.
SENSORS = ('payload_accel', 'base_accel', 'pressure')

#: Why a scan can be rejected (keys of :attr:`BridgeCounters.rejected`).
REJECTION_REASONS = (
    'short_scan',  # fewer channels than the channel map needs
    'counter_invalid',  # counter NaN, negative or not a whole number
    'counter_duplicate',  # same counter as the previous scan
    'counter_backwards',  # counter below the previous scan's
    'non_finite',  # a sensor channel is NaN or infinite
    'out_of_range',  # a sensor channel beyond its full scale
)

_VALVE = ValveParameters()
_UNITS = {'payload_accel': 'm/s^2', 'base_accel': 'm/s^2', 'pressure': 'Pa'}

S = ParamSpec


def _sensor_specs(
    prefix: str, what: str, sensitivity: float, unit: str, noise: float
) -> tuple[ParamSpec, ...]:
    return (
        S(
            f'{prefix}_sensitivity',
            sensitivity,
            f'{what}: volts per SI unit',
            f'V/({unit})' if any(ch in unit for ch in '/^ ') else f'V/{unit}',
            1e-12,
            1e12,
            read_only=True,
        ),
        S(
            f'{prefix}_cal_offset',
            0.0,
            f'{what}: SI value that reads 0 V (subtracted after scaling back)',
            unit,
            -1e9,
            1e9,
        ),
        S(
            f'{prefix}_sign',
            1,
            f'{what}: +1, or -1 for a sensor mounted upside down',
            '',
            -1.0,
            1.0,
            read_only=True,
        ),
        S(
            f'{prefix}_full_scale',
            5.0,
            f'{what}: output range of the sensor electronics, +/- volts; beyond it the '
            'scan is rejected',
            'V',
            1e-6,
            1e3,
            read_only=True,
        ),
        S(
            f'{prefix}_noise',
            noise,
            f'{what}: white noise rms per sample, published as the message variance (noise^2)',
            unit,
            0.0,
            1e6,
            read_only=True,
        ),
    )


#: Parameters of the ``sensor_bridge`` node (it also reads SHARED_PARAMETERS). Names shared
#: with ``plant_sim`` (valve range, frame ids, noise, duration) mean the same thing there.
BRIDGE_PARAMETERS: tuple[ParamSpec, ...] = (
    S(
        'daq_input_topic',
        topics.DAQ_ANALOG_IN,
        'DAQ scans in (Float64MultiArray, V)',
        read_only=True,
    ),
    S(
        'daq_output_topic',
        topics.DAQ_ANALOG_OUT,
        'valve voltage out to the DAQ (Float64, V)',
        read_only=True,
    ),
    S(
        'payload_accel_channel',
        0,
        'scan index of the payload accelerometer',
        '',
        0.0,
        1023.0,
        read_only=True,
    ),
    S(
        'base_accel_channel',
        1,
        'scan index of the base accelerometer',
        '',
        0.0,
        1023.0,
        read_only=True,
    ),
    S(
        'pressure_channel',
        2,
        'scan index of the dynamic chamber pressure sensor',
        '',
        0.0,
        1023.0,
        read_only=True,
    ),
    S(
        'counter_channel',
        3,
        'scan index of the DAQ sample counter (-1: none; scans are counted instead)',
        '',
        -1.0,
        1023.0,
        read_only=True,
    ),
    *_sensor_specs(
        'payload_accel', 'payload accelerometer', ACCELEROMETER_SENSITIVITY, 'm/s^2', 5e-6
    ),
    *_sensor_specs('base_accel', 'base accelerometer', ACCELEROMETER_SENSITIVITY, 'm/s^2', 5e-6),
    *_sensor_specs('pressure', 'dynamic pressure sensor', PRESSURE_SENSITIVITY, 'Pa', 0.05),
    S(
        'valve_min_voltage',
        _VALVE.min_voltage,
        'lower end of the valve input range (commands below are clamped)',
        'V',
        -10.0,
        10.0,
    ),
    S(
        'valve_max_voltage',
        _VALVE.max_voltage,
        'upper end of the valve input range (commands above are clamped)',
        'V',
        -10.0,
        10.0,
    ),
    S(
        'valve_bias_voltage',
        _VALVE.bias_voltage,
        "valve voltage that holds P0 (the rig's, measured when commissioning); sent for a "
        'NaN/inf command, on a command timeout and while two nodes command the valve. Set at '
        'start only: a plausible wrong value set live would make the safe state drain or '
        'fill the chamber',
        'V',
        -10.0,
        10.0,
        read_only=True,
    ),
    S(
        'command_timeout_scans',
        10,
        'no valve command for this many DAQ scans (the controller stopped): the output goes '
        'to valve_bias_voltage, on every scan, until commands return',
        'samples',
        1.0,
        100000.0,
        read_only=True,
    ),
    S(
        'hold_on_reject',
        True,
        'answer a rejected scan with the held valve output on the DAQ output topic, so a '
        'DAQ driver that waits for one output per scan never stalls',
        read_only=True,
    ),
    S(
        'duration',
        0.0,
        'stop after this much DAQ time, counted in DAQ samples (0: run until shut down)',
        's',
        0.0,
        1e7,
        read_only=True,
    ),
    *FRAME_ID_PARAMETERS,
)


def _index(name: str, value: Any, allow_none: bool = False) -> int:
    low = -1 if allow_none else 0
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        wanted = 'a channel index >= 0 or -1 (none)' if allow_none else 'a channel index >= 0'
        raise ParameterError(f'parameter {name!r} must be {wanted}, got {value!r}')
    return int(value)


@dataclass(frozen=True)
class ChannelMap:
    """Where each signal is in a DAQ scan (0-based indices into the scan).

    Parameters
    ----------
    payload_accel, base_accel, pressure : int
        Indices of the payload accelerometer, the base accelerometer and the dynamic
        pressure sensor (each >= 0).
    counter : int
        Index of the DAQ sample counter, or -1 when the DAQ provides none.

    Raises
    ------
    ParameterError
        For a negative index, or two signals on the same channel (naming both parameters).

    Examples
    --------
    >>> ChannelMap().width, ChannelMap(counter=-1).width
    (4, 3)
    """

    payload_accel: int = 0
    base_accel: int = 1
    pressure: int = 2
    counter: int = 3

    def __post_init__(self) -> None:
        for name in SENSORS:
            _index(f'{name}_channel', getattr(self, name))
        _index('counter_channel', self.counter, allow_none=True)
        seen: dict[int, str] = {}
        for name in (*SENSORS, 'counter'):
            idx = getattr(self, name)
            if idx < 0:
                continue
            if idx in seen:
                raise ParameterError(
                    f'parameters {seen[idx] + "_channel"!r} and {name + "_channel"!r} both '
                    f'use channel {idx}'
                )
            seen[idx] = name

    @property
    def has_counter(self) -> bool:
        """True when the scans carry a DAQ sample counter."""
        return self.counter >= 0

    @property
    def width(self) -> int:
        """Smallest number of channels a scan must have."""
        return max(self.payload_accel, self.base_accel, self.pressure, self.counter) + 1


@dataclass(frozen=True)
class BridgeConfig:
    """Everything the bridge needs: channel map, calibrations, valve range.

    Parameters
    ----------
    channels : ChannelMap
        Channel layout of a scan.
    payload_accel, base_accel : Calibration
        Accelerometer calibrations (default PCB 393B05: 10 V/g, +/-5 V).
    pressure : Calibration
        Dynamic pressure sensor calibration (default PCB 106B: 43 mV/kPa, +/-5 V).
    valve_min_voltage, valve_max_voltage : float
        Valve input range [V] (default 0-5 V, paper Section 3.2).
    valve_bias_voltage : float
        Valve voltage holding P0 [V], sent for a non-finite command.

    Raises
    ------
    ParameterError
        If the valve range is empty or the bias is outside it.
    """

    channels: ChannelMap = field(default_factory=ChannelMap)
    payload_accel: Calibration = field(default_factory=accelerometer_calibration)
    base_accel: Calibration = field(default_factory=accelerometer_calibration)
    pressure: Calibration = field(default_factory=pressure_calibration)
    valve_min_voltage: float = _VALVE.min_voltage
    valve_max_voltage: float = _VALVE.max_voltage
    valve_bias_voltage: float = _VALVE.bias_voltage

    def __post_init__(self) -> None:
        lo = as_finite('valve_min_voltage', self.valve_min_voltage, 'V')
        hi = as_finite('valve_max_voltage', self.valve_max_voltage, 'V')
        bias = as_finite('valve_bias_voltage', self.valve_bias_voltage, 'V')
        if not lo < hi:
            raise ParameterError(
                f'parameter valve_min_voltage ({lo} V) must be below valve_max_voltage ({hi} V)'
            )
        if not lo <= bias <= hi:
            raise ParameterError(
                f'parameter valve_bias_voltage must be in [{lo}, {hi}] V, got {bias} V'
            )
        object.__setattr__(self, 'valve_min_voltage', lo)
        object.__setattr__(self, 'valve_max_voltage', hi)
        object.__setattr__(self, 'valve_bias_voltage', bias)

    def calibration(self, sensor: str) -> Calibration:
        """Calibration of ``sensor`` (one of :data:`SENSORS`)."""
        if sensor not in SENSORS:
            raise ParameterError(f'sensor must be one of {", ".join(SENSORS)}, got {sensor!r}')
        return getattr(self, sensor)


def _calibration(values: Mapping[str, Any], prefix: str) -> Calibration:
    unit = _UNITS[prefix]
    sign = values[f'{prefix}_sign']
    if isinstance(sign, bool) or sign not in (1, -1):
        raise ParameterError(f'parameter {prefix + "_sign"!r} must be +1 or -1, got {sign!r}')
    return Calibration(
        sensitivity=as_positive(f'{prefix}_sensitivity', values[f'{prefix}_sensitivity'], unit),
        offset=as_finite(f'{prefix}_cal_offset', values[f'{prefix}_cal_offset'], unit),
        sign=float(sign),
        full_scale=as_positive(f'{prefix}_full_scale', values[f'{prefix}_full_scale'], 'V'),
        unit=unit,
    )


def bridge_config(values: Mapping[str, Any]) -> BridgeConfig:
    """Build the :class:`BridgeConfig` from values of :data:`BRIDGE_PARAMETERS`.

    Raises
    ------
    ParameterError
        For a value or a combination that is not usable, naming the parameter and value.

    Examples
    --------
    >>> from pneutdc_common.paramspec import defaults
    >>> cfg = bridge_config(defaults(BRIDGE_PARAMETERS))
    >>> round(cfg.pressure.to_si(0.043), 6), cfg.channels.counter
    (1000.0, 3)
    """
    channels = ChannelMap(
        payload_accel=values['payload_accel_channel'],
        base_accel=values['base_accel_channel'],
        pressure=values['pressure_channel'],
        counter=values['counter_channel'],
    )
    return BridgeConfig(
        channels=channels,
        payload_accel=_calibration(values, 'payload_accel'),
        base_accel=_calibration(values, 'base_accel'),
        pressure=_calibration(values, 'pressure'),
        valve_min_voltage=values['valve_min_voltage'],
        valve_max_voltage=values['valve_max_voltage'],
        valve_bias_voltage=values['valve_bias_voltage'],
    )


class BridgeSample(NamedTuple):
    """One accepted scan in SI units.

    Attributes
    ----------
    index : int
        Sample number since the first scan (counter - first counter, or scans received - 1
        without a counter); the node stamps it ``t0 + index * period``.
    counter : int or None
        Raw DAQ sample counter (None without one).
    payload_accel, base_accel : float
        Vertical accelerations [m/s^2].
    chamber_pressure : float
        Dynamic chamber pressure [Pa] (add P0 for the absolute pressure).
    lost : int
        Scans lost just before this one (counter skipped that many values).
    """

    index: int  # type: ignore[assignment]  # the sample number (shadows tuple.index)
    counter: int | None
    payload_accel: float
    base_accel: float
    chamber_pressure: float
    lost: int = 0


class Rejection(NamedTuple):
    """Why a scan was not forwarded.

    Attributes
    ----------
    reason : str
        One of :data:`REJECTION_REASONS`.
    channel : str or None
        Sensor (``payload_accel``, ``base_accel``, ``pressure``) or ``counter``; None for a
        short scan.
    index : int or None
        Sample number of the scan when known.
    value : float or None
        Offending reading [V] (or counter value).
    """

    reason: str
    channel: str | None
    index: int | None  # type: ignore[assignment]  # shadows tuple.index, by design
    value: float | None

    def describe(self) -> str:
        """One line for a log message."""
        where = f' on {self.channel}' if self.channel else ''
        at = f' at sample {self.index}' if self.index is not None else ''
        val = f' ({self.value!r})' if self.value is not None else ''
        return f'scan rejected{at}: {self.reason}{where}{val}'


@dataclass
class BridgeCounters:
    """What the bridge has seen since the start (or the last :meth:`SensorBridge.reset`)."""

    scans: int = 0
    accepted: int = 0
    rejected: dict[str, int] = field(default_factory=lambda: dict.fromkeys(REJECTION_REASONS, 0))
    rejected_channels: dict[str, int] = field(default_factory=dict)
    counter_gaps: int = 0
    lost_samples: int = 0
    commands: int = 0
    clamped_high: int = 0
    clamped_low: int = 0
    non_finite_commands: int = 0
    held_outputs: int = 0

    def total_rejected(self) -> int:
        """Number of scans rejected, all reasons."""
        return sum(self.rejected.values())

    def clamps(self) -> int:
        """Number of valve commands clamped to the range (either end)."""
        return self.clamped_high + self.clamped_low

    def as_dict(self) -> dict[str, int]:
        """Flat dict for diagnostics (``rejected_<reason>``, ``rejected_channel_<name>``)."""
        out = {
            'scans_received': self.scans,
            'scans_accepted': self.accepted,
            'scans_rejected': self.total_rejected(),
        }
        out.update({f'rejected_{k}': v for k, v in self.rejected.items()})
        out.update({f'rejected_channel_{k}': v for k, v in sorted(self.rejected_channels.items())})
        out.update(
            counter_gaps=self.counter_gaps,
            lost_samples=self.lost_samples,
            commands_received=self.commands,
            clamped_high=self.clamped_high,
            clamped_low=self.clamped_low,
            non_finite_commands=self.non_finite_commands,
            held_outputs=self.held_outputs,
        )
        return out


class SensorBridge:
    """Convert DAQ scans to SI samples and valve commands to DAQ volts; count every fault.

    Parameters
    ----------
    config : BridgeConfig, optional
        Channel map, calibrations and valve range (default: the paper's sensors, 0-5 V).

    Examples
    --------
    >>> b = SensorBridge()
    >>> s = b.convert([1.0, -0.5, 0.043, 7.0])        # 1 V payload, 43 mV pressure
    >>> round(s.payload_accel, 4), round(s.chamber_pressure, 6), s.index
    (0.9807, 1000.0, 0)
    >>> b.convert([float('nan'), 0.0, 0.0, 8.0]).reason
    'non_finite'
    >>> b.convert([0.0, 0.0, 0.0, 10.0]).lost           # counter 8 is missing
    1
    >>> b.valve_output(7.0), b.valve_output(float('nan'))
    (5.0, 2.5)
    """

    def __init__(self, config: BridgeConfig | None = None) -> None:
        self.config = config if config is not None else BridgeConfig()
        self.counters = BridgeCounters()
        self.last_command = math.nan
        self.last_output = self.config.valve_bias_voltage
        self._first_counter: int | None = None
        self._last_counter: int | None = None

    def reconfigure(self, config: BridgeConfig) -> None:
        """Use new calibrations or valve range from the next scan/command on."""
        self.config = config

    def reset(self) -> None:
        """Forget the counter history and zero the counters (a restarted DAQ)."""
        self.counters = BridgeCounters()
        self._first_counter = None
        self._last_counter = None

    def _reject(
        self, reason: str, channel: str | None, index: int | None, value: float | None
    ) -> Rejection:
        c = self.counters
        c.rejected[reason] += 1
        if channel is not None:
            c.rejected_channels[channel] = c.rejected_channels.get(channel, 0) + 1
        return Rejection(reason, channel, index, value)

    def convert(
        self, voltages: Sequence[float], counter: int | float | None = None
    ) -> BridgeSample | Rejection:
        """Convert one DAQ scan; return the SI sample or why it was rejected.

        Parameters
        ----------
        voltages : sequence of float
            One scan of every DAQ channel [V] (longer scans are fine: extra channels are
            ignored).
        counter : int, optional
            DAQ sample counter of this scan when the caller has it out of band; None reads
            it from the counter channel, or, without one, counts the scans received
            (rejected ones included, so the time base stays right).

        Returns
        -------
        BridgeSample or Rejection
            A rejected scan changes no state except the counters (and, when its counter is
            valid, the last counter seen, so it does not look like a gap later).
        """
        cfg = self.config
        chans = cfg.channels
        c = self.counters
        c.scans += 1
        if counter is None and not chans.has_counter:
            index = c.scans - 1
            raw: int | None = None
            lost = 0
            if len(voltages) < chans.width:
                return self._reject('short_scan', None, index, float(len(voltages)))
        else:
            if len(voltages) < chans.width:
                return self._reject('short_scan', None, None, float(len(voltages)))
            value = float(voltages[chans.counter]) if counter is None else counter
            try:
                number = int(value)
                valid = math.isfinite(value) and number == value and number >= 0
            except (OverflowError, TypeError, ValueError):
                valid = False
            if not valid:
                return self._reject('counter_invalid', 'counter', None, float(value))
            last = self._last_counter
            first = self._first_counter if self._first_counter is not None else number
            if last is not None and number <= last:
                reason = 'counter_duplicate' if number == last else 'counter_backwards'
                return self._reject(reason, 'counter', number - first, float(number))
            self._first_counter = first
            lost = 0 if last is None else number - last - 1
            if lost:
                c.counter_gaps += 1
                c.lost_samples += lost
            self._last_counter = number
            index = number - first
            raw = number
        readings = []
        for name in SENSORS:
            volts = float(voltages[getattr(chans, name)])
            if not math.isfinite(volts):
                return self._reject('non_finite', name, index, volts)
            cal: Calibration = getattr(cfg, name)
            if abs(volts) > cal.full_scale:
                return self._reject('out_of_range', name, index, volts)
            readings.append(cal.sign * volts / cal.sensitivity + cal.offset)
        c.accepted += 1
        return BridgeSample(index, raw, readings[0], readings[1], readings[2], lost)

    def valve_output(self, command_volts: float) -> float:
        """DAQ output voltage for a valve command [V].

        The command is clamped to ``[valve_min_voltage, valve_max_voltage]``; NaN or inf
        (or a value that is not a number) gives ``valve_bias_voltage``. Each case is counted.
        """
        cfg = self.config
        c = self.counters
        c.commands += 1
        try:
            volts = float(command_volts)
        except (TypeError, ValueError):
            volts = math.nan
        self.last_command = volts
        if not math.isfinite(volts):
            c.non_finite_commands += 1
            out = cfg.valve_bias_voltage
        elif volts > cfg.valve_max_voltage:
            c.clamped_high += 1
            out = cfg.valve_max_voltage
        elif volts < cfg.valve_min_voltage:
            c.clamped_low += 1
            out = cfg.valve_min_voltage
        else:
            out = volts
        self.last_output = out
        return out

    def hold_output(self) -> float:
        """The last valve output [V] again (sent in answer to a rejected scan); counted."""
        self.counters.held_outputs += 1
        return self.last_output
