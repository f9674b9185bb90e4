"""Seed-to-seed spread of the reproduction figures at the lengths the tests use.

Runs the offline simulator for several seeds of the ground motion and sensor noise and prints,
per seed and as min / mean / max, the figures ``tests/pneutdc_analysis/test_reproduction.py``
asserts: the improvement ratios of ``all`` over ``passive`` (rms of |T| over 1.6-10 Hz and
1.6-100 Hz), the share of 10-40 Hz bins where the passive table isolates better, and the
settling time of the transient (TDC on at 50 s). The thresholds of the tests are set from this
spread (``docs/reproduction.md``).

Usage: ``python tools/seed_spread.py [--seeds N] [--duration S] [--settle S]``
"""

from __future__ import annotations

import argparse
import statistics

from pneutdc_analysis.graphvalues import graph_values
from pneutdc_analysis.report import Record, analyse_transmissibility
from pneutdc_analysis.runs import simulate
from pneutdc_analysis.transient import resonance_settling


def one_seed(seed: int, duration: float, settle: float) -> dict[str, float]:
    """The figures of one seed."""
    values = graph_values()
    user = {'plant_sim': {'seed': seed}}
    runs = {
        name: simulate(values, name, duration, settle, user=user) for name in ('passive', 'all')
    }
    records = {
        n: Record(r['base_accel'], r['payload_accel'], r.sample_rate) for n, r in runs.items()
    }
    s = analyse_transmissibility(records['passive'], records['all']).summary
    tr = simulate(values, 'transient', 70.0, 5.0, enable_at=50.0, user=user)
    res = resonance_settling(tr['time'], tr['payload_accel'], 50.0, 1000.0)
    return {
        'improvement_1.6-10': s['improvement']['rms_1.6-10Hz'],
        'improvement_1.6-100': s['improvement']['rms_1.6-100Hz'],
        'active_rms_1.6-10': s['active']['rms_1.6-10Hz'],
        'active_rms_1.6-100': s['active']['rms_1.6-100Hz'],
        'passive_better_share_10-40': s['passive_better_10-40Hz']['fraction_of_bins'],
        'settle_time': res.settle_time,
        'residual_ratio': res.residual_ratio,
        'passive_over_active_level': res.passive_level / res.active_level,
    }


def main() -> None:
    """Print the figures per seed and their spread."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seeds', type=int, default=8)
    parser.add_argument('--duration', type=float, default=80.0)
    parser.add_argument('--settle', type=float, default=10.0)
    args = parser.parse_args()
    rows = []
    for seed in range(args.seeds):
        row = one_seed(seed, args.duration, args.settle)
        rows.append(row)
        print(f'seed {seed}: ' + ', '.join(f'{k} {v:.4g}' for k, v in row.items()), flush=True)
    print(f'\n{args.seeds} seeds, {args.duration:g} s records after {args.settle:g} s settling:')
    for key in rows[0]:
        col = [r[key] for r in rows]
        print(
            f'  {key:28s} min {min(col):.4g}  mean {statistics.mean(col):.4g}  max {max(col):.4g}'
        )


if __name__ == '__main__':
    main()
