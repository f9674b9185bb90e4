"""Whether the figures of an analysis can be trusted, and what the run itself said.

ROS-free but for reading ``/diagnostics`` from a bag (rosbags). An analysis that prints a
number prints it with what it knows against it:

* **inactive**: an "active" record in which TDC was active (on or ramping) for less than
  :data:`MIN_ACTIVE_SHARE` of the analysed time (from ``tdc/pressure_demand``'s blend or
  ``tdc/active``): the table was passive much of the time, so the "active" figure is not
  TDC's. The command-line analysis fails (exit 2) unless ``--allow-inactive``;
* **trips**: the faults the loop nodes reported during the record (``fault`` on their
  ``/diagnostics``), with their causes and times;
* **low_coherence**: the coherence between floor and table falls below
  :data:`MIN_COHERENCE` somewhere in 1.6-10 Hz: |T| there is noise, not transmission;
* **gaps**: samples missing, duplicated or running backwards in the base or payload record;
* **two_sources**: samples sharing a stamp with a different value (two publishers on one
  topic: a second graph in the domain, a foreign node); the figures mix the two;
* **few_averages**: fewer than :data:`MIN_AVERAGES` averaged segments in a spectral
  estimate (a record short for the resolution): its coherence says nothing;
* **not_analysed**: one side of a ``--split-by-tdc`` record has no stretch long enough;
* **absurd**: non-finite samples or accelerations beyond :data:`ABSURD_ACCEL` (a sensor
  that clipped, a forged message), or a band figure that is not finite.

Each becomes a flag in ``summary['flags']`` and a ``warning:`` line; ``--strict`` turns
every flag into exit status 2.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
import math
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    'ABSURD_ACCEL',
    'HOLES',
    'MIN_ACTIVE_SHARE',
    'MIN_AVERAGES',
    'MIN_COHERENCE',
    'Flag',
    'Trip',
    'record_flags',
    'summary_flags',
    'trip_flags',
    'trip_records',
    'trips_in_bag',
]

#: Least share of an "active" record with TDC active.
MIN_ACTIVE_SHARE = 0.95
#: Least coherence over 1.6-10 Hz for |T| to mean transmission.
MIN_COHERENCE = 0.5
#: Averaged segments of the spectral estimates at least. Noise alone gives a coherence of
#: about 1/N over N averages (exactly 1 with one), so with fewer than 4 the coherence check
#: (:data:`MIN_COHERENCE`) cannot tell noise from transmission.
MIN_AVERAGES = 4
#: Largest plausible |acceleration| of a floor or a table top [m/s^2] (100 g).
ABSURD_ACCEL = 1000.0
#: What a stream's accounting counts as holes in the record (``data_quality.<side>.<stream>``).
HOLES = ('gaps', 'missing', 'duplicates', 'backwards')


@dataclass(frozen=True)
class Flag:
    """Something that makes a figure doubtful: its kind, the side, and a one-line message."""

    kind: str
    side: str
    message: str


@dataclass(frozen=True)
class Trip:
    """A fault a loop node reported: when [s from the first status], which node, why."""

    time: float
    node: str
    cause: str


def trips_in_bag(path: str | Path) -> list[Trip] | None:
    """The faults on the bag's ``/diagnostics``: each new ``fault`` of a node, once.

    An empty list for a bag without ``/diagnostics``; None when the bag cannot be read
    whole (no metadata: a bag being recovered): the trips are not known.
    """
    from rosbags.highlevel import AnyReaderError

    try:
        return _trips(Path(path))
    except (AnyReaderError, OSError, ValueError):  # a bag without metadata (being recovered)
        return None


def trip_records(path: str | Path) -> list[dict[str, Any]] | None:
    """:func:`trips_in_bag` as JSON-ready dicts (``time``, ``node``, ``cause``), None alike."""
    trips = trips_in_bag(path)
    return None if trips is None else [asdict(t) for t in trips]


def _trips(path: Path) -> list[Trip]:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out: list[Trip] = []
    last: dict[str, str] = {}
    t0: int | None = None
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = [
            c
            for c in reader.connections
            if c.topic == '/diagnostics' and c.msgtype == 'diagnostic_msgs/msg/DiagnosticArray'
        ]
        if not conns:  # (rosbags reads every connection when given none)
            return out
        for conn, t, raw in reader.messages(connections=conns):
            t0 = t if t0 is None else t0
            msg: Any = reader.deserialize(raw, conn.msgtype)
            for st in msg.status:
                values = {kv.key: kv.value for kv in st.values}
                if 'fault' not in values:
                    continue
                node = st.name.split(':')[0]
                fault = values['fault']
                fault = '' if fault in ('None', '') else fault
                if fault and fault != last.get(node, ''):
                    out.append(Trip((t - t0) / 1e9, node, fault))
                last[node] = fault
    return out


def record_flags(side: str, base: np.ndarray, payload: np.ndarray) -> list[Flag]:
    """Non-finite or absurd samples in a record's base and payload acceleration."""
    flags = []
    for name, x in (('base', base), ('payload', payload)):
        x = np.asarray(x, dtype=float)
        bad = int(np.count_nonzero(~np.isfinite(x) | (np.abs(x) > ABSURD_ACCEL)))
        if bad:
            flags.append(
                Flag(
                    'absurd',
                    side,
                    f'{side}: {bad} {name} sample(s) non-finite or beyond {ABSURD_ACCEL:g} '
                    'm/s^2: the figures include them',
                )
            )
    return flags


def summary_flags(summary: Mapping[str, Any]) -> list[Flag]:
    """Every flag of an analysis summary (``data_quality``, band figures, coherence)."""
    flags: list[Flag] = []
    quality = summary.get('data_quality', {})
    for side in ('passive', 'active'):
        q = quality.get(side, {})
        skipped = summary.get('not_analysed', {}).get(side)
        if skipped:
            flags.append(Flag('not_analysed', side, str(skipped)))
        figures = summary.get(side)
        if not isinstance(figures, Mapping):
            continue
        tdc = q.get('tdc') or {}
        share = tdc.get('on_fraction')
        if side == 'active' and share is not None and share < MIN_ACTIVE_SHARE:
            flags.append(
                Flag(
                    'inactive',
                    side,
                    f'active record with TDC active for {share:.1%} of the analysed time '
                    f'(< {MIN_ACTIVE_SHARE:.0%}, from {tdc.get("source")}): the figure is '
                    "not the active table's",
                )
            )
        flags += trip_flags(side, q.get('trips'))
        averages = figures.get('averages')
        if isinstance(averages, int) and averages < MIN_AVERAGES:
            flags.append(
                Flag(
                    'few_averages',
                    side,
                    f'{side}: {averages} average(s) of the spectra (< {MIN_AVERAGES}): noise '
                    f'alone would give a coherence of about 1/{averages}, so the coherence '
                    'says nothing; a longer record or a coarser --resolution',
                )
            )
        coherence = figures.get('min_coherence_1.6-10Hz')
        if coherence is not None and coherence < MIN_COHERENCE:
            flags.append(
                Flag(
                    'low_coherence',
                    side,
                    f'{side}: coherence down to {coherence:.3g} in 1.6-10 Hz (< '
                    f'{MIN_COHERENCE:g}): |T| there is noise, not transmission',
                )
            )
        for stream in ('base', 'payload'):
            counts = q.get(stream) or {}
            holes = {k: int(counts.get(k) or 0) for k in HOLES}
            if any(holes.values()):
                what = ', '.join(f'{v} {k}' for k, v in holes.items() if v)
                flags.append(Flag('gaps', side, f'{side}: the {stream} record has {what}'))
            conflicting = int(counts.get('conflicting') or 0)
            if conflicting:
                flags.append(
                    Flag(
                        'two_sources',
                        side,
                        f'{side}: {conflicting} {stream} sample(s) share a stamp with a '
                        'different value: two publishers on one topic (a second graph or a '
                        'foreign node in the domain?); the figures mix them',
                    )
                )
        for key, value in figures.items():
            if key.startswith('rms_') and isinstance(value, float) and not math.isfinite(value):
                flags.append(Flag('absurd', side, f'{side}: {key} is {value}'))
    return flags


def trip_flags(side: str, trips: list[Mapping[str, Any]] | None) -> list[Flag]:
    """One ``trips`` flag per trip of a record (the dicts of :class:`Trip`)."""
    return [
        Flag('trips', side, f'{side}: {t["node"]} tripped at {t["time"]:.2f} s: {t["cause"]}')
        for t in trips or []
    ]


def as_dicts(flags: list[Flag]) -> list[dict[str, str]]:
    """JSON-ready flags."""
    return [asdict(f) for f in flags]
