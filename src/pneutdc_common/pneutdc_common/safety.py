"""Safety building blocks of the loop nodes: latched faults, input silence, stale channels.

ROS-free, each with an injected clock (a callable returning seconds; ``time.monotonic`` in
a node, the table time in the offline simulator and in unit tests), so every safety rule
is stepped the same way by a node, by the simulator and by a test that runs in table time
without sleeping.

* :class:`FaultLatch`: a fault that holds until an explicit re-arm, with the record of every
  trip (reason, sample stamp, clock time). Every trip of a node goes through one latch, so
  a node reports all of its trips in one place.
* :class:`SilenceWatchdog`: "no input for ``timeout`` seconds", checked periodically. When
  the check itself runs late (the process, or the whole virtual machine, was paused), the
  messages that arrived meanwhile may not have been handled yet, so silence measured then
  would be a false alarm: that check gives no verdict.
* :class:`Starvation`: how long one input has been missing *while another kept arriving*.
  A pause of the whole process (or of the virtual machine, or of the sample source) stops
  every input at once and is not starvation: only the time between arrivals of the other
  inputs that are less than ``max_gap`` apart counts. That is what "stale" means below: a
  stalled estimator or TDC while the plant goes on, not a machine that was paused;
* :class:`StaleChannels`: which channel of a stamp-paired input has fallen behind the others
  (the state estimator's payload/accel and chamber/pressure).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
import time

from pneutdc_common.samples import PairedSample, StampPairer
from pneutdc_common.validation import as_int_at_least, as_positive

__all__ = [
    'Backlog',
    'Clock',
    'FaultLatch',
    'SilenceWatchdog',
    'StaleChannels',
    'Starvation',
    'Trip',
]

#: A clock: seconds from an arbitrary origin, never going backwards.
Clock = Callable[[], float]


@dataclass(frozen=True)
class Trip:
    """One trip of a :class:`FaultLatch`.

    Attributes
    ----------
    reason : str
        What happened, in words an operator can act on.
    stamp_ns : int or None
        Sample stamp at which it happened [ns] (None when a timer found it).
    time : float
        Clock time of the trip [s].
    """

    reason: str
    stamp_ns: int | None
    time: float


class FaultLatch:
    """A fault that latches: once tripped, it holds until :meth:`clear` (an explicit re-arm).

    Parameters
    ----------
    clock : callable, optional
        Time source of the trip records [s] (default ``time.monotonic``).

    Examples
    --------
    >>> latch = FaultLatch(clock=lambda: 2.0)
    >>> latch.trip('demand stale', stamp_ns=5), latch.trip('again')
    (True, False)
    >>> latch.fault, latch.tripped, len(latch.trips)
    ('demand stale', True, 1)
    >>> latch.clear(), latch.tripped
    ('demand stale', False)
    """

    def __init__(self, clock: Clock = time.monotonic) -> None:
        self._clock = clock
        self.fault: str | None = None
        #: Every trip since the start, oldest first (a re-arm does not erase them).
        self.trips: list[Trip] = []

    @property
    def tripped(self) -> bool:
        """True while a fault holds."""
        return self.fault is not None

    @property
    def last(self) -> Trip | None:
        """The most recent trip (None before the first)."""
        return self.trips[-1] if self.trips else None

    def trip(self, reason: str, stamp_ns: int | None = None) -> bool:
        """Latch ``reason``; True if this tripped the latch, False if it was already tripped.

        A second fault while tripped is not recorded: the first cause is the one to act on.
        """
        if self.fault is not None:
            return False
        self.fault = reason
        self.trips.append(Trip(reason, stamp_ns, self._clock()))
        return True

    def clear(self) -> str | None:
        """Re-arm; return the fault that was cleared (None if none held)."""
        fault, self.fault = self.fault, None
        return fault


class SilenceWatchdog:
    """Input silence, judged by a periodic check that knows when it ran late itself.

    Parameters
    ----------
    timeout : float
        Silence that counts as a fault [s].
    period : float
        Period of the check [s].
    clock : callable, optional
        Time source [s] (default ``time.monotonic``).
    slack : float
        A check more than ``slack`` periods after the previous one is late and gives no
        verdict (the process was paused: what arrived meanwhile is still queued).

    Examples
    --------
    >>> t = [0.0]
    >>> w = SilenceWatchdog(0.5, 0.1, clock=lambda: t[0])
    >>> w.check()                   # nothing has arrived yet: no verdict
    >>> w.arrived(); t[0] = 0.3; w.check()
    >>> t[0] = 0.4; w.check(); t[0] = 0.5; w.check(); t[0] = 0.6; round(w.check(), 3)
    0.6
    >>> t[0] = 5.0; w.check()       # this check itself is late: no verdict
    >>> w.late_checks
    1
    """

    def __init__(
        self, timeout: float, period: float, clock: Clock = time.monotonic, slack: float = 3.0
    ) -> None:
        self.timeout = as_positive('timeout', timeout, 's')
        self.period = as_positive('period', period, 's')
        self._clock = clock
        self._limit = slack * self.period
        self._last_check: float | None = None
        self._last_input: float | None = None
        self.late_checks = 0

    @property
    def started(self) -> bool:
        """True once an input has arrived (silence is only judged after that)."""
        return self._last_input is not None

    def arrived(self) -> None:
        """An input arrived now."""
        self._last_input = self._clock()

    def restart(self) -> None:
        """Give the input a fresh timeout from now (after a re-arm), if it ever arrived."""
        if self._last_input is not None:
            self._last_input = self._clock()

    def silence(self) -> float:
        """Seconds since the last input (0 before the first)."""
        if self._last_input is None:
            return 0.0
        return self._clock() - self._last_input

    def check(self) -> float | None:
        """Call once per period: the silence [s] if it exceeds ``timeout``, else None.

        None also when no input ever arrived, and for a check that came late.
        """
        now = self._clock()
        late = self._last_check is not None and now - self._last_check > self._limit
        self._last_check = now
        if late:
            self.late_checks += 1
            return None
        if self._last_input is None:
            return None
        silent = now - self._last_input
        return silent if silent > self.timeout else None


class Starvation:
    """Time an input has been missing while another input kept arriving [s].

    Each interval between two arrivals of the other inputs counts, but at most ``max_gap``:
    a pause of the process (or of the whole machine) counts as ``max_gap``, not as its
    length, so the burst after a pause is not starvation; a slow, irregular stream of the
    other inputs (a loaded machine) still counts, interval by interval.

    Parameters
    ----------
    max_gap : float
        The most one interval between arrivals of the other inputs counts [s].
    clock : callable, optional
        Time source [s] (default ``time.monotonic``).

    Examples
    --------
    >>> t = [0.0]
    >>> s = Starvation(0.005, clock=lambda: t[0])
    >>> for k in range(1, 11):            # the other input, every 1 ms: 10 ms of starvation
    ...     t[0] = k * 1e-3
    ...     s.other_arrived()
    >>> round(s.starved, 6)
    0.009
    >>> t[0] = 0.5; s.other_arrived(); round(s.starved, 6)   # a 490 ms pause counts 5 ms
    0.014
    >>> s.arrived(); s.starved
    0.0
    """

    def __init__(self, max_gap: float, clock: Clock = time.monotonic) -> None:
        self.max_gap = as_positive('max_gap', max_gap, 's')
        self._clock = clock
        self._last: float | None = None
        #: Seconds the input has been missing while the others arrived.
        self.starved = 0.0
        #: The longest starvation seen [s] (how close a rig runs to its ``stale_time``).
        self.longest = 0.0

    def arrived(self) -> None:
        """The awaited input arrived: not starved (counting starts again from now)."""
        self.starved = 0.0
        self._last = self._clock()

    def other_arrived(self) -> None:
        """Another input arrived now."""
        now = self._clock()
        if self._last is not None:
            self.starved += min(now - self._last, self.max_gap)
            if self.starved > self.longest:
                self.longest = self.starved
        self._last = now


class Backlog:
    r"""How far behind a stamped stream is being taken, against its own recent best [s].

    For each sample taken, :math:`d_k = t_k - s_k` (the clock when it is taken minus its
    stamp). An offset between the two clocks cancels: the smallest :math:`d` over the last
    ``window`` samples is the stream taken on time, and the backlog of sample :math:`k` is
    :math:`d_k - \min d`. A process that was held off for 15 ms and then takes the queued
    samples in a burst sees a backlog of about 15 ms on the first of them; so does a process
    whose publisher stalled and then caught up. A stream whose stamps run slower than the
    clock (a plant behind real time) adds at most its drift over ``window`` samples.

    Parameters
    ----------
    window : int
        Samples the best is taken over.
    clock : callable, optional
        Time source [s] (default ``time.monotonic``).

    Examples
    --------
    >>> t = [100.0]
    >>> b = Backlog(50, clock=lambda: t[0])
    >>> for k in range(10):                  # on time: 0.3 ms after the stamp, every 1 ms
    ...     t[0] = 100.0003 + k * 1e-3
    ...     _ = b.take(k * 1_000_000)
    >>> round(b.now * 1e3, 3)
    0.0
    >>> t[0] = 100.0303                      # held off for 20 ms: sample 10 is taken late
    >>> round(b.take(10_000_000) * 1e3, 3), round(b.longest * 1e3, 3)
    (20.0, 20.0)
    """

    def __init__(self, window: int, clock: Clock = time.monotonic) -> None:
        self.window = as_int_at_least('window', window, 1, 'samples')
        self._clock = clock
        self._k = 0
        self._best: deque[tuple[int, float]] = deque()  # (index, d), d increasing
        #: Backlog of the newest sample taken [s].
        self.now = 0.0
        #: The largest backlog seen [s].
        self.longest = 0.0

    def take(self, stamp_ns: int) -> float:
        """A sample with ``stamp_ns`` [ns] is taken now: its backlog [s]."""
        d = self._clock() - stamp_ns / 1e9
        k = self._k = self._k + 1
        best = self._best
        while best and best[-1][1] >= d:
            best.pop()
        best.append((k, d))
        while best[0][0] <= k - self.window:
            best.popleft()
        self.now = d - best[0][1]
        if self.now > self.longest:
            self.longest = self.now
        return self.now


class StaleChannels:
    """Pair stamped inputs and say which channel went stale (the estimator's boundary).

    A channel is stale when another has run more than ``limit`` sample periods ahead of it
    (by stamp, :meth:`StampPairer.behind`) and it has been starved for ``stale_time``: the
    others arrived for that long without it (:class:`Starvation`; a pause of the process
    and the burst after it are not staleness). The samples waiting for a stale channel are
    delivered at once with its values held. It recovers by itself: a late message of a
    stale channel counts as a sign of life.

    Parameters
    ----------
    pairer : StampPairer
        The validation and pairing of the inputs.
    limit : int
        Samples a channel may trail the newest before it can be stale.
    clock : callable, optional
        Time source [s] (default ``time.monotonic``).
    stale_time : float, optional
        Starvation that makes a trailing channel stale [s] (default one sample period).

    Examples
    --------
    >>> t = [0.0]
    >>> s = StaleChannels(StampPairer(('accel', 'pressure'), 1_000_000), 5, lambda: t[0])
    >>> # both in step for 3 samples, then the pressure stops: stale 5 samples behind
    >>> for k in range(3):
    ...     _ = s.push('accel', k * 1_000_000, (0.0,)), s.push('pressure', k * 1_000_000, (0.0,))
    >>> for k in range(3, 10):
    ...     t[0] += 0.001
    ...     held = s.push('accel', k * 1_000_000, (0.0,))
    >>> s.stale, s.events, [x.held for x in held]
    ('pressure', 1, [('pressure',)])
    """

    def __init__(
        self,
        pairer: StampPairer,
        limit: int,
        clock: Clock = time.monotonic,
        stale_time: float | None = None,
    ) -> None:
        self.pairer = pairer
        self.limit = int(limit)
        period = pairer.period / 1e9
        self.stale_time = period if stale_time is None else float(stale_time)
        self._clock = clock
        # Starvation of every channel (see Starvation), kept inline as it runs per message:
        # ``_fed`` is the time all inputs together have been arriving (pauses left out), and
        # a channel's starvation is ``_fed`` minus its value at the channel's last arrival.
        self._max_gap = 5 * period
        self._last_any: float | None = None
        self._fed = 0.0
        self._fed_at = dict.fromkeys(pairer.channels, 0.0)
        #: The stale channel now (None when none is).
        self.stale: str | None = None
        #: Times a channel went stale.
        self.events = 0

    @property
    def channels(self) -> Sequence[str]:
        """The paired channels."""
        return self.pairer.channels

    def push(self, channel: str, stamp: int, values: tuple[float, ...]) -> list[PairedSample]:
        """Add one message (see :meth:`StampPairer.push`); return the samples now complete."""
        pairer = self.pairer
        before = pairer.newest.get(channel)
        samples = pairer.push(channel, stamp, values)
        fed_at = self._fed_at
        if pairer.newest.get(channel) != before:  # a new valid message, paired or late
            now = self._clock()
            last, self._last_any = self._last_any, now
            if last is not None and now - last <= self._max_gap:
                self._fed += now - last
            fed_at[channel] = self._fed
        stale = None
        if self._fed - min(fed_at.values()) >= self.stale_time:
            for ch in pairer.behind(self.limit):
                if self._fed - fed_at[ch] >= self.stale_time:
                    stale = ch
        if stale is not None:
            samples += pairer.flush()
            if self.stale is None:
                self.events += 1
        self.stale = stale
        return samples
