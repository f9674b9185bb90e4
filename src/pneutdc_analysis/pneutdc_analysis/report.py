"""Transmissibility summaries, curve files and plots shared by the simulator and bag analysis.

:func:`analyse_transmissibility` turns base/payload acceleration records (passive and/or
active) into the numbers the paper reports (Section 3.3, Fig. 14-16): rms transmissibility
over 1.6-10 Hz and 1.6-100 Hz, the passive/active ratios, the peak, the mean active/passive
ratio, the number of averages, the minimum coherence per band, the 1/3-octave band
velocities against the vibration criteria. :func:`write_results` writes the summary, the
curve files (:mod:`pneutdc_analysis.curves`) and the plots, the same way for the offline
simulator, the bag analysis and the demo. Every key is listed in ``docs/reproduction.md``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import csv
from dataclasses import dataclass
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from pneutdc_analysis import curves as curve_files
from pneutdc_analysis import octave, plots, spectral
from pneutdc_analysis.pooled import pooled_third_octave, pooled_transmissibility
from pneutdc_common.errors import ParameterError, RecordError
from pneutdc_plant.parameters import IsolatorParameters

__all__ = [
    'BANDS',
    'OVERLAYS',
    'PAPER',
    'Record',
    'TransmissibilityAnalysis',
    'analyse_transmissibility',
    'paper_fig14',
    'reference_transmissibility',
    'write_json',
    'write_results',
    'write_transmissibility_plots',
]

#: Optional overlays of the transmissibility plot (``--overlay``).
OVERLAYS = ('analytic', 'reference', 'paper')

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
    """Base and payload acceleration of one run [m/s^2], at ``sample_rate`` [Hz].

    ``stretches`` are index ranges ``[start, stop)`` whose segments are pooled (the passive or
    active stretches of a bag in which TDC was toggled; no segment crosses a cut); empty for
    the whole record. ``accelerations`` is False when the signals are other fields (a
    pressure, a voltage): no 1/3-octave velocities are formed then.
    """

    base_accel: np.ndarray
    payload_accel: np.ndarray
    sample_rate: float
    stretches: tuple[tuple[int, int], ...] = ()
    accelerations: bool = True


@dataclass(frozen=True)
class TransmissibilityAnalysis:
    """Result of :func:`analyse_transmissibility`."""

    summary: dict[str, Any]
    curves: dict[str, spectral.FrequencyResponse]
    third_octave: dict[str, octave.ThirdOctaveSpectrum]


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _third_octave(
    accel: np.ndarray,
    sample_rate: float,
    low: float | None = None,
    stretches: Sequence[tuple[int, int]] = (),
) -> octave.ThirdOctaveSpectrum:
    """Band velocities from 1 Hz, or from the lowest band a short record can resolve."""
    candidates = [low] if low is not None else [1.0, 1.25, 1.6, 2.0, 2.5, 3.15, 4.0, 5.0, 6.3]
    for f_low in candidates:
        try:
            if stretches:
                return pooled_third_octave(accel, sample_rate, stretches, low=f_low * 0.999)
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
        if rec.stretches:
            frf = pooled_transmissibility(
                rec.base_accel,
                rec.payload_accel,
                rec.sample_rate,
                rec.stretches,
                resolution=resolution,
                window=window,
                overlap=overlap,
            )
        else:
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
        if not rec.accelerations:
            continue
        if 'floor' not in third:
            third['floor'] = _third_octave(rec.base_accel, rec.sample_rate, None, rec.stretches)
        third[f'payload_{name}'] = _third_octave(
            rec.payload_accel, rec.sample_rate, third['floor'].centres[0], rec.stretches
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
    if third:
        summary['third_octave'] = {
            name: spec.to_dict() | {'criterion_met': octave.classify(spec)}
            for name, spec in third.items()
        }
    summary['paper'] = PAPER
    return TransmissibilityAnalysis(summary, curves, third)


def reference_transmissibility(
    frequency: np.ndarray, natural_frequency: float = 0.5, damping: float = 1.0
) -> np.ndarray:
    """Transmissibility of a mount that behaves like the reference model (Eq. 5, 9).

    (2 zeta w_m s + w_m^2) / (s^2 + 2 zeta w_m s + w_m^2): the table the TDC is designed to
    imitate, a 0.5 Hz critically damped isolator, driven by the same floor.

    Parameters
    ----------
    frequency : numpy.ndarray
        [Hz].
    natural_frequency : float
        f_m of the reference model [Hz] (the paper: 0.5).
    damping : float
        zeta of the reference model [-] (the paper: 1).

    Returns
    -------
    numpy.ndarray
        Complex transmissibility.

    Examples
    --------
    >>> round(abs(complex(reference_transmissibility(np.array([0.5]))[0])), 4)
    1.118
    """
    s = 2j * np.pi * np.asarray(frequency, dtype=float)
    wm = 2 * np.pi * natural_frequency
    num = 2 * damping * wm * s + wm**2
    return num / (s * s + 2 * damping * wm * s + wm**2)


def paper_fig14() -> list[dict[str, Any]]:
    """The published values of the paper's Fig. 14 kept as data (``data/paper_fig14.csv``).

    Returns
    -------
    list of dict
        One row per value: ``kind`` (``band_rms``: the rms of |T| over
        ``frequency_low``..``frequency_high`` [Hz]; ``point``: |T| at ``frequency_low``),
        ``side`` (passive, active), ``T_mag`` and ``source``.

    Notes
    -----
    The file holds the band figures the paper states in Section 3.3 beside Fig. 14. The
    curves of Fig. 14 themselves are not digitised in it (the figure was not at hand when it
    was written); digitised points go in as ``point`` rows with their source, and the
    overlay draws them.
    """
    text = (Path(__file__).parent / 'data' / 'paper_fig14.csv').read_text()
    rows = []
    for row in csv.DictReader(io.StringIO(text)):
        high = row['frequency_high [Hz]']
        rows.append(
            {
                'kind': row['kind'],
                'side': row['side'],
                'frequency_low': float(row['frequency_low [Hz]']),
                'frequency_high': float(high) if high else None,
                'T_mag': float(row['T_mag [-]']),
                'source': row['source'],
            }
        )
    return rows


def _overlays(
    analysis: TransmissibilityAnalysis,
    overlays: Sequence[str],
    isolator: IsolatorParameters | None,
    reference: tuple[float, float],
) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """(analytic curves, points, band segments) of the requested overlays."""
    unknown = [o for o in overlays if o not in OVERLAYS]
    if unknown:
        raise ParameterError(
            f'unknown overlay {unknown[0]!r}; known overlays: {", ".join(OVERLAYS)}'
        )
    f = np.geomspace(0.5, 100.0, 400)
    analytic: dict[str, Any] = {}
    points: dict[str, Any] = {}
    segments: dict[str, Any] = {}
    if 'analytic' in overlays:
        iso = isolator or IsolatorParameters()
        label = (
            f'passive, analytic ({iso.natural_frequency:.2f} Hz, '
            f'zeta {iso.damping_ratio:.3f}, Eq. 2)'
        )
        analytic[label] = (f, iso.transmissibility(f))
    if 'reference' in overlays:
        fm, zeta = reference
        analytic[f'reference model ({fm:g} Hz, zeta {zeta:g})'] = (
            f,
            reference_transmissibility(f, fm, zeta),
        )
    if 'paper' in overlays:
        sides = set(analysis.curves)
        for row in paper_fig14():
            if row['side'] not in sides:
                continue
            if row['kind'] == 'point':
                label = f'paper Fig. 14, {row["side"]}'
                fs, ms = points.setdefault(label, ([], []))
                fs.append(row['frequency_low'])
                ms.append(row['T_mag'])
            else:
                label = f'paper, rms {row["side"]} (Section 3.3)'
                segments.setdefault(label, []).append(
                    (row['frequency_low'], row['frequency_high'], row['T_mag'])
                )
    return analytic, points, segments


def write_transmissibility_plots(
    analysis: TransmissibilityAnalysis,
    out_dir: Path,
    *,
    isolator: IsolatorParameters | None = None,
    title: str = '',
    overlays: Sequence[str] | None = None,
    reference: tuple[float, float] = (0.5, 1.0),
    coherence_threshold: float = plots.COHERENCE_THRESHOLD,
) -> list[Path]:
    """Draw transmissibility (Fig. 14), coherence (Fig. 16) and 1/3-octave (Fig. 15) plots.

    Parameters
    ----------
    analysis : TransmissibilityAnalysis
        What to draw.
    out_dir : Path
        Where the PNG files go.
    isolator : IsolatorParameters, optional
        The configured isolator, for the ``analytic`` overlay.
    title : str
        Figure title (names the bags or the scenario, the run and b).
    overlays : sequence of str, optional
        Any of :data:`OVERLAYS`; by default ``analytic`` when an isolator is given.
    reference : (float, float)
        f_m [Hz] and zeta of the reference model overlay.
    coherence_threshold : float
        Bins below this measured coherence are shaded.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    if overlays is None:
        overlays = ('analytic',) if isolator is not None else ()
    analytic, points, segments = _overlays(analysis, overlays, isolator, reference)
    frfs = analysis.curves
    paths = [
        plots.plot_transmissibility(
            frfs,
            out_dir / 'transmissibility.png',
            analytic=analytic,
            points=points,
            segments=segments,
            coherence_threshold=coherence_threshold,
            title=title,
        ),
        plots.plot_coherence(
            frfs,
            out_dir / 'coherence.png',
            coherence_threshold=coherence_threshold,
            title=title,
        ),
    ]
    thirds = analysis.third_octave
    if thirds:
        paths.append(
            plots.plot_third_octave(
                thirds,
                out_dir / 'third_octave.png',
                required=_criteria_met(analysis),
                title=title,
            )
        )
    return paths


def _criteria_met(analysis: TransmissibilityAnalysis) -> list[str]:
    met = [v.get('criterion_met') for v in analysis.summary.get('third_octave', {}).values()]
    return [m for m in met if m]


def plot_facts(
    analysis: TransmissibilityAnalysis, coherence_threshold: float = plots.COHERENCE_THRESHOLD
) -> dict[str, Any]:
    """What the plots show, as data for ``summary.json`` (the ``plots`` key).

    ``coherence_threshold``; ``low_coherence_spans`` [Hz], the shaded spans
    (:func:`pneutdc_analysis.plots.low_coherence_spans`); ``third_octave_criteria``, the
    criteria drawn on the 1/3-octave plot (:func:`pneutdc_analysis.plots.criteria_in_axes`).
    """
    facts: dict[str, Any] = {
        'coherence_threshold': coherence_threshold,
        'low_coherence_spans': [
            [round(lo, 6), round(hi, 6)]
            for lo, hi in plots.low_coherence_spans(analysis.curves, coherence_threshold)
        ],
    }
    if analysis.third_octave:
        names, _ = plots.criteria_in_axes(analysis.third_octave, _criteria_met(analysis))
        facts['third_octave_criteria'] = names
    return facts


def write_results(
    analysis: TransmissibilityAnalysis,
    out_dir: Path,
    summary: dict[str, Any],
    *,
    summary_name: str = 'summary.json',
    fmt: str = 'csv',
    plot: bool = True,
    written: Sequence[Path] = (),
    **plot_options: Any,
) -> list[Path]:
    """Write the curve files, the plots and the summary of an analysis; return the paths.

    Parameters
    ----------
    analysis : TransmissibilityAnalysis
        The analysis.
    out_dir : Path
        Output directory (created).
    summary : dict
        The summary to write; ``files`` (every file written, names relative to
        ``out_dir``) and, with plots, ``plots`` (:func:`plot_facts`) are added to it.
    summary_name : str
        File name of the summary (the demo writes ``report.json``).
    fmt : {'csv', 'npz'}
        Format of the curve files (:mod:`pneutdc_analysis.curves`).
    plot : bool
        Draw the PNG plots.
    written : sequence of Path
        Files the caller wrote into ``out_dir`` already (listed in ``files``).
    **plot_options
        Passed to :func:`write_transmissibility_plots`.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = curve_files.write_curves(out_dir, analysis.curves, analysis.third_octave, fmt)
    if plot:
        paths += write_transmissibility_plots(analysis, out_dir, **plot_options)
        summary['plots'] = plot_facts(
            analysis, plot_options.get('coherence_threshold', plots.COHERENCE_THRESHOLD)
        )
    paths.append(out_dir / summary_name)
    summary['files'] = [p.name for p in [*written, *paths]]
    write_json(out_dir / summary_name, summary)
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
