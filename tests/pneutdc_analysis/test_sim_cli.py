"""``pneutdc-sim`` end to end: run directories, summary.json keys (docs/reproduction.md)."""

from __future__ import annotations

import json
from pathlib import Path
import re
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _sim(*args, cwd=None):
    return subprocess.run(
        [sys.executable, '-m', 'pneutdc_analysis.sim_cli', *args],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=cwd,
    )


def _keys(obj, prefix=''):
    out = set()
    if isinstance(obj, dict):
        for k, v in obj.items():
            if k in ('parameters', 'paper', 'third_octave', 'environment'):
                out.add(prefix + k)
                continue
            out.add(prefix + k)
            out |= _keys(v, prefix + k + '.')
    return out


@pytest.fixture(scope='module')
def all_run(tmp_path_factory):
    out = tmp_path_factory.mktemp('sim') / 'all'
    proc = _sim('all', '--duration', '30', '--settle', '5', '--out', str(out), '--no-progress')
    assert proc.returncode == 0, proc.stderr
    return out, proc.stdout


def test_scenario_run_writes_summary_plots_and_timeseries(all_run):
    out, stdout = all_run
    run = out / 'all'
    for name in (
        'summary.json',
        'transmissibility.png',
        'coherence.png',
        'third_octave.png',
        'timeseries.npz',
    ):
        assert (run / name).stat().st_size > 1000, name
    summary = json.loads((run / 'summary.json').read_text())
    assert summary['scenario'] == 'all'
    assert summary['analysis']['averages'] == 11  # 30 s, 5 s segments, 50 % overlap
    assert summary['stability']['stable'] is True
    assert 'rms 1.6-10 Hz' in stdout and 'paper, experiment' in stdout


def test_every_summary_key_is_documented(all_run):
    out, _ = all_run
    summary = json.loads((out / 'all' / 'summary.json').read_text())
    readme = (ROOT / 'docs' / 'reproduction.md').read_text()
    documented = set(re.findall(r'`([A-Za-z0-9_.\-<>]+)`', readme))
    missing = sorted(k for k in _keys(summary) if k not in documented)
    assert not missing, f'summary.json keys missing from docs/reproduction.md: {missing}'


def test_bad_option_gives_a_clear_error_and_exit_2(tmp_path):
    proc = _sim('all', '--b', '90000', '--duration', '10', '--out', str(tmp_path / 'x'))
    assert proc.returncode == 2
    assert 'TDC gain b must be in (0, 2 m/Ap)' in proc.stderr
    assert 'Traceback' not in proc.stderr
    proc = _sim('all', '--set', 'tdc_controller.gian=1', '--out', str(tmp_path / 'y'))
    assert proc.returncode == 2 and 'did you mean gain' in proc.stderr


def _one_line_error(proc) -> str:
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('pneutdc-sim: error: '), lines
    return lines[0]


@pytest.mark.parametrize(
    ('args', 'text'),
    [
        (['--duration', 'nan'], '--duration nan: must be a finite number of seconds'),
        (['--duration', 'inf'], '--duration inf: must be a finite number of seconds'),
        (['--settle', 'nan'], '--settle nan: must be a finite number of seconds'),
        (['--settle', '-1'], '--settle -1: must be at least 0 s'),
        (['--residual-delay', '-1'], '--residual-delay -1: must be at least 0 s'),
        (['--residual-delay', '0.001'], "--residual-delay 0.001: below the loop's own 2 ms"),
        (['--duration', '1e12'], '--duration 1e+12 s: with --settle 10 s it would not fit in'),
    ],
)
def test_absurd_times_are_refused_before_anything_runs(tmp_path, args, text):
    # Issue 9 item 9: tracebacks, a memory that grows without bound, a residual delay
    # silently made 0.
    proc = _sim('ideal', *args, '--out', str(tmp_path / 'x'), '--no-progress')
    assert text in _one_line_error(proc)
    assert not (tmp_path / 'x').exists()


def test_the_memory_limit_is_half_the_memory_over_the_bytes_per_second():
    from pneutdc_analysis.sim_cli import BYTES_PER_VALUE, memory_limit_s
    from pneutdc_analysis.simulator import CHANNELS

    per_second = len(CHANNELS) * BYTES_PER_VALUE * 1000.0
    assert memory_limit_s(1000.0, memory_bytes=2 * 3600 * per_second) == pytest.approx(3600)


def test_a_binary_or_broken_config_is_one_line(tmp_path):
    binary = tmp_path / 'b.yaml'
    binary.write_bytes(bytes(range(256)))
    assert 'not a text (UTF-8) YAML file' in _one_line_error(_sim('ideal', '--config', binary))
    broken = tmp_path / 'c.yaml'
    broken.write_text('a: [1,\n')
    assert 'is not valid YAML' in _one_line_error(_sim('ideal', '--config', broken))


#: A valid value of each option, to give it where a scenario does not read it.
GIVE = {
    'structure': ['modal'],
    'long_duration': ['100'],
    'enable_at': ['3'],
    'b': ['20000'],
    'fm': ['1'],
    'zeta': ['0.7'],
    'delayed_input': ['measured'],
    'seed': ['3'],
    'ground_kind': ['sine'],
    'ground_rms': ['1e-6'],
    'ground_criterion': ['VC-A'],
    'ground_band': ['2', '20'],
    'residual_delay': ['0.013'],
    'set': ['tdc_controller.gain=20000'],
    'no_timeseries': [],
    'format': ['npz'],
    'overlay': ['paper'],
    'settle': ['1'],
    'resolution': ['1'],
    'duration': ['5'],
}


def _unread_cases():
    from pneutdc_analysis.scenarios import SCENARIOS
    from pneutdc_analysis.sim_cli import EXTRA, unread_options

    return [(s, dest) for s in (*SCENARIOS, *EXTRA) for dest in unread_options(s)]


@pytest.mark.parametrize(('scenario', 'dest'), _unread_cases())
def test_an_option_the_scenario_does_not_read_is_refused_not_ignored(
    scenario, dest, tmp_path, capsys
):
    # `pneutdc-sim passive --b 30000`, `passive --structure modal`, `actuator_id --seed 3`,
    # `table --format npz` ran and exited 0 with the option silently without effect.
    from pneutdc_analysis import sim_cli

    flag = '--' + dest.replace('_', '-')
    code = sim_cli.main([scenario, flag, *GIVE[dest], '--out', str(tmp_path / 'o')])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith(f'pneutdc-sim: error: {flag}'), err[0]
    assert f'not read by {scenario} (' in err[0], err[0]
    assert not (tmp_path / 'o').exists()  # nothing ran


@pytest.mark.parametrize(
    ('argv', 'given'),
    [
        (['ideal'], []),
        (['ideal', '--no-progress', '--set', 'a.b=1'], ['no_progress', 'set']),
        (
            ['table', '--structure', 'both', '--long-duration', '600'],
            ['long_duration', 'structure'],
        ),
        (['transient', '--enable-at', '50', '--b', '20000'], ['b', 'enable_at']),
        (['all', '--overlay', 'paper', '--overlay', 'reference'], ['overlay']),
    ],
)
def test_an_option_given_at_its_default_is_still_given_and_a_read_one_passes(argv, given):
    # What the refusal rests on: an option counts as given when it is on the line, even at
    # its default value (`--structure both`), and never when it is not; the options these
    # scenarios read pass.
    from pneutdc_analysis.sim_cli import parse_args, refuse_unread

    args = parse_args(argv)
    assert args.given == given
    refuse_unread(args)
