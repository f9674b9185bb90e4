"""``pneutdc-demo`` (``make demo``): the main job, the whole node graph on the simulated plant.

1. runs the graph passive (TDC off) in lock-step, every node its own process, recorded to a
   rosbag2 bag;
2. runs it again active (TDC on);
3. analyses both bags (transmissibility, coherence, 1/3 octave against the vibration
   criteria) and writes ``runs/<timestamp>/report.json``, the curve files and the plots;
4. prints the band table beside the paper's numbers, a table of the two graph runs, and
   every file it wrote;
5. then the whole table (``docs/table.md``): the four-mount top passive, modal and per mount
   on the same floor, heave, pitch and roll band rms and ratios, from the offline four-mount
   simulator (the lockstep four-mount graph gives the same samples bit for bit,
   ``tests/graph/test_table_graph.py``), written to ``table.json`` (``--table-duration``;
   0 leaves it out).

The default record (65 s, the first 10 s left out) gives 0.2 Hz resolution with 21 averages;
``--quick`` is the short mode for tests.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from datetime import datetime
import json
import math
from pathlib import Path
import sys
import threading
import time
from typing import Any

from pneutdc_analysis.graphvalues import default_config_path
from pneutdc_analysis.transmissibility import analyse_bags, band_lines
from pneutdc_bringup.launcher import LaunchSpec, experiment_overrides, launch
from pneutdc_bringup.progress import PlantClock
from pneutdc_common.cli import ArgumentParser, directory_argument
from pneutdc_common.errors import ConfigurationError, PneutdcError
from pneutdc_common.ros.domain import resolve_domain_id

__all__ = ['main', 'run_demo']

GRAPH = ('plant_sim', 'state_estimator', 'tdc_controller', 'actuator_compensator', 'recorder')


def _run_graph(
    mode: str,
    out: Path,
    duration: float,
    storage: str,
    progress: bool,
    executor: str,
    domain: int,
) -> dict[str, Any]:
    bag = out / f'{mode}_bag'
    stats_file = out / 'logs' / mode / 'plant_stats.json'
    stats_file.parent.mkdir(parents=True, exist_ok=True)
    spec = LaunchSpec(
        nodes=GRAPH,
        params_file=default_config_path(),
        overrides=experiment_overrides(
            'lockstep',
            duration,
            tdc_enabled=mode == 'active',
            bag=bag,
            storage=storage,
            stats_file=stats_file,
        ),
        domain_id=domain,
        log_dir=out / 'logs' / mode,
        executor=executor,
    )
    clock = PlantClock(domain, 'pneutdc_demo_progress') if progress else None
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(
            total=duration,
            desc=f'{mode} graph',
            unit='sim s',
            leave=True,
            bar_format='{l_bar}{bar}| {n:.1f}/{total:.0f} sim s [{elapsed}<{remaining}]',
        )
    t0 = time.monotonic()
    result: dict[str, Any] = {}

    def watch() -> None:
        while 'status' not in result:
            if bar is not None and clock is not None:
                bar.n = min(duration, clock.sim_time)
                bar.refresh()
            time.sleep(0.5)

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    try:
        status, graph = launch(spec, timeout=duration * 20 + 120)
    finally:
        result['status'] = 'done'
        watcher.join(timeout=2.0)
        if bar is not None:
            bar.n = duration
            bar.refresh()
            bar.close()
        if clock is not None:
            clock.close()
    wall = time.monotonic() - t0
    if status != 0:
        logs = {n: graph.log(n).strip().splitlines()[-8:] for n in spec.nodes}
        detail = '\n'.join(f'  {n}: {line}' for n, lines in logs.items() for line in lines)
        raise PneutdcError(f'the {mode} graph run failed (status {status}):\n{detail}')
    plant: dict[str, Any] = {}
    if stats_file.exists():
        plant = json.loads(stats_file.read_text())
    return {'bag': str(bag), 'domain_id': domain, 'wall_time': wall, 'plant': plant}


def run_demo(
    out: Path,
    duration: float = 65.0,
    skip: float = 10.0,
    resolution: float = 0.2,
    storage: str = 'mcap',
    progress: bool = True,
    executor: str = 'events',
    domain: int | None = None,
) -> dict[str, Any]:
    """Passive run, active run, analysis; returns the report (written to report.json).

    Both graph runs are in ``domain`` (default: a free one, claimed for the demo).
    """
    out.mkdir(parents=True, exist_ok=True)
    if domain is None:
        domain = resolve_domain_id('auto')
        assert domain is not None
    runs = {}
    for mode in ('passive', 'active'):
        runs[mode] = _run_graph(mode, out, duration, storage, progress, executor, domain)
    demo = {
        'graph': 'lockstep, one process per node (plant_sim, state_estimator, '
        'tdc_controller, actuator_compensator, recorder)',
        'duration_per_run_s': duration,
        'skipped_s': skip,
        'runs': runs,
        'config': str(default_config_path()),
    }
    return analyse_bags(
        runs['passive']['bag'],
        runs['active']['bag'],
        out,
        resolution=resolution,
        skip=skip,
        summary_name=REPORT,
        extra={'demo': demo},
        overlays=('analytic', 'reference', 'paper'),
        run=out.name,
    )


#: The one report file of a demo run.
REPORT = 'report.json'
#: The four-mount table's figures of a demo run.
TABLE_REPORT = 'table.json'


def run_table_demo(out: Path, duration: float, settle: float, resolution: float) -> dict[str, Any]:
    """The four-mount table passive, modal and per mount: per-mode band figures.

    Offline (:func:`~pneutdc_analysis.table_sim.simulate_table`, the default table and floor,
    seed 0), ``settle`` + ``duration`` simulated seconds per run; the figures are those of
    ``pneutdc-sim table`` (:func:`~pneutdc_analysis.table_report.analyse_table`) at
    ``resolution`` [Hz]. Writes ``table.json`` in ``out``.
    """
    from pneutdc_analysis.graphvalues import graph_values
    from pneutdc_analysis.table_report import analyse_table
    from pneutdc_analysis.table_sim import simulate_table
    from pneutdc_plant.config import build_table_parameters

    values = graph_values(default_config_path(), {'plant_sim': {'plant': 'table'}})
    runs = {}
    t0 = time.monotonic()
    for side in ('passive', 'modal', 'per_mount'):
        structure = None if side == 'passive' else side
        runs[side] = simulate_table(values, structure, duration, settle, tdc=side != 'passive')
    table = build_table_parameters(values['plant_sim'])
    summary = analyse_table(table, runs, resolution).summary
    summary['demo'] = {
        'source': 'offline four-mount simulator (pneutdc_analysis.table_sim)',
        'duration_s': duration,
        'settle_s': settle,
        'resolution_hz': resolution,
        'wall_time_s': time.monotonic() - t0,
    }
    (out / TABLE_REPORT).write_text(json.dumps(summary, indent=1, default=float))
    return summary


def table_lines(summary: dict[str, Any]) -> list[str]:
    """The table's per-mode band rms of |T| and passive/active ratios, one line per mode."""
    d = summary['demo']
    lines = [
        f'the whole table: four mounts, one rigid top ({d["duration_s"]:g} s offline per run, '
        f'{d["resolution_hz"]:g} Hz; docs/table.md)',
        f'  {"":10s} {"mode":6s} {"rms 1.6-10 Hz":>14s} {"rms 1.6-100 Hz":>15s} '
        f'{"passive / active":>17s}',
    ]
    for side, figures in summary['modal'].items():
        for mode in ('heave', 'pitch', 'roll'):
            row = figures[mode]
            ratio = ''
            if side in summary['improvement']:
                r = summary['improvement'][side][mode]
                ratio = f'{r["rms_1.6-10Hz"]:5.1f}x {r["rms_1.6-100Hz"]:5.1f}x'
            lines.append(
                f'  {side:10s} {mode:6s} {row["rms_1.6-10Hz"]:14.3f} {row["rms_1.6-100Hz"]:15.4f} '
                f'{ratio:>17s}'
            )
    return lines


def run_lines(report: dict[str, Any]) -> list[str]:
    """The two graph runs as a table: wall time, real-time factor, samples, commands, latency."""
    head = (
        f'{"run":8s} {"wall [s]":>9s} {"x real":>7s} {"samples":>8s} {"commands":>9s} '
        f'{"missing":>8s} {"late":>5s} {"latency p50 / p99 / max [ms]":>29s}'
    )
    lines = [head]
    for mode, r in report['demo']['runs'].items():
        p = r.get('plant') or {}
        lat = p.get('latency_ms') or {}
        rtf = p.get('real_time_factor')

        def ms(key: str, lat: dict[str, Any] = lat) -> str:
            v = lat.get(key)
            return f'{v:.3g}' if isinstance(v, int | float) else '-'

        latency = f'{ms("p50_ms")} / {ms("p99_ms")} / {ms("max_ms")}'
        lines.append(
            f'{mode:8s} {r["wall_time"]:9.1f} {rtf if rtf is None else f"{rtf:.2f}":>7} '
            f'{p.get("samples_published", "-"):>8} {p.get("commands_received", "-"):>9} '
            f'{p.get("missing_commands", "-"):>8} {p.get("late_commands", "-"):>5} '
            f'{latency:>29s}'
        )
    return lines


def check_options(args: argparse.Namespace) -> None:
    """Refuse, before any run starts, what the runs could not honour (one line each).

    Examples
    --------
    >>> ns = argparse.Namespace(duration=20.0, skip=25.0, resolution=0.5, table_duration=None)
    >>> check_options(ns)
    Traceback (most recent call last):
    ...
    pneutdc_common.errors.ConfigurationError: --skip 25: leaves nothing of --duration 20 to \
analyse
    """
    for name in ('duration', 'skip', 'resolution', 'table_duration'):
        value = getattr(args, name)
        if value is None:
            continue
        positive = name in ('duration', 'resolution')
        if not math.isfinite(value) or value < 0 or (positive and value == 0):
            bound = '> 0' if positive else '>= 0'
            raise ConfigurationError(
                f'--{name.replace("_", "-")} {value:g}: must be a finite number {bound}'
            )
    if args.skip >= args.duration:
        raise ConfigurationError(
            f'--skip {args.skip:g}: leaves nothing of --duration {args.duration:g} to analyse'
        )


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``pneutdc-demo``."""
    p = ArgumentParser(prog='pneutdc-demo', description=__doc__.split('\n\n')[0])
    p.add_argument(
        '--out', type=directory_argument, help='output directory (default runs/<timestamp>)'
    )
    p.add_argument('--duration', type=float, help='simulated seconds per run (65; --quick: 20)')
    p.add_argument('--skip', type=float, help='start-up seconds left out (10; --quick: 2)')
    p.add_argument('--resolution', type=float, help='[Hz] (0.2; --quick: 0.5)')
    p.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap')
    p.add_argument('--executor', choices=('events', 'single'), default='events')
    p.add_argument('--quick', action='store_true', help='short runs (20 s, 0.5 Hz) for tests')
    p.add_argument('--no-progress', action='store_true')
    p.add_argument(
        '--table-duration',
        type=float,
        help='simulated seconds per run of the four-mount table (40; --quick: 10; 0: no table)',
    )
    p.add_argument(
        '--domain-id',
        help="ROS_DOMAIN_ID of the graph runs, or 'auto' (default: the exported ROS_DOMAIN_ID, "
        'else auto: a free id in 1..101)',
    )
    args = p.parse_args(argv)
    defaults = (20.0, 2.0, 0.5) if args.quick else (65.0, 10.0, 0.2)
    for name, value in zip(('duration', 'skip', 'resolution'), defaults, strict=True):
        if getattr(args, name) is None:
            setattr(args, name, value)
    out = args.out or Path('runs') / datetime.now().strftime('%Y%m%d-%H%M%S')
    try:
        check_options(args)
        domain = resolve_domain_id(args.domain_id, default='auto')
    except PneutdcError as exc:
        print(f'pneutdc-demo: error: {exc}', file=sys.stderr)
        return 2
    assert domain is not None
    print(f'pneutdc-demo: ROS_DOMAIN_ID={domain}', file=sys.stderr)
    try:
        report = run_demo(
            out,
            args.duration,
            args.skip,
            args.resolution,
            args.storage,
            progress=not args.no_progress and sys.stderr.isatty(),
            executor=args.executor,
            domain=domain,
        )
    except PneutdcError as exc:
        print(f'pneutdc-demo: error: {exc}', file=sys.stderr)
        return 1
    for line in report.get('warnings', []):
        print(f'pneutdc-demo: warning: {line}', file=sys.stderr)
    print()
    print('\n'.join(band_lines(report)))
    print()
    print('\n'.join(run_lines(report)))
    print(f'\nwrote {out}:')
    for name in report['files']:
        print(f'  {out / name}')
    for mode, r in report['demo']['runs'].items():
        print(f'  {r["bag"]} ({mode} bag)')
    table_duration = args.table_duration
    if table_duration is None:
        table_duration = 10.0 if args.quick else 40.0
    if table_duration > 0:
        table = run_table_demo(out, table_duration, 2.0, max(args.resolution, 0.5))
        print()
        print('\n'.join(table_lines(table)))
        print(f'\nwrote {out / TABLE_REPORT}')
    return 0


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
