"""Fast CDR encoding and decoding of the four message types of the 1 kHz loop.

ROS-free (``struct`` only). The nodes publish serialized bytes and subscribe with
``raw=True``: rclpy then skips building and converting Python message objects, which makes a
hop between two node processes cheaper (``benchmarks/bench_relay.py`` measures a relay chain
of sensor_msgs/Imu both ways; figures in ``docs/benchmarks.md``). rclpy deserialises the bytes
to exactly the messages :mod:`pneutdc_common.ros.messages` builds (``imu``,
``fluid_pressure``, ``named_values``; ``tests/pneutdc_common/test_cdr.py``), so any ROS 2
tool (``ros2 topic echo``, ``ros2 bag record``, rqt) sees ordinary messages. Alignment
padding is written as zeros.

Layout (plain CDR, little endian, 4-byte encapsulation header ``00 01 00 00``; every field is
aligned to its size relative to the start of the payload):

* ``std_msgs/Header``: stamp.sec (int32, payload offset 0), stamp.nanosec (uint32, 4),
  frame_id (uint32 length including the NUL at 8, characters from 12); the float64 that
  follow start at align8(12 + length).
* ``sensor_msgs/Imu``: header, orientation (4 float64), orientation_covariance (9),
  angular_velocity (3), angular_velocity_covariance (9), linear_acceleration (3),
  linear_acceleration_covariance (9).
* ``sensor_msgs/FluidPressure``: header, fluid_pressure, variance.
* ``sensor_msgs/JointState``: header, name (uint32 count; per string uint32 length,
  characters, NUL, padding to 4), position, velocity, effort (uint32 count, padding to 8,
  float64s). :class:`NamedVectorCodec` writes velocity and effort as long as position, every
  entry NaN ("not measured"), so that every CDR reader decodes the message (rosbags 0.11.9
  cannot read a JointState whose velocity and effort are empty, as rclpy writes them).
* ``std_msgs/Float64``: data at payload offset 0.
"""

from __future__ import annotations

from collections.abc import Sequence
import struct

from pneutdc_common.errors import RecordError

__all__ = [
    'FloatCodec',
    'ImuCodec',
    'NamedVectorCodec',
    'PressureCodec',
    'decode_float64',
    'decode_fluid_pressure',
    'decode_imu_z',
    'decode_named',
    'frame_prefix',
    'header_frame',
]

_ENCAPSULATION = b'\x00\x01\x00\x00'
_NS = 1_000_000_000
_HEAD = struct.Struct('<iiI')  # sec, nanosec (as int for packing), frame_id length
_STAMP = struct.Struct('<iI')
_F64 = struct.Struct('<d')
_U32 = struct.Struct('<I')
_NAN = struct.pack('<d', float('nan'))


def _align(offset: int, size: int) -> int:
    return (offset + size - 1) // size * size


def _header_bytes(frame_id: str) -> tuple[bytes, int]:
    """Payload bytes of a Header with a zero stamp, padded to 8, and their length."""
    name = frame_id.encode() + b'\x00'
    raw = b'\x00' * 8 + _U32.pack(len(name)) + name
    end = _align(len(raw), 8)
    return raw + b'\x00' * (end - len(raw)), end


def _read_header(raw: bytes, body: int) -> tuple[int, int]:
    """(stamp_ns, payload offset of the first float64 after the header).

    Raises RecordError unless ``raw`` holds the header and ``body`` bytes after it.
    """
    if raw[:4] != _ENCAPSULATION:
        raise RecordError(f'not little-endian plain CDR (encapsulation {raw[:4].hex()})')
    if len(raw) < 16:
        raise RecordError(f'message of {len(raw)} bytes is shorter than a header')
    sec, nanosec = _STAMP.unpack_from(raw, 4)
    (length,) = _U32.unpack_from(raw, 12)
    first = _align(12 + length, 8)
    if len(raw) < 4 + first + body:
        raise RecordError(f'message of {len(raw)} bytes is too short for its fields')
    return sec * _NS + nanosec, first


def header_frame(raw: bytes) -> bytes:
    """The ``header.frame_id`` of a serialized message with a header, as bytes (no NUL).

    Raises RecordError for bytes too short to hold it.

    Examples
    --------
    >>> header_frame(ImuCodec('payload', 0.0).encode(0, 0.0))
    b'payload'
    """
    if len(raw) < 16:
        raise RecordError(f'message of {len(raw)} bytes is shorter than a header')
    (length,) = _U32.unpack_from(raw, 12)
    if length < 1 or len(raw) < 16 + length:
        raise RecordError(f'message of {len(raw)} bytes is too short for its frame_id')
    return bytes(raw[16 : 15 + length])


def frame_prefix(frame_id: str) -> bytes:
    """The bytes of a header from its frame_id length on, for ``frame_id``.

    ``raw.startswith(prefix, 12)`` checks a message's frame in one call.

    Examples
    --------
    >>> ImuCodec('payload', 0.0).encode(0, 0.0).startswith(frame_prefix('payload'), 12)
    True
    """
    name = frame_id.encode() + b'\x00'
    return _U32.pack(len(name)) + name


def _stamp_fields(stamp_ns: int) -> tuple[int, int]:
    return int(stamp_ns // _NS), int(stamp_ns % _NS)


class ImuCodec:
    """sensor_msgs/Imu with only the vertical acceleration (see ``rosnode.imu``).

    Orientation and angular velocity are marked "not provided" (covariance[0] = -1), x and y
    acceleration have a variance of 1e6 (unknown), z has ``variance``.

    Examples
    --------
    >>> codec = ImuCodec('payload', 2.5e-11)
    >>> decode_imu_z(codec.encode(1_500_000_000, 0.25))
    (1500000000, 0.25)
    """

    def __init__(self, frame_id: str, variance: float) -> None:
        head, end = _header_bytes(frame_id)
        body = [0.0, 0.0, 0.0, 1.0]  # orientation x, y, z, w (Quaternion default)
        body += [-1.0] + [0.0] * 8  # orientation_covariance: not provided
        body += [0.0] * 3  # angular_velocity
        body += [-1.0] + [0.0] * 8  # angular_velocity_covariance: not provided
        body += [0.0, 0.0, 0.0]  # linear_acceleration (z patched)
        body += [1e6, 0.0, 0.0, 0.0, 1e6, 0.0, 0.0, 0.0, float(variance)]
        self._template = bytearray(_ENCAPSULATION + head + struct.pack('<37d', *body))
        self._z_offset = 4 + end + 8 * 27

    def encode(self, stamp_ns: int, accel_z: float) -> bytes:
        """Serialized message for one sample."""
        buf = self._template
        _STAMP.pack_into(buf, 4, *_stamp_fields(stamp_ns))
        _F64.pack_into(buf, self._z_offset, accel_z)
        return bytes(buf)


def decode_imu_z(raw: bytes) -> tuple[int, float]:
    """(stamp [ns], linear_acceleration.z [m/s^2]) of a serialized sensor_msgs/Imu."""
    stamp, first = _read_header(raw, 8 * 37)
    return stamp, _F64.unpack_from(raw, 4 + first + 8 * 27)[0]


class PressureCodec:
    """sensor_msgs/FluidPressure for one frame_id and variance.

    Examples
    --------
    >>> decode_fluid_pressure(PressureCodec('chamber', 0.0025).encode(7, 351000.5))
    (7, 351000.5)
    """

    def __init__(self, frame_id: str, variance: float) -> None:
        head, end = _header_bytes(frame_id)
        self._template = bytearray(_ENCAPSULATION + head + struct.pack('<2d', 0.0, variance))
        self._offset = 4 + end

    def encode(self, stamp_ns: int, pressure: float) -> bytes:
        """Serialized message for one sample (``pressure`` absolute [Pa])."""
        buf = self._template
        _STAMP.pack_into(buf, 4, *_stamp_fields(stamp_ns))
        _F64.pack_into(buf, self._offset, pressure)
        return bytes(buf)


def decode_fluid_pressure(raw: bytes) -> tuple[int, float]:
    """(stamp [ns], fluid_pressure [Pa]) of a serialized sensor_msgs/FluidPressure."""
    stamp, first = _read_header(raw, 16)
    return stamp, _F64.unpack_from(raw, 4 + first)[0]


class FloatCodec:
    """std_msgs/Float64.

    Examples
    --------
    >>> decode_float64(FloatCodec.encode(2.5))
    2.5
    """

    @staticmethod
    def encode(value: float) -> bytes:
        """Serialized message."""
        return _ENCAPSULATION + _F64.pack(value)


def decode_float64(raw: bytes) -> float:
    """``data`` of a serialized std_msgs/Float64."""
    if raw[:4] != _ENCAPSULATION or len(raw) < 12:
        raise RecordError('not a little-endian std_msgs/Float64')
    return _F64.unpack_from(raw, 4)[0]


def _names_block(names: Sequence[str], start: int) -> bytes:
    """CDR of a string sequence starting at payload offset ``start`` (4-aligned)."""
    out = bytearray(_U32.pack(len(names)))
    for n in names:
        pad = _align(start + len(out), 4) - (start + len(out))
        out += b'\x00' * pad
        data = n.encode() + b'\x00'
        out += _U32.pack(len(data)) + data
    return bytes(out)


class NamedVectorCodec:
    """sensor_msgs/JointState used as a stamped vector of named values (``position``).

    ``velocity`` and ``effort`` have as many entries as ``position``, all NaN (not
    measured): with empty sequences rosbags' deserialiser cannot read the message.

    Parameters
    ----------
    frame_id : str
        Header frame.
    names : sequence of str
        Value names, in order.

    Examples
    --------
    >>> c = NamedVectorCodec('payload', ('a', 'b'))
    >>> decode_named(c.encode(3, (1.0, 2.0)), ('a', 'b'))
    (3, (1.0, 2.0))
    """

    def __init__(self, frame_id: str, names: Sequence[str]) -> None:
        self.names = tuple(names)
        name = frame_id.encode() + b'\x00'
        head = b'\x00' * 8 + _U32.pack(len(name)) + name
        head += b'\x00' * (_align(len(head), 4) - len(head))
        block = _names_block(self.names, len(head))
        pre = head + block
        pre += b'\x00' * (_align(len(pre), 4) - len(pre))
        count = _U32.pack(len(self.names))
        pos_start = _align(len(pre) + 4, 8)
        self._prefix = _ENCAPSULATION + pre + count + b'\x00' * (pos_start - len(pre) - 4)
        self._values = struct.Struct(f'<{len(self.names)}d')
        # velocity and effort: as long as position, every entry NaN (not measured). Empty
        # sequences would be valid JointState too, but Fast CDR pads an empty float64
        # sequence's count to 8 bytes and rosbags' deserialiser (0.11.9) does not, so it could
        # not read the message ("CDR message size mismatch"). With elements both agree.
        unknown = _U32.pack(len(self.names)) + b'\x00' * 4 + _NAN * len(self.names)
        self._suffix = unknown + unknown

    def encode(self, stamp_ns: int, values: Sequence[float]) -> bytes:
        """Serialized message for one sample."""
        buf = bytearray(self._prefix)
        _STAMP.pack_into(buf, 4, *_stamp_fields(stamp_ns))
        return bytes(buf) + self._values.pack(*values) + self._suffix


def decode_named(raw: bytes, names: Sequence[str]) -> tuple[int, tuple[float, ...]] | None:
    """(stamp [ns], values of ``names``) of a named-vector JointState, None if one is missing.

    Raises
    ------
    RecordError
        For bytes that are not a well-formed little-endian JointState.
    """
    if raw[:4] != _ENCAPSULATION:
        raise RecordError(f'not little-endian plain CDR (encapsulation {raw[:4].hex()})')
    if len(raw) < 16:
        raise RecordError(f'message of {len(raw)} bytes is shorter than a header')
    try:
        sec, nanosec = _STAMP.unpack_from(raw, 4)
        (length,) = _U32.unpack_from(raw, 12)
        pos = 4 + _align(12 + length, 4)
        (count,) = _U32.unpack_from(raw, pos)
        pos += 4
        found = []
        for _ in range(count):
            pos = 4 + _align(pos - 4, 4)
            (n,) = _U32.unpack_from(raw, pos)
            found.append(raw[pos + 4 : pos + 3 + n].decode())
            pos += 4 + n
        pos = 4 + _align(pos - 4, 4)
        (npos,) = _U32.unpack_from(raw, pos)
        pos = 4 + _align(pos + 4 - 4, 8)
        values = struct.unpack_from(f'<{npos}d', raw, pos)
    except (struct.error, UnicodeDecodeError) as exc:
        raise RecordError(f'malformed sensor_msgs/JointState: {exc}') from None
    if tuple(found) == tuple(names) and npos == len(names):
        return sec * _NS + nanosec, tuple(values)
    lookup = dict(zip(found, values, strict=False))
    try:
        return sec * _NS + nanosec, tuple(lookup[n] for n in names)
    except KeyError:
        return None
