"""``pneutdc-commission``: commission a table from its own bags, step by step.

The guided sequence on one rig (the simulated off-paper rig by default, every node its own
process, lockstep):

1. ``passive``: the graph with TDC off, recorded (the "before");
2. ``excite``: ``valve_excitation`` drives the valve with random voltage at each amplitude
   (31.3 mV and 62.6 mV rms by default), one bag each;
3. ``identify``: ``pneutdc-identify`` on those bags: valve (Eq. 14, 17), amplitude
   dependence (Fig. 7), isolator (Eqs. 2/3), m / A_p, the stable range of b (Eqs. 10, 18);
   it writes the parameter overlay;
4. ``check``: the compensator with the overlay, driven by a random desired pressure
   (FRF_DP, Eq. 16, Figs. 10/12);
5. ``active``: the graph with TDC on and the overlay (the "after");
6. ``defaults`` (simulated rig only): the same with the shipped parameters (the paper's),
   to show what commissioning changed;
7. ``compare``: transmissibility before and after (and with the defaults), the band
   figures against the paper's (rms 1.6-10 Hz 6x, 1.6-100 Hz 5x below passive).

Everything goes into one directory (``runs/commission-<time>/``): the bags, the logs, the
identification and its plots, ``overlay.yaml``, the transmissibility plots and
``report.json``. Each step can be run alone on that directory (``pneutdc-commission STEP
--out DIR``); a step that needs an earlier one says which. Ctrl-C stops the graph in order
(the valve to bias first, the recorder last, so every bag is closed and readable) and exits
with status 130.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from datetime import datetime
import json
import math
import os
from pathlib import Path
import shutil
import sys
import time
from typing import Any

from pneutdc_analysis.graphvalues import default_config_path, graph_values
from pneutdc_bringup.launcher import LaunchSpec, experiment_overrides, launch
from pneutdc_bringup.progress import PlantClock
from pneutdc_common import topics
from pneutdc_common.cli import ArgumentParser
from pneutdc_common.errors import ConfigurationError, PneutdcError, RecordError
from pneutdc_common.ros.domain import resolve_domain_id

__all__ = ['STEPS', 'Commissioning', 'Plan', 'main']

#: The steps, in order.
STEPS = ('passive', 'excite', 'identify', 'check', 'active', 'defaults', 'compare')

#: Topics of an excitation or check record.
_EXCITATION_TOPICS = (
    topics.BASE_ACCEL,
    topics.PAYLOAD_ACCEL,
    topics.CHAMBER_PRESSURE,
    topics.VALVE_COMMAND,
    topics.VALVE_COMMAND_STAMPED,
    topics.DIAGNOSTICS,
)
_CHECK_TOPICS = _EXCITATION_TOPICS + (topics.PRESSURE_DEMAND, topics.VALVE_STATE)

#: Wall-clock input timeout [s] of the loop nodes on the simulated (lockstep) rig. The
#: samples there come when the plant has the previous command, so a pause of the wall clock
#: is the machine's load (other processes on a small machine), not a silent sensor; the
#: shipped 0.5 s would trip the valve to bias in the middle of a record. A real rig
#: (``--rig``) keeps the configured timeouts.
LOCKSTEP_INPUT_TIMEOUT = 10.0
_WATCHED = ('state_estimator', 'tdc_controller', 'actuator_compensator')

#: What the paper's system achieves (Fig. 14): rms of |T| below passive.
TARGET_RATIOS = {'rms_1.6-10Hz': 6.0, 'rms_1.6-100Hz': 5.0}


@dataclass(frozen=True)
class Plan:
    """What each step records, in simulated (or rig) seconds.

    ``quick`` is the short plan the tests use.
    """

    passive: float = 45.0
    excitation: float = 120.0
    amplitudes: tuple[float, ...] = (0.0313, 0.0626)
    check: float = 40.0
    check_amplitude: float = 8.0
    active: float = 45.0
    skip: float = 5.0
    lead_in: float = 2.0
    tail: float = 1.0
    resolution: float = 0.2
    valve_resolution: float = 0.05
    isolator_resolution: float = 0.1
    check_resolution: float = 0.2
    seed: int = 1

    @classmethod
    def quick(cls) -> Plan:
        """A plan of about two minutes of simulated time (tests, a first look)."""
        return cls(
            passive=16.0,
            excitation=30.0,
            check=12.0,
            active=16.0,
            skip=2.0,
            lead_in=1.0,
            resolution=0.5,
            valve_resolution=0.1,
            isolator_resolution=0.25,
            check_resolution=0.5,
        )

    def __post_init__(self) -> None:
        for name in ('passive', 'excitation', 'check', 'active'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigurationError(f'--{name} must be > 0 s, got {value}')
        if not self.amplitudes or any(not 0 < a < 2.5 for a in self.amplitudes):
            raise ConfigurationError(
                f'--amplitudes must be valve voltages in (0, 2.5) V rms, got {self.amplitudes}'
            )
        if self.skip >= min(self.passive, self.active) - 1.0 / self.resolution:
            raise ConfigurationError(
                f'--passive and --active ({self.passive:g}, {self.active:g} s) must be longer '
                f'than --skip ({self.skip:g} s) plus one {1 / self.resolution:g} s segment'
            )

    @property
    def excitation_total(self) -> float:
        """Seconds of valve excitation in all."""
        return self.excitation * len(self.amplitudes)


@dataclass
class StepResult:
    """What one step did."""

    name: str
    status: str
    wall_time_s: float
    bags: list[str] = field(default_factory=list)
    detail: dict[str, Any] = field(default_factory=dict)


class _Progress:
    """A progress bar on the plant's simulated time (:class:`PlantClock`)."""

    def __init__(self, domain_id: int, total: float, label: str) -> None:
        from tqdm import tqdm

        self.total = total
        self.bar = tqdm(
            total=total,
            desc=label,
            unit='s',
            leave=True,
            bar_format='{l_bar}{bar}| {n:.0f}/{total:.0f} s [{elapsed}<{remaining}]',
        )
        self.clock = PlantClock(domain_id, 'pneutdc_commission_progress', self._update)

    def _update(self, sim_time: float) -> None:
        self.bar.n = min(self.total, sim_time)
        self.bar.refresh()

    def close(self, finished: bool) -> None:
        self.clock.close()
        if finished:
            self.bar.n = self.total
        self.bar.refresh()
        self.bar.close()


class Commissioning:
    """The commissioning of one rig into one directory.

    Parameters
    ----------
    out : Path
        The run directory (created).
    plan : Plan
        Durations and amplitudes.
    rig_truth : mapping, optional
        ``plant_sim`` parameters of the simulated rig (its hidden truth); None for a real rig
        through ``sensor_bridge`` (``--rig``).
    domain_id : int
        ROS_DOMAIN_ID of the graphs.
    progress : bool
        Progress bars on stderr.
    config : Path, optional
        The graph's parameter file (default config/pneutdc.yaml).
    say : callable
        Where progress lines go.
    """

    def __init__(
        self,
        out: Path,
        plan: Plan,
        rig_truth: Mapping[str, Any] | None,
        domain_id: int,
        *,
        progress: bool = False,
        config: Path | None = None,
        say: Callable[[str], None] = print,
    ) -> None:
        self.out = Path(out)
        self.plan = plan
        self.truth = dict(rig_truth) if rig_truth is not None else None
        self.domain_id = domain_id
        self.progress = progress
        self.config = config or default_config_path()
        self.say = say
        self.out.mkdir(parents=True, exist_ok=True)
        self.state_file = self.out / 'commission.json'
        self.state: dict[str, Any] = {}
        if self.state_file.exists():
            self.state = json.loads(self.state_file.read_text())
        self.state.setdefault('steps', {})
        self.state['plan'] = asdict(plan)
        self.state['rig'] = 'simulated' if self.truth is not None else 'sensor_bridge'
        if self.truth is not None:
            self.state['rig_truth'] = self.truth
        self._save()

    # -- bookkeeping ----------------------------------------------------------------------
    def _save(self) -> None:
        self.state_file.write_text(json.dumps(self.state, indent=1, default=str))

    def bag(self, name: str) -> Path:
        """Where the bag of ``name`` goes."""
        return self.out / 'bags' / name

    def _need(self, path: Path, step: str) -> Path:
        if not path.exists():
            raise ConfigurationError(
                f'{path} is missing: run `pneutdc-commission {step} --out {self.out}` first'
            )
        return path

    def _fresh(self, path: Path) -> None:
        if path.exists():
            shutil.rmtree(path)
        path.parent.mkdir(parents=True, exist_ok=True)

    @property
    def overlay(self) -> Path:
        """The parameter overlay the identification wrote."""
        return self.out / 'overlay.yaml'

    # -- graphs ---------------------------------------------------------------------------
    def _plant(self, duration: float, stats: Path, wait_for: Sequence[str]) -> dict[str, Any]:
        if self.truth is None:
            return {}
        plant: dict[str, Any] = {
            **self.truth,
            'clock_mode': 'lockstep',
            'duration': duration,
            'wait_for_recorder': True,
            'wait_for_active': ','.join(wait_for),
            'stats_file': str(stats),
            'seed': self.plan.seed,
        }
        return {'plant_sim': plant}

    def _launch(
        self,
        name: str,
        nodes: list[str],
        overrides: dict[str, dict[str, Any]],
        duration: float,
        extra_params: Sequence[Path] = (),
    ) -> tuple[float, dict[str, Any]]:
        logs = self.out / 'logs' / name
        logs.mkdir(parents=True, exist_ok=True)
        source = 'plant_sim' if self.truth is not None else 'sensor_bridge'
        nodes = [source if n == 'plant_sim' else n for n in nodes]
        if self.truth is not None:  # lockstep: a wall-clock pause is the machine's load
            overrides = {n: dict(v) for n, v in overrides.items()}
            for node in _WATCHED:
                if node in nodes:
                    overrides.setdefault(node, {}).setdefault(
                        'input_timeout', LOCKSTEP_INPUT_TIMEOUT
                    )
        else:  # a real rig: the DAQ sets the clock
            overrides = {n: v for n, v in overrides.items() if n != 'plant_sim'}
            overrides.setdefault('sensor_bridge', {})['duration'] = duration
            for node in nodes:
                if node in overrides:
                    overrides[node].pop('activation_requires_input', None)
        spec = LaunchSpec(
            nodes=nodes,
            params_file=self.config,
            extra_params=list(extra_params),
            overrides=overrides,
            domain_id=self.domain_id,
            log_dir=logs,
        )
        bar = _Progress(self.domain_id, duration, name) if self.progress else None
        t0 = time.monotonic()
        status = 1
        try:
            status, graph = launch(spec, timeout=duration * 30 + 180, until=source)
        finally:
            if bar is not None:
                bar.close(status == 0)
        wall = time.monotonic() - t0
        if status == 130:
            raise KeyboardInterrupt
        if status != 0:
            tails = {n: graph.log(n).strip().splitlines()[-4:] for n in spec.nodes}
            detail = ' | '.join(f'{n}: {line}' for n, lines in tails.items() for line in lines)
            raise PneutdcError(
                f'the {name} graph failed (status {status}); logs in {logs}: {detail}'
            )
        stats: dict[str, Any] = {}
        path = logs / 'plant_stats.json'
        if path.exists():
            stats = json.loads(path.read_text())
        return wall, stats

    def _loop_run(
        self, name: str, bag: Path, duration: float, active: bool, overlay: bool
    ) -> StepResult:
        self._fresh(bag)
        logs = self.out / 'logs' / name
        from pneutdc_bringup.chain import CHAIN

        overrides = experiment_overrides(
            'lockstep' if self.truth is not None else 'realtime',
            duration,
            tdc_enabled=active,
            bag=bag,
            stats_file=logs / 'plant_stats.json',
        )
        overrides = self._merge(overrides, self._plant(duration, logs / 'plant_stats.json', CHAIN))
        nodes = [
            'plant_sim',
            'state_estimator',
            'tdc_controller',
            'actuator_compensator',
            'recorder',
        ]
        params = [self._need(self.overlay, 'identify')] if overlay else []
        wall, stats = self._launch(name, nodes, overrides, duration, params)
        return StepResult(name, 'done', wall, [str(bag)], {'plant': stats, 'overlay': overlay})

    @staticmethod
    def _merge(a: Mapping[str, Mapping[str, Any]], b: Mapping[str, Mapping[str, Any]]) -> dict:
        out = {n: dict(v) for n, v in a.items()}
        for n, v in b.items():
            out.setdefault(n, {}).update(v)
        return out

    # -- the steps ------------------------------------------------------------------------
    def passive(self) -> StepResult:
        """Record the table with TDC off (the "before")."""
        return self._loop_run('passive', self.bag('passive'), self.plan.passive, False, False)

    def excite(self) -> StepResult:
        """One excitation record per amplitude (valve_excitation, target valve)."""
        p = self.plan
        bags, walls, outcomes = [], 0.0, []
        for i, amp in enumerate(p.amplitudes):
            name = f'excitation_{amp * 1e3:.3g}mV'
            bag = self.bag(name)
            self._fresh(bag)
            logs = self.out / 'logs' / name
            logs.mkdir(parents=True, exist_ok=True)
            duration = p.lead_in + p.excitation + p.tail
            overrides: dict[str, dict[str, Any]] = {
                'valve_excitation': {
                    'target': 'valve',
                    'amplitude': amp,
                    'duration': p.excitation,
                    'lead_in': p.lead_in,
                    'seed': p.seed + i,
                    'activation_requires_input': False,
                    'stats_file': str(logs / 'excitation.json'),
                },
                'recorder': {'path': str(bag), 'topics': ','.join(_EXCITATION_TOPICS)},
                **self._plant(duration, logs / 'plant_stats.json', ['valve_excitation']),
            }
            self.say(
                f'excitation {i + 1}/{len(p.amplitudes)}: {amp * 1e3:.3g} mV rms, '
                f'{p.excitation:g} s'
            )
            wall, stats = self._launch(
                name, ['plant_sim', 'valve_excitation', 'recorder'], overrides, duration
            )
            outcome = self._outcome(logs / 'excitation.json', name)
            walls += wall
            bags.append(str(bag))
            outcomes.append(
                {
                    'bag': str(bag),
                    'amplitude_v': amp,
                    'wall_time_s': wall,
                    'plant': stats,
                    'excitation': outcome,
                }
            )
        return StepResult('excite', 'done', walls, bags, {'records': outcomes})

    def _outcome(self, path: Path, name: str) -> dict[str, Any]:
        if not path.exists():
            raise RecordError(f'{name}: valve_excitation wrote no outcome ({path}): did it run?')
        outcome = json.loads(path.read_text())
        if outcome.get('state') != 'done':
            raise RecordError(
                f'{name}: the excitation did not finish: {outcome.get("state")} '
                f'({outcome.get("reason")})'
            )
        return outcome

    def identify(self) -> StepResult:
        """pneutdc-identify on the passive and excitation bags: the overlay."""
        from pneutdc_analysis.identify import IdentifyOptions, identify_bags, summary_lines

        excite = self.state['steps'].get('excite')
        if not excite:
            raise ConfigurationError(
                f'no excitation bags: run `pneutdc-commission excite --out {self.out}` first'
            )
        bags = [self._need(Path(b), 'excite') for b in excite['bags']]
        passive = self._need(self.bag('passive'), 'passive')
        t0 = time.monotonic()
        report = identify_bags(
            self.out / 'identify',
            excitation=bags,
            passive=passive,
            options=IdentifyOptions(
                valve_resolution=self.plan.valve_resolution,
                isolator_resolution=self.plan.isolator_resolution,
            ),
            config=self.config,
        )
        shutil.copy(self.out / 'identify' / 'overlay.yaml', self.overlay)
        for line in summary_lines(report):
            self.say(f'  {line}')
        return StepResult(
            'identify', 'done', time.monotonic() - t0, [], {'warnings': report['warnings']}
        )

    def check(self) -> StepResult:
        """The compensator with the overlay, driven by a random desired pressure (FRF_DP)."""
        from pneutdc_analysis.identification import check_compensation
        from pneutdc_analysis.identify import IdentifyOptions, load_check

        p = self.plan
        bag = self.bag('check')
        self._fresh(bag)
        logs = self.out / 'logs' / 'check'
        logs.mkdir(parents=True, exist_ok=True)
        duration = p.lead_in + p.check + p.tail
        overrides: dict[str, dict[str, Any]] = {
            'valve_excitation': {
                'target': 'pressure_demand',
                'demand_amplitude': p.check_amplitude,
                'band_low': 0.1,
                'band_high': 15.0,
                'duration': p.check,
                'lead_in': p.lead_in,
                'seed': p.seed + 10,
                'activation_requires_input': False,
                'stats_file': str(logs / 'excitation.json'),
            },
            'actuator_compensator': {'activation_requires_input': False},
            'recorder': {'path': str(bag), 'topics': ','.join(_CHECK_TOPICS)},
            **self._plant(
                duration, logs / 'plant_stats.json', ['actuator_compensator', 'valve_excitation']
            ),
        }
        wall, stats = self._launch(
            'check',
            ['plant_sim', 'actuator_compensator', 'valve_excitation', 'recorder'],
            overrides,
            duration,
            [self._need(self.overlay, 'identify')],
        )
        self._outcome(logs / 'excitation.json', 'check')
        data = load_check(bag, IdentifyOptions())
        chk = check_compensation(
            data.desired,
            data.pressure,
            data.sample_rate,
            resolution=p.check_resolution,
            what=f'check bag {bag}: FRF_DP',
        )
        from pneutdc_analysis import plots

        plots.plot_frf(
            {f'overlay ({chk.desired_rms:.3g} Pa rms, {chk.delay.value * 1e3:.3g} ms)': chk.frf},
            self.out / 'frf_dp.png',
            band=(0.5, 15.0),
            title='FRF_DP: desired to measured pressure, compensated (Figs. 10, 12)',
            magnitude_label='|P/D|',
        )
        self.say(
            f'  compensated actuator: delay {chk.delay.value * 1e3:.2f} ms (Eq. 17), '
            f'{chk.desired_rms:.3g} Pa rms'
        )
        return StepResult(
            'check', 'done', wall, [str(bag)], {'plant': stats, 'frf_dp': chk.to_dict()}
        )

    def active(self) -> StepResult:
        """TDC on with the overlay (the "after")."""
        return self._loop_run('active', self.bag('active'), self.plan.active, True, True)

    def defaults(self) -> StepResult:
        """TDC on with the shipped parameters (the paper's): what commissioning changed."""
        if self.truth is None:
            return StepResult('defaults', 'skipped', 0.0, [], {'reason': 'not on a real rig'})
        return self._loop_run('defaults', self.bag('defaults'), self.plan.active, True, False)

    def compare(self) -> StepResult:
        """Transmissibility before and after (and with the defaults); the report."""
        from pneutdc_analysis.transmissibility import analyse_bags

        t0 = time.monotonic()
        passive = self._need(self.bag('passive'), 'passive')
        sides = {'overlay': self._need(self.bag('active'), 'active')}
        if self.bag('defaults').exists():
            sides['defaults'] = self.bag('defaults')
        results = {}
        for name, bag in sides.items():
            summary = analyse_bags(
                passive,
                bag,
                self.out / f'transmissibility_{name}',
                resolution=self.plan.resolution,
                skip=self.plan.skip,
                overlays=('paper',),
                run=f'commission {name}',
                config=self.config,
            )
            results[name] = _band_summary(summary, bag)
        files = self._combined_plot(passive, sides)
        return StepResult(
            'compare', 'done', time.monotonic() - t0, [], {'results': results, 'files': files}
        )

    def _combined_plot(self, passive: Path, sides: Mapping[str, Path]) -> list[str]:
        from pneutdc_analysis import plots, spectral
        from pneutdc_analysis.transmissibility import load_record

        curves = {}
        labels = {'overlay': 'TDC, commissioned (overlay)', 'defaults': "TDC, paper's parameters"}
        for name, bag in {'passive': passive, **sides}.items():
            rec = load_record(bag, skip=self.plan.skip)
            curves[labels.get(name, 'passive')] = spectral.transmissibility(
                rec.base[rec.mask],
                rec.payload[rec.mask],
                rec.sample_rate,
                resolution=self.plan.resolution,
            )
        path = self.out / 'before_after.png'
        plots.plot_transmissibility(
            curves, path, title='Commissioning: transmissibility before and after (Fig. 14 layout)'
        )
        return [path.name]

    # -- running --------------------------------------------------------------------------
    def run(self, steps: Sequence[str]) -> dict[str, Any]:
        """Run ``steps`` in order, record each, write report.json; return the report."""
        t_all = time.monotonic()
        for name in steps:
            self.say(f'pneutdc-commission: {name}')
            result = getattr(self, name)()
            self.state['steps'][name] = asdict(result)
            self._save()
        self.state.setdefault('wall_time_s', {})[','.join(steps)] = time.monotonic() - t_all
        self._save()
        return self.write_report()

    def write_report(self) -> dict[str, Any]:
        """report.json from what the steps recorded."""
        report: dict[str, Any] = {
            'commission': {
                'rig': self.state['rig'],
                'plan': self.state['plan'],
                'excitation_total_s': self.plan.excitation_total,
                'steps': self.state['steps'],
                'wall_time_s': self.state.get('wall_time_s', {}),
                'load_average': list(os.getloadavg()),
                'written': datetime.now().isoformat(timespec='seconds'),
            }
        }
        ident = self.out / 'identify' / 'identification.json'
        if ident.exists():
            data = json.loads(ident.read_text())
            report['identification'] = {
                k: data.get(k)
                for k in ('valve', 'isolator', 'mass_per_area', 'stability', 'overlay', 'warnings')
            }
            if self.truth is not None:
                report['identification_errors'] = identification_errors(
                    data, self.truth, graph_values(self.config)
                )
        compare = self.state['steps'].get('compare')
        if compare:
            report['before_after'] = compare['detail']['results']
            report['targets'] = {
                name: {
                    k: {'ratio': r['improvement'][k], 'target': t, 'met': r['improvement'][k] >= t}
                    for k, t in TARGET_RATIOS.items()
                }
                for name, r in compare['detail']['results'].items()
            }
        check = self.state['steps'].get('check')
        if check:
            report['compensator_check'] = check['detail']['frf_dp']
        files = sorted(
            str(p.relative_to(self.out))
            for p in self.out.rglob('*')
            if p.is_file() and 'bags' not in p.parts and 'logs' not in p.parts
        )
        report['files'] = files + ['report.json']
        (self.out / 'report.json').write_text(json.dumps(report, indent=1, default=str))
        return report


def _band_summary(summary: Mapping[str, Any], bag: Path) -> dict[str, Any]:
    keys = ('rms_1.6-10Hz', 'rms_1.6-100Hz')
    out: dict[str, Any] = {
        'bag': str(bag),
        'passive': {k: summary['passive'][k] for k in keys},
        'active': {k: summary['active'][k] for k in keys},
        'improvement': {k: summary['improvement'][k] for k in keys},
        'peak_frequency_active': summary['active'].get('peak_frequency'),
    }
    q = summary.get('data_quality', {}).get('active', {})
    tdc = q.get('tdc') or {}
    out['tdc'] = {'on_fraction': tdc.get('on_fraction'), 'gain': tdc.get('gain')}
    out['tdc_output_limited'] = _limited(bag)
    return out


def _limited(bag: Path) -> dict[str, Any] | None:
    """Samples the TDC spent at its output limit (its /diagnostics), and the fraction."""
    import numpy as np

    from pneutdc_analysis import bags

    try:
        s = bags.read_series(
            bag,
            {topics.DIAGNOSTICS: 'diagnostic:tdc:output_limited', f'/{topics.TDC_ACTIVE}': 'bool'},
            optional=[f'/{topics.TDC_ACTIVE}'],
        )
    except RecordError:
        return None
    v = s[topics.DIAGNOSTICS].values
    v = v[np.isfinite(v)]
    if not v.size:
        return None
    demand = bags.read_series(bag, {f'/{topics.PRESSURE_DEMAND}': 'position[desired_pressure]'})
    n = len(demand[f'/{topics.PRESSURE_DEMAND}'])
    return {'samples': int(v[-1]), 'fraction': float(v[-1] / n) if n else None}


def identification_errors(
    ident: Mapping[str, Any], truth: Mapping[str, Any], values: Mapping[str, Any]
) -> dict[str, Any]:
    """Identified against the simulated rig's hidden truth: relative errors (delay in ms)."""
    from pneutdc_analysis.rig import rig_truth

    plant = {**values['plant_sim'], **truth}
    want = rig_truth(plant)
    valve = ident.get('valve', {}).get('pooled', {})
    iso = ident.get('isolator', {})
    out: dict[str, Any] = {'truth': want}

    def rel(got: float | None, key: str) -> float | None:
        return None if got is None else got / want[key] - 1.0

    if valve:
        out['valve_gain'] = rel(valve['gain']['value'], 'valve_gain')
        out['valve_pole'] = rel(valve['pole']['value'], 'valve_pole')
        out['residual_delay_ms'] = (
            valve['residual_delay']['value'] - want['residual_delay']
        ) * 1e3
    if 'natural_frequency' in iso:
        out['natural_frequency'] = rel(iso['natural_frequency']['value'], 'natural_frequency')
        out['damping_ratio'] = rel(iso['damping_ratio']['value'], 'damping_ratio')
    if iso.get('mass_kg'):
        out['payload_mass'] = rel(iso['mass_kg'], 'payload_mass')
    tolerances = {
        'valve_gain': 0.10,
        'valve_pole': 0.10,
        'residual_delay_ms': 1.5,
        'natural_frequency': 0.03,
        'damping_ratio': 0.15,
    }
    out['within_tolerance'] = {
        k: abs(out[k]) <= t for k, t in tolerances.items() if out.get(k) is not None
    }
    out['tolerances'] = tolerances
    return out


def report_lines(report: Mapping[str, Any]) -> list[str]:
    """The outcome in a few lines for the terminal."""
    lines = []
    errors = report.get('identification_errors')
    if errors:
        parts = []
        for key, label in (
            ('valve_gain', 'K'),
            ('valve_pole', 'a'),
            ('natural_frequency', 'f_n'),
            ('damping_ratio', 'zeta'),
            ('payload_mass', 'm'),
        ):
            if errors.get(key) is not None:
                parts.append(f'{label} {errors[key]:+.2%}')
        if errors.get('residual_delay_ms') is not None:
            parts.append(f'delay {errors["residual_delay_ms"]:+.2f} ms')
        lines.append('identified vs the hidden rig: ' + ', '.join(parts))
    for name, r in report.get('before_after', {}).items():
        imp = r['improvement']
        lines.append(
            f'{name:9s} rms 1.6-10 Hz {r["passive"]["rms_1.6-10Hz"]:.3f} -> '
            f'{r["active"]["rms_1.6-10Hz"]:.3f} ({imp["rms_1.6-10Hz"]:.1f}x), 1.6-100 Hz '
            f'{r["passive"]["rms_1.6-100Hz"]:.4f} -> {r["active"]["rms_1.6-100Hz"]:.4f} '
            f'({imp["rms_1.6-100Hz"]:.1f}x)'
        )
    for name, t in report.get('targets', {}).items():
        verdict = all(v['met'] for v in t.values())
        lines.append(f'{name:9s} paper isolation (6x, 5x): {"met" if verdict else "NOT met"}')
    return lines


def _parser() -> argparse.ArgumentParser:
    p = ArgumentParser(
        prog='pneutdc-commission',
        description='Commission a table from its own bags: passive record, excitation, '
        'identification, overlay, compensator check, active run, before/after.',
    )
    p.add_argument(
        'steps',
        nargs='*',
        metavar='STEP',
        help=f'steps to run ({", ".join(STEPS)}; default: all, in order)',
    )
    p.add_argument('--out', type=Path, help='run directory (default runs/commission-<time>)')
    p.add_argument('--quick', action='store_true', help='short records (about 2 min simulated)')
    p.add_argument('--passive', type=float, help='passive record [s]')
    p.add_argument('--excitation', type=float, help='each excitation record [s]')
    p.add_argument(
        '--amplitudes',
        type=float,
        nargs='+',
        help='valve voltage rms of each excitation [V] (0.0313 0.0626)',
    )
    p.add_argument('--check', type=float, help='compensator check record [s]')
    p.add_argument('--active', type=float, help='each active record [s]')
    p.add_argument(
        '--rig-params',
        type=Path,
        help="the simulated rig: a YAML of plant_sim parameters ('/**/plant_sim' section), "
        'instead of the built-in off-paper rig',
    )
    p.add_argument(
        '--rig',
        action='store_true',
        help='a real rig through sensor_bridge and the lab DAQ driver (realtime; no defaults run)',
    )
    p.add_argument('--config', type=Path, help='parameter YAML (default config/pneutdc.yaml)')
    p.add_argument('--domain-id', help="ROS_DOMAIN_ID, or 'auto' (default)")
    p.add_argument('--no-progress', action='store_true')
    return p


def plan_from(args: argparse.Namespace) -> Plan:
    """The plan from the command line."""
    base = Plan.quick() if args.quick else Plan()
    changes = {
        k: getattr(args, k)
        for k in ('passive', 'excitation', 'check', 'active')
        if getattr(args, k) is not None
    }
    if args.amplitudes:
        changes['amplitudes'] = tuple(args.amplitudes)
    return Plan(**{**asdict(base), **changes})


def _rig_truth(args: argparse.Namespace) -> dict[str, Any] | None:
    from pneutdc_analysis.rig import OFF_PAPER_RIG
    from pneutdc_common.paramspec import load_parameter_file

    if args.rig:
        if args.rig_params:
            raise ConfigurationError('--rig and --rig-params exclude each other')
        return None
    if args.rig_params is None:
        return dict(OFF_PAPER_RIG)
    loaded = load_parameter_file(args.rig_params)
    unknown = [n for n in loaded if n != 'plant_sim']
    if unknown:
        raise ConfigurationError(
            f'{args.rig_params}: only a plant_sim section is a simulated rig, got {unknown}'
        )
    truth = dict(loaded.get('plant_sim', {}))
    graph_values(overrides={'plant_sim': truth})  # one line for an unknown key or bad value
    return truth


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``pneutdc-commission``."""
    args = _parser().parse_args(argv)
    prog = 'pneutdc-commission'
    try:
        steps = list(args.steps) or list(STEPS)
        unknown = [s for s in steps if s not in STEPS]
        if unknown:
            raise ConfigurationError(f'unknown step {unknown[0]!r}; the steps: {", ".join(STEPS)}')
        plan = plan_from(args)
        truth = _rig_truth(args)
        domain = resolve_domain_id(args.domain_id, default='auto')
        assert domain is not None
        out = args.out or Path('runs') / f'commission-{datetime.now():%Y%m%d-%H%M%S}'
        print(f'{prog}: {out}, ROS_DOMAIN_ID={domain}', file=sys.stderr)
        job = Commissioning(
            out,
            plan,
            truth,
            domain,
            progress=not args.no_progress and sys.stderr.isatty(),
            config=args.config,
            say=lambda line: print(line, file=sys.stderr, flush=True),
        )
        t0 = time.monotonic()
        report = job.run(steps)
    except KeyboardInterrupt:
        print(
            f'{prog}: interrupted: the valve is at bias, the bags so far are closed',
            file=sys.stderr,
        )
        return 130
    except PneutdcError as exc:
        print(f'{prog}: error: {" ".join(str(exc).split())}', file=sys.stderr)
        return 2
    for line in report_lines(report):
        print(line)
    print(f'wall time {time.monotonic() - t0:.0f} s; wrote {out}/report.json')
    return 0


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
