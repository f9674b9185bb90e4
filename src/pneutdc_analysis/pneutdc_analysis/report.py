"""Transmissibility summaries and plots shared by the offline simulator and bag analysis.

:func:`transmissibility_summary` turns base/payload acceleration records (passive and/or
active) into the numbers the paper reports (Section 3.3, Fig. 14-16): rms transmissibility
over 1.6-10 Hz and 1.6-100 Hz, the passive/active ratios, the peak, the mean active/passive
ratio, the number of averages, the minimum coherence per band, the 1/3-octave band
velocities against the vibration criteria. :func:`write_transmissibility_plots` draws them.
Every key is listed in ``docs/reproduction.md``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from pneutdc_analysis import octave, plots, spectral
from pneutdc_common.errors import RecordError
from pneutdc_plant.parameters import IsolatorParameters

__all__ = [
    'BANDS',
    'PAPER',
    'Record',
    'TransmissibilityAnalysis',
    'analyse_transmissibility',
    'write_json',
    'write_transmissibility_plots',
]

#: Frequency bands of the paper's figures of merit [Hz].
BANDS = {'1.6-10Hz': (1.6, 10.0), '1.6-100Hz': (1.6, 100.0)}
#: Band of the "mean transmissibility" comparison (Fig. 3).
MEAN_BAND = (0.5, 100.0)
#: Band where the paper finds the passive table slightly better (Fig. 14b, 17).
LAG_BAND = (10.0, 40.0)

#: Published values (Shin & Kim 2009): experiment Section 3.3 / Fig. 14, simulation Fig. 3.
PAPER = {
    'experiment_vc_c': {
        'rms_1.6-10Hz': {'active': 0.21, 'passive': 1.95, 'improvement': 9.3},
        'rms_1.6-100Hz': {'active': 0.07, 'passive': 0.58, 'improvement': 8.3},
        'ground_rms_velocity': 23.0e-6,
        'source': 'Section 3.3, Fig. 14',
    },
    'simulation': {
        'ideal_mean_ratio_below': 0.01,
        'passive_peak_frequency': 'near 3 Hz',
        'transient_settle_s': 2.0,
        'ground_rms_velocity': 30.0e-6,
        'source': 'Section 2.2.2, Fig. 3, 17, 18',
    },
}


@dataclass(frozen=True)
class Record:
    """Base and payload acceleration of one run [m/s^2], at ``sample_rate`` [Hz]."""

    base_accel: np.ndarray
    payload_accel: np.ndarray
    sample_rate: float


@dataclass(frozen=True)
class TransmissibilityAnalysis:
    """Result of :func:`analyse_transmissibility`."""

    summary: dict[str, Any]
    curves: dict[str, spectral.FrequencyResponse]
    third_octave: dict[str, octave.ThirdOctaveSpectrum]


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _third_octave(
    accel: np.ndarray, sample_rate: float, low: float | None = None
) -> octave.ThirdOctaveSpectrum:
    """Band velocities from 1 Hz, or from the lowest band a short record can resolve."""
    candidates = [low] if low is not None else [1.0, 1.25, 1.6, 2.0, 2.5, 3.15, 4.0, 5.0, 6.3]
    for f_low in candidates:
        try:
            return octave.third_octave_velocity(accel, sample_rate, low=f_low * 0.999)
        except RecordError:
            if f_low == candidates[-1]:
                raise
    raise AssertionError('unreachable')  # pragma: no cover


def _curve_summary(frf: spectral.FrequencyResponse) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, (lo, hi) in BANDS.items():
        out[f'rms_{key}'] = spectral.band_rms(frf, lo, hi)
        out[f'min_coherence_{key}'] = spectral.min_coherence(frf, lo, hi)
    out['mean_0.5-100Hz'] = spectral.band_mean(frf, *MEAN_BAND)
    f_peak, m_peak = spectral.peak(frf, *MEAN_BAND)
    out['peak_frequency'] = f_peak
    out['peak_magnitude'] = m_peak
    out['averages'] = frf.averages
    return out


def analyse_transmissibility(
    passive: Record | None,
    active: Record | None,
    *,
    resolution: float = 0.2,
    window: str = 'hann',
    overlap: float = 0.5,
    isolator: IsolatorParameters | None = None,
) -> TransmissibilityAnalysis:
    """Figures of merit of a passive and/or an active record.

    Parameters
    ----------
    passive, active : Record or None
        Base and payload acceleration with TDC off / on (at least one).
    resolution, window, overlap
        Spectral estimation settings (paper: 0.2 Hz, Hann, 50 averages).
    isolator : IsolatorParameters, optional
        When given, the analytic passive transmissibility is compared with the measured one.

    Returns
    -------
    TransmissibilityAnalysis
        ``summary`` (JSON-serialisable numbers, keys listed in ``docs/reproduction.md``),
        ``curves`` (``{'passive': FrequencyResponse, 'active': ...}``) and ``third_octave`` spectra
        (``floor``, ``payload_passive``, ``payload_active``).
    """
    curves: dict[str, spectral.FrequencyResponse] = {}
    summary: dict[str, Any] = {}
    third: dict[str, Any] = {}
    for name, rec in (('passive', passive), ('active', active)):
        if rec is None:
            continue
        frf = spectral.transmissibility(
            rec.base_accel,
            rec.payload_accel,
            rec.sample_rate,
            resolution=resolution,
            window=window,
            overlap=overlap,
        )
        curves[name] = frf
        summary[name] = _curve_summary(frf)
        if 'floor' not in third:
            third['floor'] = _third_octave(rec.base_accel, rec.sample_rate)
        third[f'payload_{name}'] = _third_octave(
            rec.payload_accel, rec.sample_rate, third['floor'].centres[0]
        )
    if not curves:
        raise ValueError('transmissibility_summary needs a passive or an active record')
    first = next(iter(curves.values()))
    summary['analysis'] = {
        'resolution': first.resolution,
        'window': first.window,
        'overlap': first.overlap,
        'nperseg': first.nperseg,
        'averages': first.averages,
        'sample_rate': first.sample_rate,
    }
    if 'passive' in curves and 'active' in curves:
        p, a = summary['passive'], summary['active']
        summary['improvement'] = {f'rms_{key}': p[f'rms_{key}'] / a[f'rms_{key}'] for key in BANDS}
        summary['improvement']['mean_active_over_passive_0.5-100Hz'] = (
            a['mean_0.5-100Hz'] / p['mean_0.5-100Hz']
        )
        mask = curves['passive'].band(*LAG_BAND)
        better = curves['passive'].magnitude[mask] < curves['active'].magnitude[mask]
        freqs = curves['passive'].frequency[mask][better]
        summary['passive_better_10-40Hz'] = {
            'any': bool(better.any()),
            'fraction_of_bins': float(better.mean()),
            'frequencies': [round(float(f), 3) for f in freqs],
        }
    if isolator is not None and 'passive' in curves:
        frf = curves['passive']
        mask = frf.band(1.0, 100.0) & (frf.coherence > 0.99)
        analytic = np.abs(isolator.transmissibility(frf.frequency[mask]))
        err = np.abs(frf.magnitude[mask] / analytic - 1.0)
        summary['passive_vs_analytic'] = {
            'max_relative_error_1-100Hz_coherence>0.99': _finite(float(err.max()))
            if err.size
            else None,
            'bins_compared': int(mask.sum()),
            'analytic_peak_frequency': isolator.natural_frequency,
            'damping_ratio': isolator.damping_ratio,
        }
    summary['third_octave'] = {
        name: spec.to_dict() | {'criterion_met': octave.classify(spec)}
        for name, spec in third.items()
    }
    summary['paper'] = PAPER
    return TransmissibilityAnalysis(summary, curves, third)


def write_transmissibility_plots(
    analysis: TransmissibilityAnalysis,
    out_dir: Path,
    *,
    isolator: IsolatorParameters | None = None,
    title: str = '',
) -> list[Path]:
    """Draw transmissibility (Fig. 14), coherence (Fig. 16) and 1/3-octave (Fig. 15) plots."""
    out_dir.mkdir(parents=True, exist_ok=True)
    frfs = analysis.curves
    thirds = analysis.third_octave
    analytic = None
    if isolator is not None:
        f = np.geomspace(0.5, 100.0, 400)
        analytic = {'passive': (f, np.abs(isolator.transmissibility(f)))}
    paths = [
        plots.plot_transmissibility(
            frfs, out_dir / 'transmissibility.png', analytic=analytic, title=title
        ),
        plots.plot_coherence(frfs, out_dir / 'coherence.png', title=title),
    ]
    if thirds:
        paths.append(plots.plot_third_octave(thirds, out_dir / 'third_octave.png', title=title))
    return paths


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else None
    return value


def write_json(path: Path, data: Mapping[str, Any]) -> Path:
    """Write ``data`` as indented JSON (NaN/inf become null, numpy types become Python)."""
    path.write_text(json.dumps(_jsonable(dict(data)), indent=2, sort_keys=False) + '\n')
    return path
