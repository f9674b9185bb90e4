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

from collections.abc import Mapping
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
from pneutdc_plant.criteria import criterion

__all__ = [
    'LOW_COHERENCE_BELOW',
    'plot_coherence',
    'plot_frf',
    'plot_third_octave',
    'plot_time_history',
    'plot_transmissibility',
]

#: Below this frequency [Hz] the paper's measured transmissibility is unreliable (Fig. 16).
LOW_COHERENCE_BELOW = 1.4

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


def _shade_low_coherence(ax: Axes, band: tuple[float, float], text: bool) -> None:
    """Grey the frequencies below 1.4 Hz, where the paper's coherence is low (Fig. 16)."""
    if band[0] >= LOW_COHERENCE_BELOW:
        return
    ax.axvspan(band[0], LOW_COHERENCE_BELOW, color='0.88', zorder=0, label='low coherence')
    if text:
        ax.text(
            np.sqrt(band[0] * LOW_COHERENCE_BELOW),
            0.97,
            'low\ncoherence',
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


def plot_transmissibility(
    curves: Mapping[str, FrequencyResponse],
    path: str | os.PathLike[str],
    *,
    band: tuple[float, float] = (0.5, 100.0),
    analytic: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
    title: str = '',
    caption: str | None = None,
) -> Path:
    """Transmissibility magnitude on linear and logarithmic scales, as the paper's Fig. 14.

    Parameters
    ----------
    curves : Mapping[str, FrequencyResponse]
        Label -> transmissibility estimate (Eq. 11), e.g. {'passive': ..., 'TDC': ...}.
    path : str or os.PathLike
        Output PNG file; parent directories are created.
    band : tuple of float
        Frequency range drawn [Hz].
    analytic : Mapping[str, tuple of numpy.ndarray], optional
        Label -> (frequency [Hz], response, complex or magnitude), drawn dashed.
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
    Panel (a) has a linear |T| axis, panel (b) a logarithmic one with the |T| = 1 line.
    Frequencies below 1.4 Hz are shaded: the paper does not trust its measured
    transmissibility there (low coherence, Fig. 16). Each legend entry gives the rms of |T|
    over 1.6-10 Hz (the paper: active 0.21, passive 1.95).
    """
    _check_curves(curves, 'plot_transmissibility')
    band = _check_band(band)
    fig, (ax_lin, ax_log) = _new_figure(2)
    for name, frf in curves.items():
        mask = _in_band(frf, band)
        label = _rms_label(name, frf)
        (line,) = ax_lin.plot(frf.frequency[mask], frf.magnitude[mask], lw=1.2, label=label)
        ax_log.plot(frf.frequency[mask], frf.magnitude[mask], lw=1.2, color=line.get_color())
    for name, (freq, resp) in (analytic or {}).items():
        f = np.asarray(freq, dtype=float)
        mag = np.abs(np.asarray(resp))
        keep = (f >= band[0]) & (f <= band[1]) & (f > 0)
        (line,) = ax_lin.plot(f[keep], mag[keep], '--', lw=1.0, label=f'{name} (analytic)')
        ax_log.plot(f[keep], mag[keep], '--', lw=1.0, color=line.get_color())
    ax_log.axhline(1.0, color='0.4', lw=0.8, ls=':')
    for ax, tag in ((ax_lin, '(a)'), (ax_log, '(b)')):
        ax.set_xscale('log')
        ax.set_xlim(*band)
        _shade_low_coherence(ax, band, text=ax is ax_lin)
        ax.grid(True, which='both', alpha=0.35)
        ax.set_xlabel('frequency [Hz]')
        ax.set_title(f'{tag} {"linear" if ax is ax_lin else "logarithmic"} scale', fontsize=9)
    ax_lin.set_ylim(bottom=0.0)
    ax_lin.set_ylabel('transmissibility |T| [-]')
    ax_log.set_yscale('log')
    ax_log.set_ylabel('transmissibility |T| [-]')
    ax_lin.legend(fontsize=8, loc='upper right')
    if title:
        fig.suptitle(title)
    first = next(iter(curves.values()))
    if caption is None:
        caption = f'T = G_BX / G_BB (H1, Eq. 11); {_method(first)}'
    return _save(fig, path, caption)


def plot_coherence(
    curves: Mapping[str, FrequencyResponse],
    path: str | os.PathLike[str],
    *,
    band: tuple[float, float] = (0.5, 100.0),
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
    Coherence gamma^2 = |G_xy|^2 / (G_xx G_yy); the region below 1.4 Hz is shaded as in
    :func:`plot_transmissibility`.
    """
    _check_curves(curves, 'plot_coherence')
    band = _check_band(band)
    fig, (ax,) = _new_figure(1, height=3.4)
    for name, frf in curves.items():
        mask = _in_band(frf, band)
        ax.plot(frf.frequency[mask], frf.coherence[mask], lw=1.2, label=name)
    ax.set_xscale('log')
    ax.set_xlim(*band)
    ax.set_ylim(0.0, 1.05)
    _shade_low_coherence(ax, band, text=True)
    ax.grid(True, which='both', alpha=0.35)
    ax.set_xlabel('frequency [Hz]')
    ax.set_ylabel(r'coherence $\gamma^2$ [-]')
    ax.legend(fontsize=8, loc='lower right')
    if title:
        fig.suptitle(title)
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


def plot_third_octave(
    spectra: Mapping[str, ThirdOctaveSpectrum],
    path: str | os.PathLike[str],
    *,
    criteria: tuple[str, ...] = ('VC-A', 'VC-B', 'VC-C', 'VC-D', 'VC-E'),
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
    criteria : tuple of str
        Criterion names drawn as labelled curves (:meth:`Criterion.level` where defined).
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
    f_grid = np.geomspace(min(f_lo, 1.0), max(f_hi, 100.0), 400)
    for name in criteria:
        crit = criterion(name)
        level = np.asarray(crit.level(f_grid)) * 1e6
        ax.plot(f_grid, level, color='0.25', lw=0.9, ls='--')
        defined = np.flatnonzero(np.isfinite(level))
        if defined.size:
            i = defined[-1]
            ax.annotate(
                crit.name,
                (f_grid[i], level[i]),
                xytext=(3, 0),
                textcoords='offset points',
                fontsize=8,
                va='center',
                color='0.25',
            )
    ax.set_xscale('log')
    ax.set_yscale('log')
    ax.set_xlim(f_grid[0], f_grid[-1] * 1.6)
    ax.grid(True, which='both', alpha=0.35)
    ax.set_xlabel('one-third octave band centre frequency [Hz]')
    ax.set_ylabel(r'rms velocity per band [$\mu$m/s]')
    ax.legend(fontsize=8, loc='lower left')
    if title:
        fig.suptitle(title)
    if caption is None:
        caption = (
            'Vibration criteria (dashed): Gordon 1999 / IEST-RP-CC012; '
            'base-10 one-third octave bands, rms velocity from the acceleration PSD'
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
