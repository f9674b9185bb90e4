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


def test_stale_one_period_after_its_last_arrival_not_at_exactly_one(clock):
    # Catches a staleness that is inclusive of one period, a period off by a part in 1e9,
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
    clock.t = arrived + 0.001
    s.push('accel', 16 * MS, (0.0,))
    assert s.stale is None  # exactly one period of silence: not yet
    clock.t = arrived + 0.0011
    s.push('accel', 17 * MS, (0.0,))
    assert s.stale == 'pressure' and s.events == 1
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
