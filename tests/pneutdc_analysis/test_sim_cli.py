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
