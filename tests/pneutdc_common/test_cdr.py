"""Fast CDR codec of the loop messages against rclpy's own serializer.

Fast CDR leaves its alignment padding uninitialised, so the bytes are compared field by field
(same length, and rclpy deserialises ours to a message equal to the one it serialised).
"""

from __future__ import annotations

import math

import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import FluidPressure, Imu, JointState
from std_msgs.msg import Float64

from pneutdc_common import cdr
from pneutdc_common.errors import RecordError
from pneutdc_common.ros import messages as rosnode

STAMPS = [0, 1, 999_999_999, 1_000_000_000, 1_797_000_000_123_456_789]


@pytest.mark.parametrize('frame', ['', 'b', 'payload', 'chamber', 'a' * 13])
@pytest.mark.parametrize('stamp', STAMPS)
def test_imu_bytes_equal_rclpy(frame, stamp):
    codec = cdr.ImuCodec(frame, 2.5e-11)
    raw = codec.encode(stamp, -0.0123)
    expected = rosnode.imu(stamp, frame, -0.0123, 2.5e-11)
    assert len(raw) == len(serialize_message(expected))
    msg = deserialize_message(raw, Imu)
    assert msg == expected
    assert rosnode.ns_from_stamp(msg.header.stamp) == stamp and msg.header.frame_id == frame
    assert cdr.decode_imu_z(raw) == (stamp, -0.0123)
    # decoding a message from rclpy with other contents in x/y
    m = rosnode.imu(stamp, frame, 4.5, 0.0)
    m.linear_acceleration.x = 9.0
    assert cdr.decode_imu_z(bytes(serialize_message(m))) == (stamp, 4.5)


@pytest.mark.parametrize('frame', ['', 'chamber', 'xyz12'])
@pytest.mark.parametrize('stamp', STAMPS)
def test_pressure_and_float_bytes_equal_rclpy(frame, stamp):
    raw = cdr.PressureCodec(frame, 0.0025).encode(stamp, 351000.125)
    expected = rosnode.fluid_pressure(stamp, frame, 351000.125, 0.0025)
    assert len(raw) == len(serialize_message(expected))
    assert deserialize_message(raw, FluidPressure) == expected
    assert cdr.decode_fluid_pressure(raw) == (stamp, 351000.125)
    assert deserialize_message(raw, FluidPressure).fluid_pressure == 351000.125
    assert cdr.FloatCodec.encode(2.75) == bytes(serialize_message(Float64(data=2.75)))
    assert cdr.decode_float64(bytes(serialize_message(Float64(data=-1.5)))) == -1.5


@pytest.mark.parametrize('frame', ['', 'payload', 'chamber'])
@pytest.mark.parametrize(
    'names', [('desired_pressure', 'blend'), ('a',), ('x1', 'yy', 'zzz', 'wwww'), ()]
)
def test_named_vector_bytes_equal_rclpy(frame, names):
    values = tuple(float(i) + 0.5 for i in range(len(names)))
    raw = cdr.NamedVectorCodec(frame, names).encode(12_345, values)
    expected = rosnode.named_values(12_345, frame, names, values)
    rclpy_raw = bytes(serialize_message(expected))
    assert len(raw) == len(rclpy_raw)
    # NaN != NaN, so the messages are compared as their bytes once rclpy re-serialises ours
    # (its padding is uninitialised: those bytes are masked out of the comparison)
    back = deserialize_message(raw, JointState)
    assert back.name == expected.name and list(back.position) == list(expected.position)
    assert back.header == expected.header
    for field in ('velocity', 'effort'):
        assert len(getattr(back, field)) == len(names)
        assert all(math.isnan(v) for v in getattr(back, field))
    if names:  # (Fast CDR lays out padding of its own after three empty sequences)
        assert _unpadded(raw, names) == _unpadded(rclpy_raw, names)
    assert cdr.decode_named(rclpy_raw, names) == (12_345, values)
    assert cdr.decode_named(raw, names) == (12_345, values)


def _unpadded(raw: bytes, names) -> bytes:
    """The bytes of a named vector with its alignment padding zeroed (Fast CDR leaves it)."""
    out = bytearray(raw)

    def align(pos: int, size: int) -> int:  # pos: offset in the payload (after 4 bytes)
        end = (pos + size - 1) // size * size
        out[4 + pos : 4 + end] = bytes(end - pos)
        return end

    pos = 8  # stamp
    pos += 4 + int.from_bytes(raw[4 + pos : 8 + pos], 'little')  # frame_id
    pos = align(pos, 4) + 4  # name count
    for _ in names:
        pos = align(pos, 4)
        pos += 4 + int.from_bytes(raw[4 + pos : 8 + pos], 'little')
    for _ in range(3):  # position, velocity, effort
        pos = align(pos, 4)
        count = int.from_bytes(raw[4 + pos : 8 + pos], 'little')
        pos = align(pos + 4, 8) + 8 * count
    assert 4 + pos == len(raw)
    return bytes(out)


def test_named_vector_decodes_other_orders_and_reports_missing():
    msg = JointState(name=['b', 'a'], position=[2.0, 1.0], velocity=[0.5, 0.5])
    raw = bytes(serialize_message(msg))
    assert cdr.decode_named(raw, ('a', 'b'))[1] == (1.0, 2.0)
    assert cdr.decode_named(raw, ('a', 'c')) is None
    with pytest.raises(RecordError, match='malformed'):
        cdr.decode_named(raw[:30], ('a', 'b'))
    with pytest.raises(RecordError, match='encapsulation'):
        cdr.decode_imu_z(b'\x00\x00\x00\x00' + raw[4:])
