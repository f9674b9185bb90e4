"""The rig and the controller on two hosts (issue 14): network namespaces joined by a veth.

Host a (the rig side: ``plant_sim``, or ``sensor_bridge`` with ``fake_daq``) and host b (the
controller chain and the recorder) are two network namespaces made by
:class:`pneutdc_bringup.hosts.TwoHosts`; DDS discovers across the link (SUBNET, UDPv4).
The namespaces are deleted when a test ends, whatever happens; the tests need root and
``ip netns`` and skip with the reason where they are missing.
"""

from __future__ import annotations

from dataclasses import replace
import json
import os
from pathlib import Path
import re
import subprocess
import sys
import threading
import time

import graphutil
import numpy as np
import pytest

from pneutdc_analysis import bags
from pneutdc_analysis.graphvalues import default_config_path
from pneutdc_bringup import hosts as hostmod
from pneutdc_bringup import launcher
from pneutdc_bringup.launcher import GraphProcess, LaunchSpec

REASON = hostmod.unavailable()
needs_hosts = pytest.mark.skipif(REASON is not None, reason=f'two hosts: {REASON}')
BIAS = graphutil.BIAS


def _own_netns() -> list[str]:
    out = subprocess.run(['ip', 'netns', 'list'], capture_output=True, text=True).stdout
    prefix = f'{hostmod.NETNS_PREFIX}{os.getpid()}-'
    return [line.split()[0] for line in out.splitlines() if line.startswith(prefix)]


@pytest.fixture
def two_hosts():
    with hostmod.TwoHosts() as h:
        yield h
    assert not [n for n in _own_netns() if n in h.names.values()], 'a namespace was left'


# -- the helper ---------------------------------------------------------------------------
@needs_hosts
def test_two_hosts_talk_over_the_link_only_and_are_deleted_even_on_failure():
    names = None
    with pytest.raises(RuntimeError, match='boom'):
        with hostmod.TwoHosts() as h:
            names = set(h.names.values())
            assert names <= set(_own_netns())
            got = h.run('a', ['ip', '-4', '-o', 'addr', 'show', 'dev', hostmod.LINK]).stdout
            assert f'{h.address("a")}/24' in got
            # UDP from a to b arrives while the link is up, not while it is down
            rx = (
                'import socket,sys;s=socket.socket(socket.AF_INET,socket.SOCK_DGRAM);'
                's.bind(("0.0.0.0",7401));s.settimeout(float(sys.argv[1]));'
                'print("ready",flush=True);print(s.recv(64).decode())'
            )
            tx = (
                'import socket,sys;s=socket.socket(socket.AF_INET,socket.SOCK_DGRAM);'
                '[s.sendto(b"hello",(sys.argv[1],7401)) for _ in range(20)]'
            )

            def exchange() -> str:
                recv = subprocess.Popen(
                    [*h.prefix('b'), sys.executable, '-c', rx, '1.0'],
                    stdout=subprocess.PIPE,
                    stderr=subprocess.DEVNULL,
                    text=True,
                )
                assert recv.stdout is not None and recv.stdout.readline() == 'ready\n'
                h.run('a', [sys.executable, '-c', tx, h.address('b')], check=False)
                return recv.communicate(timeout=10)[0].strip()

            assert exchange() == 'hello'
            h.set_link(False)
            assert exchange() == ''
            h.set_link(True)
            assert exchange() == 'hello'
            raise RuntimeError('boom')
    assert names and not names & set(_own_netns())  # deleted although the block failed


@needs_hosts
def test_stale_namespaces_of_a_dead_process_are_removed_and_no_one_elses():
    dead = subprocess.Popen(['true'])
    dead.wait()
    stale = f'{hostmod.NETNS_PREFIX}{dead.pid}-1a'
    foreign = f'pneutdcx-{dead.pid}-1a'  # not ours: never touched
    subprocess.run(['ip', 'netns', 'add', stale], check=True)
    subprocess.run(['ip', 'netns', 'add', foreign], check=True)
    try:
        assert stale in hostmod.remove_stale()
        listed = subprocess.run(['ip', 'netns', 'list'], capture_output=True, text=True).stdout
        assert stale not in listed and foreign in listed
    finally:
        subprocess.run(['ip', 'netns', 'delete', stale], capture_output=True)
        subprocess.run(['ip', 'netns', 'delete', foreign], capture_output=True)


def test_without_root_the_reason_is_one_line(monkeypatch):
    monkeypatch.setattr(os, 'geteuid', lambda: 1000)
    reason = hostmod.unavailable()
    assert reason is not None and 'root' in reason and '\n' not in reason
    with pytest.raises(hostmod.ConfigurationError, match='two hosts: .*root'):
        hostmod.TwoHosts().__enter__()


def test_a_node_on_a_host_runs_in_its_namespace_with_subnet_discovery_over_udp():
    spec = LaunchSpec(
        nodes=['plant_sim', 'state_estimator'],
        params_file=default_config_path(),
        hosts={'plant_sim': 'nsa', 'state_estimator': 'nsb'},
        rt_priority=50,
        cpus='1',
    )
    cmd = launcher.node_command(spec, 'plant_sim')
    assert cmd[:4] == ['ip', 'netns', 'exec', 'nsa'] and cmd[4:6] == ['taskset', '-c']
    env = launcher.node_environment(spec, 'state_estimator', {'ROS_LOCALHOST_ONLY': '1'})
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET' and 'ROS_LOCALHOST_ONLY' not in env
    assert env['FASTDDS_BUILTIN_TRANSPORTS'] == 'UDPv4'
    assert spec.manager_netns() == 'nsb'
    one = LaunchSpec(nodes=['plant_sim'], params_file=default_config_path(), transport='SHM')
    assert launcher.node_command(one, 'plant_sim')[0] == sys.executable
    assert launcher.node_environment(one, 'plant_sim', {})['FASTDDS_BUILTIN_TRANSPORTS'] == 'SHM'
    with pytest.raises(launcher.ConfigurationError, match='no network namespace for recorder'):
        LaunchSpec(
            nodes=['plant_sim', 'recorder'], params_file=spec.params_file, hosts={'plant_sim': 'a'}
        )


def test_a_transport_on_one_host_with_localhost_discovery_is_refused_not_ignored(capsys):
    # With ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (the launcher's default on one host)
    # rmw_fastrtps sets its own transports and FASTDDS_BUILTIN_TRANSPORTS has no effect.
    one = LaunchSpec(nodes=['plant_sim'], params_file=default_config_path(), transport='UDPv4')
    local = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    with pytest.raises(launcher.ConfigurationError, match='transport UDPv4: no effect with RO'):
        launcher.node_environment(one, 'plant_sim', local)
    with pytest.raises(launcher.ConfigurationError, match='no effect'):
        GraphProcess(replace(one, log_dir=None)).start()  # refused before a process starts
    subnet = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}
    assert launcher.node_environment(one, 'plant_sim', subnet)['FASTDDS_BUILTIN_TRANSPORTS'] == (
        'UDPv4'
    )
    assert launcher.main(['--duration', '1', '--transport', 'SHM']) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith('pneutdc-launch: error: transport SHM: no effect with'), err
    assert not any('exited' in line for line in err)


def _sockets(pid: int) -> int:
    n = 0
    for fd in Path(f'/proc/{pid}/fd').iterdir():
        try:
            n += os.readlink(fd).startswith('socket:')
        except OSError:  # closed since the listing
            pass
    return n


def _shm_segments(pid: int) -> set[str]:
    maps = open(f'/proc/{pid}/maps').read().splitlines()
    return {m.split()[-1] for m in maps if '/dev/shm/fastrtps_' in m}


@pytest.mark.ros
@pytest.mark.parametrize(('transport', 'shm'), [('UDPv4', False), ('SHM', True)])
def test_a_transport_chosen_on_one_host_takes_effect(monkeypatch, tmp_path, transport, shm):
    # Must show the setting is honoured: a real node process maps Fast DDS's shared-memory
    # segments exactly when shared memory is among its transports.
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SUBNET')
    spec = LaunchSpec(
        nodes=['state_estimator'],
        params_file=default_config_path(),
        domain_id=graphutil.pick_domain_id(),
        log_dir=tmp_path,
        manage_lifecycle=False,
        transport=transport,
    )
    graph = GraphProcess(spec)
    graph.start()
    try:
        pid = graph.procs['state_estimator'].pid
        t_end = time.monotonic() + 30
        while _sockets(pid) < 3:  # the DDS participant is up: its UDP sockets are open
            assert graph.failed() == {} and time.monotonic() < t_end, graph.log('state_estimator')
            time.sleep(0.1)
        time.sleep(1.0)
        assert bool(_shm_segments(pid)) is shm, _shm_segments(pid)
    finally:
        graph.stop()


@pytest.mark.parametrize(
    ('args', 'line'),
    [
        (['--host-a', 'x'], '--host-a and --host-b: give both'),
        (['--host-a-nodes', 'plant_sim'], '--host-a-nodes: only with --host-a and --host-b'),
        (['--host-a', 'pneutdc-no-such-a', '--host-b', 'pneutdc-no-such-b'], 'no such network'),
        (['--fake-daq'], '--fake-daq: only with --rig'),
    ],
)
def test_the_two_host_options_are_refused_with_one_line(args, line, capsys):
    assert launcher.main(['--duration', '1', *args]) == 2
    err = capsys.readouterr().err.strip()
    assert '\n' not in err and err.startswith('pneutdc-launch: error: ') and line in err, err


@needs_hosts
def test_the_chain_cannot_be_put_on_host_a(two_hosts, capsys):
    args = ['--host-a', two_hosts.netns('a'), '--host-b', two_hosts.netns('b')]
    assert launcher.main([*args, '--host-a-nodes', 'plant_sim,tdc_controller']) == 2
    assert 'the chain (state_estimator' in capsys.readouterr().err


# -- the graph across the two hosts -------------------------------------------------------
def _payload(bag) -> tuple[np.ndarray, np.ndarray]:
    s = bags.read_series(bag, {'/payload/accel': 'imu.z'})['/payload/accel']
    return s.stamp_ns, s.values


@needs_hosts
@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(120)
@pytest.mark.parallel  # lockstep: no bound on the wall clock
def test_lockstep_across_hosts_equals_lockstep_on_one_host_bit_for_bit(tmp_path, two_hosts):
    # one host: a process per node; across: the recommended grouping (the chain in one
    # process on host b, its messages in-process), so the grouping is held to it too
    one = graphutil.spec(tmp_path, 'one', duration=2.0)
    across = graphutil.spec(tmp_path, 'across', duration=2.0)
    across = replace(
        across,
        hosts={
            'plant_sim': two_hosts.netns('a'),
            **{n: two_hosts.netns('b') for n in graphutil.GRAPH if n != 'plant_sim'},
        },
        compose='per-mount',
        intra_process=True,
    )
    results: dict[str, object] = {}

    def run(name: str, spec: LaunchSpec) -> None:
        try:
            results[name] = launcher.launch(spec, timeout=90)[0]
        except BaseException as exc:  # reported below
            results[name] = exc

    # the two runs at once (lockstep does not depend on timing; each has its own domain)
    threads = [threading.Thread(target=run, args=a) for a in (('one', one), ('across', across))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=110)
    assert results == {'one': 0, 'across': 0}, results
    log = (tmp_path / 'across_logs' / 'plant_sim.log').read_text()
    assert 'finished: 2000 samples' in log and ', 0 missing' in log, log[-600:]
    chain = (tmp_path / 'across_logs' / 'chain.log').read_text()  # one process, in-process
    assert 'in-process:' in chain and ' 0 messages delivered' not in chain, chain[-600:]
    s1, a1 = _payload(tmp_path / 'one_bag')
    s2, a2 = _payload(tmp_path / 'across_bag')
    assert a1.size == 2000 and np.any(a1 != 0.0)
    assert np.array_equal(s1, s2)
    assert a1.tobytes() == a2.tobytes()  # bit for bit
    # the valve commands too, but for the last one or two: the chain is deactivated right
    # after the last sample, so whether its answer is still sent depends on timing
    c1, c2 = (
        bags.read_series(tmp_path / f'{n}_bag', {'/valve/command': 'float64'})['/valve/command']
        for n in ('one', 'across')
    )
    n = min(c1.values.size, c2.values.size) - 1
    assert n >= 1990 and c1.values[:n].tobytes() == c2.values[:n].tobytes()


def _across(spec: LaunchSpec, two_hosts) -> LaunchSpec:
    """``spec`` with plant_sim on host a and every other node on host b."""
    a, b = two_hosts.netns('a'), two_hosts.netns('b')
    return replace(spec, hosts={n: a if n == 'plant_sim' else b for n in spec.nodes})


def _log_times(text: str, pattern: str) -> list[float]:
    """Wall times [s] of the log lines of ``text`` that contain ``pattern``."""
    out = []
    for line in text.splitlines():
        m = re.match(r'\[\w+\] \[(\d+\.\d+)\]', line)
        if m and pattern in line:
            out.append(float(m.group(1)))
    return out


@needs_hosts
@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(120)
def test_link_down_sends_the_valve_to_bias_on_the_rig_side_and_nothing_re_arms(
    tmp_path, two_hosts
):
    # Realtime, plant_sim (the rig side) on host a, the chain and the recorder on host b.
    # The link goes down for 1 s: the plant puts the valve at bias on its own command
    # timeout (10 samples), the chain trips. When the link is back, DDS first retransmits
    # what the link lost (reliable loop topics) and the samples flow again, but the TDC
    # stays off until the operator's explicit enable (from host b), which resumes it.
    spec = graphutil.spec(tmp_path, 'down', clock_mode='realtime', duration=12.0)
    spec = _across(spec, two_hosts)
    graph = GraphProcess(spec)
    try:
        graph.start()
        graphutil.started(graph)
        time.sleep(2.5)
        down_mono, down = time.monotonic_ns(), time.time()
        two_hosts.set_link(False)
        time.sleep(1.0)
        two_hosts.set_link(True)
        up = time.time()
        # DDS retransmits what the link lost first (reliable loop topics; 0.1-1 s in
        # bench_hosts.py), then the samples flow again; nothing may re-arm by itself
        time.sleep(4.0)
        assert graph.enable(False)[0]  # the operator's explicit off/on, on host b
        time.sleep(0.3)
        enabled = time.time()
        ok, message = graph.enable(True)
        assert ok, message
        assert graph.wait_for('plant_sim', timeout=40) == 0
        time.sleep(1.5)
    finally:
        graph.stop()
    assert graph.failed() == {}
    stats = json.loads((tmp_path / 'down_stats.json').read_text())
    # the rig side went safe on its own: its command timeout, during the outage
    events = [e for e in stats['command_timeout_history_ns'] if e[1] > down_mono]
    assert events, stats['command_timeout_history_ns']
    last_cmd, tripped, returned = events[0]
    reaction_ms = (tripped - down_mono) / 1e6
    print(f'link down -> valve at bias on the rig side (plant clock): {reaction_ms:.1f} ms')
    assert 0 < reaction_ms < 500  # 10 ms typically; precise figures: bench_hosts.py
    assert 9.0 < (tripped - last_cmd) / 1e6 < 500  # > 10 samples without a command
    assert returned is not None and returned > down_mono + 0.9e9  # commands came back
    assert 500 < stats['bias_on_command_timeout'] < 5000  # ~1000 for 1 s down at 1 kHz
    assert stats['non_finite_commands'] == 0
    assert 0.0 <= stats['applied_command_min'] and stats['applied_command_max'] <= 5.0
    assert 'valve/command: none for 10 samples: valve at bias' in graph.log('plant_sim')
    bag = tmp_path / 'down_bag'
    diag = graphutil.diagnostics(bag)
    # the controller side tripped, and says why
    comp = [d for d in diag if d[1].endswith('actuator_compensator: compensator') and d[2] == 2]
    tdc = [d for d in diag if d[1].endswith('tdc_controller: tdc') and d[2] == 2]
    assert comp and 'chamber/pressure' in comp[0][3], comp[:1]
    # (the TDC misses its estimate, or sees the compensator trip on the pressure first)
    assert tdc and any(t in tdc[0][3] for t in ('payload/state_estimate', 'chamber/pressure'))
    assert down * 1e9 < comp[0][0] < up * 1e9 + 8e9
    # by the stamp of the sample each answers (the plant's wall clock schedule; the
    # recorder, at nice 10, receives late, in bursts)
    topic = '/valve/command_stamped'
    cmd = bags.read_series(bag, {topic: 'joint:valve_voltage'})[topic]
    assert np.all(np.isfinite(cmd.values)) and cmd.values.min() >= 0 and cmd.values.max() <= 5
    before = cmd.stamp_ns < down * 1e9
    assert before.sum() > 1000 and np.any(cmd.values[before] != BIAS)  # it was isolating
    # the TDC: off from the trip until the explicit enable, although the samples flowed
    # again (the enable would have been refused without estimates); its own log's wall
    # times, since under load the plant's stamps fall behind the wall clock
    tdc_log = graph.log('tdc_controller')
    trip = [t for t in _log_times(tdc_log, 'TDC tripped off') if t > down - 0.1]
    back = [t for t in _log_times(tdc_log, 'TDC ramping on') if t > trip[0]]
    assert trip and trip[0] < up + 8.0, tdc_log[-1500:]
    assert back and back[0] > enabled - 0.05, 'the TDC re-armed by itself'
    print(f'enable -> TDC ramping on: {back[0] - enabled:.3f} s')
    assert back[0] - enabled < 2.0
    demand = bags.read_series(bag, {'/tdc/pressure_demand': 'joint:blend'})
    blend = demand['/tdc/pressure_demand'].values
    assert blend[0] == 0.0 and np.any(blend > 0)
    on = np.flatnonzero(np.diff((blend > 0).astype(int)) == 1)  # off -> on
    assert on.size >= 2  # at the start, and after the explicit enable
