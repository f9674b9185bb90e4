"""Transmissibility from rosbag2 bags: ``transmissibility`` node, ``pneutdc-transmissibility``.

Reads any rosbag2 bag (pneutdc's own recorder or ``ros2 bag record``), pairs base and
payload acceleration samples by header stamp (receive time when every stamp is zero), and
writes the same ``summary.json`` and plots as the offline simulator (:mod:`report`). A
passive and an active bag give the improvement ratios of the paper's Section 3.3.

Errors name the file and the problem: a missing topic lists the topics present, a wrong type
names both types, a corrupt chunk in a closed bag is named with its byte offset, a record too
short for the resolution says how long it must be, gaps and duplicates are counted and
reported (``data_quality``); the command line prints them in one line and exits with status 2,
never with a traceback.

A bag whose writer died (no MCAP footer, no ``metadata.yaml``, an sqlite3 hot journal) is read
up to its last intact record. The analysis then goes on, the command line says so in one
``warning:`` line on stderr (which bag, how many messages were read, what tail was dropped),
and ``summary.json`` carries ``data_quality.<side>.recovered: true`` and the reader's note in
``data_quality.<side>.recovery``. Only if the intact part is too short does it fail.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
import math
from pathlib import Path
import sys
from typing import Any
import warnings

import numpy as np

from pneutdc_analysis import bags
from pneutdc_analysis.alignment import align
from pneutdc_analysis.curves import FORMATS
from pneutdc_analysis.plots import COHERENCE_THRESHOLD
from pneutdc_analysis.report import (
    OVERLAYS,
    Record,
    analyse_transmissibility,
    write_results,
)
from pneutdc_analysis.selection import (
    OFF,
    ON,
    TdcLevels,
    TimeBound,
    check_distinct,
    describe_stretches,
    stretches,
    tdc_levels,
    window_mask,
)
from pneutdc_analysis.trust import as_dicts, record_flags, summary_flags, trip_records
from pneutdc_common import topics
from pneutdc_common.cli import ArgumentParser, directory_argument
from pneutdc_common.errors import ConfigurationError, PneutdcError, RecordError
from pneutdc_common.paramspec import ParamSpec

__all__ = [
    'BagRecord',
    'DEFAULT_FIELD',
    'TRANSMISSIBILITY_PARAMETERS',
    'analyse_bags',
    'cli',
    'load_record',
    'load_records',
    'main',
    'tdc_quality',
]

#: Field of the base and payload messages analysed by default (sensor_msgs/Imu).
DEFAULT_FIELD = 'linear_acceleration.z'
#: Seconds left out after each TDC switch (after the ramp) by ``--split-by-tdc``.
DEFAULT_SETTLE = 2.0
#: Fields read as accelerations (the 1/3-octave velocities need accelerations).
_ACCELERATION_FIELDS = ('imu.', 'linear_acceleration.')
#: The TDC's diagnostics status and key of its gain b (read from /diagnostics).
_GAIN_SELECTOR = 'diagnostic:tdc:gain'

S = ParamSpec
#: Parameters of the ``transmissibility`` node (the CLI has the same options).
TRANSMISSIBILITY_PARAMETERS: tuple[ParamSpec, ...] = (
    S(
        'mode',
        'bags',
        "'bags': analyse the bags once and exit; 'stream': a live view of the running graph",
        choices=('bags', 'stream'),
        read_only=True,
    ),
    S('passive_bag', '', 'bag recorded with TDC off', read_only=True),
    S('active_bag', '', 'bag recorded with TDC on', read_only=True),
    S(
        'out_dir',
        '',
        "where summary.json, the curve files and plots go ('' = runs/analysis-<time>)",
        read_only=True,
    ),
    S('base_topic', topics.BASE_ACCEL, 'base acceleration topic', read_only=True),
    S('payload_topic', topics.PAYLOAD_ACCEL, 'payload acceleration topic', read_only=True),
    S('base_field', DEFAULT_FIELD, 'field of the base messages', read_only=True),
    S('payload_field', DEFAULT_FIELD, 'field of the payload messages', read_only=True),
    S('resolution', 0.2, 'frequency resolution of H1', 'Hz', 1e-3, 100.0, read_only=True),
    S(
        'skip',
        0.0,
        'seconds at the start of each record to leave out (start-up)',
        's',
        0.0,
        1e5,
        read_only=True,
    ),
    S(
        'start',
        '',
        "analyse from here: seconds from the record's start, or @<stamp in s> ('' = start)",
        read_only=True,
    ),
    S('end', '', "analyse up to here, as start ('' = the end)", read_only=True),
    S(
        'split_by_tdc',
        False,
        'cut one bag into its passive and active stretches (tdc/active) and analyse both',
        read_only=True,
    ),
    S(
        'settle',
        DEFAULT_SETTLE,
        'seconds left out after each TDC switch and its ramp (split_by_tdc)',
        's',
        0.0,
        1e4,
        read_only=True,
    ),
    S(
        'coherence_threshold',
        COHERENCE_THRESHOLD,
        'bins with a lower measured coherence are shaded in the plots; the live view counts them',
        '',
        0.0,
        1.0,
        read_only=True,
    ),
    S('format', 'csv', 'curve file format', choices=FORMATS, read_only=True),
    S(
        'publish_period',
        5.0,
        'stream: seconds of table time between two publications of the live view',
        's',
        0.1,
        3600.0,
        read_only=True,
    ),
)


@dataclass(frozen=True, eq=False)
class BagRecord:
    """Base and payload signals read from one bag, aligned, and what is known about TDC.

    Attributes
    ----------
    path : Path
        The bag.
    time, base, payload : numpy.ndarray
        Aligned sample times [s] (the record's time base) and values of the whole record.
    sample_rate : float
        [Hz].
    mask : numpy.ndarray
        Samples inside the analysed window (``skip``, ``start``, ``end``).
    window : (float, float)
        Analysed window [s] in the record's time base.
    levels : TdcLevels or None
        TDC off/on/ramping per sample (None: the bag has neither ``tdc/pressure_demand``
        nor ``tdc/active``).
    gain : float or None
        The TDC gain b the bag's /diagnostics report (last value), None without it.
    accelerations : bool
        Both fields are accelerations.
    quality : dict
        The ``data_quality`` entry.
    """

    path: Path
    time: np.ndarray
    base: np.ndarray
    payload: np.ndarray
    sample_rate: float
    mask: np.ndarray
    window: tuple[float, float]
    levels: TdcLevels | None
    gain: float | None
    accelerations: bool
    quality: dict[str, Any] = field(default_factory=dict)

    @property
    def record(self) -> Record:
        """The analysed window as one record."""
        return Record(
            self.base[self.mask],
            self.payload[self.mask],
            self.sample_rate,
            accelerations=self.accelerations,
        )

    def stretch_record(self, ranges: Sequence[tuple[int, int]]) -> Record:
        """The record pooled over index ranges of the whole record."""
        return Record(self.base, self.payload, self.sample_rate, tuple(ranges), self.accelerations)


def _full(topic: str) -> str:
    return topic if topic.startswith('/') else '/' + topic


def _sibling(topic: str, name: str) -> str:
    """``name`` in the namespace of ``topic`` (``/ns/base/accel`` -> ``/ns/tdc/active``)."""
    parts = _full(topic).strip('/').split('/')
    ns = '/'.join(parts[:-2])
    return f'/{ns}/{name}' if ns else f'/{name}'


def _receive_to_record_time(
    receive_ns: np.ndarray, base: bags.Series, index: np.ndarray, time: np.ndarray, source: str
) -> np.ndarray:
    """Map receive times [ns] onto the record's time base [s] through the base samples."""
    if source == 'receive':
        return receive_ns.astype(np.float64) * 1e-9
    rx = base.receive_ns[index]
    order = np.argsort(rx, kind='stable')
    k = np.searchsorted(rx[order], receive_ns, side='left')
    at = np.clip(k, 0, rx.size - 1)
    out = time[order][at].astype(np.float64)
    out[k == 0] = -np.inf  # before the first sample: the state at the start
    return out


def load_record(
    path: str | Path,
    base_topic: str = topics.BASE_ACCEL,
    payload_topic: str = topics.PAYLOAD_ACCEL,
    skip: float = 0.0,
    *,
    base_field: str = DEFAULT_FIELD,
    payload_field: str = DEFAULT_FIELD,
    start: TimeBound | None = None,
    end: TimeBound | None = None,
    ramp: float = 0.1,
) -> BagRecord:
    """Read, align and window the base and payload signals of a bag; find the TDC state.

    Parameters
    ----------
    path : str or Path
        Bag directory or a single .mcap/.db3 file.
    base_topic, payload_topic : str
        Topics of the two signals.
    skip : float
        Seconds at the start of the record to leave out [s].
    base_field, payload_field : str
        Field selectors (:func:`pneutdc_analysis.bags.cdr.parse_selector`), e.g.
        ``linear_acceleration.z``, ``fluid_pressure``, ``data``, ``position[blend]``,
        ``data[2]``.
    start, end : TimeBound, optional
        Analysed window; ``start`` and ``skip`` exclude each other.
    ramp : float
        TDC ramp time [s], used only for a bag with ``tdc/active`` but no pressure demand.

    Raises
    ------
    RecordError
        For a missing or unreadable bag, missing topic, wrong type, or a record with fewer
        than 2 aligned samples.
    ConfigurationError, ParameterError
        For base = payload, an unknown field, both ``skip`` and ``start``, or a window
        outside the record.
    """
    return load_records(
        path,
        [(base_topic, payload_topic)],
        skip,
        base_field=base_field,
        payload_field=payload_field,
        start=start,
        end=end,
        ramp=ramp,
    )[0][0]


def load_records(
    path: str | Path,
    pairs: Sequence[tuple[str, str]],
    skip: float = 0.0,
    *,
    base_field: str = DEFAULT_FIELD,
    payload_field: str = DEFAULT_FIELD,
    start: TimeBound | None = None,
    end: TimeBound | None = None,
    ramp: float = 0.1,
    also: Mapping[str, str] | None = None,
) -> tuple[list[BagRecord], dict[str, bags.Series]]:
    """:func:`load_record` for several (base, payload) topic pairs of one bag, read once.

    Each pair is aligned, windowed and given its TDC state from the ``tdc/pressure_demand``
    or ``tdc/active`` of its own namespace (the four mounts of a table: ``mount_fl/...``).
    ``also`` (topic -> field selector) names further topics read in the same pass, each
    optional: they are returned as read, in the second item, when the bag has them. The
    other parameters and the errors are :func:`load_record`'s.
    """
    path = Path(path)
    names = [(_full(b), _full(p)) for b, p in pairs]
    for base_name, payload_name in names:
        check_distinct((base_name, base_field), (payload_name, payload_field), f'bag {path}')
    if skip and start is not None:
        raise ConfigurationError(
            f'bag {path}: give --skip ({skip:g} s) or --start ({start}), not both'
        )
    if skip:
        start = TimeBound(float(skip))
    diag_name = topics.DIAGNOSTICS
    wanted: dict[str, str] = {}
    for base_name, payload_name in names:
        wanted.setdefault(base_name, base_field)
        wanted.setdefault(payload_name, payload_field)
    extra: dict[str, str] = {}
    for base_name, _ in names:
        extra[_sibling(base_name, topics.TDC_ACTIVE)] = 'bool'
        extra[_sibling(base_name, topics.PRESSURE_DEMAND)] = 'joint:blend'
    extra[diag_name] = _GAIN_SELECTOR
    for name, sel in extra.items():
        wanted.setdefault(name, sel)
    more = {_full(n): sel for n, sel in (also or {}).items() if _full(n) not in wanted}
    wanted.update(more)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        while True:
            try:
                optional = [n for n in extra if n in wanted and wanted[n] == extra[n]]
                optional += list(more)
                series = bags.read_series(path, wanted, optional=optional)
                break
            except RecordError as exc:
                demands = [n for n in optional if extra.get(n) == 'joint:blend' and n in str(exc)]
                table = '/' + topics.mount_topic(0, topics.BASE_ACCEL)
                mounts = any(b.startswith('/mount_') for b, _ in names)
                if not mounts and 'not found' in str(exc) and f'{table} (' in str(exc):
                    raise RecordError(
                        f'{exc} (the bag of a four-mount table: pneutdc-transmissibility '
                        '--table analyses it)'
                    ) from None
                if 'joint' not in str(exc) or not demands:
                    raise
                wanted.pop(demands[0])  # a demand topic without a blend: not ours
    notes = []
    for w in caught:  # the recovery is reported in the quality (and by the CLI), once
        if issubclass(w.category, bags.BagRecoveredWarning):
            text = ' '.join(str(w.message).split())
            notes.append(text.removeprefix(f'bag {path} was recovered: '))
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno, source=w.source)
    ours = {n: v for n, v in series.items() if n not in extra or wanted[n] == extra[n]}
    gain = None
    if diag_name in ours:
        g = series[diag_name].values
        g = g[np.isfinite(g)]
        gain = float(g[-1]) if g.size else None
    records = [
        _record(
            path,
            series,
            ours,
            base_name,
            payload_name,
            start,
            end,
            ramp,
            gain,
            notes,
            (base_field, payload_field),
        )  # fmt: skip
        for base_name, payload_name in names
    ]
    return records, {n: series[n] for n in more if n in series}


def _record(
    path: Path,
    series: Mapping[str, bags.Series],
    ours: Mapping[str, bags.Series],
    base_name: str,
    payload_name: str,
    start: TimeBound | None,
    end: TimeBound | None,
    ramp: float,
    gain: float | None,
    notes: Sequence[str],
    fields: tuple[str, str],
) -> BagRecord:
    """One pair of :func:`load_records`: aligned, windowed, with its TDC state."""
    base, payload = series[base_name], series[payload_name]
    dt = np.diff(base.times_ns())
    dt = dt[dt > 0]
    if dt.size == 0:
        raise RecordError(f'bag {path}: {base_name} has no increasing sample times')
    period = float(np.median(dt)) / 1e9  # whole nanoseconds: 1 ms exactly at 1 kHz
    try:
        aligned = align(base, payload, period)
    except RecordError as exc:
        raise RecordError(f'bag {path}: {exc}') from None
    mask, lo, hi = window_mask(aligned.time, start, end, f'bag {path}')
    if mask.sum() < 2:
        raise RecordError(f'bag {path}: fewer than 2 samples in the analysed window')
    fs = 1.0 / period
    active_name = _sibling(base_name, topics.TDC_ACTIVE)
    demand_name = _sibling(base_name, topics.PRESSURE_DEMAND)
    levels = _levels(ours, aligned, base, active_name, demand_name, ramp)
    t0 = float(aligned.time[0])
    quality = {
        'bag': str(path),
        'time_source': aligned.time_source,
        'sample_rate': fs,
        'samples': int(mask.sum()),
        'duration': float(mask.sum() / fs),
        'skipped_s': float(lo - t0),
        'recovered': bool(base.recovered or payload.recovered),
        'undecodable': base.undecodable + payload.undecodable,
        'recovery': '; '.join(notes),
        'messages': {base_name: len(base), payload_name: len(payload)},
        'first_receive_time': float(base.receive_ns.min()) * 1e-9,
        'base': _quality(aligned.base_quality),
        'payload': _quality(aligned.payload_quality),
    }
    return BagRecord(
        path,
        aligned.time,
        aligned.base,
        aligned.payload,
        fs,
        mask,
        (lo, hi),
        levels,
        gain,
        all(f.startswith(_ACCELERATION_FIELDS) for f in fields),
        quality,
    )


def _levels(
    series: Mapping[str, bags.Series],
    aligned: Any,
    base: bags.Series,
    active_name: str,
    demand_name: str,
    ramp: float,
) -> TdcLevels | None:
    source = aligned.time_source
    if demand_name in series:
        d = series[demand_name]
        ok = np.isfinite(d.values)
        if ok.any():
            bt = d.times_ns(source)[ok].astype(np.float64) * 1e-9
            return tdc_levels(aligned.time, blend_time=bt, blend=d.values[ok])
    if active_name in series:
        a = series[active_name]
        at = _receive_to_record_time(a.receive_ns, base, aligned.base_index, aligned.time, source)
        return tdc_levels(aligned.time, active_time=at, active=a.values, ramp=ramp)
    return None


def _quality(q: Any) -> dict[str, int]:
    return {
        'samples': q.samples,
        'duplicates': q.duplicates,
        'backwards': q.backwards,
        'gaps': q.gaps,
        'missing': q.missing,
        'unmatched': q.unmatched,
        'conflicting': q.conflicting,
    }


def _bound(value: TimeBound | str | float | None, name: str) -> TimeBound | None:
    if value is None or isinstance(value, TimeBound):
        return value
    return TimeBound.parse(value, name)


def tdc_quality(rec: BagRecord, mask: np.ndarray) -> dict[str, Any]:
    """TDC over ``mask``: ``source``, ``switches``, ``on_fraction``, ``mixed``, ``gain``."""
    lv = rec.levels
    if lv is None:
        return {'source': None, 'switches': None, 'on_fraction': None, 'mixed': False,
                'gain': rec.gain}  # fmt: skip
    inside = lv.level[mask]
    settled = inside[inside >= 0]
    switches = int(np.count_nonzero(np.diff(settled))) if settled.size else 0
    return {
        'source': lv.source,
        'switches': switches,
        'on_fraction': lv.on_fraction(mask),
        'mixed': bool(np.any(inside != ON) and np.any(inside != OFF)),
        'gain': rec.gain,
    }


def _mixing_warning(side: str, rec: BagRecord, tdc: dict[str, Any]) -> str | None:
    """The warning for a record analysed whole whose TDC state is not the side's."""
    if tdc['source'] is None:
        return None
    on = tdc['on_fraction']
    where = f'{side} bag {rec.path}'
    if tdc['mixed']:
        return (
            f'{where}: TDC was switched {tdc["switches"]} time(s) in the analysed record '
            f'({tdc["source"]}; on or ramping for {on:.0%} of it): it is analysed as one '
            f'"{side}" record that mixes passive and active stretches; --split-by-tdc '
            'analyses them apart'
        )
    if side == 'active' and on == 0.0:
        return f'{where}: TDC was off throughout the analysed record ({tdc["source"]})'
    if side == 'passive' and on == 1.0:
        return f'{where}: TDC was on throughout the analysed record ({tdc["source"]})'
    return None


def _config_values(config: str | Path | None) -> dict[str, dict[str, Any]]:
    from pneutdc_analysis.graphvalues import graph_values

    return graph_values(config)


def analyse_bags(
    passive: str | Path | None,
    active: str | Path | None,
    out_dir: str | Path,
    *,
    bag: str | Path | None = None,
    base_topic: str = topics.BASE_ACCEL,
    payload_topic: str = topics.PAYLOAD_ACCEL,
    base_field: str = DEFAULT_FIELD,
    payload_field: str = DEFAULT_FIELD,
    resolution: float = 0.2,
    skip: float = 0.0,
    start: TimeBound | str | float | None = None,
    end: TimeBound | str | float | None = None,
    split_by_tdc: bool = False,
    settle: float = DEFAULT_SETTLE,
    plots: bool = True,
    fmt: str = 'csv',
    overlays: Sequence[str] = (),
    coherence_threshold: float = COHERENCE_THRESHOLD,
    summary_name: str = 'summary.json',
    extra: Mapping[str, Any] | None = None,
    run: str | None = None,
    config: str | Path | None = None,
) -> dict[str, Any]:
    """Transmissibility summary (same keys as the simulator's) from a passive and/or active bag.

    Writes the summary (``summary_name``), the curve files and the plots into ``out_dir`` and
    returns the summary. With ``split_by_tdc`` one bag (given as ``passive`` or ``active``)
    is cut into its passive and active stretches and both are analysed; otherwise a bag in
    which TDC was switched is analysed whole, with a warning in ``summary['warnings']`` (and
    ``data_quality.<side>.tdc.mixed``).

    Parameters
    ----------
    passive, active : str or Path, optional
        Bags recorded with TDC off / on.
    out_dir : str or Path
        Output directory.
    bag : str or Path, optional
        One bag instead of ``passive``/``active``: split with ``split_by_tdc``, otherwise
        analysed as ``passive`` if TDC was off throughout, else as ``active`` (also when the
        bag holds no TDC state: ``data_quality.active.tdc.source`` is null then).
    base_topic, payload_topic, base_field, payload_field : str
        The two signals (:func:`load_record`); the same signal twice is refused.
    resolution : float
        Frequency resolution [Hz].
    skip : float
        Seconds left out at the start [s] (or use ``start``).
    start, end : TimeBound or str, optional
        Analysed window: seconds from the record's start, or ``'@<stamp>'``.
    split_by_tdc : bool
        Cut one bag into passive and active stretches.
    settle : float
        Seconds left out after each TDC switch and its ramp [s].
    plots : bool
        Draw the PNG plots.
    fmt : {'csv', 'npz'}
        Curve file format.
    overlays : sequence of str
        Any of ``analytic``, ``reference``, ``paper`` on the transmissibility plot.
    coherence_threshold : float
        Shading threshold of the plots.
    summary_name : str
        File name of the summary.
    extra : mapping, optional
        Sections written first in the summary (the demo's ``demo`` section).
    run : str, optional
        Run name in the plot titles (default: the name of ``out_dir``).
    config : str or Path, optional
        Parameter file for the ramp time, the isolator and the reference model
        (default ``config/pneutdc.yaml``).
    """
    if bag is not None and (passive is not None or active is not None):
        raise ConfigurationError('give one bag, or a passive and/or an active bag, not both')
    if passive is None and active is None and bag is None:
        raise RecordError('give a passive bag, an active bag, or both')
    start_b, end_b = _bound(start, 'start'), _bound(end, 'end')
    values = _config_values(config)
    tdc_cfg = values['tdc_controller']
    ramp = float(tdc_cfg['ramp_time'])
    opts = dict(
        base_topic=base_topic,
        payload_topic=payload_topic,
        skip=skip,
        base_field=base_field,
        payload_field=payload_field,
        start=start_b,
        end=end_b,
        ramp=ramp,
    )
    warns: list[str] = []
    skipped: list[str] = []  # --split-by-tdc: a side with no stretch long enough
    not_analysed: dict[str, str] = {}
    records: dict[str, Record] = {}
    loaded: dict[str, BagRecord] = {}
    selection: dict[str, dict[str, Any]] = {}
    quality: dict[str, dict[str, Any]] = {}
    if split_by_tdc:
        if passive is not None and active is not None:
            raise ConfigurationError('--split-by-tdc analyses one bag: give it alone')
        path = bag if bag is not None else (passive if passive is not None else active)
        assert path is not None
        rec = load_record(path, **opts)  # type: ignore[arg-type]
        if rec.levels is None:
            raise RecordError(
                f'bag {rec.path}: has neither {_sibling(base_topic, topics.PRESSURE_DEMAND)} '
                f'nor {_sibling(base_topic, topics.TDC_ACTIVE)}: cannot split it by TDC'
            )
        for side, want in (('passive', OFF), ('active', ON)):
            ranges = stretches(rec.time, rec.levels, want, settle, rec.mask)
            longest = max((b - a for a, b in ranges), default=0)
            nperseg = max(1, round(rec.sample_rate / resolution))
            if longest < nperseg:
                skipped.append(
                    f'bag {rec.path}: no {side} stretch holds one {nperseg / rec.sample_rate:g} '
                    f's segment ({len(ranges)} stretch(es), the longest '
                    f'{longest / rec.sample_rate:.3g} s): the {side} side is not analysed'
                )
                not_analysed[side] = skipped[-1]  # a flag (--strict: exit 2)
                continue
            loaded[side] = rec
            records[side] = rec.stretch_record(ranges)
            in_stretch = np.zeros(rec.time.size, dtype=bool)
            for a, b in ranges:
                in_stretch[a:b] = True
            q = dict(rec.quality)
            q['samples'] = int(in_stretch.sum())
            q['duration'] = float(in_stretch.sum() / rec.sample_rate)
            q['tdc'] = tdc_quality(rec, in_stretch)
            q['trips'] = trip_records(rec.path)
            quality[side] = q
            selection[side] = _selection(rec, ranges, True, settle)
        if not records:
            raise RecordError(f'bag {rec.path}: neither side has a stretch long enough; '
                              + '; '.join(skipped))  # fmt: skip
    else:
        given: dict[str, BagRecord] = {}
        if bag is not None:
            rec = load_record(bag, **opts)  # type: ignore[arg-type]
            off = rec.levels is not None and rec.levels.on_fraction(rec.mask) == 0.0
            given['passive' if off else 'active'] = rec
        for side, path in (('passive', passive), ('active', active)):
            if path is not None:
                given[side] = load_record(path, **opts)  # type: ignore[arg-type]
        for side, rec in given.items():
            _check_length(side, rec, resolution)
            loaded[side] = rec
            records[side] = rec.record
            q = dict(rec.quality)
            q['tdc'] = tdc_quality(rec, rec.mask)
            q['trips'] = trip_records(rec.path)
            if (w := _mixing_warning(side, rec, q['tdc'])) is not None:
                warns.append(w)
            quality[side] = q
            selection[side] = _selection(rec, [], False, settle)
    try:
        analysis = analyse_transmissibility(
            records.get('passive'), records.get('active'), resolution=resolution
        )
    except RecordError as exc:
        which = ', '.join(f'{name} bag {r.path}' for name, r in loaded.items())
        raise RecordError(f'{which}: {exc}') from None
    summary: dict[str, Any] = {
        **(extra or {}),
        'source': 'rosbag2',
        'bags': {name: str(r.path) for name, r in loaded.items()},
        'topics': {'base': _full(base_topic), 'payload': _full(payload_topic)},
        'fields': {'base': base_field, 'payload': payload_field},
        'selection': selection,
        'data_quality': quality,
        'warnings': warns,
        **analysis.summary,
    }
    if not_analysed:
        summary['not_analysed'] = not_analysed
    flags = [
        f for side, r in records.items() for f in record_flags(side, r.base_accel, r.payload_accel)
    ]
    flags += summary_flags(summary)
    summary['flags'] = as_dicts(flags)
    warns.extend(f.message for f in flags)
    out = Path(out_dir)
    from pneutdc_plant.config import build_isolator

    write_results(
        analysis,
        out,
        summary,
        summary_name=summary_name,
        fmt=fmt,
        plot=plots,
        isolator=build_isolator(values['plant_sim']),
        overlays=tuple(overlays),
        reference=(tdc_cfg['reference_frequency'], tdc_cfg['reference_damping']),
        coherence_threshold=coherence_threshold,
        title=_title(loaded, run or out.name, split_by_tdc),
    )
    return summary


def _selection(
    rec: BagRecord, ranges: Sequence[tuple[int, int]], split: bool, settle: float
) -> dict[str, Any]:
    t0 = float(rec.time[0])
    lo, hi = rec.window
    return {
        'start': round(lo - t0, 6),
        'end': round(hi - t0, 6),
        'start_stamp': lo,
        'end_stamp': hi,
        'split_by_tdc': split,
        'settle': settle if split else None,
        'stretches': describe_stretches(rec.time, ranges) if split else None,
    }


def _title(loaded: Mapping[str, BagRecord], run: str, split: bool) -> str:
    names = []
    for side, rec in loaded.items():
        names.append(f'{side} {rec.path.name}')
    if split:
        names = [f'{next(iter(loaded.values())).path.name} split by TDC']
    gains = [r.gain for s, r in loaded.items() if s == 'active' and r.gain is not None]
    gain = f'b = {gains[0]:g} Pa s$^2$/m' if gains else 'b not in the bag'
    return f'{", ".join(dict.fromkeys(names))} | run {run} | {gain}'


def _check_length(side: str, rec: BagRecord, resolution: float) -> None:
    """Raise RecordError naming the bag if its record is shorter than one segment."""
    fs = rec.sample_rate
    if not (np.isfinite(resolution) and resolution > 0):
        return  # the spectral estimate names the bad resolution
    nperseg = max(1, round(fs / resolution))
    n = int(rec.mask.sum())
    if n >= nperseg:
        return
    skipped = rec.quality['skipped_s']
    after = f' after leaving out the first {skipped:g} s' if skipped else ''
    msg = (
        f'{side} bag {rec.path}: record of {n} aligned samples ({n / fs:.4g} s at {fs:g} Hz)'
        f'{after} is too short for {resolution:g} Hz resolution: one segment needs {nperseg} '
        f'samples ({nperseg / fs:.4g} s)'
    )
    if rec.quality['recovered']:
        msg += (
            '; the bag was recovered (its writer did not close it) and only its intact part '
            f'is left: {rec.quality["recovery"]}'
        )
    raise RecordError(msg)


def recovery_lines(summary: dict[str, Any]) -> list[str]:
    """One line per recovered bag of a summary: which bag, messages read, what was dropped.

    Parameters
    ----------
    summary : dict
        The result of :func:`analyse_bags`.

    Returns
    -------
    list of str
        Empty when no bag needed recovery.
    """
    lines = []
    for side, q in summary.get('data_quality', {}).items():
        if not q.get('recovered'):
            continue
        counts = ' and '.join(f'{n} {topic}' for topic, n in q.get('messages', {}).items())
        lines.append(
            f'{side} bag {q["bag"]} was recovered (its writer did not close it): read {counts} '
            f'messages, analysed {q["duration"]:.3g} s; {q.get("recovery", "")}'
        )
    return lines


def band_lines(summary: dict[str, Any]) -> list[str]:
    """Human-readable band table of a summary, beside the paper's experiment."""
    lines = [f'{"":10s} {"rms 1.6-10 Hz":>14s} {"rms 1.6-100 Hz":>15s} {"paper (Fig. 14)":>16s}']
    paper = {'passive': ('1.95', '0.58'), 'active': ('0.21', '0.07')}
    for side in ('passive', 'active'):
        if side in summary:
            s = summary[side]
            p10, p100 = paper[side]
            lines.append(
                f'{side:10s} {s["rms_1.6-10Hz"]:14.3f} {s["rms_1.6-100Hz"]:15.4f} '
                f'{p10 + " / " + p100:>16s}'
            )
    if 'improvement' in summary:
        imp = summary['improvement']
        lines.append(
            f'{"ratio":10s} {imp["rms_1.6-10Hz"]:13.1f}x {imp["rms_1.6-100Hz"]:14.1f}x '
            f'{"9.3x / 8.3x":>16s}'
        )
    return lines


def _parser() -> argparse.ArgumentParser:
    p = ArgumentParser(
        prog='pneutdc-transmissibility',
        description='Transmissibility, coherence and 1/3-octave analysis of rosbag2 bags: '
        'a passive and/or an active bag, one bag split by TDC, or many bags (a directory or a '
        'list) in parallel.',
    )
    p.add_argument(
        'bags',
        nargs='*',
        type=Path,
        metavar='BAG',
        help='one bag (side from its TDC state), or many bags / directories of bags',
    )
    p.add_argument('--passive', type=Path, help='bag recorded with TDC off')
    p.add_argument('--active', type=Path, help='bag recorded with TDC on')
    p.add_argument(
        '--out', type=directory_argument, help='output directory (default runs/analysis-<time>)'
    )
    p.add_argument('--base-topic', default=topics.BASE_ACCEL)
    p.add_argument('--payload-topic', default=topics.PAYLOAD_ACCEL)
    p.add_argument(
        '--base-field',
        default=DEFAULT_FIELD,
        help='field of the base messages: linear_acceleration.x|y|z, fluid_pressure, data, '
        'position[NAME|INDEX] (JointState), data[INDEX] (Float64MultiArray)',
    )
    p.add_argument('--payload-field', default=DEFAULT_FIELD, help='as --base-field')
    p.add_argument('--resolution', type=float, default=0.2, help='[Hz]')
    p.add_argument('--skip', type=float, default=0.0, help='leave out the first seconds [s]')
    p.add_argument('--start', help="analyse from: seconds from the record's start, or @STAMP (s)")
    p.add_argument('--end', help='analyse up to: seconds from the start, or @STAMP (s)')
    p.add_argument(
        '--split-by-tdc',
        action='store_true',
        help='cut one bag into its passive and active stretches (tdc/active) and analyse both',
    )
    p.add_argument(
        '--settle',
        type=float,
        default=DEFAULT_SETTLE,
        help='seconds left out after each TDC switch and its ramp (--split-by-tdc)',
    )
    p.add_argument('--format', choices=FORMATS, default='csv', help='curve file format')
    p.add_argument(
        '--overlay',
        action='append',
        choices=OVERLAYS,
        default=[],
        help='draw on the transmissibility plot (repeatable)',
    )
    p.add_argument(
        '--coherence-threshold',
        type=float,
        default=COHERENCE_THRESHOLD,
        help='shade bins whose measured coherence is below this',
    )
    p.add_argument('--config', type=Path, help='parameter YAML (default config/pneutdc.yaml)')
    p.add_argument('--no-plots', action='store_true')
    p.add_argument(
        '--allow-inactive',
        action='store_true',
        help='analyse an "active" record in which TDC was active less than 95 %% of the time '
        '(otherwise: the figures are written, and the exit status is 2)',
    )
    p.add_argument(
        '--strict',
        action='store_true',
        help='exit 2 when any figure is flagged (inactive, trips, low coherence, gaps, absurd '
        'values; summary.json "flags")',
    )
    p.add_argument(
        '--jobs', type=int, default=1, help='parallel processes for many bags (default 1)'
    )
    p.add_argument(
        '--bag-plots', action='store_true', help='many bags: also draw the plots of each bag'
    )
    p.add_argument('--list', type=Path, metavar='BAG', help='list the topics of a bag and exit')
    p.add_argument(
        '--table',
        action='store_true',
        help='four-mount table bags (--passive, --active): per-mount and modal 3 x 3 '
        'transmissibility, the warp; the geometry from --config (docs/table.md)',
    )
    return p


def _one_line_warnings(prog: str) -> None:
    """Show warnings as one ``prog: warning: ...`` line each on stderr (no source line)."""

    def show(message: Any, category: Any, *args: Any, **kwargs: Any) -> None:
        print(f'{prog}: warning: {" ".join(str(message).split())}', file=sys.stderr, flush=True)

    warnings.showwarning = show


def cli(argv: Sequence[str] | None = None) -> int:
    """``pneutdc-transmissibility``: analyse bags from the command line.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments (``sys.argv[1:]`` by default).

    Returns
    -------
    int
        0 on success; 2 for any error, printed as one line on stderr naming the bag and
        the problem (with many bags: 2 if any bag failed, after the others were analysed).
        A recovered bag, or one analysed whole although TDC was switched in it, is analysed
        and reported by one ``warning:`` line.
    """
    prog = 'pneutdc-transmissibility'
    args = _parser().parse_args(argv)
    with warnings.catch_warnings():
        _one_line_warnings(prog)
        return _cli(args, prog)


def analysis_options(args: argparse.Namespace) -> dict[str, Any]:
    """Keyword arguments of :func:`analyse_bags` from the command line."""
    for name in ('resolution', 'settle', 'skip', 'coherence_threshold'):
        value = getattr(args, name)
        if not math.isfinite(value) or value < 0 or (name == 'resolution' and value == 0):
            bound = '> 0' if name == 'resolution' else '>= 0'
            raise ConfigurationError(
                f'--{name.replace("_", "-")} must be a number {bound}, got {value}'
            )
    if not 0 <= args.coherence_threshold <= 1:
        raise ConfigurationError(
            f'--coherence-threshold must be in [0, 1], got {args.coherence_threshold}'
        )
    return dict(
        base_topic=args.base_topic,
        payload_topic=args.payload_topic,
        base_field=args.base_field,
        payload_field=args.payload_field,
        resolution=args.resolution,
        skip=args.skip,
        start=TimeBound.parse(args.start, 'start'),
        end=TimeBound.parse(args.end, 'end'),
        split_by_tdc=args.split_by_tdc,
        settle=args.settle,
        fmt=args.format,
        overlays=tuple(dict.fromkeys(args.overlay)),
        coherence_threshold=args.coherence_threshold,
        config=args.config,
    )


def _cli(args: argparse.Namespace, prog: str) -> int:
    try:
        if args.list:
            for t in bags.list_topics(args.list):
                print(f'{t.name:32s} {t.msgtype:36s} {t.count:9d}')
            return 0
        if args.jobs < 1:
            raise ConfigurationError(f'--jobs must be at least 1, got {args.jobs}')
        out = args.out or Path('runs') / f'analysis-{datetime.now():%Y%m%d-%H%M%S}'
        options = analysis_options(args)
        if args.table:
            return _table_cli(args, options, out, prog)
        if args.bags and (args.passive or args.active):
            raise ConfigurationError('give bags as arguments or with --passive/--active, not both')
        if args.bags:
            from pneutdc_analysis.batch import analyse_many, find_bags, is_bag

            found = find_bags(args.bags)
            named = [Path(b) for b in args.bags if is_bag(b)]
            if len(named) > len(set(named)):  # the same bag named twice: analysed once
                twice = sorted({str(b) for b in named if named.count(b) > 1})
                print(f'{prog}: note: named more than once, analysed once: {", ".join(twice)}',
                      file=sys.stderr)  # fmt: skip
            if len(found) > 1 or len(args.bags) > 1 or not is_bag(args.bags[0]):
                return analyse_many(
                    found, out, args.jobs, options, plots=args.bag_plots and not args.no_plots,
                    prog=prog,
                )  # fmt: skip
            summary = analyse_bags(None, None, out, bag=found[0], plots=not args.no_plots,
                                   **options)  # fmt: skip
        else:
            if args.split_by_tdc and args.passive and args.active:
                raise ConfigurationError('--split-by-tdc analyses one bag: give it alone')
            summary = analyse_bags(
                args.passive, args.active, out, plots=not args.no_plots, **options
            )
        for line in recovery_lines(summary):
            print(f'{prog}: warning: {line}', file=sys.stderr, flush=True)
        for line in summary.get('warnings', []):
            print(f'{prog}: warning: {line}', file=sys.stderr, flush=True)
        print('\n'.join(band_lines(summary)))
        print(f'wrote {out}: {", ".join(summary["files"])}')
        return _verdict(summary, args, prog)
    except (PneutdcError, ValueError, OSError) as exc:
        print(f'{prog}: error: {" ".join(str(exc).split())}', file=sys.stderr)
        return 2


#: Options ``--table`` does not read, with the value each has when not given.
_NOT_TABLE = {
    'bags': [],
    'base_topic': topics.BASE_ACCEL,
    'payload_topic': topics.PAYLOAD_ACCEL,
    'base_field': DEFAULT_FIELD,
    'payload_field': DEFAULT_FIELD,
    'split_by_tdc': False,
    'format': 'csv',
    'overlay': [],
    'jobs': 1,
    'bag_plots': False,
    'settle': DEFAULT_SETTLE,
    'coherence_threshold': COHERENCE_THRESHOLD,
}


def _table_cli(args: argparse.Namespace, options: dict[str, Any], out: Path, prog: str) -> int:
    """``--table``: a passive table bag and an active one (:mod:`pneutdc_analysis.table_bags`)."""
    from pneutdc_analysis.table_bags import analyse_table_bags
    from pneutdc_analysis.table_report import print_table_summary

    for name, default in _NOT_TABLE.items():
        given = getattr(args, name)
        if given != default:
            flag = 'a BAG argument' if name == 'bags' else '--' + name.replace('_', '-')
            raise ConfigurationError(
                f'--table reads every mount_xx/ topic with --passive and --active; {flag} '
                f'({given}) is not used by it'
            )
    if args.passive is None:
        raise ConfigurationError('--table needs --passive BAG (and --active BAG to compare)')
    summary = analyse_table_bags(
        args.passive,
        args.active,
        out,
        _config_values(args.config),
        resolution=options['resolution'],
        skip=options['skip'],
        start=options['start'],
        end=options['end'],
        plots=not args.no_plots,
    )
    for line in summary['warnings']:
        print(f'{prog}: warning: {line}', file=sys.stderr, flush=True)
    print_table_summary(summary)
    print(f'wrote {out}: {", ".join(summary["files"])}')
    return _verdict(summary, args, prog)


def _verdict(summary: dict[str, Any], args: argparse.Namespace, prog: str) -> int:
    """Exit status from the flags: an inactive "active" record, or any flag with --strict."""
    flags = summary.get('flags', [])
    inactive = [f for f in flags if f['kind'] == 'inactive']
    if inactive and not args.allow_inactive:
        print(
            f'{prog}: error: {inactive[0]["message"]} (--allow-inactive analyses it anyway)',
            file=sys.stderr,
        )
        return 2
    if args.strict and flags:
        kinds = ', '.join(sorted({f['kind'] for f in flags}))
        print(f'{prog}: error: --strict: the figures are flagged ({kinds})', file=sys.stderr)
        return 2
    return 0


def main(args: list[str] | None = None) -> int:
    """Console script ``transmissibility``: the analysis as a ROS 2 node.

    Declares :data:`TRANSMISSIBILITY_PARAMETERS`. With ``mode`` ``bags`` it analyses the bags
    once, logs the band table, publishes the figures on /diagnostics, and exits; with
    ``stream`` it is the live view of :mod:`pneutdc_analysis.live`.
    """
    from pneutdc_common.ros.diagnostics import Diagnostics
    from pneutdc_common.ros.parameters import declare
    from pneutdc_common.ros.spin import NodeShell, run

    class TransmissibilityNode(NodeShell):
        def __init__(self) -> None:
            super().__init__('transmissibility')
            v = declare(self, TRANSMISSIBILITY_PARAMETERS)
            if v['mode'] == 'stream':
                from pneutdc_analysis.live import LiveView

                self.live = LiveView(self, v)
                return
            out = v['out_dir'] or f'runs/analysis-{datetime.now():%Y%m%d-%H%M%S}'
            split = bool(v['split_by_tdc'])
            summary = analyse_bags(
                None if split else (v['passive_bag'] or None),
                v['active_bag'] or None if not split else None,
                out,
                bag=(v['passive_bag'] or v['active_bag'] or None) if split else None,
                base_topic=v['base_topic'],
                payload_topic=v['payload_topic'],
                base_field=v['base_field'],
                payload_field=v['payload_field'],
                resolution=v['resolution'],
                skip=v['skip'],
                start=v['start'] or None,
                end=v['end'] or None,
                split_by_tdc=split,
                settle=v['settle'],
                fmt=v['format'],
                coherence_threshold=v['coherence_threshold'],
            )
            for line in recovery_lines(summary) + summary['warnings']:
                self.get_logger().warning(line)
            for line in band_lines(summary):
                self.get_logger().info(line)
            values = {
                f'{side} {k}': summary[side][k]
                for side in ('passive', 'active')
                if side in summary
                for k in ('rms_1.6-10Hz', 'rms_1.6-100Hz')
            }
            level = Diagnostics.WARN if summary['warnings'] else Diagnostics.OK
            Diagnostics(self).publish([(level, 'transmissibility', str(out), values)])
            self.get_logger().info(f'wrote {out}')
            self.done = True

    return run([TransmissibilityNode], args)


if __name__ == '__main__':  # pragma: no cover
    sys.exit(cli())
