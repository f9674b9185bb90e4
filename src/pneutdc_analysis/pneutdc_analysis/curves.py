"""Curve files: the transmissibility and 1/3-octave results as data, beside ``summary.json``.

``transmissibility.csv`` has one row per frequency bin and these columns (the header row
names each column with its unit in brackets, e.g. ``passive_T_mag [-]``):

==========================  =================  ============================================
column                      unit               what
==========================  =================  ============================================
``frequency``               Hz                 bin centre
``<side>_T_mag``            -                  |T| = |G_BX / G_BB| (H1, Eq. 11)
``<side>_T_phase``          deg                phase of T, wrapped to (-180, 180]
``<side>_coherence``        -                  |G_BX|^2 / (G_BB G_XX) (Fig. 16)
``<side>_G_BB``             (m/s^2)^2/Hz       one-sided PSD of the base acceleration
``<side>_G_XX``             (m/s^2)^2/Hz       one-sided PSD of the payload acceleration
``<side>_G_BX_mag``         (m/s^2)^2/Hz       |cross spectral density| base -> payload
==========================  =================  ============================================

for each ``<side>`` analysed (``passive``, ``active``), in that order. ``third_octave.csv``
has ``centre [Hz]``, ``low_edge [Hz]``, ``high_edge [Hz]`` and one column per spectrum
(``floor``, ``payload_passive``, ``payload_active``) of rms velocity per band [m/s]. The
units are those of accelerations; for other fields (``--payload-field``) read the field's
unit for m/s^2. Empty cells are NaN (a bin where the input PSD is zero).

With ``fmt='npz'`` the same columns go to ``transmissibility.npz`` and ``third_octave.npz``,
one array per column under the name before the bracket, plus ``units``, a JSON text of
column -> unit. :func:`read_curves` reads either format back.
"""

from __future__ import annotations

from collections.abc import Mapping
import json
from pathlib import Path

import numpy as np

from pneutdc_analysis.octave import ThirdOctaveSpectrum
from pneutdc_analysis.spectral import FrequencyResponse
from pneutdc_common.errors import ParameterError, RecordError

__all__ = ['FORMATS', 'curve_columns', 'read_curves', 'third_octave_columns', 'write_curves']

#: Curve file formats of :func:`write_curves`.
FORMATS = ('csv', 'npz')

PSD_UNIT = '(m/s^2)^2/Hz'


def curve_columns(
    curves: Mapping[str, FrequencyResponse],
) -> list[tuple[str, str, np.ndarray]]:
    """(name, unit, values) of every column of ``transmissibility.csv``.

    Raises
    ------
    RecordError
        When the sides have different frequency axes (records of different sample rates).
    """
    if not curves:
        raise ParameterError('no transmissibility curve to write')
    first = next(iter(curves.values()))
    cols: list[tuple[str, str, np.ndarray]] = [('frequency', 'Hz', first.frequency)]
    for side, frf in curves.items():
        if frf.frequency.shape != first.frequency.shape or not np.allclose(
            frf.frequency, first.frequency
        ):
            raise RecordError(
                f'the {side} curve has another frequency axis than the first one '
                f'({frf.resolution:g} Hz at {frf.sample_rate:g} Hz vs {first.resolution:g} Hz '
                f'at {first.sample_rate:g} Hz): analyse the records separately'
            )
        cols += [
            (f'{side}_T_mag', '-', frf.magnitude),
            (f'{side}_T_phase', 'deg', np.degrees(np.angle(frf.response))),
            (f'{side}_coherence', '-', frf.coherence),
            (f'{side}_G_BB', PSD_UNIT, frf.input_psd),
            (f'{side}_G_XX', PSD_UNIT, frf.output_psd),
            (f'{side}_G_BX_mag', PSD_UNIT, np.abs(frf.cross_psd)),
        ]
    return cols


def third_octave_columns(
    spectra: Mapping[str, ThirdOctaveSpectrum],
) -> list[tuple[str, str, np.ndarray]]:
    """(name, unit, values) of every column of ``third_octave.csv``."""
    first = next(iter(spectra.values()))
    cols: list[tuple[str, str, np.ndarray]] = [
        ('centre', 'Hz', np.asarray(first.centres)),
        ('low_edge', 'Hz', np.asarray(first.edges)[:, 0]),
        ('high_edge', 'Hz', np.asarray(first.edges)[:, 1]),
    ]
    for name, spec in spectra.items():
        v = np.full(first.centres.shape, np.nan)
        common = np.isin(np.round(first.centres, 6), np.round(spec.centres, 6))
        mine = np.isin(np.round(spec.centres, 6), np.round(first.centres, 6))
        v[common] = np.asarray(spec.velocity)[mine]
        cols.append((name, 'm/s', v))
    return cols


def _write(path: Path, cols: list[tuple[str, str, np.ndarray]], fmt: str) -> Path:
    if fmt == 'csv':
        out = path.with_suffix('.csv')
        header = ','.join(f'{name} [{unit}]' for name, unit, _ in cols)
        data = np.column_stack([np.asarray(v, dtype=float) for _, _, v in cols])
        np.savetxt(out, data, delimiter=',', header=header, comments='', fmt='%.10g')
        return out
    out = path.with_suffix('.npz')
    arrays = {name: np.asarray(v, dtype=float) for name, _, v in cols}
    units = json.dumps({name: unit for name, unit, _ in cols})
    arrays['units'] = np.array(units)
    np.savez(out, **arrays)  # type: ignore[arg-type]
    return out


def write_curves(
    out_dir: Path,
    curves: Mapping[str, FrequencyResponse],
    third_octave: Mapping[str, ThirdOctaveSpectrum] | None = None,
    fmt: str = 'csv',
) -> list[Path]:
    """Write ``transmissibility.<fmt>`` and (if given) ``third_octave.<fmt>``; return paths.

    Parameters
    ----------
    out_dir : Path
        Directory (created).
    curves : mapping
        Side (``'passive'``, ``'active'``) -> transmissibility estimate.
    third_octave : mapping, optional
        Name -> 1/3-octave spectrum (``floor``, ``payload_passive``, ...).
    fmt : {'csv', 'npz'}
        File format.

    Raises
    ------
    ParameterError
        For an unknown format.
    """
    if fmt not in FORMATS:
        raise ParameterError(f'curve file format must be one of {", ".join(FORMATS)}, got {fmt!r}')
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [_write(out_dir / 'transmissibility', curve_columns(curves), fmt)]
    if third_octave:
        paths.append(_write(out_dir / 'third_octave', third_octave_columns(third_octave), fmt))
    return paths


def read_curves(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """Read a curve file written by :func:`write_curves`: (column -> values, column -> unit).

    Examples
    --------
    >>> import tempfile
    >>> f = np.linspace(0.0, 2.0, 3)
    >>> frf = FrequencyResponse.from_arrays(f, np.array([1.0, 2.0j, -3.0]))
    >>> with tempfile.TemporaryDirectory() as d:
    ...     paths = write_curves(Path(d), {'active': frf})
    ...     cols, units = read_curves(paths[0])
    >>> cols['active_T_phase'].tolist(), units['active_T_phase']
    ([0.0, 90.0, 180.0], 'deg')
    """
    p = Path(path)
    if p.suffix == '.npz':
        with np.load(p) as z:
            units = json.loads(str(z['units']))
            return {k: z[k] for k in units}, units
    names = p.read_text().splitlines()[0].split(',')
    data = np.loadtxt(p, delimiter=',', skiprows=1, ndmin=2)
    cols, units = {}, {}
    for k, head in enumerate(names):
        name, _, unit = head.partition(' [')
        cols[name] = data[:, k]
        units[name] = unit.rstrip(']')
    return cols, units
