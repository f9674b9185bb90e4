"""Time-domain figure of the paper's Fig. 18: how fast the resonance dies after TDC is on."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from pneutdc_common.errors import RecordError

__all__ = ['TransientResult', 'resonance_settling']


@dataclass(frozen=True)
class TransientResult:
    """Settling of the resonant payload motion after TDC is switched on.

    Attributes
    ----------
    settle_time : float
        Time after switch-on until the resonance-band envelope first falls below
        ``active + fraction * (passive - active)`` [s]; NaN if it never does.
    residual_ratio : float
        Envelope rms from 3 s to 8 s after switch-on over the active level: about 1 when the
        resonance has died out by 3 s.
    passive_level, active_level : float
        Median envelope before switch-on and from 10 s after it to the end [m/s^2].
    envelope_time, envelope : numpy.ndarray
        Sliding-window rms of the band-passed acceleration, for plots.
    """

    settle_time: float
    residual_ratio: float
    passive_level: float
    active_level: float
    envelope_time: np.ndarray
    envelope: np.ndarray

    def to_dict(self) -> dict[str, float | None]:
        """JSON-friendly summary."""
        return {
            'settle_time': self.settle_time,
            'residual_ratio_3-8s': self.residual_ratio,
            'passive_level': self.passive_level,
            'active_level': self.active_level,
            'reduction': self.passive_level / self.active_level if self.active_level else None,
        }


def resonance_settling(
    time: np.ndarray,
    payload_accel: np.ndarray,
    switch_on: float,
    sample_rate: float,
    band: tuple[float, float] = (1.5, 5.0),
    window: float = 0.5,
    fraction: float = 0.1,
) -> TransientResult:
    """Measure how long the passive resonance takes to die out once TDC is on (Fig. 18).

    The payload acceleration is band-passed around the passive resonance (4th-order
    Butterworth, zero-phase), its rms is taken over sliding ``window`` seconds (the window
    ending at the reported time), and the settle time is the first instant after
    ``switch_on`` at which the envelope falls below ``active + fraction (passive - active)``.
    Under random excitation the envelope of the active table fluctuates about its level, so
    "stays below for good" would measure the fluctuations, not the transient;
    :attr:`TransientResult.residual_ratio` checks that it stays down.

    Parameters
    ----------
    time, payload_accel : numpy.ndarray
        Record [s, m/s^2].
    switch_on : float
        Time TDC was enabled [s].
    sample_rate : float
        [Hz].
    band : (float, float)
        Pass band around the resonance [Hz] (2.5 Hz for Table 1).
    window : float
        Envelope window [s].
    fraction : float
        Part of the passive-to-active drop still left at "settled".
    """
    t = np.asarray(time, dtype=float)
    x = np.asarray(payload_accel, dtype=float)
    if t.size != x.size:
        raise RecordError('time and acceleration differ in length')
    if not t[0] + 2 * window < switch_on < t[-1] - 10.0:
        raise RecordError(
            f'switch-on at {switch_on} s needs passive record before it and >= 10 s after it '
            f'(record {t[0]:.1f}-{t[-1]:.1f} s)'
        )
    sos = signal.butter(4, band, btype='bandpass', fs=sample_rate, output='sos')
    y = signal.sosfiltfilt(sos, x)
    n = max(1, int(round(window * sample_rate)))
    power = np.convolve(y * y, np.ones(n) / n, mode='valid')
    env = np.sqrt(power)
    env_t = t[: env.size] + window  # window ends at this time (causal reading)
    passive = float(np.median(env[env_t < switch_on]))
    active = float(np.median(env[env_t > switch_on + 10.0]))
    threshold = active + fraction * (passive - active)
    after = np.flatnonzero((env_t > switch_on) & (env < threshold))
    settle = float(env_t[after[0]] - switch_on) if after.size else float('nan')
    late = (env_t > switch_on + 3.0) & (env_t <= switch_on + 8.0)
    residual = float(np.sqrt(np.mean(env[late] ** 2)) / active) if active > 0 else float('nan')
    return TransientResult(settle, residual, passive, active, env_t, env)
