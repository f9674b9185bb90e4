"""The sample clock shared by plant_sim and the fake DAQ, in a clock the test sets."""

from __future__ import annotations

import pytest

from pneutdc_plant.pacing import LockstepPacer, RealtimeTicks, StartGate


def test_start_gate_waits_for_the_graph_then_starts_once(clock):
    gate = StartGate(20.0, clock)
    clock.t = 5.0
    assert gate.poll(False) is None and not gate.started
    assert gate.poll(True) == 'ready' and gate.started
    assert gate.poll(True) is None  # once


def test_start_gate_starts_anyway_after_the_delay(clock):
    gate = StartGate(20.0, clock)
    clock.t = 19.99
    assert gate.poll(False) is None
    clock.t = 20.0
    assert gate.poll(False) == 'timeout'


def _lockstep(latency: int, commands: int) -> tuple[list[float], LockstepPacer]:
    """Samples as plant_sim produces them, with command j = 10 + j answering sample j."""
    pacer = LockstepPacer(latency, 2.5, 1.0, lambda: 0.0)
    applied = []
    pacer.published()  # sample 0
    answered = 0
    while len(applied) < commands:
        command = pacer.next_command()
        if command is None:
            pacer.command(10.0 + answered)
            answered += 1
            continue
        applied.append(command)
        pacer.published()
    return applied, pacer


def test_the_command_of_sample_j_acts_from_sample_j_plus_latency():
    applied, pacer = _lockstep(1, 6)
    # interval k -> k+1 is driven by the command of sample k - 1 (the idle one at first)
    assert applied == [2.5, 10.0, 11.0, 12.0, 13.0, 14.0]
    applied, _ = _lockstep(0, 4)
    assert applied == [10.0, 11.0, 12.0, 13.0]
    applied, _ = _lockstep(3, 6)
    assert applied == [2.5, 2.5, 2.5, 10.0, 11.0, 12.0]


def test_at_most_latency_plus_one_samples_are_in_flight():
    pacer = LockstepPacer(1, 2.5, 1.0, lambda: 0.0)
    pacer.published()
    assert pacer.next_command() == 2.5
    pacer.published()
    assert pacer.next_command() is None  # two samples out, none answered: wait
    assert pacer.sent - pacer.received == 2


def test_a_missing_command_is_held_after_the_timeout_and_counted(clock):
    pacer = LockstepPacer(1, 2.5, 1.0, clock)
    pacer.published()
    pacer.next_command()
    pacer.published()
    pacer.command(3.0)
    assert pacer.next_command() == 3.0
    pacer.published()
    clock.t = 0.99
    assert not pacer.hold_if_late() and pacer.next_command() is None
    clock.t = 1.0
    assert pacer.hold_if_late() and pacer.missing == 1
    assert pacer.next_command() == 3.0  # the last command, held
    # the last sample's command late too: held, the latest, one more missing. Catches the
    # hold counting 1 instead of one more, and holding nothing (None).
    clock.t = 2.0
    assert pacer.hold_last_if_late() and pacer.missing == 2
    assert pacer.latest == 3.0 and pacer.answered


def test_the_run_ends_only_when_the_last_sample_is_answered_or_its_command_timed_out(clock):
    # With a latency of 1 the next interval needs only the command of the sample before
    # the newest: the last sample's own answer must still be waited for, or the chain is
    # deactivated before it answers (a lockstep bag then ends with the bias, not the answer).
    pacer = LockstepPacer(1, 2.5, 1.0, clock)
    pacer.published()
    assert pacer.next_command() == 2.5 and not pacer.answered  # ready, but not answered
    clock.t = 0.99
    assert not pacer.hold_last_if_late()
    clock.t = 1.0
    assert pacer.hold_last_if_late() and pacer.answered and pacer.missing == 1
    assert not pacer.hold_last_if_late()  # once
    pacer.published()
    pacer.command(2.7)
    assert pacer.answered and not pacer.hold_last_if_late()


def test_realtime_ticks_count_missed_and_late_commands_and_lateness():
    t = [0]
    ticks = RealtimeTicks(1_000_000, clock_ns=lambda: t[0])
    ticks.start()
    ticks.tick(0)
    ticks.arrived()
    t[0] = 1_000_000
    ticks.tick(1)  # one command in the period: on time
    t[0] = 2_000_000
    ticks.tick(2)  # none: missed
    ticks.arrived()
    ticks.arrived()
    t[0] = 3_200_000
    ticks.tick(3)  # two: one of them late; this tick 0.2 ms late
    assert (ticks.missing, ticks.late) == (1, 1)
    assert ticks.lateness.max_ns == 200_000
    assert ticks.remaining_ns(4) == 800_000


def test_late_ticks_are_counted_in_episodes_and_the_longest_keeps_its_own_peak():
    # A run of ticks more than a period late is one episode; a tick exactly a period late is
    # on time; the longest episode's length and peak go together (a later, shorter episode
    # with a higher peak does not replace the peak); the spare time is that peak over that
    # length. Catches an episode counted per late tick, a run that is not reset by a tick on
    # time, a peak taken from another episode, and an estimate from the wrong figures.
    t = [0]
    ticks = RealtimeTicks(1_000_000, clock_ns=lambda: t[0])
    ticks.start()
    assert ticks.episode_summary() == {'late_episodes': 0, 'behind_now_ticks': 0}

    def at(k, late_ns):
        t[0] = k * 1_000_000 + late_ns
        ticks.tick(k)

    at(0, 1_000_000)  # exactly one period late: not late
    stall = (6_000_000, 4_800_000, 3_600_000, 2_400_000, 1_200_000)
    for k, late in zip(range(1, 6), stall, strict=True):
        at(k, late)  # a 6 ms stall caught up at 1.2 ms a tick: 5 late ticks
    at(6, 0)
    for k, late in zip(range(7, 10), (9_000_000, 5_000_000, 1_100_000), strict=True):
        at(k, late)  # 3 late ticks, a higher peak
    at(10, 500_000)
    assert ticks.lateness.count_above(ticks.period_ns) == 8
    assert ticks.episode_summary() == {
        'late_episodes': 2,
        'behind_now_ticks': 0,
        'longest_late_episode_ticks': 5,
        'longest_late_episode_peak_ms': 6.0,
        'spare_fraction_estimate': 1.2,
    }
    for k in range(11, 17):
        at(k, 20_000_000 - (k - 11) * 3_000_000)  # 6 late ticks, under way: no estimate yet
    summary = ticks.episode_summary()
    assert (summary['late_episodes'], summary['behind_now_ticks']) == (3, 6)
    assert summary['longest_late_episode_ticks'] == 5  # the longest that has ended
    at(17, 0)  # caught up: now the longest
    summary = ticks.episode_summary()
    assert summary['behind_now_ticks'] == 0
    assert summary['longest_late_episode_ticks'] == 6
    assert summary['longest_late_episode_peak_ms'] == 20.0
    assert summary['spare_fraction_estimate'] == pytest.approx(20.0 / 6, abs=1e-4)


def test_a_single_late_tick_is_an_episode_and_of_two_as_long_the_later_is_the_longest():
    # Catches an episode counted from its second late tick on, and a tie kept on the older
    # episode (the later one, as long, is the loop's present state).
    t = [0]
    ticks = RealtimeTicks(1_000_000, clock_ns=lambda: t[0])
    ticks.start()
    for k, late in enumerate((0, 3_000_000, 0, 2_000_000, 0)):  # two single late ticks
        t[0] = k * 1_000_000 + late
        ticks.tick(k)
    summary = ticks.episode_summary()
    assert summary['late_episodes'] == 2
    assert (summary['longest_late_episode_ticks'], summary['longest_late_episode_peak_ms']) == (
        1,
        2.0,
    )


def test_a_loop_behind_its_clock_is_reported_each_time_and_a_loop_on_time_is_not():
    # The plant's WARN: more than 1 % of the ticks since the last report a period late (not
    # 1 % exactly), counted afresh for each report; without an ended episode the line says
    # how far behind, not a spare time (a loop that never caught up has none).
    t = [0]
    ticks = RealtimeTicks(1_000_000, clock_ns=lambda: t[0])
    ticks.start()
    for k in range(100):
        t[0] = k * 1_000_000 + (2_000_000 if k == 50 else 0)  # 1 late tick in 100: 1 %
        ticks.tick(k)
    assert ticks.behind() is None
    for k in range(100, 200):
        t[0] = k * 1_000_000 + (2_000_000 if k in (150, 160) else 0)  # 2 in 100
        ticks.tick(k)
    line = ticks.behind()
    assert line is not None and line.startswith('behind the wall clock: 2 of the last 100 ')
    assert 'about 200 % of a period to spare' in line  # 2 ms late, caught up at once
    assert ticks.behind() is None  # nothing new
    for k in range(200, 300):
        t[0] = k * 1_000_000 + 1_000_000 + (k - 199) * 50_000  # falling behind for good
        ticks.tick(k)
    line = ticks.behind()
    assert line is not None and 'not caught up yet: 100 samples behind, 6.0 ms at worst' in line


def test_a_command_that_comes_early_acts_only_when_its_sample_is_due():
    # A fast chain (or the four-mount table, which waits for several commands per sample)
    # has a sample's answer in before the pacer is asked: with a latency of 1 it must still
    # act one interval later. Catches a pacer that applies whatever has come (due counted
    # from the wrong end, popping while anything waits, one too many, a counter reset).
    pacer = LockstepPacer(1, 2.5, 1.0, lambda: 0.0)
    pacer.published()  # sample 0
    pacer.command(10.0)  # its answer, in at once
    assert pacer.next_command() == 2.5  # the interval 0-1 still runs on the idle command
    applied = []
    for k in range(1, 8):
        pacer.published()  # sample k
        pacer.command(10.0 + k)  # its answer, in at once
        applied.append(pacer.next_command())
    # interval k -> k+1 is driven by the answer to sample k - 1, never by sample k's
    assert applied == [10.0 + k - 1 for k in range(1, 8)]
