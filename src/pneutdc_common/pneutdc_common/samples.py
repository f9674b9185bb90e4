"""The node boundary for sampled data: validate, order and pair samples by their time stamp.

ROS-free (plain Python). A node pushes every incoming message here as (channel, stamp,
values); :class:`StampPairer` returns the samples that are complete, in stamp order, one per
sample period. It enforces what a 1 kHz control loop needs of its inputs:

* a value that is NaN, infinite, or beyond the sensor's range is **rejected** (counted by
  channel and reason) and never reaches the controller;
* a stamp that is not after the last sample delivered (duplicate, late, backwards) is
  rejected: no sample is ever processed twice;
* a stamp that skips sample periods (lost samples) is **held over**: the missing periods are
  delivered with the last good values, flagged, so filters and integrators keep their time
  base; more than ``max_fill`` missing periods at once is a *jump*, delivered without fill;
* a stamp more than ``max_ahead`` periods beyond the last sample is rejected (one bad or
  forged stamp must not drag the time base into the future and lock out the real stream),
  unless ``resync`` messages in a row are that far ahead: then the stream really restarted
  and the pairer starts afresh;
* when one channel of a sample never arrives but a later sample is complete, the incomplete
  one is delivered with that channel held (``held`` > 0).

Stamps are integers in nanoseconds, the sample time (not the arrival time). Two drivers (or
a multiplexed ADC) do not stamp the channels of one sample identically: every stamp is
snapped to the sample grid of the *reference* channel (the first one), and belongs to the
sample whose grid time is within ``tolerance`` of it, after subtracting the channel's known
``offset``. A stamp further off the grid is rejected (``off_grid``), and the mean distance of
every channel from the grid is measured (:meth:`StampPairer.skew`), so the node can say by
how much two channels disagree. The grid follows the reference channel: a reference stamp
beyond the tolerance from its grid point starts the grid afresh there (``regrids``), so the
slow drift of a free-running clock does not accumulate. Stamps exactly on the grid (a
lockstep run, a DAQ counter) are unchanged.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
import math

from pneutdc_common.errors import ParameterError

__all__ = ['PairedSample', 'PairerCounters', 'SkewCheck', 'StampPairer']


@dataclass(frozen=True)
class PairedSample:
    """One complete sample.

    Attributes
    ----------
    stamp : int
        Sample time [ns].
    values : dict
        Channel name -> tuple of floats.
    held : tuple of str
        Channels whose values were held from the previous sample.
    fill : bool
        True for a sample period that no message covered (a lost sample, held over).
    """

    stamp: int
    values: dict[str, tuple[float, ...]]
    held: tuple[str, ...] = ()
    fill: bool = False


@dataclass
class PairerCounters:
    """Counts of what the pairer accepted and rejected."""

    accepted: dict[str, int] = field(default_factory=dict)
    non_finite: dict[str, int] = field(default_factory=dict)
    out_of_range: dict[str, int] = field(default_factory=dict)
    stale_stamp: dict[str, int] = field(default_factory=dict)
    far_ahead: dict[str, int] = field(default_factory=dict)
    off_grid: dict[str, int] = field(default_factory=dict)
    wrong_frame: dict[str, int] = field(default_factory=dict)
    #: Samples that jumped further than the plant can move (:class:`~pneutdc_common.
    #: conventions.StepCheck`).
    steps: dict[str, int] = field(default_factory=dict)
    regrids: int = 0
    resyncs: int = 0
    misaligned: int = 0
    delivered: int = 0
    held_channels: int = 0
    filled: int = 0
    jumps: int = 0
    #: Incomplete samples dropped because a missing channel had no value yet to hold (the
    #: first samples of a stream whose other channel came up later).
    unpaired: int = 0

    def rejected(self) -> int:
        """Total rejected messages (a pending message dropped as far ahead included)."""
        return (
            sum(self.non_finite.values())
            + sum(self.out_of_range.values())
            + sum(self.stale_stamp.values())
            + sum(self.far_ahead.values())
            + sum(self.off_grid.values())
            + sum(self.wrong_frame.values())
            + sum(self.steps.values())
        )

    def as_dict(self) -> dict[str, object]:
        """Flat dict for diagnostics."""
        return {
            'delivered': self.delivered,
            'rejected': self.rejected(),
            'non_finite': dict(self.non_finite),
            'out_of_range': dict(self.out_of_range),
            'stale_stamp': dict(self.stale_stamp),
            'far_ahead': dict(self.far_ahead),
            'off_grid': dict(self.off_grid),
            'wrong_frame': dict(self.wrong_frame),
            'steps': dict(self.steps),
            'regrids': self.regrids,
            'resyncs': self.resyncs,
            'misaligned_stamps': self.misaligned,
            'held_channels': self.held_channels,
            'filled_samples': self.filled,
            'jumps': self.jumps,
            'unpaired_at_start': self.unpaired,
        }


class StampPairer:
    """Pair the channels of each sample by stamp; validate, hold over, reject.

    Parameters
    ----------
    channels : sequence of str
        Channel names; a sample is complete when every channel has a value for its stamp.
    period_ns : int
        Sample period [ns].
    limits : mapping, optional
        Channel -> largest accepted magnitude of its values (sensor range): one number for
        all of a channel's values, or a tuple with one per value.
    max_fill : int
        Largest number of lost sample periods filled with held values at once.
    max_pending : int
        Incomplete samples kept waiting for their other channels.
    max_ahead : int
        Stamps more than this many periods beyond the last sample are rejected, unless
        ``resync`` messages in a row are that far ahead (the stream restarted).
    resync : int
        See ``max_ahead``.
    tolerance_ns : int
        Largest distance [ns] of a stamp (after its offset) from its sample's grid time;
        0 means exact stamps only. At most half a period.
    offsets_ns : mapping, optional
        Channel -> known stamp offset [ns] (how much later than the reference channel the
        channel stamps the same sample), subtracted before snapping.

    Examples
    --------
    >>> p = StampPairer(('accel', 'pressure'), 1_000_000)
    >>> p.push('accel', 0, (0.1,))
    []
    >>> [s.stamp for s in p.push('pressure', 0, (5.0,))]
    [0]
    >>> p.push('accel', 1_000_000, (float('nan'),)), p.counters.non_finite
    ([], {'accel': 1})
    """

    #: How fast the grid follows the reference channel's stamps (fraction per sample).
    GRID_GAIN = 0.05

    def __init__(
        self,
        channels: Sequence[str],
        period_ns: int,
        limits: Mapping[str, float | tuple[float, ...]] | None = None,
        max_fill: int = 20,
        max_pending: int = 50,
        max_ahead: int = 1000,
        resync: int = 20,
        tolerance_ns: int = 0,
        offsets_ns: Mapping[str, int] | None = None,
    ) -> None:
        if not channels:
            raise ParameterError('a StampPairer needs at least one channel')
        if int(period_ns) <= 0:
            raise ParameterError(f'sample period must be > 0 ns, got {period_ns}')
        self.channels = tuple(channels)
        self.period = int(period_ns)
        self.limits = dict(limits or {})
        self.max_fill = int(max_fill)
        self.max_pending = int(max_pending)
        self.max_ahead = int(max_ahead)
        self.resync = int(resync)
        #: Messages rejected so far, for any reason (a cheap "did anything change").
        self.rejections = 0
        self.tolerance = int(tolerance_ns)
        if not 0 <= 2 * self.tolerance <= self.period:
            raise ParameterError(
                f'stamp tolerance must be in [0, half a period] = [0, {self.period // 2}] ns, '
                f'got {tolerance_ns}'
            )
        self.offsets = {ch: int(v) for ch, v in (offsets_ns or {}).items()}
        unknown = set(self.offsets) - set(self.channels)
        if unknown:
            raise ParameterError(f'stamp offsets for unknown channels {sorted(unknown)}')
        self._anchor: int | None = None  # a grid time of the reference channel [ns]
        self._skew = dict.fromkeys(self.channels, 0.0)  # mean distance from the grid [ns]
        self._skew_n = dict.fromkeys(self.channels, 0)
        self._ahead_run = 0
        self.counters = PairerCounters()
        self._pending: dict[int, dict[str, tuple[float, ...]]] = {}
        self._last_stamp: int | None = None
        self._last_values: dict[str, tuple[float, ...]] = {}
        #: Channel -> newest stamp of a valid message [ns], paired or not: a message that
        #: comes after its sample was delivered without it (held over) still shows that
        #: the channel is alive. See :meth:`behind`.
        self.newest: dict[str, int] = {}

    @property
    def last_stamp(self) -> int | None:
        """Stamp of the last sample delivered [ns]."""
        return self._last_stamp

    def behind(self, limit: int) -> tuple[str, ...]:
        """Channels whose newest valid stamp trails the newest of all by > ``limit`` periods.

        The stamp half of a staleness test (the caller adds "and nothing arrived for a
        while", which needs a clock). It recovers by itself: once a held-over channel's
        messages come again, late or not, it is no longer behind.

        Examples
        --------
        >>> p = StampPairer(('accel', 'pressure'), 1)
        >>> for k in range(8):
        ...     _ = p.push('accel', k, (0.0,))
        >>> _ = p.push('pressure', 0, (0.0,))
        >>> p.behind(5)
        ('pressure',)
        >>> _ = p.flush()  # deliver 1..7 with the pressure held
        >>> _ = p.push('pressure', 7, (0.0,))  # too late to pair, but alive
        >>> p.behind(5)
        ()
        """
        if not self.newest:
            return ()
        top = max(self.newest.values())
        return tuple(
            ch for ch, stamp in self.newest.items() if top - stamp > int(limit) * self.period
        )

    def _alive(self, channel: str, stamp: int) -> None:
        if stamp > self.newest.get(channel, stamp - 1):
            self.newest[channel] = stamp

    def reset(self) -> None:
        """Forget the sample history (the next stamp is accepted as a fresh start)."""
        self._pending.clear()
        self._last_stamp = None
        self._last_values.clear()
        self.newest.clear()
        self._anchor = None

    def skew(self, channel: str) -> float:
        """Mean distance [s] of ``channel``'s stamps (offset removed) from the reference's.

        A running mean over about 100 messages; the reference channel's own jitter about its
        grid is removed, so this is how much later than the reference the channel stamps.
        """
        return (self._skew[channel] - self._skew[self.channels[0]]) / 1e9

    def _snap(self, channel: str, stamp: int) -> int | None:
        """The grid time of ``stamp``; None if it is off the grid by more than the tolerance."""
        if not self.tolerance:
            return stamp  # exact stamps: the stamp is the sample time
        shifted = stamp - self.offsets.get(channel, 0) if self.offsets else stamp
        if self._anchor is None:
            self._anchor = shifted
        period = self.period
        residual = (shifted - self._anchor) % period
        if 2 * residual > period:
            residual -= period
        grid = shifted - residual
        skew = self._skew[channel]
        if residual or skew:
            n = self._skew_n[channel] = self._skew_n[channel] + 1
            self._skew[channel] = skew + max(0.01, 1.0 / n) * (residual - skew)
        if abs(residual) <= self.tolerance:
            if channel == self.channels[0]:
                # follow the reference slowly (a clock drifting 50 ppm stays within 1 us):
                # the grid keeps its period, its phase tracks the mean of the reference
                grid += round(self.GRID_GAIN * residual)
                self._anchor = grid
            return grid
        if channel == self.channels[0]:  # the reference jumped: a new grid from here
            self.counters.regrids += 1
            self._anchor = shifted
            return shifted
        return None

    def flush(self) -> list[PairedSample]:
        """Deliver every pending sample now, holding the channels that have not arrived.

        For a channel found stale by its caller: the samples waiting for it are delivered
        with its last values rather than held back.
        """
        out: list[PairedSample] = []
        for stamp in sorted(self._pending):
            slot = self._pending.pop(stamp)
            missing = tuple(ch for ch in self.channels if ch not in slot)
            if any(ch not in self._last_values for ch in missing):
                self.counters.unpaired += 1
                continue
            slot = {**{ch: self._last_values[ch] for ch in missing}, **slot}
            out.extend(self._deliver(stamp, slot, missing))
        return out

    def _reject(self, table: dict[str, int], channel: str) -> list[PairedSample]:
        table[channel] = table.get(channel, 0) + 1
        self.rejections += 1
        return []

    def value_reason(self, channel: str, values: tuple[float, ...]) -> str | None:
        """``'non_finite'`` or ``'out_of_range'`` if :meth:`push` would refuse these values.

        No state changes and nothing is counted (see :meth:`count_rejected`): for a caller
        that must screen a message before it decides what to do with it.
        """
        limit = self.limits.get(channel)
        for i, v in enumerate(values):
            if not math.isfinite(v):
                return 'non_finite'
            if limit is not None:
                bound = limit[i] if isinstance(limit, tuple) else limit
                if abs(v) > bound:
                    return 'out_of_range'
        return None

    def count_rejected(self, reason: str, channel: str) -> list[PairedSample]:
        """Count one message of ``channel`` rejected for ``reason`` (a counter name)."""
        return self._reject(getattr(self.counters, reason), channel)

    def push(self, channel: str, stamp: int, values: tuple[float, ...]) -> list[PairedSample]:
        """Add one message; return the samples that became complete (oldest first)."""
        if channel not in self.channels:
            raise ParameterError(f'unknown channel {channel!r}; channels: {self.channels}')
        c = self.counters
        reason = self.value_reason(channel, values)
        if reason is not None:
            return self.count_rejected(reason, channel)
        if (
            self._last_stamp is not None
            and stamp - self._last_stamp > self.max_ahead * self.period
        ):
            self._ahead_run += 1
            if self._ahead_run < self.resync:
                return self._reject(c.far_ahead, channel)
            c.resyncs += 1
            self.reset()
        snapped = self._snap(channel, stamp)
        if snapped is None:
            return self._reject(c.off_grid, channel)
        stamp = snapped
        if self._last_stamp is not None and stamp <= self._last_stamp:
            if stamp > self._last_stamp - self.max_ahead * self.period:
                self._alive(channel, stamp)  # late (its sample went out held), not broken
            return self._reject(c.stale_stamp, channel)
        self._ahead_run = 0
        slot = self._pending.setdefault(stamp, {})
        if channel in slot:
            return self._reject(c.stale_stamp, channel)
        slot[channel] = tuple(values)
        c.accepted[channel] = c.accepted.get(channel, 0) + 1
        self._alive(channel, stamp)
        self._drop_far_ahead(stamp)
        return self._drain()

    def _drop_far_ahead(self, stamp: int) -> None:
        """Drop pending samples more than ``max_ahead`` periods after ``stamp``.

        With no sample delivered yet (a fresh start, a reset) there is nothing to measure
        "far ahead" against, so a forged stamp seconds in the future is taken; it would wait
        there until the real stream reached it and then pair with a real sample. Once
        another message is that far behind it, it is counted ``far_ahead`` and forgotten
        (with the newest stamp it gave its channel, which would make the real stream look
        stale). A stream that really restarts has every channel jump together.
        """
        limit = stamp + self.max_ahead * self.period
        if len(self._pending) < 2 or max(self._pending) <= limit:
            return
        for ahead in [t for t in self._pending if t > limit]:
            for ch in self._pending.pop(ahead):
                self._reject(self.counters.far_ahead, ch)
                if self.newest.get(ch) == ahead:
                    del self.newest[ch]

    def _drain(self) -> list[PairedSample]:
        pending = self._pending
        if len(pending) == 1:  # the common case, without sorting
            ((stamp, slot),) = pending.items()
            if len(slot) < len(self.channels):
                return []
            del pending[stamp]
            return self._deliver(stamp, slot, ())
        out: list[PairedSample] = []
        while self._pending:
            stamps = sorted(self._pending)
            oldest = stamps[0]
            slot = self._pending[oldest]
            complete = len(slot) == len(self.channels)
            later_complete = any(len(self._pending[s]) == len(self.channels) for s in stamps[1:])
            overflow = len(self._pending) > self.max_pending
            if not (complete or later_complete or overflow):
                break
            del self._pending[oldest]
            held: tuple[str, ...] = ()
            if not complete:
                missing = tuple(ch for ch in self.channels if ch not in slot)
                if any(ch not in self._last_values for ch in missing):
                    self.counters.unpaired += 1
                    continue  # nothing to hold yet: drop the incomplete first sample
                held = missing
                slot = {**{ch: self._last_values[ch] for ch in missing}, **slot}
            out.extend(self._deliver(oldest, slot, held))
        return out

    def _deliver(
        self, stamp: int, slot: dict[str, tuple[float, ...]], held: tuple[str, ...]
    ) -> list[PairedSample]:
        c = self.counters
        out: list[PairedSample] = []
        if self._last_stamp is not None:
            steps, rest = divmod(stamp - self._last_stamp, self.period)
            if min(rest, self.period - rest) > self.tolerance:
                c.misaligned += 1
            steps += 1 if 2 * rest >= self.period else 0
            missing = steps - 1
            if 0 < missing <= self.max_fill:
                for i in range(1, missing + 1):
                    out.append(
                        PairedSample(
                            self._last_stamp + i * self.period,
                            dict(self._last_values),
                            self.channels,
                            True,
                        )
                    )
                c.filled += missing
            elif missing > self.max_fill:
                c.jumps += 1
        ordered = {ch: slot[ch] for ch in self.channels}
        out.append(PairedSample(stamp, ordered, held, False))
        c.delivered += len(out)
        c.held_channels += len(held)
        self._last_stamp = stamp
        self._last_values = ordered
        return out


class SkewCheck:
    """Whether a channel's stamps land off the reference's grid: an ERROR that names the skew.

    A node calls :meth:`update` after each push of ``channel``. An off-grid stamp (further
    than the pairer's tolerance from every sample time, after the channel's offset) sets
    :attr:`problem`; ``clear_after`` accepted stamps in a row clear it.

    Parameters
    ----------
    pairer : StampPairer
        The pairing of the node's inputs.
    channel : str
        The channel checked against the reference (the pairer's first channel).
    topic, reference : str
        The channel's and the reference's topic names (named in the message).
    tolerance : float
        The tolerance in sample periods (named in the message).
    clear_after : int
        Accepted stamps in a row that clear the problem.

    Examples
    --------
    >>> p = StampPairer(('accel', 'pressure'), 1_000_000, tolerance_ns=400_000)
    >>> check = SkewCheck(p, 'pressure', 'chamber/pressure', 'payload/accel', 0.4, 3)
    >>> _ = p.push('accel', 0, (0.0,)), p.push('pressure', 500_000, (0.0,))
    >>> check.update(); check.problem.split(',')[0]
    'chamber/pressure is stamped +0.500 ms from payload/accel'
    >>> for k in range(1, 4):  # three stamps that pair again clear it
    ...     _ = p.push('accel', k * 1_000_000, (0.0,)), p.push('pressure', k * 1_000_000, (0.0,))
    ...     check.update()
    >>> check.problem is None
    True
    """

    def __init__(
        self,
        pairer: StampPairer,
        channel: str,
        topic: str,
        reference: str,
        tolerance: float,
        clear_after: int,
    ) -> None:
        self.pairer = pairer
        self.channel = channel
        self.topic = topic
        self.reference = reference
        self.tolerance = float(tolerance)
        self.clear_after = int(clear_after)
        self._off = 0
        self._accepted_at_off = 0
        #: What is wrong (None while the stamps pair).
        self.problem: str | None = None

    def update(self) -> None:
        """Look at the pairer's counters after a push of the channel."""
        c = self.pairer.counters
        off = c.off_grid.get(self.channel, 0)
        accepted = c.accepted.get(self.channel, 0)
        if off != self._off:
            self._off = off
            self._accepted_at_off = accepted
            skew = self.pairer.skew(self.channel) * 1e3
            self.problem = (
                f'{self.topic} is stamped {skew:+.3f} ms from {self.reference}, beyond '
                f'pair_tolerance ({self.tolerance:g} periods): set pressure_stamp_offset to '
                "the skew, or check the drivers' clocks"
            )
        elif self.problem is not None and accepted - self._accepted_at_off >= self.clear_after:
            self.problem = None
