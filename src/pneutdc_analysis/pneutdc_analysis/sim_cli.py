r"""``pneutdc-sim``: the offline closed-loop simulator on the command line.

Examples::

    pneutdc-sim all                       # Fig. 17 "all factors" run + its passive reference
    pneutdc-sim fig17                     # passive, ideal, actuator_lag, lowpass, ... , all
    pneutdc-sim transient --enable-at 50  # Fig. 18
    pneutdc-sim actuator_id               # Fig. 7-12, Eq. (14), Eq. (17)
    pneutdc-sim b_sweep                   # stable range of b, Eq. (10) vs Eq. (18)
    pneutdc-sim reproduce                 # everything above, and the table beside the paper's
    pneutdc-sim table                     # the four-mount table: passive, modal, per mount
    pneutdc-sim all --b 20000 --residual-delay 0.02 --seed 3 \
        --set state_estimator.lowpass_cutoff=30
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from datetime import datetime
import math
from pathlib import Path
import sys
from typing import Any

import yaml

from pneutdc_analysis.graphvalues import graph_values, parse_set
from pneutdc_analysis.runs import (
    RunOptions,
    band_table,
    run_actuator_id,
    run_b_sweep,
    run_scenarios,
    run_transient,
)
from pneutdc_analysis.scenarios import FIG17_SET, SCENARIOS
from pneutdc_common.cli import ArgumentParser, directory_argument
from pneutdc_common.errors import ConfigurationError, PneutdcError
from pneutdc_plant.config import residual_delay, transport_for_residual

__all__ = ['main', 'parse_args']

EXTRA = ('fig17', 'actuator_id', 'b_sweep', 'reproduce', 'table')


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Parse the command line; ``given`` holds the options given on it (not defaulted)."""
    args = _parser().parse_args(argv)
    # The same line again, each default an empty _Unset list (a str default would be
    # converted by the option's type; a list is what an append option needs): a value still
    # _Unset and empty was not given.
    probe = _parser()
    probe.set_defaults(**{dest: _Unset() for dest in vars(args)})
    seen = vars(probe.parse_args(argv))
    args.given = sorted(
        dest
        for dest, value in seen.items()
        if dest != 'scenario' and not (isinstance(value, _Unset) and not value)
    )
    return args


class _Unset(list):
    """The default of every option while :func:`parse_args` looks for the given ones."""


def _parser() -> argparse.ArgumentParser:
    p = ArgumentParser(
        prog='pneutdc-sim',
        description='Offline closed-loop simulation of the TDC pneumatic isolator '
        '(Shin & Kim 2009) with the same core objects as the ROS 2 nodes.',
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=__doc__.split('Examples::', 1)[1],
    )
    p.add_argument('scenario', choices=(*SCENARIOS, *EXTRA), help='what to run')
    p.add_argument('--config', type=Path, help='parameter YAML (default: config/pneutdc.yaml)')
    p.add_argument(
        '--out',
        type=directory_argument,
        help='output directory (default: runs/sim-<scenario>-<time>)',
    )
    p.add_argument(
        '--duration',
        type=float,
        default=130.0,
        help='recorded seconds per run (130 s: 50 averages at 0.2 Hz)',
    )
    p.add_argument('--settle', type=float, default=10.0, help='unrecorded lead-in [s]')
    p.add_argument('--resolution', type=float, default=0.2, help='frequency resolution [Hz]')
    p.add_argument('--seed', type=int, help='seed of ground and sensor noise')
    p.add_argument('--b', type=float, help='TDC gain b [Pa s^2/m]')
    p.add_argument('--fm', type=float, help='reference model frequency [Hz]')
    p.add_argument('--zeta', type=float, help='reference model damping ratio')
    p.add_argument('--delayed-input', choices=('measured', 'commanded'))
    p.add_argument(
        '--residual-delay',
        type=float,
        help='residual delay of the compensated actuator [s] (paper: 0.013); '
        'sets transport_delay = residual - (command_latency + 1) samples',
    )
    p.add_argument('--ground-kind', choices=('random', 'criterion', 'sine', 'sweep', 'none'))
    p.add_argument('--ground-rms', type=float, help='rms ground velocity [m/s]')
    p.add_argument('--ground-criterion', help="criterion for --ground-kind criterion, e.g. 'VC-A'")
    p.add_argument(
        '--ground-band',
        type=float,
        nargs=2,
        metavar=('LOW', 'HIGH'),
        help='ground spectrum band [Hz]',
    )
    p.add_argument('--enable-at', type=float, default=50.0, help='transient: TDC on at [s]')
    p.add_argument(
        '--set',
        action='append',
        default=[],
        metavar='NODE.PARAM=VALUE',
        help='any parameter, e.g. tdc_controller.ramp_time=0.5 (repeatable)',
    )
    p.add_argument(
        '--structure',
        choices=('modal', 'per_mount', 'both'),
        default='both',
        help='table: the control structures to run beside the passive table',
    )
    p.add_argument(
        '--long-duration',
        type=float,
        default=600.0,
        help='table: recorded seconds of the long runs (warp, passive vs analytic)',
    )
    p.add_argument('--no-timeseries', action='store_true', help='do not write timeseries.npz')
    p.add_argument('--format', choices=('csv', 'npz'), default='csv', help='curve file format')
    p.add_argument(
        '--overlay',
        action='append',
        choices=('analytic', 'reference', 'paper'),
        help='overlays of the transmissibility plot (default: analytic)',
    )
    p.add_argument('--no-progress', action='store_true', help='no progress bars')
    return p


#: Options of the TDC, of the plant and its ground, and of the outputs, by destination.
TDC_OPTIONS = ('b', 'fm', 'zeta', 'delayed_input')
PLANT_OPTIONS = (
    'seed',
    'ground_kind',
    'ground_rms',
    'ground_criterion',
    'ground_band',
    'residual_delay',
    'set',
)
OUTPUT_OPTIONS = ('no_timeseries', 'format', 'overlay')


def unread_options(scenario: str) -> dict[str, str]:
    """The options ``scenario`` does not read, each with why: given, they are refused.

    Examples
    --------
    >>> unread_options('passive')['b']
    'the passive table runs with the TDC off'
    >>> 'b' in unread_options('all'), 'structure' in unread_options('table')
    (False, False)
    """
    out: dict[str, str] = {}
    if scenario != 'table':
        out.update(dict.fromkeys(('structure', 'long_duration'), 'an option of the table'))
    if scenario not in ('transient', 'reproduce'):
        out['enable_at'] = 'only transient and reproduce switch the TDC on during the run'
    if scenario == 'passive':
        out.update(dict.fromkeys(TDC_OPTIONS, 'the passive table runs with the TDC off'))
    if scenario == 'transient':
        out.update(
            dict.fromkeys(('resolution', 'format', 'overlay'), 'transient writes no spectrum')
        )
    if scenario == 'table':
        why = 'the table writes its curves as CSV, with plots of its own'
        out.update(dict.fromkeys(('format', 'overlay'), why))
    if scenario == 'actuator_id':
        why = 'it identifies the valve from the parameter file alone, with seed 0'
        unread = (*TDC_OPTIONS, *PLANT_OPTIONS, *OUTPUT_OPTIONS, 'settle', 'resolution')
        out.update(dict.fromkeys(unread, why))
    if scenario == 'b_sweep':
        why = "it computes the stable range of b from the parameter file's values alone"
        unread = (*TDC_OPTIONS, *PLANT_OPTIONS, *OUTPUT_OPTIONS, 'duration', 'settle')
        out.update(dict.fromkeys((*unread, 'resolution'), why))
    return out


def refuse_unread(args: argparse.Namespace) -> None:
    """Refuse the first option given that the scenario would not read (one line).

    Raises
    ------
    ConfigurationError
        Naming the option, its value, the scenario and why.
    """
    unread = unread_options(args.scenario)
    for dest in args.given:
        if dest in unread:
            value = getattr(args, dest)
            if isinstance(value, list):
                value = ' '.join(map(str, value))
            shown = '' if isinstance(value, bool) else f' {value}'
            raise ConfigurationError(
                f'--{dest.replace("_", "-")}{shown}: not read by {args.scenario} ({unread[dest]})'
            )


def user_overrides(args: argparse.Namespace, values: dict[str, dict[str, Any]]) -> dict:
    """The explicit options as ``{node: {param: value}}`` overrides."""
    out: dict[str, dict[str, Any]] = {}

    def put(node: str, key: str, value: Any) -> None:
        if value is not None:
            out.setdefault(node, {})[key] = value

    put('tdc_controller', 'gain', args.b)
    put('tdc_controller', 'reference_frequency', args.fm)
    put('tdc_controller', 'reference_damping', args.zeta)
    put('tdc_controller', 'delayed_input', args.delayed_input)
    put('plant_sim', 'seed', args.seed)
    put('plant_sim', 'ground_kind', args.ground_kind)
    put('plant_sim', 'ground_rms_velocity', args.ground_rms)
    put('plant_sim', 'ground_criterion', args.ground_criterion)
    if args.ground_band:
        put('plant_sim', 'ground_band_low', args.ground_band[0])
        put('plant_sim', 'ground_band_high', args.ground_band[1])
    if args.residual_delay is not None:
        plant = {**values['plant_sim'], **out.get('plant_sim', {})}
        put('plant_sim', 'transport_delay', transport_for_residual(plant, args.residual_delay))
    for node, given in parse_set(args.set).items():
        for param, value in given.items():
            put(node, param, value)
    kind = {**values.get('plant_sim', {}), **out.get('plant_sim', {})}.get('ground_kind')
    refuse_unread_ground(args, kind)
    return out


#: The ground options each ``ground_kind`` reads (:func:`pneutdc_plant.ground.from_config`).
GROUND_READS = {
    'random': ('ground_rms', 'ground_band'),
    'criterion': ('ground_criterion', 'ground_band'),
    'sine': ('ground_rms',),
    'sweep': ('ground_rms', 'ground_band'),
    'none': (),
}


def refuse_unread_ground(args: argparse.Namespace, kind: str | None) -> None:
    """Refuse a ground option the ground ``kind`` of the run does not read (one line).

    Examples
    --------
    >>> ns = argparse.Namespace(ground_rms=1e-3, ground_criterion=None, ground_band=None)
    >>> refuse_unread_ground(ns, 'criterion')
    Traceback (most recent call last):
    ...
    pneutdc_common.errors.ConfigurationError: --ground-rms 0.001: not read by the criterion \
ground (it reads --ground-criterion, --ground-band)
    """
    reads = GROUND_READS.get(str(kind))
    if reads is None:
        return  # an unknown kind is the parameter check's to refuse
    for dest in ('ground_rms', 'ground_criterion', 'ground_band'):
        value = getattr(args, dest, None)
        if value is None or dest in reads:
            continue
        if isinstance(value, list | tuple):
            value = ' '.join(map(str, value))
        what = ', '.join('--' + r.replace('_', '-') for r in reads) or 'no ground option'
        raise ConfigurationError(
            f'--{dest.replace("_", "-")} {value}: not read by the {kind} ground (it reads {what})'
        )


def _print_table(summaries: dict[str, dict[str, Any]]) -> None:
    rows = band_table(summaries)
    print()
    print(
        f'{"scenario":22s} {"rms 1.6-10 Hz":>14s} {"rms 1.6-100 Hz":>15s} '
        f'{"peak [Hz]":>10s} {"stable":>7s}'
    )
    for name, row in rows.items():
        stable = '' if row['stable'] is None else ('yes' if row['stable'] else 'NO')
        print(
            f'{name:22s} {row["rms_1.6-10Hz"]:14.3f} {row["rms_1.6-100Hz"]:15.4f} '
            f'{row["peak_frequency"]:10.2f} {stable:>7s}'
        )
    print(
        f'{"paper, experiment":22s} {"0.21 / 1.95":>14s} {"0.07 / 0.58":>15s}   (active / passive)'
    )


#: Bytes the simulator keeps per recorded sample and channel (Python floats in lists, then
#: arrays): the memory limit of a run is estimated from it.
BYTES_PER_VALUE = 40


def memory_limit_s(sample_rate: float, memory_bytes: float | None = None) -> float:
    """Longest run [s] (settle included) whose channels fit in half of the machine's memory."""
    import os

    from pneutdc_analysis.simulator import CHANNELS

    if memory_bytes is None:
        memory_bytes = os.sysconf('SC_PAGE_SIZE') * os.sysconf('SC_PHYS_PAGES')
    return 0.5 * memory_bytes / (len(CHANNELS) * BYTES_PER_VALUE * sample_rate)


def check_args(args: argparse.Namespace, sample_rate: float) -> None:
    """Refuse what cannot be run, before anything runs (one line naming option and value).

    Raises
    ------
    ConfigurationError
        A non-finite or negative time, a run that would not fit in memory, a residual delay
        below the loop's own.
    """
    for option, value, least in (
        ('--duration', args.duration, None),
        ('--settle', args.settle, 0.0),
        ('--enable-at', args.enable_at, 0.0),
        ('--long-duration', args.long_duration, None),
        ('--residual-delay', args.residual_delay, 0.0),
    ):
        if value is None:
            continue
        if not math.isfinite(value):
            raise ConfigurationError(f'{option} {value}: must be a finite number of seconds')
        if least is not None and value < least:
            raise ConfigurationError(f'{option} {value:g}: must be at least {least:g} s')
    limit = memory_limit_s(sample_rate)
    for option, value in (('--duration', args.duration), ('--long-duration', args.long_duration)):
        if value + args.settle > limit:
            raise ConfigurationError(
                f'{option} {value:g} s: with --settle {args.settle:g} s it would not fit in '
                f'memory; this machine runs up to {limit:.0f} s (half its memory)'
            )


def _read_config(path: Path | None) -> dict[str, dict[str, Any]]:
    try:
        return graph_values(path)
    except UnicodeDecodeError:
        raise ConfigurationError(f'--config {path}: not a text (UTF-8) YAML file') from None
    except yaml.YAMLError as exc:
        what = ' '.join(str(exc).split())
        raise ConfigurationError(f'--config {path}: not valid YAML ({what})') from None


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``pneutdc-sim``; returns the process exit status."""
    args = parse_args(argv)
    try:
        refuse_unread(args)
        base = _read_config(args.config)
        check_args(args, float(base['plant_sim']['sample_rate']))
        if args.residual_delay is not None:
            # the loop's own delay (command latency, hold, derivative) with no transport
            least = residual_delay({**base['plant_sim'], 'transport_delay': 0.0})
            if args.residual_delay < least - 1e-12:
                raise ConfigurationError(
                    f"--residual-delay {args.residual_delay:g}: below the loop's own "
                    f'{least * 1e3:g} ms (command latency, hold and derivative samples at '
                    'the sample rate): cannot be simulated'
                )
        user = user_overrides(args, base)
        values = graph_values(args.config, user)  # validates the overrides
        del values
        options = RunOptions(
            duration=args.duration,
            settle=args.settle,
            resolution=args.resolution,
            enable_at=args.enable_at,
            progress=not args.no_progress and sys.stderr.isatty(),
            save_timeseries=not args.no_timeseries,
            curve_format=args.format,
            overlays=tuple(dict.fromkeys(args.overlay or ['analytic'])),
        )
        stamp = datetime.now().strftime('%Y%m%d-%H%M%S')
        out = args.out or Path('runs') / f'sim-{args.scenario}-{stamp}'
        name = args.scenario
        if name in ('fig17', 'reproduce'):
            summaries = run_scenarios(FIG17_SET, base, options, out, user)
            _print_table(summaries)
            if name == 'reproduce':
                tr = run_transient(base, options, out / 'transient', user)
                print(
                    f'\ntransient: resonance settled {tr["settle_time"]:.2f} s after TDC on '
                    f'(paper: about 2 s)'
                )
                act = run_actuator_id(base, options, out / 'actuator_id')
                fit = act['frf_vp_fit']
                print(
                    f'actuator: K = {fit["gain"]:.4g} Pa/(V s), a = {fit["pole"]:.4g} rad/s '
                    f'(paper 2.718e4, 0.1045), delay {fit["delay"] * 1e3:.1f} ms'
                )
                sweep = run_b_sweep(base, options, out / 'b_sweep')
                r13 = sweep['stable_ranges']
                print(
                    f'b sweep at 13 ms: measured {r13["measured"].get("13 ms")}, '
                    f'commanded {r13["commanded"].get("13 ms")}'
                )
        elif name == 'table':
            from pneutdc_analysis.table_report import print_table_summary, run_table

            structures = ('modal', 'per_mount') if args.structure == 'both' else (args.structure,)
            summary = run_table(
                graph_values(args.config, user), options, out, structures, args.long_duration
            )
            print_table_summary(summary)
        elif name == 'transient':
            tr = run_transient(base, options, out, user)
            print(f'resonance settled {tr["settle_time"]:.2f} s after TDC on (paper: about 2 s)')
        elif name == 'actuator_id':
            act = run_actuator_id(base, options, out)
            print(
                yaml.safe_dump(
                    {'frf_vp_fit': act['frf_vp_fit'], 'frf_dp': act['frf_dp']}, sort_keys=False
                )
            )
        elif name == 'b_sweep':
            sweep = run_b_sweep(base, options, out)
            print(yaml.safe_dump(sweep['stable_ranges'], sort_keys=False))
        else:
            summaries = run_scenarios([name], base, options, out, user)
            _print_table(summaries)
        print(f'\nwrote {out}')
        return 0
    except PneutdcError as exc:
        print(f'pneutdc-sim: error: {" ".join(str(exc).split())}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print('pneutdc-sim: interrupted', file=sys.stderr)
        return 130


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
