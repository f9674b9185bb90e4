"""The sample clock's rules at their boundaries (what the mutation run found unchecked).

Each test says which broken implementation it catches.
"""

from __future__ import annotations

import pytest

from pneutdc_common.errors import ParameterError
from pneutdc_plant.pacing import LockstepPacer, RealtimeTicks, StartGate


def test_bad_settings_are_refused_with_their_names_and_units():
    # Catches a message that loses the parameter's name or unit, or a wrong minimum.
    with pytest.raises(ParameterError, match=r'^command_latency must be >= 0 samples, got -1$'):
        LockstepPacer(-1, 2.5, 1.0)
    with pytest.raises(ParameterError, match=r'^command_timeout must be > 0 s, got 0.0$'):
        LockstepPacer(1, 2.5, 0.0)
    with pytest.raises(ParameterError, match=r'^period_ns must be >= 1 ns, got 0$'):
        RealtimeTicks(0)
    assert RealtimeTicks(1).period_ns == 1
    with pytest.raises(ParameterError, match=r'^start_delay must be >= 0 s, got -1.0$'):
        StartGate(-1.0)
    assert LockstepPacer(0, 2.5, 1.0).latency == 0


def test_the_command_timeout_runs_from_creation_from_restart_and_from_each_hold(clock):
    # Catches a timeout measured from the clock's origin instead of the pacer's start, a
    # restart_wait that does nothing, a hold that does not restart the wait, a hold counted
    # while nothing is awaited, or holds miscounted.
    clock.t = 5.0
    pacer = LockstepPacer(0, 2.5, 1.0, clock)
    clock.t = 5.9
    assert not pacer.stalled()
    clock.t = 6.0
    assert pacer.stalled()
    clock.t = 10.0
    pacer.restart_wait()
    clock.t = 10.5
    assert not pacer.stalled()
    assert not pacer.hold_if_late()
    clock.t = 11.0
    assert pacer.ready and not pacer.hold_if_late()  # nothing awaited: nothing held
    assert pacer.missing == 0 and not pacer.stalled()  # but the wait restarted
    pacer.published()
    clock.t = 11.99
    assert not pacer.hold_if_late()
    clock.t = 12.0
    assert pacer.hold_if_late() and pacer.missing == 1 and pacer.next_command() == 2.5
    pacer.published()
    clock.t = 12.5
    assert not pacer.hold_if_late()  # the hold restarted the wait
    clock.t = 13.0
    assert pacer.hold_if_late() and pacer.missing == 2 and pacer.received == 2


def test_realtime_ticks_before_and_after_start_and_every_count(clock):
    # Catches a tick schedule not at 0 before start(), a missed deadline counted for the
    # wrong number of commands, or missing/late counters that are set instead of added to.
    t = [7_000]
    ticks = RealtimeTicks(1_000, clock_ns=lambda: t[0])
    assert ticks.remaining_ns(3) == 3_000 - 7_000
    ticks.start()
    assert ticks.remaining_ns(0) == 0 and ticks.remaining_ns(2) == 2_000
    ticks.tick(0)
    arrivals = [1, 0, 0, 3, 2, 1, 0]
    for k, n in enumerate(arrivals, start=1):
        for _ in range(n):
            ticks.arrived()
        t[0] = 7_000 + k * 1_000
        ticks.tick(k)
    assert ticks.missing == 3  # the periods without a command
    assert ticks.late == 3  # 2 + 1 extra commands
