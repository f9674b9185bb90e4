"""Vectorised CDR decoding of the few fixed-layout messages pneutdc records.

A rosbag2 message is stored as CDR: a 4-byte encapsulation header (``00 01 00 00`` for
little-endian plain CDR) followed by the payload, whose fields are aligned to their own size
*relative to the start of the payload*. For the messages read here the layout is:

- ``std_msgs/msg/Header`` first: ``stamp.sec`` (int32, payload offset 0), ``stamp.nanosec``
  (uint32, 4), ``frame_id`` (uint32 length including the terminating NUL at 8, then the
  characters from 12). Every float64 that follows starts at ``align8(12 + len)``.
- ``sensor_msgs/msg/Imu``: 4 + 9 + 3 + 9 + 3 + 9 float64 after the header; linear
  acceleration x, y, z are the float64 number 25, 26, 27 (offsets 200, 208, 216).
- ``sensor_msgs/msg/FluidPressure``: ``fluid_pressure`` and ``variance`` after the header.
- ``std_msgs/msg/Float64``: ``data`` at payload offset 0.
- ``sensor_msgs/msg/JointState``: header, ``name`` (uint32 count, then per string a uint32
  length, the characters and padding to 4), ``position`` (uint32 count, float64 elements
  aligned to 8), ``velocity``, ``effort``.
- ``std_msgs/msg/Float64MultiArray``: ``layout.dim`` (uint32 count; per dimension a label
  string, ``size`` and ``stride`` uint32), ``layout.data_offset`` (uint32), ``data`` (uint32
  count, float64 elements aligned to 8).
- ``std_msgs/msg/Bool``: ``data`` (one byte) at payload offset 0.
- ``diagnostic_msgs/msg/DiagnosticArray``: no fast path (a few messages a second); every
  message is deserialised.

All messages of a batch are decoded at once with numpy gathers from one byte buffer. Any
message that does not match the expected layout exactly (big-endian CDR, lengths that do not
add up, a missing NUL terminator, a joint list that differs from the first message's) is
decoded with rosbags' deserialiser instead, so odd messages are never misread.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
import math
from typing import Any

import numpy as np

from pneutdc_common.errors import ConfigurationError, RecordError

__all__ = [
    'SELECTOR_HELP',
    'DecodedBatch',
    'FieldSelector',
    'decode',
    'parse_selector',
]

IMU = 'sensor_msgs/msg/Imu'
FLUID_PRESSURE = 'sensor_msgs/msg/FluidPressure'
FLOAT64 = 'std_msgs/msg/Float64'
JOINT_STATE = 'sensor_msgs/msg/JointState'
FLOAT64_ARRAY = 'std_msgs/msg/Float64MultiArray'
BOOL = 'std_msgs/msg/Bool'
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'

#: Human-readable list of the selectors :func:`parse_selector` accepts.
SELECTOR_HELP = (
    "'linear_acceleration.x|y|z' or 'imu.x|y|z' (sensor_msgs/msg/Imu), "
    "'fluid_pressure' (sensor_msgs/msg/FluidPressure), 'data' or 'float64' "
    "(std_msgs/msg/Float64), 'position[<name>]', 'position[<index>]' or 'joint:<name>' "
    "(sensor_msgs/msg/JointState), 'data[<index>]' (std_msgs/msg/Float64MultiArray), "
    "'bool' (std_msgs/msg/Bool, 0 or 1), 'diagnostic:<status>:<key>' "
    '(diagnostic_msgs/msg/DiagnosticArray: the value of <key> in the status whose name ends '
    'with <status>)'
)

# float64 count of the Imu body before linear_acceleration: orientation (4),
# orientation_covariance (9), angular_velocity (3), angular_velocity_covariance (9).
_IMU_LINACC = 8 * (4 + 9 + 3 + 9)
_IMU_BODY = 8 * (4 + 9 + 3 + 9 + 3 + 9)
_AXES = {'x': 0, 'y': 8, 'z': 16}

_R4 = np.arange(4, dtype=np.int64)
_R8 = np.arange(8, dtype=np.int64)


@dataclass(frozen=True)
class FieldSelector:
    """Which number to take from each message of a topic.

    Parameters
    ----------
    text : str
        The selector as the user wrote it (``'imu.z'``, ``'joint:lift'``...).
    msgtype : str
        The ROS 2 message type the selector applies to.
    has_header : bool
        Whether the message starts with a ``std_msgs/msg/Header``.
    offset : int
        Byte offset of the float64 from the first 8-aligned float64 after the header (or
        from the payload start without header); unused for joints.
    body_size : int
        Bytes of the fixed part after the header; unused for joints.
    joint : str
        Joint name for ``joint:<name>`` and ``position[<name>]`` selectors, else ``''``.
    index : int
        Element index for ``position[<index>]`` and ``data[<index>]`` selectors, else -1.
    width : int
        Bytes of the value: 8 (float64) or 1 (bool).
    status, key : str
        Status name suffix and key of a ``diagnostic:<status>:<key>`` selector.
    """

    text: str
    msgtype: str
    has_header: bool
    offset: int = 0
    body_size: int = 0
    joint: str = ''
    index: int = -1
    width: int = 8
    status: str = ''
    key: str = ''

    @property
    def by_element(self) -> bool:
        """Whether the value is an element of a sequence (JointState or Float64MultiArray)."""
        return self.msgtype in (JOINT_STATE, FLOAT64_ARRAY)

    @property
    def element(self) -> str:
        """The element a sequence selector names, for messages (``'lift'``, ``'#2'``)."""
        return self.joint if self.joint else f'#{self.index}'

    def value_of(self, msg: Any) -> float:
        """Return the selected number of a deserialised message (slow path).

        Parameters
        ----------
        msg : object
            A message object from rosbags' ``deserialize_cdr``.

        Returns
        -------
        float
            The selected value; NaN when a joint is absent from the message or has no
            position entry.
        """
        if self.msgtype == IMU:
            return float(getattr(msg.linear_acceleration, self.text[-1]))
        if self.msgtype == FLUID_PRESSURE:
            return float(msg.fluid_pressure)
        if self.msgtype == FLOAT64:
            return float(msg.data)
        if self.msgtype == BOOL:
            return 1.0 if msg.data else 0.0
        if self.msgtype == FLOAT64_ARRAY:
            return float(msg.data[self.index]) if self.index < len(msg.data) else math.nan
        if self.msgtype == DIAGNOSTIC_ARRAY:
            return self._diagnostic_value(msg)
        if self.index >= 0:
            k = self.index
        else:
            names = list(msg.name)
            if self.joint not in names:
                return math.nan
            k = names.index(self.joint)
        return float(msg.position[k]) if k < len(msg.position) else math.nan

    def _diagnostic_value(self, msg: Any) -> float:
        for st in msg.status:
            name = str(st.name)
            if name == self.status or name.endswith(f': {self.status}'):
                for kv in st.values:
                    if kv.key == self.key:
                        try:
                            return float(kv.value)
                        except ValueError:
                            return math.nan
        return math.nan


def parse_selector(text: str) -> FieldSelector:
    """Parse a field selector.

    Parameters
    ----------
    text : str
        One of :data:`SELECTOR_HELP`: ``'linear_acceleration.z'`` (or ``'imu.z'``; also x,
        y), ``'fluid_pressure'``, ``'data'`` (or ``'float64'``), ``'position[<name>]'``,
        ``'position[<index>]'`` (or ``'joint:<name>'``), ``'data[<index>]'``, ``'bool'``,
        ``'diagnostic:<status>:<key>'``.

    Returns
    -------
    FieldSelector
        The parsed selector.

    Raises
    ------
    ConfigurationError
        If the selector is not one of the above.

    Examples
    --------
    >>> parse_selector('imu.z').msgtype
    'sensor_msgs/msg/Imu'
    >>> parse_selector('joint:lift').joint
    'lift'
    >>> parse_selector('position[2]').index, parse_selector('data[3]').msgtype
    (2, 'std_msgs/msg/Float64MultiArray')
    """
    if not isinstance(text, str):
        msg = f'field selector must be a string, got {text!r}; known selectors: {SELECTOR_HELP}'
        raise ConfigurationError(msg)
    for prefix in ('imu.', 'linear_acceleration.'):
        if text.startswith(prefix) and text[len(prefix) :] in _AXES:
            axis = _AXES[text[len(prefix) :]]
            return FieldSelector(text, IMU, True, _IMU_LINACC + axis, _IMU_BODY)
    if text == 'fluid_pressure':
        return FieldSelector(text, FLUID_PRESSURE, True, 0, 16)
    if text in ('float64', 'data'):
        return FieldSelector(text, FLOAT64, False, 0, 8)
    if text == 'bool':
        return FieldSelector(text, BOOL, False, 0, 1, width=1)
    if text.startswith('joint:') and len(text) > len('joint:'):
        return FieldSelector(text, JOINT_STATE, True, joint=text[len('joint:') :])
    for prefix, msgtype in (('position[', JOINT_STATE), ('data[', FLOAT64_ARRAY)):
        if text.startswith(prefix) and text.endswith(']') and len(text) > len(prefix) + 1:
            inner = text[len(prefix) : -1]
            if inner.isdigit():
                return FieldSelector(text, msgtype, msgtype == JOINT_STATE, index=int(inner))
            if msgtype == JOINT_STATE:
                return FieldSelector(text, msgtype, True, joint=inner)
            msg = f'{text!r}: a Float64MultiArray element is selected by index, data[<index>]'
            raise ConfigurationError(msg)
    parts = text.split(':')
    if len(parts) == 3 and parts[0] == 'diagnostic' and parts[1] and parts[2]:
        return FieldSelector(text, DIAGNOSTIC_ARRAY, True, status=parts[1], key=parts[2])
    msg = f'unknown field selector {text!r}; known selectors: {SELECTOR_HELP}'
    raise ConfigurationError(msg)


@dataclass(frozen=True)
class DecodedBatch:
    """Values decoded from one batch of messages of one topic.

    Attributes
    ----------
    stamp_ns : numpy.ndarray or None
        Header stamps in ns (int64), None for messages without header.
    values : numpy.ndarray
        Selected float64 values.
    fallback : int
        How many messages needed rosbags' deserialiser.
    undecodable : int
        Messages dropped because neither path could decode them (``skip_undecodable``).
    keep : numpy.ndarray or None
        Mask of the batch's messages that were kept (None: all).
    """

    stamp_ns: np.ndarray | None
    values: np.ndarray
    fallback: int
    undecodable: int = 0
    keep: np.ndarray | None = None


def _gather(buf: np.ndarray, pos: np.ndarray, dtype: str) -> np.ndarray:
    """Read one little-endian scalar per message at byte positions ``pos``."""
    width = np.dtype(dtype).itemsize
    if width == 1:
        return buf[pos].astype(np.float64)
    idx = pos[:, None] + (_R4 if width == 4 else _R8)
    return np.ascontiguousarray(buf[idx]).view(dtype).reshape(-1)


def _header(
    buf: np.ndarray, start: np.ndarray, length: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Decode the CDR header and stamp; return (ok, safe start, stamp_ns, frame_id length)."""
    ok = length >= 16
    s = np.where(ok, start, 0)
    ok &= (buf[s] == 0) & (buf[s + 1] == 1)
    s = np.where(ok, s, 0)
    sec = _gather(buf, s + 4, '<i4').astype(np.int64)
    nsec = _gather(buf, s + 8, '<u4').astype(np.int64)
    flen = _gather(buf, s + 12, '<u4').astype(np.int64)
    ok &= (flen >= 1) & (16 + flen <= length)
    s = np.where(ok, s, 0)
    flen = np.where(ok, flen, 1)
    ok &= buf[s + 15 + flen] == 0
    return ok, np.where(ok, s, 0), sec * 1_000_000_000 + nsec, flen


def _decode_fixed(
    buf: np.ndarray, start: np.ndarray, length: np.ndarray, sel: FieldSelector
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """Fast path for Imu, FluidPressure and Float64; return (ok, stamp_ns, values)."""
    if sel.has_header:
        ok, s, stamp, flen = _header(buf, start, length)
        body = 4 + ((12 + flen + 7) & ~7)
    else:
        ok = length >= 4
        s = np.where(ok, start, 0)
        ok &= (buf[s] == 0) & (buf[s + 1] == 1)
        stamp = None
        body = np.full(start.shape, 4, dtype=np.int64)
    need = body + sel.body_size
    ok &= (length >= need) & (length <= need + 7)
    s = np.where(ok, s, 0)
    dtype = '<f8' if sel.width == 8 else 'u1'
    values = _gather(buf, np.where(ok, s + body + sel.offset, 0), dtype)
    if sel.width == 1:
        values = (values != 0).astype(np.float64)
    return ok, stamp, values


def _joint_layout(raw: bytes, sel: FieldSelector) -> tuple[int, int, int] | None:
    """Parse one JointState in Python: (names start, names end, value offset) or None.

    ``names start``..``names end`` (raw offsets) span the name list and the position count;
    the value offset is the raw offset of ``position[k]`` for ``name[k] == sel.joint`` (or
    ``k == sel.index``), or -1 if the message has no such position. None if the message is
    malformed.
    """
    try:
        flen = int.from_bytes(raw[12:16], 'little')
        p = 12 + flen  # payload offset after frame_id
        p = (p + 3) & ~3
        names_start = 4 + p
        count = int.from_bytes(raw[4 + p : 8 + p], 'little')
        if count > len(raw) // 8:
            return None
        p += 4
        names = []
        for _ in range(count):
            p = (p + 3) & ~3
            n = int.from_bytes(raw[4 + p : 8 + p], 'little')
            if n < 1 or 8 + p + n > len(raw):
                return None
            names.append(raw[8 + p : 8 + p + n - 1].decode('utf-8'))
            p += 4 + n
        p = (p + 3) & ~3
        npos = int.from_bytes(raw[4 + p : 8 + p], 'little')
        p += 4
        names_end = 4 + p
        data = (p + 7) & ~7
    except UnicodeDecodeError:
        return None
    if names_end > len(raw):
        return None
    k = sel.index if sel.index >= 0 else (names.index(sel.joint) if sel.joint in names else -1)
    if k < 0 or k >= npos:
        return names_start, names_end, -1
    value_at = 4 + data + 8 * k
    if value_at + 8 > len(raw):
        return None
    return names_start, names_end, value_at


#: Distinct name lists (per frame_id length) decoded on the fast path before giving up.
_MAX_JOINT_LAYOUTS = 8


def _array_layout(raw: bytes, sel: FieldSelector) -> tuple[int, int, int] | None:
    """Parse one Float64MultiArray: (layout start, data count end, value offset) or None.

    Like :func:`_joint_layout`: the raw bytes from 4 to the end of the ``data`` count hold
    the layout and the element count; the value offset is -1 without element ``sel.index``.
    """
    try:
        p = 0  # payload offset
        count = int.from_bytes(raw[4:8], 'little')
        if count > len(raw) // 12:
            return None
        p = 4
        for _ in range(count):
            p = (p + 3) & ~3
            n = int.from_bytes(raw[4 + p : 8 + p], 'little')
            if n < 1 or 8 + p + n > len(raw):
                return None
            p += 4 + n
            p = (p + 3) & ~3
            p += 8  # size, stride
        p = (p + 3) & ~3
        p += 4  # data_offset
        ndata = int.from_bytes(raw[4 + p : 8 + p], 'little')
        p += 4
    except (IndexError, ValueError):
        return None
    end = 4 + p
    if end > len(raw):
        return None
    if sel.index >= ndata:
        return 4, end, -1
    value_at = 4 + ((p + 7) & ~7) + 8 * sel.index
    if value_at + 8 > len(raw):
        return None
    return 4, end, value_at


def _decode_joint(
    buf: np.ndarray, start: np.ndarray, length: np.ndarray, sel: FieldSelector
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """Fast path for JointState and Float64MultiArray: messages laid out as a reference's.

    JointState messages are grouped by frame_id length; in each group the first message not
    yet decoded serves as reference, and every message whose name list and position count
    are byte-identical to it shares its layout (for Float64MultiArray: its layout and data
    count). Up to :data:`_MAX_JOINT_LAYOUTS` references are tried per group; the rest goes to
    the slow path.
    """
    layout_of = _joint_layout
    stamp: np.ndarray | None
    if sel.msgtype == FLOAT64_ARRAY:
        layout_of = _array_layout
        ok = length >= 12
        s = np.where(ok, start, 0)
        ok &= (buf[s] == 0) & (buf[s + 1] == 1)
        s = np.where(ok, s, 0)
        stamp, flen = None, np.zeros(start.shape, dtype=np.int64)
    else:
        ok, s, stamp, flen = _header(buf, start, length)
    values = np.full(start.shape, np.nan)
    good = np.zeros(start.shape, dtype=bool)
    for fl in np.unique(flen[ok]):
        rest = np.flatnonzero(ok & (flen == fl))
        for _ in range(_MAX_JOINT_LAYOUTS):
            if rest.size == 0:
                break
            first = int(rest[0])
            layout = layout_of(bytes(buf[s[first] : s[first] + length[first]]), sel)
            if layout is None:
                rest = rest[1:]
                continue
            names_start, names_end, value_at = layout
            ref = s[first]
            pattern = buf[ref + names_start : ref + names_end]
            need = max(names_end, value_at + 8)
            fits = length[rest] >= need
            gs = np.where(fits, s[rest], ref)
            same = (buf[gs[:, None] + names_start + np.arange(pattern.size)] == pattern).all(1)
            same &= fits
            idx = rest[same]
            if value_at >= 0:
                values[idx] = _gather(buf, s[idx] + value_at, '<f8')
            good[idx] = True
            rest = rest[~same]
    return good, stamp, values


def decode(
    buf: np.ndarray,
    start: np.ndarray,
    length: np.ndarray,
    sel: FieldSelector,
    deserialize: Callable[[bytes, str], Any],
    describe: Callable[[int], str],
    skip_undecodable: bool = False,
) -> DecodedBatch:
    """Decode the selected field of many CDR messages stored in one buffer.

    Parameters
    ----------
    buf : numpy.ndarray
        uint8 buffer holding the serialised messages.
    start, length : numpy.ndarray
        int64 byte offset and length of each message in ``buf`` (encapsulation header
        included).
    sel : FieldSelector
        What to extract.
    deserialize : callable
        ``deserialize(raw, msgtype)`` returning a message object (rosbags' typestore
        ``deserialize_cdr``), used for messages the fast path does not accept.
    describe : callable
        ``describe(i)`` returns a description of message ``i`` for error messages.
    skip_undecodable : bool
        Drop (and count in ``undecodable``) a message neither path can decode, instead of
        raising: a bag of a live graph may hold bytes someone published that are not a
        message of the topic's type.

    Returns
    -------
    DecodedBatch
        Stamps (None without header), values and the number of slow-path messages.

    Raises
    ------
    RecordError
        If a message cannot be decoded by either path.
    """
    start = np.asarray(start, dtype=np.int64)
    length = np.asarray(length, dtype=np.int64)
    if start.size == 0:
        empty = np.zeros(0, dtype=np.int64)
        return DecodedBatch(empty if sel.has_header else None, np.zeros(0), 0)
    stamp: np.ndarray | None
    if sel.by_element:
        ok, stamp, values = _decode_joint(buf, start, length, sel)
    elif sel.msgtype == DIAGNOSTIC_ARRAY:  # a few messages a second: the slow path only
        ok = np.zeros(start.shape, dtype=bool)
        stamp, values = np.zeros(start.shape, dtype=np.int64), np.full(start.shape, np.nan)
    else:
        ok, stamp, values = _decode_fixed(buf, start, length, sel)
    bad = np.flatnonzero(~ok)
    keep = None
    if bad.size:
        values = values.copy()
        stamp = None if stamp is None else stamp.copy()
        for i in bad:
            raw = bytes(buf[start[i] : start[i] + length[i]])
            try:
                msg = deserialize(raw, sel.msgtype)
                value = sel.value_of(msg)
            except Exception as err:
                if not skip_undecodable:
                    text = f'{describe(int(i))} cannot be decoded as {sel.msgtype}: {err}'
                    raise RecordError(text) from err
                keep = np.ones(values.size, bool) if keep is None else keep
                keep[i] = False
                continue
            values[i] = value
            if stamp is not None:
                st = msg.header.stamp
                stamp[i] = int(st.sec) * 1_000_000_000 + int(st.nanosec)
    if keep is not None:
        dropped = int((~keep).sum())
        return DecodedBatch(
            None if stamp is None else stamp[keep],
            values[keep],
            int(bad.size) - dropped,
            dropped,
            keep,
        )
    return DecodedBatch(stamp, values, int(bad.size))
