"""What part of a bag is analysed: time windows, passive and active stretches, message fields.

ROS-free. :class:`TimeBound` parses ``--start``/``--end`` (seconds from the first aligned
sample, or ``@<seconds>`` for an absolute stamp in the record's time base);
:func:`tdc_levels` tells for every sample whether TDC was off (0), on (1) or ramping (-1),
from the ``blend`` of ``tdc/pressure_demand`` (stamped with the sample times, exact) or,
without it, from the latched ``tdc/active`` (receive times mapped onto the samples, the
ramp time taken from the configuration); :func:`stretches` cuts the record into the passive
and active stretches, each without its first ``settle`` seconds; :func:`check_distinct`
refuses to take one signal as both base and payload.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math

import numpy as np

from pneutdc_common.errors import ConfigurationError, ParameterError

__all__ = [
    'OFF',
    'ON',
    'RAMP',
    'TdcLevels',
    'TimeBound',
    'check_distinct',
    'stretches',
    'tdc_levels',
    'window_mask',
]

#: Per-sample TDC levels of :func:`tdc_levels`.
OFF, ON, RAMP = 0, 1, -1


@dataclass(frozen=True)
class TimeBound:
    """A ``--start`` or ``--end`` value.

    Attributes
    ----------
    seconds : float
        Seconds from the first aligned sample, or the absolute stamp [s] if ``absolute``.
    absolute : bool
        Written as ``@<seconds>``: a stamp in the record's time base (header stamps, or
        receive times when every stamp is zero).
    """

    seconds: float
    absolute: bool = False

    @classmethod
    def parse(cls, text: str | float | None, name: str = 'start') -> TimeBound | None:
        """Parse ``'12.5'`` (seconds from the record's start) or ``'@1718000000.25'``.

        Raises
        ------
        ParameterError
            For anything else, naming the option and the value.

        Examples
        --------
        >>> TimeBound.parse('@12.5')
        TimeBound(seconds=12.5, absolute=True)
        >>> TimeBound.parse(None) is None
        True
        """
        if text is None or text == '':
            return None
        raw = str(text).strip()
        absolute = raw.startswith('@')
        try:
            value = float(raw[1:] if absolute else raw)
        except ValueError:
            value = math.nan
        if not math.isfinite(value) or (value < 0 and not absolute):
            raise ParameterError(
                f'--{name} must be seconds from the start of the record (>= 0) or @<stamp in '
                f's>, got {text!r}'
            )
        return cls(value, absolute)

    def at(self, t0: float) -> float:
        """Absolute time [s] for a record starting at ``t0`` [s]."""
        return self.seconds if self.absolute else t0 + self.seconds

    def __str__(self) -> str:
        return f'@{self.seconds:g}' if self.absolute else f'{self.seconds:g}'


def window_mask(
    time: np.ndarray, start: TimeBound | None, end: TimeBound | None, what: str
) -> tuple[np.ndarray, float, float]:
    """Samples with start <= t < end; returns (mask, start [s], end [s]), absolute.

    Raises
    ------
    ParameterError
        When the window is empty or lies outside the record (both spans are named).
    """
    t0, t1 = float(time[0]), float(time[-1])
    lo = start.at(t0) if start is not None else t0
    hi = end.at(t0) if end is not None else math.inf
    if hi <= lo:
        raise ParameterError(
            f'{what}: --end {end} lies at or before --start {start or 0} '
            f'({hi - t0:.6g} s vs {lo - t0:.6g} s from the start)'
        )
    mask = (time >= lo) & (time < hi)
    if not mask.any():
        span = f'{t0:.6f}..{t1:.6f} s ({t1 - t0:.4g} s long)'
        raise ParameterError(
            f'{what}: the window {lo - t0:.6g}..{hi - t0:.6g} s from the start holds no sample; '
            f'the record spans {span}'
        )
    return mask, lo, min(hi, t1)


@dataclass(frozen=True)
class TdcLevels:
    """TDC state per sample of a record.

    Attributes
    ----------
    level : numpy.ndarray
        int8 per sample: :data:`OFF`, :data:`ON` or :data:`RAMP` (ramping on or off).
    source : str
        ``'blend'`` (tdc/pressure_demand) or ``'tdc/active'``.
    switches : int
        Times TDC was switched (on or off) during the record.
    """

    level: np.ndarray
    source: str
    switches: int

    def on_fraction(self, mask: np.ndarray | None = None) -> float:
        """Fraction of the (masked) samples with TDC on or ramping."""
        lv = self.level if mask is None else self.level[mask]
        return float(np.mean(lv != OFF)) if lv.size else math.nan


def tdc_levels(
    time: np.ndarray,
    *,
    blend_time: np.ndarray | None = None,
    blend: np.ndarray | None = None,
    active_time: np.ndarray | None = None,
    active: np.ndarray | None = None,
    ramp: float = 0.1,
) -> TdcLevels | None:
    """Per-sample TDC state from the blend of the pressure demand or from ``tdc/active``.

    Parameters
    ----------
    time : numpy.ndarray
        Sample times of the record [s].
    blend_time, blend : numpy.ndarray, optional
        Times [s] (same time base) and values of ``tdc/pressure_demand``'s ``blend`` (the
        bumpless ramp factor, 0 passive, 1 on). Preferred when given: it is stamped with
        the sample times and shows the ramp itself.
    active_time, active : numpy.ndarray, optional
        Times [s] of the ``tdc/active`` messages mapped onto the record's time base, and their
        values (0/1); the state holds from one message to the next, and the first message's
        state holds before it (the topic is latched). After each switch the next ``ramp``
        seconds count as ramping.
    ramp : float
        TDC ramp time [s] (``tdc_controller.ramp_time``), for ``tdc/active``.

    Returns
    -------
    TdcLevels or None
        None without either source.

    Examples
    --------
    >>> t = np.arange(10) * 0.1
    >>> tdc_levels(t, active_time=np.array([-1.0, 0.35]), active=np.array([0, 1]),
    ...            ramp=0.2).level.tolist()
    [0, 0, 0, 0, -1, -1, 1, 1, 1, 1]
    """
    t = np.asarray(time, dtype=float)
    if blend is not None and blend_time is not None and np.size(blend):
        order = np.argsort(blend_time, kind='stable')
        bt, bv = np.asarray(blend_time)[order], np.asarray(blend, dtype=float)[order]
        k = np.clip(np.searchsorted(bt, t, side='right') - 1, 0, bt.size - 1)
        v = bv[k]
        level = np.where(v <= 0.0, OFF, np.where(v >= 1.0, ON, RAMP)).astype(np.int8)
        settled = level[level != RAMP]
        switches = int(np.count_nonzero(np.diff(settled)))
        return TdcLevels(level, 'blend', switches)
    if active is None or active_time is None or not np.size(active):
        return None
    order = np.argsort(active_time, kind='stable')
    at, av = np.asarray(active_time)[order], np.asarray(active)[order] > 0.5
    change = np.concatenate([[False], av[1:] != av[:-1]])
    at, av = at[change | (np.arange(av.size) == 0)], av[change | (np.arange(av.size) == 0)]
    k = np.clip(np.searchsorted(at, t, side='right') - 1, 0, at.size - 1)
    level = np.where(av[k], ON, OFF).astype(np.int8)
    for ts in at[1:]:
        level[(t >= ts) & (t < ts + ramp)] = RAMP
    inside = (at[1:] > t[0]) & (at[1:] <= t[-1])
    return TdcLevels(level, 'tdc/active', int(np.count_nonzero(inside)))


def stretches(
    time: np.ndarray, levels: TdcLevels, want: int, settle: float, mask: np.ndarray
) -> list[tuple[int, int]]:
    """Index ranges of the stretches with TDC ``want`` (OFF or ON), inside ``mask``.

    A stretch is a run of samples at the level; one that begins after a switch (not at the
    record's first sample) loses its first ``settle`` seconds, so the transient after the
    ramp is left out.

    Examples
    --------
    >>> t = np.arange(10) * 1.0
    >>> lv = TdcLevels(np.array([0, 0, 0, -1, 1, 1, 1, -1, 0, 0], np.int8), 'blend', 2)
    >>> stretches(t, lv, 1, 1.0, np.ones(10, bool)), stretches(t, lv, 0, 1.0, np.ones(10, bool))
    ([(5, 7)], [(0, 3), (9, 10)])
    """
    lv = levels.level
    out: list[tuple[int, int]] = []
    edges = np.flatnonzero(np.diff(lv) != 0) + 1
    starts = np.concatenate([[0], edges])
    stops = np.concatenate([edges, [lv.size]])
    for a, b in zip(starts, stops, strict=True):
        if lv[a] != want:
            continue
        if a > 0:
            a = int(np.searchsorted(time, time[a] + settle - 1e-9, side='left'))
        idx = np.flatnonzero(mask[a:b]) + a
        if idx.size:
            # the mask is one window, so its part of the stretch is contiguous
            out.append((int(idx[0]), int(idx[-1]) + 1))
    return out


def check_distinct(
    base: tuple[str, str], payload: tuple[str, str], what: str = 'analysis'
) -> None:
    """Refuse the same (topic, field) as base and payload: T would be exactly 1.

    Raises
    ------
    ConfigurationError
        Naming the topic and the field.
    """
    if base == payload:
        raise ConfigurationError(
            f'{what}: base and payload are the same signal ({base[0]} {base[1]}): its '
            'transmissibility would be 1 at every frequency; give --base-topic/--base-field '
            'and --payload-topic/--payload-field of two sensors'
        )


def describe_stretches(time: np.ndarray, ranges: Sequence[tuple[int, int]]) -> list[list[float]]:
    """[[start, stop], ...] seconds from the record's first sample, for the summary."""
    t0 = float(time[0])
    dt = float(np.median(np.diff(time))) if time.size > 1 else 0.0
    return [
        [round(float(time[a]) - t0, 6), round(float(time[b - 1]) - t0 + dt, 6)] for a, b in ranges
    ]
