"""The "true" valve-tube-chamber pressure actuator of the simulator (paper Section 3.2).

Identified model (Eq. 14): P(jw)/V(jw) = K / (jw + a), K = 2.718e4 Pa/(V s), a = 0.1045 rad/s,
from valve voltage deviation to dynamic chamber pressure. **Decision D7** (``docs/design.md``): the
simulated actuator is this G(s) *plus* unmodelled dynamics the compensator does not know:

* a transport delay (valve, 0.5 m tube), default 11 ms. The *residual delay* of the
  compensated actuator, the phase slope of FRF_DP with the exact inverse feedforward
  (Eq. 17), is this plus the loop's one-sample command latency plus one more sample (half a
  sample of the DAC hold, half of the feedforward's backward-difference derivative): 13 ms,
  as measured in the paper (:func:`pneutdc_plant.config.residual_delay`);
* optionally a first-order tube lag (``tube_cutoff``, off by default);
* optionally an amplitude-dependent gain K (|p|_rms / p_ref)^exponent, with |p|_rms a running
  (1 s) rms of the dynamic pressure (paper Fig. 7 tested 100-3000 Pa rms; off by default);
* the valve's 0-5 V input range (the command is clamped; saturations are counted).

The voltage is held over each sample interval (a DAC), so the first-order part is advanced
by its exact zero-order-hold discretisation.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
import math

from pneutdc_common.errors import ParameterError
from pneutdc_common.validation import as_finite, as_nonnegative, as_positive

__all__ = ['IdealPressureActuator', 'ValveActuator', 'ValveParameters']


@dataclass(frozen=True)
class ValveParameters:
    """Parameters of the simulated valve-tube-chamber (SI units).

    Parameters
    ----------
    gain : float
        K of Eq. (14) [Pa/(V s)].
    pole : float
        a of Eq. (14) [rad/s].
    transport_delay : float
        Pure delay from valve voltage to chamber pressure [s]; rounded to whole samples.
    bias_voltage : float
        Voltage that holds the static pressure P0 (zero dynamic pressure) [V].
    min_voltage, max_voltage : float
        Valve input range [V] (0-5 V for the Moog J814 of the paper).
    tube_cutoff : float
        Corner of an extra first-order tube lag [Hz]; 0 disables it.
    amplitude_exponent : float
        Exponent of the amplitude dependence of K; 0 disables it.
    amplitude_reference : float
        Dynamic pressure rms at which K has its nominal value [Pa].
    """

    gain: float = 2.718e4
    pole: float = 0.1045
    transport_delay: float = 0.011
    bias_voltage: float = 2.5
    min_voltage: float = 0.0
    max_voltage: float = 5.0
    tube_cutoff: float = 0.0
    amplitude_exponent: float = 0.0
    amplitude_reference: float = 300.0

    def __post_init__(self) -> None:
        object.__setattr__(self, 'gain', as_positive('gain', self.gain, 'Pa/(V s)'))
        object.__setattr__(self, 'pole', as_nonnegative('pole', self.pole, 'rad/s'))
        object.__setattr__(
            self, 'transport_delay', as_nonnegative('transport_delay', self.transport_delay, 's')
        )
        object.__setattr__(
            self, 'tube_cutoff', as_nonnegative('tube_cutoff', self.tube_cutoff, 'Hz')
        )
        object.__setattr__(
            self, 'amplitude_exponent', as_finite('amplitude_exponent', self.amplitude_exponent)
        )
        object.__setattr__(
            self,
            'amplitude_reference',
            as_positive('amplitude_reference', self.amplitude_reference, 'Pa'),
        )
        lo = as_finite('min_voltage', self.min_voltage, 'V')
        hi = as_finite('max_voltage', self.max_voltage, 'V')
        bias = as_finite('bias_voltage', self.bias_voltage, 'V')
        if not lo < hi:
            raise ParameterError(f'min_voltage ({lo} V) must be below max_voltage ({hi} V)')
        if not lo <= bias <= hi:
            raise ParameterError(f'bias_voltage must be in [{lo}, {hi}] V, got {bias} V')

    def delay_samples(self, sample_rate: float) -> int:
        """Transport delay in whole samples at ``sample_rate`` [Hz]."""
        return int(round(self.transport_delay * sample_rate))


class ValveActuator:
    """Valve, tube and chamber: valve voltage in, dynamic chamber pressure out.

    Parameters
    ----------
    params : ValveParameters
        The true actuator.
    sample_rate : float
        Samples per second [Hz].

    Notes
    -----
    :attr:`pressure` is the dynamic chamber pressure p_tc at the current sample [Pa].
    :meth:`advance` takes the voltage held over the coming interval and returns the pressure
    at both ends of it (for the isolator's exact update).

    Examples
    --------
    >>> act = ValveActuator(ValveParameters(transport_delay=0.0), 1000.0)
    >>> start, end = act.advance(2.6)           # 0.1 V above bias for 1 ms
    >>> round(end, 3)                            # ~ K * 0.1 V * 1 ms
    2.718
    """

    def __init__(self, params: ValveParameters, sample_rate: float = 1000.0) -> None:
        self.params = params
        self.sample_rate = as_positive('sample_rate', sample_rate, 'Hz')
        h = 1.0 / self.sample_rate
        a = params.pole
        self._decay = math.exp(-a * h)
        # exact ZOH gain of K/(s + a); a -> 0 gives the integrator gain K h
        self._input_gain = params.gain * (h if a == 0.0 else (1.0 - self._decay) / a)
        self._tube = (
            math.exp(-2.0 * math.pi * params.tube_cutoff * h) if params.tube_cutoff else 0.0
        )
        self._rms_decay = math.exp(-h / 1.0)  # 1 s running mean square
        self._delay = deque([0.0] * params.delay_samples(self.sample_rate))
        self._internal = 0.0
        self._mean_square = params.amplitude_reference**2
        self.pressure = 0.0
        self.saturations = 0
        self.last_voltage = params.bias_voltage

    def reset(self) -> None:
        """Return to the static operating point (zero dynamic pressure)."""
        self._delay = deque([0.0] * len(self._delay))
        self._internal = 0.0
        self._mean_square = self.params.amplitude_reference**2
        self.pressure = 0.0
        self.saturations = 0

    def get_state(self) -> list[float]:
        """[first-order state, chamber pressure, delay line...] [Pa, Pa, V].

        (:class:`~pneutdc_common.state.Stateful`)

        The running mean square of the amplitude dependence is left out: it is not linear.
        """
        return [self._internal, self.pressure, *self._delay]

    def set_state(self, values: Sequence[float]) -> None:
        """Set the state from :meth:`get_state`'s layout."""
        if len(values) != 2 + len(self._delay):
            raise ValueError(f'{2 + len(self._delay)} state values expected, got {len(values)}')
        self._internal, self.pressure = float(values[0]), float(values[1])
        self._delay = deque(float(v) for v in values[2:])

    def advance(self, valve_voltage: float) -> tuple[float, float]:
        """Hold ``valve_voltage`` [V] for one sample; return (p start, p end) [Pa].

        A non-finite voltage is treated as the bias voltage (the DAC output cannot be NaN);
        values outside the valve range are clamped and counted in :attr:`saturations`.
        """
        p = self.params
        volts = valve_voltage
        if not math.isfinite(volts):
            volts = p.bias_voltage
            self.saturations += 1
        elif volts < p.min_voltage:
            volts = p.min_voltage
            self.saturations += 1
        elif volts > p.max_voltage:
            volts = p.max_voltage
            self.saturations += 1
        self.last_voltage = volts
        deviation = volts - p.bias_voltage
        if self._delay:
            self._delay.append(deviation)
            deviation = self._delay.popleft()
        gain = self._input_gain
        if p.amplitude_exponent:
            ratio = math.sqrt(self._mean_square) / p.amplitude_reference
            gain *= ratio**p.amplitude_exponent
        start = self.pressure
        self._internal = self._decay * self._internal + gain * deviation
        if self._tube:
            end = self._tube * start + (1.0 - self._tube) * self._internal
        else:
            end = self._internal
        if p.amplitude_exponent:
            d = self._rms_decay
            self._mean_square = d * self._mean_square + (1.0 - d) * end * end
        self.pressure = end
        return start, end


class IdealPressureActuator:
    """The "ideal actuator" of the paper's Fig. 3: the chamber pressure is the command.

    The commanded pressure [Pa] is held over the coming sample interval (zero order), with no
    delay and no dynamics.

    Examples
    --------
    >>> act = IdealPressureActuator()
    >>> act.advance(12.5)
    (12.5, 12.5)
    """

    def __init__(self) -> None:
        self.pressure = 0.0
        self.saturations = 0

    def reset(self) -> None:
        """Zero the pressure."""
        self.pressure = 0.0

    def get_state(self) -> list[float]:
        """[chamber pressure] [Pa] (:class:`~pneutdc_common.state.Stateful`)."""
        return [self.pressure]

    def set_state(self, values: Sequence[float]) -> None:
        """Set [chamber pressure]."""
        (self.pressure,) = (float(v) for v in values)

    def advance(self, pressure_command: float) -> tuple[float, float]:
        """Hold ``pressure_command`` [Pa] over the next interval; return it twice."""
        value = pressure_command if math.isfinite(pressure_command) else 0.0
        self.pressure = value
        return value, value
