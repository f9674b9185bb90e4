"""The four-mount table offline: runs, modal and per-mount transmissibility, warp, reports.

:func:`run_table` is ``pneutdc-sim table``: the passive table and each control structure on the
same floor, analysed as ``docs/table.md`` describes:

* per mount, today's H1 from the floor under the mount to the top above it
  (:func:`pneutdc_analysis.spectral.transmissibility`);
* the modal 3 x 3 transmissibility from floor heave/pitch/roll to top heave/pitch/roll about the
  mounts' centre, both from four accelerometers through the sensing matrix, by MIMO H1 with the
  multiple coherence of each output (:mod:`pneutdc_analysis.mimo`); band rms of every element;
* the passive estimate against the analytic matrix of the rigid top
  (:meth:`pneutdc_plant.table.TableParameters.transmissibility`) where the multiple coherence
  exceeds 0.95, at a fine resolution over a long record;
* the warp combination of the four chamber pressures over a long run, against its bound;
* the discrete closed-loop poles of each structure.

It writes ``summary.json``, ``modal_transmissibility.csv``, ``mount_transmissibility.csv`` and
PNG plots (``modal_transmissibility.png``, ``modal_coherence.png``,
``mount_transmissibility.png``, ``warp.png``). The analysis functions take arrays, so bag
records analyse the same way.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
import math
from pathlib import Path
import platform
from typing import Any

import numpy as np

from pneutdc_actuator.compensator import PressureCompensator
from pneutdc_actuator.config import compensator_config
from pneutdc_actuator.supervisor import ValveSupervisor
from pneutdc_analysis import spectral
from pneutdc_analysis.graphvalues import GraphValues
from pneutdc_analysis.mimo import MimoResponse, mimo_h1, row_errors
from pneutdc_analysis.report import BANDS, write_json
from pneutdc_analysis.runs import RunOptions
from pneutdc_analysis.table_sim import TableResult, simulate_table, table_poles
from pneutdc_common.errors import RecordError
from pneutdc_common.rigid import MODE_NAMES, MOUNT_NAMES, sensing_matrix, warp_combination
from pneutdc_controller.modal import STRUCTURES
from pneutdc_plant.actuator import ValveActuator
from pneutdc_plant.config import build_table_parameters, build_valve
from pneutdc_plant.table import TableParameters

__all__ = [
    'ANALYTIC_CHECK',
    'TARGETS',
    'TableAnalysis',
    'analyse_table',
    'print_table_summary',
    'run_table',
    'warp_bound',
    'warp_figures',
    'write_table_csv',
]

#: Settings of the passive-vs-analytic check: resolution [Hz], overlap, coherence threshold,
#: band [Hz] (finer than the band figures: at 0.2 Hz the Hann kernel alone biases the
#: heave resonance of the top by 15 %).
ANALYTIC_CHECK = {'resolution': 0.05, 'overlap': 2.0 / 3.0, 'min_coherence': 0.95}
ANALYTIC_BAND = (1.0, 100.0)
#: Fewer averages than this leave the check out (its random error would exceed the bias).
ANALYTIC_MIN_AVERAGES = 20
#: The issue's targets for the modal structure: passive/active rms of |T| per mode and band.
TARGETS = {'1.6-10Hz': 6.0, '1.6-100Hz': 5.0}
#: Band of the top's acceleration above the estimator's low-pass [Hz].
HIGH_BAND = (40.0, 400.0)
#: A stationary Gaussian warp pressure stays inside this many of its rms (docs/table.md).
WARP_PEAK_FACTOR = 6.0

Overrides = Mapping[str, Mapping[str, Any]]


@dataclass(frozen=True)
class TableAnalysis:
    """Result of :func:`analyse_table`: ``summary`` (JSON) and the curves behind it."""

    summary: dict[str, Any]
    modal: dict[str, MimoResponse]
    mounts: dict[str, list[spectral.FrequencyResponse]]


def _element_figures(frf: spectral.FrequencyResponse) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, (lo, hi) in BANDS.items():
        out[f'rms_{key}'] = spectral.band_rms(frf, lo, hi)
        out[f'min_coherence_{key}'] = spectral.min_coherence(frf, lo, hi)
    f_peak, m_peak = spectral.peak(frf, 0.5, 100.0)
    out['peak_frequency'] = f_peak
    out['peak_magnitude'] = m_peak
    return out


def modal_records(table: TableParameters, result: TableResult) -> tuple[np.ndarray, np.ndarray]:
    """Floor and top heave/pitch/roll accelerations (n, 3) about O from the 8 accelerometers."""
    g = sensing_matrix(table.kinematics)
    return result['base_accel'] @ g.T, result['payload_accel'] @ g.T


def analyse_table(
    table: TableParameters,
    runs: Mapping[str, TableResult],
    resolution: float = 0.2,
    window: str = 'hann',
    overlap: float = 0.5,
) -> TableAnalysis:
    """Per-mount and modal transmissibility figures of a passive run and the active ones.

    Parameters
    ----------
    table : TableParameters
        Geometry (the sensing matrix about the mounts' centre).
    runs : mapping
        ``'passive'`` and any of ``'modal'``, ``'per_mount'`` -> record.
    resolution, window, overlap
        Spectral settings of the band figures (0.2 Hz, Hann, as the paper).
    """
    if 'passive' not in runs:
        raise ValueError('analyse_table needs the passive run')
    modal: dict[str, MimoResponse] = {}
    mounts: dict[str, list[spectral.FrequencyResponse]] = {}
    summary: dict[str, Any] = {'modal': {}, 'mounts': {}, 'improvement': {}, 'targets': {}}
    for side, run in runs.items():
        floor, top = modal_records(table, run)
        h = mimo_h1(floor, top, run.sample_rate, resolution, window, overlap)
        modal[side] = h
        figures: dict[str, Any] = {}
        high = (h.frequency >= HIGH_BAND[0]) & (h.frequency <= HIGH_BAND[1])
        for i, out in enumerate(MODE_NAMES):
            figures[out] = _element_figures(h.element(i, i))
            # what the estimator's low-pass protects: the top's own motion above 40 Hz
            power = float(np.sum(h.output_psd[high, i]) * h.resolution)
            figures[out]['accel_rms_40-400Hz'] = math.sqrt(power)
        cross = {}
        for i, out in enumerate(MODE_NAMES):
            for j, inp in enumerate(MODE_NAMES):
                if i != j:
                    e = h.element(i, j)
                    cross[f'{out}_from_{inp}'] = {
                        f'rms_{key}': spectral.band_rms(e, lo, hi)
                        for key, (lo, hi) in BANDS.items()
                    }
        figures['cross'] = cross
        figures['averages'] = h.averages
        summary['modal'][side] = figures
        curves = [
            spectral.transmissibility(
                run['base_accel'][:, i],
                run['payload_accel'][:, i],
                run.sample_rate,
                resolution=resolution,
                window=window,
                overlap=overlap,
            )
            for i in range(4)
        ]
        mounts[side] = curves
        summary['mounts'][side] = {
            name: _element_figures(c) for name, c in zip(MOUNT_NAMES, curves, strict=True)
        }
    passive = summary['modal']['passive']
    for side in runs:
        if side == 'passive':
            continue
        active = summary['modal'][side]
        ratios = {
            mode: {
                f'rms_{key}': passive[mode][f'rms_{key}'] / active[mode][f'rms_{key}']
                for key in BANDS
            }
            for mode in MODE_NAMES
        }
        for mode in MODE_NAMES:
            ratios[mode]['accel_40-400Hz_over_passive'] = (
                active[mode]['accel_rms_40-400Hz'] / passive[mode]['accel_rms_40-400Hz']
            )
        summary['improvement'][side] = ratios
        summary['targets'][side] = {
            mode: {
                f'rms_{key}': {
                    'ratio': ratios[mode][f'rms_{key}'],
                    'at_least': target,
                    'met': bool(ratios[mode][f'rms_{key}'] >= target),
                }
                for key, target in TARGETS.items()
            }
            for mode in MODE_NAMES
        }
        p_m, a_m = summary['mounts']['passive'], summary['mounts'][side]
        summary['improvement'][f'{side}_mounts'] = {
            name: {
                f'rms_{key}': p_m[name][f'rms_{key}'] / a_m[name][f'rms_{key}'] for key in BANDS
            }
            for name in MOUNT_NAMES
        }
    first = next(iter(modal.values()))
    summary['analysis'] = {
        'resolution': first.resolution,
        'window': first.window,
        'overlap': first.overlap,
        'nperseg': first.nperseg,
        'averages': first.averages,
        'sample_rate': first.sample_rate,
        'reference_point': 'mounts centre',
    }
    return TableAnalysis(summary, modal, mounts)


def passive_vs_analytic(table: TableParameters, passive: TableResult) -> dict[str, Any]:
    """MIMO H1 of the whole passive record against the analytic matrix (:data:`ANALYTIC_CHECK`)."""
    floor, top = modal_records(table, passive)
    try:
        h = mimo_h1(
            floor,
            top,
            passive.sample_rate,
            ANALYTIC_CHECK['resolution'],
            overlap=ANALYTIC_CHECK['overlap'],
            min_averages=ANALYTIC_MIN_AVERAGES,
        )
    except RecordError as exc:
        return {'max_relative_error': None, 'skipped': str(exc)}
    errors = row_errors(
        h, table.transmissibility(h.frequency), ANALYTIC_BAND, ANALYTIC_CHECK['min_coherence']
    )
    return {
        **errors,
        'outputs': dict(zip(MODE_NAMES, errors['outputs'], strict=True)),
        'band': list(ANALYTIC_BAND),
        'min_multiple_coherence': ANALYTIC_CHECK['min_coherence'],
        'resolution': h.resolution,
        'overlap': h.overlap,
        'averages': h.averages,
        'record': len(passive) / passive.sample_rate,
        'modal_frequencies': table.modal_frequencies,
    }


def warp_bound(values: GraphValues, samples: int = 20_000) -> dict[str, float]:
    """The stationary rms of the warp pressure under the modal structure [Pa].

    The modal demand has no warp component and the four valve loops are identical, so the
    warp combination of the true chamber pressures obeys one chamber's compensated pressure
    loop with zero demand, driven only by the warp combination of the four pressure sensors'
    noise (rms sigma_n |c|_2). Its impulse response h is measured by stepping the very
    compensator, supervisor and valve objects; the stationary rms is
    sigma_n |c|_2 sqrt(sum h^2).

    The warp of the *measured* pressures (what a bag holds) adds the sensors' noise itself:
    (delta + h) applied to that noise, so its stationary rms is sigma_n |c|_2
    sqrt(sum (delta + h)^2) (``measured_stationary_rms``; ``measured_peak_bound`` the same
    multiple of it).
    """
    plant = values['plant_sim']
    comp_values = values['actuator_compensator']
    fs = float(plant['sample_rate'])
    period = int(round(1e9 / fs))
    valve = ValveActuator(build_valve(plant), fs)
    t = [0.0]
    sup = ValveSupervisor(
        PressureCompensator(compensator_config(comp_values)),
        period,
        int(comp_values['stale_samples']),
        comp_values['input_timeout'],
        clock=lambda: t[0],
    )
    latency = int(plant['command_latency'])
    pending = deque([sup.core.config.bias_voltage] * latency)
    start = 1000  # after the supervisor's warm-up
    response = []
    for k in range(start + samples):
        t[0] = k / fs
        measured = valve.pressure + (1.0 if k == start else 0.0)
        command = sup.lockstep_sample(k * period, 0.0, 1.0, measured)
        if latency:
            pending.append(command)
            command = pending.popleft()
        valve.advance(command)
        if k >= start:
            response.append(valve.pressure)
    gain = math.sqrt(float(np.sum(np.square(response))))
    with_noise = np.asarray(response)
    with_noise[0] += 1.0  # the sensor noise itself, in the sample it is read
    measured_gain = math.sqrt(float(np.sum(np.square(with_noise))))
    table = build_table_parameters(plant)
    c = warp_combination(table.kinematics)
    noise = float(plant['pressure_noise']) * float(np.linalg.norm(c))
    return {
        'noise_rms': noise,
        'noise_gain': gain,
        'stationary_rms': noise * gain,
        'peak_bound': WARP_PEAK_FACTOR * noise * gain,
        'measured_stationary_rms': noise * measured_gain,
        'measured_peak_bound': WARP_PEAK_FACTOR * noise * measured_gain,
    }


def warp_figures(warp: np.ndarray, sample_rate: float) -> dict[str, Any]:
    """Rms, peak, the rms of successive 100 s windows and the random-walk diffusion [Pa].

    ``diffusion`` is var(p_w(t + tau) - p_w(t)) / tau at tau = 10 s and 100 s [Pa^2/s]: the
    same number at both lags is a random walk (the warp has no restoring force).
    """
    w = np.asarray(warp, dtype=float)
    n = w.size
    block = int(round(100.0 * sample_rate))
    windows = [
        float(np.sqrt(np.mean(w[i : i + block] ** 2))) for i in range(0, n - block + 1, block)
    ]
    diffusion = {}
    for lag in (10.0, 100.0):
        k = int(round(lag * sample_rate))
        if k < n:
            d = w[k:] - w[:-k]
            diffusion[f'{lag:g}s'] = float(np.var(d) / lag)
    return {
        'rms': float(np.sqrt(np.mean(w**2))),
        'peak': float(np.max(np.abs(w))),
        'final': float(w[-1]),
        'rms_per_100s': windows,
        'diffusion': diffusion,
        'duration': n / sample_rate,
    }


@contextmanager
def _progress(total: int, label: str, enabled: bool) -> Iterator[Callable[[int], Any] | None]:
    if not enabled:
        yield None
        return
    from tqdm import tqdm

    with tqdm(total=total, desc=label, unit='sample', unit_scale=True, leave=False) as bar:
        yield bar.update


def _first(result: TableResult, seconds: float) -> TableResult:
    """The first ``seconds`` of every channel; the warp records stay whole."""
    n = int(round(seconds * result.sample_rate))
    return TableResult(
        result.sample_rate,
        {k: v[:n] for k, v in result.channels.items()},
        result.warp_true,
        result.warp_measured,
        dict(result.meta),
    )


def write_table_csv(analysis: TableAnalysis, table: TableParameters, out_dir: Path) -> list[Path]:
    """``modal_transmissibility.csv`` and ``mount_transmissibility.csv`` up to 100 Hz."""
    sides = list(analysis.modal)
    first = analysis.modal[sides[0]]
    keep = first.frequency <= 100.0
    f = first.frequency[keep]
    analytic = table.transmissibility(f)
    columns: dict[str, np.ndarray] = {'frequency_hz': f}
    for side in sides:
        h = analysis.modal[side]
        for i, out in enumerate(MODE_NAMES):
            for j, inp in enumerate(MODE_NAMES):
                t = h.response[keep, i, j]
                columns[f'{side}_{out}_from_{inp}_mag'] = np.abs(t)
                columns[f'{side}_{out}_from_{inp}_phase_deg'] = np.degrees(np.angle(t))
            columns[f'{side}_{out}_multiple_coherence'] = h.multiple_coherence[keep, i]
    for i, out in enumerate(MODE_NAMES):
        for j, inp in enumerate(MODE_NAMES):
            columns[f'analytic_passive_{out}_from_{inp}_mag'] = np.abs(analytic[:, i, j])
    mount_cols: dict[str, np.ndarray] = {'frequency_hz': f}
    for side in sides:
        for name, c in zip(MOUNT_NAMES, analysis.mounts[side], strict=True):
            mount_cols[f'{side}_{name}_mag'] = c.magnitude[keep]
            mount_cols[f'{side}_{name}_coherence'] = c.coherence[keep]
    paths = []
    for name, cols in (
        ('modal_transmissibility.csv', columns),
        ('mount_transmissibility.csv', mount_cols),
    ):
        path = out_dir / name
        data = np.column_stack(list(cols.values()))
        np.savetxt(path, data, delimiter=',', header=','.join(cols), comments='', fmt='%.8g')
        paths.append(path)
    return paths


_STYLE = {'passive': ('0.45', '-'), 'modal': ('C0', '-'), 'per_mount': ('C1', '-')}


def write_table_plots(
    analysis: TableAnalysis,
    table: TableParameters,
    warps: Mapping[str, np.ndarray],
    sample_rate: float,
    bound: Mapping[str, float] | None,
    out_dir: Path,
) -> list[Path]:
    """The 3 x 3 transmissibility, multiple coherence, per-mount curves and the warp."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    paths = []
    first = next(iter(analysis.modal.values()))
    band = (first.frequency >= 0.5) & (first.frequency <= 100.0)
    f = first.frequency[band]
    analytic = table.transmissibility(f)
    fig, axes = plt.subplots(3, 3, figsize=(13, 10), sharex=True)
    for i, out in enumerate(MODE_NAMES):
        for j, inp in enumerate(MODE_NAMES):
            ax = axes[i, j]
            for side, h in analysis.modal.items():
                color, ls = _STYLE.get(side, ('k', '-'))
                ax.loglog(f, np.abs(h.response[band, i, j]), color=color, ls=ls, lw=1, label=side)
            ax.loglog(f, np.abs(analytic[:, i, j]), 'k--', lw=0.8, label='passive, analytic')
            ax.set_title(f'{out} from floor {inp}', fontsize=9)
            ax.grid(True, which='both', alpha=0.3)
            if j == 0:
                ax.set_ylabel('|T|')
            if i == 2:
                ax.set_xlabel('frequency [Hz]')
    axes[0, 0].legend(fontsize=7)
    fig.suptitle('Modal transmissibility of the table (MIMO H1, about the mounts centre)')
    fig.tight_layout()
    paths.append(out_dir / 'modal_transmissibility.png')
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)

    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for i, out in enumerate(MODE_NAMES):
        for side, h in analysis.modal.items():
            color, ls = _STYLE.get(side, ('k', '-'))
            axes[i].semilogx(
                f, h.multiple_coherence[band, i], color=color, ls=ls, lw=1, label=side
            )
        axes[i].set_ylabel(f'{out} coherence')
        axes[i].set_ylim(0, 1.05)
        axes[i].grid(True, which='both', alpha=0.3)
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel('frequency [Hz]')
    fig.suptitle('Multiple coherence of the top modes with the floor modes')
    fig.tight_layout()
    paths.append(out_dir / 'modal_coherence.png')
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)

    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True, sharey=True)
    for k, name in enumerate(MOUNT_NAMES):
        ax = axes.flat[k]
        for side, curves in analysis.mounts.items():
            c = curves[k]
            color, ls = _STYLE.get(side, ('k', '-'))
            m = (c.frequency >= 0.5) & (c.frequency <= 100.0)
            ax.loglog(c.frequency[m], c.magnitude[m], color=color, ls=ls, lw=1, label=side)
        ax.set_title(f'mount {name}: floor to top above it', fontsize=9)
        ax.grid(True, which='both', alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    for ax in axes[1]:
        ax.set_xlabel('frequency [Hz]')
    fig.tight_layout()
    paths.append(out_dir / 'mount_transmissibility.png')
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)

    if warps:
        fig, axes = plt.subplots(len(warps), 1, figsize=(10, 3.2 * len(warps)), squeeze=False)
        for ax, (side, w) in zip(axes[:, 0], warps.items(), strict=True):
            t = np.arange(w.size) / sample_rate
            step = max(1, w.size // 20000)
            ax.plot(t[::step], w[::step], color=_STYLE.get(side, ('k', '-'))[0], lw=0.6)
            if side == 'modal' and bound is not None:
                for sign in (1.0, -1.0):
                    ax.axhline(sign * bound['peak_bound'], color='r', ls='--', lw=0.8)
                ax.text(
                    t[-1],
                    bound['peak_bound'],
                    f'{WARP_PEAK_FACTOR:g} x stationary rms',
                    ha='right',
                    va='bottom',
                    fontsize=8,
                    color='r',
                )
            ax.set_ylabel(f'{side} warp [Pa]')
            ax.grid(True, alpha=0.3)
        axes[-1, 0].set_xlabel('time [s]')
        fig.suptitle('Warp combination of the four chamber pressures (true)')
        fig.tight_layout()
        paths.append(out_dir / 'warp.png')
        fig.savefig(paths[-1], dpi=100)
        plt.close(fig)
    return paths


def run_table(
    values: GraphValues,
    options: RunOptions,
    out_dir: Path,
    structures: Sequence[str] = STRUCTURES,
    long_duration: float = 600.0,
) -> dict[str, Any]:
    """``pneutdc-sim table``: passive and each structure, analysed; writes ``out_dir``.

    Every run records ``max(options.duration, long_duration)`` seconds after
    ``options.settle``; the band figures use the first ``options.duration`` seconds of each,
    the passive-vs-analytic check and the warp all of it. The floor record is made as long as
    the runs (so it does not repeat within them) when ``ground_period`` is shorter.
    """
    for s in structures:
        if s not in STRUCTURES:
            raise ValueError(f'structure must be one of {", ".join(STRUCTURES)}, got {s!r}')
    out_dir.mkdir(parents=True, exist_ok=True)
    record = max(options.duration, long_duration)
    values = {node: dict(v) for node, v in values.items()}
    plant = values['plant_sim']
    plant['ground_period'] = max(plant['ground_period'], math.ceil(options.settle + record))
    table = build_table_parameters(plant)
    fs = float(plant['sample_rate'])
    total = int(round((options.settle + record) * fs))
    runs: dict[str, TableResult] = {}
    for side in ('passive', *structures):
        with _progress(total, f'table {side}', options.progress) as update:
            runs[side] = simulate_table(
                values,
                None if side == 'passive' else side,
                record,
                options.settle,
                keep=record if side == 'passive' else options.duration,
                tdc=side != 'passive',
                progress=update,
            )
    short = {side: _first(r, options.duration) for side, r in runs.items()}
    analysis = analyse_table(table, short, options.resolution)
    bound = warp_bound(values)
    warps = {side: runs[side].warp_true for side in structures}
    warp_summary: dict[str, Any] = {'bound': bound}
    for side in structures:
        figures = warp_figures(warps[side], fs)
        if side == 'modal':
            figures['within_peak_bound'] = bool(figures['peak'] <= bound['peak_bound'])
            figures['rms_over_stationary_rms'] = figures['rms'] / bound['stationary_rms']
        warp_summary[side] = figures
    summary: dict[str, Any] = {
        'scenario': 'table',
        'description': 'four-mount table: passive and '
        + ', '.join(structures)
        + ' on the same floor (docs/table.md)',
        'source': 'offline table simulator (pneutdc_analysis.table_sim)',
        'table': {
            'mass': table.mass,
            'inertia_pitch': table.inertia_pitch,
            'inertia_roll': table.inertia_roll,
            'cog': [table.cog_x, table.cog_y],
            'mount_positions': dict(zip(MOUNT_NAMES, table.positions.tolist(), strict=True)),
            'mount_loads': dict(zip(MOUNT_NAMES, table.mount_loads, strict=True)),
            'static_pressures': dict(zip(MOUNT_NAMES, table.static_pressures, strict=True)),
            'modal_frequencies': table.modal_frequencies,
        },
        'run': {
            'duration': options.duration,
            'long_duration': record,
            'settle': options.settle,
            'floor': runs['passive'].meta['floor'],
            **{
                side: {k: v for k, v in r.meta.items() if k not in ('floor',)}
                for side, r in runs.items()
            },
        },
        **analysis.summary,
        'passive_vs_analytic': passive_vs_analytic(table, runs['passive']),
        'warp': warp_summary,
        'stability': {side: table_poles(values, side).to_dict() for side in structures},
        'environment': {'python': platform.python_version(), 'machine': platform.machine()},
        'parameters': values,
    }
    write_json(out_dir / 'summary.json', summary)
    write_table_csv(analysis, table, out_dir)
    write_table_plots(analysis, table, warps, fs, bound, out_dir)
    if options.save_timeseries:
        for side, r in short.items():
            r.save_npz(str(out_dir / f'{side}_timeseries.npz'))
    return summary


def print_table_summary(summary: Mapping[str, Any]) -> None:
    """Print the band figures per mode, the warp, the poles and the analytic check."""
    modal = summary['modal']
    print()
    print(
        f'{"":10s} {"":10s} {"rms 1.6-10 Hz":>14s} {"rms 1.6-100 Hz":>15s} {"ratios":>14s} '
        f'{"accel 40-400 Hz / passive":>26s}'
    )
    for side, figures in modal.items():
        for mode in MODE_NAMES:
            row = figures[mode]
            ratio, high = '', ''
            if side in summary['improvement']:
                r = summary['improvement'][side][mode]
                ratio = f'{r["rms_1.6-10Hz"]:5.1f}x {r["rms_1.6-100Hz"]:5.1f}x'
                high = f'{r["accel_40-400Hz_over_passive"]:.2f}'
            print(
                f'{side:10s} {mode:10s} {row["rms_1.6-10Hz"]:14.3f} '
                f'{row["rms_1.6-100Hz"]:15.4f} {ratio:>14s} {high:>26s}'
            )
    targets = ', '.join(f'{t:g}x over {k}' for k, t in TARGETS.items())
    for side, modes in summary['targets'].items():
        missed = [
            f'{mode} {key}'
            for mode, per in modes.items()
            for key, t in per.items()
            if not t['met']
        ]
        verdict = 'all met' if not missed else 'missed: ' + ', '.join(missed)
        print(f'targets ({targets}), {side}: {verdict}')
    bound = summary['warp'].get('bound')
    for side, w in summary['warp'].items():
        if side == 'bound':
            continue
        if 'skipped' in w:
            print(f'warp {side}: not measured ({w["skipped"]})')
            continue
        pre = 'measured_' if w.get('measured') else ''
        print(
            f'warp {side}{" (measured pressures)" if w.get("measured") else ""}: rms '
            f'{w["rms"]:.4g} Pa, peak {w["peak"]:.4g} Pa over {w["duration"]:g} s'
            + (
                f' (bound: stationary rms {bound[pre + "stationary_rms"]:.4g} Pa, peak '
                f'{bound[pre + "peak_bound"]:.4g} Pa)'
                if side == 'modal' and bound is not None
                else ''
            )
        )
    for side, poles in summary.get('stability', {}).items():
        print(
            f'poles {side}: stable {poles["stable"]}, spectral radius '
            f'{poles["spectral_radius"]:.6f}, {poles["marginal_poles_at_1"]} marginal at z = 1'
        )
    check = summary['passive_vs_analytic']
    if check.get('max_relative_error') is None:
        print(f'passive vs analytic: {check.get("skipped")}')
    else:
        print(
            f'passive vs analytic 3x3: max row error {check["max_relative_error"]:.2%} where '
            f'multiple coherence > {check["min_multiple_coherence"]:g} '
            f'({check["resolution"]:g} Hz, {check["averages"]} averages, {check["record"]:g} s)'
        )
