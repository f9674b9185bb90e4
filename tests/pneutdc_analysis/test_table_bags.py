"""The four-mount table from bags (:mod:`pneutdc_analysis.table_bags`, ``--table``).

The bags are written by BagWriter with the nodes' own CDR codecs from the offline table
simulator, so a bag's analysis must equal the offline analysis of the same samples to the last
bit; the lockstep graph's own bag is read in ``tests/graph/test_table_graph.py``. No ROS.
"""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path
import subprocess

import numpy as np
import pytest

from pneutdc_analysis.bags import BagWriter, TopicSpec
from pneutdc_analysis.bags.writer import jazzy_typestore
from pneutdc_analysis.graphvalues import graph_values
from pneutdc_analysis.table_bags import analyse_table_bags, load_table_bag, table_structure
from pneutdc_analysis.table_report import analyse_table, warp_figures
from pneutdc_analysis.table_sim import TableResult, simulate_table
from pneutdc_analysis.transmissibility import cli
from pneutdc_common import topics
from pneutdc_common.cdr import ImuCodec, NamedVectorCodec, PressureCodec
from pneutdc_common.errors import RecordError
from pneutdc_common.rigid import MODE_NAMES, warp_combination
from pneutdc_plant.config import build_table_parameters

DURATION = 12.0
RESOLUTION = 0.5
T0 = 1_760_000_000_000_000_000
MS = 1_000_000
IMU, FP, JS = 'sensor_msgs/msg/Imu', 'sensor_msgs/msg/FluidPressure', 'sensor_msgs/msg/JointState'


def _t(i: int, name: str) -> str:
    return '/' + topics.mount_topic(i, name)


def write_table_bag(
    path: Path,
    run: TableResult,
    p0: np.ndarray,
    blend: float | None = None,
    drop: dict[str, set[int]] | None = None,
    leave_out: str | None = None,
) -> Path:
    """Every mount's base, payload and chamber pressure (and demand with ``blend``) per sample.

    ``drop`` leaves samples out of a topic; ``leave_out`` leaves a topic out of the bag.
    """
    imu = [(ImuCodec('base', 1e-8), ImuCodec('payload', 1e-8)) for _ in range(4)]
    pressure = PressureCodec('chamber', 1.0)
    demand = NamedVectorCodec('chamber', topics.DEMAND_NAMES)
    specs = []
    for i in range(4):
        specs += [
            TopicSpec(_t(i, topics.BASE_ACCEL), IMU),
            TopicSpec(_t(i, topics.PAYLOAD_ACCEL), IMU),
        ]
        specs.append(TopicSpec(_t(i, topics.CHAMBER_PRESSURE), FP))
        if blend is not None:
            specs.append(TopicSpec(_t(i, topics.PRESSURE_DEMAND), JS))
    if blend is not None:  # the modal table_controller's one latched tdc/active
        specs.append(TopicSpec('/' + topics.TDC_ACTIVE, 'std_msgs/msg/Bool'))
    specs = [s for s in specs if s.name != leave_out]
    names = {s.name for s in specs}
    drop = drop or {}
    base, payload, p = run['base_accel'], run['payload_accel'], run['chamber_pressure']
    with BagWriter(path, specs, min_free_bytes=0, flush_period=60.0) as w:
        if blend is not None:
            ts = jazzy_typestore()
            active = ts.types['std_msgs/msg/Bool'](data=bool(blend))
            w.write('/' + topics.TDC_ACTIVE, T0, ts.serialize_cdr(active, 'std_msgs/msg/Bool'))
        for k in range(len(run)):
            t = T0 + k * MS
            for i in range(4):
                values = {
                    _t(i, topics.BASE_ACCEL): (imu[i][0], float(base[k, i])),
                    _t(i, topics.PAYLOAD_ACCEL): (imu[i][1], float(payload[k, i])),
                    _t(i, topics.CHAMBER_PRESSURE): (pressure, float(p0[i] + p[k, i])),
                    _t(i, topics.PRESSURE_DEMAND): (demand, (0.0, blend or 0.0)),
                }
                for name, (codec, value) in values.items():
                    if name in names and k not in drop.get(name, ()):
                        w.write(name, t, codec.encode(t, value))
    return path


@pytest.fixture(scope='module')
def table_runs(tmp_path_factory):
    """Offline passive and modal runs (12 s after 1 s) and their bags."""
    values = graph_values()
    table = build_table_parameters(values['plant_sim'])
    p0 = np.asarray(table.static_pressures)
    passive = simulate_table(values, None, DURATION, 1.0, tdc=False)
    modal = simulate_table(values, 'modal', DURATION, 1.0)
    where = tmp_path_factory.mktemp('table_bags')
    bags = {
        'passive': write_table_bag(where / 'passive', passive, p0),
        'modal': write_table_bag(where / 'modal', modal, p0, blend=1.0),
    }
    return values, table, {'passive': passive, 'modal': modal}, bags


def test_a_table_bag_analyses_exactly_as_the_offline_table(table_runs, tmp_path):
    values, table, runs, bags = table_runs
    summary = analyse_table_bags(
        bags['passive'], bags['modal'], tmp_path, values, resolution=RESOLUTION, plots=False
    )
    offline = analyse_table(table, runs, RESOLUTION).summary
    assert summary['structure'] == 'modal'
    # the same samples: every figure of every mode, cross term and mount, to the last bit
    assert summary['modal'] == offline['modal']
    assert summary['mounts'] == offline['mounts']
    assert summary['improvement'] == offline['improvement']
    assert summary['targets'] == offline['targets']
    # the warp of the measured pressures about their static values, as offline
    c = warp_combination(table.kinematics)
    for side in ('passive', 'modal'):
        want = warp_figures(runs[side]['chamber_pressure'] @ c, 1000.0)
        got = summary['warp'][side]
        assert got['rms'] == pytest.approx(want['rms'], rel=1e-9, abs=1e-9), side
        assert got['measured'] is True
    # the measured warp is the sensors' noise through (delta + h): against its own bound
    modal = summary['warp']['modal']
    assert modal['within_peak_bound'] is True
    assert 0.95 < modal['rms_over_stationary_rms'] < 1.05, modal['rms_over_stationary_rms']
    q = summary['data_quality']['modal']
    assert q['common'] == {
        'samples': 12_000, 'gaps': 0, 'missing': 0, 'analysed_samples': 12_000,
        'stretch': [0.0, 11.999],
    }  # fmt: skip
    assert (
        q['tdc']['on_fraction'] == 1.0
        and summary['data_quality']['passive']['tdc']['on_fraction'] is None
    )
    assert not [f for f in summary['flags'] if f['kind'] in ('inactive', 'gaps', 'trips')]
    # 12 s give too few averages at 0.05 Hz for the analytic check: skipped, and it says why
    assert summary['passive_vs_analytic']['max_relative_error'] is None
    assert 'averages' in summary['passive_vs_analytic']['skipped']
    written = json.loads((tmp_path / 'summary.json').read_text())
    assert written['modal'] == json.loads(json.dumps(offline['modal']))
    header = (tmp_path / 'modal_transmissibility.csv').read_text().splitlines()[0].split(',')
    assert 'modal_pitch_from_roll_mag' in header and 'passive_roll_multiple_coherence' in header


def test_the_four_mounts_are_put_on_the_samples_they_share(table_runs, tmp_path):
    values, table, runs, bags = table_runs
    # mount rr's payload misses two samples: the record is cut at them, the longer part kept
    lost = _t(3, topics.PAYLOAD_ACCEL)
    bag = write_table_bag(
        tmp_path / 'holes', runs['passive'], np.asarray(table.static_pressures),
        drop={lost: {3000, 3001}},
    )  # fmt: skip
    rec = load_table_bag(bag)
    assert rec.quality['common'] == {
        'samples': 11_998, 'gaps': 1, 'missing': 2, 'analysed_samples': 8_998,
        'stretch': [3.002, 11.999],
    }  # fmt: skip
    p0 = np.asarray(table.static_pressures)
    kept = {k: v[3002:] for k, v in runs['passive'].channels.items()}
    assert np.array_equal(rec.result['base_accel'], kept['base_accel'])
    assert np.array_equal(rec.result['payload_accel'], kept['payload_accel'])
    assert np.array_equal(rec.result['chamber_pressure'], p0 + kept['chamber_pressure'])
    summary = analyse_table_bags(bag, None, tmp_path / 'out', values, resolution=RESOLUTION,
                                 plots=False)  # fmt: skip
    gaps = [f['message'] for f in summary['flags'] if f['kind'] == 'gaps']
    assert any('mount rr' in m and 'payload' in m for m in gaps), gaps
    assert any('do not share 2 sample(s) in 1 gap(s)' in m for m in gaps), gaps


def test_a_missing_mount_topic_is_named(table_runs, tmp_path):
    values, table, runs, bags = table_runs
    gone = _t(2, topics.BASE_ACCEL)
    bag = write_table_bag(
        tmp_path / 'three', runs['passive'], np.asarray(table.static_pressures), leave_out=gone
    )
    with pytest.raises(RecordError, match='/mount_rl/base/accel'):
        load_table_bag(bag)
    proc = run_cli('--table', '--passive', bag, '--out', tmp_path / 'o', '--no-plots')
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert '/mount_rl/base/accel' in proc.stderr


def run_cli(*args: object) -> subprocess.CompletedProcess:
    argv = [str(a) for a in args]
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli(argv)
    return subprocess.CompletedProcess(argv, code, out.getvalue(), err.getvalue())


def test_the_command_line_analyses_a_passive_and_an_active_table_bag(table_runs, tmp_path):
    values, table, runs, bags = table_runs
    out = tmp_path / 'cli'
    proc = run_cli('--table', '--passive', bags['passive'], '--active', bags['modal'],
                   '--out', out, '--resolution', RESOLUTION)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    for mode in MODE_NAMES:
        assert any(line.startswith('modal') and f' {mode} ' in line for line in
                   proc.stdout.splitlines()), proc.stdout  # fmt: skip
    assert 'warp modal (measured pressures)' in proc.stdout
    assert 'passive vs analytic' in proc.stdout
    for name in ('summary.json', 'modal_transmissibility.csv', 'mount_transmissibility.png',
                 'modal_transmissibility.png', 'warp.png'):  # fmt: skip
        assert (out / name).is_file(), name


def test_an_inactive_active_table_bag_fails_unless_allowed(table_runs, tmp_path):
    values, table, runs, bags = table_runs
    idle = write_table_bag(
        tmp_path / 'idle', runs['modal'], np.asarray(table.static_pressures), blend=0.0
    )
    args = ('--table', '--passive', bags['passive'], '--active', idle, '--no-plots',
            '--resolution', RESOLUTION)  # fmt: skip
    proc = run_cli(*args, '--out', tmp_path / 'a')
    assert proc.returncode == 2
    error = proc.stderr.strip().splitlines()[-1]
    assert 'TDC active for 0.0%' in error and '--allow-inactive' in error, proc.stderr
    assert run_cli(*args, '--out', tmp_path / 'b', '--allow-inactive').returncode == 0


@pytest.mark.parametrize(
    ('option', 'value'),
    [('--base-topic', '/base/accel2'), ('--split-by-tdc', None), ('--overlay', 'paper'),
     ('--settle', '5'), ('--jobs', '2')],
)  # fmt: skip
def test_table_refuses_the_options_it_would_not_read(table_runs, tmp_path, option, value):
    values, table, runs, bags = table_runs
    extra = [option] + ([value] if value is not None else [])
    proc = run_cli('--table', '--passive', bags['passive'], '--out', tmp_path, *extra)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert option in lines[0] and 'not used' in lines[0], lines[0]
    assert not (tmp_path / 'summary.json').exists()


def test_table_needs_a_passive_bag(tmp_path):
    proc = run_cli('--table', '--out', tmp_path)
    assert proc.returncode == 2 and '--passive' in proc.stderr


def test_the_structure_is_named_from_the_topics(table_runs):
    values, table, runs, bags = table_runs
    assert table_structure(bags['modal']) == 'modal'
    assert table_structure(bags['passive']) == 'active'  # no demands: not named


@pytest.mark.parametrize('value', ['0', 'nan', '-0.5', 'inf'])
def test_a_resolution_that_is_not_a_positive_number_is_refused(table_runs, tmp_path, value):
    values, table, runs, bags = table_runs
    proc = run_cli('--table', '--passive', bags['passive'], '--out', tmp_path, '--resolution',
                   value)  # fmt: skip
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert f'--resolution must be a number > 0, got {float(value)}' in lines[0], lines[0]


def test_the_single_mount_analysis_of_a_table_bag_points_to_table(table_runs, tmp_path):
    values, table, runs, bags = table_runs
    proc = run_cli('--passive', bags['passive'], '--out', tmp_path, '--no-plots')
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert '/base/accel, /payload/accel not found' in lines[0]
    assert lines[0].endswith('pneutdc-transmissibility --table analyses it)'), lines[0]
    # with --table, a missing mount is named, without the pointer to --table
    gone = write_table_bag(tmp_path / 'three', runs['passive'], np.asarray(table.static_pressures),
                           leave_out=_t(1, topics.PAYLOAD_ACCEL))  # fmt: skip
    proc = run_cli('--table', '--passive', gone, '--out', tmp_path / 'o', '--no-plots')
    assert '/mount_fr/payload/accel' in proc.stderr and '--table analyses' not in proc.stderr


def test_a_parameter_file_of_another_table_is_flagged(table_runs, tmp_path):
    values, table, runs, bags = table_runs
    # the bag's mounts carry 5 % more load at the front than the parameter file says
    p0 = np.asarray(table.static_pressures) * np.array([1.05, 1.05, 1.0, 1.0])
    other = write_table_bag(tmp_path / 'heavier', runs['passive'], p0)
    summary = analyse_table_bags(other, None, tmp_path / 'o', values, resolution=RESOLUTION,
                                 plots=False)  # fmt: skip
    model = [f['message'] for f in summary['flags'] if f['kind'] == 'model']
    assert len(model) == 1 and 'fl ' in model[0] and 'fr ' in model[0], model
    assert 'rl ' not in model[0] and 'not the one recorded' in model[0]
    # the bags of the parameter file's own table are not flagged
    ok = analyse_table_bags(bags['passive'], None, tmp_path / 'p', values,
                            resolution=RESOLUTION, plots=False)  # fmt: skip
    assert not [f for f in ok['flags'] if f['kind'] == 'model']


def test_a_mount_without_pressures_leaves_the_warp_out_and_says_why(table_runs, tmp_path):
    values, table, runs, bags = table_runs
    bag = write_table_bag(tmp_path / 'no_rl_pressure', runs['passive'],
                          np.asarray(table.static_pressures),
                          leave_out=_t(2, topics.CHAMBER_PRESSURE))  # fmt: skip
    proc = run_cli('--table', '--passive', bag, '--out', tmp_path / 'o', '--no-plots',
                   '--resolution', RESOLUTION)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert 'warp passive: not measured (12000 missing chamber pressure samples' in proc.stdout
    assert 'RuntimeWarning' not in proc.stderr and 'empty slice' not in proc.stderr
    summary = json.loads((tmp_path / 'o' / 'summary.json').read_text())
    assert not [f for f in summary['flags'] if f['kind'] == 'model']
