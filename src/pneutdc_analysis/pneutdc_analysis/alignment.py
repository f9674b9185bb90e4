"""Pairing two sampled streams sample by sample, and the accounting of what did not pair.

:func:`align` pairs the base and payload streams of a bag by their stamps (or receive
times); :class:`StreamQuality` counts duplicates, backwards steps, gaps and unmatched samples
of each stream, which the analysis reports as its ``data_quality``.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Literal

import numpy as np

from pneutdc_analysis.bags.reader import Series
from pneutdc_common.errors import ParameterError, RecordError

__all__ = ['Aligned', 'StreamQuality', 'align']


@dataclass(frozen=True)
class StreamQuality:
    """Sample accounting of one stream in :func:`align`.

    Attributes
    ----------
    samples : int
        Samples in the series.
    duplicates : int
        Samples dropped because their time equals the previous sample's.
    backwards : int
        Samples whose time is earlier than the previous sample's (they are re-sorted).
    gaps : int
        Time steps longer than 1.5 sample periods.
    missing : int
        Sample periods missing in those gaps (``round(step / period) - 1`` summed).
    unmatched : int
        Samples (after removing duplicates) with no partner in the other stream.
    conflicting : int
        Duplicates whose value differs from the kept sample at the same time: two sources
        stamping one stream (a second publisher on the topic), not a repeated message.
    """

    samples: int
    duplicates: int
    backwards: int
    gaps: int
    missing: int
    unmatched: int
    conflicting: int = 0


@dataclass(frozen=True, eq=False)
class Aligned:
    """Two series paired sample by sample (equal-length arrays).

    Attributes
    ----------
    time : numpy.ndarray
        Base sample times of the pairs, seconds since the epoch.
    base, payload : numpy.ndarray
        Paired values.
    base_index, payload_index : numpy.ndarray
        Indices of the pairs into the original series.
    time_source : str
        ``'stamp'`` (header stamps of both series) or ``'receive'``.
    sample_period : float
        Nominal period, s.
    base_quality, payload_quality : StreamQuality
        What was dropped or found odd in each stream.
    """

    time: np.ndarray
    base: np.ndarray
    payload: np.ndarray
    base_index: np.ndarray
    payload_index: np.ndarray
    time_source: str
    sample_period: float
    base_quality: StreamQuality
    payload_quality: StreamQuality

    def __len__(self) -> int:
        return int(self.time.size)

    @property
    def dropped(self) -> int:
        """Samples of either stream not in a pair (duplicates and unmatched)."""
        b, p = self.base_quality, self.payload_quality
        return b.duplicates + b.unmatched + p.duplicates + p.unmatched


def _clean(
    t: np.ndarray, values: np.ndarray, period: float
) -> tuple[np.ndarray, np.ndarray, int, int, int, int, int]:
    """Sort, drop repeated times: (order, times, duplicates, backwards, gaps, missing, conflicts).

    ``t`` and ``period`` in the same unit (ns in :func:`align`); ``values`` the samples at
    ``t``: a dropped duplicate whose value differs from the kept one is ``conflicting``.
    """
    backwards = int(np.count_nonzero(np.diff(t) < 0))
    order = np.argsort(t, kind='stable')
    ts = t[order]
    keep = np.ones(ts.size, dtype=bool)
    keep[1:] = np.diff(ts) > 0
    duplicates = int(ts.size - np.count_nonzero(keep))
    conflicting = 0
    if duplicates:
        v = np.asarray(values)[order]
        kept = v[keep][np.cumsum(keep) - 1]  # the value kept at each sample's time
        differs = ~((v == kept) | (np.isnan(v) & np.isnan(kept)))
        conflicting = int(np.count_nonzero(differs & ~keep))
    order, ts = order[keep], ts[keep]
    steps = np.diff(ts)
    big = steps > 1.5 * period
    gaps = int(np.count_nonzero(big))
    missing = int(np.sum(np.maximum(np.rint(steps[big] / period) - 1, 0)))
    return order, ts, duplicates, backwards, gaps, missing, conflicting


def align(
    base: Series,
    payload: Series,
    sample_period: float,
    *,
    tolerance: float | None = None,
) -> Aligned:
    """Pair the samples of two series by time.

    Parameters
    ----------
    base, payload : Series
        The two streams (e.g. base and payload accelerometers).
    sample_period : float
        Nominal sample period, s (> 0).
    tolerance : float, optional
        Largest time difference of a pair, s; half a period by default.

    Returns
    -------
    Aligned
        Paired values and the accounting of duplicates, backwards steps, gaps and unmatched
        samples of each stream.

    Raises
    ------
    ParameterError
        For a non-positive period or tolerance.
    RecordError
        If fewer than two pairs are found.

    Notes
    -----
    Header stamps are used when both series have non-zero stamps, receive times otherwise
    (mixing the clocks of two sources would misalign them). Each stream is sorted by time
    and samples repeating the previous time are dropped; each base sample is then paired
    with the nearest payload sample within the tolerance, each payload sample at most once
    (the nearest base sample wins).

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(5) * 1_000_000
    >>> a = Series('/a', 'std_msgs/msg/Float64', np.arange(5.0), t)
    >>> b = Series('/b', 'std_msgs/msg/Float64', np.array([0.0, 2, 6, 8]), np.delete(t, 2) + 10)
    >>> r = align(a, b, 1e-3)
    >>> r.payload.tolist(), r.base_quality.unmatched, r.payload_quality.gaps
    ([0.0, 2.0, 6.0, 8.0], 1, 1)
    """
    if not (isinstance(sample_period, int | float) and 0 < sample_period < math.inf):
        msg = f'sample_period must be a positive number of s, got {sample_period!r}'
        raise ParameterError(msg)
    tol = 0.5 * sample_period if tolerance is None else float(tolerance)
    if not 0 < tol < math.inf:
        msg = f'tolerance must be a positive number of s, got {tolerance!r}'
        raise ParameterError(msg)
    prefer: Literal['stamp', 'receive'] = (
        'stamp' if base.stamps_valid and payload.stamps_valid else 'receive'
    )
    # integer ns all the way: float seconds since the epoch only resolve ~0.2 us
    period_ns, tol_ns = sample_period * 1e9, tol * 1e9
    ob, tb, bdup, bback, bgaps, bmiss, bconf = _clean(
        base.times_ns(prefer), base.values, period_ns
    )
    op, tp, pdup, pback, pgaps, pmiss, pconf = _clean(
        payload.times_ns(prefer), payload.values, period_ns
    )

    if tp.size:
        j = np.clip(np.searchsorted(tp, tb), 1, max(tp.size - 1, 1))
        left = np.clip(j - 1, 0, tp.size - 1)
        right = np.clip(j, 0, tp.size - 1)
        pick = np.where(np.abs(tp[left] - tb) <= np.abs(tp[right] - tb), left, right)
        err = np.abs(tp[pick] - tb)
        ok = err <= tol_ns
        bi = np.flatnonzero(ok)
        pi = pick[ok]
        # one payload sample per pair: keep the closest base sample
        order = np.lexsort((err[ok], pi))
        first = np.ones(order.size, dtype=bool)
        first[1:] = pi[order][1:] != pi[order][:-1]
        keep = np.sort(order[first])
        bi, pi = bi[keep], pi[keep]
    else:
        bi = pi = np.zeros(0, dtype=np.int64)
    if bi.size < 2:

        def span(t: np.ndarray) -> str:
            return f'{t.min() * 1e-9:.6f}..{t.max() * 1e-9:.6f} s' if t.size else 'empty'

        msg = (
            f'align {base.topic} with {payload.topic}: only {bi.size} sample pairs within '
            f'{tol:g} s ({prefer} times; {base.topic} spans {span(tb)}, {payload.topic} spans '
            f'{span(tp)}); at least 2 are needed'
        )
        raise RecordError(msg)
    base_idx = ob[bi]
    payload_idx = op[pi]
    return Aligned(
        _readonly(tb[bi].astype(np.float64) * 1e-9),
        _readonly(base.values[base_idx].copy()),
        _readonly(payload.values[payload_idx].copy()),
        _readonly(base_idx),
        _readonly(payload_idx),
        prefer,
        float(sample_period),
        StreamQuality(len(base), bdup, bback, bgaps, bmiss, int(tb.size - bi.size), bconf),
        StreamQuality(len(payload), pdup, pback, pgaps, pmiss, int(tp.size - pi.size), pconf),
    )


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a
