"""sqlite3 files of rosbag2 bags: a flushable writer back end, fast reading and repair.

rosbags' ``Sqlite3Writer`` runs every insert in one transaction that is committed only in
``close()``: a killed writer loses everything. :class:`FlushingSqlite3Storage` commits on every
flush. A writer killed in the middle of a transaction leaves a *hot journal*
(``<file>-journal``); sqlite rolls it back (restoring the last committed state) the next time
the database is opened for writing, but rosbags' reader opens bags with ``immutable=1`` and
would ignore it. :func:`open_db` therefore opens read-only when it can and otherwise rolls the
journal back, in place or in a temporary copy when the bag is not writable.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
import shutil
import sqlite3
import tempfile
from urllib.parse import quote

import numpy as np
from rosbags.rosbag2.enums import CompressionMode
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer

from pneutdc_common.errors import RecordError

__all__ = [
    'DbTopic',
    'FlushingSqlite3Storage',
    'MessageBatch',
    'db_counts',
    'db_topics',
    'iter_messages',
    'open_db',
]

#: Rows fetched from sqlite per batch.
BATCH_ROWS = 100_000
#: Zero bytes appended to every batch buffer so that vectorised gathers never run off its end.
PAD = bytes(64)


class FlushingSqlite3Storage(Sqlite3Writer):
    """rosbags sqlite3 storage writer whose :meth:`flush` commits the open transaction.

    Parameters
    ----------
    path : pathlib.Path
        Bag directory; the file is ``<path>/<path.name>.db3``.
    compression : rosbags.rosbag2.CompressionMode
        Compression mode passed by rosbags' Writer (storage compression is refused).
    """

    fsync: bool = False

    def __init__(self, path: Path, compression: CompressionMode) -> None:
        super().__init__(path, compression)
        # BagWriter serialises all calls with a lock; its flush thread must be allowed to
        # commit on this connection.
        self.conn.close()
        self.conn = sqlite3.connect(f'file:{self.path}', uri=True, check_same_thread=False)
        self.cursor = self.conn.cursor()

    def flush(self) -> None:
        """Commit everything written so far (sqlite syncs the file at each commit)."""
        self.conn.commit()


@dataclass(frozen=True)
class DbTopic:
    """A row of the ``topics`` table."""

    id: int
    name: str
    type: str
    serialization_format: str
    offered_qos_profiles: str
    type_description_hash: str


@dataclass(frozen=True)
class MessageBatch:
    """Messages of one fetch: topic ids, log times and CDR data in one padded buffer."""

    topic_ids: np.ndarray
    log_times: np.ndarray
    buf: np.ndarray
    starts: np.ndarray
    lengths: np.ndarray


class _MalformedError(Exception):
    """A row of the database does not have the types rosbag2 writes."""


def _connect(path: Path, mode: str) -> sqlite3.Connection:
    return sqlite3.connect(f'file:{quote(str(path))}?mode={mode}', uri=True)


@contextmanager
def open_db(
    path: Path, *, rollback: bool = True, allow_copy: bool = True
) -> Iterator[tuple[sqlite3.Connection, str]]:
    """Open a rosbag2 sqlite3 file for reading, dealing with a hot journal.

    Parameters
    ----------
    path : pathlib.Path
        The ``.db3`` file.
    rollback : bool
        Whether a hot journal may be rolled back (in place if the file is writable, else in a
        temporary copy). If False, a hot journal raises RecordError.
    allow_copy : bool
        Whether a read-only file with a hot journal may be rolled back in a temporary copy
        (for reading); if False it raises RecordError (for repairing in place).

    Yields
    ------
    tuple of (sqlite3.Connection, str)
        The connection and a note ('' or what was done about a hot journal).

    Raises
    ------
    RecordError
        If the file is missing, not an sqlite3 database, or not a rosbag2 database.
    """
    if not path.is_file():
        msg = f'file {path}: does not exist'
        raise RecordError(msg)
    note = ''
    tmp: tempfile.TemporaryDirectory[str] | None = None
    try:
        conn = _connect(path, 'ro')
        try:
            conn.execute('SELECT count(*) FROM sqlite_master').fetchone()
        except sqlite3.OperationalError as err:
            conn.close()
            if getattr(err, 'sqlite_errorname', '') != 'SQLITE_READONLY_ROLLBACK' or not rollback:
                raise
            journal = path.with_name(path.name + '-journal')
            try:
                conn = _connect(path, 'rw')
                conn.execute('SELECT count(*) FROM sqlite_master').fetchone()
                note = (
                    f'rolled back the uncommitted last transaction of {path.name} (hot journal '
                    f'{journal.name}: the writer died before committing it)'
                )
            except sqlite3.OperationalError as err2:
                if not allow_copy:
                    msg = (
                        f'file {path}: has a hot journal (its writer died in a transaction) '
                        f'but cannot be rolled back in place: {err2}'
                    )
                    raise RecordError(msg) from err2
                tmp = tempfile.TemporaryDirectory(prefix='pneutdc-bag-')
                copy = Path(tmp.name, path.name)
                shutil.copy2(path, copy)
                shutil.copy2(journal, copy.with_name(journal.name))
                conn = _connect(copy, 'rw')
                conn.execute('SELECT count(*) FROM sqlite_master').fetchone()
                note = (
                    f'{path.name} has a hot journal (the writer died before committing its '
                    'last transaction) and is not writable: read a rolled-back temporary copy'
                )
        names = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if not {'messages', 'topics'} <= names:
            conn.close()
            msg = f'file {path}: sqlite3 database without the rosbag2 messages/topics tables'
            raise RecordError(msg)
    except sqlite3.DatabaseError as err:
        if tmp is not None:
            tmp.cleanup()
        msg = f'file {path}: cannot read as a rosbag2 sqlite3 database: {err}'
        raise RecordError(msg) from err
    try:
        yield conn, note
    except sqlite3.DatabaseError as err:
        msg = f'file {path}: sqlite3 error while reading: {err}'
        raise RecordError(msg) from err
    except _MalformedError as err:
        msg = f'file {path}: malformed rosbag2 database: {err}'
        raise RecordError(msg) from err
    finally:
        conn.close()
        if tmp is not None:
            tmp.cleanup()


def db_topics(conn: sqlite3.Connection) -> list[DbTopic]:
    """Rows of the ``topics`` table (older schemas lack QoS and type hash columns)."""
    cols = {r[1] for r in conn.execute('PRAGMA table_info(topics)')}
    qos = 'offered_qos_profiles' if 'offered_qos_profiles' in cols else "''"
    digest = 'type_description_hash' if 'type_description_hash' in cols else "''"
    rows = conn.execute(
        f'SELECT id, name, type, serialization_format, {qos}, {digest} FROM topics ORDER BY id'
    )
    try:
        return [
            DbTopic(int(r[0]), str(r[1]), str(r[2]), str(r[3]), str(r[4] or ''), str(r[5] or ''))
            for r in rows
        ]
    except (TypeError, ValueError) as err:
        msg = f'topics table: {err}'
        raise _MalformedError(msg) from err


def db_counts(conn: sqlite3.Connection) -> dict[int, tuple[int, int, int]]:
    """Per topic id: message count, first and last log time."""
    rows = conn.execute(
        'SELECT topic_id, count(*), min(timestamp), max(timestamp) FROM messages GROUP BY topic_id'
    )
    try:
        return {int(r[0]): (int(r[1]), int(r[2]), int(r[3])) for r in rows}
    except (TypeError, ValueError) as err:
        msg = f'messages table: {err}'
        raise _MalformedError(msg) from err


def iter_messages(conn: sqlite3.Connection, topic_ids: list[int]) -> Iterator[MessageBatch]:
    """Yield the messages of the given topics in batches, in insertion order.

    Parameters
    ----------
    conn : sqlite3.Connection
        An open rosbag2 database.
    topic_ids : list of int
        Topic ids to read.

    Yields
    ------
    MessageBatch
        Up to :data:`BATCH_ROWS` messages.
    """
    if not topic_ids:
        return
    marks = ','.join('?' * len(topic_ids))
    cur = conn.execute(
        f'SELECT topic_id, timestamp, data FROM messages WHERE topic_id IN ({marks})', topic_ids
    )
    while rows := cur.fetchmany(BATCH_ROWS):
        try:
            tids, times, datas = zip(*rows, strict=True)
            tid_arr = np.asarray(tids, dtype=np.int64)
            time_arr = np.asarray(times, dtype=np.int64)
            blob = b''.join(datas) + PAD
            lengths = np.fromiter(map(len, datas), dtype=np.int64, count=len(datas))
        except (TypeError, ValueError, OverflowError) as err:
            msg = f'messages table: a row is not (integer, integer, blob): {err}'
            raise _MalformedError(msg) from err
        starts = np.cumsum(lengths) - lengths
        yield MessageBatch(tid_arr, time_arr, np.frombuffer(blob, dtype=np.uint8), starts, lengths)
