"""Figures in the layout of the paper (Figs. 8, 10, 12, 14, 15, 16, 18), written as PNG files.

Every function draws on its own :class:`matplotlib.figure.Figure`, rendered by the Agg
(raster, headless) canvas, and returns the path it wrote. pyplot is not used: there is no
global figure list to leak, no backend is switched for the caller (an interactive session
that imports this module keeps its backend and its figures), and the functions are safe to
call from a ROS executor thread. A figure is freed when the function returns.

Frequency axes are logarithmic, quantities are labelled with their units (Hz, um/s, deg,
s), and a small grey caption names the method or the source of the data drawn.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import os
from pathlib import Path
from typing import Any

from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.layout_engine import ConstrainedLayoutEngine
import numpy as np

from pneutdc_analysis.octave import ThirdOctaveSpectrum
from pneutdc_analysis.spectral import FirstOrderFit, FrequencyResponse, band_rms
from pneutdc_common.errors import ParameterError, RecordError
from pneutdc_plant.criteria import CRITERIA, criterion

__all__ = [
    'COHERENCE_THRESHOLD',
    'criteria_in_axes',
    'draw_coherence',
    'draw_third_octave',
    'draw_transmissibility',
    'low_coherence_spans',
    'plot_coherence',
    'plot_frf',
    'plot_third_octave',
    'plot_time_history',
    'plot_transmissibility',
    'plot_trend',
]

#: Coherence below which a bin is shaded as unreliable (the default threshold) [-]. At 0.9
#: and 20 averages the random error of |H1| is about 8 % (Bendat & Piersol,
#: sqrt(1 - g^2) / (|g| sqrt(2 n))).
COHERENCE_THRESHOLD = 0.9

_DPI = 110
_CAPTION_STYLE: dict[str, Any] = {'fontsize': 7, 'color': '0.35', 'ha': 'left', 'va': 'bottom'}


def _new_figure(rows: int, height: float = 3.0) -> tuple[Figure, list[Axes]]:
    fig = Figure(figsize=(7.0, 0.6 + height * rows), layout='constrained')
    axes = fig.subplots(rows, 1, squeeze=False)[:, 0].tolist()
    return fig, axes


def _save(fig: Figure, path: str | os.PathLike[str], caption: str) -> Path:
    """Write the figure (with a caption strip at the bottom) and return the path."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    if caption:
        lines = caption.count('\n') + 1
        strip = min(0.25, 0.03 * lines * 5.0 / fig.get_figheight())
        engine = fig.get_layout_engine()
        if isinstance(engine, ConstrainedLayoutEngine):
            engine.set(rect=(0.0, strip, 1.0, 1.0 - strip))
        fig.text(0.01, 0.005, caption, **_CAPTION_STYLE)
    fig.savefig(out, dpi=_DPI)
    fig.clear()
    return out


def _check_curves(curves: Mapping[str, object], what: str) -> None:
    if not curves:
        raise ParameterError(f'{what}: nothing to plot (empty mapping)')


def _check_band(band: tuple[float, float]) -> tuple[float, float]:
    low, high = (float(b) for b in band)
    if not 0 < low < high:
        raise ParameterError(f'plot band must satisfy 0 < low < high, got {band} Hz')
    return low, high


def _in_band(frf: FrequencyResponse, band: tuple[float, float]) -> np.ndarray:
    mask = (frf.frequency >= band[0]) & (frf.frequency <= band[1]) & (frf.frequency > 0)
    return mask


def low_coherence_spans(
    curves: Mapping[str, FrequencyResponse],
    threshold: float = COHERENCE_THRESHOLD,
    band: tuple[float, float] = (0.5, 100.0),
) -> list[tuple[float, float]]:
    """Frequency spans where a measured coherence is below ``threshold`` (what is shaded).

    Parameters
    ----------
    curves : Mapping[str, FrequencyResponse]
        Estimates; model curves (``averages == 0``) are ignored.
    threshold : float
        Coherence threshold in [0, 1].
    band : tuple of float
        Frequency range drawn [Hz]; spans are clipped to it.

    Returns
    -------
    list of (float, float)
        Merged [low, high] spans [Hz]: each bin whose coherence is below the threshold (or
        not finite) in any curve covers its centre +/- half a resolution.

    Examples
    --------
    >>> import dataclasses
    >>> f = np.arange(0.0, 6.0)
    >>> frf = FrequencyResponse.from_arrays(f, np.ones(6), np.array([1, .2, .3, 1, .1, 1]))
    >>> frf = dataclasses.replace(frf, averages=10)
    >>> low_coherence_spans({'a': frf}, 0.9, (0.5, 5.0))
    [(0.5, 2.5), (3.5, 4.5)]
    """
    if not 0.0 <= threshold <= 1.0:
        raise ParameterError(f'coherence threshold must be in [0, 1], got {threshold}')
    spans: list[tuple[float, float]] = []
    for frf in curves.values():
        if not frf.averages:
            continue
        f = frf.frequency
        df = frf.resolution
        low = ~(frf.coherence >= threshold)
        keep = low & (f + df / 2 > band[0]) & (f - df / 2 < band[1]) & (f > 0)
        for fc in f[keep]:
            spans.append((max(band[0], fc - df / 2), min(band[1], fc + df / 2)))
    spans.sort()
    merged: list[tuple[float, float]] = []
    for lo, hi in spans:
        if merged and lo <= merged[-1][1] + 1e-9:
            merged[-1] = (merged[-1][0], max(merged[-1][1], hi))
        else:
            merged.append((lo, hi))
    return [(float(lo), float(hi)) for lo, hi in merged]


def _shade_low_coherence(
    ax: Axes, spans: list[tuple[float, float]], threshold: float, text: bool
) -> None:
    """Grey the spans where the measured coherence is below the threshold."""
    for k, (lo, hi) in enumerate(spans):
        label = f'coherence < {threshold:g}' if k == 0 else None
        ax.axvspan(lo, hi, color='0.88', zorder=0, lw=0, label=label)
    if text and spans:
        lo, hi = max(spans, key=lambda s: s[1] / s[0])
        ax.text(
            np.sqrt(lo * hi),
            0.97,
            f'coherence\n< {threshold:g}',
            transform=ax.get_xaxis_transform(),
            ha='center',
            va='top',
            fontsize=7,
            color='0.3',
        )


def _method(frf: FrequencyResponse) -> str:
    if frf.averages:
        return (
            f'{frf.window} window, {frf.averages} averages, {frf.resolution:.3g} Hz resolution, '
            f'{frf.overlap:.0%} overlap'
        )
    return 'model/analytic response'


def _rms_label(name: str, frf: FrequencyResponse) -> str:
    try:
        rms = band_rms(frf, 1.6, 10.0)
    except RecordError:
        return name
    return f'{name} (rms 1.6-10 Hz: {rms:.3g})'


def draw_transmissibility(
    curves: Mapping[str, FrequencyResponse],
    *,
    band: tuple[float, float] = (0.5, 100.0),
    analytic: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
    points: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
    segments: Mapping[str, Sequence[tuple[float, float, float]]] | None = None,
    coherence_threshold: float = COHERENCE_THRESHOLD,
    title: str = '',
) -> Figure:
    """The figure of :func:`plot_transmissibility`, not yet saved (for tests and callers)."""
    _check_curves(curves, 'plot_transmissibility')
    band = _check_band(band)
    fig, (ax_lin, ax_log, ax_ph) = _new_figure(3, height=2.7)
    for name, frf in curves.items():
        mask = _in_band(frf, band)
        label = _rms_label(name, frf)
        f = frf.frequency[mask]
        (line,) = ax_lin.plot(f, frf.magnitude[mask], lw=1.2, label=label)
        ax_log.plot(f, frf.magnitude[mask], lw=1.2, color=line.get_color())
        phase = np.degrees(np.angle(frf.response[mask]))
        ax_ph.plot(f, phase, '.', ms=1.6, color=line.get_color())
    for name, (freq, resp) in (analytic or {}).items():
        f = np.asarray(freq, dtype=float)
        resp = np.asarray(resp)
        keep = (f >= band[0]) & (f <= band[1]) & (f > 0)
        (line,) = ax_lin.plot(f[keep], np.abs(resp[keep]), '--', lw=1.0, label=name)
        ax_log.plot(f[keep], np.abs(resp[keep]), '--', lw=1.0, color=line.get_color())
        if np.iscomplexobj(resp):
            ph = np.degrees(np.angle(resp[keep]))
            ax_ph.plot(f[keep], ph, '--', lw=1.0, color=line.get_color())
    for name, (freq, mag) in (points or {}).items():
        f = np.asarray(freq, dtype=float)
        m = np.asarray(mag, dtype=float)
        keep = (f >= band[0]) & (f <= band[1]) & (f > 0)
        (line,) = ax_lin.plot(f[keep], m[keep], 'kx', ms=4, mew=1.0, label=name)
        ax_log.plot(f[keep], m[keep], 'kx', ms=4, mew=1.0)
    for k, (name, bars) in enumerate((segments or {}).items()):
        color = f'C{(len(curves) + len(analytic or {}) + k) % 10}'
        for j, (lo, hi, level) in enumerate(bars):
            for ax in (ax_lin, ax_log):
                label = name if (j == 0 and ax is ax_lin) else '_nolegend_'
                ax.hlines(level, lo, hi, colors=color, lw=2.0, alpha=0.7, label=label)
    spans = low_coherence_spans(curves, coherence_threshold, band)
    ax_log.axhline(1.0, color='0.4', lw=0.8, ls=':')
    panels = ((ax_lin, '(a) linear scale'), (ax_log, '(b) logarithmic scale'))
    for ax, tag in (*panels, (ax_ph, '(c) phase')):
        ax.set_xscale('log')
        ax.set_xlim(*band)
        _shade_low_coherence(ax, spans, coherence_threshold, text=ax is ax_lin)
        ax.grid(True, which='both', alpha=0.35)
        ax.set_xlabel('frequency [Hz]')
        ax.set_title(tag, fontsize=9)
    ax_lin.set_ylim(bottom=0.0)
    ax_lin.set_ylabel('transmissibility |T| [-]')
    ax_log.set_yscale('log')
    ax_log.set_ylabel('transmissibility |T| [-]')
    ax_ph.set_ylim(-180.0, 180.0)
    ax_ph.set_yticks([-180, -90, 0, 90, 180])
    ax_ph.set_ylabel('phase of T [deg]')
    ax_lin.legend(fontsize=7, loc='upper right')
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def plot_transmissibility(
    curves: Mapping[str, FrequencyResponse],
    path: str | os.PathLike[str],
    *,
    band: tuple[float, float] = (0.5, 100.0),
    analytic: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
    points: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
    segments: Mapping[str, Sequence[tuple[float, float, float]]] | None = None,
    coherence_threshold: float = COHERENCE_THRESHOLD,
    title: str = '',
    caption: str | None = None,
) -> Path:
    """Transmissibility magnitude (linear and logarithmic) and phase, as the paper's Fig. 14.

    Parameters
    ----------
    curves : Mapping[str, FrequencyResponse]
        Label -> transmissibility estimate (Eq. 11), e.g. {'passive': ..., 'TDC': ...}.
    path : str or os.PathLike
        Output PNG file; parent directories are created.
    band : tuple of float
        Frequency range drawn [Hz].
    analytic : Mapping[str, tuple of numpy.ndarray], optional
        Label -> (frequency [Hz], response, complex or magnitude), drawn dashed (overlays:
        the analytic passive |T|, the reference model); a complex response also in the phase
        panel.
    points : Mapping[str, tuple of numpy.ndarray], optional
        Label -> (frequency [Hz], |T|), drawn as crosses (digitised published points).
    segments : Mapping[str, sequence of (float, float, float)], optional
        Label -> (low [Hz], high [Hz], |T|) bars: a published band figure drawn over its band.
    coherence_threshold : float
        Bins whose measured coherence is below this are shaded (:func:`low_coherence_spans`).
    title : str
        Figure title.
    caption : str, optional
        Caption text; by default the estimator and its settings.

    Returns
    -------
    pathlib.Path
        The written file.

    Notes
    -----
    Panel (a) has a linear |T| axis, panel (b) a logarithmic one with the |T| = 1 line,
    panel (c) the phase of T in degrees. The grey spans are where the measured coherence of
    a curve is below ``coherence_threshold``. Each legend entry gives the rms of |T| over
    1.6-10 Hz (the paper: active 0.21, passive 1.95).
    """
    fig = draw_transmissibility(
        curves,
        band=band,
        analytic=analytic,
        points=points,
        segments=segments,
        coherence_threshold=coherence_threshold,
        title=title,
    )
    first = next(iter(curves.values()))
    if caption is None:
        caption = f'T = G_BX / G_BB (H1, Eq. 11); {_method(first)}'
    return _save(fig, path, caption)


def draw_coherence(
    curves: Mapping[str, FrequencyResponse],
    *,
    band: tuple[float, float] = (0.5, 100.0),
    coherence_threshold: float = COHERENCE_THRESHOLD,
    title: str = '',
) -> Figure:
    """The figure of :func:`plot_coherence`, not yet saved."""
    _check_curves(curves, 'plot_coherence')
    band = _check_band(band)
    fig, (ax,) = _new_figure(1, height=3.4)
    for name, frf in curves.items():
        mask = _in_band(frf, band)
        ax.plot(frf.frequency[mask], frf.coherence[mask], lw=1.2, label=name)
    ax.set_xscale('log')
    ax.set_xlim(*band)
    ax.set_ylim(0.0, 1.05)
    ax.axhline(coherence_threshold, color='0.4', lw=0.8, ls=':')
    spans = low_coherence_spans(curves, coherence_threshold, band)
    _shade_low_coherence(ax, spans, coherence_threshold, text=True)
    ax.grid(True, which='both', alpha=0.35)
    ax.set_xlabel('frequency [Hz]')
    ax.set_ylabel(r'coherence $\gamma^2$ [-]')
    ax.legend(fontsize=8, loc='lower right')
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def plot_coherence(
    curves: Mapping[str, FrequencyResponse],
    path: str | os.PathLike[str],
    *,
    band: tuple[float, float] = (0.5, 100.0),
    coherence_threshold: float = COHERENCE_THRESHOLD,
    title: str = '',
    caption: str | None = None,
) -> Path:
    """Coherence between input and output against frequency, as the paper's Fig. 16.

    Parameters
    ----------
    curves : Mapping[str, FrequencyResponse]
        Label -> estimate whose coherence is drawn.
    path : str or os.PathLike
        Output PNG file; parent directories are created.
    band : tuple of float
        Frequency range drawn [Hz].
    coherence_threshold : float
        Drawn as a dotted line; bins below it are shaded as in :func:`plot_transmissibility`.
    title : str
        Figure title.
    caption : str, optional
        Caption text; by default the estimator settings.

    Returns
    -------
    pathlib.Path
        The written file.

    Notes
    -----
    Coherence gamma^2 = |G_xy|^2 / (G_xx G_yy).
    """
    fig = draw_coherence(curves, band=band, coherence_threshold=coherence_threshold, title=title)
    if caption is None:
        caption = f'coherence |G_xy|^2 / (G_xx G_yy); {_method(next(iter(curves.values())))}'
    return _save(fig, path, caption)


def plot_frf(
    curves: Mapping[str, FrequencyResponse],
    path: str | os.PathLike[str],
    *,
    band: tuple[float, float] = (0.5, 15.0),
    fits: Mapping[str, FirstOrderFit] | None = None,
    title: str = '',
    magnitude_label: str = 'magnitude |H|',
    caption: str | None = None,
) -> Path:
    """Bode plot (log magnitude, unwrapped phase in degrees), as the paper's Figs. 8, 10, 12.

    Parameters
    ----------
    curves : Mapping[str, FrequencyResponse]
        Label -> FRF estimate (e.g. FRF_VP of Eq. 13, FRF_DP of Eq. 16).
    path : str or os.PathLike
        Output PNG file; parent directories are created.
    band : tuple of float
        Frequency range drawn [Hz] (the paper: 0.5-15 Hz).
    fits : Mapping[str, FirstOrderFit], optional
        Label -> fitted Eq. 14 model, drawn dashed with its parameters in the legend. A fit
        with the same label as a curve gets its phase aligned (by 2 pi) with that curve.
    title : str
        Figure title.
    magnitude_label : str
        Magnitude axis label with its unit, e.g. '|P/V| [Pa/V]'.
    caption : str, optional
        Caption text; by default the estimator settings.

    Returns
    -------
    pathlib.Path
        The written file.

    Notes
    -----
    The phase is unwrapped inside ``band`` only (the bins near 0 Hz of an H1 estimate are
    meaningless and would shift the unwrapping).
    """
    _check_curves(curves, 'plot_frf')
    band = _check_band(band)
    fig, (ax_mag, ax_ph) = _new_figure(2)
    start_phase: dict[str, tuple[float, float]] = {}
    for name, frf in curves.items():
        mask = _in_band(frf, band) & np.isfinite(frf.response)
        f = frf.frequency[mask]
        phase = np.degrees(np.unwrap(np.angle(frf.response[mask])))
        (line,) = ax_mag.plot(f, frf.magnitude[mask], lw=1.2, label=name)
        ax_ph.plot(f, phase, lw=1.2, color=line.get_color())
        if f.size:
            start_phase[name] = (float(f[0]), float(phase[0]))
    f_model = np.geomspace(band[0], band[1], 400)
    for name, fit in (fits or {}).items():
        resp = fit.response(f_model)
        phase = np.degrees(np.unwrap(np.angle(resp)))
        if name in start_phase:
            f0, ph0 = start_phase[name]
            at_f0 = np.interp(f0, f_model, phase)
            phase += 360.0 * np.round((ph0 - at_f0) / 360.0)
        label = (
            f'{name} fit: K={fit.gain:.4g}, a={fit.pole:.4g} rad/s, '
            f'$\\tau$={fit.delay * 1e3:.3g} ms'
        )
        (line,) = ax_mag.plot(f_model, np.abs(resp), '--', lw=1.0, label=label)
        ax_ph.plot(f_model, phase, '--', lw=1.0, color=line.get_color())
    for ax in (ax_mag, ax_ph):
        ax.set_xscale('log')
        ax.set_xlim(*band)
        ax.grid(True, which='both', alpha=0.35)
        ax.set_xlabel('frequency [Hz]')
    ax_mag.set_yscale('log')
    ax_mag.set_ylabel(magnitude_label)
    ax_ph.set_ylabel('phase [deg]')
    ax_mag.legend(fontsize=8, loc='best')
    if title:
        fig.suptitle(title)
    if caption is None:
        caption = f'H1 = G_xy / G_xx; {_method(next(iter(curves.values())))}'
        if fits:
            caption += '; fits: G = K exp(-j w tau) / (j w + a) (Eq. 14)'
    return _save(fig, path, caption)


def criteria_in_axes(
    spectra: Mapping[str, ThirdOctaveSpectrum], required: Sequence[str] = ()
) -> tuple[list[str], tuple[float, float]]:
    """Vibration criteria drawn on the 1/3-octave plot, and its velocity axis [m/s].

    The axis spans the band velocities (a factor 2 of margin each way) and the ``required``
    criteria (those the summary reports as met); every criterion of
    :data:`pneutdc_plant.criteria.CRITERIA` (ISO workshop .. VC-M) whose flat level lies in
    it is drawn.

    Returns
    -------
    (list of str, (float, float))
        Criterion names from the most lenient, and the (low, high) velocity axis [m/s].
    """
    values = np.concatenate([np.asarray(s.velocity, dtype=float) for s in spectra.values()])
    values = values[np.isfinite(values) & (values > 0)]
    lo = float(values.min()) / 2 if values.size else 1e-7
    hi = float(values.max()) * 2 if values.size else 1e-3
    for name in required:
        level = criterion(name).velocity
        lo, hi = min(lo, level / 1.5), max(hi, level * 1.5)
    names = [n for n, c in CRITERIA.items() if lo <= c.velocity <= hi]
    for name in required:
        canonical = criterion(name).name
        if canonical not in names:  # pragma: no cover (the axis holds it by construction)
            names.append(canonical)
    return names, (lo, hi)


def draw_third_octave(
    spectra: Mapping[str, ThirdOctaveSpectrum],
    *,
    criteria: Sequence[str] | None = None,
    required: Sequence[str] = (),
    title: str = '',
) -> tuple[Figure, list[str]]:
    """The figure of :func:`plot_third_octave` (not yet saved) and the criteria drawn."""
    _check_curves(spectra, 'plot_third_octave')
    fig, (ax,) = _new_figure(1, height=4.2)
    f_lo, f_hi = np.inf, 0.0
    for name, spec in spectra.items():
        c = np.asarray(spec.centres, dtype=float)
        v = np.asarray(spec.velocity, dtype=float) * 1e6
        ax.plot(c, v, 'o-', ms=3.5, lw=1.2, label=f'{name} ({spec.total_rms * 1e6:.3g} um/s rms)')
        if c.size:
            f_lo, f_hi = min(f_lo, c[0]), max(f_hi, c[-1])
    if not np.isfinite(f_lo):
        f_lo, f_hi = 1.0, 100.0
    if criteria is None:
        names, (v_lo, v_hi) = criteria_in_axes(spectra, required)
    else:
        names = list(criteria)
        v_lo, v_hi = 0.0, 0.0
    f_grid = np.geomspace(min(f_lo, 1.0), max(f_hi, 100.0), 400)
    for name in names:
        crit = criterion(name)
        level = np.asarray(crit.level(f_grid)) * 1e6
        met = crit.name in {criterion(r).name for r in required}
        ax.plot(f_grid, level, color='0.25', lw=1.3 if met else 0.8, ls='-' if met else '--')
        defined = np.flatnonzero(np.isfinite(level))
        if defined.size:
            i = defined[-1]
            ax.annotate(
                crit.name,
                (f_grid[i], level[i]),
                xytext=(3, 0),
                textcoords='offset points',
                fontsize=7,
                va='center',
                color='0.15' if met else '0.35',
            )
    ax.set_xscale('log')
    ax.set_yscale('log')
    ax.set_xlim(f_grid[0], f_grid[-1] * 2.2)
    if v_hi > 0:
        ax.set_ylim(v_lo * 1e6, v_hi * 1e6)
    ax.grid(True, which='both', alpha=0.35)
    ax.set_xlabel('one-third octave band centre frequency [Hz]')
    ax.set_ylabel(r'rms velocity per band [$\mu$m/s]')
    ax.legend(fontsize=8, loc='lower left')
    if title:
        fig.suptitle(title, fontsize=10)
    return fig, [criterion(n).name for n in names]


def plot_third_octave(
    spectra: Mapping[str, ThirdOctaveSpectrum],
    path: str | os.PathLike[str],
    *,
    criteria: Sequence[str] | None = None,
    required: Sequence[str] = (),
    title: str = '',
    caption: str | None = None,
) -> Path:
    """One-third octave band rms velocities against vibration criteria, as the paper's Fig. 15.

    Parameters
    ----------
    spectra : Mapping[str, ThirdOctaveSpectrum]
        Label -> band velocities [m/s] (drawn in um/s), e.g. floor and payload.
    path : str or os.PathLike
        Output PNG file; parent directories are created.
    criteria : sequence of str, optional
        Criterion names to draw; by default every criterion (ISO workshop .. VC-M) whose
        level falls in the velocity axis (:func:`criteria_in_axes`).
    required : sequence of str
        Criteria that must be drawn (those the summary reports as met); drawn solid.
    title : str
        Figure title.
    caption : str, optional
        Caption text; by default the source of the criteria.

    Returns
    -------
    pathlib.Path
        The written file.

    Notes
    -----
    Criteria after C. G. Gordon, Proc. SPIE 3786 (1999) and IEST-RP-CC012; see
    :mod:`pneutdc_plant.criteria`.
    """
    fig, _ = draw_third_octave(spectra, criteria=criteria, required=required, title=title)
    if caption is None:
        caption = (
            'Criteria: Gordon 1999 / IEST-RP-CC012 (solid: the most stringent one a spectrum '
            'meets);\nbase-10 one-third octave bands, rms velocity from the acceleration PSD'
        )
    return _save(fig, path, caption)


def plot_time_history(
    time: np.ndarray,
    signals: Mapping[str, np.ndarray],
    path: str | os.PathLike[str],
    *,
    markers: Mapping[str, float] | None = None,
    zoom: tuple[float, float] | None = None,
    ylabel: str = 'acceleration [m/s$^2$]',
    title: str = '',
    caption: str | None = None,
) -> Path:
    """Time histories with labelled event markers and an optional zoom, as the paper's Fig. 18.

    Parameters
    ----------
    time : numpy.ndarray
        Sample times [s], 1-D.
    signals : Mapping[str, numpy.ndarray]
        Label -> samples at ``time`` (same length), in the unit of ``ylabel``.
    path : str or os.PathLike
        Output PNG file; parent directories are created.
    markers : Mapping[str, float], optional
        Label -> time [s] of a vertical marker line, e.g. {'TDC on': 50.0}.
    zoom : tuple of float, optional
        (start, end) [s] of a second, zoomed panel.
    ylabel : str
        Value axis label with its unit.
    title : str
        Figure title.
    caption : str, optional
        Caption text; none by default.

    Returns
    -------
    pathlib.Path
        The written file.
    """
    _check_curves(signals, 'plot_time_history')
    t = np.asarray(time, dtype=float)
    if t.ndim != 1:
        raise ParameterError(f'time must be 1-D, got shape {t.shape}')
    for name, values in signals.items():
        if np.shape(values) != t.shape:
            raise ParameterError(
                f'signal {name!r} has shape {np.shape(values)}, time has {t.shape}'
            )
    if zoom is not None and not zoom[0] < zoom[1]:
        raise ParameterError(f'zoom must be (start, end) with start < end, got {zoom} s')
    fig, axes = _new_figure(1 if zoom is None else 2, height=2.8)
    windows: list[tuple[Axes, np.ndarray]] = [(axes[0], np.ones(t.shape, dtype=bool))]
    if zoom is not None:
        windows.append((axes[1], (t >= zoom[0]) & (t <= zoom[1])))
    for ax, keep in windows:
        for name, values in signals.items():
            ax.plot(t[keep], np.asarray(values)[keep], lw=0.7, label=name)
        lo, hi = (t[0], t[-1]) if ax is axes[0] or zoom is None else zoom
        for label, when in (markers or {}).items():
            if lo <= when <= hi:
                ax.axvline(when, color='k', lw=1.0, ls='--')
                ax.annotate(
                    label,
                    (when, 0.98),
                    xycoords=('data', 'axes fraction'),
                    xytext=(3, 0),
                    textcoords='offset points',
                    ha='left',
                    va='top',
                    fontsize=8,
                    bbox={'fc': 'white', 'ec': 'none', 'alpha': 0.8, 'pad': 1.0},
                )
        if t.size:
            ax.set_xlim(lo, hi)
        ax.grid(True, alpha=0.35)
        ax.set_xlabel('time [s]')
        ax.set_ylabel(ylabel)
    axes[0].legend(fontsize=8, loc='lower left')
    if zoom is not None:
        axes[1].set_title(f'zoom {zoom[0]:g}-{zoom[1]:g} s', fontsize=9)
    if title:
        fig.suptitle(title)
    return _save(fig, path, caption or '')


def plot_trend(
    start: np.ndarray,
    panels: Mapping[str, Mapping[str, np.ndarray]],
    path: str | os.PathLike[str],
    *,
    title: str = '',
    caption: str | None = None,
) -> Path:
    """Band figures of many runs against the time each run started (``runs.csv``).

    Parameters
    ----------
    start : numpy.ndarray
        Start of each run, seconds since the epoch (UTC).
    panels : Mapping[str, Mapping[str, numpy.ndarray]]
        Panel label (with unit, e.g. 'rms |T| 1.6-10 Hz [-]') -> series label ('passive',
        'active') -> one value per run (NaN where the run has none).
    path : str or os.PathLike
        Output PNG file; parent directories are created.
    title : str
        Figure title.
    caption : str, optional
        Caption text.

    Returns
    -------
    pathlib.Path
        The written file.
    """
    from datetime import UTC, datetime

    t = np.asarray(start, dtype=float)
    if t.ndim != 1 or t.size == 0:
        raise ParameterError(f'trend plot needs a 1-D array of start times, got shape {t.shape}')
    when = [datetime.fromtimestamp(x, UTC) for x in t]
    fig, axes = _new_figure(len(panels), height=2.6)
    for ax, (label, series) in zip(axes, panels.items(), strict=True):
        for name, values in series.items():
            v = np.asarray(values, dtype=float)
            ok = np.isfinite(v)
            if ok.any():
                x = np.array([w for w, k in zip(when, ok, strict=True) if k], dtype=object)
                ax.plot(x, v[ok], 'o-', ms=3.5, lw=0.9, label=name)
        ax.set_yscale('log')
        ax.set_ylabel(label)
        ax.grid(True, which='both', alpha=0.35)
        ax.set_xlabel('run start (UTC)')
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8, loc='best')
    fig.autofmt_xdate()
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, path, caption or '')
