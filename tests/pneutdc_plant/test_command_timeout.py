"""The realtime plant's own command timeout (ROS-free core, injected clock): issue 14."""

from __future__ import annotations

import pytest

from pneutdc_common.errors import ParameterError
from pneutdc_plant.pacing import CommandTimeout

MS = 1_000_000


class Clock:
    def __init__(self) -> None:
        self.ns = 0

    def __call__(self) -> int:
        return self.ns


def run(guard: CommandTimeout, clock: Clock, ticks: int, latest: float) -> list[float]:
    """``ticks`` ticks 1 ms apart without a command."""
    out = []
    for _ in range(ticks):
        clock.ns += MS
        out.append(guard.tick(latest))
    return out


def test_commands_stopping_send_the_valve_to_bias_after_10_samples_and_10_ms():
    clock = Clock()
    guard = CommandTimeout(10, MS, 2.5, clock_ns=clock)
    guard.command()
    out = run(guard, clock, 15, 3.7)
    assert out[:10] == [3.7] * 10  # 10 samples may pass without a command
    assert out[10:] == [2.5] * 5  # the 11th, 11 ms after the last command: the bias
    assert guard.timed_out and guard.events == 1 and guard.bias_outputs == 5
    assert guard.history == [[0, 11 * MS, None]]
    guard.command()  # commands return: the held command again at once
    assert guard.tick(3.1) == 3.1 and not guard.timed_out
    assert guard.history == [[0, 11 * MS, 15 * MS]]
    assert run(guard, clock, 30, 3.1)[-1] == 2.5 and guard.events == 2  # a second timeout


def test_a_burst_of_ticks_after_a_pause_of_the_machine_does_not_trip():
    # The whole machine stopped 50 ms (no node ran); the plant then catches up its ticks
    # at once, the chain answering each: never 10 ticks without a command.
    clock = Clock()
    guard = CommandTimeout(10, MS, 2.5, clock_ns=clock)
    guard.command()
    clock.ns += 50 * MS
    for _ in range(50):
        assert guard.tick(3.0) == 3.0
        guard.command()
    assert guard.events == 0
    # ticks alone, without the clock moving (a burst with no answers), do not trip either
    for _ in range(30):
        assert guard.tick(3.0) == 3.0
    assert guard.events == 0
    clock.ns += 11 * MS  # ... until the clock time has passed too
    assert guard.tick(3.0) == 2.5


def test_a_command_timeout_below_one_sample_is_refused():
    with pytest.raises(ParameterError, match='command_timeout_samples'):
        CommandTimeout(0, MS, 2.5)


def test_before_the_first_command_nothing_times_out():
    # The start of a realtime run: samples flow before the chain is active. Catches a
    # timeout armed at construction (an ERROR at the start of every run).
    clock = Clock()
    guard = CommandTimeout(10, MS, 2.5, clock_ns=clock)
    out = run(guard, clock, 50, 2.5)
    assert out == [2.5] * 50 and not guard.timed_out and guard.events == 0
    guard.command()
    out = run(guard, clock, 12, 3.0)
    assert out[:10] == [3.0] * 10 and out[10:] == [2.5] * 2 and guard.events == 1


def test_ticks_and_clock_time_each_bound_the_timeout_on_their_own():
    # Both must pass: N ticks and N periods. Run together (one tick a period) each check
    # hides an off-by-one in the other, so each is pushed to its boundary alone.
    for n in (1, 3, 10):
        # the clock far past the limit (the plant paused), then ticks without a command:
        # the n ticks may pass, the (n+1)-th is the bias. Catches > n ticks read as >= n,
        # a count that starts at 1 or steps by 2.
        clock = Clock()
        guard = CommandTimeout(n, MS, 2.5, clock_ns=clock)
        guard.command()
        clock.ns += 100 * MS
        assert [guard.tick(3.0) for _ in range(n)] == [3.0] * n, n
        assert guard.tick(3.0) == 2.5 and guard.events == 1, n
        # ticks far past n, the clock exactly at the limit: held; 1 ns more: the bias.
        # Catches > n periods read as >= n periods.
        clock = Clock()
        guard = CommandTimeout(n, MS, 2.5, clock_ns=clock)
        guard.command()
        assert [guard.tick(3.0) for _ in range(3 * n + 5)] == [3.0] * (3 * n + 5)
        clock.ns = n * MS
        assert guard.tick(3.0) == 3.0 and not guard.timed_out, n
        clock.ns += 1
        assert guard.tick(3.0) == 2.5 and guard.timed_out, n
        # a command resets the tick count: n more ticks held after it
        guard.command()
        clock.ns += 100 * MS
        assert [guard.tick(3.0) for _ in range(n)] == [3.0] * n, n
        assert guard.tick(3.0) == 2.5 and guard.events == 2, n


def test_the_limit_is_samples_times_the_period():
    # 5 samples of 2 ms: 10 ms. Catches the limit computed as samples / period.
    clock = Clock()
    guard = CommandTimeout(5, 2 * MS, 2.5, clock_ns=clock)
    guard.command()
    assert [guard.tick(3.0) for _ in range(20)] == [3.0] * 20  # ticks, no clock time
    clock.ns = 10 * MS
    assert guard.tick(3.0) == 3.0
    clock.ns += 1
    assert guard.tick(3.0) == 2.5
    assert CommandTimeout(1, 1, 2.5).limit_ns == 1  # the smallest settings are accepted


def test_a_new_guard_reports_no_timeout():
    # Catches a flag that starts as None (a report would say "None", not False).
    guard = CommandTimeout(10, MS, 2.5, clock_ns=Clock())
    assert guard.timed_out is False and guard.events == 0 and guard.history == []


def test_bad_settings_are_refused_with_their_name_and_unit():
    # Catches the name or the unit dropped from the message.
    with pytest.raises(ParameterError, match=r'command_timeout_samples must be >= 1 samples'):
        CommandTimeout(0, MS, 2.5)
    with pytest.raises(ParameterError, match=r'period_ns must be >= 1 ns'):
        CommandTimeout(3, 0, 2.5)


def test_the_history_keeps_the_first_100_timeouts_and_each_ends_once():
    # Catches a history that grows past 100, and a recovery written over the 100th
    # timeout's end when the 101st timeout ends (the end is written only while open).
    clock = Clock()
    guard = CommandTimeout(1, MS, 2.5, clock_ns=clock)
    ends = []
    for _ in range(105):
        guard.command()
        clock.ns += 5 * MS
        guard.tick(3.0)
        guard.tick(3.0)
        assert guard.timed_out
        clock.ns += 1 * MS
        ends.append(clock.ns)
    guard.command()
    assert guard.events == 105 and len(guard.history) == 100
    assert [h[2] for h in guard.history] == ends[:100]


def test_armed_from_the_start_a_source_sends_the_bias_before_any_command():
    # The sensor bridge: a DAQ's analog output at power-on need not be the bias, so no
    # command for 10 scans and 10 ms from the start is a timeout too. Catches the flag
    # being ignored (the DAQ output left at its power-on value until the chain commands).
    clock = Clock()
    guard = CommandTimeout(10, MS, 2.5, clock_ns=clock, armed=True)
    out = run(guard, clock, 12, 0.0)
    assert out[:10] == [0.0] * 10 and out[10:] == [2.5] * 2 and guard.events == 1
    guard.command()
    assert guard.tick(3.0) == 3.0 and not guard.timed_out
