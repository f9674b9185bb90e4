"""Fast reading of rosbag2 bags: :func:`read_series` and :func:`list_topics`.

:func:`read_series` reads one number per message for a few fixed message layouts, decoding
the CDR bytes with vectorised numpy code (:mod:`.cdr`); bags whose writer died are read
directly, up to their last intact record, with a :class:`BagRecoveredWarning`.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from dataclasses import dataclass
import os
from pathlib import Path
from typing import Any, Literal
import warnings

import numpy as np

from pneutdc_analysis.bags import cdr as bag_cdr
from pneutdc_analysis.bags import storage_mcap as bag_mcap
from pneutdc_analysis.bags import storage_sqlite3 as bag_sqlite
from pneutdc_analysis.bags.metadata import (
    BagFiles,
    footer_ok,
    hash_from_schema,
    mcap_status,
    metadata_topics,
    qos_specs,
    resolve,
)
from pneutdc_analysis.bags.writer import QosSpec, jazzy_typestore
from pneutdc_common.errors import ConfigurationError, ParameterError, RecordError

__all__ = ['BagRecoveredWarning', 'Series', 'TopicInfo', 'list_topics', 'read_series']


class BagRecoveredWarning(UserWarning):
    """A bag was read although its writer did not close it, or after it was repaired."""


@dataclass(frozen=True)
class TopicInfo:
    """A topic of a bag, as listed by :func:`list_topics`.

    Attributes
    ----------
    name, msgtype : str
        Topic name and message type.
    count : int
        Number of messages (intact messages for a bag whose writer died).
    qos : tuple of QosSpec
        Offered QoS profiles recorded for the topic (may be empty).
    type_hash : str
        RIHS01 type hash ('' if the bag has none).
    """

    name: str
    msgtype: str
    count: int
    qos: tuple[QosSpec, ...] = ()
    type_hash: str = ''

    def describe(self) -> str:
        """One-line description used in error messages."""
        return f'{self.name} ({self.msgtype}, {self.count} msgs)'


@dataclass(frozen=True, eq=False)
class Series:
    """One number per message of a topic.

    Attributes
    ----------
    topic, msgtype : str
        Topic and its message type.
    values : numpy.ndarray
        float64 values, in receive-time order.
    receive_ns : numpy.ndarray
        Bag log (receive) times, int64 ns since the epoch.
    stamp_ns : numpy.ndarray or None
        Header stamps (int64 ns), None for messages without header (Float64).
    selector : str
        Field selector the values were read with.
    recovered : bool
        True if the bag was read although its writer did not close it, or had been repaired.
    undecodable : int
        Messages that could not be decoded as the topic's type and were left out (e.g.
        bytes someone published on a live graph's topic); a warning says so.
    fallback_count : int
        Messages decoded by rosbags' deserialiser instead of the fast path.
    """

    topic: str
    msgtype: str
    values: np.ndarray
    receive_ns: np.ndarray
    stamp_ns: np.ndarray | None = None
    selector: str = ''
    recovered: bool = False
    fallback_count: int = 0
    undecodable: int = 0

    def __post_init__(self) -> None:
        n = np.shape(self.values)
        others = [('receive_ns', self.receive_ns), ('stamp_ns', self.stamp_ns)]
        if len(n) != 1 or any(a is not None and np.shape(a) != n for _, a in others):
            shapes = ', '.join(f'{k} {np.shape(a)}' for k, a in others if a is not None)
            msg = f'Series {self.topic}: values {n} and {shapes} must be 1-D of equal length'
            raise RecordError(msg)

    def __len__(self) -> int:
        return int(self.values.size)

    @property
    def stamps_valid(self) -> bool:
        """Whether header stamps exist and are not all zero."""
        return self.stamp_ns is not None and bool(np.any(self.stamp_ns != 0))

    def times(self, prefer: Literal['stamp', 'receive'] = 'stamp') -> np.ndarray:
        """Times in seconds since the epoch.

        Parameters
        ----------
        prefer : {'stamp', 'receive'}
            ``'stamp'`` uses header stamps, falling back to receive times when the messages
            have no header or every stamp is zero (publishers that leave stamps unset);
            ``'receive'`` always uses receive times.

        Returns
        -------
        numpy.ndarray
            float64 seconds.
        """
        return self.times_ns(prefer).astype(np.float64) * 1e-9

    def times_ns(self, prefer: Literal['stamp', 'receive'] = 'stamp') -> np.ndarray:
        """Like :meth:`times`, as int64 ns since the epoch (no rounding)."""
        if prefer not in ('stamp', 'receive'):
            msg = f"prefer must be 'stamp' or 'receive', got {prefer!r}"
            raise ParameterError(msg)
        ns = self.stamp_ns if prefer == 'stamp' and self.stamps_valid else self.receive_ns
        assert ns is not None
        return ns

    def time_source(self, prefer: Literal['stamp', 'receive'] = 'stamp') -> str:
        """``'stamp'`` or ``'receive'``: which times :meth:`times` returns."""
        return 'stamp' if prefer == 'stamp' and self.stamps_valid else 'receive'


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


class _Collector:
    """Accumulates decoded values per requested topic, batching chunk data."""

    BATCH_BYTES = 32 << 20

    def __init__(self, bag: BagFiles, sels: Mapping[str, bag_cdr.FieldSelector], ts: Any) -> None:
        self.bag = bag
        self.sels = dict(sels)
        self.topics = list(sels)
        self.ts = ts
        self.parts: dict[str, list[tuple[np.ndarray | None, np.ndarray, np.ndarray]]] = {
            t: [] for t in self.topics
        }
        self.fallback = dict.fromkeys(self.topics, 0)
        self.undecodable = dict.fromkeys(self.topics, 0)
        self.catalogue: dict[str, dict[str, Any]] = {}
        self._batch: list[tuple[bytes | memoryview, np.ndarray, np.ndarray, np.ndarray]] = []
        self._batch_topics: list[np.ndarray] = []
        self._batch_bytes = 0
        self._file = Path()

    def wants(self, topic: str, msgtype: str) -> int:
        """Index of a topic to decode, or -1 (not requested or of the wrong type)."""
        sel = self.sels.get(topic)
        if sel is None or sel.msgtype != msgtype:
            return -1
        return self.topics.index(topic)

    def note_topic(self, topic: str, msgtype: str, count: int, **extra: Any) -> None:
        entry = self.catalogue.setdefault(
            topic, {'msgtype': msgtype, 'count': 0, 'qos': [], 'hash': ''}
        )
        if entry['msgtype'] != msgtype:
            entry['msgtype'] = f'{entry["msgtype"]}|{msgtype}'
        entry['count'] += count
        if extra.get('hash') and not entry['hash']:
            entry['hash'] = extra['hash']

    def add(
        self,
        file: Path,
        payload: bytes | memoryview,
        topic_idx: np.ndarray,
        starts: np.ndarray,
        lengths: np.ndarray,
        receive: np.ndarray,
    ) -> None:
        """Queue messages (starts/lengths index ``payload``) for decoding."""
        if file != self._file:
            self.process()
            self._file = file
        self._batch.append((payload, starts, lengths, receive))
        self._batch_topics.append(topic_idx)
        self._batch_bytes += len(payload)
        if self._batch_bytes >= self.BATCH_BYTES:
            self.process()

    def process(self) -> None:
        """Decode the queued batch."""
        if not self._batch:
            return
        base = 0
        starts, lengths, receive = [], [], []
        for payload, s, ln, rc in self._batch:
            starts.append(s + base)
            lengths.append(ln)
            receive.append(rc)
            base += len(payload)
        buf = np.frombuffer(
            b''.join([p for p, *_ in self._batch] + [bag_sqlite.PAD]), dtype=np.uint8
        )
        self.decode(
            self._file,
            buf,
            np.concatenate(self._batch_topics),
            np.concatenate(starts),
            np.concatenate(lengths),
            np.concatenate(receive),
        )
        self._batch.clear()
        self._batch_topics.clear()
        self._batch_bytes = 0

    def decode(
        self,
        file: Path,
        buf: np.ndarray,
        topic_idx: np.ndarray,
        starts: np.ndarray,
        lengths: np.ndarray,
        receive: np.ndarray,
    ) -> None:
        for k, topic in enumerate(self.topics):
            sel = topic_idx == k
            if not sel.any():
                continue
            rc = receive[sel]

            def describe(
                i: int, rc: np.ndarray = rc, topic: str = topic, file: Path = file
            ) -> str:
                return (
                    f'bag {self.bag.path}: file {file.name}: topic {topic}: message with log '
                    f'time {int(rc[i])} ns'
                )

            got = bag_cdr.decode(
                buf,
                starts[sel],
                lengths[sel],
                self.sels[topic],
                self.ts.deserialize_cdr,
                describe,
                skip_undecodable=True,
            )
            if got.keep is not None:
                rc = rc[got.keep]
            self.parts[topic].append((got.stamp_ns, got.values, rc))
            self.fallback[topic] += got.fallback
            self.undecodable[topic] += got.undecodable

    def series(self, topic: str, recovered: bool) -> Series:
        parts = self.parts[topic]
        sel = self.sels[topic]
        values = np.concatenate([p[1] for p in parts]) if parts else np.zeros(0)
        receive = np.concatenate([p[2] for p in parts]) if parts else np.zeros(0, np.int64)
        stamp = None
        if sel.has_header:
            stamp = np.concatenate([p[0] for p in parts]) if parts else np.zeros(0, np.int64)
        if receive.size > 1 and np.any(np.diff(receive) < 0):
            order = np.argsort(receive, kind='stable')
            values, receive = values[order], receive[order]
            stamp = None if stamp is None else stamp[order]
        return Series(
            topic,
            sel.msgtype,
            _frozen(np.ascontiguousarray(values, dtype=np.float64)),
            _frozen(np.ascontiguousarray(receive, dtype=np.int64)),
            None if stamp is None else _frozen(np.ascontiguousarray(stamp, dtype=np.int64)),
            sel.text,
            recovered,
            self.fallback[topic],
            self.undecodable[topic],
        )


def _read_mcap(bag: BagFiles, col: _Collector, strict: bool = True) -> list[str]:
    notes = []
    for file in bag.files:
        lut = np.full(65536, -1, dtype=np.int64)
        known = [0]

        def on_chunk(
            m: bag_mcap.ChunkMessages,
            scan: bag_mcap.McapScan,
            lut: np.ndarray = lut,
            known: list[int] = known,
            file: Path = file,
        ) -> None:
            if len(scan.channels) != known[0]:
                known[0] = len(scan.channels)
                for ch in scan.channels.values():
                    lut[ch.id] = col.wants(ch.topic, scan.schema_name(ch))
            idx = lut[m.channel_ids]
            keep = idx >= 0
            if keep.any():
                col.add(
                    file,
                    m.payload,
                    idx[keep],
                    m.offsets[keep] + 31,
                    m.lengths[keep],
                    m.log_times[keep],
                )

        scan = bag_mcap.scan_mcap(file, on_chunk)
        col.process()
        meta = metadata_topics(bag)
        for ch in scan.channels.values():
            digest = ch.metadata.get('topic_type_hash') or meta.get(ch.topic, {}).get(
                'type_description_hash', ''
            )
            col.note_topic(ch.topic, scan.schema_name(ch), ch.count, hash=digest)
        if note := mcap_status(bag, scan, strict):
            notes.append(note)
    return notes


def _read_sqlite(bag: BagFiles, col: _Collector) -> list[str]:
    notes = []
    for file in bag.files:
        with bag_sqlite.open_db(file) as (conn, note):
            if note:
                notes.append(note)
            topics = bag_sqlite.db_topics(conn)
            counts = bag_sqlite.db_counts(conn)
            lut = np.full(max([t.id for t in topics], default=0) + 1, -1, dtype=np.int64)
            for t in topics:
                col.note_topic(
                    t.name, t.type, counts.get(t.id, (0, 0, 0))[0], hash=t.type_description_hash
                )
                lut[t.id] = col.wants(t.name, t.type)
            wanted = [t.id for t in topics if lut[t.id] >= 0]
            for b in bag_sqlite.iter_messages(conn, wanted):
                col.decode(file, b.buf, lut[b.topic_ids], b.starts, b.lengths, b.log_times)
    return notes


def _read_generic(bag: BagFiles, col: _Collector) -> list[str]:
    """Any bag rosbags can read (e.g. compressed), with the same vectorised decoding."""
    from rosbags.highlevel import AnyReader

    try:
        with AnyReader([bag.path], default_typestore=col.ts) as reader:
            conns = []
            for c in reader.connections:
                col.note_topic(c.topic, c.msgtype, c.msgcount, hash=c.digest)
                if col.wants(c.topic, c.msgtype) >= 0:
                    conns.append(c)
            datas: list[bytes] = []
            idx: list[int] = []
            times: list[int] = []
            for conn, t, raw in reader.messages(connections=conns):
                datas.append(bytes(raw))
                idx.append(col.wants(conn.topic, conn.msgtype))
                times.append(t)
    except RecordError:
        raise
    except Exception as err:
        msg = f'bag {bag.path}: rosbags cannot read it: {type(err).__name__}: {err}'
        raise RecordError(msg) from err
    if datas:
        lengths = np.fromiter(map(len, datas), dtype=np.int64, count=len(datas))
        col.decode(
            bag.files[0],
            np.frombuffer(b''.join(datas) + bag_sqlite.PAD, dtype=np.uint8),
            np.asarray(idx, dtype=np.int64),
            np.cumsum(lengths) - lengths,
            lengths,
            np.asarray(times, dtype=np.int64),
        )
    return []


def _read(
    path: str | os.PathLike[str],
    sels: Mapping[str, bag_cdr.FieldSelector],
    typestore: Any,
) -> tuple[BagFiles, _Collector, list[str]]:
    bag = resolve(path)
    col = _Collector(bag, sels, typestore if typestore is not None else jazzy_typestore())
    if bag.compression_mode in ('file', 'message'):
        notes = _read_generic(bag, col)
    elif bag.storage == 'mcap':
        notes = _read_mcap(bag, col)
    else:
        notes = _read_sqlite(bag, col)
    for name, meta in metadata_topics(bag).items():
        if name not in col.catalogue:  # rosbag2 lists topics that never got a message
            col.note_topic(name, str(meta.get('type', '')), 0)
    if bag.is_dir and bag.metadata is None:
        notes.insert(0, 'no metadata.yaml (its writer did not close the bag)')
    elif bag.metadata is not None and notes:
        meta = metadata_topics(bag)
        claimed = sum(m['message_count'] for m in meta.values())
        found = sum(v['count'] for v in col.catalogue.values())
        if claimed != found:
            notes.append(f'metadata.yaml lists {claimed} messages, {found} are intact')
    if bag.recovered_note:
        notes.append(f'it was repaired earlier: {bag.recovered_note}')
    return bag, col, notes


def read_series(
    path: str | os.PathLike[str],
    topics: Mapping[str, str],
    *,
    allow_missing: bool = False,
    optional: Collection[str] = (),
    typestore: Any = None,
) -> dict[str, Series]:
    """Read one number per message from topics of a bag.

    Parameters
    ----------
    path : str or os.PathLike
        Bag directory (with or without metadata.yaml), or a single ``.mcap``/``.db3`` file.
    topics : mapping of str to str
        Topic name -> field selector (:func:`~pneutdc_analysis.bags.cdr.parse_selector`):
        ``'imu.z'`` or ``'linear_acceleration.z'`` (also x, y; sensor_msgs/msg/Imu),
        ``'fluid_pressure'`` (sensor_msgs/msg/FluidPressure), ``'float64'`` or ``'data'``
        (std_msgs/msg/Float64), ``'joint:<name>'``, ``'position[<name>]'`` or
        ``'position[<index>]'`` (sensor_msgs/msg/JointState; NaN in messages without that
        element), ``'data[<index>]'`` (std_msgs/msg/Float64MultiArray), ``'bool'``
        (std_msgs/msg/Bool as 0/1), ``'diagnostic:<status>:<key>'``
        (diagnostic_msgs/msg/DiagnosticArray; NaN in messages without it).
    allow_missing : bool
        Leave missing or empty topics out of the result instead of raising.
    optional : collection of str
        Topics that may be missing or empty (left out of the result); the others must be
        there unless ``allow_missing``.
    typestore : rosbags Typestore, optional
        For the slow-path deserialiser; ROS 2 Jazzy by default.

    Returns
    -------
    dict of str to Series
        One :class:`Series` per topic found, in receive-time order.

    Raises
    ------
    RecordError
        For an unreadable or corrupt file, a missing topic (the message lists the topics
        present with types and counts), a topic of another type than the selector needs, an
        empty topic, a joint that no message names, or a message that cannot be decoded.
    ConfigurationError
        For an unknown selector.

    Warns
    -----
    BagRecoveredWarning
        When the bag's writer did not close it (the intact part is read; what was dropped
        is said) or the bag had been repaired by :func:`recover`.

    Notes
    -----
    MCAP files are walked record by record (CRC-32 of every chunk checked when present) and
    sqlite3 files are read in batches of 100 000 rows; the CDR bytes are decoded with numpy
    for all messages at once (see :mod:`pneutdc_analysis.bags.cdr`), which reads about ten
    times faster than deserialising message objects.
    """
    if not isinstance(topics, Mapping) or not topics:
        msg = f'bag {path}: topics must be a non-empty mapping topic -> selector, got {topics!r}'
        raise ConfigurationError(msg)
    sels = {str(t): bag_cdr.parse_selector(s) for t, s in topics.items()}
    bag, col, notes = _read(path, sels, typestore)
    present = sorted(col.catalogue.items())
    listing = ', '.join(f'{n} ({v["msgtype"]}, {v["count"]} msgs)' for n, v in present)
    listing = listing or 'none'
    missing = [t for t in sels if t not in col.catalogue and t not in optional]
    problems = []
    if missing and not allow_missing:
        problems.append(
            f'topic{"s" if len(missing) > 1 else ""} {", ".join(missing)} not found; '
            f'topics present: {listing}'
        )
    for topic, sel in sels.items():
        entry = col.catalogue.get(topic)
        if entry is None:
            continue
        if entry['count'] == 0:
            if not allow_missing and topic not in optional:
                problems.append(f'topic {topic} ({entry["msgtype"]}) has no messages')
        elif entry['msgtype'] != sel.msgtype and topic in optional:
            continue
        elif entry['msgtype'] != sel.msgtype:
            problems.append(
                f'topic {topic} has type {entry["msgtype"]}, but selector {sel.text!r} needs '
                f'{sel.msgtype}'
            )
    if problems:
        msg = f'bag {bag.path}: ' + '; '.join(problems)
        raise RecordError(msg)
    recovered = bool(notes)
    out: dict[str, Series] = {}
    for topic, sel in sels.items():
        entry = col.catalogue.get(topic)
        if entry is None or entry['count'] == 0 or entry['msgtype'] != sel.msgtype:
            continue
        series = col.series(topic, recovered)
        if sel.by_element and series.values.size and np.isnan(series.values).all():
            what = 'a position for joint' if sel.joint else 'an element'
            which = repr(sel.joint) if sel.joint else str(sel.index)
            msg = f'bag {bag.path}: topic {topic}: no message has {what} {which}'
            raise RecordError(msg)
        out[topic] = series
        if series.undecodable:
            warnings.warn(
                f'bag {bag.path}: topic {topic}: {series.undecodable} message(s) that are not '
                f'{sel.msgtype} were left out',
                RuntimeWarning,
                stacklevel=2,
            )
        expected = (
            jazzy_typestore().hash_rihs01(sel.msgtype)
            if sel.msgtype in jazzy_typestore().fielddefs
            else ''
        )
        if entry['hash'] and expected and entry['hash'] != expected:
            warnings.warn(
                f'bag {bag.path}: topic {topic}: type hash {entry["hash"]} differs from ROS 2 '
                f"Jazzy's {sel.msgtype} ({expected}); its layout was assumed identical",
                RuntimeWarning,
                stacklevel=2,
            )
    if notes:
        warnings.warn(
            f'bag {bag.path} was recovered: ' + '; '.join(notes), BagRecoveredWarning, stacklevel=2
        )
    return out


def list_topics(path: str | os.PathLike[str]) -> list[TopicInfo]:
    """List the topics of a bag.

    Parameters
    ----------
    path : str or os.PathLike
        Bag directory or single ``.mcap``/``.db3`` file.

    Returns
    -------
    list of TopicInfo
        Sorted by name. For a bag whose writer died, counts are those of intact messages
        (a :class:`BagRecoveredWarning` says so).

    Raises
    ------
    RecordError
        If the bag cannot be read.
    """
    bag = resolve(path)
    meta = metadata_topics(bag)
    complete = bag.metadata is not None
    if complete and bag.storage == 'mcap' and bag.compression_mode != 'file':
        complete = all(footer_ok(f) for f in bag.files)
    if complete:
        return sorted(
            (
                TopicInfo(
                    name,
                    str(m.get('type', '')),
                    int(m['message_count']),
                    qos_specs(m.get('offered_qos_profiles')),
                    str(m.get('type_description_hash', '') or ''),
                )
                for name, m in meta.items()
            ),
            key=lambda t: t.name,
        )
    infos, notes = _scan_topics(bag)
    if notes or (bag.is_dir and bag.metadata is None):
        # a single .mcap/.db3 file has no metadata.yaml of its own: it is complete when its
        # MCAP footer is there (or the sqlite3 file has no hot journal)
        warnings.warn(
            f'bag {bag.path} was not closed by its writer; listed its intact messages'
            + (f' ({"; ".join(notes)})' if notes else ''),
            BagRecoveredWarning,
            stacklevel=2,
        )
    return infos


def _scan_topics(bag: BagFiles) -> tuple[list[TopicInfo], list[str]]:
    meta = metadata_topics(bag)
    found: dict[str, TopicInfo] = {}
    notes: list[str] = []

    def add(name: str, msgtype: str, count: int, qos: Any, digest: str) -> None:
        old = found.get(name)
        if old is None:
            found[name] = TopicInfo(name, msgtype, count, qos_specs(qos), digest)
        else:
            found[name] = TopicInfo(name, old.msgtype, old.count + count, old.qos, old.type_hash)

    for file in bag.files:
        if bag.storage == 'mcap':
            scan = bag_mcap.scan_mcap(file)
            if note := mcap_status(bag, scan, strict=False):
                notes.append(note)
            for ch in scan.channels.values():
                digest = ch.metadata.get('topic_type_hash') or str(
                    meta.get(ch.topic, {}).get('type_description_hash', '')
                )
                if not digest and ch.schema_id in scan.schemas:
                    digest = hash_from_schema(scan.schemas[ch.schema_id])
                add(
                    ch.topic,
                    scan.schema_name(ch),
                    ch.count,
                    ch.metadata.get('offered_qos_profiles'),
                    digest,
                )
        else:
            with bag_sqlite.open_db(file) as (conn, note):
                if note:
                    notes.append(note)
                counts = bag_sqlite.db_counts(conn)
                for t in bag_sqlite.db_topics(conn):
                    add(
                        t.name,
                        t.type,
                        counts.get(t.id, (0, 0, 0))[0],
                        t.offered_qos_profiles,
                        t.type_description_hash,
                    )
    return sorted(found.values(), key=lambda t: t.name), notes
