"""Bag writing, crash recovery, fast reading and alignment (pneutdc_analysis.bags)."""

from __future__ import annotations

import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import warnings

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from ruamel.yaml import YAML

from pneutdc_analysis.alignment import align
from pneutdc_analysis.bags import (
    BagRecoveredWarning,
    BagWriter,
    QosSpec,
    Series,
    TopicSpec,
    list_topics,
    read_series,
    recover,
    recover_with_report,
)
from pneutdc_analysis.bags import cdr as bag_cdr
from pneutdc_analysis.bags import storage_mcap as bag_mcap
from pneutdc_common import cdr as common_cdr
from pneutdc_common.errors import ConfigurationError, ParameterError, RecordError
from pneutdc_common.topics import STATE_NAMES

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
FIXTURE = Path(__file__).parent / 'fixtures' / 'bagel_fluidpressure_mcap'
IMU = 'sensor_msgs/msg/Imu'
FP = 'sensor_msgs/msg/FluidPressure'
F64 = 'std_msgs/msg/Float64'
JS = 'sensor_msgs/msg/JointState'
T0 = 1_760_000_000_000_000_000
SPECIAL = [np.nan, np.inf, -np.inf, -0.0, 5e-324, 1.7976931348623157e308, -1.5e-300]
STORAGES = ['mcap', 'sqlite3']


# ---------------------------------------------------------------------------------------------
# helpers


def header(stamp_ns: int, frame_id: str):
    sec, nsec = divmod(stamp_ns, 1_000_000_000)
    stamp = T['builtin_interfaces/msg/Time'](sec=sec, nanosec=nsec)
    return T['std_msgs/msg/Header'](stamp=stamp, frame_id=frame_id)


def imu(stamp_ns: int, frame_id: str, z: float, x: float = 0.25, y: float = -0.5):
    vec = T['geometry_msgs/msg/Vector3']
    quat = T['geometry_msgs/msg/Quaternion'](x=0.1, y=0.2, z=0.3, w=0.9)
    cov = np.arange(9.0)
    return T[IMU](
        header(stamp_ns, frame_id), quat, cov, vec(x=1.0, y=2.0, z=3.0), cov,
        vec(x=x, y=y, z=z), cov,
    )  # fmt: skip


def pressure(stamp_ns: int, frame_id: str, p: float):
    return T[FP](header(stamp_ns, frame_id), p, 4.0)


def float64(v: float):
    return T[F64](v)


def joints(stamp_ns: int, frame_id: str, names: list[str], position: list[float]):
    n = len(names)
    return T[JS](header(stamp_ns, frame_id), names, np.asarray(position), np.zeros(n), np.ones(n))


def cdr(msg) -> bytes:
    return bytes(TS.serialize_cdr(msg, msg.__msgtype__))


def bits(a) -> np.ndarray:
    return np.asarray(a, dtype=np.float64).view(np.uint64)


def write_float_bag(path: Path, n: int, storage: str = 'mcap', flush_every: int = 100) -> None:
    """A finished bag with /x (Float64 = index) and /p (FluidPressure), many small chunks."""
    specs = [TopicSpec('/x', F64), TopicSpec('/p', FP)]
    with BagWriter(path, specs, storage=storage, flush_period=60.0) as w:
        for i in range(n):
            t = T0 + i * 1_000_000
            w.write('/x', t, cdr(float64(float(i))))
            w.write('/p', t + 1000, cdr(pressure(t, 'chamber', 1e5 + i)))
            if (i + 1) % flush_every == 0:
                w.flush()


def anyreader_count(path: Path) -> dict[str, int]:
    with AnyReader([path], default_typestore=TS) as reader:
        counts: dict[str, int] = {}
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
        return counts


# ---------------------------------------------------------------------------------------------
# CDR fast path against rosbags' deserialiser


def _decode_all(raws: list[bytes], selector: str, pad: int = 3):
    """Concatenate messages at odd offsets, decode them with bag_cdr."""
    blob = bytearray()
    starts, lengths = [], []
    for raw in raws:
        blob += b'\xaa' * pad  # misalign every message on purpose
        starts.append(len(blob))
        lengths.append(len(raw))
        blob += raw
    blob += bytes(64)
    return bag_cdr.decode(
        np.frombuffer(bytes(blob), dtype=np.uint8),
        np.asarray(starts),
        np.asarray(lengths),
        bag_cdr.parse_selector(selector),
        TS.deserialize_cdr,
        lambda i: f'message {i}',
    )


@pytest.mark.parametrize('names', [('desired_pressure', 'blend'), STATE_NAMES, ('a',)])
def test_named_vector_is_read_by_rosbags_deserialiser(names):
    # rosbags 0.11.9 cannot read a JointState with empty velocity/effort as rclpy writes it
    # ("CDR message size mismatch"); ours, with equal-length NaN sequences, it reads.
    values = tuple(float(i) - 0.25 for i in range(len(names)))
    raw = common_cdr.NamedVectorCodec('chamber', names).encode(1_797_000_000_123_456_789, values)
    msg = TS.deserialize_cdr(raw, 'sensor_msgs/msg/JointState')
    assert list(msg.name) == list(names) and tuple(msg.position) == values
    assert msg.header.stamp.sec == 1_797_000_000 and msg.header.stamp.nanosec == 123_456_789
    assert msg.velocity.size == msg.effort.size == len(names)
    assert np.isnan(msg.velocity).all() and np.isnan(msg.effort).all()


def test_cdr_offsets_match_rosbags_deserializer_for_frame_ids_of_all_lengths():
    rng = np.random.default_rng(7)
    frame_ids = ['x' * k for k in range(18)] + ['base_link', 'ä/ü']
    values = np.concatenate([rng.standard_normal(len(frame_ids) - len(SPECIAL)), SPECIAL])
    stamps = [T0 + int(k) for k in rng.integers(0, 10**12, len(frame_ids))]
    names = ['valve', 'lift', 'a_long_joint_name', 'z']
    cases = {
        'imu.x': [imu(s, f, 9.0, x=v) for s, f, v in zip(stamps, frame_ids, values, strict=True)],
        'imu.y': [imu(s, f, 9.0, y=v) for s, f, v in zip(stamps, frame_ids, values, strict=True)],
        'imu.z': [imu(s, f, v) for s, f, v in zip(stamps, frame_ids, values, strict=True)],
        'fluid_pressure': [
            pressure(s, f, v) for s, f, v in zip(stamps, frame_ids, values, strict=True)
        ],
        'float64': [float64(v) for v in values],
        'joint:lift': [
            joints(s, f, names, [0.5, v, -1.0, 2.0])
            for s, f, v in zip(stamps, frame_ids, values, strict=True)
        ],
    }
    for selector, msgs in cases.items():
        raws = [cdr(m) for m in msgs]
        got = _decode_all(raws, selector)
        assert got.fallback == 0, selector  # every message went through the fast path
        sel = bag_cdr.parse_selector(selector)
        want = [sel.value_of(TS.deserialize_cdr(r, sel.msgtype)) for r in raws]
        assert np.array_equal(bits(got.values), bits(want)), selector
        assert np.array_equal(bits(got.values), bits(values)), selector
        if selector == 'float64':
            assert got.stamp_ns is None
        else:
            assert got.stamp_ns.tolist() == stamps, selector


def test_cdr_unexpected_messages_take_the_rosbags_path_with_the_same_result():
    # big-endian CDR, and joint lists that differ from message to message
    msgs = [imu(T0 + k, 'f' * k, float(k)) for k in range(3)]
    big = [bytes(TS.serialize_cdr(m, IMU, little_endian=False)) for m in msgs]
    got = _decode_all(big, 'imu.z')
    assert got.fallback == 3
    assert got.values.tolist() == [0.0, 1.0, 2.0]
    assert got.stamp_ns.tolist() == [T0, T0 + 1, T0 + 2]
    msgs = [
        joints(T0, 'a', ['lift', 'b'], [1.0, 2.0]),
        joints(T0 + 1, 'a', ['b', 'lift'], [3.0, 4.0]),
        joints(T0 + 2, 'a', ['b'], [5.0]),  # joint absent: NaN
        joints(T0 + 3, 'a', ['lift', 'b'], [6.0]),
        joints(T0 + 4, 'a', ['lift'], []),  # no position entry: NaN
    ]
    got = _decode_all([cdr(m) for m in msgs], 'joint:lift')
    assert np.array_equal(got.values, [1.0, 4.0, np.nan, 6.0, np.nan], equal_nan=True)
    assert got.stamp_ns.tolist() == [T0, T0 + 1, T0 + 2, T0 + 3, T0 + 4]


def test_cdr_undecodable_message_raises_record_error_naming_it():
    raw = bytearray(cdr(pressure(T0, 'frame', 1.0)))
    raw[12:16] = (10_000).to_bytes(4, 'little')  # frame_id length beyond the message
    with pytest.raises(RecordError, match=r'message 0 cannot be decoded as sensor_msgs'):
        _decode_all([bytes(raw)], 'fluid_pressure')


def test_unknown_selector_is_a_configuration_error():
    with pytest.raises(ConfigurationError, match="unknown field selector 'imu.w'"):
        bag_cdr.parse_selector('imu.w')


# ---------------------------------------------------------------------------------------------
# Round trip


@pytest.mark.parametrize('storage', STORAGES)
def test_round_trip_is_bit_exact_and_metadata_has_type_hashes(tmp_path, storage):
    rng = np.random.default_rng(3)
    n = 700
    vals = {k: rng.standard_normal(n) for k in ('base', 'payload', 'p', 'cmd', 'lift')}
    for v in vals.values():
        v[: len(SPECIAL)] = SPECIAL
    qos = QosSpec('best_effort', 'volatile', 'keep_last', 5)
    specs = [
        TopicSpec('/base/accel', IMU, qos),
        TopicSpec('/payload/accel', IMU),
        TopicSpec('/chamber/pressure', FP, QosSpec('reliable', 'transient_local', 'keep_all', 0)),
        TopicSpec('/valve/command', F64),
        TopicSpec('/joint_states', JS),
    ]
    bag = tmp_path / 'run'
    stamps = T0 + np.arange(n) * 1_000_000 + rng.integers(0, 1000, n)
    with BagWriter(bag, specs, storage=storage, flush_period=0.05) as w:
        for i in range(n):
            s, t = int(stamps[i]), T0 + i * 1_000_000 + 50_000
            w.write(
                '/base/accel', t, cdr(imu(s, 'base_accel_link' + 'x' * (i % 5), vals['base'][i]))
            )
            w.write('/payload/accel', t + 1, cdr(imu(s, 'payload', vals['payload'][i])))
            w.write('/chamber/pressure', t + 2, cdr(pressure(s, '', vals['p'][i])))
            w.write('/valve/command', t + 3, cdr(float64(vals['cmd'][i])))
            js = joints(s, 'act', ['a', 'lift'], [0.0, vals['lift'][i]])
            w.write('/joint_states', t + 4, cdr(js))
            if i == n // 2:
                w.flush()  # two chunks at least
        assert w.stats == dict.fromkeys([s.name for s in specs], n)
    with warnings.catch_warnings():
        warnings.simplefilter('error')  # a closed bag reads without any warning
        got = read_series(
            bag,
            {
                '/base/accel': 'imu.z',
                '/payload/accel': 'imu.z',
                '/chamber/pressure': 'fluid_pressure',
                '/valve/command': 'float64',
                '/joint_states': 'joint:lift',
            },
        )
    for topic, key, offset in [
        ('/base/accel', 'base', 0),
        ('/payload/accel', 'payload', 1),
        ('/chamber/pressure', 'p', 2),
        ('/valve/command', 'cmd', 3),
        ('/joint_states', 'lift', 4),
    ]:
        s = got[topic]
        assert np.array_equal(bits(s.values), bits(vals[key])), topic
        assert s.receive_ns.tolist() == (T0 + np.arange(n) * 1_000_000 + 50_000 + offset).tolist()
        assert s.fallback_count == 0 and not s.recovered
        if topic == '/valve/command':
            assert s.stamp_ns is None
            assert np.allclose(s.times(), s.receive_ns * 1e-9)
        else:
            assert s.stamp_ns.tolist() == stamps.tolist()
            assert np.allclose(s.times(), stamps * 1e-9)
    meta = YAML(typ='safe').load((bag / 'metadata.yaml').read_text())[
        'rosbag2_bagfile_information'
    ]
    assert meta['version'] == 9 and meta['storage_identifier'] == storage
    for item in meta['topics_with_message_count']:
        md = item['topic_metadata']
        assert md['type_description_hash'] == TS.hash_rihs01(md['type'])
        assert item['message_count'] == n
    info = {t.name: t for t in list_topics(bag)}
    assert info['/base/accel'].qos == (qos,)
    assert info['/chamber/pressure'].qos == (
        QosSpec('reliable', 'transient_local', 'keep_all', 0),
    )
    assert info['/joint_states'].type_hash == TS.hash_rihs01(JS)
    # rosbags opens the closed bag directly and every message deserialises
    assert anyreader_count(bag) == dict.fromkeys([s.name for s in specs], n)
    with AnyReader([bag], default_typestore=TS) as reader:
        assert all(c.digest == TS.hash_rihs01(c.msgtype) for c in reader.connections)
    if storage == 'mcap':  # the type hash also survives in the file itself (for recovery)
        scan = bag_mcap.scan_mcap(bag / 'run.mcap')
        assert {c.metadata['topic_type_hash'] for c in scan.channels.values()} == {
            TS.hash_rihs01(t) for t in (IMU, FP, F64, JS)
        }
        assert all(c.indexed for c in scan.chunks) and len(scan.chunks) > 1


def test_writer_close_is_idempotent_and_refuses_later_writes(tmp_path):
    w = BagWriter(tmp_path / 'b', [TopicSpec('/x', F64)])
    w.write('/x', T0, cdr(float64(1.0)))
    with pytest.raises(ConfigurationError, match="topic '/y' was not declared; declared"):
        w.write('/y', T0, cdr(float64(1.0)))
    w.close()
    w.close()
    assert w.closed
    with pytest.raises(ConfigurationError, match='writer is closed'):
        w.write('/x', T0 + 1, cdr(float64(2.0)))
    assert read_series(tmp_path / 'b', {'/x': 'float64'})['/x'].values.tolist() == [1.0]


def test_background_flush_makes_an_idle_writers_data_readable(tmp_path):
    bag = tmp_path / 'live'
    with BagWriter(bag, [TopicSpec('/x', F64)], flush_period=0.05) as w:
        for i in range(40):
            w.write('/x', T0 + i, cdr(float64(float(i))))
        time.sleep(0.4)  # no write: only the flush thread can push the open chunk to disk
        with pytest.warns(BagRecoveredWarning, match='not close'):
            live = read_series(bag, {'/x': 'float64'})['/x']
        assert live.values.tolist() == list(range(40)) and live.recovered


# ---------------------------------------------------------------------------------------------
# The bag recorded by the real ros2 bag record


def test_fixture_from_ros2_bag_record_reads_fluid_pressure_from_receive_times(tmp_path):
    bag = tmp_path / 'bagel'
    shutil.copytree(FIXTURE, bag)
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        got = read_series(bag, {'/fluid_pressure': 'fluid_pressure'})
    s = got['/fluid_pressure']
    assert list(got) == ['/fluid_pressure']
    assert s.values.tolist() == [101.3] * 7
    assert s.stamp_ns.tolist() == [0] * 7  # the publisher left stamps unset
    assert s.time_source() == 'receive'
    assert np.array_equal(s.times(), s.receive_ns * 1e-9)
    assert np.allclose(np.diff(s.times()), 0.1, atol=0.01)  # ~10 Hz
    assert s.receive_ns[0] >= 1689969664041739015
    topics = {t.name: t for t in list_topics(bag)}
    assert topics['/events/write_split'].count == 0
    assert topics['/rosout'].msgtype == 'rcl_interfaces/msg/Log'
    assert topics['/fluid_pressure'].type_hash.startswith('RIHS01_22dfb2b1')
    # nothing to repair, and the copy stays byte-identical
    assert not recover_with_report(bag).changed
    assert (bag / 'part_0.mcap').read_bytes() == (FIXTURE / 'part_0.mcap').read_bytes()
    # a libmcap file cut inside its summary is repaired for rosbags, empty topic kept
    scan = bag_mcap.scan_mcap(bag / 'part_0.mcap')
    os.truncate(bag / 'part_0.mcap', scan.good_end + 100)
    report = recover_with_report(bag)
    assert report.messages == 15 and not report.tail_dropped
    assert anyreader_count(bag) == {'/fluid_pressure': 7, '/rosout': 7, '/parameter_events': 1}
    assert {t.name: t.count for t in list_topics(bag)}['/events/write_split'] == 0


def test_missing_topic_error_lists_the_topics_present_with_types_and_counts():
    with pytest.raises(RecordError) as err:
        read_series(FIXTURE, {'/payload/accel': 'imu.z'})
    text = str(err.value)
    assert 'topic /payload/accel not found; topics present:' in text
    assert '/fluid_pressure (sensor_msgs/msg/FluidPressure, 7 msgs)' in text
    assert '/events/write_split (rosbag2_interfaces/msg/WriteSplitEvent, 0 msgs)' in text
    assert str(FIXTURE) in text
    got = read_series(FIXTURE, {'/payload/accel': 'imu.z', '/fluid_pressure': 'fluid_pressure'},
                      allow_missing=True)  # fmt: skip
    assert list(got) == ['/fluid_pressure']


def test_wrong_type_error_names_expected_and_actual_type():
    with pytest.raises(RecordError, match=r'topic /rosout has type rcl_interfaces/msg/Log, but '
                       r"selector 'imu.z' needs sensor_msgs/msg/Imu"):  # fmt: skip
        read_series(FIXTURE, {'/rosout': 'imu.z'})


def test_empty_topic_error():
    with pytest.raises(RecordError, match=r'topic /events/write_split .* has no messages'):
        read_series(FIXTURE, {'/events/write_split': 'float64'})


def test_absent_joint_is_an_error(tmp_path):
    bag = tmp_path / 'j'
    with BagWriter(bag, [TopicSpec('/j', JS)]) as w:
        w.write('/j', T0, cdr(joints(T0, 'a', ['x'], [1.0])))
    with pytest.raises(RecordError, match="no message has a position for joint 'lift'"):
        read_series(bag, {'/j': 'joint:lift'})


# ---------------------------------------------------------------------------------------------
# Crashes


CHILD = textwrap.dedent(
    """
    import sys, time
    from rosbags.typesys import Stores, get_typestore
    from pneutdc_analysis.bags import BagWriter, TopicSpec
    ts = get_typestore(Stores.ROS2_JAZZY)
    Float64 = ts.types['std_msgs/msg/Float64']
    bag, storage, progress = sys.argv[1:4]
    w = BagWriter(bag, [TopicSpec('/x', 'std_msgs/msg/Float64')], storage=storage,
                  flush_period=0.2)
    n = 0
    with open(progress, 'w') as f:
        while True:
            for _ in range(5):
                raw = ts.serialize_cdr(Float64(float(n)), Float64.__msgtype__)
                w.write('/x', time.time_ns(), raw)
                n += 1
            f.write(f'{time.time()} {n}\\n')
            f.flush()
            time.sleep(0.001)
    """
)


@pytest.mark.parametrize('storage', STORAGES)
def test_sigkill_loses_at_most_the_last_flush_period(tmp_path, storage):
    bag, progress = tmp_path / 'killed', tmp_path / 'progress'
    child = subprocess.Popen([sys.executable, '-c', CHILD, str(bag), storage, str(progress)])
    try:
        deadline = time.monotonic() + 30
        while not (progress.exists() and progress.read_text().count('\n') > 5):
            assert child.poll() is None, 'writer process died before writing'
            assert time.monotonic() < deadline, 'writer process did not start'
            time.sleep(0.02)
        time.sleep(1.5)
        assert child.poll() is None, 'writer process died on its own'
        killed_at = time.time()
        child.send_signal(signal.SIGKILL)
    finally:
        child.kill()
        child.wait()
    lines = progress.read_text().split('\n')[:-1]  # the last, unterminated line may be cut
    rows = [(float(t), int(n)) for t, n in (line.split() for line in lines)]
    written = rows[-1][1] + 5  # the child may have written one more burst of 5 after it
    must_have = max(n for t, n in rows if t <= killed_at - 2 * 0.2)
    assert must_have > 1000
    with pytest.warns(BagRecoveredWarning, match='writer did not close'):
        s = read_series(bag, {'/x': 'float64'})['/x']
    assert must_have <= len(s) <= written
    assert s.values.tolist() == list(range(len(s)))  # an unbroken prefix, no holes
    assert s.recovered
    report = recover_with_report(bag)
    assert report.messages == len(s) and report.topics == {'/x': len(s)}
    assert (bag / 'metadata.yaml').exists()
    assert anyreader_count(bag) == {'/x': len(s)}  # rosbags opens the repaired bag directly


def test_sqlite_uncommitted_transaction_is_rolled_back(tmp_path):
    bag, raw = tmp_path / 'hot', tmp_path / 'imu.cdr'
    raw.write_bytes(cdr(imu(T0, 'imu_link', 9.81)))
    code = textwrap.dedent(
        """
        import os, signal, sys
        from pathlib import Path
        from pneutdc_analysis.bags import BagWriter, TopicSpec
        raw = Path(sys.argv[2]).read_bytes()
        w = BagWriter(sys.argv[1], [TopicSpec('/imu', 'sensor_msgs/msg/Imu')],
                      storage='sqlite3', flush_period=600)
        for i in range(300):
            w.write('/imu', i, raw)
        w.flush()
        for i in range(40000):  # ~13 MB uncommitted: sqlite spills pages into the file
            w.write('/imu', 1000 + i, raw)
        os.kill(os.getpid(), signal.SIGKILL)
        """
    )
    subprocess.run([sys.executable, '-c', code, str(bag), str(raw)], check=False, timeout=60)
    journal = bag / 'hot.db3-journal'
    assert journal.exists() and journal.stat().st_size > 0
    with pytest.warns(BagRecoveredWarning, match='rolled back the uncommitted'):
        s = read_series(bag, {'/imu': 'imu.z'})['/imu']
    assert len(s) == 300
    report = recover_with_report(bag)
    assert report.messages == 300
    assert anyreader_count(bag) == {'/imu': 300}


@pytest.mark.parametrize(
    'where', ['middle of the file', 'inside a message index', 'inside the summary']
)
def test_truncated_mcap_reads_the_intact_part_and_recovers_it(tmp_path, where):
    bag = tmp_path / 'cut'
    write_float_bag(bag, 2000)
    file = bag / 'cut.mcap'
    scan = bag_mcap.scan_mcap(file)
    assert len(scan.chunks) == 20 and all(c.indexed for c in scan.chunks)
    if where == 'middle of the file':
        cut = file.stat().st_size // 2
    elif where == 'inside a message index':
        chunk = scan.chunks[9]
        cut = chunk.offset + chunk.length + 20
    else:  # killed while close() wrote the summary: every message is intact
        cut = scan.good_end + 30
    os.truncate(file, cut)
    with pytest.warns(BagRecoveredWarning) as record:
        got = read_series(bag, {'/x': 'float64', '/p': 'fluid_pressure'})
    text = str(record[0].message)
    assert 'no MCAP summary/footer' in text and 'cut.mcap' in text
    if where != 'inside the summary':
        assert 'metadata.yaml lists 4000 messages' in text
    n = len(got['/x'])
    assert got['/x'].values.tolist() == list(range(n))
    assert got['/p'].values.tolist() == [1e5 + i for i in range(len(got['/p']))]
    expected = {
        'middle of the file': None,
        'inside a message index': 1000,
        'inside the summary': 2000,
    }[where]
    if expected is None:
        assert 0 < n < 2000
    else:  # the chunk whose index was cut is intact and kept; so is all data before a summary
        assert n == expected
    report = recover_with_report(bag)
    assert report.tail_dropped == (where != 'inside the summary')
    assert report.topics['/x'] == n
    assert anyreader_count(bag)['/x'] == n
    assert (bag / 'metadata.yaml.bak').exists()
    meta = YAML(typ='safe').load((bag / 'metadata.yaml').read_text())[
        'rosbag2_bagfile_information'
    ]
    assert meta['message_count'] == report.messages
    with pytest.warns(BagRecoveredWarning, match='repaired earlier'):
        assert len(read_series(bag, {'/x': 'float64'})['/x']) == n


@pytest.mark.parametrize('damage', ['payload bytes', 'record length'])
def test_corrupt_chunk_is_a_record_error_naming_the_file(tmp_path, damage):
    bag = tmp_path / 'bad'
    write_float_bag(bag, 1000)
    file = bag / 'bad.mcap'
    chunk = bag_mcap.scan_mcap(file).chunks[4]
    data = bytearray(file.read_bytes())
    if damage == 'payload bytes':
        pos = chunk.offset + chunk.length - 40
        data[pos : pos + 4] = bytes(b ^ 0xFF for b in data[pos : pos + 4])
    else:
        data[chunk.offset + 1 : chunk.offset + 9] = (1 << 40).to_bytes(8, 'little')
    file.write_bytes(bytes(data))
    with pytest.raises(RecordError) as err:
        read_series(bag, {'/x': 'float64'})
    text = str(err.value)
    assert 'bad.mcap' in text and 'corrupt' in text
    assert ('CRC-32 mismatch' if damage == 'payload bytes' else 'extends past the end') in text
    with pytest.raises(RecordError, match='drop_corrupt=True'):
        recover(bag)
    report = recover_with_report(bag, drop_corrupt=True)
    assert report.topics['/x'] == 400  # the four chunks before the damaged one
    assert anyreader_count(bag)['/x'] == 400


@pytest.mark.parametrize(
    ('storage', 'mode'),
    [('mcap', 'storage'), ('mcap', 'message'), ('mcap', 'file'), ('sqlite3', 'message')],
)
def test_compressed_bags_written_by_plain_rosbags_are_read(tmp_path, storage, mode):
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    writer = Writer(tmp_path / 'z', version=8, storage_plugin=plugin)
    writer.set_compression(CompressionMode[mode.upper()], CompressionFormat.ZSTD)
    with writer:
        conn = writer.add_connection('/p', FP, typestore=TS)
        for i in range(500):
            writer.write(conn, T0 + i, cdr(pressure(T0 + 7 * i, 'p' * (i % 3), float(i))))
    s = read_series(tmp_path / 'z', {'/p': 'fluid_pressure'})['/p']
    assert s.values.tolist() == list(range(500))
    assert s.stamp_ns.tolist() == [T0 + 7 * i for i in range(500)]


def test_unreadable_files_give_record_errors_naming_the_file(tmp_path):
    (tmp_path / 'noise').mkdir()
    (tmp_path / 'noise' / 'noise.mcap').write_bytes(os.urandom(5000))
    (tmp_path / 'empty').mkdir()
    (tmp_path / 'empty' / 'empty.mcap').write_bytes(b'')
    (tmp_path / 'db').mkdir()
    (tmp_path / 'db' / 'db.db3').write_bytes(b'SQLite format 3\x00' + os.urandom(3000))
    (tmp_path / 'yaml').mkdir()
    (tmp_path / 'yaml' / 'metadata.yaml').write_text('rosbag2_bagfile_information: [unclosed')
    cases = {
        'noise': 'noise.mcap: does not start with an MCAP magic',
        'empty': 'empty.mcap: is empty',
        'db': 'db.db3: cannot read as a rosbag2 sqlite3 database',
        'yaml': 'metadata.yaml is not valid YAML',
        'nothing-here': 'does not exist',
    }
    for name, words in cases.items():
        with pytest.raises(RecordError, match=words):
            read_series(tmp_path / name, {'/x': 'float64'})
    with pytest.raises(RecordError, match='noise.mcap'):
        list_topics(tmp_path / 'noise')


# ---------------------------------------------------------------------------------------------
# Writer set-up errors


def test_writer_refuses_an_existing_path(tmp_path):
    (tmp_path / 'run').mkdir()
    with pytest.raises(ConfigurationError, match='already exists'):
        BagWriter(tmp_path / 'run', [TopicSpec('/x', F64)])


def test_writer_refuses_a_path_whose_parent_is_missing_or_a_regular_file(tmp_path):
    with pytest.raises(ConfigurationError, match='parent directory .* does not exist'):
        BagWriter(tmp_path / 'no' / 'run', [TopicSpec('/x', F64)])
    (tmp_path / 'file').write_text('')
    with pytest.raises(ConfigurationError, match='is not a directory'):
        BagWriter(tmp_path / 'file' / 'run', [TopicSpec('/x', F64)])
    assert sorted(p.name for p in tmp_path.iterdir()) == ['file']


def test_writer_refuses_a_read_only_directory(tmp_path):
    ro = tmp_path / 'ro'
    ro.mkdir()
    ro.chmod(0o555)
    try:
        if os.access(ro, os.W_OK):
            pytest.skip(
                'running as root: chmod 0o555 does not stop root from writing, so the '
                'not-writable check cannot be exercised (the regular-file parent test covers '
                'the refusal path)'
            )
        with pytest.raises(ConfigurationError, match='is not writable'):
            BagWriter(ro / 'run', [TopicSpec('/x', F64)])
        assert list(ro.iterdir()) == []
    finally:
        ro.chmod(0o755)


def test_writer_refuses_more_min_free_bytes_than_the_disk_has(tmp_path):
    total = shutil.disk_usage(tmp_path).total
    with pytest.raises(ConfigurationError, match=r'MB free on the filesystem .* min_free_bytes'):
        BagWriter(tmp_path / 'run', [TopicSpec('/x', F64)], min_free_bytes=total + 1)
    assert not (tmp_path / 'run').exists()


def test_writer_refuses_unknown_storage_type_and_bad_topics(tmp_path):
    cases = [
        ({'storage': 'rosbag1'}, [TopicSpec('/x', F64)], "unknown storage 'rosbag1'"),
        ({}, [TopicSpec('/x', 'std_msgs/msg/Float65')], r'unknown message type .*Float64'),
        ({}, [TopicSpec('/x', F64), TopicSpec('/x', F64)], 'listed twice'),
        ({}, [TopicSpec('x', F64)], 'fully qualified'),
        ({'flush_period': 0}, [TopicSpec('/x', F64)], 'flush_period'),
    ]
    for kwargs, topics, words in cases:
        with pytest.raises(ConfigurationError, match=words):
            BagWriter(tmp_path / 'run', topics, **kwargs)
        assert not (tmp_path / 'run').exists()
    with pytest.raises(ConfigurationError, match='reliability'):
        QosSpec('sometimes')


def test_qos_spec_converts_rclpy_style_profiles_without_importing_rclpy():
    import enum
    from types import SimpleNamespace

    policy = enum.Enum('Policy', 'BEST_EFFORT TRANSIENT_LOCAL KEEP_LAST')
    profile = SimpleNamespace(
        reliability=policy.BEST_EFFORT,
        durability=policy.TRANSIENT_LOCAL,
        history=policy.KEEP_LAST,
        depth=7,
    )
    assert QosSpec.from_profile(profile) == QosSpec(
        'best_effort', 'transient_local', 'keep_last', 7
    )
    code = (
        'import sys, pneutdc_analysis.bags; print(any(m.startswith("rclpy") for m in sys.modules))'
    )
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == 'False'  # the bag module stays ROS-free


# ---------------------------------------------------------------------------------------------
# Alignment


def _series(topic: str, t_ms, values=None, stamps_ms=None) -> Series:
    """A Series with receive times t_ms (ms after T0) and optional stamps (ms after T0)."""
    t = np.asarray(t_ms, dtype=np.float64)
    v = np.arange(t.size, dtype=np.float64) if values is None else np.asarray(values, float)
    receive = T0 + np.rint(t * 1e6).astype(np.int64)
    stamp = (
        None if stamps_ms is None else T0 + np.rint(np.asarray(stamps_ms) * 1e6).astype(np.int64)
    )
    return Series(topic, IMU, v, receive, stamp)


def test_align_counts_gaps_duplicates_backwards_and_unmatched_samples():
    # base: 0..19 ms with 5..7 missing (one gap of 3 periods), 10 repeated, 15/16 swapped
    tb = [t for t in range(20) if t not in (5, 6, 7)]
    tb.insert(tb.index(10) + 1, 10)
    i = tb.index(15)
    tb[i], tb[i + 1] = tb[i + 1], tb[i]
    base = _series('/base', tb, values=np.array(tb) * 10.0, stamps_ms=tb)
    # payload: every ms 0..21 with 0.2 ms offset, 12 missing
    tp = [t + 0.2 for t in range(22) if t != 12]
    payload = _series('/payload', tp, values=np.array(tp) * 100.0, stamps_ms=tp)
    r = align(base, payload, 1e-3)
    assert r.time_source == 'stamp'
    expected = [t for t in range(20) if t not in (5, 6, 7, 12)]
    assert len(r) == len(expected)
    assert np.allclose(r.base, np.array(expected) * 10.0)
    assert np.allclose(r.payload, (np.array(expected) + 0.2) * 100.0)
    assert np.allclose(r.time - T0 * 1e-9, np.array(expected) * 1e-3, atol=1e-6)
    b, p = r.base_quality, r.payload_quality
    assert (b.samples, b.duplicates, b.backwards, b.gaps, b.missing) == (18, 1, 1, 1, 3)
    assert b.unmatched == 1  # base sample 12 has no payload partner
    assert (p.samples, p.duplicates, p.backwards, p.gaps, p.missing) == (21, 0, 0, 1, 1)
    assert p.unmatched == 21 - len(expected)  # payload 5, 6, 7, 20, 21
    assert r.dropped == b.duplicates + b.unmatched + p.unmatched
    assert np.array_equal(base.values[r.base_index], r.base)
    assert np.array_equal(payload.values[r.payload_index], r.payload)


def test_align_falls_back_to_receive_times_when_stamps_are_all_zero():
    t = np.arange(50.0)
    base = _series('/base', t)
    base = Series('/base', IMU, base.values, base.receive_ns, np.zeros(50, np.int64))
    payload = _series('/payload', t + 0.3, stamps_ms=t + 1000.0)  # valid, but another clock
    r = align(base, payload, 1e-3)
    assert r.time_source == 'receive'
    assert len(r) == 50 and r.base_quality.unmatched == 0
    assert base.time_source() == 'receive' and payload.time_source() == 'stamp'


def test_align_needs_two_pairs_and_a_positive_period():
    a = _series('/a', [0.0, 1.0, 2.0])
    b = _series('/b', [100.0, 101.0])
    with pytest.raises(RecordError, match=r'only 0 sample pairs .* at least 2 are needed'):
        align(a, b, 1e-3)
    with pytest.raises(ParameterError, match='sample_period'):
        align(a, b, 0.0)
