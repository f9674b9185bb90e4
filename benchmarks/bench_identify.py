"""Commissioning at full length: identification errors on simulated rigs, and the isolation.

Prints

1. for the off-paper rig (:data:`pneutdc_analysis.rig.OFF_PAPER_RIG`: K +40 %, a -40 %,
   residual delay 8 ms, payload +30 %, diaphragm 2.2x stiffer) and the same rig with a 20 ms
   residual delay: ``pneutdc-identify`` on rosbag2 bags written by the project's writer
   (two excitation records of 150 s at 31.3 and 62.6 mV rms, 300 s of excitation in all,
   and a 120 s passive record), every identified figure against the rig's hidden truth and
   the issue's tolerances (K, a 10 %, delay 1.5 ms, f_n 3 %, damping ratio 15 %);
2. the paper's own valve: the identification of a 150 s excitation record against the
   offline ``actuator_id`` scenario (Figs. 7-8) on the same valve;
3. the closed loop on the off-paper rig (offline, 130 s, 0.2 Hz): passive, the TDC with the
   written overlay, and the TDC with the shipped (the paper's) parameters: rms of |T|
   1.6-10 Hz and 1.6-100 Hz and the ratios to passive (the paper's system: 6x and 5x).

Usage: ``.venv/bin/python benchmarks/bench_identify.py`` (about 4 minutes on this machine at
a load average of 15; ``--excitation S`` and ``--passive S`` shorten the records). The
numbers are quoted in ``docs/commissioning.md`` and the README.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import tempfile
import time
from typing import Any

import yaml

from pneutdc_analysis import rig, spectral
from pneutdc_analysis.actuator_id import identify_valve as scenario_fit
from pneutdc_analysis.graphvalues import graph_values
from pneutdc_analysis.identification import identify_valve
from pneutdc_analysis.identify import IdentifyOptions, identify_bags
from pneutdc_bringup.commission import TARGET_RATIOS, identification_errors

AMPLITUDES = (0.0313, 0.0626)


def _bags(values: Any, root: Path, excitation: float, passive: float) -> dict[str, Any]:
    plant = values['plant_sim']
    p0 = plant['static_pressure']
    bags = []
    for i, amp in enumerate(AMPLITUDES):
        exc = dict(values['valve_excitation'], duration=excitation, lead_in=1.0,
                   amplitude=amp, seed=i)  # fmt: skip
        record = rig.excitation_record(plant, exc, excitation + 2.0)
        bags.append(rig.write_record_bag(record, root / f'exc_{i}', p0))
    record = rig.loop_record(values, 'passive', passive)
    return {
        'excitation': bags,
        'passive': rig.write_record_bag(record, root / 'passive', p0, kind='passive'),
    }


def identify_rig(name: str, plant: dict[str, Any], excitation: float, passive: float) -> dict:
    """Bags of the rig, pneutdc-identify on them, the errors printed; the report."""
    values = graph_values(overrides={'plant_sim': plant})
    with tempfile.TemporaryDirectory(prefix='bench_identify_') as tmp:
        root = Path(tmp)
        t0 = time.perf_counter()
        bags = _bags(values, root, excitation, passive)
        t1 = time.perf_counter()
        report = identify_bags(
            root / 'out',
            excitation=bags['excitation'],
            passive=bags['passive'],
            options=IdentifyOptions(plots=False),
        )
        t2 = time.perf_counter()
        overlay = yaml.safe_load((root / 'out' / 'overlay.yaml').read_text())
    errors = identification_errors(report, plant, graph_values())
    truth = errors['truth']
    print(
        f'\n{name}: {len(AMPLITUDES)} x {excitation:g} s excitation, {passive:g} s passive '
        f'(records + bags {t1 - t0:.0f} s, identify {t2 - t1:.0f} s)'
    )
    print(
        f'  truth: K {truth["valve_gain"]:.4g} Pa/(V s), a {truth["valve_pole"]:.4g} rad/s, '
        f'delay {truth["residual_delay"] * 1e3:.2f} ms, f_n {truth["natural_frequency"]:.4g} '
        f'Hz, zeta {truth["damping_ratio"]:.4g}, m {truth["payload_mass"]:.4g} kg'
    )
    ok = errors['within_tolerance']
    for key, label in (
        ('valve_gain', 'K'),
        ('valve_pole', 'a'),
        ('natural_frequency', 'f_n'),
        ('damping_ratio', 'zeta'),
        ('payload_mass', 'm'),
    ):
        if errors.get(key) is not None:
            tol = errors['tolerances'].get(key)
            within = '' if tol is None else f'  (tolerance {tol:.0%}: {_ok(ok[key])})'
            print(f'  {label:5s} error {errors[key]:+8.2%}{within}')
    delay = errors['residual_delay_ms']
    verdict = _ok(ok['residual_delay_ms'])
    print(f'  delay error {delay * 1e3:+8.1f} us (tolerance 1.5 ms: {verdict})')
    stab = report['stability']
    print(
        f'  recommended b {stab["recommended_gain"]:.5g} Pa s^2/m (true m/A_p '
        f'{truth["mass_per_area"]:.5g}), stable b {stab["stable_ranges"]}; as shipped (b '
        f'{stab["current_configuration"]["gain"]:g}, the paper valve model): spectral radius '
        f'{stab["current_configuration"]["spectral_radius"]:.5f}'
    )
    return {'report': report, 'overlay': overlay, 'values': values}


def _ok(flag: bool) -> str:
    return 'ok' if flag else 'OUT'


def paper_valve(duration: float) -> None:
    """The paper's valve: this identification against the actuator_id scenario."""
    paper = graph_values()
    exc = dict(paper['valve_excitation'], duration=duration, lead_in=0.0, taper=0.5)
    record = rig.excitation_record(paper['plant_sim'], exc, duration)
    ours = identify_valve(record.command, record.pressure, record.sample_rate)
    theirs = scenario_fit(paper['plant_sim'], duration=duration).fit
    print(f'\nthe paper valve, {duration:g} s: pneutdc-identify vs the actuator_id scenario')
    print(
        f'  K {ours.gain.value:.5g} vs {theirs.gain:.5g} '
        f'({ours.gain.value / theirs.gain - 1:+.3%})'
        f', a {ours.pole.value:.4g} vs {theirs.pole:.4g} '
        f'({ours.pole.value / theirs.pole - 1:+.2%}), delay {ours.delay.value * 1e3:.3f} vs '
        f'{theirs.delay * 1e3:.3f} ms; residual delay {ours.residual_delay.value * 1e3:.2f} ms '
        f'(Eq. 17; the paper: 13 ms)'
    )


def closed_loop(found: dict[str, Any], duration: float, skip: float = 10.0) -> None:
    """Passive, TDC with the overlay, TDC with the shipped parameters, on the rig."""
    values = found['values']
    overlay = {n.removeprefix('/**/'): v['ros__parameters'] for n, v in found['overlay'].items()}
    tuned = graph_values(
        overrides={
            'plant_sim': values['plant_sim'],  # the rig itself, not its identified model
            'actuator_compensator': overlay['actuator_compensator'],
            'tdc_controller': overlay['tdc_controller'],
        }
    )
    n = int(skip * values['plant_sim']['sample_rate'])
    fs = values['plant_sim']['sample_rate']
    rows = {}
    for label, vals, scen in (
        ('passive', values, 'passive'),
        ('TDC, overlay', tuned, 'all'),
        ("TDC, paper's parameters", values, 'all'),
    ):
        r = rig.loop_record(vals, scen, duration)
        t = spectral.transmissibility(r.base[n:], r.payload[n:], fs, resolution=0.2)
        rows[label] = (spectral.band_rms(t, 1.6, 10.0), spectral.band_rms(t, 1.6, 100.0))
    print(
        f'\nclosed loop on the off-paper rig, offline, {duration:g} s ({skip:g} s skipped), 0.2 Hz'
    )
    p = rows['passive']
    for label, (lo, hi) in rows.items():
        ratio = '' if label == 'passive' else f'  ratios {p[0] / lo:5.2f}x, {p[1] / hi:5.2f}x'
        print(f'  {label:24s} rms|T| 1.6-10 Hz {lo:.4f}, 1.6-100 Hz {hi:.4f}{ratio}')
    lo_t, hi_t = TARGET_RATIOS['rms_1.6-10Hz'], TARGET_RATIOS['rms_1.6-100Hz']
    print(f"  the paper's system: {lo_t:g}x and {hi_t:g}x")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--excitation', type=float, default=150.0, help='each excitation [s]')
    ap.add_argument('--passive', type=float, default=120.0, help='passive record [s]')
    ap.add_argument('--loop', type=float, default=130.0, help='closed-loop records [s]')
    args = ap.parse_args()
    found = identify_rig('off-paper rig (8 ms)', dict(rig.OFF_PAPER_RIG), args.excitation,
                         args.passive)  # fmt: skip
    slow = dict(rig.OFF_PAPER_RIG)
    slow['transport_delay'] = rig.transport_delay_for({**graph_values()['plant_sim'], **slow},
                                                      0.020)  # fmt: skip
    identify_rig('off-paper rig, 20 ms residual delay', slow, args.excitation, args.passive)
    paper_valve(args.excitation)
    closed_loop(found, args.loop)


if __name__ == '__main__':
    main()
