"""The four-mount table from rosbag2 bags: ``pneutdc-transmissibility --table``.

A table bag (``pneutdc-launch --table --record``, or a lab's own ``ros2 bag record``) holds
every mount's ``mount_xx/base/accel`` and ``mount_xx/payload/accel``, and usually its
``chamber/pressure`` and ``tdc/pressure_demand``. :func:`load_table_bag` pairs each mount's
base and payload samples by stamp (:func:`pneutdc_analysis.transmissibility.load_records`, one
pass over the bag), keeps the samples all four mounts share, and returns them as the
:class:`~pneutdc_analysis.table_sim.TableResult` the offline simulator gives, so that
:func:`analyse_table_bags` runs the very analysis of ``pneutdc-sim table``
(:func:`pneutdc_analysis.table_report.analyse_table`):

* per mount, today's H1 from the floor under the mount to the top above it;
* the modal 3 x 3 H1 from floor heave/pitch/roll to top heave/pitch/roll (through the sensing
  matrix of the mount positions), with the multiple coherence of each output, band rms per
  mode and every cross term;
* the warp combination of the four measured chamber pressures about their static pressures
  (docs/table.md, "The warp");
* the passive record against the analytic transmissibility of the rigid top of the parameter
  file, where the multiple coherence exceeds 0.95, when the record is long enough
  (:data:`pneutdc_analysis.table_report.ANALYTIC_CHECK`).

The geometry (mount positions, the CoG, the static pressures) comes from the parameter file
(``--config``, ``plant_sim.table_*``): a bag does not carry it. Every figure that cannot be
trusted is flagged as in the single-mount analysis (:mod:`pneutdc_analysis.trust`), per mount
(gaps, two sources, low coherence, absurd samples) and per record (TDC inactive, trips, the
four mounts not sharing their samples, low multiple coherence of a mode).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
import math
from pathlib import Path
from typing import Any

import numpy as np

from pneutdc_analysis import bags
from pneutdc_analysis.graphvalues import GraphValues
from pneutdc_analysis.report import write_json
from pneutdc_analysis.selection import TimeBound
from pneutdc_analysis.table_report import (
    analyse_table,
    passive_vs_analytic,
    warp_bound,
    warp_figures,
    write_table_csv,
    write_table_plots,
)
from pneutdc_analysis.table_sim import TableResult
from pneutdc_analysis.transmissibility import (
    DEFAULT_FIELD,
    BagRecord,
    load_records,
    tdc_quality,
)
from pneutdc_analysis.trust import (
    MIN_ACTIVE_SHARE,
    MIN_COHERENCE,
    Flag,
    as_dicts,
    summary_flags,
    trip_flags,
    trip_records,
)
from pneutdc_common import topics
from pneutdc_common.errors import RecordError
from pneutdc_common.rigid import MODE_NAMES, MOUNT_NAMES, warp_combination
from pneutdc_plant.config import build_table_parameters

__all__ = ['TableBagRecord', 'analyse_table_bags', 'load_table_bag', 'table_structure']


@dataclass(frozen=True, eq=False)
class TableBagRecord:
    """The four mounts of a table bag on the samples they share.

    Attributes
    ----------
    path : Path
        The bag.
    result : TableResult
        ``time`` [s] (the record's time base), ``base_accel`` and ``payload_accel`` (n, 4)
        [m/s^2] in the mount order fl, fr, rl, rr, and ``chamber_pressure`` (n, 4) [Pa,
        absolute; NaN where a mount's pressure is missing] when the bag has them, over the
        analysed stretch.
    mounts : tuple of BagRecord
        Each mount's own record (:func:`~pneutdc_analysis.transmissibility.load_records`).
    quality : dict
        ``mounts`` (each mount's ``data_quality``), ``common`` (the samples the four share:
        ``samples``, ``gaps``, ``missing``, the analysed ``stretch`` [s from the start]),
        ``tdc`` (the least TDC share over the mounts), ``trips``.
    """

    path: Path
    result: TableResult
    mounts: tuple[BagRecord, ...]
    quality: dict[str, Any]


def _topic(i: int, name: str) -> str:
    return '/' + topics.mount_topic(i, name)


def load_table_bag(
    path: str | Path,
    skip: float = 0.0,
    *,
    start: TimeBound | None = None,
    end: TimeBound | None = None,
    ramp: float = 0.1,
    field: str = DEFAULT_FIELD,
) -> TableBagRecord:
    """Read a table bag: each mount aligned by stamp, the four on their common samples.

    Parameters
    ----------
    path : str or Path
        Bag directory or a single .mcap/.db3 file.
    skip : float
        Seconds at the start left out [s] (or ``start``).
    start, end : TimeBound, optional
        Analysed window.
    ramp : float
        TDC ramp time [s] (a bag with ``tdc/active`` but no demands).
    field : str
        Field of the acceleration messages (``linear_acceleration.z``).

    Returns
    -------
    TableBagRecord
        The longest stretch of consecutive samples that every mount has. Samples one mount
        lacks split the record; ``quality['common']`` counts them.

    Raises
    ------
    RecordError
        A missing mount topic (named, with the topics present), or fewer than 2 common
        samples; the errors of :func:`~pneutdc_analysis.transmissibility.load_records`.
    """
    path = Path(path)
    pairs = [(_topic(i, topics.BASE_ACCEL), _topic(i, topics.PAYLOAD_ACCEL)) for i in range(4)]
    pressures = {_topic(i, topics.CHAMBER_PRESSURE): 'fluid_pressure' for i in range(4)}
    recs, more = load_records(
        path, pairs, skip, base_field=field, payload_field=field, start=start, end=end,
        ramp=ramp, also=pressures,
    )  # fmt: skip
    fs = recs[0].sample_rate
    for name, r in zip(MOUNT_NAMES, recs, strict=True):
        if not math.isclose(r.sample_rate, fs, rel_tol=1e-9):
            raise RecordError(
                f'bag {path}: mount {name} samples at {r.sample_rate:g} Hz, mount '
                f'{MOUNT_NAMES[0]} at {fs:g} Hz: not one table'
            )
    # sample numbers on the record's time base: equal stamps give equal numbers
    ticks = [np.round(r.time[r.mask] * fs).astype(np.int64) for r in recs]
    common = ticks[0]
    for t in ticks[1:]:
        common = np.intersect1d(common, t, assume_unique=True)
    if common.size < 2:
        raise RecordError(f'bag {path}: the four mounts share fewer than 2 samples')
    step = np.diff(common)
    breaks = np.flatnonzero(step != 1)
    edges = np.concatenate(([0], breaks + 1, [common.size]))
    longest = int(np.argmax(np.diff(edges)))
    lo, hi = int(edges[longest]), int(edges[longest + 1])
    keep = common[lo:hi]
    base = np.empty((keep.size, 4))
    payload = np.empty((keep.size, 4))
    for i, (r, t) in enumerate(zip(recs, ticks, strict=True)):
        at = np.searchsorted(t, keep)
        base[:, i] = r.base[r.mask][at]
        payload[:, i] = r.payload[r.mask][at]
    time = recs[0].time[recs[0].mask][np.searchsorted(ticks[0], keep)]
    channels = {'time': time, 'base_accel': base, 'payload_accel': payload}
    source = recs[0].quality['time_source']
    if more:
        pressure = np.full((keep.size, 4), np.nan)
        for i in range(4):
            s = more.get(_topic(i, topics.CHAMBER_PRESSURE))
            if s is None:
                continue
            pt = np.round(s.times_ns(source).astype(np.float64) * 1e-9 * fs).astype(np.int64)
            order = np.argsort(pt, kind='stable')
            pt, pv = pt[order], s.values[order]
            k = np.clip(np.searchsorted(pt, keep), 0, max(pt.size - 1, 0))
            hit = pt[k] == keep if pt.size else np.zeros(keep.size, dtype=bool)
            pressure[hit, i] = pv[k[hit]]
        channels['chamber_pressure'] = pressure
    t0 = float(recs[0].time[0])
    quality = {
        'bag': str(path),
        'mounts': {name: dict(r.quality) for name, r in zip(MOUNT_NAMES, recs, strict=True)},
        'common': {
            'samples': int(common.size),
            'gaps': int(breaks.size),
            'missing': int(np.sum(step[breaks] - 1)),
            'analysed_samples': int(keep.size),
            'stretch': [round(float(time[0]) - t0, 6), round(float(time[-1]) - t0, 6)],
        },
        'time_source': source,
        'sample_rate': fs,
        'duration': keep.size / fs,
        'recovered': any(r.quality['recovered'] for r in recs),
    }
    result = TableResult(fs, channels, np.empty(0), np.empty(0), {'bag': str(path)})
    return TableBagRecord(path, result, tuple(recs), quality)


def table_structure(path: str | Path) -> str:
    """The control structure of an active table bag, from its topics.

    ``'per_mount'`` when a mount has its own ``tdc/active`` or ``payload/state_estimate``
    (every mount's chain), ``'modal'`` when the one ``tdc/active`` is at the top (the modal
    ``table_controller``), ``'active'`` when neither says.
    """
    names = {t.name for t in bags.list_topics(path)}
    if {_topic(0, topics.TDC_ACTIVE), _topic(0, topics.STATE_ESTIMATE)} & names:
        return 'per_mount'
    if '/' + topics.TDC_ACTIVE in names:
        return 'modal'
    return 'active'


def _side_tdc(rec: TableBagRecord) -> dict[str, Any]:
    """The TDC state of the record: each mount's, and the least share over the mounts."""
    per = {}
    for name, r in zip(MOUNT_NAMES, rec.mounts, strict=True):
        per[name] = tdc_quality(r, r.mask)
    shares = [q['on_fraction'] for q in per.values() if q['on_fraction'] is not None]
    sources = {q['source'] for q in per.values()}
    return {
        'on_fraction': min(shares) if shares else None,
        'source': ', '.join(sorted(s for s in sources if s)) or None,
        'mixed': any(q['mixed'] for q in per.values()),
        'mounts': per,
    }


def _flags(summary: Mapping[str, Any], side: str, rec: TableBagRecord) -> list[Flag]:
    """Every flag of one side: per mount (``trust.summary_flags``), then of the whole record."""
    flags: list[Flag] = []
    as_side = 'passive' if side == 'passive' else 'active'
    for name in MOUNT_NAMES:
        q = rec.quality['mounts'][name]
        mini = {
            as_side: summary['mounts'][side][name],
            'data_quality': {as_side: {'base': q['base'], 'payload': q['payload']}},
        }
        for f in summary_flags(mini):
            flags.append(Flag(f.kind, side, f'{side} mount {name}: {f.message.split(": ", 1)[1]}'))
    q = summary['data_quality'][side]
    share = q['tdc']['on_fraction']
    if side != 'passive' and share is not None and share < MIN_ACTIVE_SHARE:
        flags.append(
            Flag(
                'inactive',
                side,
                f'{side} record with TDC active for {share:.1%} of the analysed time at its '
                f'least active mount (< {MIN_ACTIVE_SHARE:.0%}, from {q["tdc"]["source"]}): '
                "the figure is not the active table's",
            )
        )
    flags += trip_flags(side, q.get('trips'))
    common = q['common']
    if common['gaps']:
        flags.append(
            Flag(
                'gaps',
                side,
                f'{side}: the four mounts do not share {common["missing"]} sample(s) in '
                f'{common["gaps"]} gap(s); the longest common stretch is analysed '
                f'({common["analysed_samples"]} of {common["samples"]} samples)',
            )
        )
    for mode in MODE_NAMES:
        c = summary['modal'][side][mode]['min_coherence_1.6-10Hz']
        if c is not None and c < MIN_COHERENCE:
            flags.append(
                Flag(
                    'low_coherence',
                    side,
                    f'{side}: multiple coherence of {mode} down to {c:.3g} in 1.6-10 Hz (< '
                    f'{MIN_COHERENCE:g}): its transmissibility there is noise',
                )
            )
    return flags


#: Largest relative difference between a mount's mean measured pressure and the static
#: pressure of the parameter file before the file is taken for another table's.
STATIC_PRESSURE_TOLERANCE = 0.02


def _model_flags(runs: Mapping[str, TableResult], p0: np.ndarray) -> list[Flag]:
    """A ``model`` flag per record whose mounts do not carry the parameter file's loads.

    Each mount's mean absolute chamber pressure is its static pressure P0_i (the TDC's demand
    has no mean): one off by more than :data:`STATIC_PRESSURE_TOLERANCE` says the file's mass,
    CoG or mounts are not the table's, and the modal figures and the warp built on it are not
    the table's either.
    """
    flags = []
    for side, r in runs.items():
        pressure = r.channels.get('chamber_pressure')
        if pressure is None:
            continue
        off = []
        for m, column, p in zip(MOUNT_NAMES, pressure.T, p0, strict=True):
            read = column[np.isfinite(column)]  # (a mount without pressures: nothing to judge)
            if read.size and abs(read.mean() - p) > STATIC_PRESSURE_TOLERANCE * p:
                off.append(f'{m} {read.mean() / 1e3:.1f} kPa against {p / 1e3:.1f} kPa')
        if off:
            flags.append(
                Flag(
                    'model',
                    side,
                    f"{side}: the mounts' mean pressures are not the static pressures of the "
                    f'parameter file ({", ".join(off)}): its table (mass, CoG, mounts) is not '
                    'the one recorded, and the modal figures and the warp rest on it',
                )
            )
    return flags


def analyse_table_bags(
    passive: str | Path,
    active: str | Path | None,
    out_dir: str | Path,
    values: GraphValues,
    *,
    resolution: float = 0.2,
    skip: float = 0.0,
    start: TimeBound | None = None,
    end: TimeBound | None = None,
    plots: bool = True,
) -> dict[str, Any]:
    """``pneutdc-transmissibility --table``: a passive table bag and an active one, analysed.

    Writes ``summary.json`` (the keys of ``pneutdc-sim table``'s, from the bags, plus
    ``data_quality``, ``flags`` and ``warnings``), ``modal_transmissibility.csv``,
    ``mount_transmissibility.csv`` and the plots into ``out_dir``; returns the summary.

    Parameters
    ----------
    passive : str or Path
        Bag recorded with every TDC off.
    active : str or Path, optional
        Bag recorded with TDC on; its structure is named from its topics
        (:func:`table_structure`).
    out_dir : str or Path
        Output directory.
    values : GraphValues
        Parameters: the table's geometry and static pressures (``plant_sim.table_*``), the
        TDC ramp (``tdc_controller.ramp_time``), the warp bound (the compensator's).
    resolution : float
        Frequency resolution of the band figures [Hz].
    skip, start, end
        Analysed window, as :func:`load_table_bag`.
    """
    table = build_table_parameters(values['plant_sim'])
    ramp = float(values['tdc_controller']['ramp_time'])
    given = {'passive': Path(passive)}
    if active is not None:
        given[table_structure(active)] = Path(active)
    loaded: dict[str, TableBagRecord] = {}
    for side, path in given.items():
        rec = load_table_bag(path, skip, start=start, end=end, ramp=ramp)
        nperseg = max(1, round(rec.result.sample_rate / resolution))
        n = len(rec.result)
        if n < nperseg:
            raise RecordError(
                f'{side} bag {path}: {n} samples common to the four mounts '
                f'({n / rec.result.sample_rate:.4g} s) are too short for {resolution:g} Hz '
                f'resolution: one segment needs {nperseg}'
            )
        loaded[side] = rec
    runs = {side: r.result for side, r in loaded.items()}
    try:
        analysis = analyse_table(table, runs, resolution)
    except RecordError as exc:
        which = ', '.join(f'{side} bag {r.path}' for side, r in loaded.items())
        raise RecordError(f'{which}: {exc}') from None
    p0 = np.asarray(table.static_pressures)
    c = warp_combination(table.kinematics)
    warp: dict[str, Any] = {}
    warps: dict[str, np.ndarray] = {}
    for side, r in runs.items():
        pressure = r.channels.get('chamber_pressure')
        if pressure is None or not np.all(np.isfinite(pressure)):
            missing = (
                'no' if pressure is None else f'{int(np.sum(~np.isfinite(pressure)))} missing'
            )
            warp[side] = {'skipped': f'{missing} chamber pressure samples of the four mounts'}
            continue
        w = (pressure - p0) @ c
        warps[side] = w
        warp[side] = {**warp_figures(w, r.sample_rate), 'measured': True}
    bound = warp_bound(values) if 'modal' in runs else None
    if bound is not None:
        warp['bound'] = bound
        modal = warp.get('modal', {})
        if 'rms' in modal:  # measured pressures: the bound of the measured warp
            modal['within_peak_bound'] = bool(modal['peak'] <= bound['measured_peak_bound'])
            modal['rms_over_stationary_rms'] = modal['rms'] / bound['measured_stationary_rms']
    quality: dict[str, Any] = {}
    for side, rec in loaded.items():
        q = dict(rec.quality)
        q['tdc'] = _side_tdc(rec)
        q['trips'] = trip_records(rec.path)
        quality[side] = q
    summary: dict[str, Any] = {
        'scenario': 'table',
        'source': 'rosbag2',
        'bags': {side: str(r.path) for side, r in loaded.items()},
        'structure': next((s for s in runs if s != 'passive'), None),
        'table': {
            'mount_positions': dict(zip(MOUNT_NAMES, table.positions.tolist(), strict=True)),
            'cog': [table.cog_x, table.cog_y],
            'static_pressures': dict(zip(MOUNT_NAMES, table.static_pressures, strict=True)),
            'modal_frequencies': table.modal_frequencies,
            'from': 'the parameter file (a bag does not carry the geometry)',
        },
        'data_quality': quality,
        **analysis.summary,
        'warp': warp,
        'passive_vs_analytic': passive_vs_analytic(table, runs['passive']),
    }
    flags = [f for side, rec in loaded.items() for f in _flags(summary, side, rec)]
    flags += _model_flags(runs, p0)
    summary['flags'] = as_dicts(flags)
    summary['warnings'] = [f.message for f in flags]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = [out / 'summary.json', *write_table_csv(analysis, table, out)]
    if plots:
        files += write_table_plots(analysis, table, warps, runs['passive'].sample_rate, bound, out)
    summary['files'] = [p.name for p in files]
    write_json(out / 'summary.json', summary)
    return summary
