"""One-third octave band rms velocity of a vibration record (paper Fig. 15).

The paper classifies its floor vibration (the "VC-C" and "VC-A" conditions, 23.0 and
321 um/s rms) with the generic vibration criteria, which are rms velocities per base-10
one-third octave band (Gordon 1999; IEST-RP-CC012; see :mod:`pneutdc_plant.criteria`).
This module turns an acceleration record into those band velocities and checks them
against the criteria.

Method: Welch PSD of the acceleration (Hann window, 50 % overlap, constant detrend,
one-sided density) divided by (2 pi f)^2 gives the velocity PSD [(m/s)^2/Hz]; each bin
covers [f - df/2, f + df/2] and contributes to a band in proportion to the part of that
interval inside the band edges; the square root of each band's integral is the band rms
velocity [m/s].
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
from scipy import signal

from pneutdc_common.errors import ParameterError, RecordError
from pneutdc_plant.criteria import CRITERIA, criterion, third_octave_bands

__all__ = [
    'ThirdOctaveSpectrum',
    'classify',
    'criterion_met',
    'third_octave_velocity',
]

#: Bins the narrowest (lowest) band must span at the default resolution.
MIN_BINS_PER_BAND = 4

#: Relative tolerance of a criterion check, so that a level exactly at the criterion passes.
_LEVEL_RTOL = 1e-9


@dataclass(frozen=True)
class ThirdOctaveSpectrum:
    """Rms velocity per base-10 one-third octave band.

    Parameters
    ----------
    centres : numpy.ndarray
        Exact band centres 10^(n/10) [Hz].
    edges : numpy.ndarray
        Shape (n, 2): lower and upper band edges [Hz].
    velocity : numpy.ndarray
        Rms velocity in each band [m/s].
    resolution : float or None
        Frequency resolution of the PSD the bands were integrated from [Hz]; None when
        unknown (e.g. a spectrum built by hand).

    Examples
    --------
    >>> s = ThirdOctaveSpectrum(np.array([1.0]), np.array([[0.89, 1.12]]), np.array([3e-6]))
    >>> s.to_dict()['velocity']
    [3e-06]
    """

    centres: np.ndarray
    edges: np.ndarray
    velocity: np.ndarray
    resolution: float | None = None

    def __post_init__(self) -> None:
        n = np.shape(self.centres)
        if len(n) != 1 or np.shape(self.velocity) != n or np.shape(self.edges) != (n[0], 2):
            raise ParameterError(
                f'ThirdOctaveSpectrum needs centres (n,), edges (n, 2) and velocity (n,), got '
                f'{np.shape(self.centres)}, {np.shape(self.edges)} and {np.shape(self.velocity)}'
            )

    @property
    def total_rms(self) -> float:
        """Rms velocity over all bands, sqrt(sum of band velocity^2) [m/s]."""
        return float(np.sqrt(np.sum(np.asarray(self.velocity) ** 2)))

    def to_dict(self) -> dict[str, object]:
        """JSON-serialisable copy with lists (frequencies in Hz, velocities in m/s).

        Returns
        -------
        dict
            Keys 'centres', 'edges' (list of [low, high]), 'velocity', 'resolution' and
            'units'.
        """
        return {
            'centres': [float(c) for c in self.centres],
            'edges': [[float(lo), float(hi)] for lo, hi in np.asarray(self.edges)],
            'velocity': [float(v) for v in self.velocity],
            'resolution': None if self.resolution is None else float(self.resolution),
            'units': {'centres': 'Hz', 'edges': 'Hz', 'velocity': 'm/s', 'resolution': 'Hz'},
        }


def _band_power(
    frequency: np.ndarray, density: np.ndarray, df: float, edges: np.ndarray
) -> np.ndarray:
    """Integrate a density over bands, weighting each bin by its fraction inside the band."""
    lo_bin = frequency - df / 2
    hi_bin = frequency + df / 2
    overlap = np.minimum(hi_bin[None, :], edges[:, 1:2]) - np.maximum(
        lo_bin[None, :], edges[:, 0:1]
    )
    return np.clip(overlap, 0.0, None) @ density


def third_octave_velocity(
    acceleration: np.ndarray,
    sample_rate: float,
    low: float = 1.0,
    high: float = 100.0,
    resolution: float | None = None,
) -> ThirdOctaveSpectrum:
    """Rms velocity per one-third octave band from an acceleration record (Fig. 15).

    Parameters
    ----------
    acceleration : numpy.ndarray
        Acceleration record [m/s^2], 1-D, finite.
    sample_rate : float
        Sample rate [Hz].
    low, high : float
        Bands whose exact centre lies in [low, high] [Hz] (default 1-100 Hz, as Fig. 15).
    resolution : float, optional
        PSD resolution [Hz]. By default the coarsest that lets the narrowest (lowest) band,
        0.23 x its centre wide, span at least 4 bins: 0.058 Hz, i.e. 17.3 s segments, for a
        1 Hz lowest band.

    Returns
    -------
    ThirdOctaveSpectrum
        Band centres, edges and rms velocities [m/s], and the realised resolution.

    Raises
    ------
    RecordError
        Record not 1-D, with a non-finite sample (the index is named), or shorter than one
        segment at the (default or given) resolution (the needed length is named).
    ParameterError
        Non-positive sample rate or resolution, a resolution coarser than the narrowest band,
        band limits that hold no band, or a top band above the Nyquist frequency.

    Notes
    -----
    Dividing the acceleration PSD by (2 pi f)^2 integrates in the frequency domain, so a DC
    offset or drift of the accelerometer does not accumulate (the 0 Hz bin is dropped).
    The Hann window spreads a line over about 4 bins; with 4 or more bins per band the part
    of a line at a band's centre that leaks into the neighbours is below 0.1 %. A band edge
    cutting a bin takes the bin's power in proportion to the cut, so a flat spectrum is
    integrated exactly. The estimate is an average over the record: a record with few
    segments gives a band velocity with a random error of about 1 / sqrt(averages x bins).

    Examples
    --------
    >>> fs = 1000.0
    >>> t = np.arange(60_000) / fs
    >>> v_rms = 10e-6  # m/s
    >>> accel = v_rms * np.sqrt(2) * 2 * np.pi * 10.0 * np.cos(2 * np.pi * 10.0 * t)
    >>> s = third_octave_velocity(accel, fs, 1.0, 100.0)
    >>> round(float(s.velocity[s.centres == 10.0][0]) * 1e6, 2)
    10.0
    """
    a = np.asarray(acceleration, dtype=float)
    if a.ndim != 1:
        raise RecordError(f'acceleration record must be 1-D, got shape {a.shape}')
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        raise RecordError(
            f'acceleration record has a non-finite value ({a[bad[0]]}) at sample {int(bad[0])}'
        )
    if not (math.isfinite(sample_rate) and sample_rate > 0):
        raise ParameterError(f'sample_rate must be a positive number of Hz, got {sample_rate}')
    centres, edges = third_octave_bands(low, high)
    if centres.size == 0:
        raise ParameterError(f'no one-third octave band has its centre in {low:g}-{high:g} Hz')
    nyquist = sample_rate / 2
    if edges[-1, 1] > nyquist:
        raise ParameterError(
            f'the {centres[-1]:.4g} Hz band reaches {edges[-1, 1]:.4g} Hz, above the Nyquist '
            f'frequency {nyquist:g} Hz of a {sample_rate:g} Hz record; lower `high`'
        )
    narrowest = float(edges[0, 1] - edges[0, 0])
    n = a.size
    duration = n / sample_rate
    if resolution is None:
        nperseg = math.ceil(MIN_BINS_PER_BAND * sample_rate / narrowest)
        if nperseg > n:
            raise RecordError(
                f'record of {n} samples ({duration:.4g} s at {sample_rate:g} Hz) cannot resolve '
                f'the {centres[0]:.3g} Hz one-third octave band ({narrowest:.3g} Hz wide) with '
                f'{MIN_BINS_PER_BAND} bins: one Hann segment of {nperseg} samples '
                f'({nperseg / sample_rate:.4g} s) is needed; use a longer record or raise `low`'
            )
    else:
        if not (math.isfinite(resolution) and resolution > 0):
            raise ParameterError(f'resolution must be a positive number of Hz, got {resolution}')
        nperseg = max(2, round(sample_rate / resolution))
        if sample_rate / nperseg > narrowest:
            raise ParameterError(
                f'resolution {sample_rate / nperseg:.4g} Hz is coarser than the narrowest band '
                f'({narrowest:.3g} Hz wide at {centres[0]:.3g} Hz)'
            )
        if nperseg > n:
            raise RecordError(
                f'record of {n} samples ({duration:.4g} s at {sample_rate:g} Hz) is too short '
                f'for {resolution:g} Hz resolution: one Hann segment needs {nperseg} samples '
                f'({nperseg / sample_rate:.4g} s)'
            )
    frequency, accel_psd = signal.welch(
        a,
        fs=sample_rate,
        window='hann',
        nperseg=nperseg,
        noverlap=nperseg // 2,
        detrend='constant',
        scaling='density',
    )
    with np.errstate(divide='ignore', invalid='ignore'):
        velocity_psd = np.where(frequency > 0, accel_psd / (2 * np.pi * frequency) ** 2, 0.0)
    df = sample_rate / nperseg
    power = _band_power(frequency, velocity_psd, df, edges)
    return ThirdOctaveSpectrum(
        centres=centres, edges=edges, velocity=np.sqrt(power), resolution=df
    )


def _defined_levels(spectrum: ThirdOctaveSpectrum, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Criterion levels and band velocities where the criterion is defined."""
    level = np.asarray(criterion(name).level(np.asarray(spectrum.centres)), dtype=float)
    defined = np.isfinite(level)
    return level[defined], np.asarray(spectrum.velocity, dtype=float)[defined]


def criterion_met(spectrum: ThirdOctaveSpectrum, name: str) -> bool:
    """Whether every band where a criterion is defined is at or below its level.

    Parameters
    ----------
    spectrum : ThirdOctaveSpectrum
        Band rms velocities [m/s].
    name : str
        Criterion name, e.g. 'VC-C' (see :data:`pneutdc_plant.criteria.CRITERIA`).

    Returns
    -------
    bool
        True when ``velocity <= level`` (relative tolerance 1e-9) in every band whose centre
        lies where the criterion is defined (1-80 Hz for VC-C..VC-M, 4-80 Hz for VC-A, VC-B
        and the ISO curves).

    Raises
    ------
    RecordError
        The spectrum has no band where the criterion is defined.
    ParameterError
        Unknown criterion name.

    Examples
    --------
    >>> c = np.array([10.0])
    >>> s = ThirdOctaveSpectrum(c, np.array([[8.9, 11.2]]), np.array([10e-6]))
    >>> criterion_met(s, 'VC-C'), criterion_met(s, 'VC-D')
    (True, False)
    """
    level, velocity = _defined_levels(spectrum, name)
    if level.size == 0:
        c = np.asarray(spectrum.centres)
        span = f'{c[0]:.3g}-{c[-1]:.3g} Hz' if c.size else 'no band'
        raise RecordError(f'the spectrum ({span}) has no band where {name} is defined')
    return bool(np.all(velocity <= level * (1 + _LEVEL_RTOL)))


def classify(spectrum: ThirdOctaveSpectrum) -> str | None:
    """Most stringent vibration criterion a spectrum meets.

    Parameters
    ----------
    spectrum : ThirdOctaveSpectrum
        Band rms velocities [m/s].

    Returns
    -------
    str or None
        Name of the last criterion of :data:`~pneutdc_plant.criteria.CRITERIA` (ordered from
        the most lenient, 'ISO workshop', to the most stringent, 'VC-M') that
        :func:`criterion_met` accepts; None if the spectrum meets none.

    Notes
    -----
    Criteria with no band defined in the spectrum are skipped (e.g. VC-A and VC-B, defined
    from 4 Hz, for a spectrum of 1-3 Hz only). Because VC-C..VC-M also cover 1-4 Hz, a
    spectrum with much vibration below 4 Hz can meet VC-A but not VC-C.

    Examples
    --------
    >>> c = np.array([10.0])
    >>> classify(ThirdOctaveSpectrum(c, np.array([[8.9, 11.2]]), np.array([10e-6])))
    'VC-C'
    """
    best = None
    for name in CRITERIA:
        level, velocity = _defined_levels(spectrum, name)
        if level.size and np.all(velocity <= level * (1 + _LEVEL_RTOL)):
            best = name
    return best
