"""``pneutdc-identify``: a table's valve, isolator and TDC gain from its own bags.

From rosbag2 bags of the rig (recorded by pneutdc's recorder or ``ros2 bag record``):

* **excitation bags** (``valve_excitation``, target valve: ``valve/command_stamped`` and
  ``chamber/pressure``; ``base/accel`` and ``payload/accel`` too for m / A_p): FRF_VP
  (Eq. 13) and the Eq. (14) fit with confidence intervals, the residual delay from the phase
  slope (Eq. 17), the amplitude dependence across bags (Fig. 7), and m / A_p from the
  pressure-to-payload path (Eq. 2);
* a **passive bag** (``base/accel``, ``payload/accel``, TDC off): the passive
  transmissibility (Eq. 11) and f_n, the damping ratio, k and c (Eqs. 2/3);
* **check bags** (``valve_excitation`` with target pressure_demand through the compensator:
  ``tdc/pressure_demand`` and ``chamber/pressure``): FRF_DP (Eq. 16) and its delay (Eq. 17),
  Figs. 10/12;
* the **stable range of b** for the identified plant and actuator and the recommended b
  (Eqs. 10, 18; :mod:`pneutdc_analysis.stability`), and the stability of the configuration
  as it is (the paper's parameters by default) on this plant.

It writes ``identification.json`` (every figure with its band, coherence and interval), the
parameter overlay ``overlay.yaml`` (node sections ``'/**/actuator_compensator'``,
``'/**/tdc_controller'`` and ``'/**/plant_sim'`` only, see docs/design.md F3) and the plots.
A bag without the needed topics, a record too short for the band, coherence too low to trust
a fit, or a fit that did not converge is one line on stderr naming the bag, exit status 2.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime
import json
import math
from pathlib import Path
import sys
from typing import Any
import warnings

import numpy as np

from pneutdc_analysis import bags
from pneutdc_analysis import identification as idf
from pneutdc_analysis.alignment import align
from pneutdc_analysis.graphvalues import GraphValues, graph_values
from pneutdc_common import topics
from pneutdc_common.cli import ArgumentParser
from pneutdc_common.errors import ConfigurationError, ParameterError, PneutdcError, RecordError
from pneutdc_common.paramspec import ParamSpec, load_parameter_file

__all__ = [
    'IDENTIFY_PARAMETERS',
    'IdentifyOptions',
    'cli',
    'identify_bags',
    'main',
    'overlay_text',
]

#: Mass sources: a number [kg], ``measured`` (m / A_p from the excitation bags times A_p) or
#: ``static`` ((P0 - p_atm) A_p / g).
MASS_SOURCES = ('measured', 'static')


@dataclass(frozen=True)
class IdentifyOptions:
    """How to identify (the command line's options)."""

    valve_band: tuple[float, float] = (0.5, 15.0)
    valve_resolution: float = 0.05
    isolator_band: tuple[float, float] = (0.5, 30.0)
    isolator_resolution: float = 0.1
    path_band: tuple[float, float] = (1.0, 30.0)
    check_band: tuple[float, float] = (2.0, 15.0)
    check_resolution: float = 0.2
    min_coherence: float = 0.8
    mass: str = 'measured'
    piston_area: float | None = None
    gains: int = 60
    margin: float = 1.5
    namespace: str = ''
    plots: bool = True

    def __post_init__(self) -> None:
        for name in ('valve_band', 'isolator_band', 'path_band', 'check_band'):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
                raise ConfigurationError(
                    f'--{name.replace("_", "-")} must be LOW HIGH with 0 < LOW < HIGH, got '
                    f'{lo:g} {hi:g}'
                )
        for name in ('valve_resolution', 'isolator_resolution', 'check_resolution'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigurationError(f'--{name.replace("_", "-")} must be > 0, got {value}')
        if not 0 <= self.min_coherence < 1:
            raise ConfigurationError(
                f'--min-coherence must be in [0, 1), got {self.min_coherence}'
            )
        if self.mass not in MASS_SOURCES:
            try:
                value = float(self.mass)
            except ValueError:
                raise ConfigurationError(
                    f"--mass must be a mass in kg, 'measured' or 'static', got {self.mass!r}"
                ) from None
            if not (math.isfinite(value) and value > 0):
                raise ConfigurationError(f'--mass must be a positive mass in kg, got {value}')
        if self.piston_area is not None and not (
            math.isfinite(self.piston_area) and self.piston_area > 0
        ):
            raise ConfigurationError(f'--piston-area must be > 0 m^2, got {self.piston_area}')
        if self.gains < 10:
            raise ConfigurationError(f'--gains must be at least 10, got {self.gains}')
        if not self.margin >= 1:
            raise ConfigurationError(f'--margin must be at least 1, got {self.margin}')

    def topic(self, name: str) -> str:
        """``name`` in the namespace, absolute."""
        ns = self.namespace.strip('/')
        return f'/{ns}/{name}' if ns else f'/{name}'


# -- reading the bags ---------------------------------------------------------------------


def _read(path: Path, wanted: Mapping[str, str], role: str, optional: Sequence[str] = ()) -> dict:
    if not path.exists():
        raise RecordError(f'{role} bag {path}: no such file or directory')
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', bags.BagRecoveredWarning)
        try:
            return bags.read_series(path, wanted, optional=optional)
        except RecordError as exc:
            text = str(exc)
            prefix = f'bag {path}'
            if text.startswith(prefix):
                text = text[len(prefix) :].lstrip(': ')
            needs = ', '.join(t for t in wanted if t not in optional)
            raise RecordError(f'{role} bag {path} (needs {needs}): {text}') from None


def _period(series: bags.Series) -> float:
    dt = np.diff(series.times_ns())
    dt = dt[dt > 0]
    if dt.size == 0:
        raise RecordError(f'{series.topic} has no increasing sample times')
    return float(np.median(dt)) / 1e9


def _pair(a: bags.Series, b: bags.Series, role: str, path: Path) -> Any:
    try:
        return align(a, b, _period(b))
    except RecordError as exc:
        raise RecordError(f'{role} bag {path}: {exc}') from None


#: Longest gap [s] of lost samples bridged by linear interpolation (longer: a gap).
FILL_GAP = 0.025


@dataclass(frozen=True)
class _Grid:
    """Paired samples on their sample grid: NaN where the bag lost a sample."""

    time: np.ndarray
    base: np.ndarray
    payload: np.ndarray
    missing: int
    gaps: int


def _gridded(paired: Any) -> _Grid:
    """The pairs of an :class:`~pneutdc_analysis.alignment.Aligned` on their sample grid.

    The grid starts at the first pair and steps by the period. A lost message leaves a NaN,
    so that the spectra of the identification never join the two sides of a gap (no
    segment spans one).
    """
    period = float(paired.sample_period)
    t = np.asarray(paired.time, dtype=float)
    if t.size == 0:
        return _Grid(t, paired.base, paired.payload, 0, 0)
    k = np.rint((t - t[0]) / period).astype(np.int64)
    n = int(k[-1]) + 1
    if n == t.size or n > 2 * t.size or np.any(np.diff(k) <= 0):
        return _Grid(t, paired.base, paired.payload, 0, 0)  # complete, or not on a grid
    base, payload = np.full(n, np.nan), np.full(n, np.nan)
    base[k], payload[k] = paired.base, paired.payload
    jumps = np.diff(k)
    gaps = int(np.count_nonzero(jumps > 1))
    # a gap of a few samples is bridged linearly (it would otherwise cut a long segment off
    # a short record); longer gaps stay NaN, and no spectral segment spans them
    short = np.flatnonzero((jumps > 1) & (jumps - 1 <= max(1, round(FILL_GAP / period))))
    for i in short:
        a, b = int(k[i]), int(k[i + 1])
        for arr in (base, payload):
            arr[a + 1 : b] = np.interp(np.arange(a + 1, b), (a, b), (arr[a], arr[b]))
    return _Grid(t[0] + np.arange(n) * period, base, payload, n - t.size, gaps)


def _excited(command: np.ndarray) -> tuple[int, int, float]:
    """[first, last + 1) of the samples whose command differs from the idle value."""
    finite = np.isfinite(command)
    values, counts = np.unique(command[finite], return_counts=True)
    if values.size == 0:
        return 0, 0, math.nan
    idle = float(values[np.argmax(counts)])
    if counts.max() < 2:  # no repeated value: excited throughout
        return 0, command.size, math.nan
    moving = np.flatnonzero((command != idle) & finite)
    if moving.size == 0:
        return 0, 0, idle
    return int(moving[0]), int(moving[-1]) + 1, idle


@dataclass(frozen=True)
class _ExcitationData:
    path: Path
    sample_rate: float
    command: np.ndarray
    pressure: np.ndarray
    base: np.ndarray | None
    payload: np.ndarray | None
    window_s: tuple[float, float]
    idle: float
    missing: int = 0
    gaps: int = 0


def load_excitation(path: Path, opts: IdentifyOptions) -> _ExcitationData:
    """Stamped valve commands and pressure (and accelerations) of the excited stretch."""
    cmd_t = opts.topic(topics.VALVE_COMMAND_STAMPED)
    p_t = opts.topic(topics.CHAMBER_PRESSURE)
    b_t, y_t = opts.topic(topics.BASE_ACCEL), opts.topic(topics.PAYLOAD_ACCEL)
    wanted = {
        cmd_t: f'position[{topics.VALVE_NAMES[0]}]',
        p_t: 'fluid_pressure',
        b_t: 'linear_acceleration.z',
        y_t: 'linear_acceleration.z',
    }
    series = _read(path, wanted, 'excitation', optional=(b_t, y_t))
    paired = _pair(series[cmd_t], series[p_t], 'excitation', path)
    fs = 1.0 / paired.sample_period
    grid = _gridded(paired)
    a, b, idle = _excited(grid.base)
    if b - a < 2:
        raise RecordError(
            f'excitation bag {path}: the valve command never leaves {idle:g} V: no excitation '
            'in this bag (was valve_excitation active?)'
        )
    base = payload = None
    if b_t in series and y_t in series:
        acc = _pair(series[b_t], series[y_t], 'excitation', path)
        # accelerations onto the command/pressure samples, by time (NaN where one is lost)
        times = grid.time[a:b]
        idx = np.clip(np.searchsorted(acc.time, times), 0, acc.time.size - 1)
        before = np.clip(idx - 1, 0, acc.time.size - 1)
        idx = np.where(np.abs(acc.time[before] - times) < np.abs(acc.time[idx] - times),
                       before, idx)  # fmt: skip
        ok = np.abs(acc.time[idx] - times) < 0.25 * paired.sample_period
        if ok.mean() >= 0.5:
            base = np.where(ok, acc.base[idx], np.nan)
            payload = np.where(ok, acc.payload[idx], np.nan)
    t0 = float(grid.time[0])
    window = grid.base[a:b]
    return _ExcitationData(
        path,
        fs,
        window.copy(),
        grid.payload[a:b].copy(),
        base,
        payload,
        (float(grid.time[a] - t0), float(grid.time[b - 1] - t0)),
        idle,
        int(np.count_nonzero(~np.isfinite(window))),
        grid.gaps,
    )


@dataclass(frozen=True)
class _CheckData:
    path: Path
    sample_rate: float
    desired: np.ndarray
    pressure: np.ndarray
    window_s: tuple[float, float]


def load_check(path: Path, opts: IdentifyOptions) -> _CheckData:
    """Desired and measured pressure of the excited stretch of a compensator check bag."""
    d_t = opts.topic(topics.PRESSURE_DEMAND)
    p_t = opts.topic(topics.CHAMBER_PRESSURE)
    series = _read(path, {d_t: 'position[desired_pressure]', p_t: 'fluid_pressure'}, 'check')
    paired = _pair(series[d_t], series[p_t], 'check', path)
    grid = _gridded(paired)
    a, b, _ = _excited(grid.base)
    if b - a < 2:
        raise RecordError(
            f'check bag {path}: the desired pressure never leaves its idle value: no excitation '
            'in this bag (valve_excitation with target pressure_demand?)'
        )
    t0 = float(grid.time[0])
    return _CheckData(
        path,
        1.0 / paired.sample_period,
        grid.base[a:b].copy(),
        grid.payload[a:b].copy(),
        (float(grid.time[a] - t0), float(grid.time[b - 1] - t0)),
    )


@dataclass(frozen=True)
class _PassiveData:
    path: Path
    sample_rate: float
    base: np.ndarray
    payload: np.ndarray
    static_pressure: float | None
    tdc_on_fraction: float | None


def load_passive(path: Path, opts: IdentifyOptions, skip: float = 2.0) -> _PassiveData:
    """Base and payload acceleration of a passive bag (the first ``skip`` s left out)."""
    b_t, y_t = opts.topic(topics.BASE_ACCEL), opts.topic(topics.PAYLOAD_ACCEL)
    p_t, act_t = opts.topic(topics.CHAMBER_PRESSURE), opts.topic(topics.TDC_ACTIVE)
    wanted = {
        b_t: 'linear_acceleration.z',
        y_t: 'linear_acceleration.z',
        p_t: 'fluid_pressure',
        act_t: 'bool',
    }
    series = _read(path, wanted, 'passive', optional=(p_t, act_t))
    paired = _pair(series[b_t], series[y_t], 'passive', path)
    fs = 1.0 / paired.sample_period
    grid = _gridded(paired)
    keep = grid.time >= grid.time[0] + skip
    p0 = float(np.mean(series[p_t].values)) if p_t in series else None
    on = float(np.mean(series[act_t].values)) if act_t in series else None
    return _PassiveData(path, fs, grid.base[keep], grid.payload[keep], p0, on)


# -- the identification -------------------------------------------------------------------


def _sig(x: float, digits: int = 5) -> float:
    return float(f'{x:.{digits}g}')


def _config_values(config: Path | None, params: Sequence[Path]) -> GraphValues:
    values = graph_values(config)
    for extra in params:
        for node, entries in load_parameter_file(extra).items():
            if node == '**':
                raise ConfigurationError(
                    f"{extra}: a '/**' section; give the node sections only (docs/design.md F3)"
                )
            if node not in values:
                raise ConfigurationError(f'{extra}: unknown node {node!r}')
            values[node].update(entries)
    return values


def identify_bags(
    out_dir: Path,
    *,
    excitation: Sequence[Path] = (),
    passive: Path | None = None,
    check: Sequence[Path] = (),
    options: IdentifyOptions | None = None,
    config: Path | None = None,
    params: Sequence[Path] = (),
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Identify from bags; write identification.json, overlay.yaml and plots; return the report.

    Parameters
    ----------
    out_dir : Path
        Output directory.
    excitation : sequence of Path
        Excitation bags (one per amplitude).
    passive : Path, optional
        A passive bag.
    check : sequence of Path
        Compensator check bags.
    options : IdentifyOptions
        Bands, resolutions, mass source...
    config : Path, optional
        The graph's parameter file (default config/pneutdc.yaml): the current controller.
    params : sequence of Path
        Overlays given after it (the lab's own parameters), node sections only.
    extra : mapping, optional
        Sections written first into identification.json.

    Raises
    ------
    RecordError, ConfigurationError, ParameterError
        One line naming the bag and the problem.
    """
    opts = options or IdentifyOptions()
    if not excitation and passive is None and not check:
        raise ConfigurationError('give an excitation bag, a passive bag or a check bag')
    current = _config_values(config, params)
    plant_cfg = current['plant_sim']
    area = float(opts.piston_area or plant_cfg['piston_area'])
    report: dict[str, Any] = {
        **(extra or {}),
        'bags': {
            'excitation': [str(p) for p in excitation],
            'passive': str(passive) if passive else None,
            'check': [str(p) for p in check],
        },
        'options': {
            'valve_band_hz': list(opts.valve_band),
            'valve_resolution_hz': opts.valve_resolution,
            'isolator_band_hz': list(opts.isolator_band),
            'isolator_resolution_hz': opts.isolator_resolution,
            'pressure_path_band_hz': list(opts.path_band),
            'check_band_hz': list(opts.check_band),
            'min_coherence': opts.min_coherence,
            'mass': opts.mass,
            'piston_area_m2': area,
        },
        'warnings': [],
    }
    warns: list[str] = report['warnings']
    # valve, one fit per excitation bag
    fits: list[idf.ValveFit] = []
    paths: list[Mapping[str, Any]] = []
    loaded: list[_ExcitationData] = []
    for path in excitation:
        data = load_excitation(Path(path), opts)
        loaded.append(data)
        role = f'excitation bag {path}'
        fit = idf.identify_valve(
            data.command,
            data.pressure,
            data.sample_rate,
            resolution=opts.valve_resolution,
            band=opts.valve_band,
            min_coherence=opts.min_coherence,
            what=f'{role}: FRF_VP',
        )
        fits.append(fit)
        if data.gaps:
            warns.append(
                f'{role}: samples missing in {data.gaps} gaps (messages the bag lost: a '
                f'recorder behind on a loaded machine?); gaps up to {FILL_GAP * 1e3:g} ms '
                f'bridged linearly, {data.missing} samples left out (no spectral segment spans '
                'them)'
            )
        entry: dict[str, Any] = {
            'bag': str(path),
            'missing_samples': data.missing,
            'window_s': list(data.window_s),
            'idle_command_v': _none(data.idle),
            'duration_s': data.command.size / data.sample_rate,
            **fit.to_dict(),
        }
        if data.base is not None and data.payload is not None:
            try:
                mpa = idf.identify_mass_per_area(
                    data.base,
                    data.pressure,
                    data.payload,
                    data.sample_rate,
                    band=opts.path_band,
                    what=f'{role}: pressure to payload',
                )
                entry['pressure_path'] = mpa.to_dict()
                paths.append({'fit': mpa})
            except RecordError as exc:
                warns.append(f'{exc}; m/A_p not measured from this bag')
        else:
            warns.append(f'{role}: no base/payload accelerations: m/A_p not measured from it')
        report.setdefault('valve', {}).setdefault('records', []).append(entry)
    pooled: dict[str, idf.Estimate] = {}
    if fits:
        pooled = idf.pool(fits)
        report['valve']['pooled'] = {k: e.to_dict() for k, e in pooled.items()}
        report['valve']['paper'] = {'gain': 2.718e4, 'pole': 0.1045, 'residual_delay': 0.013}
        if len(fits) >= 2:
            try:
                dep = idf.amplitude_dependence(fits)
                report['valve']['amplitude_dependence'] = dep.to_dict()
                if dep.significant:
                    warns.append(
                        f'the valve gain K depends on the amplitude: it changes by '
                        f'{dep.gain_spread:.0%} over {min(dep.pressure_rms):.3g}-'
                        f'{max(dep.pressure_rms):.3g} Pa rms (K ~ p_rms^{dep.exponent:.3f}, '
                        'Fig. 7); the overlay uses the pooled K'
                    )
            except RecordError as exc:
                warns.append(str(exc))
    mass_per_area: idf.Estimate | None = None
    if paths:
        ests = [p['fit'].mass_per_area for p in paths]
        w = [1.0 / e.std**2 if math.isfinite(e.std) and e.std > 0 else 1.0 for e in ests]
        value = float(np.average([e.value for e in ests], weights=w))
        mass_per_area = ests[0] if len(ests) == 1 else idf.Estimate(
            value, math.nan, min(e.low for e in ests), max(e.high for e in ests), 'kg/m^2'
        )  # fmt: skip
        report['mass_per_area'] = mass_per_area.to_dict()
    # payload mass
    p0_measured = None
    mass: float | None = None
    mass_source = ''
    passive_data = load_passive(Path(passive), opts) if passive is not None else None
    if passive_data is not None:
        p0_measured = passive_data.static_pressure
        if passive_data.tdc_on_fraction:
            warns.append(
                f'passive bag {passive}: TDC was on for {passive_data.tdc_on_fraction:.0%} of '
                'the record: the isolator fit is not of the passive table'
            )
    if opts.mass == 'measured':
        if mass_per_area is not None:
            mass = mass_per_area.value * area
            mass_source = f'measured: m/A_p from the excitation bags times A_p = {area:g} m^2'
        else:
            warns.append(
                'm/A_p was not measured (no excitation bag with base/payload accelerations): '
                'give --mass KG or --mass static for k, c and the TDC gain'
            )
    elif opts.mass == 'static':
        p0 = p0_measured if p0_measured is not None else float(plant_cfg['static_pressure'])
        mass = idf.mass_from_static_pressure(p0, area)
        where = 'the passive bag' if p0_measured is not None else 'the configuration'
        mass_source = f'static: (P0 - p_atm) A_p / g with P0 = {p0:.6g} Pa from {where}'
    else:
        mass, mass_source = float(opts.mass), 'given (--mass)'
    # isolator
    isolator: idf.IsolatorFit | None = None
    if passive_data is not None:
        isolator = idf.identify_isolator(
            passive_data.base,
            passive_data.payload,
            passive_data.sample_rate,
            resolution=opts.isolator_resolution,
            band=opts.isolator_band,
            min_coherence=opts.min_coherence,
            what=f'passive bag {passive}: transmissibility',
        )
        if mass is not None:
            isolator = idf.with_mass(isolator, mass, mass_source)
        report['isolator'] = isolator.to_dict()
        report['isolator']['static_pressure_pa'] = p0_measured
        report['isolator']['paper'] = {'natural_frequency': 2.51, 'damping_ratio': 0.105}
    elif mass is not None:
        report['isolator'] = {'mass_kg': mass, 'mass_source': mass_source}
    # compensator checks
    checks: list[idf.CompensationCheck] = []
    for path in check:
        cdata = load_check(Path(path), opts)
        chk = idf.check_compensation(
            cdata.desired,
            cdata.pressure,
            cdata.sample_rate,
            resolution=opts.check_resolution,
            delay_band=opts.check_band,
            min_coherence=opts.min_coherence,
            what=f'check bag {path}: FRF_DP',
        )
        checks.append(chk)
        report.setdefault('compensator_check', []).append(
            {'bag': str(path), 'window_s': list(cdata.window_s), **chk.to_dict()}
        )
    # the identified plant and the overlay
    overlay = _overlay(current, pooled, isolator, paths, mass, area, warns)
    report['overlay'] = overlay
    recommendation = None
    if overlay.get('plant_sim', {}).get('payload_mass') and pooled:
        identified = {n: dict(v) for n, v in current.items()}
        for node, entries in overlay.items():
            identified[node].update({k: v for k, v in entries.items() if v is not None})
        as_is = {n: dict(v) for n, v in current.items()}
        as_is['plant_sim'].update(overlay['plant_sim'])
        gains, radius, bound = idf.stable_gain_range(identified, opts.gains)
        recommendation = idf.recommend_gain(gains, radius, bound, current, opts.margin)
        overlay['tdc_controller']['gain'] = _sig(recommendation.gain, 4)
        identified['tdc_controller']['gain'] = overlay['tdc_controller']['gain']
        report['stability'] = recommendation.to_dict()
        radius_now = idf.loop_radius(as_is)
        recommendation.current['spectral_radius'] = radius_now
        comp_now = current['actuator_compensator']
        report['stability']['current_configuration'] = {
            'gain': current['tdc_controller']['gain'],
            'model_gain': comp_now['model_gain'],
            'model_pole': comp_now['model_pole'],
            'spectral_radius': radius_now,
            'stable': radius_now < 1.0,
            'what': "the configuration given (config/pneutdc.yaml and --params: the paper's "
            'parameters by default) on the identified plant',
        }
        report['stability']['overlay'] = {
            'spectral_radius': idf.loop_radius(identified),
            'gain': overlay['tdc_controller']['gain'],
        }
        if radius_now >= 1.0:
            warns.append(
                f'the configuration as it is (b = {current["tdc_controller"]["gain"]:g}, valve '
                f'model K = {comp_now["model_gain"]:g}, a = {comp_now["model_pole"]:g}) is '
                f'UNSTABLE on this plant (spectral radius {radius_now:.5f}): use the overlay'
            )
    elif pooled:
        warns.append('no payload mass: the stable range of b is not computed')
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = ['identification.json']
    if overlay:
        (out / 'overlay.yaml').write_text(overlay_text(overlay, report))
        files.append('overlay.yaml')
    if opts.plots:
        from pneutdc_analysis import identify_plots as ip

        files += ip.write_plots(
            out,
            fits=fits,
            fit_labels=[Path(p).name for p in excitation],
            checks=checks,
            check_labels=[Path(p).name for p in check],
            isolator=isolator,
            paths=[p['fit'] for p in paths],
            recommendation=recommendation,
        )
    report['files'] = files
    (out / 'identification.json').write_text(json.dumps(_jsonable(report), indent=1))
    return report


def _none(x: float) -> float | None:
    return None if not math.isfinite(x) else float(x)


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, float | np.floating):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def _overlay(
    current: GraphValues,
    pooled: Mapping[str, idf.Estimate],
    isolator: idf.IsolatorFit | None,
    paths: Sequence[Mapping[str, Any]],
    mass: float | None,
    area: float,
    warns: list[str],
) -> dict[str, dict[str, Any]]:
    """{node: {parameter: value}} for the compensator, the TDC and plant_sim."""
    from pneutdc_plant.config import build_isolator, transport_for_residual

    out: dict[str, dict[str, Any]] = {}
    plant_cfg = current['plant_sim']
    if pooled:
        comp = current['actuator_compensator']
        k_id = pooled['gain'].value
        scale = float(comp['model_gain']) / k_id
        out['actuator_compensator'] = {
            'model_gain': _sig(k_id),
            'model_pole': _sig(pooled['pole'].value),
            # Table 2's gains were set for the configured valve model: keep the PD loop gain
            # K S Kp of the pressure loop the same on the identified valve
            'proportional_gain': _sig(float(comp['proportional_gain']) * scale),
            'derivative_gain': _sig(float(comp['derivative_gain']) * scale),
        }
        out['plant_sim'] = {
            'valve_gain': _sig(k_id),
            'valve_pole': _sig(pooled['pole'].value),
            'transport_delay': _sig(
                transport_for_residual(plant_cfg, pooled['residual_delay'].value), 4
            ),
        }
    if mass is not None:
        fn = zeta = None
        if isolator is not None:
            fn, zeta = isolator.natural_frequency.value, isolator.damping_ratio.value
        elif paths:
            fn = float(np.mean([p['fit'].natural_frequency for p in paths]))
            zeta = float(np.mean([p['fit'].damping_ratio for p in paths]))
            warns.append(
                'no passive bag: f_n and the damping ratio are those of the pressure-to-payload '
                'path of the excitation bags'
            )
        out.setdefault('tdc_controller', {}).update(
            {'payload_mass': _sig(mass), 'piston_area': _sig(area)}
        )
        plant = out.setdefault('plant_sim', {})
        plant['payload_mass'] = _sig(mass)
        if fn is not None and zeta is not None:
            w = 2.0 * math.pi * fn
            k = mass * w * w
            k_s = build_isolator({**plant_cfg, 'piston_area': area}).chamber_stiffness
            k_d = k - k_s
            if k_d < 0:
                warns.append(
                    f'the identified stiffness k = {k:.0f} N/m is below the chamber stiffness '
                    f'{k_s:.0f} N/m of the configured V and P0: plant_sim gets k_d = 0'
                )
                k_d = 0.0
            plant['diaphragm_stiffness'] = _sig(k_d)
            plant['diaphragm_damping'] = _sig(2.0 * zeta * w * mass)
            if area != float(plant_cfg['piston_area']):
                plant['piston_area'] = _sig(area)
    if 'tdc_controller' in out:
        out['tdc_controller'].setdefault('gain', None)
    return out


def overlay_text(overlay: Mapping[str, Mapping[str, Any]], report: Mapping[str, Any]) -> str:
    """The parameter overlay as YAML: node sections only (``'/**/<node>'``), no ``'/**'``.

    rclpy ranks the sections of all parameter files by where each first appears, and every
    ``-p`` goes into ``'/**'`` (docs/design.md F3): a ``'/**'`` section here would make
    every later ``-p`` lose against these node sections.
    """
    import yaml

    lines = [
        '# Parameter overlay written by pneutdc-identify from the bags of this rig:',
        f'#   {json.dumps(report.get("bags", {}))}',
        '# Give it after config/pneutdc.yaml: pneutdc-launch --params overlay.yaml, or',
        '#   ros2 run ... --ros-args --params-file config/pneutdc.yaml --params-file overlay.yaml',
        "# Node sections only (no '/**' section: docs/design.md F3). identification.json holds",
        '# every value with its band, coherence and 95 % interval.',
        '# actuator_compensator: the valve model of Eq. (14), Table 2 gains scaled to it;',
        '# tdc_controller: b (recommended from the stable range, Eq. 10/18), m and A_p;',
        '# plant_sim: this rig as identified, for plant_sim to simulate it.',
    ]
    data = {
        f'/**/{node}': {'ros__parameters': {k: v for k, v in entries.items() if v is not None}}
        for node, entries in overlay.items()
    }
    return '\n'.join(lines) + '\n' + yaml.safe_dump(data, sort_keys=False)


# -- command line and node ----------------------------------------------------------------


def _parser() -> argparse.ArgumentParser:
    p = ArgumentParser(
        prog='pneutdc-identify',
        description='Identify the valve, the isolator and the TDC gain of a table from its '
        'bags (Eq. 13-18, Figs. 7-12), and write a parameter overlay.',
    )
    p.add_argument(
        '--excitation',
        action='append',
        type=Path,
        default=[],
        metavar='BAG',
        help='valve_excitation bag (target valve); repeat for several amplitudes',
    )
    p.add_argument('--passive', type=Path, metavar='BAG', help='bag with TDC off')
    p.add_argument(
        '--check',
        action='append',
        type=Path,
        default=[],
        metavar='BAG',
        help='compensator check bag (valve_excitation target pressure_demand); repeatable',
    )
    p.add_argument('--out', type=Path, help='output directory (default runs/identify-<time>)')
    p.add_argument(
        '--mass',
        default='measured',
        help="payload mass: KG, 'measured' (m/A_p from the excitation bags, default) or "
        "'static' ((P0 - p_atm) A_p / g)",
    )
    p.add_argument('--piston-area', type=float, help='A_p [m^2] (default: the configuration)')
    p.add_argument('--valve-band', type=float, nargs=2, default=(0.5, 15.0), metavar=('LO', 'HI'))
    p.add_argument('--valve-resolution', type=float, default=0.05, help='[Hz] (0.05)')
    p.add_argument(
        '--isolator-band', type=float, nargs=2, default=(0.5, 30.0), metavar=('LO', 'HI')
    )
    p.add_argument('--isolator-resolution', type=float, default=0.1, help='[Hz] (0.1)')
    p.add_argument('--check-band', type=float, nargs=2, default=(2.0, 15.0), metavar=('LO', 'HI'))
    p.add_argument('--min-coherence', type=float, default=0.8, help='median over a band (0.8)')
    p.add_argument('--gains', type=int, default=60, help='b values on the stability grid (60)')
    p.add_argument('--margin', type=float, default=1.5, help='gain margin wanted for b (1.5)')
    p.add_argument('--namespace', default='', help='namespace of the topics in the bags')
    p.add_argument('--config', type=Path, help='parameter YAML (default config/pneutdc.yaml)')
    p.add_argument(
        '--params',
        action='append',
        type=Path,
        default=[],
        help='your own overlay given after the config (the controller as it runs now)',
    )
    p.add_argument('--no-plots', action='store_true')
    return p


def options_from(args: argparse.Namespace) -> IdentifyOptions:
    """IdentifyOptions from the command line."""
    return IdentifyOptions(
        valve_band=tuple(args.valve_band),
        valve_resolution=args.valve_resolution,
        isolator_band=tuple(args.isolator_band),
        isolator_resolution=args.isolator_resolution,
        check_band=tuple(args.check_band),
        min_coherence=args.min_coherence,
        mass=str(args.mass),
        piston_area=args.piston_area,
        gains=args.gains,
        margin=args.margin,
        namespace=args.namespace,
        plots=not args.no_plots,
    )


def summary_lines(report: Mapping[str, Any]) -> list[str]:
    """The identified values, one line each, for the terminal."""

    def est(e: Mapping[str, Any], scale: float = 1.0, fmt: str = '.4g') -> str:
        v = e['value'] * scale
        lo, hi = e['ci95']
        ci = f' [{lo * scale:{fmt}}, {hi * scale:{fmt}}]' if lo is not None else ''
        return f'{v:{fmt}}{ci}'

    lines = []
    valve = report.get('valve', {}).get('pooled')
    if valve:
        lines.append(f'valve K            {est(valve["gain"])} Pa/(V s)   (paper 2.718e4)')
        lines.append(f'valve a            {est(valve["pole"])} rad/s      (paper 0.1045)')
        lines.append(f'residual delay     {est(valve["residual_delay"], 1e3)} ms  (paper 13)')
    iso = report.get('isolator', {})
    if 'natural_frequency' in iso:
        lines.append(f'f_n                {est(iso["natural_frequency"])} Hz     (paper 2.51)')
        lines.append(f'damping ratio      {est(iso["damping_ratio"])}        (paper 0.105)')
    if iso.get('mass_kg'):
        lines.append(f'payload mass       {iso["mass_kg"]:.4g} kg ({iso.get("mass_source")})')
    stab = report.get('stability')
    if stab:
        ranges = ', '.join(f'{lo:.0f}-{hi:.0f}' for lo, hi in stab['stable_ranges'])
        lines.append(f'stable b           {ranges} Pa s^2/m')
        lines.append(
            f'recommended b      {stab["recommended_gain"]:.0f} (margins '
            f'x{stab["gain_margin_up"]:.2f} up, x{stab["gain_margin_down"]:.1f} down; '
            f'{stab["rule"]})'
        )
        cur = stab['current_configuration']
        lines.append(
            f'as configured      b = {cur["gain"]:g}: spectral radius {cur["spectral_radius"]:.5f}'
            f' ({"stable" if cur["stable"] else "UNSTABLE"})'
        )
    for c in report.get('compensator_check', []):
        lines.append(
            f'FRF_DP delay       {est(c["delay_from_phase_slope"], 1e3)} ms at '
            f'{c["desired_rms_pa"]:.3g} Pa rms (Eq. 17)'
        )
    return lines


def _one_line_warnings(prog: str) -> None:
    def show(message: Any, category: Any, *args: Any, **kwargs: Any) -> None:
        print(f'{prog}: warning: {" ".join(str(message).split())}', file=sys.stderr, flush=True)

    warnings.showwarning = show


def cli(argv: Sequence[str] | None = None) -> int:
    """``pneutdc-identify``; 0 on success, 2 with one line on stderr for any error."""
    prog = 'pneutdc-identify'
    args = _parser().parse_args(argv)
    with warnings.catch_warnings():
        _one_line_warnings(prog)
        try:
            out = args.out or Path('runs') / f'identify-{datetime.now():%Y%m%d-%H%M%S}'
            report = identify_bags(
                out,
                excitation=args.excitation,
                passive=args.passive,
                check=args.check,
                options=options_from(args),
                config=args.config,
                params=args.params,
            )
        except (PneutdcError, ValueError, OSError) as exc:
            print(f'{prog}: error: {" ".join(str(exc).split())}', file=sys.stderr)
            return 2
    for line in report['warnings']:
        print(f'{prog}: warning: {" ".join(line.split())}', file=sys.stderr)
    print('\n'.join(summary_lines(report)))
    print(f'wrote {out}: {", ".join(report["files"])}')
    return 0


S = ParamSpec
#: Parameters of the ``identify`` node (the command line has the same options).
IDENTIFY_PARAMETERS: tuple[ParamSpec, ...] = (
    S('excitation_bags', '', 'comma-separated excitation bags', read_only=True),
    S('passive_bag', '', 'bag with TDC off', read_only=True),
    S('check_bags', '', 'comma-separated compensator check bags', read_only=True),
    S('out_dir', '', "output directory ('' = runs/identify-<time>)", read_only=True),
    S('mass', 'measured', "payload mass [kg] as text, 'measured' or 'static'", read_only=True),
    S('min_coherence', 0.8, 'smallest median coherence over a band', '', 0.0, 0.999),
    S('namespace', '', 'namespace of the topics in the bags', read_only=True),
)


def main(args: list[str] | None = None) -> int:
    """Console script ``identify``: the identification as a ROS 2 node (once, then exits)."""
    from pneutdc_common.ros.diagnostics import Diagnostics
    from pneutdc_common.ros.parameters import declare
    from pneutdc_common.ros.spin import NodeShell, run

    def split(text: str) -> list[Path]:
        return [Path(t.strip()) for t in text.split(',') if t.strip()]

    class IdentifyNode(NodeShell):
        def __init__(self) -> None:
            super().__init__('identify')
            v = declare(self, IDENTIFY_PARAMETERS)
            out = Path(v['out_dir'] or f'runs/identify-{datetime.now():%Y%m%d-%H%M%S}')
            try:
                report = identify_bags(
                    out,
                    excitation=split(v['excitation_bags']),
                    passive=Path(v['passive_bag']) if v['passive_bag'] else None,
                    check=split(v['check_bags']),
                    options=IdentifyOptions(
                        mass=v['mass'], min_coherence=v['min_coherence'], namespace=v['namespace']
                    ),
                )
            except PneutdcError as exc:
                raise ParameterError(f'identify: {exc}') from None
            for line in report['warnings']:
                self.get_logger().warning(line)
            for line in summary_lines(report):
                self.get_logger().info(line)
            level = Diagnostics.WARN if report['warnings'] else Diagnostics.OK
            Diagnostics(self).publish([(level, 'identify', str(out), {})])
            self.done = True

    return run([IdentifyNode], args)


if __name__ == '__main__':  # pragma: no cover
    sys.exit(cli())
