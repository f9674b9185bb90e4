"""Identification of a table from its own records: valve, isolator, compensated actuator.

The paper identified its actuator and table by hand (Section 3.2, Figs. 7-12, Eqs. 13-18);
this module does the same from arrays (the bag reading is :mod:`pneutdc_analysis.identify`).
Floats and arrays in, frozen results out; no ROS, no files.

* :func:`identify_valve`: FRF_VP = G_VP / G_VV from valve voltage to chamber pressure
  (Eq. 13, H1), the first-order fit G(s) = K e^{-s tau} / (s + a) of Eq. (14) over a band,
  and tau, the delay of the phase slope (Eq. 17). Add the half sample of the feedforward's
  backward-difference derivative and tau is the *residual delay* the compensated actuator
  will show (:func:`pneutdc_plant.config.residual_delay`).
* :func:`amplitude_dependence`: K and a against the pressure rms of several records
  (Fig. 7), and the exponent n of K ~ p_rms^n.
* :func:`check_compensation`: FRF_DP = G_DP / G_DD from desired to measured pressure with
  the compensator running (Eq. 16), its delay from the phase slope (Eq. 17) and its phase
  error at low frequency (Figs. 10-12).
* :func:`identify_isolator`: the passive transmissibility (Eq. 11) fitted by
  (c s + k) / (m s^2 + c s + k) (Eqs. 2/3): f_n and the damping ratio, and with m, k and c.
* :func:`identify_mass_per_area`: A_p / m from an excitation record: the payload
  acceleration answers the chamber pressure as (A_p / m) s^2 / (s^2 + 2 zeta w_n s + w_n^2)
  (Eq. 2); the base motion, measured too, is removed by a two-input H1 estimate. m / A_p is
  the bound of Eq. (10) on b and the gain the TDC of Eq. (9) needs.
* :func:`stable_gain_range`, :func:`recommend_gain`: the stable range of b for the
  identified plant and actuator, from the project's own discrete closed-loop poles
  (:mod:`pneutdc_analysis.stability`, Eq. 10, 18), and the b to use with its margins.

Every estimate carries a 95 % confidence interval from a delete-one-block jackknife: the
record is cut into blocks, the spectra of each block are computed once, the estimate is
repeated with each block left out, and the spread of those estimates, with Student's t for
blocks - 1 degrees of freedom, gives the interval. It accounts for the correlation of
neighbouring bins and of overlapping segments, which the curvature of a least-squares fit
does not.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
import math
from typing import Any

import numpy as np
from scipy import optimize, signal, stats

from pneutdc_analysis import spectral
from pneutdc_analysis.graphvalues import GraphValues
from pneutdc_common.errors import ParameterError, RecordError

__all__ = [
    'AmplitudeDependence',
    'CompensationCheck',
    'Estimate',
    'GainRecommendation',
    'IsolatorFit',
    'MassPerArea',
    'ValveFit',
    'amplitude_dependence',
    'check_compensation',
    'fit_isolator',
    'fit_pressure_path',
    'identify_isolator',
    'identify_mass_per_area',
    'identify_valve',
    'pool',
    'recommend_gain',
    'stable_gain_range',
]

#: Standard gravity [m/s^2] (m from the static pressure: (P0 - p_atm) A_p = m g).
GRAVITY = 9.80665


@dataclass(frozen=True)
class Estimate:
    """A value with its 95 % confidence interval.

    Parameters
    ----------
    value : float
        The estimate from the whole record.
    std : float
        Jackknife standard error (NaN when the record gave too few blocks).
    low, high : float
        95 % confidence interval (NaN without a standard error).
    unit : str
        Unit of the value.

    Examples
    --------
    >>> e = Estimate.of(2.0, 0.1, 7, 'Pa')
    >>> round(e.low, 3), round(e.high, 3)
    (1.755, 2.245)
    """

    value: float
    std: float
    low: float
    high: float
    unit: str = ''

    @classmethod
    def of(cls, value: float, std: float, blocks: int, unit: str = '') -> Estimate:
        """Estimate with the t interval for ``blocks`` - 1 degrees of freedom."""
        if blocks >= 2 and math.isfinite(std):
            half = float(stats.t.ppf(0.975, blocks - 1)) * std
            return cls(float(value), float(std), float(value - half), float(value + half), unit)
        return cls(float(value), math.nan, math.nan, math.nan, unit)

    def scaled(self, factor: float, unit: str | None = None) -> Estimate:
        """The estimate times a constant (a positive ``factor`` keeps low <= high)."""
        lo, hi = sorted((self.low * factor, self.high * factor))
        return Estimate(
            self.value * factor,
            self.std * abs(factor),
            lo,
            hi,
            self.unit if unit is None else unit,
        )

    @property
    def relative(self) -> float:
        """Half-width of the interval over |value| (NaN if unknown)."""
        if not math.isfinite(self.std) or self.value == 0:
            return math.nan
        return (self.high - self.low) / 2.0 / abs(self.value)

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly form: value, std, ci95, unit."""
        return {
            'value': self.value,
            'std': _none(self.std),
            'ci95': [_none(self.low), _none(self.high)],
            'unit': self.unit,
        }


def _none(x: float) -> float | None:
    return None if not math.isfinite(x) else float(x)


# -- spectra by blocks ------------------------------------------------------------------


@dataclass(frozen=True)
class _Spectra:
    """Averaged cross spectra of several records, and how many segments went in."""

    frequency: np.ndarray
    csd: dict[tuple[str, str], np.ndarray]
    averages: int
    nperseg: int
    noverlap: int
    window: str
    sample_rate: float

    def pooled(self, others: Sequence[_Spectra]) -> _Spectra:
        """Average of these spectra weighted by their segment counts."""
        total = sum(o.averages for o in others)
        csd = {k: np.asarray(sum(o.csd[k] * o.averages for o in others)) / total for k in self.csd}
        return _Spectra(
            self.frequency,
            csd,
            total,
            self.nperseg,
            self.noverlap,
            self.window,
            self.sample_rate,
        )

    def frf(self, x: str, y: str) -> spectral.FrequencyResponse:
        """H1 from ``x`` to ``y`` (Eq. 11/13/16)."""
        return spectral.h1_from_spectra(
            self.frequency,
            self.csd[(x, x)].real,
            self.csd[(y, y)].real,
            self.csd[(x, y)],
            averages=self.averages,
            nperseg=self.nperseg,
            noverlap=self.noverlap,
            window=self.window,
            sample_rate=self.sample_rate,
        )


def _pieces(records: Mapping[str, np.ndarray], nperseg: int) -> list[tuple[int, int]]:
    """[start, stop) of the stretches where every record is finite and holds a segment.

    A NaN marks a missing sample (a message the bag lost: the loader puts the samples on
    their stamp grid), so no segment spans a gap.
    """
    n = len(next(iter(records.values())))
    ok = np.ones(n, dtype=bool)
    for v in records.values():
        ok &= np.isfinite(v)
    if ok.all():
        return [(0, n)] if n >= nperseg else []
    d = np.diff(np.concatenate(([0], ok.astype(np.int8), [0])))
    starts, stops = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    return [(int(a), int(b)) for a, b in zip(starts, stops, strict=True) if b - a >= nperseg]


def _usable(records: Mapping[str, np.ndarray], nperseg: int, noverlap: int) -> tuple[int, int]:
    """Segments that fit into the gap-free stretches of the records, and their samples."""
    pieces = _pieces(records, nperseg)
    segments = sum(spectral.segment_count(b - a, nperseg, noverlap) for a, b in pieces)
    return segments, sum(b - a for a, b in pieces)


def _spectra(
    records: Mapping[str, np.ndarray],
    pairs: Sequence[tuple[str, str]],
    sample_rate: float,
    nperseg: int,
    noverlap: int,
    window: str = 'hann',
) -> _Spectra:
    """Welch cross spectra of ``pairs`` (Hann window, means removed per segment).

    With missing samples (NaN), the spectra of each gap-free stretch long enough for a
    segment, averaged by segment count: no segment spans a gap.
    """
    n = len(next(iter(records.values())))
    pieces = _pieces(records, nperseg)
    if pieces != [(0, n)]:
        parts = [
            _spectra(
                {k: v[a:b] for k, v in records.items()},
                pairs,
                sample_rate,
                nperseg,
                noverlap,
                window,
            )  # fmt: skip
            for a, b in pieces
        ]
        if not parts:
            raise RecordError(
                f'no stretch without missing samples holds a {nperseg}-sample segment'
            )
        return parts[0].pooled(parts)
    kwargs: dict[str, Any] = dict(
        fs=sample_rate,
        window=window,
        nperseg=nperseg,
        noverlap=noverlap,
        detrend='constant',
        scaling='density',
        return_onesided=True,
    )
    csd: dict[tuple[str, str], np.ndarray] = {}
    freq = np.zeros(0)
    for a, b in pairs:
        freq, g = signal.csd(records[a], records[b], **kwargs)
        csd[(a, b)] = g
    n = len(next(iter(records.values())))
    averages = spectral.segment_count(n, nperseg, noverlap)
    return _Spectra(freq, csd, averages, nperseg, noverlap, window, float(sample_rate))


@dataclass(frozen=True)
class _Design:
    """Segment length, overlap and jackknife blocks for a record."""

    nperseg: int
    noverlap: int
    averages: int
    blocks: int


def _design(
    records: Mapping[str, np.ndarray],
    sample_rate: float,
    resolution: float,
    overlap: float,
    blocks: int,
    min_averages: int,
    what: str,
) -> _Design:
    if not (math.isfinite(resolution) and resolution > 0):
        raise ParameterError(f'resolution must be a positive number of Hz, got {resolution}')
    n = len(next(iter(records.values())))
    nperseg = max(1, round(sample_rate / resolution))
    noverlap = min(round(overlap * nperseg), nperseg - 1)
    averages, usable = _usable(records, nperseg, noverlap)
    if averages < min_averages:
        step = nperseg - noverlap
        need = nperseg + (min_averages - 1) * step
        gaps = '' if usable == n else f' ({usable / sample_rate:.4g} s of it without a gap)'
        raise RecordError(
            f'{what}: record of {n / sample_rate:.4g} s{gaps} is too short for {resolution:g} '
            f'Hz resolution: {min_averages} segments of {nperseg / sample_rate:g} s with '
            f'{noverlap / nperseg:.0%} overlap need {need / sample_rate:.4g} s (it gives '
            f'{averages}); record longer or choose a coarser resolution'
        )
    # each jackknife block must hold at least 2 segments of its own
    fit = n // (nperseg + (nperseg - noverlap))
    return _Design(nperseg, noverlap, averages, int(max(0, min(blocks, fit))))


def _jackknife(
    records: Mapping[str, np.ndarray],
    pairs: Sequence[tuple[str, str]],
    sample_rate: float,
    design: _Design,
    estimate: Callable[[_Spectra], Sequence[float]],
) -> tuple[np.ndarray, int]:
    """Jackknife standard errors of ``estimate`` over contiguous blocks of the records.

    Returns the standard errors (NaN when fewer than 3 blocks fit) and the block count.
    """
    m = design.blocks
    n = len(next(iter(records.values())))
    if m < 3:
        return np.full(0, math.nan), m
    edges = np.linspace(0, n, m + 1).astype(int)
    parts = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        block = {name: v[a:b] for name, v in records.items()}
        if not _pieces(block, design.nperseg):
            continue  # a block all gaps: left out
        parts.append(_spectra(block, pairs, sample_rate, design.nperseg, design.noverlap))
    m = len(parts)
    if m < 3:
        return np.full(0, math.nan), m
    values = []
    for i in range(m):
        rest = [p for j, p in enumerate(parts) if j != i]
        try:
            values.append(np.asarray(estimate(rest[0].pooled(rest)), dtype=float))
        except (RecordError, ValueError, FloatingPointError):
            continue  # a leave-one-out fit that fails is left out of the spread
    if len(values) < 3:
        return np.full(0, math.nan), m
    arr = np.array(values, dtype=float)
    k = arr.shape[0]
    var = (k - 1) / k * np.sum((arr - arr.mean(axis=0)) ** 2, axis=0)
    return np.sqrt(var), k


def _stderr(errors: np.ndarray, i: int) -> float:
    return float(errors[i]) if errors.size > i else math.nan


# -- valve (Eqs. 13, 14, 17) --------------------------------------------------------------


@dataclass(frozen=True)
class ValveFit:
    """FRF_VP of one record and its Eq. (14) fit.

    Attributes
    ----------
    gain : Estimate
        K [Pa/(V s)].
    pole : Estimate
        a [rad/s].
    delay : Estimate
        tau of FRF_VP [s], from the stamped command to the pressure sample.
    residual_delay : Estimate
        tau + half a sample: the delay of the compensated actuator with the exact
        inverse-model feedforward (Eq. 17) [s].
    frf : spectral.FrequencyResponse
        FRF_VP (Eq. 13) [Pa/V].
    fit : spectral.FirstOrderFit
        The fitted model (for plots).
    band : (float, float)
        Fitted band [Hz].
    voltage_rms, pressure_rms : float
        rms of the voltage and the dynamic pressure about their means [V, Pa].
    coherence_min, coherence_median : float
        Coherence over the fitted band.
    blocks : int
        Jackknife blocks (0: no confidence interval).
    """

    gain: Estimate
    pole: Estimate
    delay: Estimate
    residual_delay: Estimate
    frf: spectral.FrequencyResponse
    fit: spectral.FirstOrderFit
    band: tuple[float, float]
    voltage_rms: float
    pressure_rms: float
    coherence_min: float
    coherence_median: float
    blocks: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary."""
        return {
            'gain': self.gain.to_dict(),
            'pole': self.pole.to_dict(),
            'delay_frf_vp': self.delay.to_dict(),
            'residual_delay': self.residual_delay.to_dict(),
            'band_hz': list(self.band),
            'fit_rms_error': self.fit.rms_error,
            'coherence_min': self.coherence_min,
            'coherence_median': self.coherence_median,
            'voltage_rms_v': self.voltage_rms,
            'pressure_rms_pa': self.pressure_rms,
            'averages': self.frf.averages,
            'resolution_hz': self.frf.resolution,
            'jackknife_blocks': self.blocks,
            'model': 'G(s) = K exp(-s tau) / (s + a), Eq. (14); tau: phase slope, Eq. (17)',
        }


def _coherence_check(
    frf: spectral.FrequencyResponse, band: tuple[float, float], minimum: float, what: str
) -> tuple[float, float]:
    mask = frf.band(*band) & (frf.frequency > 0)
    if not mask.any():
        raise RecordError(
            f'{what}: no frequency bin in {band[0]:g}-{band[1]:g} Hz at {frf.resolution:g} Hz '
            'resolution'
        )
    coh = np.nan_to_num(frf.coherence[mask], nan=0.0)
    median = float(np.median(coh))
    if median < minimum:
        raise RecordError(
            f'{what}: coherence over {band[0]:g}-{band[1]:g} Hz is {median:.2f} (median), below '
            f'{minimum:g}: too little excitation for the noise to trust a fit (raise the '
            'amplitude or record longer)'
        )
    return float(coh.min()), median


def identify_valve(
    voltage: np.ndarray,
    pressure: np.ndarray,
    sample_rate: float,
    *,
    resolution: float = 0.05,
    band: tuple[float, float] = (0.5, 15.0),
    overlap: float = 2.0 / 3.0,
    blocks: int = 8,
    min_coherence: float = 0.8,
    min_averages: int = 4,
    max_fit_error: float = 0.3,
    what: str = 'FRF_VP',
) -> ValveFit:
    """FRF_VP (Eq. 13) of a valve record and its Eq. (14) fit, with confidence intervals.

    Parameters
    ----------
    voltage : numpy.ndarray
        Valve voltage [V], each sample the command that answered the pressure sample of
        the same index (``valve/command_stamped``).
    pressure : numpy.ndarray
        Chamber pressure [Pa] (any offset: the means are removed).
    sample_rate : float
        [Hz].
    resolution : float
        Frequency resolution of FRF_VP [Hz]. The pole a (a time constant of seconds) needs
        long segments: 0.05 Hz (20 s) by default.
    band : (float, float)
        Band of the fit [Hz] (the paper: 0.5-15 Hz).
    overlap : float
        Segment overlap (2/3: see :func:`pneutdc_analysis.spectral.fit_first_order`).
    blocks : int
        Jackknife blocks (fewer if the record does not hold 2 segments per block).
    min_coherence : float
        Smallest acceptable median coherence over the band.
    min_averages : int
        Fewest segments the record must give.
    max_fit_error : float
        Largest acceptable rms relative residual |H / G - 1| of the fit.
    what : str
        Name of the record in error messages.

    Returns
    -------
    ValveFit

    Raises
    ------
    RecordError
        A record too short for the resolution, coherence too low to trust a fit, or a fit
        that did not converge to a first-order model (not converged, a negative K or a, a
        delay outside [0, 1/(2 resolution)), or a residual above ``max_fit_error``).
    """
    v = np.asarray(voltage, dtype=float)
    p = np.asarray(pressure, dtype=float)
    records = {'v': v, 'p': p}
    design = _design(records, sample_rate, resolution, overlap, blocks, min_averages, what)
    pairs = [('v', 'v'), ('p', 'p'), ('v', 'p')]
    full = _spectra(records, pairs, sample_rate, design.nperseg, design.noverlap)
    frf = full.frf('v', 'p')
    cmin, cmed = _coherence_check(frf, band, min_coherence, what)
    fit = _fit_valve(frf, band, max_fit_error, what)

    def estimate(s: _Spectra) -> tuple[float, float, float]:
        f = spectral.fit_first_order(s.frf('v', 'p'), *band)
        return f.gain, f.pole, f.delay

    errors, m = _jackknife(records, pairs, sample_rate, design, estimate)
    half_sample = 0.5 / sample_rate
    delay = Estimate.of(fit.delay, _stderr(errors, 2), m, 's')
    return ValveFit(
        gain=Estimate.of(fit.gain, _stderr(errors, 0), m, 'Pa/(V s)'),
        pole=Estimate.of(fit.pole, _stderr(errors, 1), m, 'rad/s'),
        delay=delay,
        residual_delay=Estimate(
            delay.value + half_sample,
            delay.std,
            delay.low + half_sample,
            delay.high + half_sample,
            's',
        ),  # fmt: skip
        frf=frf,
        fit=fit,
        band=(float(band[0]), float(band[1])),
        voltage_rms=float(np.nanstd(v)),
        pressure_rms=float(np.nanstd(p)),
        coherence_min=cmin,
        coherence_median=cmed,
        blocks=m if errors.size else 0,
    )


def _fit_valve(
    frf: spectral.FrequencyResponse, band: tuple[float, float], max_error: float, what: str
) -> spectral.FirstOrderFit:
    try:
        fit = spectral.fit_first_order(frf, *band)
    except RecordError as exc:
        raise RecordError(f'{what}: the Eq. (14) fit did not converge: {exc}') from None
    limit = 1.0 / (2.0 * frf.resolution)
    problems = []
    if not (math.isfinite(fit.gain) and fit.gain > 0):
        problems.append(f'K = {fit.gain:.4g} Pa/(V s)')
    if not (math.isfinite(fit.pole) and fit.pole >= 0):
        problems.append(f'a = {fit.pole:.4g} rad/s (negative: an unstable valve)')
    if not (math.isfinite(fit.delay) and 0 <= fit.delay < limit):
        problems.append(f'tau = {fit.delay:.4g} s')
    if not fit.rms_error <= max_error:
        problems.append(
            f'rms residual {fit.rms_error:.0%} above {max_error:.0%} (the record is not a '
            'first-order lag: a wrong topic or field?)'
        )
    if problems:
        raise RecordError(
            f'{what}: the Eq. (14) fit over {band[0]:g}-{band[1]:g} Hz did not converge to a '
            'usable model: ' + '; '.join(problems)
        )
    return fit


def pool(fits: Sequence[ValveFit]) -> dict[str, Estimate]:
    """Inverse-variance mean of K, a and the residual delay over several records.

    Records without a confidence interval weigh as the mean of the others (all equal if
    none has one).
    """
    if not fits:
        raise RecordError('no valve record to pool')
    out: dict[str, Estimate] = {}
    for name in ('gain', 'pole', 'residual_delay', 'delay'):
        ests = [getattr(f, name) for f in fits]
        var = np.array([e.std**2 for e in ests])
        ok = np.isfinite(var) & (var > 0)
        if ok.all():
            w = 1.0 / var
            value = float(np.sum(w * [e.value for e in ests]) / np.sum(w))
            std = float(math.sqrt(1.0 / np.sum(w)))
            blocks = min(f.blocks for f in fits)
            out[name] = Estimate.of(value, std, blocks, ests[0].unit)
        else:
            value = float(np.mean([e.value for e in ests]))
            out[name] = Estimate(value, math.nan, math.nan, math.nan, ests[0].unit)
    return out


@dataclass(frozen=True)
class AmplitudeDependence:
    """K and a against the pressure amplitude of several records (Fig. 7)."""

    pressure_rms: tuple[float, ...]
    voltage_rms: tuple[float, ...]
    gain: tuple[Estimate, ...]
    pole: tuple[Estimate, ...]
    exponent: float
    gain_spread: float
    significant: bool

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary."""
        return {
            'pressure_rms_pa': list(self.pressure_rms),
            'voltage_rms_v': list(self.voltage_rms),
            'gain': [g.to_dict() for g in self.gain],
            'pole': [a.to_dict() for a in self.pole],
            'exponent_n_of_K_vs_p_rms': self.exponent,
            'gain_spread': self.gain_spread,
            'significant': self.significant,
            'model': 'K ~ p_rms^n (Fig. 7); significant: K differs beyond the 95 % intervals',
        }


def amplitude_dependence(fits: Sequence[ValveFit]) -> AmplitudeDependence:
    """K and a at each amplitude, and the exponent n of K ~ p_rms^n (Fig. 7).

    ``gain_spread`` is (max K - min K) / mean K; ``significant`` says whether two K differ by
    more than their 95 % intervals allow.

    Raises
    ------
    RecordError
        Fewer than two records, or two at the same pressure amplitude.
    """
    if len(fits) < 2:
        raise RecordError('the amplitude dependence needs records at two amplitudes or more')
    prms = np.array([f.pressure_rms for f in fits])
    if np.ptp(np.log(prms)) < 0.05:
        raise RecordError(
            'the records have the same pressure amplitude (within 5 %): excite at two '
            'amplitudes for the amplitude dependence'
        )
    gains = np.array([f.gain.value for f in fits])
    n = float(np.polyfit(np.log(prms), np.log(gains), 1)[0])
    significant = False
    for i in range(len(fits)):
        for j in range(i + 1, len(fits)):
            a, b = fits[i].gain, fits[j].gain
            if math.isfinite(a.std) and math.isfinite(b.std):
                if abs(a.value - b.value) > 1.96 * math.hypot(a.std, b.std):
                    significant = True
    return AmplitudeDependence(
        tuple(float(x) for x in prms),
        tuple(f.voltage_rms for f in fits),
        tuple(f.gain for f in fits),
        tuple(f.pole for f in fits),
        n,
        float(np.ptp(gains) / np.mean(gains)),
        significant,
    )


# -- compensated actuator (Eqs. 16, 17) ---------------------------------------------------


@dataclass(frozen=True)
class CompensationCheck:
    """FRF_DP of the compensated actuator (Eq. 16) and its delay (Eq. 17)."""

    frf: spectral.FrequencyResponse
    delay: Estimate
    desired_rms: float
    phase_error_deg: float
    gain_at_5hz: float
    coherence_min: float
    delay_band: tuple[float, float]

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary."""
        return {
            'desired_rms_pa': self.desired_rms,
            'delay_from_phase_slope': self.delay.to_dict(),
            'delay_band_hz': list(self.delay_band),
            'mean_abs_phase_error_0.5-2Hz_deg': self.phase_error_deg,
            'gain_at_5Hz': self.gain_at_5hz,
            'coherence_min': self.coherence_min,
            'averages': self.frf.averages,
            'resolution_hz': self.frf.resolution,
        }


def check_compensation(
    desired: np.ndarray,
    measured: np.ndarray,
    sample_rate: float,
    *,
    resolution: float = 0.2,
    delay_band: tuple[float, float] = (2.0, 15.0),
    blocks: int = 8,
    min_coherence: float = 0.8,
    min_averages: int = 4,
    what: str = 'FRF_DP',
) -> CompensationCheck:
    """FRF_DP from desired to measured pressure (Eq. 16), delay from its phase slope (Eq. 17).

    Parameters
    ----------
    desired, measured : numpy.ndarray
        Desired dynamic pressure and measured chamber pressure [Pa] (any offset), sample by
        sample (the demand stamped with the pressure sample it was answered with).
    sample_rate, resolution : float
        [Hz].
    delay_band : (float, float)
        Band of the phase slope [Hz] (the paper's 13 ms: 2-15 Hz here).
    blocks, min_coherence, min_averages, what
        As :func:`identify_valve`.

    Raises
    ------
    RecordError
        Too short, or coherence too low over ``delay_band``.
    """
    d = np.asarray(desired, dtype=float)
    p = np.asarray(measured, dtype=float)
    records = {'d': d, 'p': p}
    design = _design(records, sample_rate, resolution, 0.5, blocks, min_averages, what)
    pairs = [('d', 'd'), ('p', 'p'), ('d', 'p')]
    full = _spectra(records, pairs, sample_rate, design.nperseg, design.noverlap)
    frf = full.frf('d', 'p')
    cmin, _ = _coherence_check(frf, delay_band, min_coherence, what)
    delay = spectral.delay_from_phase(frf, *delay_band)

    def estimate(s: _Spectra) -> tuple[float]:
        return (spectral.delay_from_phase(s.frf('d', 'p'), *delay_band),)

    errors, m = _jackknife(records, pairs, sample_rate, design, estimate)
    low = frf.band(0.5, 2.0) & (frf.frequency > 0)
    phase_err = float(np.degrees(np.mean(np.abs(frf.phase()[low])))) if low.any() else math.nan
    return CompensationCheck(
        frf=frf,
        delay=Estimate.of(delay, _stderr(errors, 0), m, 's'),
        desired_rms=float(np.nanstd(d)),
        phase_error_deg=phase_err,
        gain_at_5hz=float(np.interp(5.0, frf.frequency, frf.magnitude)),
        coherence_min=cmin,
        delay_band=(float(delay_band[0]), float(delay_band[1])),
    )


# -- isolator (Eqs. 2/3, 11) --------------------------------------------------------------


def _snr_weights(coherence: np.ndarray) -> np.ndarray:
    c = np.clip(np.nan_to_num(coherence, nan=0.0), 0.0, 1.0 - 1e-6)
    w = c / (1.0 - c)
    return np.asarray(w / w.max() if w.max() > 0 else w)


def _second_order(omega: np.ndarray, wn: float, zeta: float) -> np.ndarray:
    s = 1j * omega
    return np.asarray(s * s + 2.0 * zeta * wn * s + wn * wn)


def _least_squares(
    residual: Callable[[np.ndarray], np.ndarray], start: Sequence[float], what: str
) -> np.ndarray:
    try:
        result = optimize.least_squares(
            residual, np.asarray(start, dtype=float), method='lm', xtol=1e-12, ftol=1e-12
        )
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise RecordError(f'{what}: the fit did not converge: {exc}') from None
    if not result.success or not np.all(np.isfinite(result.x)):
        raise RecordError(f'{what}: the fit did not converge: {result.message}')
    return np.asarray(result.x)


def _band_data(
    frf: spectral.FrequencyResponse, band: tuple[float, float], what: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    mask = frf.band(*band) & (frf.frequency > 0) & np.isfinite(frf.response)
    if mask.sum() < 4:
        raise RecordError(
            f'{what}: {mask.sum()} frequency bins in {band[0]:g}-{band[1]:g} Hz; a fit needs 4'
        )
    return (
        2.0 * np.pi * frf.frequency[mask],
        frf.response[mask],
        _snr_weights(frf.coherence[mask]),
    )


def fit_isolator(
    frf: spectral.FrequencyResponse, band: tuple[float, float] = (0.5, 30.0), what: str = 'T'
) -> tuple[float, float, float]:
    """Fit T(s) = (2 zeta w_n s + w_n^2) / (s^2 + 2 zeta w_n s + w_n^2) (Eqs. 2/3, 11).

    The passive transmissibility (c s + k) / (m s^2 + c s + k) with w_n^2 = k / m and
    2 zeta w_n = c / m, fitted to a measured base-to-payload FRF by weighted least squares
    on the relative complex residual H / T - 1 (weights gamma^2 / (1 - gamma^2)), over
    ln w_n and ln zeta from the peak of |H|.

    Returns
    -------
    (f_n [Hz], zeta [-], rms relative residual [-])

    Examples
    --------
    >>> f = np.linspace(0.2, 30.0, 300)
    >>> s = 2j * np.pi * f
    >>> wn, z = 2 * np.pi * 2.5, 0.1
    >>> t = (2 * z * wn * s + wn**2) / (s**2 + 2 * z * wn * s + wn**2)
    >>> fn, zeta, err = fit_isolator(spectral.FrequencyResponse.from_arrays(f, t))
    >>> round(fn, 6), round(zeta, 6)
    (2.5, 0.1)
    """
    omega, h, weights = _band_data(frf, band, what)
    sqrt_w = np.sqrt(weights)
    i = int(np.argmax(np.abs(h)))
    wn0 = float(omega[i])
    zeta0 = float(np.clip(0.5 / max(np.abs(h[i]), 1.0), 0.01, 0.7))

    def residual(q: np.ndarray) -> np.ndarray:
        wn, zeta = math.exp(q[0]), math.exp(q[1])
        model = (2.0 * zeta * wn * 1j * omega + wn * wn) / _second_order(omega, wn, zeta)
        r = (h / model - 1.0) * sqrt_w
        return np.concatenate([r.real, r.imag])

    q = _least_squares(residual, [math.log(wn0), math.log(zeta0)], what)
    wn, zeta = math.exp(q[0]), math.exp(q[1])
    model = (2.0 * zeta * wn * 1j * omega + wn * wn) / _second_order(omega, wn, zeta)
    err = float(np.sqrt(np.mean(np.abs(h / model - 1.0) ** 2)))
    return wn / (2.0 * math.pi), zeta, err


@dataclass(frozen=True)
class IsolatorFit:
    """The isolator of Eqs. (2)/(3) identified from a passive record."""

    natural_frequency: Estimate
    damping_ratio: Estimate
    frf: spectral.FrequencyResponse
    band: tuple[float, float]
    rms_error: float
    coherence_min: float
    mass: float | None = None
    mass_source: str = ''
    blocks: int = 0

    @property
    def stiffness(self) -> Estimate | None:
        """Stiffness k = m w_n^2 [N/m] (None without m)."""
        if self.mass is None:
            return None
        w = 2.0 * math.pi
        e = self.natural_frequency
        return Estimate(
            self.mass * (w * e.value) ** 2,
            2.0 * self.mass * w * w * e.value * e.std,
            self.mass * (w * e.low) ** 2,
            self.mass * (w * e.high) ** 2,
            'N/m',
        )

    @property
    def damping(self) -> Estimate | None:
        """Damping c = 2 zeta w_n m [N s/m] (None without m); the interval from zeta's alone."""
        if self.mass is None:
            return None
        scale = 2.0 * 2.0 * math.pi * self.natural_frequency.value * self.mass
        return self.damping_ratio.scaled(scale, 'N s/m')

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary."""
        k, c = self.stiffness, self.damping
        return {
            'natural_frequency': self.natural_frequency.to_dict(),
            'damping_ratio': self.damping_ratio.to_dict(),
            'mass_kg': self.mass,
            'mass_source': self.mass_source,
            'stiffness': k.to_dict() if k is not None else None,
            'damping': c.to_dict() if c is not None else None,
            'band_hz': list(self.band),
            'fit_rms_error': self.rms_error,
            'coherence_min': self.coherence_min,
            'averages': self.frf.averages,
            'resolution_hz': self.frf.resolution,
            'jackknife_blocks': self.blocks,
            'model': 'T = (c s + k) / (m s^2 + c s + k), Eqs. (2)/(3); w_n^2 = k/m, '
            '2 zeta w_n = c/m',
        }


def identify_isolator(
    base: np.ndarray,
    payload: np.ndarray,
    sample_rate: float,
    *,
    resolution: float = 0.05,
    band: tuple[float, float] = (0.5, 30.0),
    overlap: float = 0.5,
    blocks: int = 6,
    min_coherence: float = 0.8,
    min_averages: int = 3,
    max_fit_error: float = 0.3,
    what: str = 'passive transmissibility',
) -> IsolatorFit:
    """f_n and the damping ratio from a passive record (base and payload acceleration).

    The H1 transmissibility (Eq. 11) fitted by :func:`fit_isolator`. A fine resolution
    (0.05 Hz by default) keeps the Hann window's smearing of the resonance peak, which
    widens it and so raises the damping ratio, small.

    Raises
    ------
    RecordError
        Too short, coherence too low, or a fit that did not converge (a natural frequency
        outside the band, a damping ratio above 2, a residual above ``max_fit_error``).
    """
    b = np.asarray(base, dtype=float)
    y = np.asarray(payload, dtype=float)
    records = {'b': b, 'y': y}
    design = _design(records, sample_rate, resolution, overlap, blocks, min_averages, what)
    pairs = [('b', 'b'), ('y', 'y'), ('b', 'y')]
    full = _spectra(records, pairs, sample_rate, design.nperseg, design.noverlap)
    frf = full.frf('b', 'y')
    cmin, _ = _coherence_check(frf, band, min_coherence, what)
    fn, zeta, err = fit_isolator(frf, band, what)
    problems = []
    if not band[0] < fn < band[1]:
        problems.append(f'f_n = {fn:.4g} Hz outside the band')
    if not 0 < zeta < 2:
        problems.append(f'damping ratio {zeta:.3g}')
    if not err <= max_fit_error:
        problems.append(f'rms residual {err:.0%} above {max_fit_error:.0%}')
    if problems:
        raise RecordError(
            f'{what}: the Eq. (2)/(3) fit over {band[0]:g}-{band[1]:g} Hz did not converge to a '
            'usable model: ' + '; '.join(problems)
        )

    def estimate(s: _Spectra) -> tuple[float, float]:
        fn_, zeta_, _ = fit_isolator(s.frf('b', 'y'), band, what)
        return fn_, zeta_

    errors, m = _jackknife(records, pairs, sample_rate, design, estimate)
    return IsolatorFit(
        natural_frequency=Estimate.of(fn, _stderr(errors, 0), m, 'Hz'),
        damping_ratio=Estimate.of(zeta, _stderr(errors, 1), m, ''),
        frf=frf,
        band=(float(band[0]), float(band[1])),
        rms_error=err,
        coherence_min=cmin,
        blocks=m if errors.size else 0,
    )


def with_mass(fit: IsolatorFit, mass: float, source: str) -> IsolatorFit:
    """The same fit with the payload mass m [kg] (for k and c) and where it came from."""
    from dataclasses import replace

    if not (math.isfinite(mass) and mass > 0):
        raise ParameterError(f'payload mass must be a positive number of kg, got {mass}')
    return replace(fit, mass=float(mass), mass_source=source)


def mass_from_static_pressure(
    static_pressure: float, piston_area: float, atmospheric_pressure: float = 101325.0
) -> float:
    """Payload mass m = (P0 - p_atm) A_p / g [kg] that the static gauge pressure carries.

    Examples
    --------
    >>> round(mass_from_static_pressure(3.51e5, 2.518e-3), 1)
    64.1
    """
    gauge = float(static_pressure) - float(atmospheric_pressure)
    if not gauge > 0:
        raise ParameterError(
            f'static pressure {static_pressure:g} Pa is not above the atmosphere '
            f'({atmospheric_pressure:g} Pa): no payload to compute'
        )
    return gauge * float(piston_area) / GRAVITY


# -- A_p / m from an excitation record (Eq. 2) --------------------------------------------


def fit_pressure_path(
    frf: spectral.FrequencyResponse,
    band: tuple[float, float] = (1.0, 30.0),
    what: str = 'pressure to payload',
) -> tuple[float, float, float, float]:
    """Fit H(s) = g s^2 / (s^2 + 2 zeta w_n s + w_n^2), g = A_p / m (Eq. 2).

    The payload acceleration per chamber pressure, fitted by weighted least squares on the
    relative residual over ln g, ln w_n and ln zeta.

    Returns
    -------
    (g [m/s^2/Pa], f_n [Hz], zeta [-], rms relative residual [-])

    Examples
    --------
    >>> f = np.linspace(0.5, 30.0, 300)
    >>> s = 2j * np.pi * f
    >>> wn, z, g = 2 * np.pi * 2.2, 0.12, 2.518e-3 / 113.1
    >>> h = g * s**2 / (s**2 + 2 * z * wn * s + wn**2)
    >>> g_, fn, zeta, _ = fit_pressure_path(spectral.FrequencyResponse.from_arrays(f, h))
    >>> round(1 / g_, 1), round(fn, 6), round(zeta, 6)
    (44916.6, 2.2, 0.12)
    """
    omega, h, weights = _band_data(frf, band, what)
    sqrt_w = np.sqrt(weights)
    mag = np.abs(h)
    i = int(np.argmax(mag))
    wn0 = float(omega[i])
    high = omega > 3.0 * wn0
    g0 = float(np.median(mag[high])) if high.any() else float(mag[-1])
    zeta0 = float(np.clip(g0 / (2.0 * mag[i]), 0.01, 0.7))

    def model(q: np.ndarray) -> np.ndarray:
        g, wn, zeta = math.exp(q[0]), math.exp(q[1]), math.exp(q[2])
        s = 1j * omega
        return np.asarray(g * s * s / _second_order(omega, wn, zeta))

    def residual(q: np.ndarray) -> np.ndarray:
        r = (h / model(q) - 1.0) * sqrt_w
        return np.concatenate([r.real, r.imag])

    q = _least_squares(residual, [math.log(g0), math.log(wn0), math.log(zeta0)], what)
    err = float(np.sqrt(np.mean(np.abs(h / model(q) - 1.0) ** 2)))
    return math.exp(q[0]), math.exp(q[1]) / (2.0 * math.pi), math.exp(q[2]), err


@dataclass(frozen=True)
class MassPerArea:
    """m / A_p from the pressure-to-payload path of an excitation record."""

    mass_per_area: Estimate
    natural_frequency: float
    damping_ratio: float
    rms_error: float
    band: tuple[float, float]
    coherence_min: float
    frf: spectral.FrequencyResponse
    blocks: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary."""
        return {
            'mass_per_area': self.mass_per_area.to_dict(),
            'natural_frequency_hz': self.natural_frequency,
            'damping_ratio': self.damping_ratio,
            'band_hz': list(self.band),
            'fit_rms_error': self.rms_error,
            'coherence_min': self.coherence_min,
            'averages': self.frf.averages,
            'resolution_hz': self.frf.resolution,
            'jackknife_blocks': self.blocks,
            'model': 'a_p / p = (A_p/m) s^2 / (s^2 + 2 zeta w_n s + w_n^2), Eq. (2); base '
            'motion removed by a two-input H1',
        }


def _conditioned(s: _Spectra) -> spectral.FrequencyResponse:
    """H from pressure to payload with the base motion removed (two-input H1).

    Solves [G_bb G_bp; G_pb G_pp] [H_b; H_p] = [G_by; G_py] per bin (G_xy = E[conj(X) Y]);
    the coherence returned is the partial coherence of the pressure path.
    """
    g_bb, g_pp = s.csd[('b', 'b')].real, s.csd[('p', 'p')].real
    g_bp, g_by, g_py = s.csd[('b', 'p')], s.csd[('b', 'y')], s.csd[('p', 'y')]
    g_yy = s.csd[('y', 'y')].real
    with np.errstate(divide='ignore', invalid='ignore'):
        det = g_bb * g_pp - np.abs(g_bp) ** 2
        h_p = (g_bb * g_py - np.conj(g_bp) * g_by) / det
        # conditioned spectra: p and y with the linear effect of b removed
        g_pp_b = g_pp - np.abs(g_bp) ** 2 / g_bb
        g_yy_b = g_yy - np.abs(g_by) ** 2 / g_bb
        g_py_b = g_py - np.conj(g_bp) * g_by / g_bb
        coh = np.abs(g_py_b) ** 2 / (g_pp_b * g_yy_b)
    bad = ~np.isfinite(h_p)
    h_p[bad] = np.nan
    coh = np.where(np.isfinite(coh), np.clip(coh, 0.0, 1.0), np.nan)
    return spectral.FrequencyResponse(
        frequency=s.frequency,
        response=h_p,
        coherence=coh,
        input_psd=g_pp_b,
        output_psd=g_yy_b,
        cross_psd=g_py_b,
        averages=s.averages,
        resolution=s.sample_rate / s.nperseg,
        nperseg=s.nperseg,
        overlap=s.noverlap / s.nperseg,
        window=s.window,
        sample_rate=s.sample_rate,
    )


def identify_mass_per_area(
    base: np.ndarray,
    pressure: np.ndarray,
    payload: np.ndarray,
    sample_rate: float,
    *,
    resolution: float = 0.1,
    band: tuple[float, float] = (1.0, 30.0),
    overlap: float = 0.5,
    blocks: int = 8,
    min_coherence: float = 0.5,
    min_averages: int = 4,
    max_fit_error: float = 0.3,
    what: str = 'pressure to payload',
) -> MassPerArea:
    """Mass per area m / A_p from an excitation record (base, payload, chamber pressure).

    Raises
    ------
    RecordError
        Too short, coherence too low, or a fit that did not converge.
    """
    b = np.asarray(base, dtype=float)
    p = np.asarray(pressure, dtype=float)
    y = np.asarray(payload, dtype=float)
    records = {'b': b, 'p': p, 'y': y}
    design = _design(records, sample_rate, resolution, overlap, blocks, min_averages, what)
    pairs = [('b', 'b'), ('p', 'p'), ('y', 'y'), ('b', 'p'), ('b', 'y'), ('p', 'y')]
    full = _spectra(records, pairs, sample_rate, design.nperseg, design.noverlap)
    frf = _conditioned(full)
    cmin, _ = _coherence_check(frf, band, min_coherence, what)
    g, fn, zeta, err = fit_pressure_path(frf, band, what)
    if not err <= max_fit_error:
        raise RecordError(
            f'{what}: the Eq. (2) fit over {band[0]:g}-{band[1]:g} Hz did not converge to a '
            f'usable model: rms residual {err:.0%} above {max_fit_error:.0%}'
        )

    def estimate(s: _Spectra) -> tuple[float]:
        return (1.0 / fit_pressure_path(_conditioned(s), band, what)[0],)

    errors, m = _jackknife(records, pairs, sample_rate, design, estimate)
    return MassPerArea(
        mass_per_area=Estimate.of(1.0 / g, _stderr(errors, 0), m, 'kg/m^2'),
        natural_frequency=fn,
        damping_ratio=zeta,
        rms_error=err,
        band=(float(band[0]), float(band[1])),
        coherence_min=cmin,
        frf=frf,
        blocks=m if errors.size else 0,
    )


# -- stability of the identified loop (Eqs. 10, 18) ---------------------------------------


@dataclass(frozen=True)
class GainRecommendation:
    """The stable range of b for the identified loop and the b to use.

    Attributes
    ----------
    gains, radius : numpy.ndarray
        The b grid over (0, 2 m/A_p) [Pa s^2/m] and the spectral radius at each.
    intervals : list of (float, float)
        Stable stretches of the grid.
    gain : float
        Recommended b.
    radius_at_gain : float
        Spectral radius of the loop at the recommended b.
    margin_up, margin_down : float
        Upper end of its stable interval over b, and b over the lower end (gain margins).
    mass_per_area : float
        m / A_p of the identified plant (Eq. 10's bound; the b of Eq. 9) [Pa s^2/m].
    rule : str
        How b was chosen.
    """

    gains: np.ndarray
    radius: np.ndarray
    intervals: list[tuple[float, float]]
    gain: float
    radius_at_gain: float
    margin_up: float
    margin_down: float
    mass_per_area: float
    rule: str
    current: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary."""
        return {
            'stable_ranges': [list(iv) for iv in self.intervals],
            'gain_grid': [float(self.gains[0]), float(self.gains[-1]), int(self.gains.size)],
            'recommended_gain': self.gain,
            'spectral_radius_at_recommended': self.radius_at_gain,
            'gain_margin_up': self.margin_up,
            'gain_margin_down': self.margin_down,
            'mass_per_area': self.mass_per_area,
            'two_mass_per_area': 2.0 * self.mass_per_area,
            'rule': self.rule,
            'current_configuration': self.current,
            'method': 'eigenvalues of the one-sample transition matrix of the discrete closed '
            'loop (pneutdc_analysis.stability), scenario all, delayed input as configured; '
            'stable: every pole inside the unit circle apart from the static-height mode',
        }


def stable_gain_range(
    values: GraphValues, n_gains: int = 60, progress: Callable[[int], None] | None = None
) -> tuple[np.ndarray, np.ndarray, float]:
    """Spectral radius of the closed loop of ``values`` over b in (0, 2 m/A_p).

    ``values`` are the graph's parameter values with the identified plant and compensator
    (the loop of the ``all`` scenario is analysed). Returns (b grid, radius, m/A_p).
    """
    from pneutdc_analysis.scenarios import apply_scenario, scenario
    from pneutdc_analysis.stability import closed_loop_poles
    from pneutdc_plant.config import build_isolator

    chosen = scenario('all')
    base = apply_scenario(values, chosen)
    bound = build_isolator(base['plant_sim']).mass_per_area
    gains = np.linspace(0.0, 2.0 * bound, n_gains + 2)[1:-1]
    radius = np.zeros(gains.size)
    for j, gain in enumerate(gains):
        trial = {node: dict(v) for node, v in base.items()}
        trial['tdc_controller']['gain'] = float(gain)
        radius[j] = closed_loop_poles(trial, chosen).radius
        if progress is not None:
            progress(1)
    return gains, radius, bound


def loop_radius(values: GraphValues) -> float:
    """Spectral radius of the closed loop of ``values`` as configured (scenario ``all``)."""
    from pneutdc_analysis.scenarios import apply_scenario, scenario
    from pneutdc_analysis.stability import closed_loop_poles

    chosen = scenario('all')
    return closed_loop_poles(apply_scenario(values, chosen), chosen).radius


def recommend_gain(
    gains: np.ndarray,
    radius: np.ndarray,
    mass_per_area: float,
    values: GraphValues,
    margin: float = 1.5,
) -> GainRecommendation:
    """The b to use: m / A_p (Eq. 9) if it is stable with a gain margin of ``margin`` or more.

    Otherwise the largest b of the stable interval nearest m / A_p that keeps that margin
    below its upper end, or the middle of the widest stable interval (geometric mean) if
    none does.

    Raises
    ------
    RecordError
        When no b on the grid gives a stable loop.
    """
    from pneutdc_analysis.stability import stable_intervals

    intervals = stable_intervals(gains, radius < 1.0)
    if not intervals:
        raise RecordError(
            'no TDC gain b in (0, 2 m/A_p) gives a stable loop with the identified actuator and '
            'plant: check the valve fit (delay, K) before running the TDC'
        )

    def containing(b: float) -> tuple[float, float] | None:
        return next(((lo, hi) for lo, hi in intervals if lo <= b <= hi), None)

    target = mass_per_area
    iv = containing(target)
    if iv is not None and iv[1] / target >= margin:
        gain, rule = target, f'm/A_p (Eq. 9), stable with a gain margin of {margin:g} or more'
    else:
        nearest = iv or min(intervals, key=lambda x: min(abs(x[0] - target), abs(x[1] - target)))
        lo, hi = nearest
        if hi / margin >= lo:
            gain = min(target, hi / margin)
            rule = f'below m/A_p: the upper end of the stable range over {margin:g}'
        else:
            lo, hi = max(intervals, key=lambda x: x[1] / x[0])
            gain, rule = math.sqrt(lo * hi), 'the middle (geometric) of the widest stable range'
    iv = containing(gain) or intervals[0]
    current = values['tdc_controller'].get('gain')
    return GainRecommendation(
        gains=gains,
        radius=radius,
        intervals=intervals,
        gain=float(gain),
        radius_at_gain=float(np.interp(gain, gains, radius)),
        margin_up=float(iv[1] / gain),
        margin_down=float(gain / iv[0]),
        mass_per_area=float(mass_per_area),
        rule=rule,
        current={'gain': current},
    )
