"""Property-based tests of the node boundary: CDR codecs, stamp pairing, parameter checks.

hypothesis draws random messages, streams and values; each property names the broken
implementation it catches.

* The CDR codecs against rclpy's serializer on random stamps (the whole int32 second range),
  frame ids and names of random length with non-ASCII characters, and values including
  infinities, NaN, -0.0 and subnormals.
* :class:`~pneutdc_common.samples.StampPairer` on random two-channel streams with gaps,
  duplicates, reordering, skew and bad values: nothing is delivered twice, stamps only go
  forward, held and filled samples are what they say, and the counters add up.
* :meth:`~pneutdc_common.paramspec.ParamSpec.validate` on random values of every type.
"""

from __future__ import annotations

import math
import struct

from builtin_interfaces.msg import Time
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import FluidPressure, Imu, JointState
from std_msgs.msg import Float64, Header

from pneutdc_common import cdr
from pneutdc_common.errors import ParameterError, RecordError
from pneutdc_common.paramspec import ParamSpec
from pneutdc_common.samples import StampPairer

#: Derandomised: every run draws the same examples, so the suite passes or fails the same way.
FAST = settings(
    max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
NS = 1_000_000_000

stamps = st.integers(min_value=-(2**31) * NS, max_value=(2**31 - 1) * NS + NS - 1)
#: ROS strings: any Unicode but NUL and surrogates (not encodable), of random length.
texts = st.text(st.characters(exclude_categories=('Cs',), exclude_characters='\x00'), max_size=40)
#: Every float64, NaN and the infinities included.
anything = st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True)


def bits(x: float) -> bytes:
    return struct.pack('<d', x)


def header(stamp_ns: int, frame: str) -> Header:
    sec, nanosec = divmod(stamp_ns, NS)
    return Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=frame)


def stamp_of(h: Header) -> int:
    return h.stamp.sec * NS + h.stamp.nanosec


@FAST
@given(stamp=stamps, frame=texts, z=anything, variance=anything, x=anything)
def test_imu_codec_agrees_with_rclpy(stamp, frame, z, variance, x):
    # Catches a wrong field offset, frame-id length (bytes, not characters) or stamp split.
    raw = cdr.ImuCodec(frame, variance).encode(stamp, z)
    msg = deserialize_message(raw, Imu)
    assert stamp_of(msg.header) == stamp and msg.header.frame_id == frame
    assert bits(msg.linear_acceleration.z) == bits(z)
    assert bits(msg.linear_acceleration_covariance[8]) == bits(variance)
    assert (msg.linear_acceleration.x, msg.linear_acceleration.y) == (0.0, 0.0)
    assert msg.orientation_covariance[0] == msg.angular_velocity_covariance[0] == -1.0
    assert msg.orientation.w == 1.0
    assert len(raw) == len(serialize_message(msg))
    theirs = Imu(header=header(stamp, frame))
    theirs.linear_acceleration.x, theirs.linear_acceleration.z = x, z
    got_stamp, got_z = cdr.decode_imu_z(bytes(serialize_message(theirs)))
    assert got_stamp == stamp and bits(got_z) == bits(z)


@FAST
@given(stamp=stamps, frame=texts, p=anything, variance=anything)
def test_pressure_and_float_codecs_agree_with_rclpy(stamp, frame, p, variance):
    # Catches the pressure read from the variance slot, or a header misread for long frames.
    raw = cdr.PressureCodec(frame, variance).encode(stamp, p)
    msg = deserialize_message(raw, FluidPressure)
    assert stamp_of(msg.header) == stamp and msg.header.frame_id == frame
    assert bits(msg.fluid_pressure) == bits(p) and bits(msg.variance) == bits(variance)
    assert len(raw) == len(serialize_message(msg))
    theirs = FluidPressure(header=header(stamp, frame), fluid_pressure=p, variance=1.0)
    got_stamp, got_p = cdr.decode_fluid_pressure(bytes(serialize_message(theirs)))
    assert got_stamp == stamp and bits(got_p) == bits(p)
    assert cdr.FloatCodec.encode(p) == bytes(serialize_message(Float64(data=p)))
    assert bits(cdr.decode_float64(bytes(serialize_message(Float64(data=p))))) == bits(p)


@FAST
@given(
    stamp=stamps,
    frame=texts,
    named=st.lists(st.tuples(texts, anything), max_size=6, unique_by=lambda nv: nv[0]),
    order=st.randoms(use_true_random=False),
)
def test_named_vector_codec_agrees_with_rclpy(stamp, frame, named, order):
    # Catches misaligned name strings (lengths not a multiple of 4, multi-byte characters),
    # a wrong position offset, or a lookup that returns values in the message's order.
    names = tuple(n for n, _ in named)
    values = tuple(v for _, v in named)
    raw = cdr.NamedVectorCodec(frame, names).encode(stamp, values)
    msg = deserialize_message(raw, JointState)
    assert stamp_of(msg.header) == stamp and msg.header.frame_id == frame
    assert tuple(msg.name) == names and [bits(v) for v in msg.position] == list(map(bits, values))
    # velocity and effort as long as position, all NaN: rosbags and PlotJuggler read a
    # JointState whose three arrays have the same length (issue 11)
    n = len(names)
    assert len(msg.velocity) == len(msg.effort) == n
    assert all(math.isnan(v) for v in [*msg.velocity, *msg.effort])
    assert len(raw) == len(serialize_message(msg))
    # rclpy's bytes, names in another order and one more value: read by name
    extra = 'extra \u00e9'
    while extra in names:
        extra += '_'
    shuffled = [*named, (extra, 1.5)]
    order.shuffle(shuffled)
    theirs = JointState(
        header=header(stamp, frame),
        name=[n for n, _ in shuffled],
        position=[v for _, v in shuffled],
        velocity=[0.25] * len(shuffled),
    )
    got = cdr.decode_named(bytes(serialize_message(theirs)), names)
    assert (
        got is not None and got[0] == stamp and list(map(bits, got[1])) == list(map(bits, values))
    )
    assert cdr.decode_named(bytes(serialize_message(theirs)), (*names, extra + '!')) is None


@FAST
@given(stamp=stamps, frame=texts, value=anything, cut=st.integers(min_value=0, max_value=400))
def test_a_truncated_message_is_refused_never_misread(stamp, frame, value, cut):
    # Catches a decoder that reads past the end (struct.error) or returns garbage from a prefix.
    for raw, decode in (
        (cdr.ImuCodec(frame, 1.0).encode(stamp, value), cdr.decode_imu_z),
        (cdr.PressureCodec(frame, 1.0).encode(stamp, value), cdr.decode_fluid_pressure),
    ):
        with pytest.raises(RecordError):
            decode(raw[: min(cut, len(raw) - 1)])
    # a JointState cut after its positions still reads right; cut earlier, it is refused
    raw = cdr.NamedVectorCodec(frame, ('a',)).encode(stamp, (value,))
    try:
        got = cdr.decode_named(raw[: min(cut, len(raw) - 1)], ('a',))
    except RecordError:
        return
    assert got is not None and got[0] == stamp and bits(got[1][0]) == bits(value)


# -- StampPairer on random streams -------------------------------------------------------------

CHANNELS = ('accel', 'pressure')
PERIOD = 1000


@st.composite
def streams(draw):
    """Messages (channel, stamp, value) of two channels with gaps, duplicates, reordering,
    skew (a constant stamp offset, sometimes not a whole number of periods) and bad values."""
    n = draw(st.integers(min_value=1, max_value=120))
    offset = draw(st.sampled_from([0, 7 * PERIOD, 3 * PERIOD + 400, -2 * PERIOD + 700]))
    msgs = []
    for ch in CHANNELS:
        for k in range(n):
            if draw(st.integers(0, 9)) == 0:
                continue  # a lost message (a gap)
            value = float(k) + (0.25 if ch == 'pressure' else 0.0)
            if draw(st.integers(0, 29)) == 0:
                value = draw(st.sampled_from([math.nan, math.inf, 2e6]))
            msgs.append((ch, offset + k * PERIOD, value, draw(st.integers(0, 1))))
            if draw(st.integers(0, 14)) == 0:
                msgs.append((ch, offset + k * PERIOD, -1.0, 2))  # a duplicate stamp
        if draw(st.booleans()):
            drop = draw(st.integers(0, n))  # a longer outage of one channel
            length = draw(st.integers(0, 30))
            msgs = [
                m
                for m in msgs
                if m[0] != ch or not drop <= (m[1] - offset) // PERIOD < drop + length
            ]
    # interleave the channels and reorder locally (a later message overtakes an earlier one)
    msgs.sort(key=lambda m: (m[1], m[3]))
    for _ in range(draw(st.integers(0, 10))):
        if len(msgs) > 1:
            i = draw(st.integers(0, len(msgs) - 2))
            j = min(len(msgs) - 1, i + draw(st.integers(1, 4)))
            msgs[i], msgs[j] = msgs[j], msgs[i]
    return [m[:3] for m in msgs]


@settings(max_examples=80, deadline=None, derandomize=True)
@given(msgs=streams(), max_fill=st.sampled_from([0, 3, 20]), max_pending=st.sampled_from([2, 50]))
def test_stamp_pairer_invariants_on_random_streams(msgs, max_fill, max_pending):
    # Catches a pairer that delivers a stamp twice or out of order, fills or holds the wrong
    # values, drops a message without counting it, or miscounts what it delivered.
    pairer = StampPairer(
        CHANNELS,
        PERIOD,
        limits={'accel': 1e6, 'pressure': 1e6},
        max_fill=max_fill,
        max_pending=max_pending,
    )
    out = []
    taken: dict[tuple[str, int], float] = {}  # the value last accepted for each stamp
    for ch, stamp, value in msgs:
        before = sum(pairer.counters.accepted.values())
        out += pairer.push(ch, stamp, (value,))
        if sum(pairer.counters.accepted.values()) > before:
            # a stamp is taken again only if its first message went out with an unpairable
            # first sample (dropped, never delivered)
            assert (ch, stamp) not in taken or all(s.stamp != stamp for s in out)
            taken[(ch, stamp)] = value
    out += pairer.flush()
    c = pairer.counters
    stamps_out = [s.stamp for s in out]
    assert stamps_out == sorted(set(stamps_out)), 'delivered twice or out of order'
    assert c.delivered == len(out)
    assert c.filled == sum(s.fill for s in out)
    assert c.held_channels == sum(len(s.held) for s in out if not s.fill)
    previous = None
    for s in out:
        assert tuple(s.values) == CHANNELS and all(len(v) == 1 for v in s.values.values())
        assert all(math.isfinite(v[0]) and abs(v[0]) <= 1e6 for v in s.values.values())
        if s.fill:
            assert s.held == CHANNELS and previous is not None
            assert s.values == previous.values and s.stamp == previous.stamp + PERIOD
        else:
            for ch in CHANNELS:
                if ch in s.held:
                    assert previous is not None and s.values[ch] == previous.values[ch]
                else:
                    assert s.values[ch] == (taken[(ch, s.stamp)],)
            if previous is not None and not previous.fill:
                steps = round((s.stamp - previous.stamp) / PERIOD)
                assert steps == 1 or steps - 1 > max_fill, 'a short gap left unfilled'
        previous = s
    # every accepted message went out in a sample, or was the only one of a dropped sample
    delivered = sum(len(CHANNELS) - len(s.held) for s in out if not s.fill)
    assert sum(c.accepted.values()) == delivered + c.unpaired
    pushes = len(msgs)
    refused = c.rejected()
    assert sum(c.accepted.values()) + refused == pushes, 'a message neither taken nor counted'


# -- ParamSpec.validate on random values -----------------------------------------------------


values = st.one_of(
    st.booleans(), st.integers(-(10**6), 10**6), st.floats(allow_nan=True), texts, st.none()
)


@FAST
@given(value=values)
def test_bool_parameter_takes_only_bools(value):
    # Catches an int 1/0 or a string 'true' taken for a bool.
    spec = ParamSpec('enabled', False, 'on')
    if isinstance(value, bool):
        assert spec.validate(value) is value
    else:
        with pytest.raises(ParameterError, match="'enabled'"):
            spec.validate(value)


@FAST
@given(value=values, low=st.integers(-100, 0), span=st.integers(0, 200))
def test_int_parameter_takes_whole_numbers_in_range_and_never_a_bool(value, low, span):
    # Catches True accepted as 1, 2.5 truncated to 2, or an inclusive bound made exclusive.
    spec = ParamSpec('count', low, 'n', low=low, high=low + span)
    ok = (
        not isinstance(value, bool)
        and isinstance(value, int | float)
        and math.isfinite(value)
        and float(value).is_integer()
        and low <= value <= low + span
    )
    if ok:
        got = spec.validate(value)
        assert type(got) is int and got == value
    else:
        with pytest.raises(ParameterError, match="'count'"):
            spec.validate(value)


@FAST
@given(value=values, low=st.floats(-1e3, 0.0), span=st.floats(0.0, 1e3))
def test_float_parameter_takes_finite_numbers_in_range_and_never_a_bool(value, low, span):
    # Catches NaN passing a range check (comparisons with NaN are False), inf, or True as 1.0.
    spec = ParamSpec('gain', float(low), 'Pa', low=low, high=low + span)
    ok = (
        not isinstance(value, bool)
        and isinstance(value, int | float)
        and math.isfinite(value)
        and low <= value <= low + span
    )
    if ok:
        got = spec.validate(value)
        assert type(got) is float and got == value
    else:
        with pytest.raises(ParameterError, match="'gain'"):
            spec.validate(value)


@FAST
@given(value=values, choices=st.lists(texts, min_size=0, max_size=4, unique=True))
def test_text_parameter_takes_text_among_its_choices(value, choices):
    # Catches a number taken for text, or a value outside the choices accepted.
    spec = ParamSpec('mode', choices[0] if choices else '', 'm', choices=tuple(choices))
    ok = isinstance(value, str) and (not choices or value in choices)
    if ok:
        assert spec.validate(value) == value
    else:
        with pytest.raises(ParameterError, match="'mode'"):
            spec.validate(value)
