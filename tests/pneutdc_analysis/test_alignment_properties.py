"""Property-based tests of :func:`pneutdc_analysis.alignment.align` on random streams.

Two streams with gaps, duplicates, reordering (backward steps) and skew (an offset between
their clocks, and jitter) are aligned and compared with a brute-force reference of the
documented rule: each stream sorted, repeated times dropped, each base sample paired with its
nearest payload sample within the tolerance, each payload sample at most once (the nearest
base sample wins).
"""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from pneutdc_analysis.alignment import align
from pneutdc_analysis.bags.reader import Series
from pneutdc_common.errors import ParameterError, RecordError

PERIOD = 1e-3
PERIOD_NS = 1_000_000


@st.composite
def stream(draw, skew_ns: int):
    n = draw(st.integers(min_value=0, max_value=60))
    t = []
    for k in range(n):
        if draw(st.integers(0, 7)) == 0:
            continue  # gap
        jitter = draw(st.integers(-200_000, 200_000)) if draw(st.booleans()) else 0
        t.append(1_700_000_000_000_000_000 + k * PERIOD_NS + skew_ns + jitter)
        if draw(st.integers(0, 9)) == 0:
            t.append(t[-1])  # duplicate
    for _ in range(draw(st.integers(0, 4))):  # reordering
        if len(t) > 1:
            i = draw(st.integers(0, len(t) - 2))
            t[i], t[i + 1] = t[i + 1], t[i]
    return np.array(t, dtype=np.int64)


def clean(t):
    """Reference: stable sort, drop repeats; (original index, time) of the kept samples."""
    order = sorted(range(len(t)), key=lambda i: t[i])
    kept = []
    for i in order:
        if not kept or t[i] != t[kept[-1]]:
            kept.append(i)
    return kept


def reference_pairs(tb, tp, tol_ns):
    """The documented pairing rule, by brute force on the cleaned streams."""
    kb, kp = clean(tb), clean(tp)
    best: dict[int, tuple[int, int]] = {}  # payload -> (error, base)
    for b in kb:
        if not kp:
            break
        errors = [(abs(int(tp[p]) - int(tb[b])), pos) for pos, p in enumerate(kp)]
        err, pos = min(errors)  # nearest; a tie goes to the earlier payload sample
        if err > tol_ns:
            continue
        p = kp[pos]
        if p not in best or err < best[p][0]:
            best[p] = (err, b)
    return sorted(((b, p) for p, (_, b) in best.items()), key=lambda bp: tb[bp[0]])  # by time


def gaps_of(t):
    ts = np.array([t[i] for i in clean(t)], dtype=float)
    steps = np.diff(ts)
    big = steps > 1.5 * PERIOD_NS
    return int(big.sum()), int(np.sum(np.maximum(np.rint(steps[big] / PERIOD_NS) - 1, 0)))


@settings(max_examples=100, deadline=None, derandomize=True)
@given(
    data=st.data(),
    skew=st.sampled_from([0, 300_000, -450_000, 2 * PERIOD_NS, 5 * PERIOD_NS + 100_000]),
    tol=st.sampled_from([None, 0.2e-3, 0.6e-3]),
)
def test_align_follows_its_rule_on_random_streams(data, skew, tol):
    # Catches a pair beyond the tolerance, a payload sample used twice, a farther partner
    # chosen over a nearer one, a duplicate kept, and miscounted gaps, backward steps or
    # unmatched samples.
    tb = data.draw(stream(0))
    tp = data.draw(stream(skew))
    base = Series('/base', 'sensor_msgs/msg/Imu', np.arange(tb.size) + 0.5, tb + 7, tb)
    payload = Series('/payload', 'sensor_msgs/msg/Imu', -np.arange(tp.size) - 0.5, tp + 9, tp)
    tol_ns = (0.5 * PERIOD if tol is None else tol) * 1e9
    expected = reference_pairs(tb, tp, tol_ns)
    if len(expected) < 2 or not (tb != 0).any() or not (tp != 0).any():
        with pytest.raises(RecordError):
            align(base, payload, PERIOD, tolerance=tol)
        return
    r = align(base, payload, PERIOD, tolerance=tol)
    assert list(zip(r.base_index.tolist(), r.payload_index.tolist(), strict=True)) == expected
    assert np.all(np.diff(r.time) > 0)
    assert np.array_equal(r.time, tb[r.base_index].astype(np.float64) * 1e-9)
    assert np.array_equal(r.base, base.values[r.base_index])
    assert np.array_equal(r.payload, payload.values[r.payload_index])
    assert r.time_source == 'stamp'
    for t, q in ((tb, r.base_quality), (tp, r.payload_quality)):
        unique = len(clean(t))
        assert q.samples == t.size and q.duplicates == t.size - unique
        assert q.backwards == int(np.count_nonzero(np.diff(t) < 0))
        assert (q.gaps, q.missing) == gaps_of(t)
        assert q.unmatched == unique - len(expected)
    assert r.dropped == sum(
        q.duplicates + q.unmatched for q in (r.base_quality, r.payload_quality)
    )
    assert len(r) == len(expected)


def _ms(topic, times_ms):
    t = np.round(np.asarray(times_ms) * 1e6).astype(np.int64) + 1_700_000_000_000_000_000
    return Series(topic, 'sensor_msgs/msg/Imu', np.arange(t.size, dtype=float), t + 5, t)


def test_align_refusals_name_what_was_wrong():
    # Catches a period or tolerance check that lets 0, a negative, inf, NaN or a bool
    # through, and a too-few-pairs message that misreports the spans or the time source.
    a, b = _ms('/a', [0.0, 1.0, 2.0]), _ms('/b', [0.0, 1.0, 2.0])
    for bad in (0.0, -1e-3, float('inf'), float('nan'), '1e-3', None):
        with pytest.raises(ParameterError, match='^sample_period must be a positive number'):
            align(a, b, bad)
    for bad in (0.0, -1.0, float('inf')):
        with pytest.raises(ParameterError, match='^tolerance must be a positive number of s'):
            align(a, b, 1e-3, tolerance=bad)
    assert len(align(a, b, 1e-3, tolerance=1e-9)) == 3
    assert len(align(a, b, 1)) == 3  # an int period is a number of seconds
    far = _ms('/far', [100.0, 101.0])
    with pytest.raises(RecordError) as err:
        align(a, far, 1e-3)
    assert str(err.value) == (
        'align /a with /far: only 0 sample pairs within 0.0005 s (stamp times; /a spans '
        '1700000000.000000..1700000000.002000 s, /far spans '
        '1700000000.100000..1700000000.101000 s); at least 2 are needed'
    )
    empty = Series('/e', 'sensor_msgs/msg/Imu', np.zeros(0), np.zeros(0, np.int64))
    with pytest.raises(RecordError, match=r'/e spans empty\); at least 2'):
        align(a, empty, 1e-3)


def test_aligned_arrays_are_read_only():
    # Catches result arrays that a caller could change under the report's feet.
    r = align(_ms('/a', [0.0, 1.0, 2.0]), _ms('/b', [0.0, 1.0, 2.0]), 1e-3)
    for arr in (r.time, r.base, r.payload, r.base_index, r.payload_index):
        assert not arr.flags.writeable
    assert r.sample_period == 1e-3 and isinstance(r.sample_period, float)


def test_align_boundaries_ties_and_stable_duplicates():
    # Catches a tolerance that is exclusive, a tie given to the later payload sample, a
    # 1 ns step taken for a repeat, a gap threshold that is inclusive or mis-scaled, the
    # first of repeated times not the one kept (an unstable sort), and the pair count of an
    # empty stream.
    t0 = 1_700_000_000_000_000_000
    tb = t0 + np.array([0, 10, 20]) * 1_000_000
    base = Series('/b', 'sensor_msgs/msg/Imu', np.arange(3.0), tb + 1, tb)
    tp = tb + 500_000  # every error exactly the 0.5 ms tolerance
    r = align(base, Series('/p', 'sensor_msgs/msg/Imu', np.arange(3.0), tp + 1, tp), 1e-3)
    assert len(r) == 3
    tie = np.array([tb[0] - 500_000, tb[0] + 500_000, tb[1], tb[2]])  # base 0 between two
    r = align(base, Series('/p', 'sensor_msgs/msg/Imu', np.arange(4.0), tie + 1, tie), 1e-3)
    assert r.payload_index.tolist() == [0, 2, 3]  # the tie goes to the earlier sample
    near = t0 + np.array([0, 1, 1_000_000, 2_000_000, 3_500_001, 5_000_001])
    s = Series('/n', 'sensor_msgs/msg/Imu', np.arange(6.0), near + 1, near)
    r = align(s, s, 1e-3)
    assert r.base_quality.duplicates == 0  # 1 ns apart is not a repeat
    assert (r.base_quality.gaps, r.base_quality.missing) == (1, 1)  # 1.5 ms + 1 ns
    exact = t0 + np.array([0, 1_000_000, 2_500_000, 3_500_000])
    e = Series('/x', 'sensor_msgs/msg/Imu', np.arange(4.0), exact + 1, exact)
    assert align(e, e, 1e-3).base_quality.gaps == 0  # exactly 1.5 periods: not a gap
    n = 400
    dup = np.repeat(t0 + np.arange(n // 2) * 1_000_000, 2)[::-1].copy()  # backwards, twice
    d = Series('/d', 'sensor_msgs/msg/Imu', np.arange(float(n)), dup + 1, dup)
    r = align(d, d, 1e-3)
    assert np.all(r.base_index % 2 == 0)  # of each repeated time, the first in the record
    empty = Series('/e', 'sensor_msgs/msg/Imu', np.zeros(0), np.zeros(0, np.int64))
    with pytest.raises(RecordError, match='only 0 sample pairs'):
        align(base, empty, 1e-3)
