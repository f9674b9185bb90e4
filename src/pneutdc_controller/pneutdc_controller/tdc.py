"""Time delay control of the isolator (Section 2.2, Eqs. 4-10), one sample at a time.

Eq. (8) with the isolator's state x = [x_p, x_p'] (Eq. 9):

    u(t) = u(t-L) + b * ( -x_p''(t-L) - wm^2 x_p(t) - 2 zeta wm x_p'(t) + Bm r(t) )

u is the dynamic chamber pressure to supply [Pa]; b is the second element of Bc+ (the
tuning gain, paper's b_c+); wm = 2 pi fm and zeta define the reference model
x'' = -wm^2 x - 2 zeta wm x' + Bm r (Eq. 5); L is a whole number of samples >= 1.

**Decision D3** (``docs/design.md``): with ``delayed_input='measured'`` (default) u(t-L) is
the chamber pressure *measured* at t-L, paired with the acceleration measured at the same
instant; with ``'commanded'`` it is the controller's own output L samples ago (the textbook
form). With the 13 ms residual actuator delay only ``'measured'`` is stable at b = 35 000
(see :mod:`pneutdc_analysis.stability` and ``docs/design.md``).

Enable/disable is bumpless: the output is ``alpha * u`` with ``alpha`` ramped linearly between 0
and 1 over ``ramp_time``, so switching on while the table runs starts from the passive
operating point (zero dynamic pressure) and switching off returns to it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
import math
import time

from pneutdc_common.errors import ParameterError
from pneutdc_common.safety import Clock, FaultLatch
from pneutdc_common.validation import as_finite, as_int_at_least, as_nonnegative, as_positive

__all__ = ['DELAYED_INPUTS', 'TdcConfig', 'TimeDelayController']

#: Sources of u(t-L) in Eq. (9).
DELAYED_INPUTS = ('measured', 'commanded')


@dataclass(frozen=True)
class TdcConfig:
    """Configuration of the time delay controller.

    Parameters
    ----------
    gain : float
        b, second element of Bc+ [Pa s^2/m]. Eq. (10) bounds it by m/Ap (34 551 for Table 1;
        the paper prints 39 714); the experiment used 35 000 (Eq. 18). Must lie in
        (0, 2 m/Ap); above m/Ap it is accepted with a warning (:attr:`warnings`).
    reference_frequency : float
        fm of the reference model [Hz] (0.5).
    reference_damping : float
        zeta of the reference model [-] (1, critical).
    delay_samples : int
        L in samples (1).
    delayed_input : {'measured', 'commanded'}
        Source of u(t-L), see the module notes.
    command_gain : float
        Second element of Bm [1/s^2]; NaN (default) means wm^2, so that r is a displacement
        set-point the payload settles to.
    output_limit : float
        |u| is clamped to this [Pa].
    ramp_time : float
        Bumpless enable/disable ramp [s]; 0 switches at once.
    divergence_accel : float
        |payload acceleration| that counts as diverging [m/s^2] (50x the payload's motion on
        a VC-A floor).
    divergence_time : float
        Averaging time of the divergence detector [s]; 0 disables it. The largest of
        |accel|/``divergence_accel``, |output - measured pressure|/``windup_margin`` (the
        actuator no longer follows) and |output|/``output_limit`` is averaged in mean square
        over this time; above 1, the controller trips off at once.
    windup_margin : float
        Largest normal distance of the demand from the measured pressure [Pa] (a few Pa on a
        VC-A floor; 500 Pa leaves two orders of magnitude). With
        ``delayed_input='commanded'`` the stored past command is also kept within it, so a
        saturated valve cannot wind the recursion up (with ``'measured'`` the history *is*
        the measured pressure: no windup by design).
    sample_rate : float
        [Hz].
    payload_mass, piston_area : float
        The controller's knowledge of m [kg] and Ap [m^2], used only for the bound on b.
    """

    gain: float = 35000.0
    reference_frequency: float = 0.5
    reference_damping: float = 1.0
    delay_samples: int = 1
    delayed_input: str = 'measured'
    command_gain: float = math.nan
    output_limit: float = 5000.0
    ramp_time: float = 0.1
    divergence_accel: float = 0.1
    divergence_time: float = 0.05
    windup_margin: float = 500.0
    sample_rate: float = 1000.0
    payload_mass: float = 87.0
    piston_area: float = 2.518e-3
    warnings: tuple[str, ...] = field(default=(), compare=False)

    def __post_init__(self) -> None:
        fs = as_positive('sample_rate', self.sample_rate, 'Hz')
        m = as_positive('payload_mass', self.payload_mass, 'kg')
        ap = as_positive('piston_area', self.piston_area, 'm^2')
        bound = m / ap
        b = as_finite('gain', self.gain, 'Pa s^2/m')
        if not 0.0 < b < 2.0 * bound:
            raise ParameterError(
                f'TDC gain b must be in (0, 2 m/Ap) = (0, {2 * bound:.0f}) Pa s^2/m for '
                f'm = {m:g} kg, Ap = {ap:g} m^2, got {b:g}'
            )
        warnings = []
        if b > bound:
            warnings.append(
                f'TDC gain b = {b:g} exceeds m/Ap = {bound:.0f} (Eq. 10): expect less margin'
            )
        object.__setattr__(self, 'warnings', tuple(warnings))
        fm = as_positive('reference_frequency', self.reference_frequency, 'Hz')
        if fm >= fs / 2:
            raise ParameterError(f'reference_frequency {fm:g} Hz must be below Nyquist')
        as_nonnegative('reference_damping', self.reference_damping)
        as_int_at_least('delay_samples', self.delay_samples, 1, 'samples')
        if self.delayed_input not in DELAYED_INPUTS:
            raise ParameterError(
                f'delayed_input must be one of {", ".join(DELAYED_INPUTS)}, '
                f'got {self.delayed_input!r}'
            )
        if not math.isnan(self.command_gain):
            as_finite('command_gain', self.command_gain, '1/s^2')
        as_positive('output_limit', self.output_limit, 'Pa')
        as_nonnegative('ramp_time', self.ramp_time, 's')
        as_positive('divergence_accel', self.divergence_accel, 'm/s^2')
        as_nonnegative('divergence_time', self.divergence_time, 's')
        as_positive('windup_margin', self.windup_margin, 'Pa')

    @property
    def mass_per_area(self) -> float:
        """m/Ap, the bound of Eq. (10) from the configured mass and area [Pa s^2/m]."""
        return self.payload_mass / self.piston_area

    @property
    def reference_omega(self) -> float:
        """Wm = 2 pi fm [rad/s]."""
        return 2.0 * math.pi * self.reference_frequency


class TimeDelayController:
    """Eq. (9), stepped at the sample rate, with bumpless enable/disable and output limit.

    Examples
    --------
    >>> tdc = TimeDelayController(TdcConfig(ramp_time=0.0))
    >>> tdc.enable()
    >>> tdc.step(1e-6, 0.0, 0.0, 0.0)             # displacement 1 um -> restoring pressure
    -0.3454...
    """

    def __init__(self, config: TdcConfig | None = None, clock: Clock = time.monotonic) -> None:
        self.config = config or TdcConfig()
        self._apply_config(self.config)
        n = self.config.delay_samples
        self._accel_hist = [0.0] * n
        self._input_hist = [0.0] * n
        self._slot = 0
        self._alpha = 0.0
        self._target = 0.0
        self.limited = 0
        self.output = 0.0
        #: The one trip path: divergence found here, stale or silent input found by the
        #: node, every trip is latched and recorded here until :meth:`enable`.
        self.latch = FaultLatch(clock)
        self._div_ms = 0.0
        self._refill = False

    def _apply_config(self, config: TdcConfig) -> None:
        wm = config.reference_omega
        self._b = config.gain
        self._wm2 = wm * wm
        self._two_zeta_wm = 2.0 * config.reference_damping * wm
        self._bm = self._wm2 if math.isnan(config.command_gain) else config.command_gain
        self._limit = config.output_limit
        self._measured = config.delayed_input == 'measured'
        n_ramp = config.ramp_time * config.sample_rate
        self._ramp_step = 1.0 if n_ramp < 1.0 else 1.0 / n_ramp
        self._div_accel = config.divergence_accel
        self._div_samples = int(round(config.divergence_time * config.sample_rate))
        self._div_weight = 1.0 / max(1, self._div_samples)
        self._margin = config.windup_margin

    def reconfigure(self, config: TdcConfig) -> None:
        """Apply a new configuration without losing the running state.

        Changing ``delay_samples`` restarts the delay line from the current values.
        """
        if config.delay_samples != self.config.delay_samples:
            n = config.delay_samples
            last = (self._accel_hist[self._slot - 1], self._input_hist[self._slot - 1])
            self._accel_hist = [last[0]] * n
            self._input_hist = [last[1]] * n
            self._slot = 0
        self.config = config
        self._apply_config(config)

    @property
    def enabled(self) -> bool:
        """True when switched on (the output may still be ramping)."""
        return self._target == 1.0

    @property
    def active(self) -> bool:
        """True while the output is not identically zero (on, or ramping off)."""
        return self._alpha > 0.0 or self._target == 1.0

    @property
    def blend(self) -> float:
        """Current ramp factor alpha in [0, 1]."""
        return self._alpha

    @property
    def fault(self) -> str | None:
        """Why the controller tripped off (None when it did not, or since :meth:`enable`)."""
        return self.latch.fault

    def enable(self, immediately: bool = False) -> None:
        """Switch on (clearing a fault); the output ramps in over ``ramp_time`` or at once."""
        if self.latch.clear() is not None:
            self._refill = True  # the delay line holds samples from before: start afresh
        self._div_ms = 0.0
        self._target = 1.0
        if immediately:
            self._alpha = 1.0

    def trip(self, reason: str, immediately: bool = False, stamp_ns: int | None = None) -> None:
        """Switch off because of a fault; it stays off until :meth:`enable`.

        The output ramps to zero (at once when ``immediately``, as for divergence).
        """
        self.latch.trip(reason, stamp_ns)
        self.disable(immediately)

    def disable(self, immediately: bool = False) -> None:
        """Switch off; the output ramps to zero over ``ramp_time`` (at once if asked)."""
        self._target = 0.0
        if immediately:
            self._alpha = 0.0

    def reset(self) -> None:
        """Clear the delay line and switch off at once."""
        n = self.config.delay_samples
        self._accel_hist = [0.0] * n
        self._input_hist = [0.0] * n
        self._slot = 0
        self._alpha = 0.0
        self._target = 0.0
        self.output = 0.0

    def get_state(self) -> list[float]:
        """The delay line, oldest first: L accelerations [m/s^2], then L inputs [Pa].

        (:class:`~pneutdc_common.state.Stateful`)
        """
        n = len(self._accel_hist)
        order = [(self._slot + i) % n for i in range(n)]
        return [self._accel_hist[i] for i in order] + [self._input_hist[i] for i in order]

    def set_state(self, values: Sequence[float]) -> None:
        """Set the delay line from :meth:`get_state`'s layout."""
        n = len(self._accel_hist)
        if len(values) != 2 * n:
            raise ValueError(f'{2 * n} state values expected, got {len(values)}')
        self._accel_hist = [float(v) for v in values[:n]]
        self._input_hist = [float(v) for v in values[n:]]
        self._slot = 0

    def step(
        self,
        displacement: float,
        velocity: float,
        accel: float,
        pressure: float,
        reference: float = 0.0,
    ) -> float:
        """Compute the chamber pressure to supply now, Eq. (9).

        Parameters
        ----------
        displacement, velocity : float
            State estimate x_p(t) [m], x_p'(t) [m/s].
        accel : float
            Payload acceleration at t [m/s^2], stored for use at t + L.
        pressure : float
            Chamber pressure measured at t [Pa], paired with ``accel`` (used at t + L when
            ``delayed_input='measured'``).
        reference : float
            Command r(t) (a displacement set-point [m] with the default ``command_gain``).

        Returns
        -------
        float
            Desired dynamic chamber pressure [Pa].
        """
        if self._refill:
            self._refill = False
            n = len(self._accel_hist)
            self._accel_hist = [accel] * n
            self._input_hist = [pressure] * n
            self._slot = slot = 0
        slot = self._slot
        accel_then = self._accel_hist[slot]
        input_then = self._input_hist[slot]
        u = input_then + self._b * (
            -accel_then
            - self._wm2 * displacement
            - self._two_zeta_wm * velocity
            + self._bm * reference
        )
        alpha = self._alpha
        if alpha != self._target:
            alpha = (
                min(1.0, alpha + self._ramp_step)
                if self._target
                else max(0.0, alpha - self._ramp_step)
            )
            self._alpha = alpha
        out = alpha * u
        if out > self._limit:
            out = self._limit
            self.limited += 1
        elif out < -self._limit:
            out = -self._limit
            self.limited += 1
        # Divergence: the payload shaking, the demand at its limit, or the demand running away
        # from the measured pressure (the actuator no longer follows). Their largest ratio to
        # its limit is averaged in mean square over divergence_time, so an oscillation that
        # crosses zero is caught as surely as a steady drift; above 1 the controller trips.
        # (u before the ramp: while ramping, alpha u is meant to leave the measured pressure)
        gap = (u if u < self._limit and u > -self._limit else out) - pressure
        runaway = abs(gap) >= self._margin
        if self._div_samples and alpha > 0.0:
            r = max(abs(accel) / self._div_accel, abs(gap) / self._margin, abs(out) / self._limit)
            w = self._div_weight
            self._div_ms = (1.0 - w) * self._div_ms + w * r * r
            if self._div_ms > 1.0:
                self.trip(
                    f'divergence: over the last {self.config.divergence_time:g} s the rms of '
                    f'|payload acceleration|/{self._div_accel:g} m/s^2, |demand - measured '
                    f'pressure|/{self._margin:g} Pa and |demand|/{self._limit:g} Pa exceeded 1 '
                    f'(now {abs(accel):.3g} m/s^2, {gap:.4g} Pa, {out:.4g} Pa)',
                    immediately=True,
                )
        self._accel_hist[slot] = accel
        if self._measured:
            self._input_hist[slot] = pressure
        elif runaway:  # back-calculation: the stored command stays near the measured pressure
            self._input_hist[slot] = pressure + (self._margin if out > pressure else -self._margin)
        else:
            self._input_hist[slot] = out
        self._slot = slot + 1 if slot + 1 < len(self._accel_hist) else 0
        self.output = out
        return out
