"""MCAP files of rosbag2 bags: a crash-tolerant writer back end, a scanner and in-place repair.

Record layout (https://mcap.dev/spec): the file is ``magic, Header, data section, DataEnd,
summary section, summary offsets, Footer, magic``; each record is an opcode byte, a uint64
little-endian length and the body. Messages live in Chunk records (optionally compressed,
with a CRC-32 of the uncompressed data); each chunk is followed by one MessageIndex record per
channel. The summary (schemas, channels, chunk indexes, statistics) and the footer are only
written when the writer closes the file.

rosbags' ``McapWriter`` keeps the open chunk in memory until it holds 1 MiB and writes the
summary and footer only in ``close()``; a killed process therefore loses the open chunk and
leaves a file without footer, which rosbags' reader refuses. :class:`FlushingMcapStorage`
closes the open chunk on every flush (so data reaches the kernel every ``flush_period``),
writes schemas and channels outside chunks at once, records a CRC-32 for every chunk and
stores the type hash in the channel metadata (key ``topic_type_hash``, as rosbag2's own MCAP
plugin does). :func:`scan_mcap` walks the data section record by record without needing the
summary, validates every chunk and stops at the first incomplete or corrupt record;
:func:`finish_mcap` cuts a file there and appends a fresh summary and footer.
"""

from __future__ import annotations

from binascii import crc32
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from io import BytesIO
import os
from pathlib import Path
import struct
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from rosbags.interfaces import ConnectionExtRosbag2, MessageDefinitionFormat
from rosbags.rosbag2.storage_mcap import (
    Channel,
    McapWriter,
    PendingChunk,
    Schema,
    write_channel,
    write_schema,
    write_string,
)

from pneutdc_common.errors import RecordError

if TYPE_CHECKING:
    from rosbags.interfaces import Connection

__all__ = [
    'MAGIC',
    'ChannelInfo',
    'ChunkInfo',
    'ChunkMessages',
    'FinishInfo',
    'FlushingMcapStorage',
    'McapScan',
    'SchemaInfo',
    'finish_mcap',
    'scan_mcap',
]

MAGIC = b'\x89MCAP0\r\n'
OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_STATISTICS = 0x0B
OP_SUMMARY_OFFSET = 0x0E
OP_DATA_END = 0x0F

#: Size at which the writer closes a chunk even between flushes (as rosbags does).
CHUNK_SIZE = 1 << 20

_REC = struct.Struct('<BQ')
_U16 = struct.Struct('<H')
_U32 = struct.Struct('<I')
_U64 = struct.Struct('<Q')
_CHUNK_HEAD = struct.Struct('<QQQI')
_MSG_HEAD = struct.Struct('<BQHIQQ')
_FOOTER = struct.Struct('<BQQQI')
_R2 = np.arange(2, dtype=np.int64)
_R8 = np.arange(8, dtype=np.int64)


# ---------------------------------------------------------------------------------------------
# Writer back end for rosbags' Writer


class FlushingMcapStorage(McapWriter):
    """rosbags MCAP storage writer that can be flushed to disk at any time.

    Differences from rosbags' ``McapWriter`` (whose file layout it otherwise keeps):
    schema and channel records are written to the data section at once instead of into the
    first chunk; :meth:`flush` closes the open chunk and flushes the file; chunks carry a
    CRC-32; channel metadata carries ``topic_type_hash``.

    Parameters
    ----------
    path : pathlib.Path
        Bag directory; the file is ``<path>/<path.name>.mcap``.
    compression : rosbags.rosbag2.CompressionMode
        Compression mode passed by rosbags' Writer.
    """

    fsync: bool = False

    def add_msgtype(self, connection: Connection) -> None:
        """Write a schema record for the connection's message type."""
        fmt = 'ros2msg' if connection.msgdef.format == MessageDefinitionFormat.MSG else 'ros2idl'
        schema = Schema(len(self.schemas) + 1, connection.msgtype, fmt, connection.msgdef.data)
        self.schemas.append(schema)
        write_schema(self.bio, schema)

    def add_connection(self, connection: Connection, offered_qos_profiles: str) -> None:
        """Write a channel record (QoS profiles and type hash in its metadata)."""
        meta = BytesIO()
        write_string(meta, 'offered_qos_profiles')
        write_string(meta, offered_qos_profiles)
        write_string(meta, 'topic_type_hash')
        write_string(meta, connection.digest)
        ext = connection.ext
        encoding = ext.serialization_format if isinstance(ext, ConnectionExtRosbag2) else 'cdr'
        channel = Channel(
            connection.id, connection.msgtype, connection.topic, encoding, meta.getvalue()
        )
        self.channels.append(channel)
        self.channel_stats[connection.id] = 0
        write_channel(self.bio, channel, self.schemas)

    def write(self, connection: Connection, timestamp: int, data: bytes | memoryview) -> None:
        """Append one message record to the open chunk."""
        chunk = self.chunk
        if timestamp < self.message_start_time:
            self.message_start_time = timestamp
        if timestamp > self.message_end_time:
            self.message_end_time = timestamp
        if timestamp < chunk.message_start_time:
            chunk.message_start_time = timestamp
        if timestamp > chunk.message_end_time:
            chunk.message_end_time = timestamp
        self.channel_stats[connection.id] += 1
        bio = chunk.bio
        pos = bio.tell()
        chunk.msgs[connection.id].append((timestamp, pos))
        size = memoryview(data).nbytes
        bio.write(_MSG_HEAD.pack(OP_MESSAGE, 22 + size, connection.id, 0, timestamp, timestamp))
        bio.write(data)
        if pos + size > CHUNK_SIZE:
            self.close_chunk()

    def close_chunk(self) -> None:
        """Write the open chunk (with CRC-32) and its message indexes to the file."""
        chunk = self.chunk
        raw = chunk.bio.getbuffer()
        compressed = self.compressor(bytes(raw)) if self.compression else raw
        comp = self.compression.encode()
        body_len = 28 + 4 + len(comp) + 8 + len(compressed)
        chunk_start = self.bio.tell()
        self.bio.write(_REC.pack(OP_CHUNK, body_len))
        self.bio.write(
            _CHUNK_HEAD.pack(
                chunk.message_start_time, chunk.message_end_time, len(raw), crc32(raw)
            )
        )
        self.bio.write(_U32.pack(len(comp)) + comp + _U64.pack(len(compressed)))
        self.bio.write(compressed)
        chunk_end = self.bio.tell()
        del raw

        offsets: list[tuple[int, int]] = []
        for cid, msgs in chunk.msgs.items():
            offsets.append((cid, self.bio.tell()))
            entries = np.asarray(msgs, dtype='<u8').tobytes()
            self.bio.write(_REC.pack(OP_MESSAGE_INDEX, 6 + len(entries)))
            self.bio.write(_U16.pack(cid) + _U32.pack(len(entries)) + entries)

        rec = BytesIO()
        rec.write(
            struct.pack(
                '<QQQQI',
                chunk.message_start_time,
                chunk.message_end_time,
                chunk_start,
                chunk_end - chunk_start,
                len(offsets) * 10,
            )
        )
        for cid, offset in offsets:
            rec.write(struct.pack('<HQ', cid, offset))
        rec.write(_U64.pack(self.bio.tell() - chunk_end))
        write_string(rec, self.compression)
        rec.write(struct.pack('<QQ', len(compressed), chunk.bio.tell()))
        self.chunks.append(rec)
        self.chunk = PendingChunk(2**63 - 1, 0, BytesIO(), defaultdict(list))

    def flush(self) -> None:
        """Close the open chunk if it holds messages and push everything to the kernel."""
        if self.chunk.msgs:
            self.close_chunk()
        self.bio.flush()
        if self.fsync:
            os.fsync(self.bio.fileno())


# ---------------------------------------------------------------------------------------------
# Scanner


@dataclass
class SchemaInfo:
    """An MCAP schema record."""

    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class ChannelInfo:
    """An MCAP channel record, with the number of intact messages found for it."""

    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]
    count: int = 0


@dataclass
class ChunkInfo:
    """An intact chunk: where it is, what it holds and which message indexes follow it."""

    offset: int
    length: int
    start_time: int
    end_time: int
    compression: str
    compressed_size: int
    uncompressed_size: int
    counts: dict[int, int] = field(default_factory=dict)
    index_offsets: dict[int, int] = field(default_factory=dict)
    index_counts: dict[int, int] = field(default_factory=dict)
    index_end: int = 0

    @property
    def indexed(self) -> bool:
        """Whether complete message indexes follow the chunk."""
        return self.index_counts == self.counts


class ChunkMessages(NamedTuple):
    """Messages of one validated chunk, handed to the scanner's callback.

    ``payload`` is the uncompressed chunk data; the other fields hold one entry per message
    record: byte offset of the record in ``payload`` (the CDR data starts 31 bytes later),
    channel id, log time (ns) and CDR data length.
    """

    payload: bytes | memoryview
    offsets: np.ndarray
    channel_ids: np.ndarray
    log_times: np.ndarray
    lengths: np.ndarray


@dataclass
class McapScan:
    """What :func:`scan_mcap` found in a file."""

    path: Path
    size: int
    profile: str = ''
    library: str = ''
    data_start: int = 0
    schemas: dict[int, SchemaInfo] = field(default_factory=dict)
    channels: dict[int, ChannelInfo] = field(default_factory=dict)
    chunks: list[ChunkInfo] = field(default_factory=list)
    loose_messages: int = 0
    orphan_messages: int = 0
    message_count: int = 0
    start_time: int = 2**63 - 1
    end_time: int = 0
    #: End of the last intact record of the data section.
    good_end: int = 0
    #: Whether the DataEnd record (or a footer) closed the data section.
    data_end_found: bool = False
    #: Whether the file ends with a valid footer (the writer closed it).
    footer_ok: bool = False
    #: Why the scan stopped before the end of the data section ('' if it did not).
    problem: str = ''
    problem_offset: int | None = None

    @property
    def dropped_bytes(self) -> int:
        """Bytes after the intact part of the data section (0 for a complete file)."""
        return 0 if self.data_end_found and not self.problem else self.size - self.good_end

    def schema_name(self, channel: ChannelInfo) -> str:
        """Message type of a channel ('' if its schema is unknown)."""
        schema = self.schemas.get(channel.schema_id)
        return schema.name if schema else ''


def _string(buf: bytes | memoryview, p: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, p)
    end = p + 4 + n
    if end > len(buf):
        msg = 'string overruns its record'
        raise ValueError(msg)
    return bytes(buf[p + 4 : end]).decode('utf-8'), end


def _schema(buf: bytes | memoryview) -> SchemaInfo:
    (sid,) = _U16.unpack_from(buf, 0)
    name, p = _string(buf, 2)
    encoding, p = _string(buf, p)
    (n,) = _U32.unpack_from(buf, p)
    return SchemaInfo(sid, name, encoding, bytes(buf[p + 4 : p + 4 + n]))


def _channel(buf: bytes | memoryview) -> ChannelInfo:
    cid, sid = struct.unpack_from('<HH', buf, 0)
    topic, p = _string(buf, 4)
    encoding, p = _string(buf, p)
    (n,) = _U32.unpack_from(buf, p)
    p += 4
    end = p + n
    meta = {}
    while p < end:
        key, p = _string(buf, p)
        value, p = _string(buf, p)
        meta[key] = value
    return ChannelInfo(cid, sid, topic, encoding, meta)


def _walk(data: bytes | memoryview, scan: McapScan) -> tuple[list[int], str]:
    """Walk the records of a chunk; return message record offsets and a problem ('')."""
    offs: list[int] = []
    append = offs.append
    unpack = _REC.unpack_from
    p = 0
    n = len(data)
    while p < n:
        if p + 9 > n:
            return offs, f'record header at chunk byte {p} is cut off'
        op, ln = unpack(data, p)
        end = p + 9 + ln
        if end > n:
            return offs, f'record at chunk byte {p} (opcode 0x{op:02x}) overruns the chunk'
        if op == OP_MESSAGE:
            append(p)
        elif op == OP_SCHEMA or op == OP_CHANNEL:
            try:
                if op == OP_SCHEMA:
                    schema = _schema(data[p + 9 : end])
                    scan.schemas[schema.id] = schema
                else:
                    channel = _channel(data[p + 9 : end])
                    scan.channels.setdefault(channel.id, channel)
            except (ValueError, struct.error) as err:
                return offs, f'malformed record at chunk byte {p}: {err}'
        elif op == 0:
            return offs, f'invalid opcode 0x00 at chunk byte {p}'
        p = end
    return offs, ''


def _messages(data: bytes | memoryview, offs: list[int]) -> ChunkMessages | str:
    """Vectorised header fields of the message records at ``offs``, or a problem string."""
    buf = np.frombuffer(data, dtype=np.uint8)
    o = np.asarray(offs, dtype=np.int64)
    if o.size == 0:
        e = np.zeros(0, dtype=np.int64)
        return ChunkMessages(data, e, e, e, e)
    if int(o[-1]) + 31 > buf.size:
        return 'message record cut off'
    lengths = np.ascontiguousarray(buf[o[:, None] + 1 + _R8]).view('<u8').reshape(-1)
    if (lengths < 22).any():
        return 'message record shorter than its fixed fields'
    cids = np.ascontiguousarray(buf[o[:, None] + 9 + _R2]).view('<u2').reshape(-1)
    times = np.ascontiguousarray(buf[o[:, None] + 15 + _R8]).view('<u8').reshape(-1)
    return ChunkMessages(
        data,
        o,
        cids.astype(np.int64),
        times.astype(np.int64),
        lengths.astype(np.int64) - 22,
    )


def _decompress(body: bytes, pos: int) -> tuple[ChunkInfo, memoryview] | str:
    """Validate a chunk record body; return its info and uncompressed data, or a problem."""
    try:
        start, end, usize, crc = _CHUNK_HEAD.unpack_from(body, 0)
        compression, p = _string(body, 28)
        (csize,) = _U64.unpack_from(body, p)
    except (ValueError, struct.error):
        return 'chunk header is malformed'
    p += 8
    if p + csize > len(body):
        return 'chunk data overruns the chunk record'
    view = memoryview(body)[p : p + csize]
    if compression == '':
        data = view
    else:
        try:
            from rosbags.rosbag2.storage_mcap import DECOMPRESSORS

            if compression not in DECOMPRESSORS:
                return f'unsupported chunk compression {compression!r}'
            data = memoryview(DECOMPRESSORS[compression](bytes(view), usize))
        except Exception as err:
            return f'chunk does not decompress ({compression}): {err}'
    if len(data) != usize:
        return f'chunk holds {len(data)} bytes, its header says {usize}'
    if crc and crc32(data) != crc:
        return f'chunk CRC-32 mismatch (stored 0x{crc:08x}, computed 0x{crc32(data):08x})'
    info = ChunkInfo(pos, 9 + len(body), start, end, compression, csize, usize)
    return info, data


def scan_mcap(
    path: Path, on_chunk: Callable[[ChunkMessages, McapScan], None] | None = None
) -> McapScan:
    """Walk the data section of an MCAP file without using its summary.

    Parameters
    ----------
    path : pathlib.Path
        The ``.mcap`` file.
    on_chunk : callable, optional
        Called as ``on_chunk(messages, scan)`` with the :class:`ChunkMessages` of every intact
        chunk (and of message records found outside chunks), in file order; ``scan`` already
        holds every schema and channel seen so far.

    Returns
    -------
    McapScan
        Schemas, channels, chunk layout, counts, and where and why the scan stopped early.

    Raises
    ------
    RecordError
        If the file cannot be opened or does not start with an MCAP header of profile ros2.

    Notes
    -----
    The scan stops at the first record that is cut off, overruns its container, fails its
    CRC-32 or does not decompress; everything before it is intact and was reported.
    """
    try:
        f = path.open('rb')
    except OSError as err:
        msg = f'file {path}: cannot open: {err.strerror}'
        raise RecordError(msg) from err
    with f:
        size = os.fstat(f.fileno()).st_size
        scan = McapScan(path, size)
        head = f.read(8 + 9)
        if len(head) < 17 or head[:8] != MAGIC or head[8] != OP_HEADER:
            what = 'is empty' if size == 0 else 'does not start with an MCAP magic and header'
            msg = f'file {path}: {what} ({size} bytes); not an MCAP file or cut off at its start'
            raise RecordError(msg)
        (hlen,) = _U64.unpack_from(head, 9)
        hbody = f.read(hlen)
        try:
            scan.profile, p = _string(hbody, 0)
            scan.library, _ = _string(hbody, p)
        except (ValueError, struct.error):
            msg = f'file {path}: MCAP header record is cut off or malformed'
            raise RecordError(msg) from None
        if scan.profile != 'ros2':
            msg = f'file {path}: MCAP profile is {scan.profile!r}, expected ros2 (not a rosbag2)'
            raise RecordError(msg)
        scan.data_start = scan.good_end = 17 + hlen

        if size >= scan.data_start + 37:
            f.seek(size - 37)
            tail = f.read(37)
            op, ln, _, _, _ = _FOOTER.unpack_from(tail, 0)
            scan.footer_ok = op == OP_FOOTER and ln == 20 and tail[29:] == MAGIC

        pos = scan.data_start
        f.seek(pos)
        pending: ChunkInfo | None = None
        loose = bytearray()

        def emit(data: bytes | memoryview, offs: list[int]) -> str:
            got = _messages(data, offs)
            if isinstance(got, str):
                return got
            known = np.isin(got.channel_ids, np.fromiter(scan.channels, dtype=np.int64))
            if not known.all():
                scan.orphan_messages += int((~known).sum())
                got = ChunkMessages(data, *(a[known] for a in got[1:]))
            ids, counts = np.unique(got.channel_ids, return_counts=True)
            for cid, count in zip(ids.tolist(), counts.tolist(), strict=True):
                scan.channels[cid].count += count
            if got.log_times.size:
                scan.message_count += int(got.log_times.size)
                scan.start_time = min(scan.start_time, int(got.log_times.min()))
                scan.end_time = max(scan.end_time, int(got.log_times.max()))
            if on_chunk is not None:
                on_chunk(got, scan)
            return ''

        def flush_loose() -> str:
            if not loose:
                return ''
            data = bytes(loose)
            loose.clear()
            offs, problem = _walk(data, scan)
            scan.loose_messages += len(offs)
            return problem or emit(data, offs)

        while True:
            if pos + 9 > size:
                if pos < size:
                    scan.problem = f'record header at byte {pos} is cut off'
                else:
                    scan.problem = ''
                break
            hdr = f.read(9)
            op, ln = _REC.unpack(hdr)
            end = pos + 9 + ln
            if end > size:
                scan.problem = (
                    f'record at byte {pos} (opcode 0x{op:02x}, {ln} bytes) extends past the '
                    f'end of the file ({size} bytes)'
                )
                break
            if op == 0:
                scan.problem = f'invalid opcode 0x00 at byte {pos}'
                break
            if op != OP_MESSAGE_INDEX:
                pending = None
            if op != OP_MESSAGE and (problem := flush_loose()):
                scan.problem = f'message records before byte {pos}: {problem}'
                break
            if op in (OP_DATA_END, OP_FOOTER):
                scan.data_end_found = True
                scan.good_end = end if op == OP_DATA_END else pos
                break
            body = f.read(ln)
            if op == OP_CHUNK:
                got = _decompress(body, pos)
                if isinstance(got, str):
                    scan.problem = f'chunk at byte {pos}: {got}'
                    break
                info, data = got
                offs, problem = _walk(data, scan)
                if not problem:
                    problem = emit(data, offs)
                if problem:
                    scan.problem = f'chunk at byte {pos}: {problem}'
                    break
                cids = np.frombuffer(data, dtype=np.uint8)
                if offs:
                    o = np.asarray(offs, dtype=np.int64)
                    ids = np.ascontiguousarray(cids[o[:, None] + 9 + _R2]).view('<u2')
                    u, c = np.unique(ids, return_counts=True)
                    info.counts = dict(zip(u.tolist(), c.tolist(), strict=True))
                info.index_end = end
                scan.chunks.append(info)
                pending = info
            elif op == OP_MESSAGE_INDEX:
                if pending is not None and ln >= 6:
                    cid, nbytes = struct.unpack_from('<HI', body, 0)
                    if 6 + nbytes == ln and nbytes % 16 == 0:
                        pending.index_offsets[cid] = pos
                        pending.index_counts[cid] = nbytes // 16
                        pending.index_end = end
            elif op == OP_MESSAGE:
                loose += hdr
                loose += body
            elif op == OP_SCHEMA or op == OP_CHANNEL:
                try:
                    if op == OP_SCHEMA:
                        schema = _schema(body)
                        scan.schemas[schema.id] = schema
                    else:
                        channel = _channel(body)
                        scan.channels.setdefault(channel.id, channel)
                except (ValueError, struct.error) as err:
                    scan.problem = f'malformed record at byte {pos} (opcode 0x{op:02x}): {err}'
                    break
            scan.good_end = end
            pos = end
        if not scan.problem and (problem := flush_loose()):
            scan.problem = f'message records before byte {pos}: {problem}'
        if scan.problem:
            scan.problem_offset = pos
        return scan


# ---------------------------------------------------------------------------------------------
# In-place repair


@dataclass(frozen=True)
class FinishInfo:
    """What :func:`finish_mcap` did to a file."""

    cut_at: int
    dropped_bytes: int
    rebuilt_indexes: bool
    chunk_indexes: bool


def _rec(op: int, body: bytes) -> bytes:
    return _REC.pack(op, len(body)) + body


def _str(text: str) -> bytes:
    data = text.encode('utf-8')
    return _U32.pack(len(data)) + data


def _map(items: dict[str, str]) -> bytes:
    body = b''.join(_str(k) + _str(v) for k, v in items.items())
    return _U32.pack(len(body)) + body


def _reindex(f: Any, chunk: ChunkInfo, scan: McapScan) -> bytes:
    """Message index records of a chunk, rebuilt by walking its data."""
    f.seek(chunk.offset + 9)
    got = _decompress(f.read(chunk.length - 9), chunk.offset)
    if isinstance(got, str):  # pragma: no cover - it was validated by the scan
        msg = f'file {scan.path}: chunk at byte {chunk.offset} changed during repair'
        raise RecordError(msg)
    _, data = got
    offs, _ = _walk(data, scan)
    msgs = _messages(data, offs)
    assert not isinstance(msgs, str)
    out = bytearray()
    base = chunk.offset + chunk.length
    chunk.index_offsets.clear()
    chunk.index_counts.clear()
    for cid in sorted(set(msgs.channel_ids.tolist())):
        sel = msgs.channel_ids == cid
        entries = np.column_stack([msgs.log_times[sel], msgs.offsets[sel]]).astype('<u8')
        chunk.index_offsets[cid] = base + len(out)
        chunk.index_counts[cid] = int(sel.sum())
        out += _rec(OP_MESSAGE_INDEX, struct.pack('<HI', cid, entries.nbytes) + entries.tobytes())
    chunk.index_end = base + len(out)
    return bytes(out)


def finish_mcap(path: Path, scan: McapScan) -> FinishInfo:
    """Cut an MCAP file after its intact part and append DataEnd, summary and footer.

    Parameters
    ----------
    path : pathlib.Path
        The file; it is modified in place.
    scan : McapScan
        The result of :func:`scan_mcap` on the same, unchanged file.

    Returns
    -------
    FinishInfo
        Where the file was cut, how many bytes were dropped, whether the last chunk's message
        indexes were rebuilt and whether the summary indexes the chunks.

    Notes
    -----
    Chunk indexes are written only if every chunk has complete message indexes (the last
    chunk's are rebuilt when they were cut off) and no message lies outside chunks; otherwise
    readers fall back to a linear scan of the data section, which the statistics still
    describe.
    """
    chunks = scan.chunks
    cut = scan.good_end
    regen = None
    if chunks and not scan.data_end_found:
        last = chunks[-1]
        if not last.indexed and last.index_end == scan.good_end:
            regen = last
            cut = last.offset + last.length
    indexed = scan.loose_messages == 0 and all(c.indexed for c in chunks if c is not regen)
    try:
        f = path.open('r+b')
    except OSError as err:
        msg = f'file {path}: cannot repair it in place: {err.strerror}'
        raise RecordError(msg) from err
    with f:
        out = bytearray()
        if regen is not None:
            out += _reindex(f, regen, scan)
        if not scan.data_end_found:
            out += _rec(OP_DATA_END, _U32.pack(0))
        summary_start = cut + len(out)
        groups: list[tuple[int, int, int]] = []

        def group(opcode: int, records: list[bytes]) -> None:
            if records:
                start = cut + len(out)
                for rec in records:
                    out.extend(rec)
                groups.append((opcode, start, cut + len(out) - start))

        group(
            OP_SCHEMA,
            [
                _rec(
                    OP_SCHEMA,
                    _U16.pack(s.id)
                    + _str(s.name)
                    + _str(s.encoding)
                    + _U32.pack(len(s.data))
                    + s.data,
                )
                for s in scan.schemas.values()
            ],
        )
        group(
            OP_CHANNEL,
            [
                _rec(
                    OP_CHANNEL,
                    struct.pack('<HH', c.id, c.schema_id)
                    + _str(c.topic)
                    + _str(c.message_encoding)
                    + _map(c.metadata),
                )
                for c in scan.channels.values()
            ],
        )
        if indexed:
            records = []
            for c in chunks:
                offsets = b''.join(
                    struct.pack('<HQ', cid, off) for cid, off in sorted(c.index_offsets.items())
                )
                body = (
                    struct.pack('<QQQQ', c.start_time, c.end_time, c.offset, c.length)
                    + _U32.pack(len(offsets))
                    + offsets
                    + _U64.pack(c.index_end - c.offset - c.length)
                    + _str(c.compression)
                    + struct.pack('<QQ', c.compressed_size, c.uncompressed_size)
                )
                records.append(_rec(OP_CHUNK_INDEX, body))
            group(OP_CHUNK_INDEX, records)
        counts = b''.join(
            struct.pack('<HQ', c.id, c.count)
            for c in sorted(scan.channels.values(), key=lambda c: c.id)
        )
        stats = struct.pack(
            '<QHIIIIQQ',
            scan.message_count,
            len(scan.schemas),
            len(scan.channels),
            0,
            0,
            len(chunks),
            scan.start_time if scan.message_count else 0,
            scan.end_time,
        )
        group(OP_STATISTICS, [_rec(OP_STATISTICS, stats + _U32.pack(len(counts)) + counts)])
        offsets_start = cut + len(out)
        for opcode, start, length in groups:
            out += _rec(OP_SUMMARY_OFFSET, struct.pack('<BQQ', opcode, start, length))
        out += _rec(OP_FOOTER, struct.pack('<QQI', summary_start, offsets_start, 0))
        out += MAGIC
        f.truncate(cut)
        f.seek(cut)
        f.write(out)
        f.flush()
        os.fsync(f.fileno())
    return FinishInfo(cut, scan.size - cut, regen is not None, indexed)
