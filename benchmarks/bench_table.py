"""The four-mount table offline: speed of the table loop and the full-length figures.

Prints

1. simulated seconds per wall second of :class:`~pneutdc_analysis.table_sim.TableLoop` with
   each control structure (30 s, median of three);
2. ``pneutdc-sim table`` at full length (seed 0, default table, random floor: 130 s records
   at 0.2 Hz for the band figures, 600 s for the warp and the passive-vs-analytic check at
   0.05 Hz): per-mode rms of |T| and passive/active ratios for both structures, the warp
   against its bound, the poles, the 3 x 3 agreement with the analytic passive top;
3. the ratios of a single mount given the pitch and the roll mode's stiffness and damping per
   inertia (scenario ``all``, 130 s), beside the modal pitch and roll.

Usage: ``.venv/bin/python benchmarks/bench_table.py`` (about 4 minutes on this machine;
``--speed-only`` for part 1). The numbers are quoted in ``docs/table.md``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import statistics
import tempfile
import time

import numpy as np

from pneutdc_analysis import spectral
from pneutdc_analysis.graphvalues import graph_values
from pneutdc_analysis.runs import RunOptions, simulate
from pneutdc_analysis.table_report import print_table_summary, run_table
from pneutdc_analysis.table_sim import build_table_loop
from pneutdc_common.rigid import kinematic_matrix
from pneutdc_plant.config import build_table_parameters


def speed(values) -> None:
    for structure in ('modal', 'per_mount'):
        factors = []
        for _ in range(3):
            loop = build_table_loop(values, structure)
            t0 = time.perf_counter()
            loop.run(30.0)
            factors.append(30.0 / (time.perf_counter() - t0))
        runs = ', '.join(f'{f:.1f}' for f in factors)
        print(
            f'table loop, {structure:9s}: {statistics.median(factors):5.1f} simulated s per '
            f'wall s (runs: {runs})'
        )


def single_mount_equivalents(values, summary) -> None:
    table = build_table_parameters(values['plant_sim'])
    e = kinematic_matrix(table.positions, (table.cog_x, table.cog_y))
    stiffness = e.T @ np.diag([m.stiffness for m in table.mounts]) @ e
    damping = e.T @ np.diag([m.diaphragm_damping for m in table.mounts]) @ e
    m = table.mount.payload_mass
    print("\nsingle mount with the mode's k/m and c/m (scenario all, 130 s, 0.2 Hz):")
    for j, (mode, inertia) in enumerate(
        (('pitch', table.inertia_pitch), ('roll', table.inertia_roll)), start=1
    ):
        k, c = stiffness[j, j] / inertia, damping[j, j] / inertia
        plant = {
            'diaphragm_stiffness': m * k - table.mount.chamber_stiffness,
            'diaphragm_damping': m * c,
        }
        runs = [
            simulate(values, n, 130.0, 10.0, user={'plant_sim': plant}) for n in ('passive', 'all')
        ]
        curves = [
            spectral.transmissibility(r['base_accel'], r['payload_accel'], 1000.0, resolution=0.2)
            for r in runs
        ]
        ratios = [
            spectral.band_rms(curves[0], *band) / spectral.band_rms(curves[1], *band)
            for band in ((1.6, 10.0), (1.6, 100.0))
        ]
        modal = summary['improvement']['modal'][mode]
        print(
            f'  {mode}: k/m = {k:.0f} 1/s^2 ({np.sqrt(k) / 2 / np.pi:.2f} Hz), c/m = {c:.2f} 1/s:'
            f' single mount {ratios[0]:.2f}x, {ratios[1]:.2f}x; modal {mode} '
            f'{modal["rms_1.6-10Hz"]:.2f}x, {modal["rms_1.6-100Hz"]:.2f}x'
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--speed-only', action='store_true')
    parser.add_argument('--out', type=Path, help='keep the run directory here')
    args = parser.parse_args()
    values = graph_values()
    speed(values)
    if args.speed_only:
        return
    options = RunOptions(duration=130.0, settle=10.0, resolution=0.2, progress=False)
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        t0 = time.perf_counter()
        summary = run_table(
            values,
            RunOptions(**{**options.__dict__, 'save_timeseries': False}),
            out,
            long_duration=600.0,
        )
        print(f'\npneutdc-sim table (130 s / 600 s): {time.perf_counter() - t0:.0f} s wall')
        print_table_summary(summary)
    single_mount_equivalents(values, summary)


if __name__ == '__main__':
    main()
