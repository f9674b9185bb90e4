"""Repair of a bag whose writer died: :func:`recover` and :func:`recover_with_report`.

An MCAP file is cut after its last intact record and given a summary and footer, an sqlite3
hot journal is rolled back, and ``metadata.yaml`` is rebuilt from what is on disk, so that
any rosbag2 reader opens the bag.
"""

from __future__ import annotations

from dataclasses import dataclass
import os
from pathlib import Path
import time
from typing import Any
import warnings

from pneutdc_analysis.bags import storage_mcap as bag_mcap
from pneutdc_analysis.bags import storage_sqlite3 as bag_sqlite
from pneutdc_analysis.bags.metadata import (
    RECOVERED_KEY,
    hash_from_schema,
    mcap_status,
    metadata_topics,
    resolve,
    write_metadata,
)
from pneutdc_analysis.bags.reader import BagRecoveredWarning
from pneutdc_common.errors import RecordError

__all__ = ['RecoveryReport', 'recover', 'recover_with_report']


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
    bag = resolve(path)
    if bag.compression_mode == 'file':
        msg = f'bag {bag.path}: file-compressed bags are written at close only; nothing to repair'
        raise RecordError(msg)
    actions: list[str] = []
    tail = False
    dropped = 0
    changed_files = False
    meta = metadata_topics(bag)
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
            status = mcap_status(bag, scan, strict=not drop_corrupt)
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
                    digest = hash_from_schema(scan.schemas[ch.schema_id])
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
        custom[RECOVERED_KEY] = f'{stamp}: {summary}'
        write_metadata(bag, topics, files_info, total, start_all, end_all, custom)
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
