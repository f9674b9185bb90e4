"""Welch averages pooled over stretches of a record, and their running form for a live view.

The H1 estimate of the paper (Eq. 11) averages the auto and cross spectra of Hann-windowed
segments. Here the same segments are averaged when they come from several stretches of one
bag (the passive and active stretches :mod:`pneutdc_analysis.selection` cuts out of a bag in
which TDC was toggled: no segment straddles a cut), or arrive a few at a time (the
``transmissibility`` node's streaming mode). Every block of complete segments goes through
:func:`pneutdc_analysis.spectral.frf_h1` (scipy's Welch and CSD); the block means are
weighted by their segment counts, and :func:`pneutdc_analysis.spectral.h1_from_spectra`
forms H1 and the coherence. A record fed in any number of pieces therefore gives exactly the
segments, and to rounding the numbers, of :func:`~pneutdc_analysis.spectral.frf_h1` on the
whole record (``tests/pneutdc_analysis/test_selection.py``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pneutdc_analysis import octave, spectral
from pneutdc_common.errors import RecordError

__all__ = ['RunningTransmissibility', 'pooled_third_octave', 'pooled_transmissibility']

Stretches = Sequence[tuple[int, int]]


class RunningTransmissibility:
    """H1 transmissibility (Eq. 11) averaged over the segments seen so far.

    Parameters
    ----------
    sample_rate : float
        Sample rate [Hz].
    resolution : float
        Frequency resolution [Hz]: segments of ``round(sample_rate / resolution)`` samples.
    window : str
        Window (the paper: Hann).
    overlap : float
        Overlap of consecutive segments, a fraction in [0, 1).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> b = rng.standard_normal(20_000)
    >>> run = RunningTransmissibility(1000.0, 1.0)
    >>> for k in range(0, b.size, 3_333):
    ...     _ = run.add(b[k : k + 3_333], 0.5 * b[k : k + 3_333])
    >>> run.averages, round(spectral.band_rms(run.result(), 1.6, 10.0), 6)
    (39, 0.5)
    """

    def __init__(
        self,
        sample_rate: float,
        resolution: float = 0.2,
        window: str = 'hann',
        overlap: float = 0.5,
    ) -> None:
        self.nperseg, self.noverlap, _ = spectral.segmenting(
            sample_rate, resolution, overlap, 1, window
        )
        self.sample_rate = float(sample_rate)
        self.resolution = float(resolution)
        self.window = window
        self.overlap = float(overlap)
        self._step = self.nperseg - self.noverlap
        self.restart()

    def restart(self) -> None:
        """Forget every segment and the samples waiting for one."""
        self._base: list[np.ndarray] = []
        self._payload: list[np.ndarray] = []
        self._pending = 0
        self._sums: list[np.ndarray] | None = None
        self._frequency = np.zeros(0)
        self.averages = 0
        self.samples = 0

    def cut(self) -> None:
        """End the current stretch: the samples waiting for a segment are dropped."""
        self._base.clear()
        self._payload.clear()
        self._pending = 0

    def add(self, base: np.ndarray, payload: np.ndarray) -> int:
        """Add samples (base and payload acceleration, same instants); return new segments."""
        b = np.asarray(base, dtype=float).ravel()
        p = np.asarray(payload, dtype=float).ravel()
        if b.size != p.size:
            raise RecordError(f'base and payload blocks differ in length: {b.size}, {p.size}')
        if b.size == 0:
            return 0
        self._base.append(b)
        self._payload.append(p)
        self._pending += b.size
        self.samples += b.size
        if self._pending < self.nperseg:
            return 0
        allb, allp = np.concatenate(self._base), np.concatenate(self._payload)
        k = spectral.segment_count(allb.size, self.nperseg, self.noverlap)
        used = self.nperseg + (k - 1) * self._step
        frf = spectral.frf_h1(
            allb[:used],
            allp[:used],
            self.sample_rate,
            resolution=self.sample_rate / self.nperseg,
            window=self.window,
            overlap=self.noverlap / self.nperseg,
        )
        parts = [frf.input_psd * k, frf.output_psd * k, frf.cross_psd * k]
        if self._sums is None:
            self._sums = parts
            self._frequency = frf.frequency
        else:
            self._sums = [a + b for a, b in zip(self._sums, parts, strict=True)]
        self.averages += k
        rest = k * self._step
        self._base, self._payload = [allb[rest:]], [allp[rest:]]
        self._pending = allb.size - rest
        return k

    def result(self) -> spectral.FrequencyResponse:
        """The H1 estimate over every segment so far.

        Raises
        ------
        RecordError
            Before the first complete segment.
        """
        if self._sums is None or self.averages == 0:
            raise RecordError(
                f'no complete segment yet: {self.samples} samples seen, one segment needs '
                f'{self.nperseg} ({self.nperseg / self.sample_rate:.4g} s at '
                f'{self.sample_rate:g} Hz)'
            )
        n = self.averages
        gxx, gyy, gxy = (x / n for x in self._sums)
        return spectral.h1_from_spectra(
            self._frequency,
            gxx,
            gyy,
            gxy,
            averages=n,
            nperseg=self.nperseg,
            noverlap=self.noverlap,
            window=self.window,
            sample_rate=self.sample_rate,
        )


def _describe(stretches: Stretches, fs: float) -> str:
    longest = max((b - a for a, b in stretches), default=0)
    return f'{len(stretches)} stretch(es), the longest {longest} samples ({longest / fs:.4g} s)'


def pooled_transmissibility(
    base: np.ndarray,
    payload: np.ndarray,
    sample_rate: float,
    stretches: Stretches,
    *,
    resolution: float = 0.2,
    window: str = 'hann',
    overlap: float = 0.5,
) -> spectral.FrequencyResponse:
    """H1 (Eq. 11) averaged over the segments of several stretches of one record.

    Parameters
    ----------
    base, payload : numpy.ndarray
        The whole record [m/s^2].
    sample_rate : float
        [Hz].
    stretches : sequence of (int, int)
        Index ranges ``[start, stop)`` into the record; no segment crosses a boundary.
    resolution, window, overlap
        As :func:`pneutdc_analysis.spectral.frf_h1`.

    Returns
    -------
    FrequencyResponse
        ``averages`` counts the segments of every stretch.

    Raises
    ------
    RecordError
        When no stretch holds one segment (the longest stretch and the segment are named).
    """
    run = RunningTransmissibility(sample_rate, resolution, window, overlap)
    for start, stop in stretches:
        run.add(base[start:stop], payload[start:stop])
        run.cut()
    if run.averages == 0:
        raise RecordError(
            f'{_describe(stretches, sample_rate)}: too short for {resolution:g} Hz resolution: '
            f'one segment needs {run.nperseg} samples ({run.nperseg / sample_rate:.4g} s)'
        )
    return run.result()


def pooled_third_octave(
    acceleration: np.ndarray,
    sample_rate: float,
    stretches: Stretches,
    low: float = 1.0,
) -> octave.ThirdOctaveSpectrum:
    """One-third octave band velocities (Fig. 15) averaged over several stretches.

    Each stretch long enough for one PSD segment gives its band powers
    (:func:`pneutdc_analysis.octave.third_octave_velocity`); they are averaged with the
    stretch's segment count as weight, which is the band integral of the pooled PSD.

    Raises
    ------
    RecordError
        When no stretch is long enough (the error of the longest stretch, with the count).
    """
    spectra, weights = [], []
    error: RecordError | None = None
    for start, stop in sorted(stretches, key=lambda s: s[0] - s[1]):
        try:
            spec = octave.third_octave_velocity(acceleration[start:stop], sample_rate, low=low)
        except RecordError as exc:
            error = error or exc
            continue
        assert spec.resolution is not None
        nperseg = round(sample_rate / spec.resolution)
        spectra.append(spec)
        weights.append(spectral.segment_count(stop - start, nperseg, nperseg // 2))
    if not spectra:
        assert error is not None
        raise RecordError(f'{_describe(stretches, sample_rate)}: {error}') from None
    if len(spectra) == 1:
        return spectra[0]
    w = np.asarray(weights, dtype=float)
    power = sum(wi * np.asarray(s.velocity) ** 2 for wi, s in zip(w, spectra, strict=True))
    first = spectra[0]
    return octave.ThirdOctaveSpectrum(
        first.centres, first.edges, np.sqrt(power / w.sum()), first.resolution
    )
