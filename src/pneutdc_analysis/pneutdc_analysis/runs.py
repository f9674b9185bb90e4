"""Offline experiments: scenario runs, Fig. 17 set, transient, actuator identification, b sweep.

Each function writes a run directory (time series, ``summary.json``, PNG plots) and returns
the summary. ``pneutdc-sim`` (:mod:`pneutdc_analysis.sim_cli`) is a thin command line on top.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
import platform
import time
from typing import Any

import numpy as np

from pneutdc_analysis import plots
from pneutdc_analysis.actuator_id import identify_valve, pressure_tracking
from pneutdc_analysis.graphvalues import GraphValues
from pneutdc_analysis.report import (
    Record,
    analyse_transmissibility,
    write_json,
    write_results,
)
from pneutdc_analysis.scenarios import SCENARIOS, apply_scenario, build_loop, scenario
from pneutdc_analysis.simulator import SimulationResult
from pneutdc_analysis.stability import closed_loop_poles, gain_sweep
from pneutdc_analysis.transient import resonance_settling
from pneutdc_plant.config import build_isolator, residual_delay

Overrides = Mapping[str, Mapping[str, Any]]

__all__ = [
    'RunOptions',
    'band_table',
    'run_actuator_id',
    'run_b_sweep',
    'run_scenarios',
    'run_transient',
    'simulate',
]


@dataclass(frozen=True)
class RunOptions:
    """Options common to the offline runs.

    Parameters
    ----------
    duration : float
        Recorded length of each closed-loop run [s] (130 s gives 50 averages at 0.2 Hz).
    settle : float
        Unrecorded lead-in [s].
    resolution : float
        Frequency resolution of the transmissibility [Hz].
    enable_at : float
        Switch-on time of the transient run [s].
    progress : bool
        Show progress bars.
    save_timeseries : bool
        Write ``timeseries.npz`` per run.
    curve_format : {'csv', 'npz'}
        Format of the curve files (``transmissibility.csv``, ``third_octave.csv``).
    overlays : tuple of str
        Overlays of the transmissibility plot (``analytic``, ``reference``, ``paper``).
    """

    duration: float = 130.0
    settle: float = 10.0
    resolution: float = 0.2
    enable_at: float = 50.0
    progress: bool = True
    save_timeseries: bool = True
    curve_format: str = 'csv'
    overlays: tuple[str, ...] = ('analytic',)


@contextmanager
def _progress(total: int, label: str, enabled: bool) -> Iterator[Callable[[int], Any] | None]:
    if not enabled:
        yield None
        return
    from tqdm import tqdm

    with tqdm(total=total, desc=label, unit='sample', unit_scale=True, leave=False) as bar:
        yield bar.update


def simulate(
    values: GraphValues,
    name: str,
    duration: float,
    settle: float = 10.0,
    enable_at: float | None = None,
    progress: bool = False,
    user: Overrides | None = None,
) -> SimulationResult:
    """Run scenario ``name`` for ``settle`` + ``duration`` seconds; return the record.

    ``user`` overrides (explicit options) win over the scenario's own settings.
    """
    chosen = scenario(name)
    applied = apply_scenario(values, chosen, user)
    loop = build_loop(applied, chosen)
    fs = applied['plant_sim']['sample_rate']
    total = int(round((duration + settle) * fs))
    t0 = time.perf_counter()
    with _progress(total, name, progress) as update:
        result = loop.run(
            duration, settle, chosen.enable_at if enable_at is None else enable_at, progress=update
        )
    wall = time.perf_counter() - t0
    result.meta.update(
        scenario=name,
        description=chosen.description,
        figure=chosen.figure,
        duration=duration,
        settle=settle,
        wall_time=wall,
        real_time_factor=(duration + settle) / wall if wall > 0 else None,
        ground=loop.plant.ground.description,
        ground_rms_velocity=loop.plant.ground.rms_velocity(),
        tdc_gain=loop.tdc.config.gain,
        delayed_input=loop.tdc.config.delayed_input,
        tdc_warnings=list(loop.tdc.config.warnings),
        valve_saturations=loop.plant.actuator.saturations,
        tdc_limited=loop.tdc.limited,
        tdc_fault=loop.tdc.fault,
        compensator_fault=loop.compensator.fault if loop.compensator is not None else None,
        parameters=applied,
    )
    return result


def _run_meta(run: SimulationResult) -> dict[str, Any]:
    skip = ('parameters', 'scenario', 'description', 'figure')
    return {k: v for k, v in run.meta.items() if k not in skip}


def _record(result: SimulationResult) -> Record:
    return Record(result['base_accel'], result['payload_accel'], result.sample_rate)


def _environment() -> dict[str, Any]:
    return {'python': platform.python_version(), 'machine': platform.machine()}


def run_scenarios(
    names: Iterable[str],
    values: GraphValues,
    options: RunOptions,
    out_dir: Path,
    user: Overrides | None = None,
) -> dict[str, dict[str, Any]]:
    """Run closed-loop scenarios and their passive reference; write one directory each.

    With more than one scenario a combined Fig. 17 plot (``fig17_transmissibility.png``) and
    ``fig17_summary.json`` are written in ``out_dir`` too.
    """
    names = list(names)
    out_dir.mkdir(parents=True, exist_ok=True)
    passive = simulate(
        values, 'passive', options.duration, options.settle, progress=options.progress, user=user
    )
    isolator = build_isolator(values['plant_sim'])
    summaries: dict[str, dict[str, Any]] = {}
    curves = {}
    for name in names:
        run = (
            passive
            if name == 'passive'
            else simulate(
                values,
                name,
                options.duration,
                options.settle,
                progress=options.progress,
                user=user,
            )
        )
        active = None if name == 'passive' else _record(run)
        analysis = analyse_transmissibility(
            _record(passive), active, resolution=options.resolution, isolator=isolator
        )
        summary = {
            'scenario': name,
            'description': run.meta['description'],
            'figure': run.meta['figure'],
            'source': 'offline simulator (pneutdc_analysis.simulator)',
            'run': _run_meta(run),
            **analysis.summary,
        }
        if name != 'passive':
            poles = closed_loop_poles(run.meta['parameters'], SCENARIOS[name])  # applied
            summary['stability'] = poles.to_dict()
        summary['environment'] = _environment()
        summary['parameters'] = run.meta['parameters']
        run_dir = out_dir / name
        run_dir.mkdir(parents=True, exist_ok=True)
        written = []
        if options.save_timeseries:
            run.save_npz(str(run_dir / 'timeseries.npz'))
            written.append(run_dir / 'timeseries.npz')
        params = run.meta['parameters']
        title = (
            f'{name} (offline simulator) | seed {params["plant_sim"]["seed"]} | '
            f'b = {params["tdc_controller"]["gain"]:g} Pa s$^2$/m'
        )
        tdc = params['tdc_controller']
        write_results(
            analysis,
            run_dir,
            summary,
            fmt=options.curve_format,
            written=written,
            isolator=isolator,
            title=title,
            overlays=options.overlays,
            reference=(tdc['reference_frequency'], tdc['reference_damping']),
        )
        summaries[name] = summary
        curves[name] = analysis.curves['active' if active is not None else 'passive']
    if len(names) > 1:
        f = np.geomspace(0.5, 100.0, 400)
        plots.plot_transmissibility(
            curves,
            out_dir / 'fig17_transmissibility.png',
            analytic={'passive': (f, np.abs(isolator.transmissibility(f)))},
            title='Simulated transmissibility (paper Fig. 3 and 17)',
        )
        write_json(out_dir / 'fig17_summary.json', {'scenarios': band_table(summaries)})
    return summaries


def band_table(summaries: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """One row per scenario: the curve's band figures and whether the loop is stable."""
    table = {}
    for name, s in summaries.items():
        side = s['passive'] if name == 'passive' else s['active']
        table[name] = {
            'rms_1.6-10Hz': side['rms_1.6-10Hz'],
            'rms_1.6-100Hz': side['rms_1.6-100Hz'],
            'mean_0.5-100Hz': side['mean_0.5-100Hz'],
            'peak_frequency': side['peak_frequency'],
            'peak_magnitude': side['peak_magnitude'],
            'stable': s.get('stability', {}).get('stable'),
        }
    return table


def run_transient(
    values: GraphValues, options: RunOptions, out_dir: Path, user: Overrides | None = None
) -> dict[str, Any]:
    """Fig. 18: TDC switched on at ``options.enable_at`` while the table runs."""
    out_dir.mkdir(parents=True, exist_ok=True)
    duration = max(options.duration, options.enable_at + 20.0)
    run = simulate(
        values,
        'transient',
        duration,
        options.settle,
        options.enable_at,
        progress=options.progress,
        user=user,
    )
    fs = run.sample_rate
    result = resonance_settling(run['time'], run['payload_accel'], options.enable_at, fs)
    summary = {
        'scenario': 'transient',
        'figure': 'Fig. 18',
        'switch_on': options.enable_at,
        **result.to_dict(),
        'paper_settle_time': 2.0,
        'run': _run_meta(run),
        'parameters': run.meta['parameters'],
    }
    write_json(out_dir / 'summary.json', summary)
    plots.plot_time_history(
        run['time'],
        {'payload acceleration': run['payload_accel']},
        out_dir / 'time_history.png',
        markers={'TDC on': options.enable_at},
        zoom=(options.enable_at - 6.0, options.enable_at + 6.0),
        title=f'Payload after switching TDC on (paper Fig. 18); base '
        f'{np.std(run["base_accel"]):.3g} m/s$^2$ rms; resonance settled in '
        f'{result.settle_time:.2f} s',
    )
    if options.save_timeseries:
        run.save_npz(str(out_dir / 'timeseries.npz'))
    return summary


def run_actuator_id(
    values: GraphValues,
    options: RunOptions,
    out_dir: Path,
    levels: Iterable[float] = (1.6, 8.0, 80.0),
    seed: int = 0,
) -> dict[str, Any]:
    """Fig. 7-12: FRF_VP and the Eq. (14) fit; FRF_DP with feedforward alone and with FB."""
    out_dir.mkdir(parents=True, exist_ok=True)
    ident = identify_valve(values['plant_sim'], duration=max(options.duration, 400.0), seed=seed)
    tracking = {}
    frf_dp = {}
    for level in levels:
        res = pressure_tracking(values, level, duration=max(options.duration, 200.0), seed=seed)
        tracking[f'ff+fb {level:g} Pa'] = res.to_dict()
        frf_dp[f'FF+FB, {level:g} Pa rms'] = res.frf
    ff_only = pressure_tracking(
        values, min(levels), duration=max(options.duration, 200.0), seed=seed, feedback=False
    )
    tracking[f'ff {min(levels):g} Pa'] = ff_only.to_dict()
    residual = residual_delay(values['plant_sim'])
    summary = {
        'scenario': 'actuator_id',
        'figure': 'Fig. 7-12',
        'frf_vp_fit': ident.to_dict(),
        'frf_dp': tracking,
        'configured_residual_delay': residual,
        'paper': {'residual_delay': 0.013, 'source': 'Eq. (17)'},
        'parameters': {k: values[k] for k in ('plant_sim', 'actuator_compensator')},
    }
    write_json(out_dir / 'summary.json', summary)
    plots.plot_frf(
        {'FRF_VP (simulated valve)': ident.frf},
        out_dir / 'frf_vp.png',
        fits={'FRF_VP (simulated valve)': ident.fit},
        title='Valve voltage to chamber pressure (paper Fig. 8)',
    )
    plots.plot_frf(
        frf_dp,
        out_dir / 'frf_dp.png',
        title='Compensated actuator, desired to measured pressure (paper Fig. 10)',
    )
    low = min(levels)
    plots.plot_frf(
        {
            f'FF only, {low:g} Pa': ff_only.frf,
            f'FF+FB, {low:g} Pa': frf_dp[f'FF+FB, {low:g} Pa rms'],
        },
        out_dir / 'frf_dp_ff_vs_fb.png',
        title='Feedforward alone vs feedforward + feedback (paper Fig. 12)',
    )
    return summary


def run_b_sweep(
    values: GraphValues,
    options: RunOptions,
    out_dir: Path,
    residual_delays: Iterable[float] = (0.001, 0.003, 0.005, 0.008, 0.010, 0.013, 0.016, 0.020),
    n_gains: int = 120,
) -> dict[str, Any]:
    """Stable range of b for measured and commanded delayed input vs the residual delay."""
    out_dir.mkdir(parents=True, exist_ok=True)
    delays = list(residual_delays)
    with _progress(2 * len(delays) * n_gains, 'b sweep', options.progress) as update:
        sweep = gain_sweep(values, SCENARIOS['all'], delays, n_gains=n_gains, progress=update)
    unfiltered = {node: dict(v) for node, v in values.items()}
    unfiltered['state_estimator']['filter_pressure'] = False
    with _progress(
        len(delays) * n_gains, 'b sweep (acceleration filtered only)', options.progress
    ) as update:
        sweep_unfiltered = gain_sweep(
            unfiltered,
            SCENARIOS['all'],
            delays,
            modes=('measured',),
            n_gains=n_gains,
            progress=update,
        )
    summary = {
        'scenario': 'b_sweep',
        'figure': 'Eq. (10), Eq. (18)',
        **sweep.to_dict(),
        'measured_acceleration_filtered_only': sweep_unfiltered.to_dict()['stable_ranges'],
        'paper': {'eq10': [0.0, 39714.0], 'eq18_experiment': [15000.0, 35000.0]},
        'parameters': values,
    }
    write_json(out_dir / 'summary.json', summary)
    plots_path = out_dir / 'stability.png'
    _plot_sweep(sweep, sweep_unfiltered, plots_path)
    return summary


def _plot_sweep(sweep: Any, unfiltered: Any, path: Path) -> Path:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    idx = int(np.argmin(np.abs(sweep.residual_delays - 0.013)))
    ax = axes[0]
    for mode in sweep.modes:
        ax.plot(sweep.gains, sweep.radius[mode][idx], label=f'{mode} u(t-L)')
    ax.plot(
        unfiltered.gains,
        unfiltered.radius['measured'][idx],
        label='measured, acceleration filtered only',
        ls='--',
    )
    ax.axhline(1.0, color='k', lw=0.8)
    for x, lab in (
        (sweep.mass_per_area, 'm/Ap'),
        (39714.0, '39714 (paper)'),
        (35000.0, 'b = 35000'),
    ):
        ax.axvline(x, color='grey', ls=':', lw=0.8)
        ax.text(x, ax.get_ylim()[1], lab, rotation=90, va='top', fontsize=7)
    ax.set_xlabel('TDC gain b [Pa s$^2$/m]')
    ax.set_ylabel('spectral radius of the loop')
    ax.set_title(f'residual actuator delay {sweep.residual_delays[idx] * 1e3:g} ms')
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    ax = axes[1]
    for mode, style in (('measured', 'C0'), ('commanded', 'C1')):
        for i, d in enumerate(sweep.residual_delays):
            for lo, hi in sweep.intervals(mode, i):
                ax.plot(
                    [d * 1e3, d * 1e3],
                    [lo, hi],
                    color=style,
                    lw=6 if mode == 'measured' else 3,
                    alpha=0.6,
                    label=mode if i == 0 else None,
                )
    ax.axhline(sweep.mass_per_area, color='grey', ls=':', lw=0.8)
    ax.set_xlabel('residual actuator delay [ms]')
    ax.set_ylabel('stable range of b [Pa s$^2$/m]')
    ax.set_title('stable gains (bars) vs residual delay')
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
