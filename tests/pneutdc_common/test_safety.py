"""The safety building blocks, in clock time that the test sets (no rclpy, no sleeping).

FaultLatch (one trip path per node), SilenceWatchdog (input_timeout that ignores checks made
late by a paused process) and StaleChannels (the estimator's per-channel staleness).
"""

from __future__ import annotations

import pytest

from pneutdc_common.errors import ParameterError
from pneutdc_common.safety import FaultLatch, SilenceWatchdog, StaleChannels
from pneutdc_common.samples import StampPairer

MS = 1_000_000


# -- FaultLatch ---------------------------------------------------------------------------


def test_latch_keeps_the_first_reason_until_cleared_and_records_every_trip(clock):
    latch = FaultLatch(clock)
    assert not latch.tripped and latch.last is None
    clock.t = 1.5
    assert latch.trip('demand stale', stamp_ns=42)
    assert not latch.trip('silence')  # the first cause is the one to act on
    assert latch.fault == 'demand stale'
    assert [(t.reason, t.stamp_ns, t.time) for t in latch.trips] == [('demand stale', 42, 1.5)]
    assert latch.clear() == 'demand stale' and not latch.tripped
    assert latch.clear() is None
    clock.t = 3.0
    assert latch.trip('silence')
    assert [t.reason for t in latch.trips] == ['demand stale', 'silence']  # history kept


# -- SilenceWatchdog ----------------------------------------------------------------------


def _checks(w: SilenceWatchdog, clock, until: float, period: float) -> list:
    out = []
    while clock.t < until - 1e-12:
        clock.t = round(clock.t + period, 9)
        out.append(w.check())
    return out


def test_silence_is_reported_only_after_the_timeout_and_only_once_inputs_came(clock):
    w = SilenceWatchdog(0.5, 0.1, clock)
    assert _checks(w, clock, 2.0, 0.1) == [None] * 20  # never started: no verdict
    w.arrived()
    start = clock.t
    verdicts = _checks(w, clock, start + 1.0, 0.1)
    first = next(i for i, v in enumerate(verdicts) if v is not None)
    # silent for 0.6 s at the 6th check: over 0.5 s (a watchdog 100x too lax never says it)
    assert first == 5 and verdicts[first] == pytest.approx(0.6)
    assert all(v is not None for v in verdicts[first:])


def test_a_late_check_gives_no_verdict_and_is_counted(clock):
    w = SilenceWatchdog(0.5, 0.1, clock)
    w.arrived()
    clock.t = 0.1
    assert w.check() is None
    clock.t = 5.0  # the process was paused for 4.9 s: what came meanwhile is still queued
    assert w.check() is None and w.late_checks == 1
    clock.t = 5.1  # the next check is on time again: now the silence counts
    assert w.check() == pytest.approx(5.1)


def test_restart_gives_a_fresh_timeout(clock):
    w = SilenceWatchdog(0.5, 0.1, clock)
    w.arrived()
    _checks(w, clock, 0.5, 0.1)
    w.restart()
    assert _checks(w, clock, 1.0, 0.1) == [None] * 5
    assert w.silence() == pytest.approx(0.5)


def test_watchdog_refuses_a_nonpositive_timeout():
    with pytest.raises(ParameterError, match='timeout'):
        SilenceWatchdog(0.0, 0.1)


# -- StaleChannels ------------------------------------------------------------------------


def _estimator_input(clock, limit: int = 5) -> StaleChannels:
    pairer = StampPairer(('accel', 'pressure'), MS, max_fill=limit, max_pending=1000)
    return StaleChannels(pairer, limit, clock)


def _in_step(s: StaleChannels, clock, start: int, stop: int) -> list:
    """Both channels, sample by sample, in time: return what was delivered."""
    out = []
    for k in range(start, stop):
        clock.t = k * 1e-3
        out += s.push('accel', k * MS, (0.0,))
        out += s.push('pressure', k * MS, (1.0,))
    return out


def test_a_channel_that_stops_is_stale_after_limit_samples_and_its_samples_are_held(clock):
    s = _estimator_input(clock)
    _in_step(s, clock, 0, 20)
    assert s.stale is None
    held = []
    for k in range(20, 30):  # chamber/pressure stops; the accelerometer goes on in time
        clock.t = k * 1e-3
        held += s.push('accel', k * MS, (0.0,))
        if s.stale:
            break
    # stale when the accelerometer is more than 5 samples ahead: at sample 25 exactly
    assert k == 25 and s.stale == 'pressure' and s.events == 1
    assert [x.stamp for x in held] == [k * MS for k in range(20, 26)]
    assert all(x.held == ('pressure',) for x in held)


def test_a_burst_is_not_staleness(clock):
    """After a host pause both topics' backlogs arrive in one instant, interleaved."""
    s = _estimator_input(clock)
    _in_step(s, clock, 0, 20)
    clock.t = 0.5  # 480 ms of pause, then 30 samples of backlog at once
    out = []
    for k in range(20, 50):
        out += s.push('accel', k * MS, (0.0,))
        out += s.push('pressure', k * MS, (1.0,))
    assert s.stale is None and s.events == 0
    assert [x.stamp for x in out] == [k * MS for k in range(20, 50)]
    assert all(not x.held for x in out)


def test_a_stale_channel_recovers_from_its_late_messages(clock):
    """The regression of the estimator that stayed latched for the rest of a run."""
    s = _estimator_input(clock)
    _in_step(s, clock, 0, 50)
    for k in range(50, 60):  # the pressure silent for more than a period
        clock.t = k * 1e-3
        s.push('accel', k * MS, (0.0,))
    assert s.stale == 'pressure'
    for k in range(50, 60):  # its backlog, late: rejected as already delivered, but alive
        s.push('pressure', k * MS, (1.0,))
    delivered = _in_step(s, clock, 60, 100)
    assert s.stale is None, 'the input stayed stale on a channel that is back'
    assert [x.stamp for x in delivered] == [k * MS for k in range(60, 100)]
    assert all(not x.held for x in delivered) and s.events == 1


def test_starvation_counts_a_slow_irregular_stream_and_a_pause_only_up_to_max_gap():
    """A loaded machine delivers the pressure every 6-9 ms: the missing demand still starves
    (a killed estimator must be found); a 56 ms pause of the VM counts 5 ms only."""
    from pneutdc_common.safety import Starvation

    t = [0.0]
    s = Starvation(0.005, clock=lambda: t[0])
    for gap in [0.006, 0.009, 0.007] * 4:  # twelve irregular arrivals, each > max_gap
        t[0] += gap
        s.other_arrived()
    assert abs(s.starved - 11 * 0.005) < 1e-12  # the first arrival only starts the count
    s.arrived()
    t[0] += 0.056  # the VM paused
    s.other_arrived()
    for _ in range(10):  # then the burst, 0.1 ms apart
        t[0] += 1e-4
        s.other_arrived()
    assert abs(s.starved - (0.005 + 10 * 1e-4)) < 1e-12
    assert abs(s.longest - 11 * 0.005) < 1e-12


# -- Backlog ------------------------------------------------------------------------------


def test_backlog_is_the_stall_and_drains_with_the_burst():
    """Held off 15 ms, the process takes the queued samples 0.1 ms apart: the first one is
    15 ms behind, the backlog falls by 0.9 ms a sample and is gone once it has caught up;
    an offset between the stamps' clock and the process's clock does not count."""
    from pneutdc_common.safety import Backlog

    t = [1234.5]  # the process's clock: another origin than the stamps'
    b = Backlog(100, clock=lambda: t[0])
    for k in range(50):  # on time, 0.2 ms after each stamp
        t[0] = 1234.5002 + k * 1e-3
        assert b.take(k * MS) == pytest.approx(0.0, abs=1e-9)
    stalled_until = 1234.5002 + 64e-3  # sample 50 was due at +50 ms: taken at +64 ms
    backlog = []
    for i, k in enumerate(range(50, 70)):
        t[0] = max(stalled_until + i * 1e-4, 1234.5002 + k * 1e-3)
        backlog.append(b.take(k * MS))
    assert backlog[0] == pytest.approx(0.014, abs=1e-9)
    assert backlog[1] == pytest.approx(0.0131, abs=1e-9)
    assert backlog[-1] == pytest.approx(0.0, abs=1e-9)  # caught up
    assert b.longest == pytest.approx(0.014, abs=1e-9)


def test_backlog_forgets_its_best_after_the_window():
    """The best is the smallest lateness of the last ``window`` samples: a stream that
    settles 3 ms later for good (a slower path) has no backlog once the window has passed."""
    from pneutdc_common.safety import Backlog

    t = [0.0]
    b = Backlog(10, clock=lambda: t[0])
    for k in range(10):
        t[0] = k * 1e-3
        b.take(k * MS)
    for k in range(10, 20):
        t[0] = k * 1e-3 + 0.003
        now = b.take(k * MS)
        assert now == pytest.approx(0.003 if k < 19 else 0.0, abs=1e-9)
    with pytest.raises(ParameterError, match='window'):
        Backlog(0)
