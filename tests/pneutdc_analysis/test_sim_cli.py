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
