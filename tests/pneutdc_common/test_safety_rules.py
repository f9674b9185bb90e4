"""Safety building blocks at their boundaries (what the mutation run found unchecked).

Each test says which broken implementation it catches.
"""

from __future__ import annotations

from pneutdc_common.safety import SilenceWatchdog, StaleChannels
from pneutdc_common.samples import StampPairer

MS = 1_000_000


def test_a_check_exactly_slack_periods_late_still_gives_a_verdict(clock):
    # Catches a lateness limit that is inclusive, or late checks miscounted.
    w = SilenceWatchdog(0.25, 0.125, clock, slack=4.0)  # late beyond 0.5 s
    assert w.silence() == 0.0 and not w.started
    w.check()
    w.arrived()
    clock.t = 0.5
    assert w.check() == 0.5  # exactly 4 periods after the last check: on time
    clock.t = 1.25
    assert w.check() is None  # 0.75 s after it: late, no verdict
    clock.t = 2.0
    assert w.check() is None
    assert w.late_checks == 2
    clock.t = 2.125
    assert w.check() == 2.125 and w.silence() == 2.125


def _pair(limit=5, max_pending=1000):
    return StampPairer(('accel', 'pressure'), MS, max_fill=limit, max_pending=max_pending)


def test_stale_once_starved_for_one_period_not_before(clock):
    # Catches a staleness that is exclusive of one period, a period off by a part in 1e9,
    # an arrival time that is not refreshed by a new message, or one refreshed by none.
    s = StaleChannels(_pair(), 5, clock)
    assert s.stale is None and s.events == 0
    for k in range(10):  # a burst at t = 0 (times exact in binary)
        s.push('accel', k * MS, (0.0,))
        s.push('pressure', k * MS, (0.0,))
    arrived = clock.t  # the pressure's last arrival
    for k in range(10, 16):  # the accelerometer runs ahead, all at one instant
        s.push('accel', k * MS, (0.0,))
    assert s.stale is None  # 6 samples ahead, but the pressure came 0 s ago
    clock.t = arrived + 0.0009
    s.push('accel', 16 * MS, (0.0,))
    assert s.stale is None  # starved for 0.9 periods: not yet
    clock.t = arrived + 0.001
    s.push('accel', 17 * MS, (0.0,))
    assert s.stale == 'pressure' and s.events == 1  # one period: stale
    # a message of the stale channel far older than its newest: no sign of life
    clock.t = arrived + 0.0012
    s.push('pressure', 2 * MS, (0.0,))
    s.push('accel', 18 * MS, (0.0,))
    assert s.stale == 'pressure'


def test_staleness_counts_the_silence_from_the_last_arrival(clock):
    # Catches the silence measured as now + arrival (or from the clock's origin).
    s = StaleChannels(_pair(), 5, clock)
    clock.t = 100.0
    for k in range(10):
        s.push('accel', k * MS, (0.0,))
        s.push('pressure', k * MS, (0.0,))
    for k in range(10, 17):  # 7 samples ahead, but the pressure came just now
        s.push('accel', k * MS, (0.0,))
    assert s.stale is None
    clock.t = 100.0 + 0.0009
    s.push('accel', 17 * MS, (0.0,))
    assert s.stale is None
    clock.t = 100.0 + 0.002
    s.push('accel', 18 * MS, (0.0,))
    assert s.stale == 'pressure'


def test_samples_completed_by_a_push_are_kept_when_the_same_push_finds_a_channel_stale(clock):
    # Catches the flushed samples replacing those the push itself delivered (a lost sample).
    s = StaleChannels(_pair(max_pending=2), 5, clock)
    out = []
    for k in range(5):
        clock.t = k * 1e-3
        out += s.push('accel', k * MS, (0.0,)) + s.push('pressure', k * MS, (0.0,))
    for k in range(5, 20):
        clock.t = k * 1e-3
        out += s.push('accel', k * MS, (0.0,))
    assert s.stale == 'pressure'
    assert [x.stamp for x in out] == [k * MS for k in range(20)]


def test_every_stale_episode_is_counted(clock):
    # Catches events set to 1 instead of counted.
    s = StaleChannels(_pair(), 5, clock)
    k = 0
    for _episode in range(3):
        for _ in range(10):  # both channels in step
            clock.t = k * 1e-3
            s.push('accel', k * MS, (0.0,))
            s.push('pressure', k * MS, (0.0,))
            k += 1
        assert s.stale is None
        for _ in range(10):  # the pressure stops
            clock.t = k * 1e-3
            s.push('accel', k * MS, (0.0,))
            k += 1
        assert s.stale == 'pressure'
        # and comes back with its next sample (the missed ones went out held)
    assert s.events == 3


def test_watchdog_refusals_name_the_setting_and_its_unit():
    # Catches a message without the setting's name or unit.
    import pytest

    from pneutdc_common.errors import ParameterError

    with pytest.raises(ParameterError, match=r'^timeout must be > 0 s, got 0.0$'):
        SilenceWatchdog(0.0, 0.1)
    with pytest.raises(ParameterError, match=r'^period must be > 0 s, got 0.0$'):
        SilenceWatchdog(1.0, 0.0)


#: A period exact in binary (1/512 s), so sums of arrival gaps are exact.
P_NS = 1_953_125
P = P_NS / 1e9


def _dyadic(stale_time=None, limit=5, channels=('accel', 'pressure')):
    return StaleChannels(
        StampPairer(channels, P_NS, max_fill=limit, max_pending=1000),
        limit,
        _CLOCK,
        stale_time,
    )


class _Clock:
    t = 0.0

    def __call__(self) -> float:
        return self.t


_CLOCK = _Clock()


def _starve_pressure(s, gap: float, n: int, first: int = 0) -> list[str | None]:
    """Both channels once, then ``n`` accelerometer samples ``gap`` [s] apart; s.stale each."""
    _CLOCK.t = 0.0
    s.push('accel', first * P_NS, (0.0,))
    s.push('pressure', first * P_NS, (0.0,))
    out = []
    for k in range(1, n + 1):
        _CLOCK.t = k * gap
        s.push('accel', (first + k) * P_NS, (0.0,))
        out.append(s.stale)
    return out


def test_arrivals_five_periods_apart_still_feed_and_more_is_a_pause():
    # The others arriving starve the silent channel; a gap of more than 5 periods is a pause
    # of the process (not fed). Catches the pause bound at 6 periods, or 5 / period, and a
    # gap of exactly 5 periods taken as a pause.
    s = _dyadic(stale_time=40 * P)
    out = _starve_pressure(s, 5 * P, 12)
    assert out[:7] == [None] * 7 and out[7] == 'pressure'  # 8 gaps of 5 periods: 40 fed
    s = _dyadic(stale_time=40 * P)
    assert _starve_pressure(s, 5.5 * P, 40) == [None] * 40  # every gap a pause: never fed


def test_a_channel_that_never_arrived_does_not_hide_another_going_stale():
    # Three inputs; the third has not sent anything yet (not stale: it is not trailing
    # anything it ever sent), the pressure stops. Catches the starvation of a channel that
    # never arrived counted from 1 s instead of 0: it held every check back for a second.
    s = _dyadic(4 * P, channels=('accel', 'pressure', 'third'))
    _CLOCK.t = 0.0
    s.push('accel', 0, (0.0,))
    s.push('pressure', 0, (0.0,))
    out = []
    for k in range(1, 12):
        _CLOCK.t = k * P
        s.push('accel', k * P_NS, (0.0,))
        out.append(s.stale)
    assert out[:5] == [None] * 5 and out[5:] == ['pressure'] * 6  # 6 ahead, starved 6


def test_a_given_stale_time_is_used_and_the_default_is_one_period():
    # Catches the stale time always one period, and a period off by a part in 1e9.
    s = _dyadic(stale_time=10 * P)
    out = _starve_pressure(s, P, 20)
    assert out[:9] == [None] * 9 and out[9] == 'pressure'  # 10 periods starved
    s = _dyadic()
    out = _starve_pressure(s, P, 10)
    assert out[5] == 'pressure'  # 6 ahead (> 5), starved 6 periods >= 1
    s = _dyadic(limit=0)
    _CLOCK.t = 0.0
    s.push('accel', 0, (0.0,))
    s.push('pressure', 0, (0.0,))
    _CLOCK.t = P * (1 - 1e-12)  # a hair less than one period since the pressure came
    s.push('accel', P_NS, (0.0,))
    assert s.stale is None
    _CLOCK.t = P
    s.push('accel', 2 * P_NS, (0.0,))
    assert s.stale == 'pressure'


def test_a_channel_that_keeps_arriving_is_not_stale_however_far_its_stamps_trail():
    # The pressure arrives every period, its stamps 10 samples behind (a skewed clock):
    # trailing, but not starved. Catches the starvation computed as fed + last arrival.
    s = _dyadic(stale_time=3 * P)
    for k in range(40):
        _CLOCK.t = k * P
        s.push('accel', (k + 10) * P_NS, (0.0,))
        s.push('pressure', k * P_NS, (0.0,))
        assert s.stale is None, k
    assert s.events == 0


def test_with_three_inputs_only_the_starved_one_is_stale_not_one_that_trails_but_arrives():
    # Four mounts' pressures in one pairer (the table controller): one stops, another arrives
    # every period with stamps 4 samples behind. Catches the starvation of each trailing
    # channel computed as fed + its last arrival (every trailing channel then looks stale,
    # and the last one checked, the arriving one, was named).
    s = _dyadic(3 * P, limit=2, channels=('accel', 'p1', 'p2'))
    _CLOCK.t = 0.0
    for ch in ('accel', 'p1', 'p2'):
        s.push(ch, 0, (0.0,))
    named = []
    for k in range(1, 20):
        _CLOCK.t = k * P
        s.push('accel', k * P_NS, (0.0,))
        s.push('p2', max(k - 4, 0) * P_NS, (0.0,))  # arrives, 4 samples late
        named.append(s.stale)
    assert set(named[4:]) == {'p1'} and s.events == 1


def test_a_new_backlog_reports_zero_and_on_time_samples_exactly_zero():
    # Catches a backlog that starts as None or 1 s (reported before the first sample), and a
    # stamp scaled by a part in 1e9 (on-time samples would then drift off zero).
    from pneutdc_common.safety import Backlog

    t = [100.0]
    b = Backlog(50, clock=lambda: t[0])
    assert b.now == 0.0 and b.longest == 0.0
    for k in range(200):  # times exact in binary: d is 100 s for every sample
        t[0] = 100.0 + k * P
        assert b.take(k * P_NS) == 0.0, k
    assert b.longest == 0.0
    one = Backlog(1, clock=lambda: t[0])  # a window of one sample is allowed
    t[0] = 5.0
    assert one.take(0) == 0.0 and one.take(-P_NS) == 0.0  # its own best: always 0


def test_a_backlog_window_below_one_sample_is_refused_with_its_name_and_unit():
    import pytest

    from pneutdc_common.errors import ParameterError
    from pneutdc_common.safety import Backlog

    with pytest.raises(ParameterError, match=r'window must be >= 1 samples, got 0'):
        Backlog(0)


def test_a_starvation_bound_that_is_not_positive_is_refused_with_its_unit():
    # Catches the refusal naming no parameter or no unit.
    import pytest

    from pneutdc_common.errors import ParameterError
    from pneutdc_common.safety import Starvation

    with pytest.raises(ParameterError, match=r'^max_gap must be > 0 s, got 0\.0$'):
        Starvation(0.0)
