"""Message loss and load (issue "Reliability", item 7).

The real graph runs in realtime mode with the recorder for 15 s; from 4 s to 10 s of the run
a CPU load (:mod:`pneutdc_bringup.stress`) spins on every core. The loop must keep running
through it: the plant publishes every sample on its 1 kHz grid, the estimator never
integrates a sample twice and accounts for every sample it published no estimate for
(withheld as stale, or skipped in a jump, in its diagnostics), the plant counts late and
missing commands and loses none, every valve command stays finite and in range, and the
loop recovers once the load stops.

Lateness itself is not asserted to be zero: this machine's vCPUs are paused by the host for
5-70 ms several times a second (``benchmarks/bench_capacity.py`` measures it), so commands
are late on it with or without load. What is asserted is that lateness is *detected*,
*counted* and *survived*.
"""

from __future__ import annotations

import ast
import json
import os
from pathlib import Path
import signal
import time
import warnings

import numpy as np
import pytest

from pneutdc_analysis import bags
from pneutdc_analysis.graphvalues import default_config_path
from pneutdc_bringup.launcher import GraphProcess, LaunchSpec, experiment_overrides
from pneutdc_bringup.stress import start_load
from pneutdc_common.ros.domain import pick_domain_id

pytestmark = [pytest.mark.ros, pytest.mark.slow]

DURATION = 15.0
LOAD_FROM, LOAD_TO = 4.0, 10.0  # seconds into the plant's run
PERIOD_NS = 1_000_000
N = int(DURATION * 1000)
GRAPH = ('plant_sim', 'state_estimator', 'tdc_controller', 'actuator_compensator', 'recorder')


def _diagnostics(bag: Path) -> dict[str, list[dict[str, object]]]:
    """``{status name: [values of each message, in order]}`` from /diagnostics in the bag."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out: dict[str, list[dict[str, object]]] = {}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = [c for c in reader.connections if c.topic == '/diagnostics']
        for conn, _, raw in reader.messages(connections=conns):
            for st in reader.deserialize(raw, conn.msgtype).status:
                values = {}
                for kv in st.values:
                    try:
                        values[kv.key] = ast.literal_eval(kv.value)
                    except (ValueError, SyntaxError):
                        values[kv.key] = kv.value
                out.setdefault(st.name, []).append(values)
    return out


@pytest.fixture(scope='module')
def loaded_run(tmp_path_factory):
    """One realtime run with the load: the plant's stats, the bag, and what the load did."""
    tmp = tmp_path_factory.mktemp('load')
    stats = tmp / 'stats.json'
    spec = LaunchSpec(
        nodes=GRAPH,
        params_file=default_config_path(),
        overrides=experiment_overrides('realtime', DURATION, bag=tmp / 'bag', stats_file=stats),
        domain_id=pick_domain_id(),
        log_dir=tmp / 'logs',
    )
    graph = GraphProcess(spec)
    load = None
    codes: dict[str, int | None] = {}
    try:
        graph.start()
        t_end = time.monotonic() + 60.0
        while ' run, ' not in graph.log('plant_sim'):  # the plant has started its run
            assert not graph.failed(), graph.failed()
            assert time.monotonic() < t_end, graph.log('plant_sim')[-2000:]
            time.sleep(0.02)
        time.sleep(LOAD_FROM)
        load = start_load(LOAD_TO - LOAD_FROM)  # every core, full duty
        assert graph.wait_for('plant_sim', timeout=DURATION + 30.0) == 0, graph.failed()
        assert load.join(timeout=10.0)
        time.sleep(2.0)  # the recorder drains; every node publishes its last diagnostics
    finally:
        if load is not None:
            load.stop()
        codes = graph.stop()
    bad = {n: c for n, c in codes.items() if c not in (0, None, -signal.SIGINT)}
    assert not bad, {n: graph.log(n)[-3000:] for n in bad}
    return {
        'stats': json.loads(stats.read_text()),
        'bag': tmp / 'bag',
        'load_busy': load.busy_seconds(),
        'load_began': [t - load.deadline + load.seconds for t in load.start_times()],
        'load_cpu': load.cpu_seconds(),
    }


def test_the_load_really_loaded_every_core(loaded_run):
    # One worker per core, started within seconds (a spawned Python process), spun until the
    # end of the 6 s window; it got less than that in CPU time since it competes with the
    # graph and with whatever else runs on the machine.
    began, busy, cpu = loaded_run['load_began'], loaded_run['load_busy'], loaded_run['load_cpu']
    assert len(busy) == os.cpu_count()
    # seconds after start_load (a fresh process imports everything anew: 1.56 s once in CI,
    # with the graph running on both cores)
    assert all(0.0 < b < 3.0 for b in began), began
    span = LOAD_TO - LOAD_FROM
    assert all(b > 0.8 * (span - t) for b, t in zip(busy, began, strict=True)), (busy, began)
    assert all(c > 0.0 for c in cpu), cpu


def _recorder_tail(stamps: np.ndarray) -> int:
    """Samples missing at the end of the bag (0 when the recorder got every one)."""
    missed = N - stamps.size
    if missed:
        # The recorder runs at nice 10 and catches up from its queue; the plant waits 1 s for
        # acknowledgements before it exits, so a recorder still further behind then (an
        # overloaded machine) loses the tail. A gap anywhere else is a failure.
        warnings.warn(f'the recorder missed the last {missed} of {N} samples', stacklevel=2)
    return missed


def test_plant_published_every_sample_on_its_grid(loaded_run):
    s = loaded_run['stats']
    assert s['clock_mode'] == 'realtime'
    assert s['samples_published'] == N
    series = bags.read_series(loaded_run['bag'], {'/payload/accel': 'imu.z'})
    stamps = series['/payload/accel'].stamp_ns
    assert np.all(np.diff(stamps) == PERIOD_NS)  # the plant never skipped or repeated one
    assert 0 <= _recorder_tail(stamps) < 1000, stamps.size  # at most a tail not recorded


def test_estimator_never_integrates_a_sample_twice_and_accounts_for_the_missing(loaded_run):
    bag = loaded_run['bag']
    series = bags.read_series(
        bag, {'/payload/accel': 'imu.z', '/payload/state_estimate': 'joint:payload_velocity'}
    )
    accel = series['/payload/accel'].stamp_ns
    grid = accel[0] + PERIOD_NS * np.arange(N, dtype=np.int64)  # every sample the plant sent
    tail = _recorder_tail(accel)
    est = series['/payload/state_estimate'].stamp_ns
    assert np.all(np.isfinite(series['/payload/state_estimate'].values))
    assert np.all(np.diff(est) > 0)  # never repeats, never goes back: integrated once each
    diag = _diagnostics(bag)['/state_estimator: estimator']
    last = max(diag, key=lambda v: v['delivered'])
    for key in ('delivered', 'filled_samples', 'held_channels', 'jumps', 'rejected'):
        assert isinstance(last[key], int) and last[key] >= 0, (key, last)
    withheld = int(last.get('estimates_withheld', 0))  # stale input: estimate not published
    stale_events = int(last.get('stale_events', 0))
    # Every estimate the estimator published is in the bag, once (but for a tail the
    # recorder may not have received, as for the samples) ...
    published = last['delivered'] - withheld
    assert published - tail <= est.size <= published, (est.size, tail, last)
    # ... on the plant's sample grid (a filled sample carries the stamp of the lost one) ...
    assert np.setdiff1d(est, grid).size == 0
    # ... and every sample with no estimate is accounted for: withheld (stale input),
    # skipped by a jump (a gap too long to fill, where the filters restart), or dropped at
    # the start because one topic's first samples never reached the estimator.
    unpaired = int(last['unpaired_at_start'])
    missing = np.setdiff1d(grid, est).size - (published - est.size)
    # (a first estimate after the first sample is no gap: the chain activates once its
    # inputs flow, in realtime; those samples are counted below with the rest)
    runs = np.count_nonzero(np.diff(est) > PERIOD_NS)
    assert runs <= last['jumps'] + stale_events + int(unpaired > 0), (runs, last)
    if last['jumps'] == 0:
        assert missing == withheld + unpaired, (missing, last)
    else:
        assert missing >= withheld + unpaired, (missing, last)
    # The TDC downstream never sees a sample twice either.
    demand = bags.read_series(bag, {'/tdc/pressure_demand': 'joint:blend'})
    assert np.all(np.diff(demand['/tdc/pressure_demand'].stamp_ns) > 0)


def _plant_timeline(loaded_run):
    """Samples published, commands received, late and missing commands: at each 1 Hz report."""
    s = loaded_run['stats']
    plant = _diagnostics(loaded_run['bag'])['/plant_sim: plant']
    keys = ('samples_published', 'commands_received', 'late_commands', 'missing_commands')
    points = {tuple(int(v[k]) for k in keys) for v in plant}
    points.add(tuple(int(s[k]) for k in keys))
    return np.array(sorted(points)).T


def test_plant_counts_late_and_missing_commands_and_none_is_lost(loaded_run):
    s = loaded_run['stats']
    for key in ('missing_commands', 'late_commands', 'non_finite_commands'):
        assert isinstance(s[key], int) and s[key] >= 0, (key, s[key])
    assert s['non_finite_commands'] == 0
    assert s['missing_commands'] <= s['samples_published']
    assert s['late_commands'] <= s['commands_received']
    lat = s['latency_ms']
    assert 0 < lat['count'] <= s['commands_received'] and lat['max_ms'] >= lat['p50_ms'] > 0
    n, received, late, missing = _plant_timeline(loaded_run)
    assert np.all(np.diff(received) >= 0) and np.all(np.diff(late) >= 0)
    assert np.all(np.diff(missing) >= 0)
    # No command is lost: the plant received every command the compensator published (the
    # recorder's count), except those still in flight when it stopped listening after its
    # last sample (fewer than the loop QoS keeps, 1000) and those the recorder may not have
    # received at the end.
    topics = {t.name: t.count for t in bags.list_topics(loaded_run['bag'])}
    tail = N - topics['/payload/accel']
    assert -tail <= topics['/valve/command'] - s['commands_received'] < 1000, (topics, s)


def test_every_valve_command_is_finite_and_in_range(loaded_run):
    v = bags.read_series(loaded_run['bag'], {'/valve/command': 'float64'})['/valve/command']
    assert v.values.size > N - 1000
    assert np.all(np.isfinite(v.values))
    assert np.all((v.values >= 0.0) & (v.values <= 5.0))


def test_the_loop_recovers_after_the_load(loaded_run):
    # From the plant's 1 Hz diagnostics (cumulative counters).
    n, received, late, missing = _plant_timeline(loaded_run)

    def window(t0, t1):
        i0 = int(np.searchsorted(n, t0 * 1000, side='left'))
        i1 = int(np.searchsorted(n, t1 * 1000, side='right')) - 1
        return i0, i1

    # Commands keep coming at the sample rate, and the backlog (published - received) does not
    # build up: the loop is not left behind by what the load queued. (The bounds are loose
    # because the host pauses this VM for up to ~70 ms at a time, load or not.)
    pre, load, post = window(1.0, LOAD_FROM), window(LOAD_FROM, LOAD_TO), window(DURATION - 3, N)
    a0, a1 = post
    assert a1 - a0 >= 2, (n, received)
    assert received[a1] - received[a0] >= 0.8 * (n[a1] - n[a0]), (n, received)
    backlog = n - received
    assert np.median(backlog[a0 : a1 + 1]) < 250, backlog

    # Late and missed commands in the last 3 s: back to what the machine gives without the
    # load (the host's pauses, other processes), or at least no worse than under the load.
    def fraction(counter, window):
        i0, i1 = window
        return (counter[i1] - counter[i0]) / max(1, n[i1] - n[i0])

    for name, counter in (('late', late), ('missing', missing)):
        before, during, after = (fraction(counter, w) for w in (pre, load, post))
        print(f'{name} commands: before {before:.2%}, during {during:.2%}, last 3 s {after:.2%}')
        # (a loop left broken by the load misses most commands; the host's pauses alone
        # gave 23 % late commands in a quiet 3 s window of a CI run here)
        ok = after <= max(2.0 * before, 0.35) or after <= 1.25 * during + 0.05
        assert ok, (name, before, during, after)
