"""How a lab's sensor drivers report their samples, and the checks that catch a wrong setting.

ROS-free. The loop nodes take the payload acceleration (sensor_msgs/Imu,
``linear_acceleration.z``) and the chamber pressure (sensor_msgs/FluidPressure) from whatever
driver a lab runs. Drivers differ in what they put there:

* **gravity**: an IMU that follows REP-145 reports the specific force, so it reads
  +9.80665 m/s^2 on z at rest; a seismic accelerometer's driver reads 0. ``accel_gravity`` is
  what the accelerometer reads at rest and is subtracted, with ``accel_offset``;
* **absolute or gauge pressure**: sensor_msgs/FluidPressure specifies absolute pressure,
  but many transducers and drivers give gauge pressure (above the atmosphere);
  ``pressure_reference: gauge`` adds ``atmospheric_pressure``;
* **the static pressure** P0 is subtracted to get the dynamic pressure of Eq. (2); when it
  is not given (``static_pressure: 0``) the state estimator measures it, as the mean over its
  first second, and publishes it for the compensator: the two must subtract the same P0, or
  the TDC's u(t - L) and the compensator's pressure error differ by a constant and the loop
  integrates it;
* **frame ids** are checked against the configured ones (empty: any);
* **stamps**: ``pressure_stamp_offset`` is how much later the pressure driver stamps a
  sample than the accelerometer driver (see :class:`~pneutdc_common.samples.StampPairer`).

:class:`InputConventions` converts; :class:`DcCheck` watches the mean of an input over a
window and names a convention that must be wrong (a payload that reads 9.8 m/s^2 at rest, a
chamber 101 kPa below its static pressure), so the node reports ERROR instead of rejecting
every sample with a warning, or driving the valve on a bad pressure.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from pneutdc_common.calibration import STANDARD_GRAVITY
from pneutdc_common.errors import ParameterError
from pneutdc_common.paramspec import ParamSpec
from pneutdc_common.validation import as_finite

__all__ = [
    'ACCEL_PARAMETERS',
    'PRESSURE_PARAMETERS',
    'PRESSURE_REFERENCES',
    'STAMP_PARAMETERS',
    'DC_WINDOW_S',
    'DcCheck',
    'InputConventions',
    'StepCheck',
    'accel_check',
    'input_conventions',
    'pressure_check',
]

#: Seconds over which the mean of an input is judged: long against the table's resonance
#: (1.6 Hz), short enough that a wrong convention is on /diagnostics within a second.
DC_WINDOW_S = 0.25

#: What a pressure driver reports: absolute (sensor_msgs/FluidPressure) or gauge pressure.
PRESSURE_REFERENCES = ('absolute', 'gauge')

S = ParamSpec

#: Conventions of the payload accelerometer input (``payload/accel``).
ACCEL_PARAMETERS: tuple[ParamSpec, ...] = (
    S(
        'accel_gravity',
        0.0,
        'what the payload accelerometer reads at rest on z, subtracted (REP-145 IMUs that '
        f'report the specific force: {STANDARD_GRAVITY}; seismic accelerometers: 0)',
        'm/s^2',
        -20.0,
        20.0,
        read_only=True,
    ),
    S(
        'accel_offset',
        0.0,
        'DC offset of the payload accelerometer, subtracted',
        'm/s^2',
        -10.0,
        10.0,
        read_only=True,
    ),
    S(
        'accel_dc_limit',
        0.5,
        'largest plausible mean of the payload acceleration over a quarter second; beyond '
        'it the input is refused with an ERROR (gravity not removed, a large offset)',
        'm/s^2',
        1e-3,
        100.0,
        read_only=True,
    ),
    S(
        'payload_frame_id',
        'payload',
        "frame_id expected on payload/accel ('' accepts any); others are rejected",
        read_only=True,
    ),
)

#: Conventions of the chamber pressure input (``chamber/pressure``).
PRESSURE_PARAMETERS: tuple[ParamSpec, ...] = (
    S(
        'pressure_reference',
        'absolute',
        'what chamber/pressure carries: absolute pressure (sensor_msgs/FluidPressure) or gauge '
        'pressure (above the atmosphere)',
        choices=PRESSURE_REFERENCES,
        read_only=True,
    ),
    S(
        'atmospheric_pressure',
        101325.0,
        'added to a gauge pressure to make it absolute',
        'Pa',
        5e4,
        1.2e5,
        read_only=True,
    ),
    S(
        'pressure_offset',
        0.0,
        'DC offset of the pressure sensor, subtracted',
        'Pa',
        -1e5,
        1e5,
        read_only=True,
    ),
    S(
        'pressure_dc_limit',
        20000.0,
        'largest plausible mean of the dynamic chamber pressure over a quarter second; '
        'beyond it the input is refused with an ERROR (gauge and absolute pressure swapped, '
        'a wrong static_pressure)',
        'Pa',
        1.0,
        1e6,
        read_only=True,
    ),
    S(
        'pressure_step_limit',
        5000.0,
        'largest change of the chamber pressure from one sample to the next; a larger step '
        '(no valve can make it: a driver that switched between gauge and absolute pressure, '
        'a sensor re-zeroed) is rejected with an ERROR until the pressure is back',
        'Pa',
        1.0,
        1e6,
        read_only=True,
    ),
    S(
        'chamber_frame_id',
        'chamber',
        "frame_id expected on chamber/pressure ('' accepts any); others are rejected",
        read_only=True,
    ),
)

#: How the stamps of two inputs that sample one instant may differ.
STAMP_PARAMETERS: tuple[ParamSpec, ...] = (
    S(
        'pair_tolerance',
        0.4,
        'largest distance of a stamp from its sample time, in sample periods: inputs stamped '
        'this close to one sample pair; further off, they are rejected and reported',
        'periods',
        0.0,
        0.5,
        read_only=True,
    ),
    S(
        'pressure_stamp_offset',
        0.0,
        'how much later chamber/pressure is stamped than payload/accel for the same sample '
        '(two drivers, a multiplexed ADC); subtracted before pairing',
        's',
        -0.1,
        0.1,
        read_only=True,
    ),
)


@dataclass(frozen=True)
class InputConventions:
    """Convert driver readings to the loop's quantities (see the module docstring).

    Parameters
    ----------
    accel_gravity, accel_offset : float
        Subtracted from the payload acceleration [m/s^2].
    pressure_reference : {'absolute', 'gauge'}
        What the pressure driver reports.
    atmospheric_pressure : float
        Added to a gauge reading [Pa].
    static_pressure : float
        Absolute static chamber pressure P0 [Pa]; NaN while it is being measured.
    pressure_offset : float
        Subtracted from the pressure [Pa].
    payload_frame_id, chamber_frame_id : str
        Expected frame ids ('' accepts any).

    Examples
    --------
    >>> c = InputConventions(accel_gravity=9.80665, pressure_reference='gauge',
    ...                      static_pressure=351000.0)
    >>> round(c.accel(9.90665), 6), c.dynamic_pressure(351000.0 - 101325.0 + 10.0)
    (0.1, 10.0)
    >>> c.frame_problem('payload/accel', 'imu_link', c.payload_frame_id)
    "payload/accel comes in frame 'imu_link', expected 'payload'"
    """

    accel_gravity: float = 0.0
    accel_offset: float = 0.0
    pressure_reference: str = 'absolute'
    atmospheric_pressure: float = 101325.0
    static_pressure: float = 3.51e5
    pressure_offset: float = 0.0
    payload_frame_id: str = 'payload'
    chamber_frame_id: str = 'chamber'

    def __post_init__(self) -> None:
        if self.pressure_reference not in PRESSURE_REFERENCES:
            raise ParameterError(
                f'pressure_reference must be one of {", ".join(PRESSURE_REFERENCES)}, '
                f'got {self.pressure_reference!r}'
            )
        for name in ('accel_gravity', 'accel_offset', 'atmospheric_pressure', 'pressure_offset'):
            as_finite(name, getattr(self, name))

    @property
    def gauge_shift(self) -> float:
        """What is added to a reading to make it absolute [Pa]."""
        return self.atmospheric_pressure if self.pressure_reference == 'gauge' else 0.0

    def accel(self, reading: float) -> float:
        """Payload acceleration of the loop [m/s^2] from the driver's reading."""
        return reading - self.accel_gravity - self.accel_offset

    def absolute_pressure(self, reading: float) -> float:
        """Absolute chamber pressure [Pa] from the driver's reading (offset removed)."""
        return reading + self.gauge_shift - self.pressure_offset

    def dynamic_pressure(self, reading: float) -> float:
        """Dynamic chamber pressure p of Eq. (2) [Pa]: absolute minus P0."""
        return self.absolute_pressure(reading) - self.static_pressure

    def with_static_pressure(self, p0: float) -> InputConventions:
        """The same conventions with P0 [Pa] (a measured static pressure)."""
        from dataclasses import replace

        return replace(self, static_pressure=float(p0))

    @staticmethod
    def frame_problem(topic: str, frame: str, expected: str) -> str | None:
        """Why ``frame`` is not accepted on ``topic`` (None if it is)."""
        if not expected or frame == expected:
            return None
        return f'{topic} comes in frame {frame!r}, expected {expected!r}'


def input_conventions(values: dict, static_pressure: float | None = None) -> InputConventions:
    """InputConventions from parameter values (what the node declared of them).

    ``static_pressure`` 0 (measure it) gives NaN until :meth:`with_static_pressure`.
    """
    p0 = values['static_pressure'] if static_pressure is None else static_pressure
    return InputConventions(
        accel_gravity=values.get('accel_gravity', 0.0),
        accel_offset=values.get('accel_offset', 0.0),
        pressure_reference=values.get('pressure_reference', 'absolute'),
        atmospheric_pressure=values.get('atmospheric_pressure', 101325.0),
        static_pressure=p0 if p0 > 0 else math.nan,
        pressure_offset=values.get('pressure_offset', 0.0),
        payload_frame_id=values.get('payload_frame_id', ''),
        chamber_frame_id=values.get('chamber_frame_id', ''),
    )


class DcCheck:
    """The mean of an input over a window, and what a mean that large says is misconfigured.

    Parameters
    ----------
    topic : str
        The input (named in the message).
    limit : float
        Largest plausible |mean| over the window (SI units).
    window : int
        Samples per window.
    hints : sequence of (value, tolerance, advice)
        A mean within ``tolerance`` of ``value`` gets ``advice`` in the message.

    Examples
    --------
    >>> check = DcCheck('payload/accel', 0.5, 100, [(9.80665, 1.0, 'gravity?')])
    >>> for _ in range(100):
    ...     check.add(9.81)
    >>> check.problem
    'payload/accel: mean +9.81 over the last 100 samples (limit 0.5): gravity?'
    """

    def __init__(
        self,
        topic: str,
        limit: float,
        window: int,
        hints: tuple[tuple[float, float, str], ...] | list[tuple[float, float, str]] = (),
    ) -> None:
        self.topic = topic
        self.limit = float(limit)
        self.window = int(window)
        self.hints = tuple(hints)
        self._sum = 0.0
        self._n = 0
        #: Samples in the window being summed.
        self.count = 0
        #: The last complete window's mean (NaN before the first).
        self.mean = math.nan
        #: What is wrong (None while the mean is plausible).
        self.problem: str | None = None

    @property
    def judged(self) -> bool:
        """Whether a whole window has been seen (before, nothing is known of the mean)."""
        return not math.isnan(self.mean)

    @property
    def waiting(self) -> str | None:
        """What is awaited before the first judgement (None once judged)."""
        if self.judged:
            return None
        return f'judging the mean of {self.topic}: {self.count} of {self.window} samples'

    def add(self, value: float) -> None:
        """One sample (non-finite ones are left out)."""
        if not math.isfinite(value):
            return
        self._sum += value
        self._n += 1
        self.count = self._n
        if self._n < self.window:
            return
        self.mean = self._sum / self._n
        self._sum, self._n = 0.0, 0
        if abs(self.mean) <= self.limit:
            self.problem = None
            return
        advice = next((a for v, tol, a in self.hints if abs(self.mean - v) <= tol), '')
        self.problem = (
            f'{self.topic}: mean {self.mean:+.4g} over the last {self.window} samples '
            f'(limit {self.limit:g})' + (f': {advice}' if advice else '')
        )


def _window(sample_rate: float) -> int:
    return max(1, int(round(DC_WINDOW_S * sample_rate)))


def accel_check(values: dict, sample_rate: float) -> DcCheck:
    """The :class:`DcCheck` of ``payload/accel`` (``accel_dc_limit``), with gravity hints."""
    return DcCheck(
        'payload/accel',
        values['accel_dc_limit'],
        _window(sample_rate),
        [
            (
                STANDARD_GRAVITY,
                1.0,
                f'the driver reports gravity on z (REP-145): set accel_gravity {STANDARD_GRAVITY}',
            ),
            (
                -STANDARD_GRAVITY,
                1.0,
                'accel_gravity is subtracted but the driver does not report gravity '
                '(or reports it with the other sign): check accel_gravity',
            ),
            (2 * STANDARD_GRAVITY, 1.0, 'accel_gravity has the wrong sign'),
            (-2 * STANDARD_GRAVITY, 1.0, 'accel_gravity has the wrong sign'),
        ],
    )


def pressure_check(values: dict, sample_rate: float) -> DcCheck:
    """The :class:`DcCheck` of ``chamber/pressure`` (``pressure_dc_limit``), gauge hints."""
    atm = values['atmospheric_pressure']
    return DcCheck(
        'chamber/pressure',
        values['pressure_dc_limit'],
        _window(sample_rate),
        [
            (-atm, 0.2 * atm, 'a gauge pressure read as absolute: set pressure_reference'),
            (atm, 0.2 * atm, 'an absolute pressure read as gauge: set pressure_reference'),
        ],
    )


class StepCheck:
    """Reject a sample that jumps further from the last accepted one than the plant can move.

    A chamber's pressure changes by a few hundred pascals per millisecond at most (the valve's
    flow limits it); a jump of 100 kPa between two samples is a driver that switched between
    gauge and absolute pressure, or a re-zeroed sensor. Every sample further than ``limit``
    from the last accepted value is rejected, and :attr:`problem` says so, until the readings
    come back within ``limit`` of it: the loop never acts on the jump, not even for the
    window a :class:`DcCheck` needs.

    Parameters
    ----------
    topic : str
        The input (named in the message).
    limit : float
        Largest accepted change from the last accepted sample (SI units).

    Examples
    --------
    >>> check = StepCheck('chamber/pressure', 5000.0)
    >>> check.accept(10.0), check.accept(101335.0), check.accept(12.0)
    (True, False, True)
    >>> check.rejected
    1
    """

    def __init__(self, topic: str, limit: float) -> None:
        self.topic = topic
        self.limit = float(limit)
        self._last: float | None = None
        #: Samples rejected in all.
        self.rejected = 0
        #: What is wrong (None while the samples are accepted).
        self.problem: str | None = None

    def reset(self) -> None:
        """Forget the last accepted value (the next sample is accepted)."""
        self._last = None
        self.problem = None

    def accept(self, value: float) -> bool:
        """Whether ``value`` is within ``limit`` of the last accepted one.

        A non-finite value is let through: the boundary's range check rejects it.
        """
        if self._last is None or not math.isfinite(value):
            if math.isfinite(value):
                self._last = value
            return True
        step = value - self._last
        if abs(step) > self.limit:
            self.rejected += 1
            self.problem = (
                f'{self.topic} jumped by {step:+.4g} from the last accepted sample (limit '
                f'{self.limit:g} per sample): gauge and absolute pressure switched, or a '
                'sensor re-zeroed? (pressure_reference)'
            )
            return False
        self._last = value
        self.problem = None
        return True
