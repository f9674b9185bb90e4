"""Fault injection over the real node processes (issue "Reliability", items 1-4).

Each test starts the graph (``pneutdc_bringup.launcher``) in a DDS domain of its own, injects
a fault (a killed node, bad samples, bad parameters, an unstable gain) and asserts the safe
outcome from the recorded bag and the nodes' own reports, not only that nothing crashed.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time

import graphutil
import numpy as np
import pytest
from rosutil import Client

from pneutdc_analysis import bags
from pneutdc_analysis.graphvalues import default_config_path
from pneutdc_bringup.launcher import GraphProcess
from pneutdc_common.ros.domain import pick_domain_id

pytestmark = [pytest.mark.ros, pytest.mark.slow]

BIAS = 2.5
GRAPH = ['plant_sim', 'state_estimator', 'tdc_controller', 'actuator_compensator', 'recorder']


started, diagnostics = graphutil.started, graphutil.diagnostics
STALE, STALE_TIME = graphutil.STALE, graphutil.STALE_TIME


def test_killed_estimator_sends_the_valve_to_bias(tmp_path):
    # Item 1: kill -9 the state estimator mid-run (realtime). The compensator sees the
    # desired pressure go stale (5 samples) and holds the valve at bias; the plant runs on,
    # passive; the bag stays readable; ERROR on /diagnostics names the stale topic.
    spec = graphutil.spec(tmp_path, 'kill', clock_mode='realtime', duration=9.0)
    graph = GraphProcess(spec)
    graph.start()
    try:
        started(graph)
        time.sleep(3.0)
        graph.procs['state_estimator'].send_signal(signal.SIGKILL)
        killed_at = time.time_ns()
        assert graph.procs['plant_sim'].wait(timeout=60) == 0  # (the killed node is expected)
        time.sleep(1.5)
    finally:
        graph.stop()
    bag = tmp_path / 'kill_bag'
    s = bags.read_series(
        bag,
        {
            '/tdc/pressure_demand': 'joint:blend',
            '/valve/command': 'float64',
            '/payload/accel': 'imu.z',
        },
    )
    demand, cmd = s['/tdc/pressure_demand'], s['/valve/command']
    diag = diagnostics(bag)
    comp = [d for d in diag if d[1].endswith('actuator_compensator: compensator') and d[2] == 2]
    assert comp, 'the compensator never reported ERROR'
    first = comp[0]
    # Usually the compensator finds the demand stale (5 samples). Now and then (1 run in ~8
    # here) the plant itself stalls for ~0.5 s right at the kill (Fast DDS writing to the
    # dead reader); the compensator then trips on the pressure silence, before the plant's
    # next sample. Either way the valve must be at bias within 10 samples of the last good one.
    # the plant's own stall, from the bag: the longest wait for a plant sample around the kill
    rx = s['/payload/accel'].receive_ns
    near = rx[(rx > killed_at - 50_000_000) & (rx < killed_at + 1_000_000_000)]
    plant_gap_ms = float(np.max(np.diff(near))) / 1e6 if near.size > 1 else 0.0
    print(f'longest wait for a plant sample around the kill: {plant_gap_ms:.1f} ms')
    stalled = 'chamber/pressure: no sample for' in first[3] or plant_gap_ms > 100.0
    assert 'tdc/pressure_demand stale' in first[3] or stalled, first[3]
    last_good_rx = int(demand.receive_ns[-1])
    later = np.flatnonzero(cmd.receive_ns > last_good_rx)
    at_bias = later[cmd.values[later] == BIAS]
    assert at_bias.size, 'the valve never went to bias'
    # A burst of samples (after a stall of the plant, or of the compensator, which then takes
    # its queue at once) is judged by the wall time it arrived in, by design: a burst after
    # a pause is no staleness. So the valve must be at bias within 10 samples of the last
    # good demand in table time, or, where the samples came faster than real time, within
    # 10 ms of wall time at the compensator (table_ms - wall_ms is that excess).
    trip = first[4]
    print(f'compensator backlog at the trip: {trip["trip_backlog_ms"]} ms')
    excess_ms = 0.0
    if not stalled:
        trip_stamp, last_good = int(trip['trip_stamp_ns']), int(trip['last_demand_stamp_ns'])
        assert last_good == int(demand.stamp_ns[-1])  # the newest demand it got: nothing after
        table_ms = (trip_stamp - last_good) / 1e6
        wall_ms = (int(trip['trip_wall_ns']) - int(trip['last_demand_wall_ns'])) / 1e6
        print(
            f'last good demand -> valve at bias: {table_ms:.0f} ms of table time, '
            f'{wall_ms:.1f} ms of wall time at the compensator'
        )
        assert table_ms > 0 and min(table_ms, wall_ms) <= 10.0, (table_ms, wall_ms)
        assert wall_ms < 100.0  # 5-6 ms typically, plus any pause of the VM
        excess_ms = table_ms - wall_ms
    # in the bag, the commands of such a burst add to the count after the last good demand
    burst = int(max(0.0, plant_gap_ms - 1.0, excess_ms))
    assert at_bias[0] - later[0] <= 10 + burst, (
        f'{at_bias[0] - later[0]} valve commands after the last good demand (limit 10, '
        f'+{burst} for a burst: a plant stall of {plant_gap_ms:.1f} ms, samples '
        f'{excess_ms:.1f} ms faster than real time)'
    )
    # from the trip on, every command is the bias voltage: the plant runs passive
    after = cmd.receive_ns > int(comp[0][4]['trip_wall_ns']) + 20_000_000
    assert after.sum() > 1000 and np.all(cmd.values[after] == BIAS)
    stats = json.loads((tmp_path / 'kill_stats.json').read_text())
    assert stats['samples_published'] == 9000
    stamps = s['/payload/accel'].stamp_ns
    assert stamps.size == 9000 and np.all(np.diff(stamps) == 1_000_000)  # the bag is whole
    # the TDC switched off with ERROR: as a rule because the compensator went to its safe
    # state 5 ms after the last demand (the stale demand is named), else on the estimate;
    # where the compensator's chamber pressure stalled (above), it names that safe state.
    # Seen once (CI, 2026-12-25): the plant's samples reached the recorder with no gap
    # over 14 ms, yet none reached the compensator for 0.5 s after the kill: the stall was
    # in its reception, not in the plant (design.md F8)
    tdc = [d for d in diag if d[1].endswith('tdc_controller: tdc') and d[2] == 2]
    causes = ('tdc/pressure_demand stale', 'payload/state_estimate')
    if stalled:
        causes += ('actuator_compensator in its safe state: chamber/pressure: no sample for',)
    assert tdc and any(c in tdc[0][3] for c in causes), [d[3] for d in tdc]
    assert tdc[-1][4]['enabled'] == 'False'  # and stays off: nothing re-arms by itself
    limit_ns = 1_000_000_000 if stalled else 200_000_000
    assert killed_at < int(first[4]['trip_wall_ns']) < killed_at + limit_ns


class ValveWatch:
    """Follows ``valve/state``, ``tdc/active`` and the chain's ``/diagnostics`` in the test."""

    def __init__(self, client: Client) -> None:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
        from std_msgs.msg import Bool

        from pneutdc_common.ros.qos import LATCHED_QOS

        self.client = client
        self.state, self.fault, self.active = '', '', False
        self.reports: list[tuple[int, str, int, str]] = []  # (time ns, node, level, message)
        self.enabled_at: list[int] = []  # when the test switched the TDC on (time ns)
        node = client.node
        node.create_subscription(DiagnosticStatus, 'valve/state', self._state, LATCHED_QOS)
        node.create_subscription(Bool, 'tdc/active', self._active, LATCHED_QOS)
        node.create_subscription(DiagnosticArray, '/diagnostics', self._diag, 50)

    def _state(self, msg) -> None:
        values = {kv.key: kv.value for kv in msg.values}
        self.state, self.fault = values.get('state', ''), values.get('fault', '')

    def _active(self, msg) -> None:
        self.active = msg.data

    def _diag(self, msg) -> None:
        for st in msg.status:
            role = st.name.split(': ')[-1]
            if role in ('compensator', 'tdc'):
                self.reports.append((time.time_ns(), role, st.level[0], st.message))

    def until(self, ok, timeout: float) -> bool:
        """Spin until ``ok()`` (True) or ``timeout`` seconds (False)."""
        t_end = time.monotonic() + timeout
        while not ok():
            if time.monotonic() > t_end:
                return False
            self.client.ex.spin_once(timeout_sec=0.02)
        return True

    def spin(self, seconds: float) -> None:
        self.until(lambda: False, seconds)

    def healthy_since(self, t_ns: int, reports: int = 2) -> bool:
        """The compensator's last ``reports`` reports after ``t_ns`` are not ERROR."""
        after = [r for r in self.reports if r[0] > t_ns and r[1] == 'compensator']
        return len(after) >= reports and all(r[2] < 2 for r in after[-reports:])

    def trip_since(self, t_ns: int) -> str:
        """The first ERROR of the compensator or the TDC after ``t_ns`` ('' if none)."""
        return next((f'{r[1]}: {r[3]}' for r in self.reports if r[0] > t_ns and r[2] == 2), '')

    def driving(self) -> bool:
        """The TDC on and the valve driven, for 0.5 s on end."""
        ok = lambda: self.active and self.state == 'driving'  # noqa: E731
        return self.until(ok, 3.0) and not self.until(lambda: not ok(), 0.5)


def drive(client: Client, watch: ValveWatch, attempts: int = 3) -> tuple[int, list[str]]:
    """Re-arm as the safety docs say (TDC off, then on) until the valve is driven.

    Each try waits for the compensator to report healthy first, as an operator would. A try
    that does not drive must end in a named trip (the truthful status). Returns the time the
    TDC was switched on by the try that drove, and the trips of the tries before it.
    """
    trips: list[str] = []
    for _ in range(attempts):
        t0 = time.time_ns()
        assert watch.until(lambda t0=t0: watch.healthy_since(t0), 8.0), 'never healthy'
        assert client.enable(False).success
        watch.spin(0.5)
        on_at = time.time_ns()
        watch.enabled_at.append(on_at)
        assert client.enable(True).success
        if watch.driving():
            return on_at, trips
        watch.spin(1.0)
        trip = watch.trip_since(on_at)
        assert trip, f're-armed TDC not driving, and nothing said why: {watch.state}'
        trips.append(trip)
    raise AssertionError(f'{attempts} re-arms did not drive the valve: {trips}')


def test_stale_input_needs_an_explicit_re_arm(tmp_path):
    # Item 1: the TDC frozen for 1 s (SIGSTOP) and thawed (SIGCONT). The valve goes to bias;
    # when the demands flow again it stays there (no automatic re-arm); switching the TDC off
    # and on (the explicit enable), once /diagnostics shows the compensator healthy again,
    # brings the valve back to work. On this VM a pause of the host (up to ~56 ms) can trip a
    # freshly armed loop (the safe reaction: a named trip, valve at bias; tested elsewhere):
    # the operator then re-arms again, up to 3 times, and each failed try must say why.
    spec = graphutil.spec(tmp_path, 'stop', clock_mode='realtime', duration=30.0)
    graph = GraphProcess(spec)
    graph.start()
    client = Client(spec.domain_id)
    watch = ValveWatch(client)
    try:
        started(graph)
        start_trips: list[str] = []
        while not watch.driving():  # the premise, right before the freeze: the valve driven
            assert len(start_trips) < 3, f'the loop never drove the valve: {start_trips}'
            start_trips += drive(client, watch)[1] or ['(re-armed)']
        tdc = graph.procs['tdc_controller']
        frozen = time.time_ns()
        tdc.send_signal(signal.SIGSTOP)
        time.sleep(1.0)
        tdc.send_signal(signal.SIGCONT)
        thawed = time.time_ns()
        watch.spin(1.5)  # demands flow again; the valve must stay at bias until the re-arm
        off_at = time.time_ns()
        rearmed_at, rearm_trips = drive(client, watch)
        assert graph.procs['plant_sim'].poll() is None, 'the plant ended before the re-arm'
        graph.procs['plant_sim'].send_signal(signal.SIGINT)  # enough: end the run now
        assert graph.procs['plant_sim'].wait(timeout=60) == 0
        time.sleep(1.5)
    finally:
        client.close()
        graph.stop()
    print(
        f'start-up trips {start_trips}; re-arm trips {rearm_trips}; re-armed '
        f'{(rearmed_at - thawed) / 1e9:.1f} s after the thaw'
    )
    bag = tmp_path / 'stop_bag'
    s = bags.read_series(bag, {'/valve/command': 'float64', '/tdc/pressure_demand': 'joint:blend'})
    cmd, demand = s['/valve/command'], s['/tdc/pressure_demand']
    flowing = demand.receive_ns > thawed + 500_000_000
    assert flowing.sum() > 500  # the TDC came back
    # no automatic re-arm: every command the valve got from 0.5 s after the thaw until the
    # explicit enable is the bias (judged up to the enable, not only over the 1.5 s the test
    # waits before its re-arm starts: the recorder may get the commands of that wait late)
    first_on = min(t for t in watch.enabled_at if t > thawed)
    between = (cmd.receive_ns > thawed + 500_000_000) & (cmd.receive_ns < first_on)
    assert between.sum() > 500 and np.all(cmd.values[between] == BIAS), (between.sum(), off_at)
    late = cmd.receive_ns > rearmed_at
    assert np.any(cmd.values[late] != BIAS)  # the explicit off/on did
    diags = diagnostics(bag)
    comp = [
        d
        for d in diags
        if d[1].endswith('actuator_compensator: compensator')
        and d[2] == 2
        and frozen < d[0] < thawed + 1_000_000_000
    ]
    # The compensator names what it saw. A TDC stopped while it held the lock of a shared-memory
    # port it shares with the plant (the compensator's) blocks the plant's publishing until
    # it runs again (design.md F8; benchmarks/bench_freeze.py: 2 of 150 stops here): the
    # pressure stops too. The first trip names what the compensator saw first: the stale
    # demand (5 ms after the freeze) when the plant was still publishing then, even if it
    # stalled after (seen once in CI: the plant 0.79 s behind, the trip on the demand), or
    # the missing pressure, which is the truth only for a plant that did stall.
    held = plant_held_s(diags, frozen, thawed)
    print(f'the plant fell {held:.2f} s behind the wall clock during the freeze')
    assert comp, 'the compensator did not trip during the freeze'
    first = comp[0][3]
    if 'chamber/pressure: no sample' in first:
        assert held > 0.3, f'a pressure trip, but the plant ran on ({held:.2f} s): {first}'
    else:
        assert 'tdc/pressure_demand stale' in first, (held, first)


def plant_held_s(diags: list, frozen: int, thawed: int) -> float:
    """Seconds of table time a realtime plant lost to the wall clock across [frozen, thawed].

    From the plant's own reports (``sim_time_s``) last before the freeze and first after it,
    against the wall time they were recorded: a plant that ran on loses nothing.
    """
    plant = [(d[0], float(d[4]['sim_time_s'])) for d in diags
             if d[1].endswith('plant_sim: plant') and 'sim_time_s' in d[4]]  # fmt: skip
    before = [p for p in plant if p[0] < frozen]
    after = [p for p in plant if p[0] > thawed]
    assert before and after, 'no plant report around the freeze'
    (t0, s0), (t1, s1) = before[-1], after[0]
    return (t1 - t0) / 1e9 - (s1 - s0)


def test_bad_samples_on_every_input_are_rejected_and_counted(tmp_path):
    # Item 2: NaN, inf, out-of-range values, stamps going backwards or jumping, and garbage
    # bytes, injected on every input topic: rejected at the node boundary and counted; no
    # non-finite command ever reaches the valve. The injector is a foreign publisher: the
    # loop trips on it and stays passive.
    from pneutdc_bringup.faults import FAULT_KINDS, FaultInjector

    # 20 s: the injectors take 3-7 s to be discovered and armed and 2 s to inject, and the
    # recovery is judged over the last seconds, from 2 s after the forger left
    spec = graphutil.spec(tmp_path, 'bad', clock_mode='realtime', duration=20.0)
    graph = GraphProcess(spec)
    graph.start()
    client = Client(spec.domain_id)
    topics = [
        'payload/accel',
        'chamber/pressure',
        'payload/state_estimate',
        'tdc/pressure_demand',
        'valve/command',
    ]
    per_kind = 3
    try:
        # follow the real streams first: once the injectors publish, the loop sees foreign
        # publishers and stops producing estimates and demands
        injectors = {t: FaultInjector(client.node, t, lazy=True) for t in topics}
        t_end = time.monotonic() + 20
        while not all(i.ready for i in injectors.values()):
            client.ex.spin_once(timeout_sec=0.05)
            assert time.monotonic() < t_end and graph.failed() == {}
        for inj in injectors.values():
            inj.arm()
        while not all(i.armed for i in injectors.values()):
            client.ex.spin_once(timeout_sec=0.05)
            assert time.monotonic() < t_end and graph.failed() == {}
        # armed means our writers know the loop's readers; the readers must know our
        # writers too, or they drop what we send (best effort at once, reliable once our
        # writer is gone): a run lost every NaN and inf demand. Each node names the
        # publishers of its inputs in its reports; wait until they name us.
        me = f'/{client.node.get_name()}'
        seen_by = {
            'estimator': ('payload_accel_publishers', 'chamber_pressure_publishers'),
            'tdc': ('state_estimate_publishers',),
            'compensator': ('pressure_demand_publishers', 'chamber_pressure_publishers'),
            'plant': ('command_publishers',),
        }
        named: set[tuple[str, str]] = set()

        def on_diagnostics(msg) -> None:
            for st in msg.status:
                values = {kv.key: kv.value for kv in st.values}
                for key in seen_by.get(st.name.split(': ')[-1], ()):
                    if me in values.get(key, '').split(','):
                        named.add((st.name.split(': ')[-1], key))

        from diagnostic_msgs.msg import DiagnosticArray

        sub = client.node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 50)
        want = {(role, key) for role, keys in seen_by.items() for key in keys}
        while not want <= named:
            client.ex.spin_once(timeout_sec=0.05)
            assert time.monotonic() < t_end and graph.failed() == {}, want - named
        client.node.destroy_subscription(sub)
        t_forged = time.time_ns()
        for topic, inj in injectors.items():
            kinds = ['nan', 'inf'] if topic == 'valve/command' else FAULT_KINDS
            for kind in kinds:
                for _ in range(per_kind):
                    inj.inject(kind)
                    t_next = time.monotonic() + 0.02
                    while time.monotonic() < t_next:
                        client.ex.spin_once(timeout_sec=0.005)
        for inj in injectors.values():  # the forger leaves (item 5)
            inj.disarm()
        t_gone = time.time_ns()
        assert graph.wait_for('plant_sim', timeout=60) == 0
        time.sleep(1.5)
    finally:
        client.close()
        graph.stop()
    stats = json.loads((tmp_path / 'bad_stats.json').read_text())
    # the valve (the plant) got only finite commands inside 0-5 V
    assert stats['non_finite_commands'] == 2 * per_kind  # the injected NaN and inf commands
    assert 0.0 <= stats['applied_command_min'] and stats['applied_command_max'] <= 5.0
    bag = tmp_path / 'bad_bag'
    end = bags.read_series(bag, {'/payload/accel': 'imu.z'})['/payload/accel'].receive_ns[-1]
    last = {}  # the last reports while the plant still ran (afterwards they see it stop)
    for t, name, _level, _message, values in diagnostics(bag):
        if t <= end:
            last[name.split(': ')[-1]] = values
    est, tdc, comp = last['estimator'], last['tdc'], last['compensator']

    def count(values, key, channel):
        return json.loads(values[key].replace("'", '"')).get(channel, 0)

    for ch in ('accel', 'pressure'):
        assert count(est, 'non_finite', ch) >= 2 * per_kind  # nan and inf
        assert count(est, 'out_of_range', ch) >= per_kind
        assert count(est, 'stale_stamp', ch) >= per_kind  # backwards
        assert count(est, 'far_ahead', ch) >= per_kind  # jumps
    assert int(est['bad_messages']) >= 2 * per_kind  # garbage on both inputs
    assert count(tdc, 'non_finite', 'state') >= 2 * per_kind
    assert count(tdc, 'far_ahead', 'state') >= per_kind
    assert int(tdc['bad_messages']) >= per_kind
    assert count(comp, 'non_finite', 'demand') >= 2 * per_kind
    assert count(comp, 'out_of_range', 'demand') >= per_kind
    assert int(comp['bad_messages']) >= 2 * per_kind
    # the injector is a second publisher on the loop's topics (issue 9 item 4): the loop
    # trips and names it, and nothing re-arms after the injector is gone
    assert tdc['enabled'] == 'False' and tdc['fault'] not in ('None', ''), tdc['fault']
    named = [m for _, _, level, m, _ in diagnostics(bag) if level == 2 and '2 publishers' in m]
    assert named, 'no ERROR named the second publisher'
    # item 5: far-ahead and backward stamps never lock the genuine stream out: once the forger
    # has gone, the estimator and the TDC take every real sample again (their pairers resync
    # on the real stream; the estimate is published again), while TDC stays off
    settled = t_gone + 2 * 1_000_000_000
    later = {
        role: [
            (t, v) for t, n, _, _, v in diagnostics(bag) if n.endswith(role) and settled < t <= end
        ]
        for role in ('estimator', 'tdc')
    }
    plant_rx = bags.read_series(bag, {'/payload/accel': 'imu.z'})['/payload/accel'].receive_ns
    print(f'forger gone {(end - t_gone) / 1e9:.1f} s before the plant ended')
    for role, reports in later.items():
        assert len(reports) >= 3, (role, len(reports), (end - settled) / 1e9)
        (t0, v0), (t1, v1) = reports[0], reports[-1]
        taken = int(v1['delivered']) - int(v0['delivered'])
        sent = int(np.count_nonzero((plant_rx > t0) & (plant_rx <= t1)))  # the real stream
        assert taken >= 0.95 * sent > 0, (role, taken, sent)
        if role == 'tdc':
            assert v1['enabled'] == 'False', v1['fault']  # nothing re-armed it
    (t0, v0), (t1, v1) = later['estimator'][0], later['estimator'][-1]
    assert int(v1['estimates_withheld']) == int(v0['estimates_withheld'])  # published again
    # and from the TDC's trip on nothing but the bias reaches the valve (forged demands paired
    # with forged pressures once drove it 0-5 V after the trip): every finite command in the
    # bag from 20 ms after the TDC's first ERROR (the recorder takes /diagnostics and the
    # commands on two topics, in no fixed order: a command of a sample paired before the trip
    # can arrive after the ERROR; CI saw one, 2.513 V; the kill test allows the same 20 ms)
    errors = [(t, n) for t, n, level, _, _ in diagnostics(bag) if level == 2 and t > t_forged]
    tdc_trip = min(t for t, n in errors if n.endswith('tdc'))
    cmd = bags.read_series(bag, {'/valve/command': 'float64'})['/valve/command']
    after = (cmd.receive_ns > tdc_trip + 20_000_000) & np.isfinite(cmd.values)
    assert after.sum() > 5000 and np.all(cmd.values[after] == BIAS), np.unique(cmd.values[after])
    # the injected values are no drift of the chamber held at bias (nor a NaN in its figure)
    drifts = [m for _, _, level, m, _ in diagnostics(bag) if 'drifts by' in m]
    assert not drifts, drifts


def test_bad_parameters_are_refused_at_start_and_live_with_a_reason(tmp_path):
    # Item 3: through a real parameter client, and at start-up with one clear line, exit 2.
    env = dict(
        os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(pick_domain_id())
    )
    cfg = str(default_config_path())

    def start(module, *params):
        args = [sys.executable, '-m', module, '--ros-args', '--params-file', cfg]
        for p in params:
            args += ['-p', p]
        return subprocess.run(args, env=env, capture_output=True, text=True, timeout=60)

    bad_start = [
        (
            'pneutdc_controller.tdc_controller_node',
            'tdc_controller:delay_samples:=0',
            'delay_samples',
        ),
        ('pneutdc_controller.tdc_controller_node', 'tdc_controller:gain:=80000.0', '(0, 69102)'),
        (
            'pneutdc_controller.tdc_controller_node',
            'tdc_controller:gian:=20000.0',
            'did you mean gain',
        ),
        (
            'pneutdc_controller.state_estimator_node',
            'state_estimator:lowpass_cutoff:=600.0',
            'Nyquist',
        ),
        (
            'pneutdc_actuator.compensator_node',
            'actuator_compensator:proportional_gain:=-1.0',
            'proportional_gain',
        ),
    ]
    for module, param, words in bad_start:
        proc = start(module, param)
        out = proc.stdout + proc.stderr
        assert proc.returncode == 2, (param, out[-500:])
        assert words in out and 'Traceback' not in out, (param, out[-500:])
    # live: start the nodes and set parameters through the ROS parameter service
    domain = int(env['ROS_DOMAIN_ID'])
    procs = [
        subprocess.Popen(
            [sys.executable, '-m', m, '--ros-args', '--params-file', cfg],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for m in ('pneutdc_controller.tdc_controller_node', 'pneutdc_actuator.compensator_node')
    ]
    client = Client(domain)
    try:
        cases = [
            ('tdc_controller', 'gain', 80000.0, False, '(0, 69102)'),
            ('tdc_controller', 'gain', -5.0, False, ''),
            ('tdc_controller', 'reference_frequency', 0.0, False, ''),
            ('tdc_controller', 'reference_damping', -0.1, False, ''),
            ('tdc_controller', 'delay_samples', 2, False, 'read-only'),
            ('tdc_controller', 'gain', 39714.0, True, ''),  # above m/Ap: accepted, warned
            ('tdc_controller', 'gain', 30000.0, True, ''),
            ('actuator_compensator', 'proportional_gain', -1.0, False, ''),
            ('actuator_compensator', 'derivative_gain', -0.1, False, ''),
            ('actuator_compensator', 'proportional_gain', 10.0, True, ''),
        ]
        for node, name, value, ok, words in cases:
            res = client.set_parameter(node, name, value).results[0]
            assert res.successful is ok, (node, name, value, res.reason)
            if not ok:
                assert res.reason, (node, name)
                assert words.lower() in res.reason.lower(), (name, res.reason)
    finally:
        client.close()
        logs = []
        for p in procs:
            p.send_signal(signal.SIGINT)
            logs.append(p.communicate(timeout=10)[1])
    assert any('exceeds m/Ap = 34551' in text for text in logs)  # the warning for 39714


def test_unstable_gain_trips_tdc_and_the_table_ends_passive(tmp_path):
    # Item 4: b = 66 000 is inside (0, 2 m/Ap) but unstable with the 13 ms actuator. The
    # divergence detector switches TDC off; the valve holds its bias; the table ends passive.
    spec = graphutil.spec(tmp_path, 'div', clock_mode='lockstep', duration=10.0)
    spec.overrides['tdc_controller']['gain'] = 66000.0
    graph = GraphProcess(spec)
    graph.start()
    try:
        assert graph.wait_for('plant_sim', timeout=120) == 0
        time.sleep(1.5)
    finally:
        graph.stop()
    bag = tmp_path / 'div_bag'
    s = bags.read_series(
        bag,
        {
            '/tdc/pressure_demand': 'joint:blend',
            '/valve/command': 'float64',
            '/payload/accel': 'imu.z',
        },
    )
    blend = s['/tdc/pressure_demand'].values
    off = np.flatnonzero(blend == 0.0)
    assert off.size and off[0] < 2000  # tripped within 2 s
    assert np.all(blend[off[0] :] == 0.0)  # and stayed off
    cmd = s['/valve/command'].values
    assert np.all(cmd[off[0] + 2 :] == BIAS)
    from pneutdc_analysis.graphvalues import graph_values
    from pneutdc_analysis.runs import simulate

    passive = simulate(graph_values(), 'passive', 10.0, 0.0)['payload_accel'][5000:]
    tail = s['/payload/accel'].values[5000:]
    assert np.std(tail) < 2.0 * np.std(passive)
    errors = [d for d in diagnostics(bag) if d[1].endswith('tdc_controller: tdc') and d[2] == 2]
    assert errors and 'divergence' in errors[0][3]
    assert not math.isnan(float(np.std(tail)))
