"""Crash-tolerant rosbag2 writer for raw CDR messages (used by the recorder node).

ROS-free (rosbags and numpy only): the recorder node hands :class:`BagWriter` the raw CDR
bytes it receives from ``create_subscription(..., raw=True)`` (rclpy's CDR is byte-compatible
with rosbags'). :class:`BagWriter` wraps rosbags' ``Writer`` (rosbag2 metadata version 9,
MCAP or sqlite3 storage) with storage back ends that reach the disk every ``flush_period``:
the MCAP back end (:class:`pneutdc_analysis.bags.storage_mcap.FlushingMcapStorage`) closes its open
chunk on each flush, since rosbags alone keeps up to 1 MiB in memory and writes the summary
and footer only at close; the sqlite3 back end commits. After a SIGKILL everything up to the
last flush is readable (:func:`pneutdc_analysis.bags.read_series` reads it directly,
:func:`pneutdc_analysis.bags.recover` repairs it on disk); ``close()`` produces a complete bag
(summary, footer, ``metadata.yaml`` with type hashes) that rosbags' ``AnyReader`` opens.
"""

from __future__ import annotations

import atexit
from collections.abc import Sequence
from dataclasses import dataclass, field
import difflib
import math
import os
from pathlib import Path
import shutil
import threading
import time
from typing import Any, Literal
import warnings

from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from pneutdc_analysis.bags import storage_mcap as bag_mcap
from pneutdc_analysis.bags import storage_sqlite3 as bag_sqlite
from pneutdc_common.errors import ConfigurationError, RecordError

__all__ = ['STORAGES', 'BagWriter', 'QosSpec', 'TopicSpec', 'jazzy_typestore']

#: Storage plugins BagWriter can write.
STORAGES = ('mcap', 'sqlite3')
#: rmw's "infinite" duration as rosbag2 stores it in offered_qos_profiles.
_INFINITE = QosTime(9223372036, 854775807)

_typestores: dict[str, Any] = {}


def jazzy_typestore() -> Any:
    """Return the rosbags typestore of ROS 2 Jazzy (built once per process)."""
    if 'jazzy' not in _typestores:
        _typestores['jazzy'] = get_typestore(Stores.ROS2_JAZZY)
    return _typestores['jazzy']


# ---------------------------------------------------------------------------------------------
# QoS and topics


def _names(enum: Any) -> tuple[str, ...]:
    return tuple(m.name.lower() for m in enum)


@dataclass(frozen=True)
class QosSpec:
    """Quality of service a topic was offered with (the parts rosbag2 replays by).

    Parameters
    ----------
    reliability : str
        ``'reliable'``, ``'best_effort'``, ``'system_default'``, ``'best_available'`` (or
        ``'unknown'`` when read from a bag).
    durability : str
        ``'volatile'``, ``'transient_local'``, ``'system_default'``, ``'best_available'``.
    history : str
        ``'keep_last'``, ``'keep_all'``, ``'system_default'``.
    depth : int
        History depth (>= 0).

    Raises
    ------
    ConfigurationError
        For a value outside these lists.

    Examples
    --------
    >>> QosSpec('best_effort', depth=5).reliability
    'best_effort'
    """

    reliability: str = 'reliable'
    durability: str = 'volatile'
    history: str = 'keep_last'
    depth: int = 10

    def __post_init__(self) -> None:
        for name, enum in (
            ('reliability', QosReliability),
            ('durability', QosDurability),
            ('history', QosHistory),
        ):
            value = getattr(self, name)
            if not isinstance(value, str) or value.lower() not in _names(enum):
                msg = f'QoS {name} {value!r} is not one of {", ".join(_names(enum))}'
                raise ConfigurationError(msg)
            object.__setattr__(self, name, value.lower())
        if isinstance(self.depth, bool) or not isinstance(self.depth, int) or self.depth < 0:
            msg = f'QoS depth must be an integer >= 0, got {self.depth!r}'
            raise ConfigurationError(msg)

    @classmethod
    def from_profile(cls, profile: Any) -> QosSpec:
        """Build from any object with rclpy-style QoS attributes (duck-typed, no rclpy import).

        Parameters
        ----------
        profile : object
            E.g. an ``rclpy.qos.QoSProfile``: ``reliability``, ``durability`` and ``history``
            are enums (or strings) whose names match, ``depth`` is an int.

        Returns
        -------
        QosSpec
            The equivalent spec.
        """

        def name(value: Any) -> str:
            return str(getattr(value, 'name', value)).lower()

        return cls(
            name(profile.reliability),
            name(profile.durability),
            name(profile.history),
            int(profile.depth),
        )

    @classmethod
    def from_rosbags(cls, qos: Qos) -> QosSpec:
        """Build from a rosbags ``Qos``."""
        return cls(
            qos.reliability.name.lower(),
            qos.durability.name.lower(),
            qos.history.name.lower(),
            int(qos.depth),
        )

    def to_rosbags(self) -> Qos:
        """Return the rosbags ``Qos`` (infinite deadline, lifespan and lease, automatic)."""
        if 'unknown' in (self.reliability, self.durability, self.history):
            msg = f'cannot record with an unknown QoS policy: {self}'
            raise ConfigurationError(msg)
        return Qos(
            QosHistory[self.history.upper()],
            self.depth,
            QosReliability[self.reliability.upper()],
            QosDurability[self.durability.upper()],
            _INFINITE,
            _INFINITE,
            QosLiveliness.AUTOMATIC,
            _INFINITE,
            False,
        )


@dataclass(frozen=True)
class TopicSpec:
    """A topic to record.

    Parameters
    ----------
    name : str
        Fully qualified topic name (starts with ``/``).
    msgtype : str
        ROS 2 message type, e.g. ``'sensor_msgs/msg/Imu'``.
    qos : QosSpec
        QoS the publisher offers (stored in the bag for replay).
    """

    name: str
    msgtype: str
    qos: QosSpec = field(default_factory=QosSpec)


# ---------------------------------------------------------------------------------------------
# Writer


class _RosbagsWriter(Writer):
    """rosbags' Writer with the flushable storage back ends."""

    STORAGE_PLUGINS = {
        StoragePlugin.SQLITE3: bag_sqlite.FlushingSqlite3Storage,
        StoragePlugin.MCAP: bag_mcap.FlushingMcapStorage,
    }


class BagWriter:
    """Write a rosbag2 bag from raw CDR messages, flushed to disk every ``flush_period``.

    Parameters
    ----------
    path : str or os.PathLike
        Bag directory to create; it must not exist and its parent must be a writable
        directory.
    topics : sequence of TopicSpec
        Topics to record (unique names).
    storage : {'mcap', 'sqlite3'}
        Storage plugin.
    flush_period : float
        Seconds between flushes (> 0). A background thread flushes even when no message
        arrives, so a crash loses at most the messages of the last ``flush_period`` (plus the
        few milliseconds of one flush).
    min_free_bytes : float
        Refuse to start with less free space than this on the target filesystem; warn once
        (:class:`ResourceWarning`) if free space falls below it while recording.
    typestore : rosbags Typestore, optional
        Message definitions; ROS 2 Jazzy by default.
    fsync : bool
        Also ``fsync`` the MCAP file at each flush (survives power loss, not only a killed
        process; sqlite3 always syncs at commit).

    Raises
    ------
    ConfigurationError
        Before anything is created, if the path exists, its parent is missing, not a
        directory or not writable, the filesystem has less than ``min_free_bytes`` free, the
        storage is unknown, a topic is duplicated or badly named, or a message type is
        unknown.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from pneutdc_analysis.bags import read_series
    >>> ts = jazzy_typestore()
    >>> Float64 = ts.types['std_msgs/msg/Float64']
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     bag = pathlib.Path(tmp) / 'run'
    ...     with BagWriter(bag, [TopicSpec('/x', 'std_msgs/msg/Float64')]) as w:
    ...         w.write('/x', 1_000, ts.serialize_cdr(Float64(data=2.5), Float64.__msgtype__))
    ...     read_series(bag, {'/x': 'float64'})['/x'].values
    array([2.5])
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        topics: Sequence[TopicSpec],
        storage: Literal['mcap', 'sqlite3'] = 'mcap',
        flush_period: float = 1.0,
        min_free_bytes: float = 50e6,
        *,
        typestore: Any = None,
        fsync: bool = False,
    ) -> None:
        self._path = Path(path)
        ts = typestore if typestore is not None else jazzy_typestore()
        self._check(topics, storage, flush_period, min_free_bytes, ts)
        self._storage = storage
        self._flush_period = float(flush_period)
        self._min_free = float(min_free_bytes)
        self._lock = threading.Lock()
        self._closed = False
        self._error: BaseException | None = None
        self._low_disk_warned = False
        plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
        try:
            self._writer = _RosbagsWriter(self._path, version=9, storage_plugin=plugin)
        except OSError as err:  # e.g. a name too long for the filesystem
            msg = f'bag {self._path}: cannot create it: {err.strerror or err}'
            raise ConfigurationError(msg) from err
        self._conns: dict[str, Any] = {}
        self._counts: dict[str, int] = {}
        try:
            self._writer.open()
            for spec in topics:
                self._conns[spec.name] = self._writer.add_connection(
                    spec.name,
                    spec.msgtype,
                    typestore=ts,
                    serialization_format='cdr',
                    offered_qos_profiles=[spec.qos.to_rosbags()],
                    rihs01=ts.hash_rihs01(spec.msgtype),
                )
                self._counts[spec.name] = 0
            self._storage_obj().fsync = fsync
            self._storage_obj().flush()
        except BaseException as err:
            self._writer.abort()
            shutil.rmtree(self._path, ignore_errors=True)
            if isinstance(err, OSError):
                msg = f'bag {self._path}: cannot create it: {err}'
                raise ConfigurationError(msg) from err
            raise
        self._last_flush = time.monotonic()
        self._stop = threading.Event()
        self._thread = threading.Thread(
            target=self._flusher, name=f'BagWriter-flush {self._path.name}', daemon=True
        )
        self._thread.start()
        # a writer that is never closed is still finished when the interpreter exits normally
        atexit.register(self.close)

    def _check(
        self,
        topics: Sequence[TopicSpec],
        storage: str,
        flush_period: float,
        min_free_bytes: float,
        ts: Any,
    ) -> None:
        path = self._path
        if storage not in STORAGES:
            msg = f'bag {path}: unknown storage {storage!r}; use one of {", ".join(STORAGES)}'
            raise ConfigurationError(msg)
        if not (isinstance(flush_period, int | float) and 0 < flush_period < math.inf):
            msg = f'bag {path}: flush_period must be a positive number of s, got {flush_period!r}'
            raise ConfigurationError(msg)
        if not (isinstance(min_free_bytes, int | float) and min_free_bytes >= 0):
            msg = f'bag {path}: min_free_bytes must be >= 0, got {min_free_bytes!r}'
            raise ConfigurationError(msg)
        parent = path.absolute().parent
        # os.path.lexists and Path.exists hide errors such as ENAMETOOLONG or ELOOP: stat
        # by hand so that every unusable path is a ConfigurationError, never an OSError
        for where, what in ((path, 'the bag path'), (parent, 'its parent')):
            try:
                os.lstat(where)
            except (FileNotFoundError, NotADirectoryError):
                pass
            except OSError as err:
                msg = f'bag {path}: cannot use {what} {where}: {err.strerror or err}'
                raise ConfigurationError(msg) from err
        if os.path.lexists(path):
            msg = f'bag {path}: already exists; a bag is never overwritten, choose a new path'
            raise ConfigurationError(msg)
        if not parent.exists():
            msg = f'bag {path}: parent directory {parent} does not exist'
            raise ConfigurationError(msg)
        if not parent.is_dir():
            msg = f'bag {path}: parent {parent} is not a directory'
            raise ConfigurationError(msg)
        if not os.access(parent, os.W_OK | os.X_OK):
            msg = f'bag {path}: parent directory {parent} is not writable'
            raise ConfigurationError(msg)
        try:
            free = shutil.disk_usage(parent).free
        except OSError as err:
            msg = f'bag {path}: cannot tell the free space of {parent}: {err.strerror or err}'
            raise ConfigurationError(msg) from err
        if free < min_free_bytes:
            msg = (
                f'bag {path}: only {free / 1e6:.1f} MB free on the filesystem of {parent}, '
                f'min_free_bytes asks for {min_free_bytes / 1e6:.1f} MB'
            )
            raise ConfigurationError(msg)
        if not topics:
            msg = f'bag {path}: no topics to record'
            raise ConfigurationError(msg)
        seen: set[str] = set()
        for spec in topics:
            if not isinstance(spec, TopicSpec):
                msg = f'bag {path}: topics must be TopicSpec objects, got {spec!r}'
                raise ConfigurationError(msg)
            if not isinstance(spec.name, str) or not spec.name.startswith('/'):
                msg = f'bag {path}: topic name {spec.name!r} must be fully qualified (start /)'
                raise ConfigurationError(msg)
            if spec.name in seen:
                msg = f'bag {path}: topic {spec.name} is listed twice'
                raise ConfigurationError(msg)
            seen.add(spec.name)
            if spec.msgtype not in ts.fielddefs:
                close = difflib.get_close_matches(str(spec.msgtype), list(ts.fielddefs), n=3)
                hint = f'; did you mean {", ".join(close)}?' if close else ''
                msg = f'bag {path}: topic {spec.name}: unknown message type {spec.msgtype!r}{hint}'
                raise ConfigurationError(msg)
            if not isinstance(spec.qos, QosSpec):
                msg = f'bag {path}: topic {spec.name}: qos must be a QosSpec, got {spec.qos!r}'
                raise ConfigurationError(msg)
            spec.qos.to_rosbags()

    def _storage_obj(self) -> Any:
        storage = self._writer.storage
        assert storage is not None
        return storage

    @property
    def path(self) -> Path:
        """The bag directory."""
        return self._path

    @property
    def storage(self) -> str:
        """``'mcap'`` or ``'sqlite3'``."""
        return self._storage

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` was called."""
        return self._closed

    @property
    def stats(self) -> dict[str, int]:
        """Messages written per topic."""
        with self._lock:
            return dict(self._counts)

    def write(self, topic: str, timestamp_ns: int, cdr_bytes: bytes | memoryview) -> None:
        """Write one message.

        Parameters
        ----------
        topic : str
            One of the topics given at construction.
        timestamp_ns : int
            Log (receive) time in ns since the epoch (>= 0).
        cdr_bytes : bytes-like
            The serialised message, CDR with its encapsulation header (as rclpy delivers it
            with ``raw=True``).

        Raises
        ------
        ConfigurationError
            For an undeclared topic, a negative time, or a closed writer.
        RecordError
            If an earlier background flush failed (e.g. disk full).
        """
        conn = self._conns.get(topic)
        if conn is None:
            msg = (
                f'bag {self._path}: topic {topic!r} was not declared; declared topics: '
                f'{", ".join(self._conns)}'
            )
            raise ConfigurationError(msg)
        t = int(timestamp_ns)
        if t < 0:
            msg = f'bag {self._path}: topic {topic}: negative timestamp {t} ns'
            raise ConfigurationError(msg)
        with self._lock:
            self._raise_if_broken()
            self._writer.write(conn, t, cdr_bytes)
            self._counts[topic] += 1
            if time.monotonic() - self._last_flush >= self._flush_period:
                self._flush_locked()

    def flush(self) -> None:
        """Push everything written so far to the disk (MCAP: close the open chunk)."""
        with self._lock:
            self._raise_if_broken()
            self._flush_locked()

    def close(self) -> None:
        """Finish the bag (summary, footer, metadata.yaml); idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._stop.set()
        atexit.unregister(self.close)
        if self._thread is not threading.current_thread():
            self._thread.join()
        with self._lock:
            try:
                self._writer.close()
            except Exception as err:
                self._writer.abort()
                msg = f'bag {self._path}: closing failed: {err}; recover() can repair it'
                raise RecordError(msg) from err

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = 'closed' if self._closed else 'open'
        return f'BagWriter({str(self._path)!r}, storage={self._storage!r}, {state})'

    def _raise_if_broken(self) -> None:
        if self._closed:
            msg = f'bag {self._path}: writer is closed'
            raise ConfigurationError(msg)
        if self._error is not None:
            msg = f'bag {self._path}: an earlier flush failed: {self._error}'
            raise RecordError(msg) from self._error

    def _flush_locked(self) -> None:
        try:
            self._storage_obj().flush()
        except Exception as err:
            self._error = err
            msg = f'bag {self._path}: flush failed: {err}'
            raise RecordError(msg) from err
        self._last_flush = time.monotonic()
        if not self._low_disk_warned and self._min_free > 0:
            free = shutil.disk_usage(self._path).free
            if free < self._min_free:
                self._low_disk_warned = True
                warnings.warn(
                    f'bag {self._path}: only {free / 1e6:.1f} MB left on its filesystem',
                    ResourceWarning,
                    stacklevel=3,
                )

    def _flusher(self) -> None:
        interval = max(self._flush_period / 10.0, 0.002)
        while not self._stop.wait(interval):
            with self._lock:
                if self._closed or self._error is not None:
                    return
                if time.monotonic() - self._last_flush >= self._flush_period:
                    try:
                        self._flush_locked()
                    except RecordError:
                        return
