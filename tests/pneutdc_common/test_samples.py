"""The node-boundary sample checks of StampPairer.

Bad samples are rejected and counted, lost samples are held over and never processed twice,
and a channel flushed by a burst recovers from its late messages (the regression for a latch
measured in ``benchmarks/bench_faults.py``: after a burst that made the chamber pressure look
stale, every later pressure message came "too late" for the samples already delivered
without it, was rejected, and the estimate stayed withheld for the rest of the run).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneutdc_common.errors import ParameterError
from pneutdc_common.samples import StampPairer

MS = 1_000_000
CHANNELS = ('accel', 'pressure')


def _pair(p: StampPairer, k: int, a: float = 0.0, pr: float = 0.0) -> list:
    p.push('accel', k * MS, (a,))
    return p.push('pressure', k * MS, (pr,))


def test_pairs_by_stamp_in_any_arrival_order():
    p = StampPairer(CHANNELS, MS)
    assert p.push('pressure', 0, (5.0,)) == []
    (s,) = p.push('accel', 0, (0.1,))
    assert s.stamp == 0 and s.values == {'accel': (0.1,), 'pressure': (5.0,)} and not s.held


@pytest.mark.parametrize(
    'value, table',
    [
        (math.nan, 'non_finite'),
        (math.inf, 'non_finite'),
        (-math.inf, 'non_finite'),
        (11.0, 'out_of_range'),
    ],
)
def test_bad_values_are_rejected_counted_and_never_delivered(value, table):
    p = StampPairer(CHANNELS, MS, limits={'accel': 10.0})
    _pair(p, 0)
    assert p.push('accel', MS, (value,)) == []
    assert getattr(p.counters, table) == {'accel': 1}
    delivered = p.push('pressure', MS, (1.0,)) + _pair(p, 2, a=0.5)
    # sample 1 goes out with the accel held over from sample 0, never with the bad value
    assert [s.stamp for s in delivered] == [MS, 2 * MS]
    assert delivered[0].values['accel'] == (0.0,) and delivered[0].held == ('accel',)


def test_backwards_and_duplicate_stamps_are_rejected_and_never_processed_twice():
    p = StampPairer(CHANNELS, MS)
    for k in range(3):
        _pair(p, k)
    assert p.push('accel', 1 * MS, (9.0,)) == []  # backwards
    assert p.push('accel', 2 * MS, (9.0,)) == []  # duplicate of a delivered sample
    assert p.counters.stale_stamp == {'accel': 2}
    assert [s.stamp for s in _pair(p, 3)] == [3 * MS]


def test_lost_samples_are_held_over_up_to_max_fill():
    p = StampPairer(CHANNELS, MS, max_fill=5)
    _pair(p, 0, a=1.0, pr=2.0)
    out = _pair(p, 4, a=3.0, pr=4.0)  # 1, 2, 3 lost
    assert [s.stamp // MS for s in out] == [1, 2, 3, 4]
    assert all(s.values == {'accel': (1.0,), 'pressure': (2.0,)} for s in out[:3])
    assert p.counters.filled == 3


def test_a_jump_is_rejected_until_the_stream_has_clearly_restarted():
    p = StampPairer(CHANNELS, MS, max_ahead=100, resync=3)
    _pair(p, 0)
    assert p.push('accel', 10_000 * MS, (0.0,)) == []
    assert p.counters.far_ahead == {'accel': 1}
    assert p.behind(5) == (), 'a rejected jump must not make the other channel look stale'


def test_bad_configuration_is_refused():
    with pytest.raises(ParameterError, match='period'):
        StampPairer(CHANNELS, 0)
    with pytest.raises(ParameterError, match='unknown channel'):
        StampPairer(CHANNELS, MS).push('velocity', 0, (0.0,))


def test_a_channel_flushed_by_a_burst_recovers_from_its_late_messages():
    """The burst: accel 8 samples ahead, pressure silent; the caller flushes; then the
    pressure backlog comes (too late to pair) and the stream runs in step again."""
    p = StampPairer(CHANNELS, MS, max_pending=1000)
    for k in range(3):
        _pair(p, k)
    for k in range(3, 11):
        p.push('accel', k * MS, (0.0,))
    assert p.behind(5) == ('pressure',)
    flushed = p.flush()
    assert [s.stamp // MS for s in flushed] == list(range(3, 11))
    assert all(s.held == ('pressure',) for s in flushed)
    for k in range(3, 11):  # the backlog: rejected (already delivered), but alive
        assert p.push('pressure', k * MS, (0.0,)) == []
    assert p.counters.stale_stamp == {'pressure': 8}
    assert p.behind(5) == ()
    for k in range(11, 20):
        (s,) = _pair(p, k)
        assert not s.held, f'sample {k} still held after the channel came back'


def test_first_samples_with_a_channel_that_never_came_are_dropped_and_counted():
    """One topic's first samples lost (its subscription matched later): nothing to hold."""
    p = StampPairer(CHANNELS, MS)
    for k in range(3):
        assert p.push('accel', k * MS, (0.0,)) == []
    out = _pair(p, 3)
    assert [s.stamp for s in out] == [3 * MS]
    assert p.counters.unpaired == 3 and p.counters.as_dict()['unpaired_at_start'] == 3


def test_stamps_a_fraction_of_a_period_apart_pair_as_one_sample():
    """Two drivers: the pressure stamped 0.3 ms after the accelerometer, jitter 0.05 ms."""
    p = StampPairer(CHANNELS, MS, tolerance_ns=400_000)
    out = []
    for k in range(200):
        jitter = 50_000 if k % 3 else -50_000
        out += p.push('accel', k * MS + jitter // 2, (0.0,))
        out += p.push('pressure', k * MS + 300_000 + jitter, (1.0,))
    stamps = np.array([s.stamp for s in out])
    assert len(stamps) == 200 and np.all(np.abs(stamps - MS * np.arange(200)) <= 25_000)
    assert np.all(np.abs(np.diff(stamps) - MS) <= 2_500)  # a clean grid, not the jitter
    assert all(not s.held for s in out) and p.counters.rejected() == 0
    assert p.skew('pressure') == pytest.approx(0.3e-3, abs=0.03e-3)


def test_a_skew_beyond_the_tolerance_is_rejected_and_measured_and_an_offset_fixes_it():
    p = StampPairer(CHANNELS, MS, tolerance_ns=250_000)
    out = []
    for k in range(100):
        out += p.push('accel', k * MS, (0.0,))
        out += p.push('pressure', k * MS + 450_000, (1.0,))
    assert out == [] and p.counters.off_grid == {'pressure': 100}
    assert p.skew('pressure') == pytest.approx(0.45e-3, rel=0.2)  # still measured
    fixed = StampPairer(CHANNELS, MS, tolerance_ns=250_000, offsets_ns={'pressure': 450_000})
    out = []
    for k in range(100):
        out += fixed.push('accel', k * MS, (0.0,))
        out += fixed.push('pressure', k * MS + 450_000, (1.0,))
    assert len(out) == 100 and fixed.counters.rejected() == 0


def test_a_drifting_reference_clock_starts_the_grid_afresh_and_keeps_pairing():
    """A free-running DAQ 50 ppm slow: its stamps drift 0.4 ms off the nominal grid in 8 s."""
    p = StampPairer(CHANNELS, MS, tolerance_ns=400_000)
    out = []
    for k in range(10_000):
        t = k * (MS + 50)
        out += p.push('accel', t, (0.0,))
        out += p.push('pressure', t + 100_000, (1.0,))
    # the grid follows (no re-anchoring needed), every sample pairs
    assert p.counters.off_grid == {} and p.counters.regrids == 0
    assert len(out) == 10_000 and all(not s.held for s in out)
    assert abs(out[-1].stamp - 9_999 * (MS + 50)) < 5_000  # the grid drifted with the clock


def test_a_jump_of_the_reference_clock_starts_the_grid_afresh():
    p = StampPairer(CHANNELS, MS, tolerance_ns=400_000)
    for k in range(10):
        _pair(p, k)
    out = []
    for k in range(10, 20):  # the DAQ restarted its clock half a period later
        out += p.push('accel', k * MS + 500_000, (0.0,))
        out += p.push('pressure', k * MS + 500_000, (1.0,))
    real = [s for s in out if not s.fill]
    assert p.counters.regrids == 1 and len(real) == 10 and all(not s.held for s in real)


def test_exact_stamps_are_untouched_and_a_bad_tolerance_is_refused():
    p = StampPairer(CHANNELS, MS, tolerance_ns=400_000)
    assert [s.stamp for s in _pair(p, 7)] == [7 * MS]
    with pytest.raises(ParameterError, match='half a period'):
        StampPairer(CHANNELS, MS, tolerance_ns=600_000)
    with pytest.raises(ParameterError, match='unknown channels'):
        StampPairer(CHANNELS, MS, offsets_ns={'valve': 1})
