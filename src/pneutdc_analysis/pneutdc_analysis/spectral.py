"""Frequency-response estimation from random records (paper Eqs. 11, 13, 14, 16, 17).

The paper estimates every frequency response with the H1 estimator: cross spectral density
over input auto spectral density,

    H1(f) = G_xy(f) / G_xx(f)                                          (Eqs. 11, 13, 16)

with a Hanning window, 50 ensemble averages and 0.2 Hz resolution (Shin & Kim 2009,
Sections 2.2.2, 3.2 and 3.3). Here it is computed with :func:`scipy.signal.csd` and
:func:`scipy.signal.welch` (``scaling='density'``, one-sided), together with the ordinary
coherence ``|G_xy|^2 / (G_xx G_yy)`` (Fig. 16). On top of the estimate this module gives the
band figures the paper quotes (rms transmissibility over 1.6-10 Hz and 1.6-100 Hz), the
constant time delay from the phase slope (Eq. 17) and the first-order actuator model of
Eq. 14 fitted to a measured FRF.

All quantities are SI: frequencies in Hz, angular frequencies in rad/s, delays in s.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any

import numpy as np
from scipy import optimize, signal

from pneutdc_common.errors import ParameterError, RecordError

__all__ = [
    'FirstOrderFit',
    'FrequencyResponse',
    'band_mean',
    'band_rms',
    'density_options',
    'delay_from_phase',
    'fit_first_order',
    'frf_h1',
    'h1_from_spectra',
    'segmenting',
    'min_coherence',
    'peak',
    'segment_count',
    'transmissibility',
]

#: Coherence is clipped to this value before forming the weights gamma^2 / (1 - gamma^2),
#: so that a bin with coherence exactly 1 gets a large but finite weight.
_MAX_COHERENCE = 1.0 - 1e-6

#: Weightings accepted by :func:`fit_first_order`.
_WEIGHTINGS = ('snr', 'coherence', 'none')


@dataclass(frozen=True)
class FrequencyResponse:
    """An H1 frequency-response estimate and the spectra it was formed from.

    Parameters
    ----------
    frequency : numpy.ndarray
        One-sided frequency axis [Hz], 0 to sample_rate / 2.
    response : numpy.ndarray
        Complex H1 = G_xy / G_xx [output unit / input unit] (Eq. 11, 13, 16). NaN where the
        input PSD is exactly zero.
    coherence : numpy.ndarray
        Ordinary coherence |G_xy|^2 / (G_xx G_yy), between 0 and 1 (Fig. 16).
    input_psd : numpy.ndarray
        One-sided PSD of the input G_xx [unit^2/Hz].
    output_psd : numpy.ndarray
        One-sided PSD of the output G_yy [unit^2/Hz].
    cross_psd : numpy.ndarray
        Complex one-sided cross spectral density G_xy = E[conj(X) Y] [unit^2/Hz].
    averages : int
        Number of segments actually averaged (ensemble averages).
    resolution : float
        Frequency resolution sample_rate / nperseg [Hz].
    nperseg : int
        Segment length [samples].
    overlap : float
        Overlap of consecutive segments as a fraction of ``nperseg`` (as realised:
        noverlap / nperseg).
    window : str
        Window name as given to :func:`scipy.signal.get_window`.
    sample_rate : float
        Sample rate of the records [Hz].

    Examples
    --------
    >>> f = np.array([0.0, 1.0, 2.0])
    >>> frf = FrequencyResponse.from_arrays(f, np.array([1.0, 2.0j, -3.0]))
    >>> frf.magnitude.tolist()
    [1.0, 2.0, 3.0]
    >>> frf.band(0.5, 2.0).tolist()
    [False, True, True]
    """

    frequency: np.ndarray
    response: np.ndarray
    coherence: np.ndarray
    input_psd: np.ndarray
    output_psd: np.ndarray
    cross_psd: np.ndarray
    averages: int
    resolution: float
    nperseg: int
    overlap: float
    window: str
    sample_rate: float

    def __post_init__(self) -> None:
        n = np.shape(self.frequency)
        for name in ('frequency', 'response', 'coherence', 'input_psd', 'output_psd'):
            value = np.asarray(getattr(self, name))
            if value.ndim != 1 or value.shape != n:
                raise ParameterError(
                    f'FrequencyResponse.{name} must be 1-D with the {n[0] if n else 0} points '
                    f'of the frequency axis, got shape {value.shape}'
                )
        if np.shape(self.cross_psd) != n:
            raise ParameterError(
                f'FrequencyResponse.cross_psd must have shape {n}, got {np.shape(self.cross_psd)}'
            )

    @classmethod
    def from_arrays(
        cls,
        frequency: np.ndarray,
        response: np.ndarray,
        coherence: np.ndarray | None = None,
        *,
        sample_rate: float = math.nan,
    ) -> FrequencyResponse:
        """Wrap a known (model or analytic) frequency response.

        Parameters
        ----------
        frequency : numpy.ndarray
            Frequency axis [Hz].
        response : numpy.ndarray
            Complex response at ``frequency``.
        coherence : numpy.ndarray, optional
            Coherence per point; 1 everywhere by default.
        sample_rate : float, optional
            Sample rate [Hz] to record; NaN by default.

        Returns
        -------
        FrequencyResponse
            With unit input PSD, ``output_psd = |response|^2``, ``cross_psd = response``,
            ``averages = 0`` (no averaging took place), resolution from the first spacing of
            ``frequency`` and window ``'none'``.

        Notes
        -----
        Useful for analytic curves (Eq. 14 model, reference model) and for tests of the
        band figures; every function of this module accepts it.
        """
        f = np.asarray(frequency, dtype=float)
        h = np.asarray(response, dtype=complex)
        c = np.ones(f.shape) if coherence is None else np.asarray(coherence, dtype=float)
        df = float(f[1] - f[0]) if f.size > 1 else math.nan
        return cls(
            frequency=f,
            response=h,
            coherence=c,
            input_psd=np.ones(f.shape),
            output_psd=np.abs(h) ** 2,
            cross_psd=h.copy(),
            averages=0,
            resolution=df,
            nperseg=0,
            overlap=0.0,
            window='none',
            sample_rate=float(sample_rate),
        )

    @property
    def magnitude(self) -> np.ndarray:
        """|H| per frequency [output unit / input unit]."""
        return np.abs(self.response)

    def phase(self, unwrap: bool = True) -> np.ndarray:
        """Phase of H [rad], unwrapped along the whole frequency axis by default.

        Parameters
        ----------
        unwrap : bool
            Remove the 2 pi jumps with :func:`numpy.unwrap`.

        Returns
        -------
        numpy.ndarray
            Phase [rad]; a lag is negative.

        Notes
        -----
        Unwrapping starts at 0 Hz, where an H1 estimate is meaningless; for the phase over a
        band, unwrap only the band (``np.unwrap(np.angle(frf.response[frf.band(lo, hi)]))``),
        as :func:`delay_from_phase` does.
        """
        angle = np.angle(self.response)
        return np.unwrap(angle) if unwrap else angle

    def band(self, low: float, high: float) -> np.ndarray:
        """Boolean mask of the bins with ``low <= f <= high`` [Hz].

        Parameters
        ----------
        low, high : float
            Band limits [Hz].

        Returns
        -------
        numpy.ndarray
            Boolean mask over :attr:`frequency`.
        """
        _check_band(low, high)
        return (self.frequency >= low) & (self.frequency <= high)


def segment_count(n_samples: int, nperseg: int, noverlap: int) -> int:
    """Count the full segments that Welch's method averages for a record.

    Parameters
    ----------
    n_samples : int
        Record length [samples].
    nperseg : int
        Segment length [samples].
    noverlap : int
        Overlap of consecutive segments [samples], 0 <= noverlap < nperseg.

    Returns
    -------
    int
        ``1 + (n_samples - nperseg) // (nperseg - noverlap)``, or 0 when the record is shorter
        than one segment (scipy's Welch/CSD without padding or boundary extension).

    Examples
    --------
    >>> segment_count(100_000, 5000, 2500)
    39
    >>> segment_count(4000, 5000, 2500)
    0
    """
    if nperseg < 1 or not 0 <= noverlap < nperseg:
        raise ParameterError(
            f'segments need nperseg >= 1 and 0 <= noverlap < nperseg, '
            f'got nperseg={nperseg}, noverlap={noverlap}'
        )
    if n_samples < nperseg:
        return 0
    return 1 + (int(n_samples) - nperseg) // (nperseg - noverlap)


def _samples_for(averages: int, nperseg: int, noverlap: int) -> int:
    """Record length [samples] that gives ``averages`` segments."""
    return nperseg + (averages - 1) * (nperseg - noverlap)


def _as_record(name: str, values: np.ndarray) -> np.ndarray:
    """Return a 1-D finite float record, or raise RecordError naming the first bad sample."""
    x = np.asarray(values, dtype=float)
    if x.ndim != 1:
        raise RecordError(f'{name} record must be 1-D, got shape {x.shape}')
    bad = np.flatnonzero(~np.isfinite(x))
    if bad.size:
        i = int(bad[0])
        raise RecordError(
            f'{name} record has a non-finite value ({x[i]}) at sample {i} '
            f'({bad.size} non-finite samples in all)'
        )
    return x


def _check_band(low: float, high: float) -> None:
    if not (math.isfinite(low) and math.isfinite(high) and 0 <= low <= high):
        raise ParameterError(f'band limits must satisfy 0 <= low <= high, got {low}, {high} Hz')


def segmenting(
    sample_rate: float, resolution: float, overlap: float, min_averages: int, window: str
) -> tuple[int, int, np.ndarray]:
    """Welch segmenting of an H1 estimate: ``(nperseg, noverlap, window values)``.

    ``nperseg = round(sample_rate / resolution)``, ``noverlap = round(overlap * nperseg)``
    (at most ``nperseg - 1``).

    Raises
    ------
    ParameterError
        Non-positive sample rate or resolution, overlap outside [0, 1), ``min_averages`` not
        an integer >= 1, or a window :func:`scipy.signal.get_window` does not know.
    """
    if not (math.isfinite(sample_rate) and sample_rate > 0):
        raise ParameterError(f'sample_rate must be a positive number of Hz, got {sample_rate}')
    if not (math.isfinite(resolution) and resolution > 0):
        raise ParameterError(f'resolution must be a positive number of Hz, got {resolution}')
    if not (math.isfinite(overlap) and 0 <= overlap < 1):
        raise ParameterError(f'overlap must be a fraction in [0, 1), got {overlap}')
    if int(min_averages) != min_averages or min_averages < 1:
        raise ParameterError(f'min_averages must be an integer >= 1, got {min_averages}')
    nperseg = max(1, round(sample_rate / resolution))
    try:
        win = signal.get_window(window, nperseg)
    except (ValueError, TypeError) as exc:
        raise ParameterError(
            f'unknown window {window!r} for scipy.signal.get_window: {exc}'
        ) from exc
    return nperseg, min(round(overlap * nperseg), nperseg - 1), win


def density_options(
    sample_rate: float, window: np.ndarray, noverlap: int, detrend: str | bool
) -> dict[str, Any]:
    """Keyword arguments of :func:`scipy.signal.welch` / ``csd``: one-sided densities."""
    return dict(
        fs=sample_rate,
        window=window,
        nperseg=window.size,
        noverlap=noverlap,
        detrend=detrend,
        scaling='density',
        return_onesided=True,
    )


def frf_h1(
    input: np.ndarray,
    output: np.ndarray,
    sample_rate: float,
    resolution: float = 0.2,
    window: str = 'hann',
    overlap: float = 0.5,
    min_averages: int = 1,
    detrend: str | bool = 'constant',
) -> FrequencyResponse:
    """H1 frequency-response estimate G_xy / G_xx with coherence (Eqs. 11, 13, 16).

    Parameters
    ----------
    input : numpy.ndarray
        Input record x (base acceleration, valve voltage, desired pressure...), 1-D.
    output : numpy.ndarray
        Output record y, same length and sample instants as ``input``.
    sample_rate : float
        Sample rate [Hz].
    resolution : float
        Frequency resolution [Hz]; ``nperseg = round(sample_rate / resolution)``. The paper
        uses 0.2 Hz.
    window : str
        Window name for :func:`scipy.signal.get_window` (the paper: Hanning, ``'hann'``).
    overlap : float
        Segment overlap as a fraction, 0 <= overlap < 1. 0.5 by default; see the Notes of
        :func:`fit_first_order` for why 2/3 is better for slow systems.
    min_averages : int
        Smallest acceptable number of averaged segments (the paper: 50).
    detrend : str or bool
        Per-segment detrending as in :func:`scipy.signal.welch` ('constant', 'linear' or
        False).

    Returns
    -------
    FrequencyResponse
        One-sided H1, coherence and spectra; ``averages`` is the number of segments
        actually averaged, ``resolution`` the realised ``sample_rate / nperseg``.

    Raises
    ------
    RecordError
        Records not 1-D, of different lengths, with a non-finite sample (the first index is
        named) or too short for ``min_averages`` segments (the needed and the given sample
        counts and durations are named).
    ParameterError
        Non-positive sample rate or resolution, overlap outside [0, 1), an unknown window,
        or ``min_averages < 1``.

    Notes
    -----
    G_xy is scipy's ``csd(x, y)`` = E[conj(X) Y], so H1 has the phase of y relative to x
    (negative for a lag). H1 is unbiased by noise on the output but biased low by noise on
    the input; the coherence shows where either matters (the paper trusts its
    transmissibility only above 1.4 Hz, Fig. 16). Bins where the input PSD is exactly zero
    get NaN response and coherence.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> x = rng.standard_normal(20_000)
    >>> frf = frf_h1(x, 2.0 * x, 1000.0, resolution=1.0)
    >>> frf.averages, frf.nperseg
    (39, 1000)
    >>> bool(np.allclose(frf.response[1:], 2.0))
    True
    """
    x = _as_record('input', input)
    y = _as_record('output', output)
    if x.size != y.size:
        raise RecordError(
            f'input and output records must have the same length, got {x.size} and {y.size} '
            'samples'
        )
    nperseg, noverlap, win = segmenting(sample_rate, resolution, overlap, min_averages, window)
    n = x.size
    averages = segment_count(n, nperseg, noverlap)
    if averages < min_averages:
        needed = _samples_for(int(min_averages), nperseg, noverlap)
        what = (
            f'one {window} segment needs {needed} samples ({needed / sample_rate:.4g} s)'
            if min_averages == 1
            else f'{min_averages} {window} segments with {noverlap / nperseg:.0%} overlap need '
            f'{needed} samples ({needed / sample_rate:.4g} s)'
        )
        raise RecordError(
            f'record of {n} samples ({n / sample_rate:.4g} s at {sample_rate:g} Hz) is too short '
            f'for {resolution:g} Hz resolution: {what}'
            + (f'; it gives {averages}' if averages else '')
        )
    kwargs = density_options(sample_rate, win, noverlap, detrend)
    frequency, gxx = signal.welch(x, **kwargs)
    _, gyy = signal.welch(y, **kwargs)
    _, gxy = signal.csd(x, y, **kwargs)
    return h1_from_spectra(
        frequency,
        gxx,
        gyy,
        gxy,
        averages=averages,
        nperseg=nperseg,
        noverlap=noverlap,
        window=str(window),
        sample_rate=float(sample_rate),
    )


def h1_from_spectra(
    frequency: np.ndarray,
    gxx: np.ndarray,
    gyy: np.ndarray,
    gxy: np.ndarray,
    *,
    averages: int,
    nperseg: int,
    noverlap: int,
    window: str,
    sample_rate: float,
) -> FrequencyResponse:
    """H1 = G_xy / G_xx and the coherence from averaged spectra (Eq. 11, Fig. 16).

    Parameters
    ----------
    frequency : numpy.ndarray
        One-sided frequency axis [Hz].
    gxx, gyy : numpy.ndarray
        Averaged one-sided input and output PSDs [unit^2/Hz].
    gxy : numpy.ndarray
        Averaged one-sided cross spectral density E[conj(X) Y] [unit^2/Hz].
    averages, nperseg, noverlap : int
        Segments averaged, segment length and overlap [samples].
    window : str
        Window name.
    sample_rate : float
        Sample rate [Hz].

    Returns
    -------
    FrequencyResponse
        As :func:`frf_h1` returns it; :func:`frf_h1` and the pooled and running estimates
        (:mod:`pneutdc_analysis.pooled`) end here.
    """
    # every division is by a positive number (or by 1 where the bin is left NaN)
    response = np.where(gxx > 0, gxy / np.where(gxx > 0, gxx, 1.0), complex(np.nan, np.nan))
    denom = gxx * gyy
    coherence = np.where(denom > 0, np.abs(gxy) ** 2 / np.where(denom > 0, denom, 1.0), np.nan)
    return FrequencyResponse(
        frequency=frequency,
        response=response,
        coherence=np.minimum(coherence, 1.0),
        input_psd=gxx,
        output_psd=gyy,
        cross_psd=gxy,
        averages=averages,
        resolution=sample_rate / nperseg,
        nperseg=nperseg,
        overlap=noverlap / nperseg,
        window=str(window),
        sample_rate=float(sample_rate),
    )


def transmissibility(
    base: np.ndarray, payload: np.ndarray, sample_rate: float, **kwargs: object
) -> FrequencyResponse:
    """Transmissibility T = G_BX / G_BB from base to payload (Eq. 11).

    Parameters
    ----------
    base : numpy.ndarray
        Base (ground) acceleration record B [m/s^2] (or velocity: only the ratio matters).
    payload : numpy.ndarray
        Payload acceleration record X, same unit and instants as ``base``.
    sample_rate : float
        Sample rate [Hz].
    **kwargs
        Passed to :func:`frf_h1` (resolution, window, overlap, min_averages, detrend).

    Returns
    -------
    FrequencyResponse
        H1 estimate of the transmissibility (dimensionless) and the base-payload coherence.

    Examples
    --------
    >>> rng = np.random.default_rng(1)
    >>> b = rng.standard_normal(10_000)
    >>> t = transmissibility(b, 0.5 * b, 1000.0, resolution=1.0)
    >>> round(band_rms(t, 1.6, 10.0), 6)
    0.5
    """
    return frf_h1(base, payload, sample_rate, **kwargs)  # type: ignore[arg-type]


def _band_bins(frf: FrequencyResponse, low: float, high: float) -> np.ndarray:
    """Mask of the bins in [low, high]; RecordError if there is none or H is not finite."""
    mask = frf.band(low, high)
    if not mask.any():
        f = frf.frequency
        span = f'{f[0]:g}-{f[-1]:g} Hz' if f.size else 'empty'
        raise RecordError(
            f'no frequency bin in the band {low:g}-{high:g} Hz '
            f'(axis {span}, resolution {frf.resolution:g} Hz)'
        )
    bad = mask & ~np.isfinite(frf.response)
    if bad.any():
        raise RecordError(
            f'frequency response is not finite at {frf.frequency[bad][0]:g} Hz inside the band '
            f'{low:g}-{high:g} Hz (zero input power there)'
        )
    return mask


def band_rms(frf: FrequencyResponse, low: float, high: float) -> float:
    """Rms magnitude sqrt(mean |H|^2) over the bins with low <= f <= high.

    Parameters
    ----------
    frf : FrequencyResponse
        Estimate or model.
    low, high : float
        Band [Hz], inclusive.

    Returns
    -------
    float
        Rms of |H| over the band: the paper's "rms transmissibility" (1.6-10 Hz: active
        0.21, passive 1.95; 1.6-100 Hz: active 0.07, passive 0.58; Section 3.3).

    Raises
    ------
    RecordError
        No bin in the band, or a non-finite H in it.

    Examples
    --------
    >>> frf = FrequencyResponse.from_arrays(np.arange(5.0), np.array([9, 1, 1, 7, 9.0]))
    >>> band_rms(frf, 1.0, 3.0)
    4.123105625617661
    """
    mask = _band_bins(frf, low, high)
    return float(np.sqrt(np.mean(np.abs(frf.response[mask]) ** 2)))


def band_mean(frf: FrequencyResponse, low: float, high: float) -> float:
    """Mean magnitude mean |H| over the bins with low <= f <= high.

    Parameters
    ----------
    frf : FrequencyResponse
        Estimate or model.
    low, high : float
        Band [Hz], inclusive.

    Returns
    -------
    float
        Arithmetic mean of |H| (the paper's "mean value of the transmissibilities",
        Section 2.2.2).

    Raises
    ------
    RecordError
        No bin in the band, or a non-finite H in it.

    Examples
    --------
    >>> frf = FrequencyResponse.from_arrays(np.arange(5.0), np.array([9, 1, 1, 7, 9.0]))
    >>> band_mean(frf, 1.0, 3.0)
    3.0
    """
    mask = _band_bins(frf, low, high)
    return float(np.mean(np.abs(frf.response[mask])))


def min_coherence(frf: FrequencyResponse, low: float, high: float) -> float:
    """Smallest coherence over the bins with low <= f <= high.

    Parameters
    ----------
    frf : FrequencyResponse
        Estimate.
    low, high : float
        Band [Hz], inclusive.

    Returns
    -------
    float
        min gamma^2 in the band (Fig. 16); NaN bins count as 0.

    Raises
    ------
    RecordError
        No bin in the band.

    Examples
    --------
    >>> f = np.arange(5.0)
    >>> frf = FrequencyResponse.from_arrays(f, np.ones(5), np.array([0.1, 0.9, 0.8, 0.95, 0.2]))
    >>> min_coherence(frf, 1.0, 3.0)
    0.8
    """
    mask = frf.band(low, high)
    if not mask.any():
        _band_bins(frf, low, high)
    return float(np.min(np.nan_to_num(frf.coherence[mask], nan=0.0)))


def peak(frf: FrequencyResponse, low: float, high: float) -> tuple[float, float]:
    """Frequency and magnitude of the largest |H| in the band.

    Parameters
    ----------
    frf : FrequencyResponse
        Estimate or model.
    low, high : float
        Band [Hz], inclusive.

    Returns
    -------
    frequency : float
        Bin frequency of max |H| [Hz] (no interpolation between bins).
    magnitude : float
        max |H| in the band.

    Raises
    ------
    RecordError
        No bin in the band, or a non-finite H in it.

    Examples
    --------
    >>> frf = FrequencyResponse.from_arrays(np.arange(5.0), np.array([9, 1, 3, 2, 9.0]))
    >>> peak(frf, 1.0, 3.0)
    (2.0, 3.0)
    """
    mask = _band_bins(frf, low, high)
    mag = np.abs(frf.response[mask])
    i = int(np.argmax(mag))
    return float(frf.frequency[mask][i]), float(mag[i])


def _snr_weights(coherence: np.ndarray) -> np.ndarray:
    """Inverse-variance weights gamma^2 / (1 - gamma^2) of an H1 estimate, clipped."""
    c = np.clip(np.nan_to_num(coherence, nan=0.0), 0.0, _MAX_COHERENCE)
    return c / (1.0 - c)


def delay_from_phase(
    frf: FrequencyResponse, low: float, high: float, weighted: bool = True
) -> float:
    """Constant time delay tau = -d(phase)/d(omega) over a band (Eq. 17).

    Parameters
    ----------
    frf : FrequencyResponse
        Estimate, e.g. FRF_DP from desired to measured pressure (Eq. 16).
    low, high : float
        Band [Hz], inclusive; needs at least two bins.
    weighted : bool
        Weight each bin by gamma^2 / (1 - gamma^2) (coherence clipped to 1 - 1e-6), the
        inverse of the variance of the H1 phase estimate; otherwise all bins weigh the same.

    Returns
    -------
    float
        Delay [s], positive for a lag.

    Raises
    ------
    RecordError
        Fewer than two bins in the band, a non-finite H in it, or all weights zero.

    Notes
    -----
    The paper's Eq. 17 takes tau = delta psi / delta omega between the band limits; here a
    (weighted) least-squares line is fitted through the phase, unwrapped inside the band
    only, against omega = 2 pi f, which uses every bin and is insensitive to a 2 pi offset.
    Unwrapping needs the phase to change by less than pi per bin, i.e.
    tau < 1 / (2 resolution) (2.5 s at 0.2 Hz). The paper finds 0.013 s after compensation.

    Examples
    --------
    >>> f = np.linspace(1.0, 15.0, 71)
    >>> frf = FrequencyResponse.from_arrays(f, np.exp(-2j * np.pi * f * 0.013))
    >>> round(delay_from_phase(frf, 1.0, 15.0), 9)
    0.013
    """
    mask = _band_bins(frf, low, high)
    if mask.sum() < 2:
        raise RecordError(
            f'the band {low:g}-{high:g} Hz holds {mask.sum()} bin; a phase slope needs at least 2'
        )
    omega = 2.0 * np.pi * frf.frequency[mask]
    phase = np.unwrap(np.angle(frf.response[mask]))
    weights = _snr_weights(frf.coherence[mask]) if weighted else np.ones(omega.size)
    if not np.any(weights > 0):
        raise RecordError(f'coherence is zero at every bin of {low:g}-{high:g} Hz')
    slope = np.polyfit(omega, phase, 1, w=np.sqrt(weights))[0]
    return float(-slope)


@dataclass(frozen=True)
class FirstOrderFit:
    """First-order model with delay, G(jw) = K exp(-jw tau) / (jw + a) (Eq. 14).

    Parameters
    ----------
    gain : float
        K [output unit / (input unit s)], e.g. 2.718e4 Pa/(V s) for the valve (Eq. 14).
    pole : float
        a [rad/s], e.g. 0.1045 rad/s.
    delay : float
        tau [s] (0 when not fitted).
    rms_error : float
        Rms of the relative complex residual |H_meas / G - 1| over the fitted bins
        (unweighted, dimensionless).
    low, high : float
        Fitted band [Hz].

    Examples
    --------
    >>> fit = FirstOrderFit(gain=2.718e4, pole=0.1045, delay=0.0, rms_error=0.0,
    ...                     low=0.5, high=15.0)
    >>> round(float(abs(fit.response(1.0))), 1)
    4325.2
    """

    gain: float
    pole: float
    delay: float
    rms_error: float
    low: float
    high: float

    def response(self, frequency: np.ndarray | float) -> np.ndarray:
        """Model response K exp(-jw tau) / (jw + a) at ``frequency`` [Hz].

        Parameters
        ----------
        frequency : numpy.ndarray or float
            Frequency [Hz].

        Returns
        -------
        numpy.ndarray
            Complex response, same shape as ``frequency``.
        """
        w = 2.0 * np.pi * np.asarray(frequency, dtype=float)
        return self.gain * np.exp(-1j * w * self.delay) / (1j * w + self.pole)


def _initial_guess(
    omega: np.ndarray, response: np.ndarray, weights: np.ndarray, fit_delay: bool
) -> tuple[float, float, float]:
    """Closed-form starting values (K, a, tau) for :func:`fit_first_order`.

    The phase of K exp(-jw tau)/(jw + a) is -pi/2 + atan(a / w) - w tau. After removing -pi/2
    (and the 2 pi ambiguity of the unwrapped phase), a weighted linear least-squares fit of
    a / w - w tau gives tau (the slope of Eq. 17) and a (the residual that falls as 1/w).
    """
    phase = np.unwrap(np.angle(response)) + np.pi / 2
    phase -= 2.0 * np.pi * np.round(phase[0] / (2.0 * np.pi))
    basis = [1.0 / omega, -omega] if fit_delay else [1.0 / omega]
    a_mat = np.column_stack(basis) * np.sqrt(weights)[:, None]
    coef = np.linalg.lstsq(a_mat, phase * np.sqrt(weights), rcond=None)[0]
    pole = float(coef[0])
    delay = float(coef[1]) if fit_delay else 0.0
    gain = float(np.median(np.abs(response) * np.hypot(omega, pole)))
    return gain, pole, delay


def fit_first_order(
    frf: FrequencyResponse,
    low: float = 0.5,
    high: float = 15.0,
    fit_delay: bool = True,
    weighting: str = 'snr',
) -> FirstOrderFit:
    """Fit G = K exp(-jw tau) / (jw + a) (Eq. 14) to a measured complex FRF.

    Parameters
    ----------
    frf : FrequencyResponse
        Estimate, e.g. FRF_VP from valve voltage to chamber pressure (Eq. 13).
    low, high : float
        Fitted band [Hz], inclusive; the paper fits 0.5-15 Hz. At least 3 bins.
    fit_delay : bool
        Fit the delay tau as well; otherwise tau = 0 (the paper's Eq. 14 has no delay).
    weighting : {'snr', 'coherence', 'none'}
        Weight of each bin's squared residual: gamma^2 / (1 - gamma^2) (default, the inverse
        of the relative variance of H1; coherence clipped to 1 - 1e-6), gamma^2, or 1.

    Returns
    -------
    FirstOrderFit
        K, a [rad/s], tau [s], the rms relative residual and the band.

    Raises
    ------
    RecordError
        Fewer than 3 bins in the band, a non-finite H in it, all weights zero, or a fit that
        does not converge.
    ParameterError
        Unknown ``weighting``.

    Notes
    -----
    The residual is the relative complex error H_meas / G(p) - 1 = H_meas (jw + a)
    exp(jw tau) / K - 1, real and imaginary parts stacked, each multiplied by the square
    root of its weight, minimised by :func:`scipy.optimize.least_squares` over (ln K, a, tau)
    from the closed-form start of the phase (Eq. 17 slope after removing -pi/2, pole from the
    1/w part of the remaining phase) and K = median(|H| w).

    From an exact model FRF the parameters come back to ~1e-9 relative. From a record the
    pole is the hard parameter: with a = 0.1045 rad/s it only moves the phase by a / w
    (0.033 rad at 0.5 Hz, 0.001 rad at 15 Hz), so it is set by the few lowest bins. The
    slow system (1/a = 9.6 s) remembers input from before each segment, and the window
    taper acts on the output but not on that memory, so even a noise-free record has a
    coherence below one at low frequency (1 - gamma^2 of order (3.6 / (w T_seg))^2: 4e-3 at
    0.5 Hz for 20 s segments). The resulting error in a is random from record to record;
    the bias is small. For a noise-free 400 s record at 1 kHz through the ZOH-discretised
    Eq. 14 model (12-sample delay), 0.05 Hz resolution, Hann window, 16 seeds:

    * overlap 0.5 (39 averages): a scatters by 1.3 % rms with 'snr' weights (worst 2.9 %)
      and by 3.7 % rms with 'coherence' or no weights (worst 7 %);
    * overlap 2/3 (57 averages): a is +0.5 % +/- 0.25 % with 'snr' weights (worst 1.0 %),
      +0.6 % +/- 0.5 % with 'coherence' weights (worst 1.7 %);
    * in every case K is within 3e-4 and tau within 3e-6 s.

    The gain from 2/3 overlap is observed to be much larger than the 1.5 times more
    segments alone would give. So estimate FRF_VP with ``overlap=2/3`` (or longer
    segments) when the pole matters, keep the default 'snr' weights, and expect the pole to
    about 1 %. A record of a ZOH (DAQ) output shows half a sample more delay than its
    integer-sample delay (12.5 ms for 12 samples at 1 kHz).

    Examples
    --------
    >>> f = np.linspace(0.5, 15.0, 146)
    >>> model = FirstOrderFit(2.718e4, 0.1045, 0.012, 0.0, 0.5, 15.0)
    >>> fit = fit_first_order(FrequencyResponse.from_arrays(f, model.response(f)))
    >>> round(fit.gain, 3), round(fit.pole, 7), round(fit.delay, 9)
    (27180.0, 0.1045, 0.012)
    """
    if weighting not in _WEIGHTINGS:
        raise ParameterError(f'weighting must be one of {_WEIGHTINGS}, got {weighting!r}')
    mask = _band_bins(frf, low, high)
    if mask.sum() < 3:
        raise RecordError(
            f'the band {low:g}-{high:g} Hz holds {mask.sum()} bins; a first-order fit needs 3'
        )
    omega = 2.0 * np.pi * frf.frequency[mask]
    h = frf.response[mask]
    if np.any(omega <= 0):
        raise RecordError('the fitted band must not contain 0 Hz')
    coherence = np.nan_to_num(frf.coherence[mask], nan=0.0)
    if weighting == 'snr':
        weights = _snr_weights(coherence)
    elif weighting == 'coherence':
        weights = np.clip(coherence, 0.0, 1.0)
    else:
        weights = np.ones(omega.size)
    if not np.any(weights > 0):
        raise RecordError(f'coherence is zero at every bin of {low:g}-{high:g} Hz')
    sqrt_w = np.sqrt(weights / weights.max())
    gain0, pole0, delay0 = _initial_guess(omega, h, weights, fit_delay)
    if not gain0 > 0:
        raise RecordError(f'the FRF magnitude over {low:g}-{high:g} Hz is zero; nothing to fit')

    def residual(p: np.ndarray) -> np.ndarray:
        delay = p[2] if fit_delay else 0.0
        r = (h * (1j * omega + p[1]) * np.exp(1j * omega * delay) * np.exp(-p[0]) - 1.0) * sqrt_w
        return np.concatenate([r.real, r.imag])

    start = [math.log(gain0), pole0, delay0] if fit_delay else [math.log(gain0), pole0]
    scale = [1.0, max(abs(pole0), 1e-3 * omega.min()), max(abs(delay0), 1.0 / omega.max())]
    result = optimize.least_squares(
        residual,
        np.array(start),
        x_scale=np.array(scale[: len(start)]),
        method='lm',
        xtol=1e-14,
        ftol=1e-14,
        gtol=1e-14,
    )
    if not result.success:
        raise RecordError(f'first-order fit over {low:g}-{high:g} Hz failed: {result.message}')
    p = result.x
    fit = FirstOrderFit(
        gain=float(math.exp(p[0])),
        pole=float(p[1]),
        delay=float(p[2]) if fit_delay else 0.0,
        rms_error=0.0,
        low=float(low),
        high=float(high),
    )
    rel = h / fit.response(frf.frequency[mask]) - 1.0
    return FirstOrderFit(
        gain=fit.gain,
        pole=fit.pole,
        delay=fit.delay,
        rms_error=float(np.sqrt(np.mean(np.abs(rel) ** 2))),
        low=fit.low,
        high=fit.high,
    )
