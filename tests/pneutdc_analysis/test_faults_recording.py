"""Fault injection on the recorder node over real processes: signals, SIGKILL, start-up errors.

Every test starts the real ``recorder`` process (and, where data is needed, the simulated
plant in realtime mode publishing base/payload Imu and chamber FluidPressure at 1 kHz) in a
DDS domain and namespace of its own, then injects the fault and checks the bag on disk:

* SIGINT and SIGTERM close the bag properly (exit 0, ``metadata.yaml``, AnyReader opens it as
  it is, counts agree, stamps continuous);
* after SIGKILL everything older than ``flush_period`` (+ 0.5 s margin) is readable, for both
  storages, and ``recover()`` makes the bag openable by AnyReader;
* an unusable path, too little free disk space or a type that is not installed: exit 2 with
  one line naming the path and the problem, and no bag directory;
* stopped before any message arrived, the recorder leaves a valid bag without messages.

Parameters go in through a parameter file with ``/**/<node>`` keys: in a namespace,
``-p recorder:path:=...`` does not match the node ``/<ns>/recorder`` (and an unqualified
``-p path:=...`` loses to the ``/**/recorder`` section of config/pneutdc.yaml).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
import os
from pathlib import Path
import re
import signal
import subprocess
import time
import warnings

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosutil import ros_env, start_node, stop, unique_domain_id, unique_namespace
import yaml

from pneutdc_analysis import bags
from pneutdc_analysis.bags import storage_mcap as bag_mcap
from pneutdc_analysis.bags.writer import jazzy_typestore
from pneutdc_analysis.graphvalues import default_config_path
from pneutdc_common.ros.domain import release_domain_id

pytestmark = pytest.mark.ros

FLUSH = 0.25  # recorder flush_period [s]
MARGIN = 0.5  # allowed on top of FLUSH for a SIGKILL [s]
RECORD = 3.0  # seconds recorded before the signal
MS = 1_000_000
TOPICS = {'base/accel': 'imu.z', 'payload/accel': 'imu.z', 'chamber/pressure': 'fluid_pressure'}
READY = 'every recorded topic has a publisher: ready'


@dataclass
class Rig:
    """One test's domain, namespace, directory and processes."""

    tmp: Path
    ns: str
    env: dict[str, str]
    procs: list[subprocess.Popen] = field(default_factory=list)

    def topics(self) -> dict[str, str]:
        """Fully qualified topic -> read_series selector."""
        return {f'{self.ns}/{t}': sel for t, sel in TOPICS.items()}

    def start(self, node: str, module: str, **params: object) -> subprocess.Popen:
        """Start ``module`` in the namespace with config/pneutdc.yaml and ``params``."""
        overrides = self.tmp / f'{node}_overrides.yaml'
        overrides.write_text(yaml.safe_dump({f'/**/{node}': {'ros__parameters': params}}))
        args = [
            '--ros-args',
            '--params-file',
            str(default_config_path()),
            '--params-file',
            str(overrides),
            '-r',
            f'__ns:={self.ns}',
        ]
        proc = start_node(module, args, self.env, self.tmp / f'{node}.log')
        self.procs.append(proc)
        return proc

    def plant(self) -> subprocess.Popen:
        """The simulated plant, realtime, publishing from now on forever."""
        return self.start(
            'plant_sim',
            'pneutdc_plant.plant_sim_node',
            clock_mode='realtime',
            start_delay=0.0,
            duration=0.0,
        )

    def recorder(self, bag: Path, **params: object) -> subprocess.Popen:
        """The recorder writing the three plant topics to ``bag``."""
        values = {
            'path': str(bag),
            'topics': ','.join(TOPICS),
            'flush_period': FLUSH,
            **params,
        }
        return self.start('recorder', 'pneutdc_analysis.recorder_node', **values)


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Rig]:
    domain = unique_domain_id()
    r = Rig(tmp_path, unique_namespace('faults'), ros_env(domain))
    try:
        yield r
    finally:
        for proc in reversed(r.procs):
            stop(proc)
        release_domain_id(domain)


def log_of(proc: subprocess.Popen) -> str:
    proc.log_file.flush()  # type: ignore[attr-defined]
    return proc.log_path.read_text(errors='replace')  # type: ignore[attr-defined]


def wait_for_log(proc: subprocess.Popen, text: str, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while text not in log_of(proc):
        assert proc.poll() is None, f'exited with {proc.returncode}:\n{log_of(proc)}'
        assert time.monotonic() < deadline, f'no {text!r} after {timeout} s:\n{log_of(proc)}'
        time.sleep(0.05)


def signal_and_wait(proc: subprocess.Popen, sig: int, timeout: float = 15.0) -> int:
    proc.send_signal(sig)
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        pytest.fail(f'did not exit {timeout} s after signal {sig}:\n{log_of(proc)}')


def read_quietly(bag: Path, topics: dict[str, str]) -> dict[str, bags.Series]:
    """read_series that fails on a BagRecoveredWarning (the bag must need no recovery)."""
    with warnings.catch_warnings():
        warnings.simplefilter('error', bags.BagRecoveredWarning)
        return bags.read_series(bag, topics)


def anyreader_counts(bag: Path) -> dict[str, int]:
    """Messages per topic, counted by iterating rosbags' AnyReader over the bag as it is."""
    counts: dict[str, int] = {}
    with AnyReader([bag], default_typestore=jazzy_typestore()) as reader:
        for conn in reader.connections:
            counts.setdefault(conn.topic, 0)
        for conn, _, _ in reader.messages():
            counts[conn.topic] += 1
    return counts


def assert_continuous(series: bags.Series) -> None:
    """Header stamps strictly increasing by exactly 1 ms: not one sample missing."""
    steps = np.diff(series.stamp_ns)
    bad = np.flatnonzero(steps != MS)
    assert bad.size == 0, (
        f'{series.topic}: {bad.size} steps differ from 1 ms, first at sample {bad[0]}: '
        f'{steps[bad[0]]} ns'
    )


# ---------------------------------------------------------------------------------------------
# SIGINT / SIGTERM: a proper close


@pytest.mark.parametrize(
    ('sig', 'storage'),
    [
        (signal.SIGINT, 'mcap'),
        (signal.SIGTERM, 'mcap'),
        (signal.SIGINT, 'sqlite3'),
        (signal.SIGTERM, 'sqlite3'),
    ],
    ids=['sigint-mcap', 'sigterm-mcap', 'sigint-sqlite3', 'sigterm-sqlite3'],
)
def test_signal_closes_the_bag_completely(rig, sig, storage):
    bag = rig.tmp / 'bag'
    recorder = rig.recorder(bag, storage=storage)
    rig.plant()
    wait_for_log(recorder, READY)
    time.sleep(RECORD)
    assert signal_and_wait(recorder, sig) == 0, log_of(recorder)

    meta_path = bag / 'metadata.yaml'
    assert meta_path.is_file(), f'no metadata.yaml after {sig.name}: {log_of(recorder)}'
    info = yaml.safe_load(meta_path.read_text())['rosbag2_bagfile_information']
    assert info['storage_identifier'] == storage
    assert 'pneutdc_recovered' not in (info.get('custom_data') or {})
    claimed = {
        t['topic_metadata']['name']: t['message_count'] for t in info['topics_with_message_count']
    }
    # rosbags' AnyReader opens the bag as the recorder left it: no recovery step
    assert anyreader_counts(bag) == claimed
    series = read_quietly(bag, rig.topics())
    assert {t: len(s) for t, s in series.items()} == claimed
    assert info['message_count'] == sum(claimed.values())
    logged = re.search(r'closed .*: (\d+) messages', log_of(recorder))
    assert logged and int(logged.group(1)) == info['message_count']
    for s in series.values():
        assert len(s) > 0.7 * RECORD * 1000, f'{s.topic}: only {len(s)} samples in {RECORD} s'
        assert_continuous(s)
    assert 'Traceback' not in log_of(recorder)


# ---------------------------------------------------------------------------------------------
# SIGKILL: everything flushed is readable


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_sigkill_loses_at_most_the_last_flush_period(rig, storage, record_property):
    bag = rig.tmp / 'bag'
    recorder = rig.recorder(bag, storage=storage)
    rig.plant()
    wait_for_log(recorder, READY)
    time.sleep(RECORD)
    t_kill = time.time_ns()
    os.kill(recorder.pid, signal.SIGKILL)
    assert recorder.wait(timeout=10) == -signal.SIGKILL
    assert not (bag / 'metadata.yaml').exists()  # the writer really did not close the bag
    chunks = bag_mcap.scan_mcap(bag / 'bag.mcap').chunks if storage == 'mcap' else []

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        series = bags.read_series(bag, rig.topics())
    recovered = [w for w in caught if issubclass(w.category, bags.BagRecoveredWarning)]
    assert recovered, [str(w.message) for w in caught]
    assert f'bag {bag} was recovered' in str(recovered[0].message)
    figures = {}
    for s in series.values():
        name = s.topic.rsplit('/', 2)[-2] + '/' + s.topic.rsplit('/', 1)[-1]
        assert s.recovered
        assert len(s) > 0.7 * (RECORD - FLUSH) * 1000, f'{name}: only {len(s)} samples'
        assert_continuous(s)  # every sample from the first recorded one on
        # The plant stamps sample k with t0 + k ms of wall time, so the last recovered stamp
        # says how much of the time before the kill is missing from the bag (the promise).
        lost = (t_kill - int(s.stamp_ns[-1])) / 1e9
        # Receive times are the recorder's own clock: the writer's part of the loss alone,
        # without the plant-to-recorder latency (what flush_period bounds).
        unflushed = (t_kill - int(s.receive_ns[-1])) / 1e9
        figures[name] = (round(lost, 3), round(unflushed, 3))
        record_property(f'{name} lost before the kill [s]', lost)
        record_property(f'{name} received but not flushed [s]', unflushed)
        assert 0 < lost <= FLUSH + MARGIN, f'{name}: the last {lost:.3f} s before the kill lost'
        assert unflushed <= FLUSH + 0.25, f'{name}: {unflushed:.3f} s of received data lost'
    if chunks:  # MCAP: each flush closes a chunk, so no chunk spans more than flush_period
        spans = [(c.end_time - c.start_time) / 1e9 for c in chunks[:-1]]
        record_property('longest chunk [s]', max(spans))
        figures['longest chunk'] = round(max(spans), 3)
        assert len(chunks) >= 0.7 * RECORD / FLUSH
        assert max(spans) <= FLUSH + 0.1, spans
    print(f'\nSIGKILL {storage} (flush_period {FLUSH} s): lost, unflushed [s]: {figures}')

    with pytest.warns(bags.BagRecoveredWarning):
        bags.recover(bag)
    assert (bag / 'metadata.yaml').is_file()
    # AnyReader opens the repaired bag and finds exactly the messages read_series recovered
    assert anyreader_counts(bag) == {t: len(s) for t, s in series.items()}
    with pytest.warns(bags.BagRecoveredWarning, match='repaired earlier'):
        again = bags.read_series(bag, rig.topics())
    for topic, s in series.items():
        assert np.array_equal(again[topic].stamp_ns, s.stamp_ns)


# ---------------------------------------------------------------------------------------------
# Start-up errors: one line, exit 2, no bag


def _expect_startup_error(rig: Rig, bag: Path, named: tuple[str, ...], **params: object) -> None:
    """The recorder exits 2 within seconds, with one line naming ``named``, and no bag."""
    t0 = time.monotonic()
    recorder = rig.recorder(bag, **params)
    try:
        code = recorder.wait(timeout=15)
    except subprocess.TimeoutExpired:
        pytest.fail(f'recorder still running 15 s after a bad start:\n{log_of(recorder)}')
    took = time.monotonic() - t0
    out = log_of(recorder)
    assert code == 2, out
    assert took < 10.0
    assert 'Traceback' not in out
    lines = [ln for ln in out.splitlines() if ln.strip()]
    assert len(lines) == 1, out
    assert lines[0].startswith('error: ')
    for text in named:
        assert text in lines[0], lines[0]
    assert not os.path.lexists(bag), f'{bag} was created: {os.listdir(bag.parent)}'


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_path_under_a_regular_file_fails_at_start_without_a_bag(rig, storage):
    blocker = rig.tmp / 'a_file'
    blocker.write_text('not a directory\n')
    bag = blocker / 'bag'
    _expect_startup_error(rig, bag, (str(bag), 'is not a directory'), storage=storage)


def test_path_with_a_name_too_long_fails_at_start_without_a_bag(rig):
    # os.stat fails with ENAMETOOLONG: rosbags' Writer raised it as a bare OSError before
    # (traceback, exit 1); now it is a ConfigurationError like every other bad path.
    bag = rig.tmp / ('x' * 300)
    _expect_startup_error(rig, bag, (str(bag), 'name too long'))


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_disk_full_fails_at_start_without_a_bag(rig, storage):
    bag = rig.tmp / 'bag'
    named = (str(bag), 'MB free', 'min_free_bytes asks for 1000000000.0 MB')
    _expect_startup_error(rig, bag, named, storage=storage, min_free_bytes=1e15)


def test_uninstalled_message_type_fails_at_start_without_a_bag(rig):
    # tf2_msgs is in rosbags' type store but not among the installed rclpy packages: the
    # recorder used to create (and leave) the bag before it found that out.
    bag = rig.tmp / 'bag'
    named = ('/tf', 'tf2_msgs/msg/TFMessage', 'not installed')
    _expect_startup_error(rig, bag, named, topics='base/accel,/tf:tf2_msgs/msg/TFMessage')


# ---------------------------------------------------------------------------------------------
# Nothing received


def test_sigint_before_any_message_leaves_a_valid_empty_bag(rig):
    from pneutdc_analysis import recorder_node

    # documented: the bag is created at start, so a recorder stopped before any message
    # arrived leaves a complete bag with its topics and no messages
    assert 'no message' in ' '.join(recorder_node.__doc__.split())
    bag = rig.tmp / 'bag'
    recorder = rig.recorder(bag)  # no publisher in this namespace
    wait_for_log(recorder, 'recording 3 topics')
    time.sleep(2 * FLUSH)
    assert signal_and_wait(recorder, signal.SIGINT) == 0, log_of(recorder)
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['message_count'] == 0
    assert anyreader_counts(bag) == dict.fromkeys(rig.topics(), 0)
    with warnings.catch_warnings():
        warnings.simplefilter('error', bags.BagRecoveredWarning)
        listed = bags.list_topics(bag)
        assert bags.read_series(bag, rig.topics(), allow_missing=True) == {}
    assert {(t.name, t.count) for t in listed} == {(t, 0) for t in rig.topics()}
    assert 'Traceback' not in log_of(recorder)
