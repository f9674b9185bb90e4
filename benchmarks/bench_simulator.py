"""Speed of the offline simulator: simulated seconds per wall second (target >= 50x).

Runs scenario ``all`` (estimator, TDC, compensator, valve with 13 ms, sensor noise; the
heaviest closed loop) and ``passive`` for 60 simulated seconds, three times each, and prints
the median real-time factor. Usage: ``.venv/bin/python benchmarks/bench_simulator.py``.
"""

from __future__ import annotations

import statistics
import time

from pneutdc_analysis.graphvalues import graph_values
from pneutdc_analysis.runs import simulate

TARGET = 50.0


def main() -> None:
    values = graph_values()
    simulate(values, 'all', 2.0, 0.0)  # warm-up (imports, scipy set-up)
    for name in ('all', 'passive'):
        factors = []
        for _ in range(3):
            t0 = time.perf_counter()
            simulate(values, name, 60.0, 0.0)
            factors.append(60.0 / (time.perf_counter() - t0))
        med = statistics.median(factors)
        runs = ', '.join(f'{f:.0f}' for f in factors)
        verdict = 'meets' if med >= TARGET else 'MISSES'
        print(
            f'scenario {name:8s}: {med:6.1f} simulated s per wall s (runs: {runs}); '
            f'{verdict} the {TARGET:.0f}x target'
        )


if __name__ == '__main__':
    main()
