"""Cheap latency statistics for 1 kHz loops: a fixed-bin histogram.

Adding a sample is one integer division and one increment, and percentiles come from the bin
counts, so reporting never stalls the loop (sorting 200 000 samples once a second held the
GIL for ~50 ms and delayed the real-time plant's ticks by as much).
"""

from __future__ import annotations

from array import array

import numpy as np

__all__ = ['LatencyHistogram']


class LatencyHistogram:
    """Histogram of durations in nanoseconds.

    Parameters
    ----------
    bin_ns : int
        Bin width [ns] (resolution of the percentiles).
    max_ns : int
        Durations above this land in an overflow bin; the exact maximum is kept anyway.

    Examples
    --------
    >>> h = LatencyHistogram(bin_ns=1000, max_ns=10_000_000)
    >>> for d in (100_000, 200_000, 300_000, 5_000_000):
    ...     h.add(d)
    >>> h.count, h.percentile(0.5) / 1e6, h.max_ns / 1e6
    (4, 0.201, 5.0)
    """

    def __init__(self, bin_ns: int = 5_000, max_ns: int = 200_000_000) -> None:
        self.bin_ns = int(bin_ns)
        self._n_bins = int(max_ns // self.bin_ns) + 1
        # an int64 array, read by numpy without a copy: a percentile is a cumulative sum over
        # 40 001 bins (~50 us); over a Python list, converting it first took ~2 ms, three times
        # per mount at each report of the realtime plant (a 25 ms stall of the table's loop)
        self._bins = array('q', bytes(8 * (self._n_bins + 1)))
        self.count = 0
        self.max_ns = 0
        self.above: dict[int, int] = {}

    def add(self, duration_ns: int) -> None:
        """Add one duration [ns] (negative values count as 0)."""
        d = duration_ns if duration_ns > 0 else 0
        i = d // self.bin_ns
        self._bins[i if i < self._n_bins else self._n_bins] += 1
        self.count += 1
        if d > self.max_ns:
            self.max_ns = d

    def count_above(self, threshold_ns: int) -> int:
        """Number of durations above ``threshold_ns`` (to bin resolution)."""
        first = int(threshold_ns // self.bin_ns) + 1
        return int(np.frombuffer(self._bins, dtype=np.int64)[first:].sum())

    def percentile(self, q: float) -> float:
        """Duration [ns] below which a fraction ``q`` of the samples lie (bin upper edge)."""
        if self.count == 0:
            return float('nan')
        return self._percentiles(self._cumulative(), (q,))[0]

    def _cumulative(self) -> np.ndarray:
        # up to the bin of the maximum: every count is there (the overflow bin is the last)
        top = min(self.max_ns // self.bin_ns, self._n_bins)
        return np.cumsum(np.frombuffer(self._bins, dtype=np.int64)[: top + 1])

    def _percentiles(self, cum: np.ndarray, qs: tuple[float, ...]) -> list[float]:
        out = []
        for q in qs:
            i = int(np.searchsorted(cum, q * self.count, side='left'))
            if i >= self._n_bins:
                out.append(float(self.max_ns))
            else:
                out.append(float(min((i + 1) * self.bin_ns, self.max_ns)))
        return out

    def summary_ms(self) -> dict[str, float]:
        """p50, p99, p99.9 and max [ms] (empty without samples)."""
        if self.count == 0:
            return {}
        cum = self._cumulative()
        p50, p99, p999 = self._percentiles(cum, (0.5, 0.99, 0.999))
        return {
            'p50_ms': p50 / 1e6,
            'p99_ms': p99 / 1e6,
            'p999_ms': p999 / 1e6,
            'max_ms': self.max_ns / 1e6,
            'count': self.count,
        }
