"""The sample clock of a simulated sample source: ``plant_sim`` and the fake DAQ (ROS-free).

Both nodes produce one sample per period and take one valve command per sample. They share
how that is paced:

* :class:`StartGate`: the run starts once the graph around the source is ready, or after
  ``start_delay`` seconds in any case (then with the valve at its bias);
* :class:`LockstepPacer`: in lockstep, sample k + 1 is produced only once the command it
  depends on has arrived. The command computed from sample j acts over the interval that
  starts at sample j + ``latency``, so ``latency`` + 1 samples are in flight. A command that
  does not come within ``timeout`` seconds is replaced by the last one and counted missing;
* :class:`CommandTimeout`: in realtime, the valve goes to its bias when commands stop;
* :class:`RealtimeTicks`: in realtime, samples are due every period on the clock; the
  commands that arrived in each period are counted (none: missed its deadline; more than
  one: the extra ones came late) and the lateness of every tick is measured.

Each takes an injected clock, so the rules are tested without a graph and without sleeping.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence
import time

from pneutdc_common.safety import Clock
from pneutdc_common.timing import LatencyHistogram
from pneutdc_common.validation import as_int_at_least, as_nonnegative, as_positive

__all__ = [
    'BEHIND_FRACTION',
    'CommandTimeout',
    'LockstepPacer',
    'RealtimeTicks',
    'SoleCommander',
    'StartGate',
]


class StartGate:
    """Start when ready, or after ``start_delay`` seconds anyway.

    Examples
    --------
    >>> t = [0.0]
    >>> gate = StartGate(20.0, clock=lambda: t[0])
    >>> gate.poll(False), gate.started
    (None, False)
    >>> t[0] = 20.5; gate.poll(False), gate.started
    ('timeout', True)
    """

    def __init__(self, start_delay: float, clock: Clock = time.monotonic) -> None:
        self.start_delay = as_nonnegative('start_delay', start_delay, 's')
        self._clock = clock
        self._t0 = clock()
        self.started = False

    @property
    def waited(self) -> float:
        """Seconds since the gate was made."""
        return self._clock() - self._t0

    def poll(self, ready: bool) -> str | None:
        """None while waiting; ``'ready'`` or ``'timeout'`` once (then it has started)."""
        if self.started:
            return None
        if not ready and self.waited < self.start_delay:
            return None
        self.started = True
        return 'ready' if ready else 'timeout'


class LockstepPacer:
    """Lockstep pacing: at most ``latency`` + 1 samples in flight; the latest command acts.

    Parameters
    ----------
    latency : int
        Samples from reading sample j to its command taking effect (>= 0).
    idle : float
        Command before the first one has come (the valve's bias voltage).
    timeout : float
        Seconds to wait for a command before holding the last one (counted missing).
    clock : callable, optional
        Time source [s] (default ``time.monotonic``).

    Notes
    -----
    Commands answer the published samples in order. The next interval may be simulated once
    no more than ``latency`` published samples wait for their command; the command then
    acting is the latest received, which is the one computed from the sample ``latency``
    before the newest (the source advances the moment a command makes it ready). A sample
    that is lost on the way out (a fake DAQ's lost scan) expects no command: it is not
    :meth:`published`.

    Examples
    --------
    >>> p = LockstepPacer(latency=1, idle=2.5, timeout=1.0, clock=lambda: 0.0)
    >>> p.published(); p.next_command()      # sample 0 out; interval 0-1 uses the idle command
    2.5
    >>> p.published(); p.next_command() is None   # interval 1-2 needs the command of sample 0
    True
    >>> p.command(2.6); p.next_command()
    2.6
    """

    def __init__(
        self, latency: int, idle: float, timeout: float, clock: Clock = time.monotonic
    ) -> None:
        self.latency = as_int_at_least('command_latency', latency, 0, 'samples')
        self.timeout = as_positive('command_timeout', timeout, 's')
        self._clock = clock
        self._progress = clock()
        #: Samples published, commands received (held ones included), commands held.
        self.sent = 0
        self.received = 0
        self.missing = 0
        #: The command acting now (the idle one before the first has acted).
        self.applied = float(idle)
        #: The latest command received (what a missing one is replaced by).
        self.latest = float(idle)
        self._waiting: deque[float] = deque()  # received, not acted on yet
        self._acted = 0  # commands taken out of _waiting

    def published(self) -> None:
        """A sample that expects a command went out."""
        self.sent += 1

    def command(self, value: float) -> None:
        """A command arrived (the n-th answers the n-th published sample)."""
        self._waiting.append(value)
        self.latest = value
        self.received += 1
        self._progress = self._clock()

    def restart_wait(self) -> None:
        """Start the command timeout afresh (when the run starts)."""
        self._progress = self._clock()

    @property
    def ready(self) -> bool:
        """True when the next interval may be simulated."""
        return self.sent - self.received <= self.latency

    def next_command(self) -> float | None:
        """The command for the interval after the newest sample; None until it arrived.

        That is the command answering sample ``sent - 1 - latency`` (the idle one before
        it exists), even when later commands have come already: a source that waits for
        several commands per sample (the four-mount table) must not apply one mount's next
        command early.
        """
        if not self.ready:
            return None
        due = self.sent - self.latency  # commands that have acted once this interval starts
        while self._acted < due and self._waiting:
            self.applied = self._waiting.popleft()
            self._acted += 1
        return self.applied

    def stalled(self) -> bool:
        """True when no command came for ``timeout`` seconds (since the last or the start)."""
        return self._clock() - self._progress >= self.timeout

    def hold_if_late(self) -> bool:
        """Call periodically: after ``timeout`` without the command, hold the last one.

        Returns True when it did (the hold counts as a missing command).
        """
        if not self.stalled():
            return False
        self._progress = self._clock()
        if self.ready:
            return False
        self.missing += 1
        self.command(self.latest)
        return True

    @property
    def answered(self) -> bool:
        """True when every published sample has had its command (held ones included)."""
        return self.received >= self.sent

    def hold_last_if_late(self) -> bool:
        """After the last sample: its command, late by ``timeout``, is held (missing).

        :meth:`hold_if_late` waits only for the commands the next interval needs; the last
        sample's command is needed by no interval, but the run is over only once it came.
        """
        if self.answered or not self.stalled():
            return False
        self.missing += 1
        self.command(self.latest)
        return True


#: Share of a report's ticks more than a period late beyond which the loop is behind its clock.
BEHIND_FRACTION = 0.01


class RealtimeTicks:
    """Realtime pacing: sample k is due at ``start + k * period``; commands counted per tick.

    Parameters
    ----------
    period_ns : int
        Sample period [ns].
    clock_ns : callable, optional
        Time source [ns] (default ``time.monotonic_ns``).

    Examples
    --------
    >>> t = [0]
    >>> ticks = RealtimeTicks(1_000_000, clock_ns=lambda: t[0])
    >>> ticks.start(); ticks.tick(0)            # sample 0, on time
    >>> ticks.arrived(); t[0] = 1_000_000; ticks.tick(1)
    >>> t[0] = 2_500_000; ticks.tick(2)          # no command in the last period, 0.5 ms late
    >>> ticks.missing, ticks.late, ticks.lateness.max_ns
    (1, 0, 500000)

    Ticks more than a period late come in *episodes*: the process is held off (a pause of the
    machine, a long callback), the samples of the pause are then produced in a burst, and
    the loop is back on time only once it has caught up. A loop that needs a fraction
    ``1 - h`` of each period catches up ``h / (1 - h)`` of a period per tick worked, so a
    stall of ``L`` periods is followed by about ``L / h`` late ticks: the longest episode's
    peak over its length estimates the spare time ``h`` (:meth:`episode_summary`).

    >>> t[0] = 12_000_000; ticks.tick(3)         # a 9 ms stall ...
    >>> for k in range(4, 14): t[0] += 100_000; ticks.tick(k)   # ... then the burst
    >>> ticks.late_episodes, ticks.longest_episode, ticks.longest_peak_ns
    (1, 9, 9000000)
    """

    def __init__(self, period_ns: int, clock_ns: Callable[[], int] = time.monotonic_ns) -> None:
        self.period_ns = as_int_at_least('period_ns', period_ns, 1, 'ns')
        self._clock_ns = clock_ns
        self._start = 0
        self._arrived = 0
        self.missing = 0
        self.late = 0
        self.lateness = LatencyHistogram()
        self._reported = (0, 0)
        self.late_episodes = 0  # runs of consecutive ticks more than a period late
        self.longest_episode = 0  # ticks of the longest run that has ended (caught up)
        self.longest_peak_ns = 0  # the worst lateness in that run [ns]
        self._run = 0
        self._peak = 0

    def start(self) -> None:
        """Sample 0 is due now."""
        self._start = self._clock_ns()

    def remaining_ns(self, k: int) -> int:
        """Nanoseconds until sample ``k`` is due (<= 0: it is due)."""
        return self._start + k * self.period_ns - self._clock_ns()

    def arrived(self) -> None:
        """A command arrived."""
        self._arrived += 1

    def late_since_last(self) -> tuple[int, int]:
        """Ticks more than a period late, and ticks, since the last call: is the loop on time.

        A tick more than a period after its wall-clock time is a deadline missed even when
        its command came in time (the loop is behind the clock: a machine too slow for it, or
        a pause of the machine). For the plant's report, once a second.

        Examples
        --------
        >>> t = [0]
        >>> ticks = RealtimeTicks(1_000_000, clock_ns=lambda: t[0])
        >>> ticks.start(); ticks.tick(0); t[0] = 3_000_000; ticks.tick(1); ticks.tick(2)
        >>> ticks.late_since_last(), ticks.late_since_last()
        ((1, 3), (0, 0))
        """
        late = self.lateness.count_above(self.period_ns)
        count = self.lateness.count
        out = (late - self._reported[0], count - self._reported[1])
        self._reported = (late, count)
        return out

    def behind(self) -> str | None:
        """Whether the loop kept its clock since the last call: None, or why not (one line).

        Behind: more than :data:`BEHIND_FRACTION` of the ticks since the last call were
        more than a period late (:meth:`late_since_last`). The line names how many, and
        how far behind the loop is when it has not caught up yet, or else the spare time per
        sample that the longest episode showed when it caught up. For the plant's report,
        once a second: a loop that answers every sample but not on the clock is not "OK".

        Examples
        --------
        >>> t = [0]
        >>> ticks = RealtimeTicks(1_000_000, clock_ns=lambda: t[0])
        >>> ticks.start(); ticks.tick(0); ticks.behind() is None
        True
        >>> t[0] = 21_000_000; ticks.tick(1)       # held off 20 ms
        >>> for k in range(2, 50): t[0] += 800_000; ticks.tick(k)
        >>> print(ticks.behind())
        behind the wall clock: 49 of the last 49 samples more than a period late (not caught \
up yet: 49 samples behind, 20.0 ms at worst)
        >>> for k in range(50, 100): t[0] += 800_000; ticks.tick(k)
        >>> print(ticks.behind())
        behind the wall clock: 46 of the last 50 samples more than a period late (the longest \
episode: 95 samples, up to 20.0 ms behind, about 21 % of a period to spare per sample)
        >>> ticks.behind() is None                # nothing since
        True
        """
        late, count = self.late_since_last()
        if not count or late <= BEHIND_FRACTION * count:
            return None
        why = f'behind the wall clock: {late} of the last {count} samples more than a period late'
        ep = self.episode_summary()
        if not self._run and 'spare_fraction_estimate' in ep:
            return (
                f'{why} (the longest episode: {ep["longest_late_episode_ticks"]} samples, up to '
                f'{ep["longest_late_episode_peak_ms"]:.1f} ms behind, about '
                f'{100.0 * ep["spare_fraction_estimate"]:.0f} % of a period to spare per sample)'
            )
        return (
            f'{why} (not caught up yet: {self._run} samples behind, {self._peak / 1e6:.1f} ms '
            'at worst)'
        )

    def episode_summary(self) -> dict[str, float]:
        """The episodes of lateness: how often the loop fell behind, how long it took back.

        Returns
        -------
        dict
            ``late_episodes`` (count, the one under way included) and ``behind_now_ticks``
            (the late ticks of the episode under way, 0 when on time); once an episode has
            ended, ``longest_late_episode_ticks`` and ``longest_late_episode_peak_ms`` of the
            longest that ended and ``spare_fraction_estimate``: that peak over its length in
            periods, the share of a period the loop had to spare while it caught up (about 1
            minus its CPU load). A loop that never catches up has no estimate: it has no
            time to spare.

        Examples
        --------
        >>> t = [0]
        >>> ticks = RealtimeTicks(1_000_000, clock_ns=lambda: t[0])
        >>> ticks.start(); t[0] = 20_000_000; ticks.tick(0)   # held off 20 ms
        >>> for k in range(1, 101): t[0] += 800_000; ticks.tick(k)   # 0.8 ms per sample
        >>> ticks.episode_summary()
        {'late_episodes': 1, 'behind_now_ticks': 0, 'longest_late_episode_ticks': 95, \
'longest_late_episode_peak_ms': 20.0, 'spare_fraction_estimate': 0.2105}
        """
        out: dict[str, float] = {
            'late_episodes': self.late_episodes,
            'behind_now_ticks': self._run,
        }
        if self.longest_episode:
            peak_periods = self.longest_peak_ns / self.period_ns
            out['longest_late_episode_ticks'] = self.longest_episode
            out['longest_late_episode_peak_ms'] = self.longest_peak_ns / 1e6
            out['spare_fraction_estimate'] = round(peak_periods / self.longest_episode, 4)
        return out

    def tick(self, k: int) -> None:
        """Sample ``k`` is being produced now: account for the commands of the last period.

        The command for sample k - 1 should have come during the last period: none means it
        missed its deadline (the valve holds the old one), more than one means the extra
        ones came after theirs.
        """
        lateness = self._clock_ns() - (self._start + k * self.period_ns)
        self.lateness.add(lateness)
        if lateness > self.period_ns:
            if self._run == 0:
                self.late_episodes += 1
            self._run += 1
            self._peak = max(self._peak, lateness)
        elif self._run:  # caught up: the episode is over
            if self._run >= self.longest_episode:
                self.longest_episode = self._run
                self.longest_peak_ns = self._peak
            self._run = self._peak = 0
        if k > 0:
            if self._arrived == 0:
                self.missing += 1
            elif self._arrived > 1:
                self.late += self._arrived - 1
            self._arrived = 0


class CommandTimeout:
    """The rig side's own safe state: no valve command for too long -> the valve to bias.

    A sample source that holds the latest command (realtime ``plant_sim``) must not hold a
    driving voltage when the controller is gone (a pulled cable, a dead node): after more
    than ``samples`` ticks *and* more than ``samples`` periods of clock time without a
    command, :meth:`output` is the bias on every tick until a command comes. Both must pass:
    ticks alone would trip when the source catches up a burst of ticks after a pause of the
    machine; clock time alone would trip on the pause itself, when no node ran at all.
    It arms with the first command: before it, the held input is the bias anyway, and the
    start of a run (the chain activates once samples flow) is no timeout. A source whose
    output is not the bias before the first command (a DAQ's analog output at power-on) is
    armed from the start (``armed``): it then sends the bias until the chain commands.

    Parameters
    ----------
    samples : int
        Ticks without a command that may pass (10 at 1 kHz: 10 ms).
    period_ns : int
        Sample period [ns].
    bias : float
        Valve input that holds the chamber.
    clock_ns : callable
        Clock [ns] (``time.monotonic_ns``; a test passes its own).
    armed : bool
        Armed at construction, not by the first command.

    Examples
    --------
    >>> t = [0]
    >>> guard = CommandTimeout(3, 1_000_000, 2.5, clock_ns=lambda: t[0])
    >>> guard.command(); [guard.tick(3.1) for _ in range(3)]   # within 3 ticks: the command
    [3.1, 3.1, 3.1]
    >>> guard.tick(3.1)      # 4 ticks, but only 0 ms of clock time (a burst): still held
    3.1
    >>> t[0] = 4_000_000; guard.tick(3.1), guard.timed_out, guard.events
    (2.5, True, 1)
    >>> t[0] = 9_000_000; guard.command(); guard.tick(3.0), guard.timed_out, guard.bias_outputs
    (3.0, False, 1)
    >>> guard.history      # last command, timeout, the command that ended it [ns]
    [[0, 4000000, 9000000]]
    """

    def __init__(
        self,
        samples: int,
        period_ns: int,
        bias: float,
        clock_ns: Callable[[], int] = time.monotonic_ns,
        armed: bool = False,
    ) -> None:
        self.samples = as_int_at_least('command_timeout_samples', samples, 1, 'samples')
        self.limit_ns = self.samples * as_int_at_least('period_ns', period_ns, 1, 'ns')
        self.bias = float(bias)
        self._clock_ns = clock_ns
        self._since = 0
        self._last_ns = clock_ns()
        self._armed = bool(armed)  # (else by the first command)
        self.timed_out = False
        self.events = 0  # times it went to bias
        self.bias_outputs = 0  # ticks answered with the bias
        #: [clock of the last command, of the timeout, of the next command (None: none
        #: yet)] [ns] of the first 100 timeouts
        self.history: list[list[int | None]] = []

    def command(self) -> None:
        """A command arrived."""
        self._since = 0
        self._armed = True
        self._last_ns = self._clock_ns()
        if self.timed_out and self.history and self.history[-1][2] is None:
            self.history[-1][2] = self._last_ns
        self.timed_out = False

    def tick(self, latest: float) -> float:
        """The valve input for this tick: ``latest`` (the held command) or the bias."""
        self._since += 1
        if self._armed and not self.timed_out and self._since > self.samples:
            now = self._clock_ns()
            if now - self._last_ns > self.limit_ns:
                self.timed_out = True
                self.events += 1
                if len(self.history) < 100:
                    self.history.append([self._last_ns, now, None])
        if self.timed_out:
            self.bias_outputs += 1
            return self.bias
        return latest


class SoleCommander:
    """The rig side's other safe state: the valve follows one commander, or holds its bias.

    The valve command has one publisher by design (the compensator, or the excitation while
    commissioning). A second one (a second graph in the domain, a forger, a lab's test
    script) would drive the valve with the last command of either, and neither the chain's
    trip nor its bias would hold the valve: the compensator names the second publisher and
    goes to its safe state, but the other keeps commanding. So the rig side itself holds the
    bias while more than one node publishes the command topic (:meth:`publishers`, called
    by the node a few times a second with what the ROS graph shows), and says who they
    were. When one publisher is left it follows the commands again: the chain, tripped on
    the second publisher, sends only the bias until the operator re-arms it, so nothing
    re-arms by itself here either.

    Parameters
    ----------
    bias : float
        Valve input that holds the chamber [V] (or [Pa] with the ideal actuator).

    Examples
    --------
    >>> sole = SoleCommander(2.5)
    >>> sole.publishers(1); sole.output(3.1)
    3.1
    >>> sole.publishers(2, ['/compensator', '/forger']); sole.output(0.0)
    2.5
    >>> print(sole.message('/valve/command'))  # doctest: +ELLIPSIS
    /valve/command: 2 publishers (/compensator, /forger): valve at bias while more than one ...
    >>> sole.publishers(1); sole.output(2.5), sole.events, sole.bias_outputs, sole.names
    (2.5, 1, 1, ())
    """

    def __init__(self, bias: float) -> None:
        self.bias = float(bias)
        self.blocked = False
        #: Publishers seen at the last check, and their names while more than one.
        self.count = 0
        self.names: tuple[str, ...] = ()
        self.events = 0  # times it went to bias for a second publisher
        self.bias_outputs = 0  # valve inputs replaced by the bias

    def publishers(self, count: int, names: Sequence[str] = ()) -> None:
        """What the graph shows now: ``count`` publishers of the command topic, their names.

        Names are asked only when ``count`` is above one (naming the nodes costs more than
        counting them).
        """
        self.count = int(count)
        blocked = self.count > 1
        if blocked and not self.blocked:
            self.events += 1
        self.blocked = blocked
        self.names = tuple(names) if blocked else ()

    def output(self, latest: float) -> float:
        """The valve input: ``latest`` with one publisher, the bias with more."""
        if self.blocked:
            self.bias_outputs += 1
            return self.bias
        return latest

    def message(self, topic: str) -> str | None:
        """The ERROR while blocked (None: one publisher or none)."""
        if not self.blocked:
            return None
        who = f' ({", ".join(self.names)})' if self.names else ''
        return (
            f'{topic}: {self.count} publishers{who}: valve at bias while more than one commands it'
        )
