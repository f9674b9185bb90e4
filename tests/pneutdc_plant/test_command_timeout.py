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
