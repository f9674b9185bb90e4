"""Multiple-input multiple-output H1 estimation with multiple coherence (``docs/table.md``).

The single-input H1 of Eq. (11) generalises to p inputs x and q outputs y: with the cross
spectral matrices G_xx (p x p) and G_xy (p x q) of the same Welch segments (Hann window, as
:func:`pneutdc_analysis.spectral.frf_h1`),

    H1(f) = (G_xx^-1 G_xy)^T               (q x p, output i from input j)

is the least-squares frequency response that explains the outputs by all inputs at once, so
correlated or simultaneous inputs do not bias each other's paths. The *multiple coherence* of
output i,

    gamma_i^2 = G_xy[:, i]^H G_xx^-1 G_xy[:, i] / G_yy[i]

is the fraction of its power the p inputs explain linearly (1 without noise; the ordinary
coherence when p = 1). For the table, the inputs are the floor's heave, pitch and roll and the
outputs the top's, each from four accelerometers through the sensing matrix.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any

import numpy as np
from scipy import signal

from pneutdc_analysis.spectral import (
    FrequencyResponse,
    density_options,
    segment_count,
    segmenting,
)
from pneutdc_common.errors import ParameterError, RecordError

__all__ = ['MimoResponse', 'mimo_h1', 'row_errors']


@dataclass(frozen=True)
class MimoResponse:
    """A MIMO H1 estimate and the spectra it was formed from.

    Parameters
    ----------
    frequency : numpy.ndarray
        One-sided frequency axis [Hz].
    response : numpy.ndarray
        Complex H1, shape (n_f, q, p): ``response[:, i, j]`` from input j to output i.
    multiple_coherence : numpy.ndarray
        gamma_i^2 of each output, shape (n_f, q), in [0, 1].
    input_csd : numpy.ndarray
        G_xx, shape (n_f, p, p) [unit^2/Hz], ``input_csd[:, a, b] = E[conj(X_a) X_b]``.
    cross_csd : numpy.ndarray
        G_xy, shape (n_f, p, q).
    output_psd : numpy.ndarray
        G_yy of each output, shape (n_f, q).
    averages, nperseg : int
        Segments averaged and their length [samples].
    resolution, overlap, sample_rate : float
        [Hz], fraction, [Hz].
    window : str
        Window name.
    """

    frequency: np.ndarray
    response: np.ndarray
    multiple_coherence: np.ndarray
    input_csd: np.ndarray
    cross_csd: np.ndarray
    output_psd: np.ndarray
    averages: int
    resolution: float
    nperseg: int
    overlap: float
    window: str
    sample_rate: float

    @property
    def shape(self) -> tuple[int, int]:
        """(q outputs, p inputs)."""
        return int(self.response.shape[1]), int(self.response.shape[2])

    def element(self, output: int, input: int) -> FrequencyResponse:
        """The path from ``input`` to ``output`` as a :class:`FrequencyResponse`.

        Its ``coherence`` is the multiple coherence of ``output``; the band figures of
        :mod:`pneutdc_analysis.spectral` (``band_rms``, ``min_coherence``...) apply to it.
        """
        return FrequencyResponse(
            frequency=self.frequency,
            response=self.response[:, output, input],
            coherence=self.multiple_coherence[:, output],
            input_psd=self.input_csd[:, input, input].real,
            output_psd=self.output_psd[:, output],
            cross_psd=self.cross_csd[:, input, output],
            averages=self.averages,
            resolution=self.resolution,
            nperseg=self.nperseg,
            overlap=self.overlap,
            window=self.window,
            sample_rate=self.sample_rate,
        )


def _as_channels(name: str, values: np.ndarray) -> np.ndarray:
    x = np.asarray(values, dtype=float)
    if x.ndim != 2:
        raise RecordError(f'{name} records must be 2-D (samples, channels), got shape {x.shape}')
    bad = np.argwhere(~np.isfinite(x))
    if bad.size:
        i, j = (int(v) for v in bad[0])
        raise RecordError(f'{name} channel {j} has a non-finite value at sample {i}')
    return x


def mimo_h1(
    inputs: np.ndarray,
    outputs: np.ndarray,
    sample_rate: float,
    resolution: float = 0.2,
    window: str = 'hann',
    overlap: float = 0.5,
    min_averages: int = 1,
    detrend: str | bool = 'constant',
) -> MimoResponse:
    """MIMO H1 = (G_xx^-1 G_xy)^T and the multiple coherence of each output.

    Parameters
    ----------
    inputs : numpy.ndarray
        Input records, shape (n, p), same instants as ``outputs``.
    outputs : numpy.ndarray
        Output records, shape (n, q).
    sample_rate : float
        [Hz].
    resolution, window, overlap, min_averages, detrend
        As :func:`pneutdc_analysis.spectral.frf_h1` (the paper: 0.2 Hz, Hann, 50 averages).

    Returns
    -------
    MimoResponse

    Raises
    ------
    RecordError
        Records of different lengths, not 2-D, with a non-finite sample, or too short (fewer
        segments than ``min_averages`` or than inputs: G_xx would be singular).
    ParameterError
        Bad sample rate, resolution, overlap or ``min_averages``.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> x = rng.standard_normal((20_000, 2))
    >>> y = np.column_stack([2.0 * x[:, 0] - x[:, 1], 0.5 * x[:, 1]])
    >>> h = mimo_h1(x, y, 1000.0, resolution=1.0)
    >>> np.round(h.response[10].real, 6).tolist()
    [[2.0, -1.0], [0.0, 0.5]]
    """
    x = _as_channels('input', inputs)
    y = _as_channels('output', outputs)
    if x.shape[0] != y.shape[0]:
        raise RecordError(
            f'input and output records must have the same length, got {x.shape[0]} and '
            f'{y.shape[0]} samples'
        )
    nperseg, noverlap, win = segmenting(sample_rate, resolution, overlap, min_averages, window)
    n = x.shape[0]
    averages = segment_count(n, nperseg, noverlap)
    needed = max(int(min_averages), x.shape[1])  # G_xx is singular with fewer than p segments
    if averages < needed:
        raise RecordError(
            f'record of {n} samples ({n / sample_rate:.4g} s) is too short for {resolution:g} Hz '
            f'resolution: {x.shape[1]} inputs need at least {needed} averages, it gives '
            f'{averages}'
        )
    kwargs = density_options(sample_rate, win, noverlap, detrend)
    xt, yt = x.T, y.T
    frequency, gxx = signal.csd(xt[:, None, :], xt[None, :, :], **kwargs)  # (p, p, f)
    _, gxy = signal.csd(xt[:, None, :], yt[None, :, :], **kwargs)  # (p, q, f)
    _, gyy = signal.welch(yt, **kwargs)  # (q, f)
    gxx = np.moveaxis(gxx, -1, 0)
    gxy = np.moveaxis(gxy, -1, 0)
    gyy = gyy.T
    response = np.full((frequency.size, y.shape[1], x.shape[1]), np.nan + 0j)
    coherence = np.full((frequency.size, y.shape[1]), np.nan)
    ok = np.all(np.diagonal(gxx, axis1=1, axis2=2).real > 0, axis=1)
    if ok.any():
        solved = np.linalg.solve(gxx[ok], gxy[ok])  # (f, p, q) = G_xx^-1 G_xy
        response[ok] = np.swapaxes(solved, 1, 2)
        explained = np.einsum('fpq,fpq->fq', gxy[ok].conj(), solved).real
        with np.errstate(divide='ignore', invalid='ignore'):
            coherence[ok] = np.where(gyy[ok] > 0, explained / gyy[ok], np.nan)
    return MimoResponse(
        frequency=frequency,
        response=response,
        multiple_coherence=np.clip(coherence, 0.0, 1.0),
        input_csd=gxx,
        cross_csd=gxy,
        output_psd=gyy,
        averages=averages,
        resolution=sample_rate / nperseg,
        nperseg=nperseg,
        overlap=noverlap / nperseg,
        window=str(window),
        sample_rate=float(sample_rate),
    )


def row_errors(
    estimate: MimoResponse,
    analytic: np.ndarray,
    band: tuple[float, float] = (1.0, 100.0),
    min_coherence: float = 0.95,
) -> dict[str, Any]:
    """Relative error of each output's row of H against an analytic matrix.

    For output i and every bin in ``band`` where its multiple coherence exceeds
    ``min_coherence``: |H_est[i, :] - H[i, :]|_2 / |H[i, :]|_2 (the response of one output to
    all inputs, cross terms in the scale of the row).

    Parameters
    ----------
    estimate : MimoResponse
        The estimate.
    analytic : numpy.ndarray
        The model at ``estimate.frequency``, shape (n_f, q, p).
    band : (float, float)
        [Hz].
    min_coherence : float
        Bins with a lower multiple coherence are left out.

    Returns
    -------
    dict
        ``max_relative_error`` (over all outputs), per output ``max_relative_error`` and
        ``bins_compared``.
    """
    h = np.asarray(analytic)
    if h.shape != estimate.response.shape:
        raise ParameterError(
            f'analytic response has shape {h.shape}, the estimate {estimate.response.shape}'
        )
    f = estimate.frequency
    in_band = (f >= band[0]) & (f <= band[1])
    per_output = []
    worst = 0.0
    for i in range(h.shape[1]):
        mask = in_band & (estimate.multiple_coherence[:, i] > min_coherence)
        diff = np.linalg.norm(estimate.response[mask, i, :] - h[mask, i, :], axis=1)
        err = diff / np.linalg.norm(h[mask, i, :], axis=1)
        top = float(err.max()) if err.size else math.nan
        per_output.append({'max_relative_error': top, 'bins_compared': int(mask.sum())})
        if err.size:
            worst = max(worst, top)
    return {'max_relative_error': worst, 'outputs': per_output}
