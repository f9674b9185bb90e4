"""``pneutdc-demo`` end to end (short runs): one report file, a table, every file named, and
plots whose shading and criteria are those of the data.

The shading is checked on the data, not on the picture: the spans the report says were
shaded (``plots.low_coherence_spans``, computed by the function the plots draw with) are
compared with the coherence columns of the demo's own ``transmissibility.csv``.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from pneutdc_analysis.curves import read_curves

pytestmark = [pytest.mark.ros, pytest.mark.slow]


@pytest.fixture(scope='module')
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp('demo') / 'run'
    proc = subprocess.run(
        [sys.executable, '-m', 'pneutdc_bringup.demo', '--quick', '--duration', '8', '--skip',
         '1', '--resolution', '1', '--out', str(out), '--no-progress'],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out, proc.stdout, json.loads((out / 'report.json').read_text())


def test_demo_writes_one_report_and_prints_a_table_naming_every_file(demo):
    out, stdout, report = demo
    assert not (out / 'summary.json').exists()  # the README names report.json, and only it
    assert report['files'][-1] == 'report.json'
    for name in report['files']:
        assert (out / name).exists(), name
        assert str(out / name) in stdout, name
    for mode in ('passive', 'active'):
        assert f'{out}/{mode}_bag ({mode} bag)' in stdout
    assert '{' not in stdout  # no Python dict on the terminal
    table = [
        line for line in stdout.splitlines() if line.startswith(('run ', 'passive ', 'active '))
    ]
    assert table[-3].split()[:3] == ['run', 'wall', '[s]'] and len(table[-2].split()) >= 8
    assert 'rms 1.6-10 Hz' in stdout and 'paper (Fig. 14)' in stdout
    # then the whole table: passive, modal and per mount, each mode, with its ratios
    table = json.loads((out / 'table.json').read_text())
    assert f'wrote {out / "table.json"}' in stdout
    assert stdout.index('the whole table') > stdout.index('paper (Fig. 14)')
    for side in ('passive', 'modal', 'per_mount'):
        for mode in ('heave', 'pitch', 'roll'):
            rms = table['modal'][side][mode]['rms_1.6-10Hz']
            row = [x for x in stdout.splitlines() if x.split()[:2] == [side, mode]]
            assert len(row) == 1 and f'{rms:.3f}' in row[0], (side, mode)
    assert table['improvement']['modal']['heave']['rms_1.6-10Hz'] > 1.0


def test_demo_plots_shade_exactly_the_low_coherence_bins_and_draw_the_reported_criteria(demo):
    out, _, report = demo
    cols, _ = read_curves(out / 'transmissibility.csv')
    threshold = report['plots']['coherence_threshold']
    spans = report['plots']['low_coherence_spans']
    f = cols['frequency']
    df = report['analysis']['resolution']
    drawn = (f + df / 2 > 0.5) & (f - df / 2 < 100.0) & (f > 0)
    low = np.zeros(f.size, dtype=bool)
    for side in ('passive', 'active'):
        low |= ~(cols[f'{side}_coherence'] >= threshold)
    in_span = np.zeros(f.size, dtype=bool)
    for lo, hi in spans:
        in_span |= (f >= lo - 1e-9) & (f <= hi + 1e-9)
    # every low bin is shaded; every shaded bin is low (its span is that bin +/- df/2)
    assert np.array_equal(in_span[drawn], low[drawn]), (spans, f[drawn & low])
    criteria = report['plots']['third_octave_criteria']
    for name, spectrum in report['third_octave'].items():
        if spectrum['criterion_met']:
            assert spectrum['criterion_met'] in criteria, name
    assert report['third_octave']['payload_active']['criterion_met'] in criteria
