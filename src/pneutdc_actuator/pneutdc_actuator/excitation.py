"""Excitation of the valve-tube-chamber for identification (Section 3.2, Figs. 6-8, 10).

The paper identified its actuator by driving the valve with a random voltage about the bias
(31.3 mV rms, Fig. 8), estimating FRF_VP = G_VP / G_VV (Eq. 13) and fitting the first-order
model of Eq. (14); it then checked the compensated actuator with a random *desired pressure*
(1.6, 8 and 80 Pa rms, FRF_DP of Eq. 16, Figs. 10-12). This module is the ROS-free core of
the ``valve_excitation`` node that produces those records on a running rig:

* :func:`excitation_signal` builds the deviation from the idle command, sample by sample:
  band-limited random (flat spectrum, random phases, rms set exactly, periodic over the
  record), a stepped sine (log-spaced frequencies, a whole number of cycles per step) or a
  logarithmic sweep, faded in and out by a raised cosine;
* :class:`ExcitationRun` is the safety state machine that turns a sample stamp into the
  command for that sample: the idle command (valve bias voltage, or no demand) before the
  start, during the lead-in and after the end; the signal in between, clamped to the valve
  range; the idle command for ever once :meth:`ExcitationRun.stop` was called (a
  ``/diagnostics`` ERROR, the TDC switched on, Ctrl-C, a pressure excursion). Nothing
  re-arms by itself: a new run needs a new object (the node builds one on activation).

Time is the stamp of the pressure sample being answered, so a lockstep graph is
deterministic and a rig follows its DAQ clock; no wall clock is involved.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from pneutdc_common.errors import ParameterError
from pneutdc_common.validation import as_finite, as_nonnegative, as_positive

__all__ = [
    'EXCITATION_SIGNALS',
    'EXCITATION_STATES',
    'EXCITATION_TARGETS',
    'PAPER_VOLTAGE_RMS',
    'ExcitationConfig',
    'ExcitationRun',
    'excitation_signal',
    'stepped_sine_frequencies',
]

#: The paper's random valve voltage, rms about the bias [V] (Fig. 8).
PAPER_VOLTAGE_RMS = 3.13e-2
#: Signal shapes.
EXCITATION_SIGNALS = ('random', 'stepped_sine', 'sweep')
#: What is excited: the valve voltage (FRF_VP, Eq. 13) or the compensator's desired pressure
#: (FRF_DP, Eq. 16).
EXCITATION_TARGETS = ('valve', 'pressure_demand')
#: States of :class:`ExcitationRun`.
EXCITATION_STATES = ('idle', 'lead_in', 'exciting', 'done', 'stopped')


@dataclass(frozen=True)
class ExcitationConfig:
    """What to excite and how.

    Parameters
    ----------
    sample_rate : float
        Samples per second of the pressure samples the commands answer [Hz].
    signal : {'random', 'stepped_sine', 'sweep'}
        Shape of the excitation.
    target : {'valve', 'pressure_demand'}
        ``valve``: the deviation is a voltage added to ``bias_voltage`` [V];
        ``pressure_demand``: it is a desired dynamic pressure for the compensator [Pa].
    amplitude : float
        rms of the deviation over the excitation, tapers included: [V] for the valve (the
        paper: 31.3 mV), [Pa] for a desired pressure (the paper: 1.6, 8 and 80 Pa).
    band_low, band_high : float
        Band of the random signal, or the first and last frequency of the stepped sine and
        the sweep [Hz]; 0 < band_low < band_high < sample_rate / 2.
    duration : float
        Length of the excitation [s]; the random signal needs band_low * duration >= 1 (one
        frequency bin in the band at least).
    lead_in : float
        Idle time between the start and the excitation [s] (the record of the idle command).
    taper : float
        Raised-cosine fade in and out [s] (at most half the duration).
    steps : int
        Frequencies of the stepped sine.
    seed : int
        Seed of the random phases.
    bias_voltage, min_voltage, max_voltage : float
        The valve's idle command and range [V]; a valve excitation whose peak would leave
        the range is refused.
    """

    sample_rate: float = 1000.0
    signal: str = 'random'
    target: str = 'valve'
    amplitude: float = PAPER_VOLTAGE_RMS
    band_low: float = 0.05
    band_high: float = 50.0
    duration: float = 200.0
    lead_in: float = 2.0
    taper: float = 1.0
    steps: int = 24
    seed: int = 0
    bias_voltage: float = 2.5
    min_voltage: float = 0.0
    max_voltage: float = 5.0

    def __post_init__(self) -> None:
        fs = as_positive('sample_rate', self.sample_rate, 'Hz')
        if self.signal not in EXCITATION_SIGNALS:
            raise ParameterError(
                f'signal must be one of {", ".join(EXCITATION_SIGNALS)}, got {self.signal!r}'
            )
        if self.target not in EXCITATION_TARGETS:
            raise ParameterError(
                f'target must be one of {", ".join(EXCITATION_TARGETS)}, got {self.target!r}'
            )
        unit = 'V' if self.target == 'valve' else 'Pa'
        as_nonnegative('amplitude', self.amplitude, unit)
        lo = as_positive('band_low', self.band_low, 'Hz')
        hi = as_positive('band_high', self.band_high, 'Hz')
        if not lo < hi < fs / 2:
            raise ParameterError(
                f'the band must satisfy 0 < band_low < band_high < sample_rate/2 = {fs / 2:g} '
                f'Hz, got {lo:g}-{hi:g} Hz'
            )
        duration = as_positive('duration', self.duration, 's')
        if self.signal == 'random' and lo * duration < 1.0:
            raise ParameterError(
                f'a random excitation of {duration:g} s has no frequency bin at or below '
                f'band_low = {lo:g} Hz: make duration >= 1/band_low = {1 / lo:g} s'
            )
        as_nonnegative('lead_in', self.lead_in, 's')
        taper = as_nonnegative('taper', self.taper, 's')
        if taper > duration / 2:
            raise ParameterError(
                f'taper ({taper:g} s) must be at most half the duration ({duration:g} s)'
            )
        if int(self.steps) != self.steps or self.steps < 1:
            raise ParameterError(f'steps must be a whole number >= 1, got {self.steps!r}')
        bias = as_finite('bias_voltage', self.bias_voltage, 'V')
        vmin = as_finite('min_voltage', self.min_voltage, 'V')
        vmax = as_finite('max_voltage', self.max_voltage, 'V')
        if not vmin <= bias <= vmax or not vmin < vmax:
            raise ParameterError(
                f'the valve range must hold the bias: min_voltage {vmin:g} <= bias_voltage '
                f'{bias:g} <= max_voltage {vmax:g} V, with min < max'
            )

    @property
    def period_ns(self) -> int:
        """Sample period [ns]."""
        return int(round(1e9 / self.sample_rate))

    @property
    def idle(self) -> float:
        """The idle command: the bias voltage [V], or no desired pressure (0 Pa)."""
        return self.bias_voltage if self.target == 'valve' else 0.0

    @property
    def unit(self) -> str:
        """Unit of the command ('V' or 'Pa')."""
        return 'V' if self.target == 'valve' else 'Pa'


def stepped_sine_frequencies(config: ExcitationConfig) -> np.ndarray:
    """Frequencies of the stepped sine [Hz]: log-spaced, a whole number of cycles per step.

    Each of the ``steps`` steps lasts duration / steps; its frequency is rounded to a whole
    number of cycles (at least one) in that time, and repeated frequencies are dropped.

    Examples
    --------
    >>> cfg = ExcitationConfig(signal='stepped_sine', band_low=1.0, band_high=10.0,
    ...                        duration=4.0, steps=4, taper=0.0)
    >>> stepped_sine_frequencies(cfg).tolist()
    [1.0, 2.0, 5.0, 10.0]
    """
    step = config.duration / int(config.steps)
    wanted = np.geomspace(config.band_low, config.band_high, int(config.steps))
    cycles = np.maximum(1.0, np.round(wanted * step))
    return np.unique(cycles) / step


def _taper(n: int, n_taper: int) -> np.ndarray:
    window = np.ones(n)
    if n_taper > 0:
        ramp = 0.5 - 0.5 * np.cos(np.pi * (np.arange(n_taper) + 0.5) / n_taper)
        window[:n_taper] = ramp
        window[n - n_taper :] = ramp[::-1]
    return window


def excitation_signal(config: ExcitationConfig) -> np.ndarray:
    """The deviation from the idle command for each sample of the excitation.

    Parameters
    ----------
    config : ExcitationConfig
        Signal, band, amplitude, duration, taper, seed.

    Returns
    -------
    numpy.ndarray
        round(duration * sample_rate) values [V or Pa], rms exactly ``amplitude`` over the
        whole excitation (tapers included).

    Notes
    -----
    *random*: every FFT bin of the record inside [band_low, band_high] gets the same
    magnitude and a uniformly random phase (seeded), the others zero; the inverse FFT is a
    periodic record with a flat spectrum in the band, as the paper's random voltage of Fig. 8
    (and the H1 estimate of Eq. 13 wants). *stepped_sine*: :func:`stepped_sine_frequencies`,
    each sine starting and ending at zero. *sweep*: a logarithmic chirp from band_low to
    band_high. Each is then faded in and out (raised cosine, ``taper`` seconds) and scaled
    to the rms.

    Examples
    --------
    >>> x = excitation_signal(ExcitationConfig(duration=40.0))
    >>> x.size, round(float(np.sqrt(np.mean(x**2))), 6)
    (40000, 0.0313)
    """
    fs = float(config.sample_rate)
    n = int(round(config.duration * fs))
    t = np.arange(n) / fs
    if config.signal == 'random':
        rng = np.random.default_rng(int(config.seed))
        freqs = np.fft.rfftfreq(n, 1.0 / fs)
        spectrum = np.zeros(freqs.size, dtype=complex)
        band = (freqs >= config.band_low) & (freqs <= config.band_high)
        spectrum[band] = np.exp(2j * np.pi * rng.random(int(band.sum())))
        x = np.fft.irfft(spectrum, n)
    elif config.signal == 'stepped_sine':
        x = np.zeros(n)
        freqs = stepped_sine_frequencies(config)
        edges = np.round(np.linspace(0, n, freqs.size + 1)).astype(int)
        for f, a, b in zip(freqs, edges[:-1], edges[1:], strict=True):
            x[a:b] = np.sin(2 * np.pi * f * (t[a:b] - t[a]))
    else:
        from scipy.signal import chirp

        x = chirp(t, config.band_low, config.duration, config.band_high, method='logarithmic')
    x = x * _taper(n, int(round(config.taper * fs)))
    rms = float(np.sqrt(np.mean(x * x)))
    if rms == 0.0:
        return np.zeros(n)
    return x * (config.amplitude / rms)


class ExcitationRun:
    """One excitation, answered sample by sample: the command for each stamp.

    Parameters
    ----------
    config : ExcitationConfig
        The excitation.
    max_gap : float
        A stamp further ahead of the newest one than this [s] stops the run (a restarted
        DAQ, a forged stamp): the excitation would otherwise jump.
    pressure_limit : float
        The run stops when the measured chamber pressure moves further than this from its
        value at the start [Pa] (0: no limit): a bias voltage that does not quite hold P0
        lets an integrating valve drift.

    Notes
    -----
    States (:data:`EXCITATION_STATES`): ``idle`` until :meth:`start`; ``lead_in`` for
    ``lead_in`` seconds after the first stamp; ``exciting``; ``done`` after the last
    excitation sample; ``stopped`` after :meth:`stop`, for ever (latched; ``reason`` says
    why). Every state but ``exciting`` answers with the idle command. A valve command is
    clamped to [min_voltage, max_voltage] (counted in ``clamped``) and is never NaN.

    Examples
    --------
    >>> run = ExcitationRun(ExcitationConfig(duration=20.0, lead_in=1.0), max_gap=10.0)
    >>> run.command(0)                        # not started: the bias voltage
    2.5
    >>> run.start(0)
    >>> run.command(0), run.state
    (2.5, 'lead_in')
    >>> v = run.command(5_000_000_000); run.state
    'exciting'
    >>> run.stop('diagnostics ERROR from /plant_sim'); run.command(6_000_000_000), run.state
    (2.5, 'stopped')
    """

    def __init__(
        self, config: ExcitationConfig, max_gap: float = 1.0, pressure_limit: float = 0.0
    ) -> None:
        self.config = config
        self.signal = excitation_signal(config)
        self.max_gap_ns = int(round(as_positive('max_gap', max_gap, 's') * 1e9))
        self.pressure_limit = as_nonnegative('pressure_limit', pressure_limit, 'Pa')
        self._period = config.period_ns
        self._lead = int(round(config.lead_in * config.sample_rate))
        self._idle = config.idle
        if config.target == 'valve':
            peak_hi = config.bias_voltage + float(self.signal.max(initial=0.0))
            peak_lo = config.bias_voltage + float(self.signal.min(initial=0.0))
            if peak_hi > config.max_voltage or peak_lo < config.min_voltage:
                raise ParameterError(
                    f'the excitation reaches {peak_lo:.4g}..{peak_hi:.4g} V, outside the valve '
                    f'range {config.min_voltage:g}..{config.max_voltage:g} V: lower the '
                    f'amplitude ({config.amplitude:g} V rms) or move the bias'
                )
        self.state = 'idle'
        self.reason: str | None = None
        self.start_ns: int | None = None
        self.newest_ns: int | None = None
        self.reference_pressure: float | None = None
        self.samples_excited = 0
        self.clamped = 0
        self.rejected = 0

    @property
    def total_samples(self) -> int:
        """Samples of the excitation proper."""
        return int(self.signal.size)

    @property
    def progress(self) -> float:
        """Fraction of the excitation done (0..1)."""
        return self.samples_excited / self.total_samples if self.total_samples else 1.0

    @property
    def active(self) -> bool:
        """Started and not yet done or stopped (lead-in or exciting)."""
        return self.state in ('lead_in', 'exciting')

    def start(self, stamp_ns: int) -> None:
        """Start at the sample stamped ``stamp_ns`` (idle only; a stopped run stays stopped)."""
        if self.state != 'idle':
            return
        self.start_ns = int(stamp_ns)
        self.newest_ns = int(stamp_ns)
        self.state = 'lead_in' if self._lead > 0 else 'exciting'

    def stop(self, reason: str) -> None:
        """Stop for good: the idle command from now on (latched, the first reason kept)."""
        if self.state != 'stopped':
            self.state = 'stopped'
            self.reason = reason

    def check_pressure(self, pressure: float) -> None:
        """Watch the measured chamber pressure [Pa, any offset]; stop on an excursion."""
        if not self.active or not self.pressure_limit:
            return
        if not math.isfinite(pressure):
            self.stop('the chamber pressure is not finite')
            return
        if self.reference_pressure is None:
            self.reference_pressure = pressure
            return
        if abs(pressure - self.reference_pressure) > self.pressure_limit:
            self.stop(
                f'the chamber pressure moved {pressure - self.reference_pressure:+.0f} Pa from '
                f'its value at the start, beyond pressure_limit {self.pressure_limit:g} Pa'
            )

    def command(self, stamp_ns: int) -> float:
        """The command answering the sample stamped ``stamp_ns`` [V or Pa].

        The idle command outside the excitation, for a stamp before the newest one (counted
        in ``rejected``), and once stopped; a stamp more than ``max_gap`` ahead stops the
        run.
        """
        if self.state in ('idle', 'done', 'stopped') or self.start_ns is None:
            return self._idle
        assert self.newest_ns is not None
        if stamp_ns < self.newest_ns:
            self.rejected += 1
            return self._idle
        if stamp_ns - self.newest_ns > self.max_gap_ns:
            self.stop(
                f'the pressure stamps jumped {(stamp_ns - self.newest_ns) * 1e-9:.3f} s ahead '
                f'(more than max_gap {self.max_gap_ns * 1e-9:g} s)'
            )
            return self._idle
        self.newest_ns = stamp_ns
        k = (stamp_ns - self.start_ns + self._period // 2) // self._period - self._lead
        if k < 0:
            return self._idle
        if k >= self.signal.size:
            self.state = 'done'
            return self._idle
        self.state = 'exciting'
        self.samples_excited = int(k) + 1
        value = self._idle + float(self.signal[k])
        cfg = self.config
        if cfg.target == 'valve':
            if value > cfg.max_voltage:
                self.clamped += 1
                value = cfg.max_voltage
            elif value < cfg.min_voltage:
                self.clamped += 1
                value = cfg.min_voltage
        return value if math.isfinite(value) else self._idle
