"""rosbag2 bags of pneutdc runs: crash-tolerant writing, repair, fast reading and alignment.

ROS-free (rosbags and numpy only): the recorder node hands :class:`BagWriter` the raw CDR
bytes it receives from ``create_subscription(..., raw=True)``; the analysis reads the bags
back with :func:`read_series` and pairs sensor streams with :func:`align`.

Writing
    :class:`BagWriter` (from :mod:`pneutdc_analysis.bag_writer`, re-exported here) wraps
    rosbags' ``Writer`` with storage back ends that reach the disk every ``flush_period``;
    after a SIGKILL everything up to the last flush is readable, and ``close()`` produces a
    complete bag that rosbags' ``AnyReader`` opens.
Repair
    :func:`recover` makes a bag whose writer died readable by any rosbag2 reader: it cuts an
    MCAP file after its last intact record, appends a summary and footer, rolls back an
    sqlite3 hot journal, and rebuilds ``metadata.yaml`` from what is on disk.
Reading
    :func:`read_series` reads one number per message for a few fixed message layouts,
    decoding the CDR bytes with vectorised numpy code (:mod:`pneutdc_analysis.bag_cdr`);
    bags whose writer died are read directly, up to their last intact record, with a
    :class:`BagRecoveredWarning`. :func:`list_topics` lists what a bag holds.
Alignment
    :func:`align` pairs two series sample by sample and counts what did not pair.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from io import StringIO
import math
import os
from pathlib import Path, PurePath
import re
import shutil
import time
from typing import Any, Literal
import warnings

import numpy as np
from rosbags.interfaces import Qos
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from ruamel.yaml import YAML
from ruamel.yaml.error import YAMLError

from pneutdc_analysis import bag_cdr, bag_mcap, bag_sqlite
from pneutdc_analysis.bag_writer import (
    STORAGES,
    BagWriter,
    QosSpec,
    TopicSpec,
    jazzy_typestore,
)
from pneutdc_plant.errors import ConfigurationError, ParameterError, RecordError

__all__ = [
    'Aligned',
    'BagRecoveredWarning',
    'BagWriter',
    'QosSpec',
    'RecoveryReport',
    'Series',
    'StreamQuality',
    'TopicInfo',
    'TopicSpec',
    'align',
    'list_topics',
    'read_series',
    'recover',
    'recover_with_report',
]

_RECOVERED_KEY = 'pneutdc_recovered'
_jazzy = jazzy_typestore


class BagRecoveredWarning(UserWarning):
    """A bag was read although its writer did not close it, or after it was repaired."""


# ---------------------------------------------------------------------------------------------
# Topics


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


# ---------------------------------------------------------------------------------------------
# Locating the files of a bag


@dataclass
class _Bag:
    """The files of a bag and its metadata.yaml (if any)."""

    path: Path
    storage: str
    files: list[Path]
    metadata: dict[str, Any] | None
    compression_mode: str = ''

    @property
    def is_dir(self) -> bool:
        return self.path.is_dir()

    @property
    def recovered_note(self) -> str:
        custom = (self.metadata or {}).get('custom_data') or {}
        return str(custom.get(_RECOVERED_KEY, '')) if isinstance(custom, dict) else ''


def _natural(p: Path) -> tuple[Any, ...]:
    return tuple(int(x) if x.isdigit() else x for x in re.split(r'(\d+)', p.name))


def _load_yaml(path: Path) -> Any:
    try:
        return YAML(typ='safe').load(path.read_text('utf-8'))
    except (OSError, UnicodeDecodeError) as err:
        msg = f'bag {path.parent}: cannot read {path.name}: {err}'
        raise RecordError(msg) from err
    except YAMLError as err:
        msg = f'bag {path.parent}: {path.name} is not valid YAML: {err}'
        raise RecordError(msg) from err


def _resolve(path: str | os.PathLike[str]) -> _Bag:
    p = Path(path)
    if not p.exists():
        msg = f'bag {p}: does not exist'
        raise RecordError(msg)
    if p.is_file():
        kinds = {'.mcap': 'mcap', '.db3': 'sqlite3'}
        if p.suffix not in kinds:
            msg = f'bag {p}: not a bag directory, .mcap or .db3 file'
            raise RecordError(msg)
        return _Bag(p, kinds[p.suffix], [p], None)
    meta_path = p / 'metadata.yaml'
    if meta_path.exists():
        doc = _load_yaml(meta_path)
        info = doc.get('rosbag2_bagfile_information') if isinstance(doc, dict) else None
        if not isinstance(info, dict):
            msg = f'bag {p}: metadata.yaml has no rosbag2_bagfile_information section'
            raise RecordError(msg)
        storage = info.get('storage_identifier')
        if storage not in STORAGES:
            msg = f'bag {p}: metadata.yaml names storage {storage!r}; supported: mcap, sqlite3'
            raise RecordError(msg)
        names = info.get('relative_file_paths') or []
        files = [p / PurePath(str(x)).name for x in names]
        if missing := [f.name for f in files if not f.exists()]:
            msg = f'bag {p}: files listed in metadata.yaml are missing: {", ".join(missing)}'
            raise RecordError(msg)
        if not files:
            msg = f'bag {p}: metadata.yaml lists no storage files'
            raise RecordError(msg)
        mode = str(info.get('compression_mode') or '').lower()
        return _Bag(p, storage, files, info, '' if mode == 'none' else mode)
    mcaps = sorted(p.glob('*.mcap'), key=_natural)
    dbs = sorted(p.glob('*.db3'), key=_natural)
    if mcaps and dbs:
        msg = f'bag {p}: no metadata.yaml, and both .mcap and .db3 files; cannot tell the bag'
        raise RecordError(msg)
    if not (mcaps or dbs):
        present = ', '.join(sorted(x.name for x in p.iterdir())) or 'nothing'
        msg = f'bag {p}: no metadata.yaml and no .mcap or .db3 file (found: {present})'
        raise RecordError(msg)
    return _Bag(p, 'mcap' if mcaps else 'sqlite3', mcaps or dbs, None)


def _meta_topics(bag: _Bag) -> dict[str, dict[str, Any]]:
    """Topic name -> topic_metadata (+ message_count) from metadata.yaml."""
    out: dict[str, dict[str, Any]] = {}
    for item in (bag.metadata or {}).get('topics_with_message_count') or []:
        try:
            meta = dict(item['topic_metadata'])
            meta['message_count'] = int(item.get('message_count', 0))
            out[str(meta['name'])] = meta
        except (KeyError, TypeError, ValueError):
            continue
    return out


def _qos_specs(raw: Any) -> tuple[QosSpec, ...]:
    """QoS specs from an offered_qos_profiles entry (YAML string or list); () if unreadable."""
    try:
        return tuple(QosSpec.from_rosbags(q) for q in parse_qos(raw or []))
    except Exception:
        return ()


def _hash_from_schema(schema: bag_mcap.SchemaInfo) -> str:
    """RIHS01 hash computed from an embedded ros2msg definition ('' if impossible)."""
    if schema.encoding != 'ros2msg' or not schema.data:
        return ''
    try:
        store = get_typestore(Stores.EMPTY)
        store.register(get_types_from_msg(schema.data.decode('utf-8'), schema.name))
        return str(store.hash_rihs01(schema.name))
    except Exception:
        return ''


# ---------------------------------------------------------------------------------------------
# Reading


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

    def __init__(self, bag: _Bag, sels: Mapping[str, bag_cdr.FieldSelector], ts: Any) -> None:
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


def _mcap_status(bag: _Bag, scan: bag_mcap.McapScan, strict: bool) -> str:
    """'' for a complete file, a recovery note for a file whose writer died; raise if corrupt."""
    name = scan.path.name
    if scan.footer_ok and scan.data_end_found and not scan.problem:
        return ''
    intact = f'{scan.message_count} intact messages'
    if scan.footer_ok:
        text = (
            f'bag {bag.path}: file {name} is corrupt although its writer closed it: '
            f'{scan.problem}; {intact} precede it'
        )
        if strict:
            msg = f'{text}; recover(..., drop_corrupt=True) keeps only those'
            raise RecordError(msg)
        return text
    if scan.problem:
        return (
            f'file {name} has no MCAP summary/footer (its writer did not close it): read the '
            f'{intact}; dropped an incomplete tail of {scan.dropped_bytes} bytes ({scan.problem})'
        )
    return (
        f'file {name} has no MCAP summary/footer (its writer did not close it): read the '
        f'{intact}; nothing was cut off'
    )


def _read_mcap(bag: _Bag, col: _Collector, strict: bool = True) -> list[str]:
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
        meta = _meta_topics(bag)
        for ch in scan.channels.values():
            digest = ch.metadata.get('topic_type_hash') or meta.get(ch.topic, {}).get(
                'type_description_hash', ''
            )
            col.note_topic(ch.topic, scan.schema_name(ch), ch.count, hash=digest)
        if note := _mcap_status(bag, scan, strict):
            notes.append(note)
    return notes


def _read_sqlite(bag: _Bag, col: _Collector) -> list[str]:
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


def _read_generic(bag: _Bag, col: _Collector) -> list[str]:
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
) -> tuple[_Bag, _Collector, list[str]]:
    bag = _resolve(path)
    col = _Collector(bag, sels, typestore if typestore is not None else _jazzy())
    if bag.compression_mode in ('file', 'message'):
        notes = _read_generic(bag, col)
    elif bag.storage == 'mcap':
        notes = _read_mcap(bag, col)
    else:
        notes = _read_sqlite(bag, col)
    for name, meta in _meta_topics(bag).items():
        if name not in col.catalogue:  # rosbag2 lists topics that never got a message
            col.note_topic(name, str(meta.get('type', '')), 0)
    if bag.is_dir and bag.metadata is None:
        notes.insert(0, 'no metadata.yaml (its writer did not close the bag)')
    elif bag.metadata is not None and notes:
        meta = _meta_topics(bag)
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
    typestore: Any = None,
) -> dict[str, Series]:
    """Read one number per message from topics of a bag.

    Parameters
    ----------
    path : str or os.PathLike
        Bag directory (with or without metadata.yaml), or a single ``.mcap``/``.db3`` file.
    topics : mapping of str to str
        Topic name -> field selector: ``'imu.z'`` (also ``'imu.x'``, ``'imu.y'``;
        sensor_msgs/msg/Imu linear_acceleration), ``'fluid_pressure'``
        (sensor_msgs/msg/FluidPressure), ``'float64'`` (std_msgs/msg/Float64 data),
        ``'joint:<name>'`` (sensor_msgs/msg/JointState position of joint <name>; NaN in
        messages without that joint).
    allow_missing : bool
        Leave missing or empty topics out of the result instead of raising.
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
    for all messages at once (see :mod:`pneutdc_analysis.bag_cdr`), which reads about ten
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
    missing = [t for t in sels if t not in col.catalogue]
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
            if not allow_missing:
                problems.append(f'topic {topic} ({entry["msgtype"]}) has no messages')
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
        if entry is None or entry['count'] == 0:
            continue
        series = col.series(topic, recovered)
        if sel.joint and series.values.size and np.isnan(series.values).all():
            msg = (
                f'bag {bag.path}: topic {topic}: no message has a position for joint {sel.joint!r}'
            )
            raise RecordError(msg)
        out[topic] = series
        if series.undecodable:
            warnings.warn(
                f'bag {bag.path}: topic {topic}: {series.undecodable} message(s) that are not '
                f'{sel.msgtype} were left out',
                RuntimeWarning,
                stacklevel=2,
            )
        expected = _jazzy().hash_rihs01(sel.msgtype) if sel.msgtype in _jazzy().fielddefs else ''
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
    bag = _resolve(path)
    meta = _meta_topics(bag)
    complete = bag.metadata is not None
    if complete and bag.storage == 'mcap' and bag.compression_mode != 'file':
        complete = all(_footer_ok(f) for f in bag.files)
    if complete:
        return sorted(
            (
                TopicInfo(
                    name,
                    str(m.get('type', '')),
                    int(m['message_count']),
                    _qos_specs(m.get('offered_qos_profiles')),
                    str(m.get('type_description_hash', '') or ''),
                )
                for name, m in meta.items()
            ),
            key=lambda t: t.name,
        )
    infos = _scan_topics(bag)
    warnings.warn(
        f'bag {bag.path} was not closed by its writer; listed its intact messages',
        BagRecoveredWarning,
        stacklevel=2,
    )
    return infos


def _footer_ok(file: Path) -> bool:
    try:
        with file.open('rb') as f:
            f.seek(0, os.SEEK_END)
            if f.tell() < 8 + 37:
                return False
            f.seek(-37, os.SEEK_END)
            tail = f.read(37)
    except OSError:
        return False
    return tail[0] == bag_mcap.OP_FOOTER and tail[-8:] == bag_mcap.MAGIC


def _scan_topics(bag: _Bag) -> list[TopicInfo]:
    meta = _meta_topics(bag)
    found: dict[str, TopicInfo] = {}

    def add(name: str, msgtype: str, count: int, qos: Any, digest: str) -> None:
        old = found.get(name)
        if old is None:
            found[name] = TopicInfo(name, msgtype, count, _qos_specs(qos), digest)
        else:
            found[name] = TopicInfo(name, old.msgtype, old.count + count, old.qos, old.type_hash)

    for file in bag.files:
        if bag.storage == 'mcap':
            scan = bag_mcap.scan_mcap(file)
            _mcap_status(bag, scan, strict=False)
            for ch in scan.channels.values():
                digest = ch.metadata.get('topic_type_hash') or str(
                    meta.get(ch.topic, {}).get('type_description_hash', '')
                )
                if not digest and ch.schema_id in scan.schemas:
                    digest = _hash_from_schema(scan.schemas[ch.schema_id])
                add(
                    ch.topic,
                    scan.schema_name(ch),
                    ch.count,
                    ch.metadata.get('offered_qos_profiles'),
                    digest,
                )
        else:
            with bag_sqlite.open_db(file) as (conn, _):
                counts = bag_sqlite.db_counts(conn)
                for t in bag_sqlite.db_topics(conn):
                    add(
                        t.name,
                        t.type,
                        counts.get(t.id, (0, 0, 0))[0],
                        t.offered_qos_profiles,
                        t.type_description_hash,
                    )
    return sorted(found.values(), key=lambda t: t.name)


# ---------------------------------------------------------------------------------------------
# Recovery


@dataclass(frozen=True)
class RecoveryReport:
    """What :func:`recover_with_report` found and did.

    Attributes
    ----------
    path : pathlib.Path
        The bag (directory, or single file).
    storage : str
        ``'mcap'`` or ``'sqlite3'``.
    messages : int
        Messages readable after recovery.
    topics : dict of str to int
        Messages per topic.
    tail_dropped : bool
        Whether an incomplete tail (a cut record, an uncommitted transaction) was dropped.
    dropped_bytes : int
        Bytes cut off the MCAP files (0 for sqlite3).
    actions : tuple of str
        What was done, one sentence each (empty when the bag needed nothing).
    """

    path: Path
    storage: str
    messages: int
    topics: dict[str, int]
    tail_dropped: bool
    dropped_bytes: int
    actions: tuple[str, ...]

    @property
    def changed(self) -> bool:
        """Whether anything was written."""
        return bool(self.actions)

    def __str__(self) -> str:
        done = '; '.join(self.actions) if self.actions else 'nothing to do'
        tail = f', dropped an incomplete tail ({self.dropped_bytes} bytes)' * self.tail_dropped
        return f'bag {self.path}: {self.messages} messages recovered{tail}: {done}'


def recover(path: str | os.PathLike[str], *, drop_corrupt: bool = False) -> Path:
    """Make a bag whose writer died readable by any rosbag2 reader; return its path.

    Same as :func:`recover_with_report` but returns the bag path (a
    :class:`BagRecoveredWarning` tells what was done when anything was).

    Parameters
    ----------
    path : str or os.PathLike
        Bag directory or single ``.mcap``/``.db3`` file.
    drop_corrupt : bool
        Also cut a file that its writer closed but that is corrupt, at the corruption.

    Returns
    -------
    pathlib.Path
        The bag path, now readable by rosbags' ``AnyReader`` and ``ros2 bag``.
    """
    report = recover_with_report(path, drop_corrupt=drop_corrupt)
    if report.changed:
        warnings.warn(str(report), BagRecoveredWarning, stacklevel=2)
    return report.path


def recover_with_report(
    path: str | os.PathLike[str], *, drop_corrupt: bool = False
) -> RecoveryReport:
    """Repair a bag in place and report what was recovered.

    For MCAP files without summary/footer (the writer died) the file is cut after its last
    intact record (an incomplete chunk at the end is dropped; message indexes cut off after
    the last chunk are rebuilt) and a DataEnd record, a summary (schemas, channels, chunk
    indexes, statistics) and a footer are appended. For sqlite3 files a hot journal is rolled
    back (the last, uncommitted transaction is dropped, as sqlite itself does) and the
    database is checked. ``metadata.yaml`` is then rebuilt from the files when it was missing
    or the files changed: message counts, start and duration, topics with types, QoS profiles
    and type hashes (from the channel metadata, the old metadata.yaml, or computed from the
    embedded message definition). A previous metadata.yaml is kept as ``metadata.yaml.bak``.
    Never run it on a bag that is still being recorded: it cuts the files where their intact
    part ends.

    Parameters
    ----------
    path : str or os.PathLike
        Bag directory or single ``.mcap``/``.db3`` file (single files get no metadata.yaml).
    drop_corrupt : bool
        Also cut a file that its writer closed but that is corrupt (e.g. a chunk that fails
        its CRC), dropping everything from the corrupt record on.

    Returns
    -------
    RecoveryReport
        Messages recovered, whether a tail was dropped, what was done.

    Raises
    ------
    RecordError
        If a file is unusable (not MCAP/sqlite3, empty), or is corrupt although its writer
        closed it and ``drop_corrupt`` is False.
    """
    bag = _resolve(path)
    if bag.compression_mode == 'file':
        msg = f'bag {bag.path}: file-compressed bags are written at close only; nothing to repair'
        raise RecordError(msg)
    actions: list[str] = []
    tail = False
    dropped = 0
    changed_files = False
    meta = _meta_topics(bag)
    topics: dict[str, dict[str, Any]] = {}
    files_info: list[dict[str, Any]] = []
    start_all, end_all, total = 2**63 - 1, 0, 0

    def topic(name: str, msgtype: str, qos: Any, digest: str) -> dict[str, Any]:
        entry = topics.setdefault(
            name,
            {'type': msgtype, 'qos': qos, 'hash': digest, 'count': 0},
        )
        entry['hash'] = entry['hash'] or digest
        entry['qos'] = entry['qos'] or qos
        return entry

    for file in bag.files:
        if bag.storage == 'mcap':
            scan = bag_mcap.scan_mcap(file)
            status = _mcap_status(bag, scan, strict=not drop_corrupt)
            if status:
                info = bag_mcap.finish_mcap(file, scan)
                changed_files = True
                dropped += info.dropped_bytes
                # bytes after an intact DataEnd record are only an unfinished summary
                data_cut = info.dropped_bytes > 0 and not scan.data_end_found
                tail = tail or data_cut or info.rebuilt_indexes
                rebuilt = "rebuilt the last chunk's message indexes, " * info.rebuilt_indexes
                why = f': {scan.problem}' if scan.problem else ''
                if info.dropped_bytes and scan.data_end_found:
                    why = ' of an unfinished summary'
                unindexed = '' if info.chunk_indexes else ' (without chunk indexes)'
                actions.append(
                    f'{file.name}: cut at byte {info.cut_at} (dropped {info.dropped_bytes} '
                    f'bytes{why}), {rebuilt}wrote summary and footer{unindexed}'
                )
            f_start, f_end, f_count = scan.start_time, scan.end_time, scan.message_count
            for ch in scan.channels.values():
                msgtype = scan.schema_name(ch)
                digest = ch.metadata.get('topic_type_hash') or str(
                    meta.get(ch.topic, {}).get('type_description_hash', '')
                )
                if not digest and ch.schema_id in scan.schemas:
                    digest = _hash_from_schema(scan.schemas[ch.schema_id])
                qos = ch.metadata.get('offered_qos_profiles') or meta.get(ch.topic, {}).get(
                    'offered_qos_profiles'
                )
                topic(ch.topic, msgtype, qos, digest)['count'] += ch.count
        else:
            with bag_sqlite.open_db(file, allow_copy=False) as (conn, note):
                if note:
                    changed_files = tail = True
                    actions.append(note)
                check = conn.execute('PRAGMA quick_check').fetchone()
                if not check or check[0] != 'ok':
                    msg = f'bag {bag.path}: file {file.name}: sqlite3 integrity check: {check}'
                    raise RecordError(msg)
                counts = bag_sqlite.db_counts(conn)
                f_count = sum(c[0] for c in counts.values())
                f_start = min((c[1] for c in counts.values()), default=2**63 - 1)
                f_end = max((c[2] for c in counts.values()), default=0)
                for t in bag_sqlite.db_topics(conn):
                    digest = t.type_description_hash or str(
                        meta.get(t.name, {}).get('type_description_hash', '')
                    )
                    qos = t.offered_qos_profiles or meta.get(t.name, {}).get(
                        'offered_qos_profiles'
                    )
                    topic(t.name, t.type, qos, digest)['count'] += counts.get(t.id, (0,))[0]
        total += f_count
        start_all, end_all = min(start_all, f_start), max(end_all, f_end)
        files_info.append(
            {
                'path': file.name,
                'starting_time': {'nanoseconds_since_epoch': f_start if f_count else 0},
                'duration': {'nanoseconds': max(0, f_end - f_start) if f_count else 0},
                'message_count': f_count,
            }
        )

    for name, m in meta.items():  # topics listed by rosbag2 that never got a message
        if name not in topics:
            topic(
                name,
                str(m.get('type', '')),
                m.get('offered_qos_profiles'),
                str(m.get('type_description_hash', '') or ''),
            )
    counts_per_topic = {n: int(v['count']) for n, v in sorted(topics.items())}
    claimed = sum(m['message_count'] for m in meta.values()) if bag.metadata else None
    rewrite = bag.is_dir and (bag.metadata is None or changed_files or claimed != total)
    if rewrite:
        summary = '; '.join(actions) or 'rebuilt metadata.yaml'
        stamp = time.strftime('%Y-%m-%dT%H:%M:%S%z')
        custom = dict((bag.metadata or {}).get('custom_data') or {})
        custom[_RECOVERED_KEY] = f'{stamp}: {summary}'
        _write_metadata(bag, topics, files_info, total, start_all, end_all, custom)
        if bag.metadata is None:
            actions.append('wrote metadata.yaml (there was none)')
        else:
            actions.append(
                f'rewrote metadata.yaml (it listed {claimed} messages; old one kept as '
                'metadata.yaml.bak)'
            )
    return RecoveryReport(
        bag.path, bag.storage, total, counts_per_topic, tail, dropped, tuple(actions)
    )


def _write_metadata(
    bag: _Bag,
    topics: Mapping[str, Mapping[str, Any]],
    files: list[dict[str, Any]],
    total: int,
    start: int,
    end: int,
    custom: dict[str, str],
) -> None:
    """Write a version-9 metadata.yaml like rosbags' Writer (atomically)."""
    start = start if total else 0
    duration = max(0, end - start) if total else 0
    info = {
        'version': 9,
        'storage_identifier': bag.storage,
        'relative_file_paths': [f['path'] for f in files],
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': total,
        'topics_with_message_count': [
            {
                'topic_metadata': {
                    'name': name,
                    'type': t['type'],
                    'serialization_format': 'cdr',
                    'offered_qos_profiles': dump_qos_v9(_parse_qos_safe(t['qos'])),
                    'type_description_hash': t['hash'],
                },
                'message_count': int(t['count']),
            }
            for name, t in sorted(topics.items())
        ],
        'compression_format': str((bag.metadata or {}).get('compression_format') or ''),
        'compression_mode': str((bag.metadata or {}).get('compression_mode') or ''),
        'files': files,
        'custom_data': {str(k): str(v) for k, v in custom.items()},
        'ros_distro': str((bag.metadata or {}).get('ros_distro') or 'rosbags'),
    }
    yaml = YAML(typ='safe')
    yaml.default_flow_style = False
    text = StringIO()
    yaml.dump({'rosbag2_bagfile_information': info}, text)
    meta = bag.path / 'metadata.yaml'
    tmp = bag.path / 'metadata.yaml.tmp'
    try:
        if meta.exists():
            shutil.copy2(meta, bag.path / 'metadata.yaml.bak')
        tmp.write_text(text.getvalue(), 'utf-8')
        tmp.replace(meta)
    except OSError as err:
        msg = f'bag {bag.path}: cannot write metadata.yaml: {err}'
        raise RecordError(msg) from err


def _parse_qos_safe(raw: Any) -> list[Qos]:
    try:
        return parse_qos(raw or [])
    except Exception:
        return []


# ---------------------------------------------------------------------------------------------
# Alignment


@dataclass(frozen=True)
class StreamQuality:
    """Sample accounting of one stream in :func:`align`.

    Attributes
    ----------
    samples : int
        Samples in the series.
    duplicates : int
        Samples dropped because their time equals the previous sample's.
    backwards : int
        Samples whose time is earlier than the previous sample's (they are re-sorted).
    gaps : int
        Time steps longer than 1.5 sample periods.
    missing : int
        Sample periods missing in those gaps (``round(step / period) - 1`` summed).
    unmatched : int
        Samples (after removing duplicates) with no partner in the other stream.
    """

    samples: int
    duplicates: int
    backwards: int
    gaps: int
    missing: int
    unmatched: int


@dataclass(frozen=True, eq=False)
class Aligned:
    """Two series paired sample by sample (equal-length arrays).

    Attributes
    ----------
    time : numpy.ndarray
        Base sample times of the pairs, seconds since the epoch.
    base, payload : numpy.ndarray
        Paired values.
    base_index, payload_index : numpy.ndarray
        Indices of the pairs into the original series.
    time_source : str
        ``'stamp'`` (header stamps of both series) or ``'receive'``.
    sample_period : float
        Nominal period, s.
    base_quality, payload_quality : StreamQuality
        What was dropped or found odd in each stream.
    """

    time: np.ndarray
    base: np.ndarray
    payload: np.ndarray
    base_index: np.ndarray
    payload_index: np.ndarray
    time_source: str
    sample_period: float
    base_quality: StreamQuality
    payload_quality: StreamQuality

    def __len__(self) -> int:
        return int(self.time.size)

    @property
    def dropped(self) -> int:
        """Samples of either stream not in a pair (duplicates and unmatched)."""
        b, p = self.base_quality, self.payload_quality
        return b.duplicates + b.unmatched + p.duplicates + p.unmatched


def _clean(t: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray, int, int, int, int]:
    """Sort, drop repeated times; return (order, times, duplicates, backwards, gaps, missing).

    ``t`` and ``period`` in the same unit (ns in :func:`align`).
    """
    backwards = int(np.count_nonzero(np.diff(t) < 0))
    order = np.argsort(t, kind='stable')
    ts = t[order]
    keep = np.ones(ts.size, dtype=bool)
    keep[1:] = np.diff(ts) > 0
    duplicates = int(ts.size - np.count_nonzero(keep))
    order, ts = order[keep], ts[keep]
    steps = np.diff(ts)
    big = steps > 1.5 * period
    gaps = int(np.count_nonzero(big))
    missing = int(np.sum(np.maximum(np.rint(steps[big] / period) - 1, 0)))
    return order, ts, duplicates, backwards, gaps, missing


def align(
    base: Series,
    payload: Series,
    sample_period: float,
    *,
    tolerance: float | None = None,
) -> Aligned:
    """Pair the samples of two series by time.

    Parameters
    ----------
    base, payload : Series
        The two streams (e.g. base and payload accelerometers).
    sample_period : float
        Nominal sample period, s (> 0).
    tolerance : float, optional
        Largest time difference of a pair, s; half a period by default.

    Returns
    -------
    Aligned
        Paired values and the accounting of duplicates, backwards steps, gaps and unmatched
        samples of each stream.

    Raises
    ------
    ParameterError
        For a non-positive period or tolerance.
    RecordError
        If fewer than two pairs are found.

    Notes
    -----
    Header stamps are used when both series have non-zero stamps, receive times otherwise
    (mixing the clocks of two sources would misalign them). Each stream is sorted by time
    and samples repeating the previous time are dropped; each base sample is then paired
    with the nearest payload sample within the tolerance, each payload sample at most once
    (the nearest base sample wins).

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(5) * 1_000_000
    >>> a = Series('/a', 'std_msgs/msg/Float64', np.arange(5.0), t)
    >>> b = Series('/b', 'std_msgs/msg/Float64', np.array([0.0, 2, 6, 8]), np.delete(t, 2) + 10)
    >>> r = align(a, b, 1e-3)
    >>> r.payload.tolist(), r.base_quality.unmatched, r.payload_quality.gaps
    ([0.0, 2.0, 6.0, 8.0], 1, 1)
    """
    if not (isinstance(sample_period, int | float) and 0 < sample_period < math.inf):
        msg = f'sample_period must be a positive number of s, got {sample_period!r}'
        raise ParameterError(msg)
    tol = 0.5 * sample_period if tolerance is None else float(tolerance)
    if not 0 < tol < math.inf:
        msg = f'tolerance must be a positive number of s, got {tolerance!r}'
        raise ParameterError(msg)
    prefer: Literal['stamp', 'receive'] = (
        'stamp' if base.stamps_valid and payload.stamps_valid else 'receive'
    )
    # integer ns all the way: float seconds since the epoch only resolve ~0.2 us
    period_ns, tol_ns = sample_period * 1e9, tol * 1e9
    ob, tb, bdup, bback, bgaps, bmiss = _clean(base.times_ns(prefer), period_ns)
    op, tp, pdup, pback, pgaps, pmiss = _clean(payload.times_ns(prefer), period_ns)

    if tp.size:
        j = np.clip(np.searchsorted(tp, tb), 1, max(tp.size - 1, 1))
        left = np.clip(j - 1, 0, tp.size - 1)
        right = np.clip(j, 0, tp.size - 1)
        pick = np.where(np.abs(tp[left] - tb) <= np.abs(tp[right] - tb), left, right)
        err = np.abs(tp[pick] - tb)
        ok = err <= tol_ns
        bi = np.flatnonzero(ok)
        pi = pick[ok]
        # one payload sample per pair: keep the closest base sample
        order = np.lexsort((err[ok], pi))
        first = np.ones(order.size, dtype=bool)
        first[1:] = pi[order][1:] != pi[order][:-1]
        keep = np.sort(order[first])
        bi, pi = bi[keep], pi[keep]
    else:
        bi = pi = np.zeros(0, dtype=np.int64)
    if bi.size < 2:

        def span(t: np.ndarray) -> str:
            return f'{t.min() * 1e-9:.6f}..{t.max() * 1e-9:.6f} s' if t.size else 'empty'

        msg = (
            f'align {base.topic} with {payload.topic}: only {bi.size} sample pairs within '
            f'{tol:g} s ({prefer} times; {base.topic} spans {span(tb)}, {payload.topic} spans '
            f'{span(tp)}); at least 2 are needed'
        )
        raise RecordError(msg)
    base_idx = ob[bi]
    payload_idx = op[pi]
    return Aligned(
        _frozen(tb[bi].astype(np.float64) * 1e-9),
        _frozen(base.values[base_idx].copy()),
        _frozen(payload.values[payload_idx].copy()),
        _frozen(base_idx),
        _frozen(payload_idx),
        prefer,
        float(sample_period),
        StreamQuality(len(base), bdup, bback, bgaps, bmiss, int(tb.size - bi.size)),
        StreamQuality(len(payload), pdup, pback, pgaps, pmiss, int(tp.size - pi.size)),
    )
