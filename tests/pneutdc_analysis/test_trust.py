"""pneutdc_analysis.trust: the flags that say when a figure cannot be taken as it is.

The bags are written with rosbags (a writer that is not ours) and with the project's
BagWriter; the analysis runs through its command line, whose exit status is the verdict.
"""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from scipy import signal

from pneutdc_analysis.bags import BagWriter, TopicSpec
from pneutdc_analysis.transmissibility import cli
from pneutdc_analysis.trust import (
    ABSURD_ACCEL,
    MIN_ACTIVE_SHARE,
    MIN_AVERAGES,
    record_flags,
    summary_flags,
    trips_in_bag,
)
from pneutdc_common.cdr import ImuCodec

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
DIAG = 'diagnostic_msgs/msg/DiagnosticArray'
IMU = 'sensor_msgs/msg/Imu'
S = 1_000_000_000
MS = 1_000_000


def status(name: str, fault: str, level: int = 0):
    kv = T['diagnostic_msgs/msg/KeyValue']
    return T['diagnostic_msgs/msg/DiagnosticStatus'](
        level=level,
        name=name,
        message=fault or 'OK',
        hardware_id='',
        values=[kv(key='enabled', value='True'), kv(key='fault', value=fault or 'None')],
    )


def diag_bag(path: Path, reports: list[tuple[float, str, str]]) -> Path:
    """A bag of /diagnostics only: (time [s], status name, fault) per report."""
    header = T['std_msgs/msg/Header']
    stamp = T['builtin_interfaces/msg/Time']
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection('/diagnostics', DIAG, typestore=TS)
        for t, name, fault in reports:
            msg = T[DIAG](
                header=header(stamp=stamp(sec=int(t), nanosec=0), frame_id=''),
                status=[status(name, fault, 2 if fault else 0)],
            )
            w.write(conn, int((100 + t) * S), TS.serialize_cdr(msg, DIAG))
    return path


def test_each_new_fault_of_a_node_is_one_trip_with_its_time(tmp_path):
    bag = diag_bag(
        tmp_path / 'd',
        [
            (0.0, '/tdc_controller: tdc', ''),
            (1.0, '/tdc_controller: tdc', ''),
            (2.5, '/tdc_controller: tdc', 'divergence: 3 samples'),
            (3.5, '/tdc_controller: tdc', 'divergence: 3 samples'),  # the same, reported again
            (4.0, '/actuator_compensator: compensator', 'tdc/pressure_demand stale'),
            (5.0, '/tdc_controller: tdc', ''),  # re-enabled
            (6.0, '/tdc_controller: tdc', 'divergence: 3 samples'),  # tripped again
        ],
    )
    trips = trips_in_bag(bag)
    assert [(t.time, t.node, t.cause) for t in trips] == [
        (2.5, '/tdc_controller', 'divergence: 3 samples'),
        (4.0, '/actuator_compensator', 'tdc/pressure_demand stale'),
        (6.0, '/tdc_controller', 'divergence: 3 samples'),
    ]


def test_a_bag_without_diagnostics_has_no_trips_and_an_unreadable_one_unknown(tmp_path):
    bag = tmp_path / 'imu'
    with BagWriter(bag, [TopicSpec('/base/accel', IMU)], min_free_bytes=0) as w:
        w.write('/base/accel', S, ImuCodec('b', 0.0).encode(0, 0.1))
    assert trips_in_bag(bag) == []
    (tmp_path / 'junk').mkdir()
    (tmp_path / 'junk' / 'x.mcap').write_bytes(b'not a bag')
    assert trips_in_bag(tmp_path / 'junk') is None


def test_absurd_and_non_finite_samples_are_flagged_by_side_and_stream():
    base = np.zeros(100)
    payload = np.zeros(100)
    assert record_flags('active', base, payload) == []
    payload[3] = 1e300
    base[[5, 6]] = np.nan
    flags = record_flags('active', base, payload)
    assert [f.kind for f in flags] == ['absurd', 'absurd']
    assert flags[0].message.startswith('active: 2 base sample(s) non-finite or beyond')
    assert '1 payload sample(s)' in flags[1].message
    payload[3] = ABSURD_ACCEL  # at the limit: plausible
    base[[5, 6]] = 0.0
    assert record_flags('active', base, payload) == []


def summary(
    share=1.0, coherence=0.9, gaps=0, trips=(), rms=0.1, conflicting=0, averages=20, skipped=None
) -> dict:
    """A summary as ``pneutdc-transmissibility`` writes it (``data_quality.<side>.<stream>``)."""
    q = {
        'tdc': {'on_fraction': share, 'source': 'blend'},
        'base': {'gaps': 0, 'duplicates': 0, 'conflicting': 0},
        'payload': {'gaps': gaps, 'duplicates': conflicting, 'conflicting': conflicting},
        'trips': list(trips),
    }
    figures = {'min_coherence_1.6-10Hz': coherence, 'rms_1.6-10Hz': rms, 'averages': averages}
    out = {'active': figures, 'passive': dict(figures), 'data_quality': {'active': q}}
    if skipped is not None:  # --split-by-tdc: that side had no stretch long enough
        del out[skipped]
        out['not_analysed'] = {skipped: f'bag b: no {skipped} stretch ...'}
    return out


@pytest.mark.parametrize(
    ('kwargs', 'kinds'),
    [
        ({}, []),
        ({'share': MIN_ACTIVE_SHARE}, []),  # at the limit: active enough
        ({'share': MIN_ACTIVE_SHARE - 0.001}, ['inactive']),
        ({'coherence': 0.5}, []),
        ({'coherence': 0.499}, ['low_coherence', 'low_coherence']),  # both sides
        ({'gaps': 1}, ['gaps']),
        ({'conflicting': 1}, ['gaps', 'two_sources']),  # a duplicate, and not a repeat
        ({'trips': [{'time': 1.0, 'node': '/tdc', 'cause': 'x'}]}, ['trips']),
        ({'rms': float('inf')}, ['absurd', 'absurd']),
        ({'averages': MIN_AVERAGES}, []),
        ({'averages': MIN_AVERAGES - 1}, ['few_averages', 'few_averages']),  # (1: coherence 1)
        ({'skipped': 'passive'}, ['not_analysed']),  # --strict then exits 2, not 0
    ],
)
def test_summary_flags_at_their_limits(kwargs, kinds):
    assert [f.kind for f in summary_flags(summary(**kwargs))] == kinds


def run(*args: object) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        code = cli([str(a) for a in args])
    return code, err.getvalue()


def mount_record(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """60 s at 1 kHz of floor acceleration and a known mount's table (3 Hz, zeta 0.3)."""
    base = np.random.default_rng(seed).standard_normal(60_000) * 0.01
    wn = 2 * np.pi * 3.0
    b, a = signal.bilinear([0.6 * wn, wn**2], [1, 0.6 * wn, wn**2], 1000.0)
    return base, signal.lfilter(b, a, base)


@pytest.fixture(scope='module')
def spiked(tmp_path_factory) -> Path:
    """60 s of a known mount with one 1e300 sample in the table's acceleration."""
    path = tmp_path_factory.mktemp('trust') / 'spiked'
    base, payload = mount_record(3)
    payload[30_000] = 1e300
    ci, cp = ImuCodec('b', 0.0), ImuCodec('p', 0.0)
    specs = [TopicSpec('/base/accel', IMU), TopicSpec('/payload/accel', IMU)]
    with BagWriter(path, specs, min_free_bytes=0) as w:
        for k in range(base.size):
            w.write('/base/accel', S + k * MS, ci.encode(k * MS, base[k]))
            w.write('/payload/accel', S + k * MS + 1000, cp.encode(k * MS, payload[k]))
    return path


def test_a_1e300_sample_is_flagged_and_strict_makes_it_exit_2(spiked, tmp_path):
    code, err = run('--passive', spiked, '--out', tmp_path / 'a', '--no-plots')
    assert code == 0  # written, with the warning
    assert '1 payload sample(s) non-finite or beyond 1000 m/s^2' in err
    s = json.loads((tmp_path / 'a' / 'summary.json').read_text())
    assert 'absurd' in {f['kind'] for f in s['flags']}
    assert s['data_quality']['passive']['trips'] == []
    code, err = run('--passive', spiked, '--out', tmp_path / 'b', '--no-plots', '--strict')
    assert code == 2 and 'error: --strict: the figures are flagged (absurd' in err


@pytest.fixture(scope='module')
def mixed(tmp_path_factory) -> Path:
    """60 s of a known mount; a second publisher on the table's topic for 5 s, a 5 s gap."""
    path = tmp_path_factory.mktemp('trust') / 'mixed'
    base, payload = mount_record(4)
    ci, cp = ImuCodec('b', 0.0), ImuCodec('p', 0.0)
    specs = [TopicSpec('/base/accel', IMU), TopicSpec('/payload/accel', IMU)]
    with BagWriter(path, specs, min_free_bytes=0) as w:
        for k in range(base.size):
            if 40_000 <= k < 45_000:
                continue  # both streams silent for 5 s
            w.write('/base/accel', S + k * MS, ci.encode(k * MS, base[k]))
            w.write('/payload/accel', S + k * MS + 1000, cp.encode(k * MS, payload[k]))
            if 20_000 <= k < 25_000:  # a second graph's table, on the same stamps
                w.write('/payload/accel', S + k * MS + 2000, cp.encode(k * MS, -payload[k]))
    return path


def test_two_sources_on_one_topic_and_a_gap_are_flagged_from_a_real_bag(mixed, tmp_path):
    code, err = run('--passive', mixed, '--out', tmp_path / 'a', '--no-plots')
    assert code == 0, err
    s = json.loads((tmp_path / 'a' / 'summary.json').read_text())
    q = s['data_quality']['passive']
    assert (q['payload']['duplicates'], q['payload']['conflicting']) == (5000, 5000)
    assert (q['base']['gaps'], q['base']['missing'], q['base']['conflicting']) == (1, 5000, 0)
    kinds = [f['kind'] for f in s['flags']]
    assert kinds.count('two_sources') == 1 and 'gaps' in kinds, kinds
    assert 'passive: 5000 payload sample(s) share a stamp with a different value' in err
    assert 'passive: the base record has 1 gaps, 5000 missing' in err
    code, err = run('--passive', mixed, '--out', tmp_path / 'b', '--no-plots', '--strict')
    assert code == 2 and 'two_sources' in err


def test_a_repeated_message_is_a_duplicate_not_a_second_source():
    from pneutdc_analysis.alignment import align
    from pneutdc_analysis.bags import Series

    t = np.arange(10) * MS
    v = np.arange(10.0)
    tr, vr = np.insert(t, 3, t[3]), np.insert(v, 3, v[3])  # the same message twice
    tc, vc = np.insert(t, 3, t[3]), np.insert(v, 3, 99.0)  # another source's value
    ref = Series('/b', IMU, v, t)
    q = align(ref, Series('/p', IMU, vr, tr), 1e-3).payload_quality
    assert (q.duplicates, q.conflicting) == (1, 0)
    q = align(ref, Series('/p', IMU, vc, tc), 1e-3).payload_quality
    assert (q.duplicates, q.conflicting) == (1, 1)
    twice = np.insert(np.insert(t, 3, t[3]), 8, t[7])  # two repeats, the second after the first
    q = align(ref, Series('/p', IMU, np.interp(twice, t, v), twice), 1e-3).payload_quality
    assert (q.duplicates, q.conflicting) == (2, 0)
    nan = np.insert(np.where(t == t[3], np.nan, v), 3, np.nan)  # NaN twice: a repeat
    assert align(ref, Series('/p', IMU, nan, tr), 1e-3).payload_quality.conflicting == 0
    # Catches a NaN against a number taken for a repeat (only NaN against NaN is one).
    half = np.insert(v, 3, np.nan)  # a NaN where the kept sample has a number
    assert align(ref, Series('/p', IMU, half, tr), 1e-3).payload_quality.conflicting == 1
    # Catches the base stream's conflicts left out of its accounting.
    q = align(Series('/b', IMU, vc, tc), Series('/p', IMU, v, t), 1e-3).base_quality
    assert (q.duplicates, q.conflicting) == (1, 1)
