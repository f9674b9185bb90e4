"""Pressure-actuator compensation of Section 3.2 (Fig. 9, Eq. 14-15, Table 2).

The valve-tube-chamber responds to voltage like G(s) = K / (s + a) (Eq. 14, K = 2.718e4
Pa/(V s), a = 0.1045 rad/s): nearly an integrator, far too slow to follow the TDC's desired
pressure. The compensator drives the valve with

    v = v_bias + G^-1(s) d  +  Kp e + Kd e',      e = S (d - p)

* feedforward G^-1(s) d = (d' + a d) / K, with d' a realisable derivative (backward
  difference by default, or s/(tau s + 1));
* PD feedback on the pressure error (Eq. 15, Table 2: Kp = 15, Kd = 0.1). **Decision D6**
  (``docs/design.md``): the error is in pressure-sensor volts, S = 43 mV/kPa, and the output
  in valve volts; with the error in Pa the loop gain is 1/S = 23 000 times larger and the loop is
  unstable at 1 kHz (``error_units='pascal'`` exists to show it);
* the command is clamped to the valve's 0-5 V; clamps are counted.

A non-finite desired or measured pressure never reaches the valve: the output is then the
bias voltage and :attr:`PressureCompensator.rejected` counts it. When the valve may be driven
at all (TDC on, demand fresh, no fault) is decided by
:class:`~pneutdc_actuator.supervisor.ValveSupervisor`, which the node and the offline
simulator both step.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math

import numpy as np

from pneutdc_common.calibration import PRESSURE_SENSITIVITY
from pneutdc_common.errors import ParameterError
from pneutdc_common.filters import realisable_derivative
from pneutdc_common.state import concat_state, split_state
from pneutdc_common.validation import as_finite, as_nonnegative, as_positive

__all__ = ['ERROR_UNITS', 'CompensatorConfig', 'PressureCompensator', 'ValveModel']

#: Units the PD feedback error can be expressed in: name -> scale from Pa (None: sensor volts).
ERROR_UNITS = ('sensor_volts', 'kilopascal', 'pascal')


@dataclass(frozen=True)
class ValveModel:
    """The identified first-order valve model G(s) = K / (s + a) of Eq. (14).

    Examples
    --------
    >>> g = ValveModel()
    >>> round(float(abs(g.frequency_response(1.0))))      # Pa/V at 1 Hz
    4325
    """

    gain: float = 2.718e4
    pole: float = 0.1045

    def __post_init__(self) -> None:
        object.__setattr__(self, 'gain', as_positive('model_gain', self.gain, 'Pa/(V s)'))
        object.__setattr__(self, 'pole', as_nonnegative('model_pole', self.pole, 'rad/s'))

    def frequency_response(self, frequency: np.ndarray | float) -> np.ndarray:
        """G(j 2 pi f) [Pa/V] at ``frequency`` [Hz] (array or float)."""
        return self.gain / (2j * np.pi * np.asarray(frequency, dtype=float) + self.pole)


@dataclass(frozen=True)
class CompensatorConfig:
    """Configuration of the pressure compensator.

    Parameters
    ----------
    sample_rate : float
        [Hz].
    model_gain, model_pole : float
        K [Pa/(V s)] and a [rad/s] of Eq. (14).
    proportional_gain : float
        Kp of Table 2 [valve V per error unit].
    derivative_gain : float
        Kd of Table 2 [valve V s per error unit].
    error_units : {'sensor_volts', 'kilopascal', 'pascal'}
        Units of e in Eq. (15); see the module notes.
    sensor_sensitivity : float
        S of the pressure sensor [V/Pa] (43 mV/kPa).
    derivative_cutoff : float
        Corner of the realisable derivatives [Hz]; 0 uses the backward difference.
    bias_voltage : float
        Valve voltage that holds the static pressure [V].
    min_voltage, max_voltage : float
        Valve range [V].
    feedforward, feedback : bool
        Switch each path (Fig. 12 compares feedforward alone with both).
    saturation_time : float
        Averaging time of the saturation watchdog of
        :class:`~pneutdc_actuator.supervisor.ValveSupervisor` [s]: a valve clamped in more
        than half of the samples over this time trips it to the bias voltage (a pegged valve
        means the loop no longer controls the pressure); 0 disables it.
    """

    sample_rate: float = 1000.0
    model_gain: float = 2.718e4
    model_pole: float = 0.1045
    proportional_gain: float = 15.0
    derivative_gain: float = 0.1
    error_units: str = 'sensor_volts'
    sensor_sensitivity: float = PRESSURE_SENSITIVITY
    derivative_cutoff: float = 0.0
    bias_voltage: float = 2.5
    min_voltage: float = 0.0
    max_voltage: float = 5.0
    feedforward: bool = True
    feedback: bool = True
    saturation_time: float = 0.1

    def __post_init__(self) -> None:
        fs = as_positive('sample_rate', self.sample_rate, 'Hz')
        ValveModel(self.model_gain, self.model_pole)
        as_nonnegative('proportional_gain', self.proportional_gain, 'V/V')
        as_nonnegative('derivative_gain', self.derivative_gain, 'V s/V')
        if self.error_units not in ERROR_UNITS:
            raise ParameterError(
                f'error_units must be one of {", ".join(ERROR_UNITS)}, got {self.error_units!r}'
            )
        as_positive('sensor_sensitivity', self.sensor_sensitivity, 'V/Pa')
        fc = as_nonnegative('derivative_cutoff', self.derivative_cutoff, 'Hz')
        if fc >= fs / 2:
            raise ParameterError(
                f'derivative_cutoff {fc:g} Hz must be below Nyquist {fs / 2:g} Hz'
            )
        lo = as_finite('min_voltage', self.min_voltage, 'V')
        hi = as_finite('max_voltage', self.max_voltage, 'V')
        bias = as_finite('bias_voltage', self.bias_voltage, 'V')
        if not lo < hi:
            raise ParameterError(f'min_voltage ({lo} V) must be below max_voltage ({hi} V)')
        if not lo <= bias <= hi:
            raise ParameterError(f'bias_voltage must be in [{lo}, {hi}] V, got {bias} V')
        as_nonnegative('saturation_time', self.saturation_time, 's')

    @property
    def error_scale(self) -> float:
        """Factor from a pressure error in Pa to the units of Eq. (15)."""
        if self.error_units == 'sensor_volts':
            return self.sensor_sensitivity
        return 1e-3 if self.error_units == 'kilopascal' else 1.0


class PressureCompensator:
    """Feedforward G^-1 plus PD feedback, one sample at a time (Fig. 9).

    Examples
    --------
    >>> comp = PressureCompensator(CompensatorConfig())
    >>> comp.step(0.0, 0.0)                        # nothing to do: bias voltage
    2.5
    """

    def __init__(self, config: CompensatorConfig | None = None) -> None:
        self.config = config or CompensatorConfig()
        c = self.config
        self._ff_derivative = realisable_derivative(c.derivative_cutoff, c.sample_rate)
        self._fb_derivative = realisable_derivative(c.derivative_cutoff, c.sample_rate)
        self._apply_config(c)
        self.saturations = 0
        self.rejected = 0
        self.saturated = False
        self.feedforward_voltage = 0.0
        self.feedback_voltage = 0.0
        self.output = c.bias_voltage

    def _apply_config(self, c: CompensatorConfig) -> None:
        self._inv_gain = 1.0 / c.model_gain
        self._pole = c.model_pole
        self._scale = c.error_scale
        self._kp = c.proportional_gain if c.feedback else 0.0
        self._kd = c.derivative_gain if c.feedback else 0.0
        self._ff = c.feedforward
        self._bias, self._lo, self._hi = c.bias_voltage, c.min_voltage, c.max_voltage

    def reconfigure(self, config: CompensatorConfig) -> None:
        """Apply new gains or limits; the derivative filters keep running if unchanged."""
        if (config.derivative_cutoff, config.sample_rate) != (
            self.config.derivative_cutoff,
            self.config.sample_rate,
        ):
            self._ff_derivative = realisable_derivative(
                config.derivative_cutoff, config.sample_rate
            )
            self._fb_derivative = realisable_derivative(
                config.derivative_cutoff, config.sample_rate
            )
        self.config = config
        self._apply_config(config)

    def reset(self, desired: float = 0.0, measured: float = 0.0) -> None:
        """Restart the derivatives from constant inputs (bumpless start)."""
        self._ff_derivative.reset(desired, 0.0)
        self._fb_derivative.reset(self._scale * (desired - measured), 0.0)
        self.feedforward_voltage = 0.0
        self.feedback_voltage = 0.0
        self.output = self._bias
        self.saturated = False

    def get_state(self) -> list[float]:
        """States of the feedforward and the feedback derivative filters.

        (:class:`~pneutdc_common.state.Stateful`)
        """
        return concat_state((self._ff_derivative, self._fb_derivative))

    def set_state(self, values: Sequence[float]) -> None:
        """Set the state from :meth:`get_state`'s layout."""
        split_state((self._ff_derivative, self._fb_derivative), values)

    def hold(self) -> float:
        """Output the bias voltage (the passive, safe command)."""
        self.output = self._bias
        self.saturated = False
        return self._bias

    def step(self, desired: float, measured: float) -> float:
        """Valve voltage for one sample.

        Parameters
        ----------
        desired : float
            Desired dynamic chamber pressure d [Pa] (the TDC output).
        measured : float
            Measured dynamic chamber pressure p [Pa].

        Returns
        -------
        float
            Valve command [V], inside [min_voltage, max_voltage].
        """
        if not (math.isfinite(desired) and math.isfinite(measured)):
            self.rejected += 1
            return self.hold()
        ff = 0.0
        d_rate = self._ff_derivative.step(desired)
        if self._ff:
            ff = (d_rate + self._pole * desired) * self._inv_gain
        error = self._scale * (desired - measured)
        e_rate = self._fb_derivative.step(error)
        fb = self._kp * error + self._kd * e_rate
        volts = self._bias + ff + fb
        self.saturated = True
        if volts > self._hi:
            volts = self._hi
        elif volts < self._lo:
            volts = self._lo
        else:
            self.saturated = False
        if self.saturated:
            self.saturations += 1
        self.feedforward_voltage = ff
        self.feedback_voltage = fb
        self.output = volts
        return volts
