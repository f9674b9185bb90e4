"""Plots of ``pneutdc-identify`` in the paper's layout (Figs. 7, 8, 10, 12; the b range).

* ``frf_vp.png``: FRF_VP of each excitation bag with its Eq. (14) fit (Fig. 8);
* ``amplitude.png``: K and a against the pressure amplitude, with 95 % intervals (Fig. 7);
* ``frf_dp.png``: FRF_DP of the compensated actuator (Figs. 10, 12);
* ``isolator.png``: the passive transmissibility and its Eq. (2)/(3) fit, with coherence;
* ``pressure_path.png``: payload acceleration per chamber pressure and its fit (m / A_p);
* ``stability.png``: the spectral radius of the closed loop against b, the stable range, m/A_p
  and the recommended b (Eqs. 10, 18).

Drawn on matplotlib Figures with the Agg canvas (no pyplot), as :mod:`pneutdc_analysis.plots`.
"""

from __future__ import annotations

from collections.abc import Sequence
import math
from pathlib import Path

from matplotlib.figure import Figure
from matplotlib.layout_engine import ConstrainedLayoutEngine
import numpy as np

from pneutdc_analysis import identification as idf
from pneutdc_analysis import plots
from pneutdc_analysis.spectral import FrequencyResponse

__all__ = ['write_plots']

_DPI = 110


def _figure(rows: int, height: float = 2.8) -> tuple[Figure, list]:
    fig = Figure(figsize=(7.0, 0.8 + height * rows), layout='constrained')
    return fig, fig.subplots(rows, 1, squeeze=False)[:, 0].tolist()


def _save(fig: Figure, path: Path, caption: str) -> str:
    engine = fig.get_layout_engine()
    if isinstance(engine, ConstrainedLayoutEngine):
        strip = min(0.2, 0.16 / fig.get_figheight())
        engine.set(rect=(0.0, strip, 1.0, 1.0 - strip))
    fig.text(0.01, 0.003, caption, fontsize=7, color='0.35', ha='left', va='bottom')
    fig.savefig(path, dpi=_DPI)
    fig.clear()
    return path.name


def _band(frf: FrequencyResponse, lo: float, hi: float) -> np.ndarray:
    return (frf.frequency >= lo) & (frf.frequency <= hi) & np.isfinite(frf.response)


def _amplitude(out: Path, fits: Sequence[idf.ValveFit]) -> str:
    fig, (ax_k, ax_a) = _figure(2, 2.4)
    p = np.array([f.pressure_rms for f in fits])
    for ax, name, unit, paper in (
        (ax_k, 'gain', 'K [Pa/(V s)]', 2.718e4),
        (ax_a, 'pole', 'a [rad/s]', 0.1045),
    ):
        est = [getattr(f, name) for f in fits]
        v = np.array([e.value for e in est])
        err = np.array(
            [[e.value - e.low, e.high - e.value] if math.isfinite(e.std) else [0, 0] for e in est]
        ).T
        ax.errorbar(p, v, yerr=err, fmt='o-', capsize=3, label='identified (95 % interval)')
        ax.axhline(paper, color='0.5', ls=':', label='paper, Eq. (14)')
        ax.set_xscale('log')
        ax.set_ylabel(unit)
        ax.grid(True, which='both', alpha=0.35)
        ax.legend(fontsize=8)
    ax_a.set_xlabel('chamber pressure rms [Pa]')
    fig.suptitle('Valve model against excitation amplitude (Fig. 7)')
    return _save(fig, out / 'amplitude.png', 'one Eq. (14) fit per excitation bag')


def _isolator(out: Path, fit: idf.IsolatorFit) -> str:
    fig, (ax_m, ax_p, ax_c) = _figure(3, 2.2)
    frf = fit.frf
    m = _band(frf, 0.3, 100.0)
    f = frf.frequency[m]
    fn, z = fit.natural_frequency.value, fit.damping_ratio.value
    fm = np.geomspace(0.3, 100.0, 500)
    s, w = 2j * np.pi * fm, 2 * np.pi * fn
    model = (2 * z * w * s + w * w) / (s * s + 2 * z * w * s + w * w)
    ax_m.loglog(f, frf.magnitude[m], lw=1.1, label='passive bag, H1')
    ax_m.loglog(fm, np.abs(model), '--', lw=1.0, label=f'fit: f_n = {fn:.4g} Hz, zeta = {z:.3g}')
    ax_m.set_ylabel('|T|')
    ax_p.semilogx(f, np.degrees(np.unwrap(np.angle(frf.response[m]))), lw=1.1)
    ax_p.semilogx(fm, np.degrees(np.unwrap(np.angle(model))), '--', lw=1.0)
    ax_p.set_ylabel('phase [deg]')
    ax_c.semilogx(f, frf.coherence[m], lw=1.0)
    ax_c.set_ylabel('coherence')
    ax_c.set_ylim(0, 1.05)
    for ax in (ax_m, ax_p, ax_c):
        ax.axvspan(*fit.band, color='0.9', zorder=0)
        ax.grid(True, which='both', alpha=0.35)
    ax_c.set_xlabel('frequency [Hz]')
    ax_m.legend(fontsize=8)
    fig.suptitle('Passive transmissibility and the isolator of Eqs. (2)/(3)')
    return _save(
        fig,
        out / 'isolator.png',
        f'H1 {frf.resolution:g} Hz, {frf.averages} averages; shaded: fit band',
    )


def _pressure_path(out: Path, fits: Sequence[idf.MassPerArea]) -> str:
    fig, (ax_m, ax_c) = _figure(2, 2.4)
    for fit in fits:
        frf = fit.frf
        m = _band(frf, 0.3, 100.0)
        g, fn, z = 1.0 / fit.mass_per_area.value, fit.natural_frequency, fit.damping_ratio
        fm = np.geomspace(0.3, 100.0, 500)
        s, w = 2j * np.pi * fm, 2 * np.pi * fn
        (line,) = ax_m.loglog(frf.frequency[m], frf.magnitude[m], lw=1.1)
        ax_m.loglog(
            fm,
            np.abs(g * s * s / (s * s + 2 * z * w * s + w * w)),
            '--',
            lw=1.0,
            color=line.get_color(),
            label=f'fit: m/A_p = {fit.mass_per_area.value:.5g} kg/m^2',
        )
        ax_c.semilogx(frf.frequency[m], frf.coherence[m], lw=1.0, color=line.get_color())
        ax_m.axvspan(*fit.band, color='0.9', zorder=0)
    ax_m.set_ylabel('|payload accel / pressure| [m/s^2/Pa]')
    ax_c.set_ylabel('partial coherence')
    ax_c.set_ylim(0, 1.05)
    ax_c.set_xlabel('frequency [Hz]')
    for ax in (ax_m, ax_c):
        ax.grid(True, which='both', alpha=0.35)
    ax_m.legend(fontsize=8)
    fig.suptitle('Chamber pressure to payload acceleration (Eq. 2): m / A_p')
    return _save(fig, out / 'pressure_path.png', 'two-input H1 (base motion removed)')


def _stability(out: Path, rec: idf.GainRecommendation) -> str:
    fig, (ax,) = _figure(1, 3.6)
    ax.plot(rec.gains, rec.radius, lw=1.2, label='spectral radius of the closed loop')
    ax.axhline(1.0, color='k', lw=0.8)
    for lo, hi in rec.intervals:
        ax.axvspan(lo, hi, color='tab:green', alpha=0.12)
    ax.axvline(rec.mass_per_area, color='0.4', ls=':', label=f'm/A_p = {rec.mass_per_area:.0f}')
    ax.axvline(rec.gain, color='tab:red', lw=1.2, label=f'recommended b = {rec.gain:.0f}')
    current = rec.current.get('gain')
    if isinstance(current, int | float):
        ax.axvline(current, color='tab:orange', ls='--', label=f'configured b = {current:g}')
        now = rec.current.get('spectral_radius')
        if isinstance(now, float):
            verdict = 'stable' if now < 1 else 'UNSTABLE'
            ax.plot(
                [current],
                [min(now, 1.01)],
                'X',
                color='tab:orange',
                ms=9,
                label=f'as configured (its own valve model): {now:.5f}, {verdict}',
            )
    top = max(float(np.nanmax(rec.radius)), float(rec.current.get('spectral_radius') or 0.0))
    ax.set_ylim(min(float(np.nanmin(rec.radius)), 0.999), min(top, 1.01) + 3e-4)
    ax.set_xlabel('TDC gain b [Pa s$^2$/m]')
    ax.set_ylabel('largest |pole|')
    ax.grid(True, alpha=0.35)
    ax.legend(fontsize=8, loc='lower left')
    fig.suptitle('Stable range of b for the identified plant and actuator (Eqs. 10, 18)')
    return _save(
        fig,
        out / 'stability.png',
        f'discrete closed-loop poles (pneutdc_analysis.stability); shaded: stable; {rec.rule}',
    )


def write_plots(
    out: Path,
    *,
    fits: Sequence[idf.ValveFit],
    fit_labels: Sequence[str],
    checks: Sequence[idf.CompensationCheck],
    check_labels: Sequence[str],
    isolator: idf.IsolatorFit | None,
    paths: Sequence[idf.MassPerArea],
    recommendation: idf.GainRecommendation | None,
) -> list[str]:
    """Write every plot there is data for; return the file names."""
    files = []
    if fits:
        curves = {
            f'{label} ({f.voltage_rms * 1e3:.3g} mV rms)': f.frf
            for label, f in zip(fit_labels, fits, strict=True)
        }
        models = {name: f.fit for name, f in zip(curves, fits, strict=True)}
        plots.plot_frf(
            curves,
            out / 'frf_vp.png',
            band=(0.1, 30.0),
            fits=models,
            title='FRF_VP: valve voltage to chamber pressure (Fig. 8, Eq. 14)',
            magnitude_label='|P/V| [Pa/V]',
        )
        files.append('frf_vp.png')
    if len(fits) >= 2:
        files.append(_amplitude(out, fits))
    if checks:
        curves = {
            f'{label} ({c.desired_rms:.3g} Pa rms, {c.delay.value * 1e3:.3g} ms)': c.frf
            for label, c in zip(check_labels, checks, strict=True)
        }
        plots.plot_frf(
            curves,
            out / 'frf_dp.png',
            band=(0.5, 15.0),
            title='FRF_DP: desired to measured pressure, compensated (Figs. 10, 12)',
            magnitude_label='|P/D|',
        )
        files.append('frf_dp.png')
    if isolator is not None:
        files.append(_isolator(out, isolator))
    if paths:
        files.append(_pressure_path(out, paths))
    if recommendation is not None:
        files.append(_stability(out, recommendation))
    return files
