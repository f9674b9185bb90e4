"""Many bags at once: ``pneutdc-transmissibility DIR`` (or a list of bags) with ``--jobs``.

Each bag is analysed on its own (:func:`pneutdc_analysis.transmissibility.analyse_bags`
with ``bag=``: its side from its TDC state, or both sides with ``--split-by-tdc``) into
``<out>/<k>_<bag name>/`` (``summary.json`` and the curve files; the plots with
``--bag-plots``), in ``jobs`` worker processes. ``<out>/runs.csv`` has one row per bag in
the order the bags were recorded (:data:`RUN_COLUMNS`), and ``<out>/trend.png`` plots the
band figures over time. A bag that fails is a row with its error and a ``warning:`` line;
the others are analysed, and the exit status is 2.

Throughput: ``benchmarks/bench_batch.py`` (50 bags of 130 s, ``--jobs 1`` against 2).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
import csv
from datetime import UTC, datetime
import multiprocessing
import os
from pathlib import Path
import re
import sys
import time
from typing import Any
import warnings

import numpy as np

from pneutdc_analysis import plots
from pneutdc_common.errors import PneutdcError, RecordError

__all__ = ['RUN_COLUMNS', 'analyse_many', 'find_bags', 'is_bag', 'run_row']

#: Columns of ``runs.csv`` (units in brackets in the header, as the curve files).
RUN_COLUMNS: tuple[tuple[str, str], ...] = (
    ('bag', ''),
    ('recorded_at', 'UTC'),
    ('recorded_at_unix', 's'),
    ('sides', ''),
    ('passive_duration', 's'),
    ('passive_averages', ''),
    ('passive_rms_1.6-10Hz', '-'),
    ('passive_rms_1.6-100Hz', '-'),
    ('passive_min_coherence_1.6-10Hz', '-'),
    ('active_duration', 's'),
    ('active_averages', ''),
    ('active_rms_1.6-10Hz', '-'),
    ('active_rms_1.6-100Hz', '-'),
    ('active_min_coherence_1.6-10Hz', '-'),
    ('improvement_1.6-10Hz', '-'),
    ('tdc_gain', 'Pa s^2/m'),
    ('warnings', ''),
    ('error', ''),
    ('out_dir', ''),
    ('wall_time', 's'),
)


def is_bag(path: str | os.PathLike[str]) -> bool:
    """A bag: a .mcap/.db3 file, or a directory with metadata.yaml or such files in it."""
    p = Path(path)
    if p.is_file():
        return p.suffix in ('.mcap', '.db3')
    if not p.is_dir():
        return False
    if (p / 'metadata.yaml').exists():
        return True
    return any(p.glob('*.mcap')) or any(p.glob('*.db3'))


def find_bags(paths: Iterable[str | os.PathLike[str]]) -> list[Path]:
    """The bags named, or found below the directories named (not inside a bag).

    Raises
    ------
    RecordError
        For a path that does not exist, or a directory with no bag below it.
    """
    found: list[Path] = []
    for item in paths:
        p = Path(item)
        if not p.exists():
            raise RecordError(f'bag {p}: does not exist')
        if is_bag(p):
            found.append(p)
            continue
        below = []
        for root, dirs, _ in os.walk(p):
            dirs.sort()
            for d in list(dirs):
                if is_bag(Path(root) / d):
                    below.append(Path(root) / d)
                    dirs.remove(d)  # not inside a bag
        if not below:
            raise RecordError(f'{p}: neither a bag nor a directory with bags below it')
        found.extend(below)
    return list(dict.fromkeys(found))


def _slug(path: Path) -> str:
    return re.sub(r'[^\w.-]+', '_', path.name) or 'bag'


def run_row(bag: Path, out_dir: Path, summary: Mapping[str, Any] | None, **extra: Any) -> dict:
    """One row of ``runs.csv`` from a bag's summary (None: the bag failed)."""
    row: dict[str, Any] = {name: '' for name, _ in RUN_COLUMNS}
    row.update(bag=str(bag), out_dir=str(out_dir), **extra)
    if summary is None:
        return row
    quality = summary.get('data_quality', {})
    first = min((q['first_receive_time'] for q in quality.values()), default=None)
    if first is not None:
        row['recorded_at_unix'] = first
        row['recorded_at'] = datetime.fromtimestamp(first, UTC).isoformat(timespec='seconds')
    sides = [s for s in ('passive', 'active') if s in summary]
    row['sides'] = '+'.join(sides)
    for side in sides:
        s = summary[side]
        row[f'{side}_duration'] = quality[side]['duration']
        row[f'{side}_averages'] = s['averages']
        for key in ('rms_1.6-10Hz', 'rms_1.6-100Hz', 'min_coherence_1.6-10Hz'):
            row[f'{side}_{key}'] = s[key]
    if 'improvement' in summary:
        row['improvement_1.6-10Hz'] = summary['improvement']['rms_1.6-10Hz']
    gains = [q['tdc']['gain'] for q in quality.values() if q.get('tdc', {}).get('gain')]
    row['tdc_gain'] = gains[0] if gains else ''
    row['warnings'] = ' | '.join(summary.get('warnings', []))
    return row


def _one(job: tuple[int, Path, Path, dict[str, Any], bool]) -> dict[str, Any]:
    """Analyse one bag (in a worker process); never raises for a bad bag."""
    from pneutdc_analysis.transmissibility import analyse_bags, recovery_lines

    k, bag, out, options, plot = job
    t0 = time.perf_counter()
    sub = out / f'{k:03d}_{_slug(bag)}'
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        try:
            summary = analyse_bags(None, None, sub, bag=bag, plots=plot, **options)
        except (PneutdcError, ValueError, OSError) as exc:
            error = ' '.join(str(exc).split())
            return run_row(bag, sub, None, error=error, wall_time=time.perf_counter() - t0)
    notes = [' '.join(str(w.message).split()) for w in caught]
    summary['warnings'] = list(summary.get('warnings', [])) + recovery_lines(summary) + notes
    return run_row(bag, sub, summary, wall_time=time.perf_counter() - t0)


def _write_runs(path: Path, rows: Sequence[Mapping[str, Any]]) -> Path:
    with path.open('w', newline='') as f:
        w = csv.writer(f)
        w.writerow([f'{n} [{u}]' if u else n for n, u in RUN_COLUMNS])
        for row in rows:
            w.writerow([_cell(row[n]) for n, _ in RUN_COLUMNS])
    return path


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return f'{value:.10g}'
    return str(value)


def _trend(path: Path, rows: Sequence[Mapping[str, Any]]) -> Path | None:
    good = [r for r in rows if r['recorded_at_unix'] != '']
    if not good:
        return None
    start = np.array([r['recorded_at_unix'] for r in good], dtype=float)

    def column(key: str) -> np.ndarray:
        return np.array([r[key] if r[key] != '' else np.nan for r in good], dtype=float)

    panels = {
        f'rms |T| {band} Hz [-]': {
            side: column(f'{side}_rms_{band}Hz') for side in ('passive', 'active')
        }
        for band in ('1.6-10', '1.6-100')
    }
    return plots.plot_trend(
        start, panels, path, title=f'{len(good)} runs', caption='one point per bag (runs.csv)'
    )


def analyse_many(
    bag_paths: Sequence[Path],
    out: Path,
    jobs: int,
    options: Mapping[str, Any],
    *,
    plots: bool = False,
    prog: str = 'pneutdc-transmissibility',
) -> int:
    """Analyse many bags in ``jobs`` processes; write runs.csv and trend.png; exit status.

    Parameters
    ----------
    bag_paths : sequence of Path
        The bags (:func:`find_bags`).
    out : Path
        Output directory.
    jobs : int
        Worker processes (1: in this process).
    options : mapping
        Keyword arguments of :func:`~pneutdc_analysis.transmissibility.analyse_bags`.
    plots : bool
        Draw each bag's plots too.
    prog : str
        Program name of the warning lines.

    Returns
    -------
    int
        0, or 2 if any bag failed (each failure is a ``warning:`` line and a row with its
        ``error``).
    """
    out.mkdir(parents=True, exist_ok=True)
    work = [(k, Path(b), out, dict(options), plots) for k, b in enumerate(bag_paths)]
    t0 = time.perf_counter()
    if jobs == 1 or len(work) == 1:
        rows = [_one(w) for w in work]
    else:
        import threading

        # fork (the workers start with numpy, scipy and rosbags imported) unless this process
        # runs threads (a ROS node): then a fresh interpreter per worker
        import pneutdc_analysis.transmissibility  # noqa: F401  (imported before the fork)

        single = (
            threading.active_count() == 1 and 'fork' in multiprocessing.get_all_start_methods()
        )
        ctx = multiprocessing.get_context('fork' if single else 'spawn')
        with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
            rows = list(pool.map(_one, work))
    wall = time.perf_counter() - t0
    rows.sort(key=lambda r: (r['recorded_at_unix'] == '', r['recorded_at_unix'] or 0.0))
    runs = _write_runs(out / 'runs.csv', rows)
    trend = _trend(out / 'trend.png', rows)
    failed = 0
    for r in rows:
        if r['error']:
            failed += 1
            print(f'{prog}: warning: {r["error"]}', file=sys.stderr, flush=True)
        for w in filter(None, str(r['warnings']).split(' | ')):
            print(f'{prog}: warning: bag {r["bag"]}: {w}', file=sys.stderr, flush=True)
    head = f'{"bag":40s} {"recorded (UTC)":20s} {"side":>13s} {"rms 1.6-10":>11s}'
    head += f' {"rms 1.6-100":>12s}'
    print(head)
    for r in rows:
        sides = r['sides'] or 'FAILED'
        for side in r['sides'].split('+') if r['sides'] else ['']:
            r10 = r.get(f'{side}_rms_1.6-10Hz', '') if side else ''
            r100 = r.get(f'{side}_rms_1.6-100Hz', '') if side else ''
            print(
                f'{Path(r["bag"]).name[:40]:40s} {str(r["recorded_at"])[:19]:20s} '
                f'{side or sides:>13s} {_fmt(r10, 11, 3)} {_fmt(r100, 12, 4)}'
            )
    written = ', '.join(p.name for p in (runs, trend) if p is not None)
    print(
        f'{len(rows) - failed} of {len(rows)} bags analysed in {wall:.1f} s with {jobs} '
        f'job(s); wrote {out}: {written} and one directory per bag'
    )
    return 2 if failed else 0


def _fmt(value: Any, width: int, digits: int) -> str:
    if value == '' or value is None:
        return ' ' * width
    return f'{float(value):{width}.{digits}f}'
