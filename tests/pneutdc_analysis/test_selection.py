"""Bag post-processing a scientist can use: curve files, windows, TDC stretches, fields, plots.

The bags here are written from known filters, so each analysis has a known answer: a
held-back bag written by rosbags' own Writer (not ours) whose payload is a known IIR filter
of the base, and a bag in which TDC is switched on and off whose passive and active stretches
have different known transmissibilities. The command line runs in this process
(:func:`pneutdc_analysis.transmissibility.cli`), which is its real code path; errors are one
line and exit status 2.
"""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path
import re
import subprocess
import warnings

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from scipy import signal

from pneutdc_analysis import bags, curves, plots, pooled, spectral
from pneutdc_analysis.bags import BagWriter, TopicSpec
from pneutdc_analysis.bags import cdr as bag_cdr
from pneutdc_analysis.live import LiveTransmissibility
from pneutdc_analysis.report import Record, analyse_transmissibility, paper_fig14
from pneutdc_analysis.transmissibility import cli
from pneutdc_common.cdr import ImuCodec, NamedVectorCodec

ROOT = Path(__file__).resolve().parents[2]
TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
FS = 1000.0
T0 = 1_760_000_000_000_000_000
MS = 1_000_000
IMU = 'sensor_msgs/msg/Imu'
JS = 'sensor_msgs/msg/JointState'
BOOL = 'std_msgs/msg/Bool'


def resonance(fn: float, zeta: float, gain: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """A base-excited mount (2 zeta wn s + wn^2) / (s^2 + 2 zeta wn s + wn^2), bilinear at FS."""
    wn = 2 * np.pi * fn
    b, a = signal.bilinear([gain * 2 * zeta * wn, gain * wn**2], [1, 2 * zeta * wn, wn**2], FS)
    return b, a


def response(ba: tuple[np.ndarray, np.ndarray], f: np.ndarray) -> np.ndarray:
    return signal.freqz(*ba, worN=f, fs=FS)[1]


def run(*args: object) -> subprocess.CompletedProcess:
    argv = [str(a) for a in args]
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli(argv)
    return subprocess.CompletedProcess(argv, code, out.getvalue(), err.getvalue())


def one_line_error(proc: subprocess.CompletedProcess) -> str:
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('pneutdc-transmissibility: error: '), lines
    assert 'Traceback' not in proc.stderr
    return lines[0]


def ros_imu(stamp_ns: int, frame: str, x: float, z: float):
    sec, nsec = divmod(stamp_ns, 1_000_000_000)
    header = T['std_msgs/msg/Header'](
        T['builtin_interfaces/msg/Time'](sec=sec, nanosec=nsec), frame
    )
    vec = T['geometry_msgs/msg/Vector3']
    quat = T['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0)
    cov = np.zeros(9)
    return T[IMU](header, quat, cov, vec(x=0.0, y=0.0, z=0.0), cov, vec(x=x, y=0.0, z=z), cov)


FILTER = resonance(4.0, 0.3)


@pytest.fixture(scope='module')
def foreign_bag(tmp_path_factory) -> Path:
    """40 s written by rosbags' Writer: base white noise in z, payload FILTER(base) in x.

    The payload's z carries unrelated noise, so only the right field gives the filter.
    """
    rng = np.random.default_rng(11)
    n = 40_000
    base = rng.standard_normal(n) * 0.01
    payload = signal.lfilter(*FILTER, base)
    other = rng.standard_normal(n) * 0.01
    path = tmp_path_factory.mktemp('foreign') / 'held_back'
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cb = w.add_connection('/rig/base_imu', IMU, typestore=TS)
        cp = w.add_connection('/rig/payload_imu', IMU, typestore=TS)
        for k in range(n):
            stamp = T0 + k * MS
            rx = stamp + 2_000_000 + (k % 7) * 1000  # received later, jittered
            w.write(cb, rx, TS.serialize_cdr(ros_imu(stamp, 'b', 0.0, base[k]), IMU))
            w.write(cp, rx + 300, TS.serialize_cdr(ros_imu(stamp, 'p', payload[k], other[k]), IMU))
    return path


def test_held_back_bag_from_another_writer_is_matched_by_the_curve_file(foreign_bag, tmp_path):
    # Must show: a bag we did not write, with a known transmissibility; the curve file gives
    # |T| and phase within 5 % / 3 deg at the frequencies checked, and opens in numpy/pandas.
    out = tmp_path / 'out'
    args = ['--active', foreign_bag, '--out', out, '--no-plots']
    args += ['--base-topic', '/rig/base_imu', '--payload-topic', '/rig/payload_imu']
    proc = run(*args, '--payload-field', 'linear_acceleration.x')
    assert proc.returncode == 0, proc.stderr
    assert 'transmissibility.csv' in proc.stdout and 'third_octave.csv' in proc.stdout
    cols, units = curves.read_curves(out / 'transmissibility.csv')
    assert units['frequency'] == 'Hz' and units['active_T_phase'] == 'deg'
    check = np.array([1.0, 2.0, 4.0, 8.0, 16.0, 40.0, 100.0])
    idx = np.searchsorted(cols['frequency'], check)
    assert np.allclose(cols['frequency'][idx], check)
    known = response(FILTER, check)
    mag = cols['active_T_mag'][idx]
    assert np.all(np.abs(mag / np.abs(known) - 1) < 0.05), (mag, np.abs(known))
    dphase = (cols['active_T_phase'][idx] - np.degrees(np.angle(known)) + 180) % 360 - 180
    assert np.all(np.abs(dphase) < 3.0), dphase
    assert np.all(cols['active_coherence'][idx] > 0.99)
    # the same numbers through pandas, by the documented column names
    import pandas as pd

    df = pd.read_csv(out / 'transmissibility.csv')
    import pneutdc_analysis.curves as curves_module

    # the module docstring names the columns
    documented = Path(curves_module.__file__).read_text()
    for column in df.columns:
        name = column.split(' [')[0].replace('active_', '<side>_')
        assert f'``{name}``' in documented, column
    assert np.array_equal(df['active_T_mag [-]'].to_numpy(), cols['active_T_mag'])
    # the cross spectrum over the base PSD is the transmissibility
    ratio = df['active_G_BX_mag [(m/s^2)^2/Hz]'] / df['active_G_BB [(m/s^2)^2/Hz]']
    assert np.allclose(ratio.to_numpy()[1:], cols['active_T_mag'][1:], rtol=1e-6)
    third = pd.read_csv(out / 'third_octave.csv')
    assert list(third.columns[:3]) == ['centre [Hz]', 'low_edge [Hz]', 'high_edge [Hz]']
    # npz: the same arrays
    run(*args, '--payload-field', 'linear_acceleration.x',
        '--format', 'npz', '--out', tmp_path / 'npz')  # fmt: skip
    arrays, units_npz = curves.read_curves(tmp_path / 'npz' / 'transmissibility.npz')
    assert units_npz == units and np.allclose(arrays['active_T_mag'], cols['active_T_mag'])


def test_the_wrong_field_does_not_give_the_filter(foreign_bag, tmp_path):
    # control case: z of the payload is unrelated noise
    args = ['--active', foreign_bag, '--out', tmp_path, '--no-plots', '--resolution', '0.5']
    args += ['--base-topic', '/rig/base_imu', '--payload-topic', '/rig/payload_imu']
    assert run(*args).returncode == 0
    cols, _ = curves.read_curves(tmp_path / 'transmissibility.csv')
    assert np.median(cols['active_coherence'][2:200]) < 0.2


def test_same_signal_as_base_and_payload_is_refused_in_one_line(foreign_bag, tmp_path):
    line = one_line_error(
        run(
            '--active',
            foreign_bag,
            '--base-topic',
            'rig/payload_imu',
            '--payload-topic',
            '/rig/payload_imu',
            '--out',
            tmp_path / 'x',
        )  # fmt: skip
    )
    assert 'base and payload are the same signal (/rig/payload_imu linear_acceleration.z)' in line
    assert not (tmp_path / 'x').exists()
    # the same topic with two fields is two signals
    proc = run('--active', foreign_bag, '--base-topic', '/rig/payload_imu', '--payload-topic',
               '/rig/payload_imu', '--payload-field', 'linear_acceleration.x', '--no-plots',
               '--resolution', '1', '--out', tmp_path / 'y')  # fmt: skip
    assert proc.returncode == 0, proc.stderr


def test_start_and_end_select_the_window_in_relative_and_absolute_time(foreign_bag, tmp_path):
    args = ['--active', foreign_bag, '--no-plots', '--resolution', '1']
    args += ['--base-topic', '/rig/base_imu', '--payload-topic', '/rig/payload_imu']
    assert run(*args, '--start', '5', '--end', '25', '--out', tmp_path / 'a').returncode == 0
    s = json.loads((tmp_path / 'a' / 'summary.json').read_text())
    assert s['data_quality']['active']['samples'] == 20_000
    assert s['selection']['active']['start'] == 5.0 and s['selection']['active']['end'] == 25.0
    assert s['analysis']['averages'] == spectral.segment_count(20_000, 1000, 500)
    stamp = T0 / 1e9 + 12.0
    proc = run(*args, '--start', f'@{stamp:.3f}', '--out', tmp_path / 'b')
    assert proc.returncode == 0, proc.stderr
    s = json.loads((tmp_path / 'b' / 'summary.json').read_text())
    assert s['data_quality']['active']['samples'] == 28_000
    assert s['selection']['active']['start_stamp'] == pytest.approx(stamp)
    for bad, text in (
        (('--start', '30', '--end', '10'), 'lies at or before --start 30'),
        (('--start', '60'), 'holds no sample; the record spans'),
        (('--end', 'soon'), '--end must be seconds from the start of the record (>= 0) or @'),
        (('--skip', '2', '--start', '3'), 'give --skip (2 s) or --start (3), not both'),
        (('--payload-field', 'position[x'), "unknown field selector 'position[x'"),
    ):
        assert text in one_line_error(run(*args, *bad, '--out', tmp_path / 'c')), bad


# ---------------------------------------------------------------------------------------------
# A bag in which TDC is switched on at 20 s and off at 40 s

PASSIVE = resonance(2.5, 0.25)
ACTIVE = resonance(0.5, 1.0, 0.2)  # 0.2 x the reference mount: 5x better isolated
SWITCH_ON, SWITCH_OFF, LENGTH, RAMP = 20.0, 40.0, 60.0, 0.1


def toggled_bag(path: Path, with_demand: bool, recorder_lag_ms: float = 3.0) -> None:
    """60 s at 1 kHz like the recorder writes them: stamps from 0 (lockstep sim time),
    receive times on the wall clock; tdc/active latched at start and on each switch."""
    rng = np.random.default_rng(5)
    n = int(LENGTH * FS)
    t = np.arange(n) / FS
    base = rng.standard_normal(n) * 0.01
    blend = np.clip((t - SWITCH_ON) / RAMP, 0, 1) * (t < SWITCH_OFF)
    blend += np.clip(1 - (t - SWITCH_OFF) / RAMP, 0, 1) * (t >= SWITCH_OFF)
    blend[t < SWITCH_ON] = 0.0
    payload = (1 - blend) * signal.lfilter(*PASSIVE, base) + blend * signal.lfilter(*ACTIVE, base)
    specs = [TopicSpec('/base/accel', IMU), TopicSpec('/payload/accel', IMU),
             TopicSpec('/tdc/active', BOOL)]  # fmt: skip
    if with_demand:
        specs.append(TopicSpec('/tdc/pressure_demand', JS))
    codecs = ImuCodec('base', 1e-10), ImuCodec('payload', 1e-10)
    demand = NamedVectorCodec('chamber', ('desired_pressure', 'blend'))
    wall = T0 + 7_000_000_000
    step = int(0.7 * MS)  # the lockstep graph runs faster than real time

    def bool_msg(on: bool) -> bytes:
        return bytes(TS.serialize_cdr(T[BOOL](data=on), BOOL))

    with BagWriter(path, specs, min_free_bytes=0) as w:
        w.write('/tdc/active', wall - 500 * MS, bool_msg(False))
        for k in range(n):
            stamp = k * MS
            rx = wall + k * step + int(recorder_lag_ms * MS)
            w.write('/base/accel', rx, codecs[0].encode(stamp, base[k]))
            w.write('/payload/accel', rx + 1000, codecs[1].encode(stamp, payload[k]))
            if with_demand:
                w.write('/tdc/pressure_demand', rx + 2000, demand.encode(stamp, (0.0, blend[k])))
            if k in (int(SWITCH_ON * FS), int(SWITCH_OFF * FS)):
                w.write('/tdc/active', rx + 5000, bool_msg(k == int(SWITCH_ON * FS)))


@pytest.fixture(scope='module')
def toggled(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp('toggled')
    out = {}
    for name, demand in (('blend', True), ('tdc_active', False)):
        toggled_bag(root / name, demand)
        out[name] = root / name
    return out


@pytest.mark.parametrize('source', ['blend', 'tdc_active'])
def test_split_by_tdc_finds_the_stretches_within_one_ramp_and_analyses_both(
    toggled, tmp_path, source
):
    # Must show: TDC toggled twice; the stretches found within one ramp time of the truth,
    # each side analysed and matching its known transmissibility.
    settle = 1.0
    proc = run(toggled[source], '--split-by-tdc', '--settle', settle, '--out', tmp_path,
               '--no-plots')  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ''
    s = json.loads((tmp_path / 'summary.json').read_text())
    expect = {
        'passive': [[0.0, SWITCH_ON], [SWITCH_OFF + RAMP + settle, LENGTH]],
        'active': [[SWITCH_ON + RAMP + settle, SWITCH_OFF]],
    }
    for side, spans in expect.items():
        got = s['selection'][side]['stretches']
        assert np.allclose(got, spans, atol=RAMP), (side, got)
        assert s['data_quality'][side]['tdc']['mixed'] is False
    assert s['data_quality']['active']['tdc']['source'] == (
        'blend' if source == 'blend' else 'tdc/active'
    )
    cols, _ = curves.read_curves(tmp_path / 'transmissibility.csv')
    f = np.array([1.0, 2.5, 5.0, 10.0, 30.0])
    idx = np.searchsorted(cols['frequency'], f)
    for side, ba in (('passive', PASSIVE), ('active', ACTIVE)):
        known = np.abs(response(ba, f))
        assert np.all(np.abs(cols[f'{side}_T_mag'][idx] / known - 1) < 0.05), side
    assert s['improvement']['rms_1.6-10Hz'] > 5
    # segments never straddle a cut: 20 s + 18.9 s of passive in 5 s segments
    assert s['passive']['averages'] == sum(
        spectral.segment_count(int(round((b - a) * FS)), 5000, 2500) for a, b in expect['passive']
    )


def test_toggled_bag_analysed_whole_as_active_warns_and_says_so_in_the_summary(toggled, tmp_path):
    # TDC active for 33 % of an "active" record: the figures are written, and exit status 2
    proc = run('--active', toggled['blend'], '--out', tmp_path / 'x', '--no-plots',
               '--resolution', '1')  # fmt: skip
    assert proc.returncode == 2
    error = [x for x in proc.stderr.splitlines() if 'error:' in x]
    assert len(error) == 1 and 'TDC active for 33.5% of the analysed time' in error[0], error
    assert '--allow-inactive' in error[0]
    assert (tmp_path / 'x' / 'summary.json').exists()
    proc = run('--active', toggled['blend'], '--out', tmp_path, '--no-plots', '--resolution', '1',
               '--allow-inactive')  # fmt: skip
    assert proc.returncode == 0
    warning = [x for x in proc.stderr.splitlines() if 'warning:' in x]
    assert len(warning) == 3, proc.stderr
    assert 'TDC active for 33.5% of the analysed time (< 95%, from blend)' in warning[1]
    assert 'active: coherence down to 0.488 in 1.6-10 Hz (< 0.5)' in warning[2]
    assert 'TDC was switched 2 time(s)' in warning[0] and '--split-by-tdc' in warning[0]
    assert 'on or ramping for 33% of it' in warning[0]  # 20.1 s of 60 s
    s = json.loads((tmp_path / 'summary.json').read_text())
    assert s['data_quality']['active']['tdc']['mixed'] is True
    assert s['warnings'] == [w.split('warning: ', 1)[1] for w in warning]
    assert [f['kind'] for f in s['flags']] == ['inactive', 'low_coherence']
    # --strict: any flag is exit 2
    proc = run('--active', toggled['blend'], '--out', tmp_path / 's', '--no-plots',
               '--resolution', '1', '--allow-inactive', '--strict')  # fmt: skip
    assert proc.returncode == 2
    assert '--strict: the figures are flagged (inactive, low_coherence)' in proc.stderr
    # a window inside the active stretch is clean
    proc = run('--active', toggled['blend'], '--start', '22', '--end', '39', '--out',
               tmp_path / 'w', '--no-plots', '--resolution', '1')  # fmt: skip
    assert proc.returncode == 0 and proc.stderr == ''
    # one bag without --passive/--active takes its side from its TDC state
    proc = run(toggled['blend'], '--end', '19', '--out', tmp_path / 'p', '--no-plots',
               '--resolution', '1')  # fmt: skip
    s = json.loads((tmp_path / 'p' / 'summary.json').read_text())
    assert proc.returncode == 0 and list(s['bags']) == ['passive'] and s['warnings'] == []


def test_split_by_tdc_without_tdc_state_is_an_error(foreign_bag, tmp_path):
    line = one_line_error(run('--active', foreign_bag, '--split-by-tdc', '--out', tmp_path,
                              '--base-topic', '/rig/base_imu', '--payload-topic',
                              '/rig/payload_imu'))  # fmt: skip
    assert 'has neither /tdc/pressure_demand nor /tdc/active: cannot split it by TDC' in line


# ---------------------------------------------------------------------------------------------
# Selectors, pooled segments, plots


def _decode(msgs: list, msgtype: str, selector: str):
    raws = [bytes(TS.serialize_cdr(m, msgtype)) for m in msgs]
    blob = b''.join(raws) + bytes(64)
    lengths = np.array([len(r) for r in raws])
    return bag_cdr.decode(
        np.frombuffer(blob, np.uint8), np.cumsum(lengths) - lengths, lengths,
        bag_cdr.parse_selector(selector), TS.deserialize_cdr, str,
    )  # fmt: skip


def test_new_selectors_read_what_rosbags_deserialises():
    dim = T['std_msgs/msg/MultiArrayDimension']
    arr = T['std_msgs/msg/Float64MultiArray']
    lay = T['std_msgs/msg/MultiArrayLayout']
    msgs = [arr(lay([dim('scan', 3, 3)], 0), np.array([1.0, 2.0, 3.0 + k])) for k in range(5)]
    msgs.append(arr(lay([], 0), np.array([7.0])))  # another layout: slow path, no element 2
    got = _decode(msgs, 'std_msgs/msg/Float64MultiArray', 'data[2]')
    assert np.array_equal(got.values, [3, 4, 5, 6, 7, np.nan], equal_nan=True)
    assert got.stamp_ns is None
    hdr = T['std_msgs/msg/Header'](T['builtin_interfaces/msg/Time'](sec=1, nanosec=5), 'f')
    js = [T[JS](hdr, ['a', 'b'], np.array([k, 10.0 + k]), np.zeros(2), np.zeros(2))
          for k in range(3)]  # fmt: skip
    assert _decode(js, JS, 'position[1]').values.tolist() == [10.0, 11.0, 12.0]
    assert _decode(js, JS, 'position[b]').values.tolist() == [10.0, 11.0, 12.0]
    b = [T[BOOL](data=v) for v in (True, False, True)]
    assert _decode(b, BOOL, 'bool').values.tolist() == [1.0, 0.0, 1.0]
    kv, st = T['diagnostic_msgs/msg/KeyValue'], T['diagnostic_msgs/msg/DiagnosticStatus']
    diag = T['diagnostic_msgs/msg/DiagnosticArray'](
        hdr, [st(0, '/ns/tdc_controller: tdc', 'on', 'x', [kv('gain', '35000.0')])]
    )
    got = _decode([diag], 'diagnostic_msgs/msg/DiagnosticArray', 'diagnostic:tdc:gain')
    assert got.values.tolist() == [35000.0] and got.stamp_ns.tolist() == [1_000_000_005]
    imu = [ros_imu(k, 'x', 0.5 + k, -1.0) for k in range(3)]
    assert _decode(imu, IMU, 'linear_acceleration.x').values.tolist() == [0.5, 1.5, 2.5]


def test_running_and_pooled_segments_equal_scipy_on_the_whole_record():
    rng = np.random.default_rng(3)
    x = rng.standard_normal(23_456)
    y = signal.lfilter(*PASSIVE, x) + 0.01 * rng.standard_normal(x.size)
    whole = spectral.frf_h1(x, y, FS, resolution=0.5)
    run_ = pooled.RunningTransmissibility(FS, 0.5)
    k = 0
    for size in rng.integers(1, 3000, 200):
        run_.add(x[k : k + size], y[k : k + size])
        k += size
        if k >= x.size:
            break
    got = run_.result()
    assert got.averages == whole.averages
    for field in ('input_psd', 'output_psd', 'cross_psd', 'coherence', 'response'):
        assert np.allclose(getattr(got, field), getattr(whole, field), rtol=1e-10), field
    # two stretches pooled = the segment-weighted mean of the two estimates
    a, b = (
        spectral.frf_h1(x[:9000], y[:9000], FS, 0.5),
        spectral.frf_h1(x[12000:], y[12000:], FS, 0.5),
    )
    both = pooled.pooled_transmissibility(x, y, FS, [(0, 9000), (12000, x.size)], resolution=0.5)
    mean = (a.cross_psd * a.averages + b.cross_psd * b.averages) / (a.averages + b.averages)
    assert both.averages == a.averages + b.averages and np.allclose(both.cross_psd, mean)
    with pytest.raises(Exception, match='longest 1500 samples'):
        pooled.pooled_transmissibility(x, y, FS, [(0, 1500)], resolution=0.5)


def test_live_core_band_rms_equals_the_offline_analysis_and_restarts_at_a_switch():
    rng = np.random.default_rng(9)
    n = 31_000
    x = rng.standard_normal(n)
    y = signal.lfilter(*PASSIVE, x)
    live = LiveTransmissibility(FS, 0.5, publish_period=10.0, restart_after=1.0)
    live.set_tdc(False)
    published = []
    order = rng.permutation(n)  # payload samples arrive in bursts, out of order within them
    for k0 in range(0, n, 700):
        for k in range(k0, min(n, k0 + 700)):
            live.add_base(k * MS, x[k])
        for k in sorted(order[(order >= k0) & (order < k0 + 700)]):
            live.add_payload(int(k) * MS, y[k])
        published += live.step()
    assert [p.values['last_stamp_s'] for p in published] == pytest.approx([9.999, 19.999, 29.999])
    offline = spectral.frf_h1(x[:30_000], y[:30_000], FS, resolution=0.5)
    last = published[-1].values
    assert last['averages'] == offline.averages
    assert last['rms_1.6-10Hz'] == pytest.approx(spectral.band_rms(offline, 1.6, 10.0), rel=1e-9)
    assert published[-1].curves.shape[0] == 4
    live.set_tdc(True)  # a switch: the average starts again 1 s later
    for k in range(n, n + 12_000):
        live.add_base(k * MS, x[k - n])
        live.add_payload(k * MS, 0.1 * x[k - n])
    after = live.step()
    assert after and after[0].values['tdc'] == 'on' and after[0].values['switches'] == 1
    assert after[0].values['first_stamp_s'] >= (n - 1 + 1000) * 1e-3 - 1e-9
    assert after[0].values['rms_1.6-10Hz'] == pytest.approx(0.1, rel=1e-6)


def test_live_core_counts_an_unpaired_sample_in_the_average_only_when_it_falls_inside():
    # Catches a sample that came before the other topic's first (its subscription matched
    # later) reported as a hole in the average, a hole inside the average not reported, and
    # the count not restarted with the average at a switch.
    live = LiveTransmissibility(FS, 0.5, publish_period=5.0, restart_after=1.0)
    live.set_tdc(True)
    live.add_base(0, 0.0)  # the payload stream starts one sample later
    for k in range(1, 6_000):
        live.add_base(k * MS, float(k % 7))
        if k != 3_000:  # and loses one sample inside the average
            live.add_payload(k * MS, float(k % 5))
    status = live.step()[-1].values
    assert (status['dropped_samples'], status['dropped_samples_total']) == (1, 2)
    live.set_tdc(False)
    assert live.status().values['dropped_samples'] == 0
    assert live.status().values['dropped_samples_total'] == 2


def _frf(coherence: np.ndarray) -> spectral.FrequencyResponse:
    f = np.arange(coherence.size) * 0.5
    frf = spectral.FrequencyResponse.from_arrays(f, np.ones(f.size), coherence)
    import dataclasses

    return dataclasses.replace(frf, averages=20, resolution=0.5)


def test_shading_is_drawn_exactly_where_the_measured_coherence_is_low():
    coh = np.ones(201)
    coh[[2, 3, 4, 30, 150]] = [0.2, 0.5, 0.85, 0.1, 0.89]
    frf = _frf(coh)
    spans = plots.low_coherence_spans({'a': frf}, 0.9, (0.5, 100.0))
    assert spans == [(0.75, 2.25), (14.75, 15.25), (74.75, 75.25)]
    fig = plots.draw_transmissibility({'a': frf}, coherence_threshold=0.9)
    for ax in fig.axes:  # every panel shades the same spans, and nothing else
        shaded = sorted(
            (round(p.get_x(), 9), round(p.get_x() + p.get_width(), 9))
            for p in ax.patches
            if p.get_facecolor()[:3] == pytest.approx((0.88, 0.88, 0.88), abs=1e-3)
        )
        assert shaded == spans
    assert plots.low_coherence_spans({'a': frf}, 0.05, (0.5, 100.0)) == []


def test_third_octave_draws_the_criterion_the_summary_reports(tmp_path):
    rng = np.random.default_rng(2)
    base = rng.standard_normal(60_000) * 2e-3
    rec = Record(base, 0.01 * signal.lfilter(*PASSIVE, base), FS)
    analysis = analyse_transmissibility(None, rec, resolution=0.5)
    met = [v['criterion_met'] for v in analysis.summary['third_octave'].values()]
    fig, drawn = plots.draw_third_octave(analysis.third_octave, required=[m for m in met if m])
    assert all(m in drawn for m in met if m), (met, drawn)
    low, high = fig.axes[0].get_ylim()
    from pneutdc_plant.criteria import CRITERIA

    inside = [n for n, c in CRITERIA.items() if low <= c.velocity * 1e6 <= high]
    assert drawn == inside  # every criterion in the axes, and only those


def test_paper_data_states_its_source_and_the_text_values():
    rows = paper_fig14()
    assert {(r['side'], r['frequency_high'], r['T_mag']) for r in rows} >= {
        ('passive', 10.0, 1.95), ('active', 10.0, 0.21), ('passive', 100.0, 0.58),
        ('active', 100.0, 0.07),
    }  # fmt: skip
    assert all('Shin & Kim' in r['source'] and 'Section 3.3' in r['source'] for r in rows)


def test_list_of_a_finished_single_mcap_from_another_writer_does_not_warn(foreign_bag):
    (single,) = foreign_bag.glob('*.mcap')
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        infos = bags.list_topics(single)
    assert {t.name: t.count for t in infos} == {
        '/rig/base_imu': 40_000,
        '/rig/payload_imu': 40_000,
    }
    proc = run('--list', single)
    assert proc.returncode == 0 and proc.stderr == ''


def test_many_bags_in_parallel_one_row_each_sorted_by_time_and_a_trend(toggled, tmp_path):
    week = tmp_path / 'week'
    week.mkdir()
    for k, wall in enumerate((3, 1, 2)):  # recorded in another order than named
        bag = week / f'run{k}'
        with BagWriter(bag, [TopicSpec('/base/accel', IMU), TopicSpec('/payload/accel', IMU)],
                       min_free_bytes=0) as w:  # fmt: skip
            rng = np.random.default_rng(k)
            b = rng.standard_normal(12_000) * 0.01
            p = (k + 1) * 0.1 * b
            ci, cp = ImuCodec('b', 0.0), ImuCodec('p', 0.0)
            for i in range(b.size):
                rx = T0 + wall * 3600 * 10**9 + i * MS
                w.write('/base/accel', rx, ci.encode(i * MS, b[i]))
                w.write('/payload/accel', rx, cp.encode(i * MS, p[i]))
    (week / 'broken').mkdir()
    (week / 'broken' / 'x.mcap').write_bytes(b'not an mcap file')
    out = tmp_path / 'out'
    proc = run(week, '--jobs', '2', '--resolution', '1', '--out', out)
    assert proc.returncode == 2  # one bag failed; the others were analysed
    errors = [x for x in proc.stderr.splitlines() if 'broken' in x]
    assert len(errors) == 1 and 'x.mcap' in errors[0]
    import pandas as pd

    runs = pd.read_csv(out / 'runs.csv')
    assert len(runs) == 4
    good = runs[runs['error'].isna()]
    assert [Path(b).name for b in good['bag']] == ['run1', 'run2', 'run0']  # by recording time
    assert good['active_rms_1.6-10Hz [-]'].to_numpy() == pytest.approx([0.2, 0.3, 0.1], rel=1e-6)
    assert (out / 'trend.png').stat().st_size > 5000
    for d in good['out_dir']:
        assert (Path(d) / 'summary.json').exists() and (Path(d) / 'transmissibility.csv').exists()
        assert not (Path(d) / 'transmissibility.png').exists()  # per-bag plots: --bag-plots
    # a bag named twice is analysed once, and that is said (it was dropped without a word)
    proc = run(week / 'run1', week / 'run1', '--resolution', '1', '--out', tmp_path / 'twice')
    assert proc.returncode == 0, proc.stderr
    assert f'note: named more than once, analysed once: {week / "run1"}' in proc.stderr


def test_every_bag_summary_key_is_documented(toggled, tmp_path):
    proc = run(toggled['blend'], '--split-by-tdc', '--resolution', '1', '--out', tmp_path,
               '--overlay', 'paper', '--overlay', 'reference')  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((tmp_path / 'summary.json').read_text())
    doc = (ROOT / 'docs' / 'reproduction.md').read_text()
    documented = set(re.findall(r'`([A-Za-z0-9_.\-<>]+)`', doc))

    def keys(obj, prefix=''):
        out = set()
        if isinstance(obj, dict):
            for k, v in obj.items():
                name = prefix + k
                out.add(name)
                if k not in ('parameters', 'paper', 'third_octave', 'messages', 'bags'):
                    out |= keys(v, name + '.')
        return out

    generic = {re.sub(r'^(selection|data_quality)\.(passive|active)', r'\1.<side>', k)
               for k in keys(summary)}  # fmt: skip
    missing = sorted(k for k in generic if k not in documented)
    assert not missing, missing
    for name in summary['files']:
        assert (tmp_path / name).exists(), name


def test_split_by_tdc_with_one_side_too_short_is_a_flag_and_strict_fails(toggled, tmp_path):
    # the active stretch, 20-40 s, less 15 s of settling: 5 s, short of one 6 s segment; the
    # passive side (0-20 s: 5 averages) is analysed, the active one is not, and --strict
    # exits 2 (it exited 0)
    args = (toggled['blend'], '--split-by-tdc', '--settle', '15', '--resolution', '0.16667',
            '--no-plots')  # fmt: skip
    proc = run(*args, '--out', tmp_path / 'a')
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((tmp_path / 'a' / 'summary.json').read_text())
    assert 'passive' in summary and 'active' not in summary
    assert 'no active stretch holds one 6 s segment' in summary['not_analysed']['active']
    assert [f['kind'] for f in summary['flags']] == ['not_analysed']
    assert 'the active side is not analysed' in proc.stderr
    proc = run(*args, '--out', tmp_path / 'b', '--strict')
    assert (
        proc.returncode == 2 and '--strict: the figures are flagged (not_analysed)' in proc.stderr
    )
