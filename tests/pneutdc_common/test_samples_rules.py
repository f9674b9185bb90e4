"""StampPairer: the exact boundaries of each rule (the mutation run found them unchecked).

Each test says which broken implementation it catches.
"""

from __future__ import annotations

import re

import pytest

from pneutdc_common.errors import ParameterError
from pneutdc_common.samples import PairerCounters, SkewCheck, StampPairer

P = 1000  # period [ns]


def both(pairer, stamp, a=0.0, p=0.0):
    return pairer.push('a', stamp, (a,)) + pairer.push('p', stamp, (p,))


def test_documented_defaults():
    # Catches a changed default of the node boundary (20 filled, 50 pending, 1000 ahead, 20).
    pairer = StampPairer(('a', 'p'), P)
    assert (pairer.max_fill, pairer.max_pending, pairer.max_ahead, pairer.resync) == (
        20,
        50,
        1000,
        20,
    )
    with pytest.raises(ParameterError, match='at least one channel'):
        StampPairer((), P)
    with pytest.raises(ParameterError, match='period must be > 0 ns, got 0'):
        StampPairer(('a',), 0)
    with pytest.raises(ParameterError, match="unknown channel 'b'"):
        StampPairer(('a',), P).push('b', 0, (0.0,))


def test_exactly_max_fill_missing_periods_are_filled_one_more_is_a_jump():
    # Catches 0 < missing <= max_fill turned into < or <=, jumps or fills miscounted.
    pairer = StampPairer(('a', 'p'), P, max_fill=3)
    both(pairer, 0)
    out = both(pairer, 4 * P, 1.0, 1.0)  # 3 missing: filled
    assert [(s.stamp, s.fill, s.held) for s in out] == [
        (P, True, ('a', 'p')),
        (2 * P, True, ('a', 'p')),
        (3 * P, True, ('a', 'p')),
        (4 * P, False, ()),
    ]
    assert [s.values['a'] for s in out] == [(0.0,)] * 3 + [(1.0,)]
    out = both(pairer, 9 * P)  # 4 missing: a jump, delivered alone
    assert [(s.stamp, s.fill) for s in out] == [(9 * P, False)]
    out = both(pairer, 10 * P)  # no gap: nothing filled
    assert [s.stamp for s in out] == [10 * P]
    c = pairer.counters
    assert (c.filled, c.jumps, c.delivered, c.held_channels) == (3, 1, 7, 0)
    both(pairer, 12 * P)
    both(pairer, 18 * P)
    assert (c.filled, c.jumps, c.delivered) == (4, 2, 10)


def test_a_misaligned_stamp_is_counted_and_rounded_to_the_nearest_period():
    # Catches a wrong rounding of a stamp between two periods, or misaligned miscounted.
    pairer = StampPairer(('a', 'p'), P, max_fill=5)
    both(pairer, 0)
    out = both(pairer, 2 * P + P // 2)  # 2.5 periods on: rounds up to 3 steps, 2 filled
    assert [s.fill for s in out] == [True, True, False]
    out = both(pairer, 2 * P + P // 2 + 2 * P + 499)  # 2.499 on: 2 steps, 1 filled
    assert [s.fill for s in out] == [True, False]
    out = both(pairer, 2 * P + P // 2 + 2 * P + 499 + P + 1)  # 1.001 periods on: none filled
    assert [s.fill for s in out] == [False]
    assert pairer.counters.misaligned == 3
    out = both(pairer, 2 * P + P // 2 + 2 * P + 499 + P + 1 + 2 * P)  # whole periods again
    assert [s.fill for s in out] == [True, False] and pairer.counters.misaligned == 3


def test_incomplete_samples_wait_until_more_than_max_pending():
    # Catches an overflow at max_pending instead of above it (a sample given up too early).
    pairer = StampPairer(('a', 'p'), P, max_pending=3)
    both(pairer, 0)
    out = []
    for k in range(1, 4):
        out += pairer.push('a', k * P, (1.0,))
    assert out == []  # 3 waiting: still waiting for p
    out = pairer.push('a', 4 * P, (1.0,))
    assert [(s.stamp, s.held) for s in out] == [(P, ('p',))]
    assert pairer.counters.held_channels == 1


def test_flush_drops_an_unpairable_first_sample_and_still_delivers_the_rest():
    # Catches a flush that stops at the first unpairable sample, or miscounts it.
    pairer = StampPairer(('a', 'p'), P)
    pairer.push('a', 0, (1.0,))  # p never came for stamp 0 and has no value to hold
    pairer.push('p', P, (2.0,))
    pairer.push('a', 2 * P, (3.0,))
    out = pairer.flush()
    assert pairer.counters.unpaired == 3  # nothing to hold for any of them yet
    assert out == []
    pairer = StampPairer(('a', 'p'), P)
    pairer.push('p', 0, (9.0,))  # p alone at 0: cannot pair
    both(pairer, P, 1.0, 2.0)
    pairer.push('a', 2 * P, (3.0,))
    out = pairer.flush()
    assert [(s.stamp, s.held, s.values['p']) for s in out] == [(2 * P, ('p',), (2.0,))]
    assert pairer.counters.unpaired == 1 and pairer.flush() == []


def test_a_late_message_counts_as_alive_only_within_max_ahead_periods():
    # Catches the late-message window off by one or mis-scaled, or newest moved backwards.
    pairer = StampPairer(('a', 'p'), P, max_ahead=10)
    both(pairer, 0)
    for k in range(1, 30):  # p has gone silent: its caller flushes (a stale channel)
        pairer.push('a', k * P, (0.0,))
        pairer.flush()
    assert pairer.last_stamp == 29 * P and pairer.newest == {'a': 29 * P, 'p': 0}
    pairer.push('p', 19 * P, (0.0,))  # exactly 10 periods late: too old to show life
    assert pairer.newest['p'] == 0
    pairer.push('p', 19 * P + 1, (0.0,))  # within the window: alive, though rejected
    assert pairer.newest['p'] == 19 * P + 1
    pairer.push('p', 19 * P + 1 - 5, (0.0,))  # older than the newest: newest stays
    assert pairer.newest['p'] == 19 * P + 1
    assert pairer.counters.stale_stamp == {'p': 3}


def test_far_ahead_stamps_are_refused_until_resync_in_a_row_restart_the_stream():
    # Catches a resync after one message too few or too many, a run counter that is not
    # reset by a normal stamp, the far-ahead window off by one, or resyncs miscounted.
    pairer = StampPairer(('a', 'p'), P, max_ahead=10, resync=3)
    both(pairer, 0)
    assert both(pairer, 10 * P) != []  # exactly max_ahead periods on: not far ahead
    assert pairer.push('a', 21 * P, (0.0,)) == []  # 11 on: far ahead
    assert pairer.push('a', 22 * P, (0.0,)) == []
    both(pairer, 11 * P)  # a normal stamp in between: the run starts again
    assert pairer.push('a', 50 * P, (0.0,)) == []
    assert pairer.push('a', 51 * P, (0.0,)) == []
    assert pairer.counters.far_ahead == {'a': 4} and pairer.counters.resyncs == 0
    pairer.push('a', 52 * P, (5.0,))  # the 3rd in a row: the stream restarted
    assert pairer.counters.resyncs == 1 and pairer.last_stamp is None
    out = pairer.push('p', 52 * P, (6.0,))
    assert [(s.stamp, s.values) for s in out] == [(52 * P, {'a': (5.0,), 'p': (6.0,)})]
    assert pairer.newest == {'a': 52 * P, 'p': 52 * P}


def test_a_forged_stamp_at_a_fresh_start_never_pairs_with_the_real_stream():
    # Issue 9 item 5, as seen over processes: after a reset (the compensator re-arming), a
    # forged demand 10 s ahead was the first message, waited, and paired with the real
    # pressure of that instant 10 s later: a valve command from a forged demand. Catches
    # keeping it, dropping it at exactly max_ahead, and keeping the newest stamp it gave.
    pairer = StampPairer(('a', 'p'), P, max_ahead=10, resync=3)
    assert pairer.push('p', 1000 * P, (9.0,)) == []  # forged, nothing to compare it with
    assert pairer.push('a', 0, (1.0,)) == []  # the real stream
    assert pairer.counters.far_ahead == {'p': 1} and pairer.newest == {'a': 0}
    delivered = []
    for k in range(1, 1001):
        delivered += both(pairer, k * P, a=1.0, p=2.0)
    assert all(s.values['p'] == (2.0,) for s in delivered)  # never the forged 9.0
    assert delivered[-1].stamp == 1000 * P and pairer.behind(5) == ()
    fresh = StampPairer(('a', 'p'), P, max_ahead=10)
    fresh.push('p', 10 * P, (9.0,))  # exactly max_ahead periods after the next: kept
    fresh.push('a', 0, (1.0,))
    assert fresh.counters.far_ahead == {}
    assert [s.values['p'] for s in both(fresh, 10 * P, p=2.0)] == [(9.0,)]  # its own slot


def test_a_value_at_the_limit_is_accepted_and_tuple_limits_apply_per_value():
    # Catches an exclusive sensor range, or one number of a tuple limit used for all values.
    pairer = StampPairer(('a', 'p'), P, limits={'a': 2.0, 'p': (1.0, 100.0)})
    assert pairer.value_reason('a', (2.0,)) is None
    assert pairer.value_reason('a', (-2.0000001,)) == 'out_of_range'
    assert pairer.value_reason('p', (1.0, 100.0)) is None
    assert pairer.value_reason('p', (1.0, 100.5)) == 'out_of_range'
    assert pairer.value_reason('p', (50.0, 1.0)) == 'out_of_range'
    assert pairer.value_reason('p', (0.0, float('nan'))) == 'non_finite'
    assert pairer.counters.rejected() == 0  # screening counts nothing
    pairer.count_rejected('out_of_range', 'p')
    pairer.push('a', 0, (float('inf'),))
    pairer.push('a', 0, (0.0,))
    pairer.push('a', 0, (1.0,))  # a second value for a pending stamp
    assert pairer.counters.as_dict() == {
        'delivered': 0,
        'rejected': 3,
        'non_finite': {'a': 1},
        'out_of_range': {'p': 1},
        'stale_stamp': {'a': 1},
        'far_ahead': {},
        'off_grid': {},
        'wrong_frame': {},
        'steps': {},
        'regrids': 0,
        'resyncs': 0,
        'misaligned_stamps': 0,
        'held_channels': 0,
        'filled_samples': 0,
        'jumps': 0,
        'unpaired_at_start': 0,
    }


def test_rejected_totals_every_reason_a_message_is_refused():
    # Catches a reason left out of (or subtracted from) the total the nodes' WARN reads: a
    # forger's far-ahead stamps left the estimator's and TDC's status OK.
    c = PairerCounters(
        non_finite={'a': 1},
        out_of_range={'a': 2},
        stale_stamp={'p': 4},
        far_ahead={'a': 8},
        off_grid={'p': 16},
        wrong_frame={'a': 32},
        steps={'p': 64},
    )
    assert c.rejected() == 127 and c.as_dict()['rejected'] == 127
    pairer = StampPairer(('a', 'p'), P, max_ahead=10)
    both(pairer, 0)
    pairer.push('a', 50 * P, (0.0,))  # a forged stamp 50 periods ahead
    assert pairer.counters.rejected() == 1


def test_the_rejection_count_counts_each_refusal_once():
    # Catches the cheap "anything rejected" counter starting at 1, counting down or by 2.
    pairer = StampPairer(('a', 'p'), P)
    assert pairer.rejections == 0
    pairer.push('a', 0, (float('nan'),))
    assert pairer.rejections == 1
    both(pairer, 0)
    both(pairer, 0)  # duplicates of a delivered sample
    assert pairer.rejections == 3


def test_a_tolerance_of_exactly_half_a_period_is_taken_and_the_refusal_names_the_range():
    # Catches an exclusive upper bound, or a range printed as 500.0 or a third of a period.
    assert StampPairer(('a', 'p'), P, tolerance_ns=P // 2).tolerance == 500
    with pytest.raises(ParameterError, match=re.escape('= [0, 500] ns, got 501')):
        StampPairer(('a', 'p'), P, tolerance_ns=501)


def test_a_stamp_exactly_the_tolerance_off_the_grid_pairs():
    # Catches an exclusive tolerance (a stamp at the tolerance rejected as off the grid).
    pairer = StampPairer(('a', 'p'), P, tolerance_ns=100)
    pairer.push('a', 0, (0.0,))
    assert [s.stamp for s in pairer.push('p', 100, (0.0,))] == [0]
    pairer.push('a', P, (0.0,))
    assert [s.stamp for s in pairer.push('p', P - 100, (0.0,))] == [P]
    assert pairer.counters.off_grid == {}


def test_the_reference_channel_without_an_offset_stays_on_its_own_stamps():
    # Catches a default offset other than 0 for a channel not in offsets_ns.
    pairer = StampPairer(('a', 'p'), P, tolerance_ns=100, offsets_ns={'p': 300})
    out = []
    for k in range(5):
        out += pairer.push('a', k * P, (0.0,)) + pairer.push('p', k * P + 300, (0.0,))
    assert [s.stamp for s in out] == [k * P for k in range(5)]


def test_every_jump_of_the_reference_is_counted_and_the_new_grid_binds_the_others():
    # Catches regrids or resyncs counted as 1 however many, and a new grid left without an
    # anchor (the next stamp of any channel, however far off, would then make the grid).
    pairer = StampPairer(('a', 'p'), P, tolerance_ns=100)
    both(pairer, 0)
    pairer.push('a', 1500, (0.0,))  # the reference jumped half a period: a new grid
    pairer.push('p', 1700, (0.0,))  # 200 ns off that grid: refused
    assert pairer.counters.regrids == 1 and pairer.counters.off_grid == {'p': 1}
    pairer.push('a', 3000, (0.0,))  # and again
    assert pairer.counters.regrids == 2
    resync = StampPairer(('a', 'p'), P, max_ahead=10, resync=1)
    both(resync, 0)
    both(resync, 100 * P)  # the stream restarted (resync=1: at once)
    both(resync, 300 * P)  # and again
    assert resync.counters.resyncs == 2


def test_a_stamp_exactly_max_ahead_after_the_stream_waits_one_further_is_dropped():
    # Catches pending samples at exactly max_ahead periods dropped with the farther ones.
    pairer = StampPairer(('a', 'p'), P, max_ahead=10)
    pairer.push('p', 10 * P, (9.0,))
    pairer.push('p', 11 * P, (9.0,))
    pairer.push('a', 0, (1.0,))  # the first real stamp: 11 P is beyond the window, 10 P not
    assert pairer.counters.far_ahead == {'p': 1}
    for k in range(1, 10):
        both(pairer, k * P, a=1.0, p=2.0)
    assert [s.values['p'] for s in both(pairer, 10 * P, p=2.0)] == [(9.0,)]  # still waiting


def test_a_grid_that_follows_an_early_reference_counts_no_misaligned_stamps():
    # Catches the distance to the grid measured only one way (a sample just before its grid
    # time counted as misaligned): a DAQ clock running fast stamps each sample a bit early.
    pairer = StampPairer(('a', 'p'), P, tolerance_ns=100)
    out = []
    for k in range(20):
        t = k * P - 30 * min(k, 1)  # from the second sample on, 30 ns early
        out += pairer.push('a', t, (0.0,)) + pairer.push('p', t, (0.0,))
    assert len(out) == 20 and pairer.counters.misaligned == 0


def test_the_skew_is_the_channels_mean_distance_from_the_reference_in_seconds():
    # Catches the reference's own distance from the grid added instead of removed, a skew
    # scaled by anything but 1e-9, and a channel that never moved starting at 1 ns.
    late = StampPairer(('a', 'p'), P, tolerance_ns=400)
    for k in range(10):
        late.push('a', k * P, (0.0,))
        late.push('p', k * P + 300, (0.0,))
    assert late.skew('p') == 300 / 1e9 and late.skew('a') == 0.0
    together = StampPairer(('a', 'p'), P, tolerance_ns=100)
    both(together, 0)
    for k in range(1, 40):  # both channels stamp 60 ns late from here, as one clock
        both(together, k * P + 60)
    assert abs(together.skew('p')) < 10e-9  # the same clock: no skew between them
    alone = StampPairer(('a', 'p'), P, tolerance_ns=100)
    alone.push('p', 0, (0.0,))
    alone.push('p', P, (0.0,))
    assert alone.skew('p') == 0.0


def test_skew_check_is_silent_while_the_stamps_pair_and_clears_after_clear_after():
    # Catches a check that reports a skew before any stamp was off the grid (a wrong start
    # or default count), that clears after the first good stamp, or counts the good stamps
    # from the start rather than from the last off-grid one.
    pairer = StampPairer(('a', 'p'), P, tolerance_ns=400)
    check = SkewCheck(pairer, 'p', 'chamber/pressure', 'payload/accel', 0.4, 3)
    assert check.problem is None
    for k in range(5):
        both(pairer, k * P)
        check.update()
        assert check.problem is None
    pairer.push('a', 5 * P, (0.0,))
    pairer.push('p', 5 * P + 500, (0.0,))  # half a period (0.0005 ms) late: off the grid
    check.update()
    assert check.problem.startswith('chamber/pressure is stamped +0.001 ms from payload/accel')
    for k in range(6, 8):  # two good stamps: not yet clear
        both(pairer, k * P)
        check.update()
        assert check.problem is not None
    both(pairer, 8 * P)  # the third
    check.update()
    assert check.problem is None
