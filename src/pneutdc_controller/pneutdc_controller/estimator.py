"""State estimator of Section 3.1: payload acceleration -> displacement, velocity, acceleration.

Only the payload acceleration is measured. The estimator

1. low-pass filters it (2nd-order Butterworth, 40 Hz) to remove noise and keep the passive
   isolation above the band of interest;
2. integrates the filtered acceleration twice with the modified integrator 1/(s + a) of
   Eq. (12), a = 2 pi 0.5 Hz, which stops an accelerometer DC offset from accumulating;
3. **Decision D4** (``docs/design.md``): passes the chamber pressure through an identical
   low-pass, so that the pair (acceleration, pressure) that Eq. (9) subtracts at t - L stays
   consistent.
   ``filter_pressure=False`` filters the acceleration only (shown unstable with the 13 ms
   actuator by :mod:`pneutdc_analysis.stability`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

from pneutdc_common.errors import ParameterError
from pneutdc_common.filters import INTEGRATOR_METHODS, butterworth_lowpass, modified_integrator
from pneutdc_common.state import Stateful, concat_state, split_state
from pneutdc_common.validation import as_int_at_least, as_nonnegative, as_positive

__all__ = ['EstimatorConfig', 'StateEstimate', 'StateEstimator']


class StateEstimate(NamedTuple):
    """Estimated payload state at one sample (SI units).

    Attributes
    ----------
    displacement : float
        x_p estimate [m] (modified integration twice).
    velocity : float
        x_p' estimate [m/s] (modified integration once).
    accel : float
        Filtered payload acceleration x_p'' [m/s^2].
    pressure : float
        Filtered dynamic chamber pressure [Pa] (the pressure itself if not filtered).
    """

    displacement: float
    velocity: float
    accel: float
    pressure: float


@dataclass(frozen=True)
class EstimatorConfig:
    """Configuration of the state estimator.

    Parameters
    ----------
    sample_rate : float
        [Hz].
    lowpass_cutoff : float
        Butterworth cut-off [Hz]; 0 disables the low-pass.
    lowpass_order : int
        Butterworth order (2 in the paper).
    integrator_corner : float
        a / 2 pi of Eq. (12) [Hz]; 0 gives ideal integration.
    integrator_method : str
        Discretisation of the integrators ('bilinear', 'backward_diff', 'zoh').
    filter_pressure : bool
        Apply the same low-pass to the chamber pressure (default, see the module notes).
    """

    sample_rate: float = 1000.0
    lowpass_cutoff: float = 40.0
    lowpass_order: int = 2
    integrator_corner: float = 0.5
    integrator_method: str = 'bilinear'
    filter_pressure: bool = True

    def __post_init__(self) -> None:
        fs = as_positive('sample_rate', self.sample_rate, 'Hz')
        fc = as_nonnegative('lowpass_cutoff', self.lowpass_cutoff, 'Hz')
        if fc >= fs / 2:
            raise ParameterError(
                f'lowpass_cutoff {fc:g} Hz must be below the Nyquist frequency {fs / 2:g} Hz'
            )
        as_int_at_least('lowpass_order', self.lowpass_order, 1)
        corner = as_nonnegative('integrator_corner', self.integrator_corner, 'Hz')
        if corner >= fs / 2:
            raise ParameterError(
                f'integrator_corner {corner:g} Hz must be below the Nyquist frequency'
            )
        if self.integrator_method not in INTEGRATOR_METHODS:
            raise ParameterError(
                f'integrator_method must be one of {", ".join(INTEGRATOR_METHODS)}, '
                f'got {self.integrator_method!r}'
            )


class _Identity:
    """A filter that passes its input through (no state)."""

    def step(self, x: float) -> float:
        return x

    def reset(self, value: float = 0.0) -> None:
        pass

    def get_state(self) -> list[float]:
        return []

    def set_state(self, values: Sequence[float]) -> None:
        if len(values):
            raise ValueError('a pass-through filter has no state')


class StateEstimator:
    """Low-pass + modified integration, one sample at a time (Section 3.1, Eq. 12).

    Examples
    --------
    >>> est = StateEstimator(EstimatorConfig())
    >>> e = est.step(0.0, 0.0)
    >>> e.displacement, e.velocity
    (0.0, 0.0)
    """

    def __init__(self, config: EstimatorConfig | None = None) -> None:
        self.config = config or EstimatorConfig()
        c = self.config
        self.accel_filter = (
            butterworth_lowpass(c.lowpass_cutoff, c.sample_rate, c.lowpass_order)
            if c.lowpass_cutoff
            else _Identity()
        )
        self.pressure_filter = (
            butterworth_lowpass(c.lowpass_cutoff, c.sample_rate, c.lowpass_order)
            if c.lowpass_cutoff and c.filter_pressure
            else _Identity()
        )
        self.velocity_integrator = modified_integrator(
            c.integrator_corner, c.sample_rate, c.integrator_method
        )
        self.displacement_integrator = modified_integrator(
            c.integrator_corner, c.sample_rate, c.integrator_method
        )

    def reset(self) -> None:
        """Zero every filter and integrator."""
        self.accel_filter.reset(0.0)
        self.pressure_filter.reset(0.0)
        self.velocity_integrator.reset()
        self.displacement_integrator.reset()

    def _parts(self) -> tuple[Stateful, ...]:
        return (
            self.accel_filter,
            self.pressure_filter,
            self.velocity_integrator,
            self.displacement_integrator,
        )

    def get_state(self) -> list[float]:
        """Low-pass states (acceleration, pressure), then both integrators.

        (:class:`~pneutdc_common.state.Stateful`)
        """
        return concat_state(self._parts())

    def set_state(self, values: Sequence[float]) -> None:
        """Set the state from :meth:`get_state`'s layout."""
        split_state(self._parts(), values)

    def step(self, payload_accel: float, chamber_pressure: float) -> StateEstimate:
        """Estimate the state from one sample.

        Parameters
        ----------
        payload_accel : float
            Measured payload acceleration [m/s^2].
        chamber_pressure : float
            Measured dynamic chamber pressure [Pa].
        """
        accel = self.accel_filter.step(payload_accel)
        pressure = self.pressure_filter.step(chamber_pressure)
        velocity = self.velocity_integrator.step(accel)
        displacement = self.displacement_integrator.step(velocity)
        return StateEstimate(displacement, velocity, accel, pressure)
