"""``pneutdc-identify`` on rosbag2 bags: the report, the overlay, and every bad input.

The bags are written by the project's writer from offline records of the off-paper rig
(:func:`pneutdc_analysis.rig.write_record_bag`: the topics, types and stamps a lockstep graph
records); ``tests/pneutdc_bringup/test_commission.py`` checks a graph's bag against them.
"""

from __future__ import annotations

import json

import pytest
import yaml

from pneutdc_analysis import rig
from pneutdc_analysis.graphvalues import graph_values
from pneutdc_analysis.identify import cli


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp('identify_bags')
    values = graph_values(overrides={'plant_sim': rig.OFF_PAPER_RIG})
    p0 = values['plant_sim']['static_pressure']

    def excitation(name, duration, amplitude=0.0313, plant=None, seed=0, accelerations=False):
        exc = dict(values['valve_excitation'], duration=duration, lead_in=1.0,
                   amplitude=amplitude, seed=seed)  # fmt: skip
        r = rig.excitation_record(plant or values['plant_sim'], exc, duration + 2.0)
        return rig.write_record_bag(r, root / name, p0, accelerations=accelerations)

    out = {
        'low': excitation('exc_31mV', 30.0, accelerations=True),
        'high': excitation('exc_63mV', 30.0, 0.0626, seed=1, accelerations=True),
        'short': excitation('exc_short', 21.0),
        'weak': excitation('exc_weak', 21.0, amplitude=1e-6),
        'tube': excitation('exc_tube', 21.0, plant=dict(values['plant_sim'], tube_cutoff=1.0)),
    }
    passive = rig.loop_record(values, 'passive', 22.0)
    out['passive'] = rig.write_record_bag(passive, root / 'passive', p0, kind='passive')
    out['truth'] = rig.rig_truth(values['plant_sim'])
    return out


def test_identify_writes_report_overlay_and_plots(bags, tmp_path, capsys):
    out = tmp_path / 'ident'
    code = cli([
        '--excitation', str(bags['low']), '--excitation', str(bags['high']),
        '--passive', str(bags['passive']), '--out', str(out),
        '--valve-resolution', '0.1', '--isolator-resolution', '0.2', '--gains', '20',
    ])  # fmt: skip
    printed = capsys.readouterr()
    assert code == 0, printed.err
    report = json.loads((out / 'identification.json').read_text())
    for name in report['files']:
        assert (out / name).is_file(), name
    assert {'frf_vp.png', 'amplitude.png', 'isolator.png', 'stability.png'} <= set(report['files'])
    truth = bags['truth']
    valve = report['valve']['pooled']
    assert abs(valve['gain']['value'] / truth['valve_gain'] - 1) < 0.10
    assert abs(valve['pole']['value'] / truth['valve_pole'] - 1) < 0.10
    assert abs(valve['residual_delay']['value'] - truth['residual_delay']) < 1.5e-3
    iso = report['isolator']
    assert abs(iso['natural_frequency']['value'] / truth['natural_frequency'] - 1) < 0.03
    assert abs(iso['damping_ratio']['value'] / truth['damping_ratio'] - 1) < 0.15
    assert abs(iso['mass_kg'] / truth['payload_mass'] - 1) < 0.03
    assert len(report['valve']['amplitude_dependence']['pressure_rms_pa']) == 2
    assert not report['stability']['current_configuration']['stable']
    assert 'UNSTABLE' in printed.err and 'recommended b' in printed.out
    # the overlay: node sections only, '/**/<node>' keys, and a value for each
    text = (out / 'overlay.yaml').read_text()
    data = yaml.safe_load(text)
    assert list(data) == ['/**/actuator_compensator', '/**/plant_sim', '/**/tdc_controller']
    assert "'/**':" not in text and '/**:' not in text.replace('/**/', '')
    tdc = data['/**/tdc_controller']['ros__parameters']
    assert abs(tdc['gain'] / truth['mass_per_area'] - 1) < 0.03
    merged = graph_values(overrides={n.removeprefix('/**/'): v['ros__parameters']
                                     for n, v in data.items()})  # fmt: skip
    assert merged['actuator_compensator']['model_gain'] == pytest.approx(
        truth['valve_gain'], rel=0.1
    )


@pytest.mark.parametrize(
    ('case', 'words'),
    [
        ('missing_topic', 'needs /valve/command_stamped'),
        ('short', 'too short'),
        ('coherence', 'coherence'),
        ('not_converged', 'did not converge'),
        ('no_bag', 'give an excitation bag'),
        ('no_such_bag', 'no such file'),
        ('bad_option', '--mass'),
    ],
)
def test_bad_input_is_one_line_and_exit_2(bags, tmp_path, capsys, case, words):
    args = {
        'missing_topic': ['--excitation', str(bags['passive'])],
        'short': ['--excitation', str(bags['short'])],
        'coherence': ['--excitation', str(bags['weak']), '--valve-resolution', '0.2'],
        'not_converged': ['--excitation', str(bags['tube']), '--valve-resolution', '0.2'],
        'no_bag': [],
        'no_such_bag': ['--passive', str(tmp_path / 'nothing')],
        'bad_option': ['--excitation', str(bags['low']), '--mass', '-3'],
    }[case]
    code = cli([*args, '--out', str(tmp_path / 'o'), '--no-plots'])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1, err
    assert err.startswith('pneutdc-identify: error: ') and words in err, err


def test_lost_samples_short_gaps_bridged_long_gaps_left_as_nan():
    """The loader's stamp grid: a gap up to 25 ms is interpolated, a longer one stays NaN."""
    from types import SimpleNamespace

    import numpy as np

    from pneutdc_analysis.identify import FILL_GAP, _gridded

    fs = 1000.0
    k = np.arange(5000)
    keep = ~(((k >= 1000) & (k < 1010)) | ((k >= 3000) & (k < 3100)))
    t = 1.7e9 + k[keep] / fs
    x = np.sin(2 * np.pi * 1.0 * k / fs)
    grid = _gridded(SimpleNamespace(time=t, base=x[keep], payload=2 * x[keep],
                                    sample_period=1 / fs))  # fmt: skip
    assert grid.time.size == 5000 and grid.gaps == 2 and FILL_GAP == 0.025
    assert np.all(np.isfinite(grid.base[1000:1010]))
    np.testing.assert_allclose(grid.base[1000:1010], x[1000:1010], atol=1e-4)  # 1 Hz, 10 ms
    assert np.isnan(grid.base[3000:3100]).all() and np.isnan(grid.payload[3000:3100]).all()
    assert np.isfinite(np.delete(grid.base, np.arange(3000, 3100))).all()
