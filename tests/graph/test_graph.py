"""The node graph over real processes and loopback DDS (issue: ROS 2 node graph, must show 1-2).

Every test starts the real nodes as separate processes (``pneutdc_bringup.launcher``) in a
DDS domain of its own (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``), records a bag with the
recorder node, and checks the bag and the analysis.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import subprocess
import sys
import time

import numpy as np
import pytest

from pneutdc_analysis import bags
from pneutdc_analysis.graphvalues import default_config_path, graph_values
from pneutdc_analysis.runs import simulate
from pneutdc_analysis.transmissibility import analyse_bags
from pneutdc_bringup.launcher import LaunchSpec, experiment_overrides, launch
from pneutdc_common.ros.domain import pick_domain_id

pytestmark = [pytest.mark.ros, pytest.mark.slow]

DURATION = 8.0
GRAPH = ('plant_sim', 'state_estimator', 'tdc_controller', 'actuator_compensator', 'recorder')


def _spec(tmp: Path, name: str, **plant: object) -> LaunchSpec:
    return LaunchSpec(
        nodes=GRAPH,
        params_file=default_config_path(),
        overrides=experiment_overrides(
            'lockstep', DURATION, bag=tmp / f'{name}_bag', extra={'plant_sim': plant}
        ),
        domain_id=pick_domain_id(),
        log_dir=tmp / f'{name}_logs',
    )


@pytest.fixture(scope='module')
def offline():
    """The offline simulator's record of the same configuration and seed."""
    return simulate(graph_values(), 'all', DURATION, 0.0)


@pytest.fixture(scope='module')
def graph_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('graph')
    spec = _spec(tmp, 'active')
    status, graph = launch(spec, timeout=240)
    assert status == 0, {n: graph.log(n)[-2000:] for n in spec.nodes}
    return tmp / 'active_bag', graph


@pytest.mark.parallel  # lockstep: no bound on the wall clock
def test_lockstep_graph_reproduces_the_offline_simulator(graph_run, offline):
    # Must show 1: same seed and configuration -> payload acceleration equal within 1e-9.
    bag, _ = graph_run
    s = bags.read_series(
        bag, {'/payload/accel': 'imu.z', '/valve/command': 'float64', '/base/accel': 'imu.z'}
    )
    n = int(DURATION * 1000)
    payload = s['/payload/accel'].values
    assert payload.size == n
    ref = offline['payload_accel']
    assert np.max(np.abs(payload - ref)) <= 1e-9 * np.max(np.abs(ref))
    assert np.array_equal(s['/base/accel'].values, offline['base_accel'])
    commands = s['/valve/command'].values
    assert np.allclose(commands[:n], offline['valve_voltage'], rtol=1e-9, atol=0)
    # after the plant's last sample the compensator sees the pressure stop: bias, safe
    assert np.all(commands[n:] == 2.5) and commands.size <= n + 1
    stamps = s['/payload/accel'].stamp_ns
    assert np.all(np.diff(stamps) == 1_000_000) and stamps[0] == 0


@pytest.mark.parallel  # lockstep: no bound on the wall clock
def test_bag_holds_every_loop_topic_with_qos_and_type_hashes(graph_run):
    bag, _ = graph_run
    topics = {t.name: t for t in bags.list_topics(bag)}
    n = int(DURATION * 1000)
    for name in (
        '/base/accel',
        '/payload/accel',
        '/chamber/pressure',
        '/payload/state_estimate',
        '/tdc/pressure_demand',
        '/valve/command',
    ):
        # + the compensator's bias command once the plant's samples stop
        expected = (n, n + 1) if name == '/valve/command' else (n,)
        assert topics[name].count in expected, name
        assert topics[name].type_hash.startswith('RIHS01_'), name
        assert topics[name].qos[0].reliability == 'reliable'
    assert topics['/tdc/active'].count >= 1
    assert topics['/diagnostics'].count >= 4
    meta = (bag / 'metadata.yaml').read_text()
    assert meta.count('RIHS01_') >= 8  # a type hash per connection


@pytest.mark.parallel  # lockstep: no bound on the wall clock
def test_every_node_reports_on_diagnostics(graph_run):
    bag, _ = graph_run
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    names = set()
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = [c for c in reader.connections if c.topic == '/diagnostics']
        for conn, _, raw in reader.messages(connections=conns):
            for st in reader.deserialize(raw, conn.msgtype).status:
                names.add(st.name.split(':')[0])
    assert {
        '/plant_sim',
        '/state_estimator',
        '/tdc_controller',
        '/actuator_compensator',
        '/recorder',
    } <= names


@pytest.mark.parallel  # lockstep: no bound on the wall clock
def test_bag_analysis_writes_the_simulator_summary(graph_run, offline, tmp_path):
    # The bag analysis gives the same numbers as the analysis of the offline record.
    bag, _ = graph_run
    from pneutdc_analysis.report import Record, analyse_transmissibility

    summary = analyse_bags(None, bag, tmp_path, resolution=1.0, plots=False)
    ref = analyse_transmissibility(
        None, Record(offline['base_accel'], offline['payload_accel'], 1000.0), resolution=1.0
    ).summary
    for key in ('rms_1.6-10Hz', 'rms_1.6-100Hz', 'peak_frequency', 'averages'):
        assert summary['active'][key] == pytest.approx(ref['active'][key], rel=1e-9)
    assert summary['data_quality']['active']['payload']['gaps'] == 0
    assert json.loads((tmp_path / 'summary.json').read_text())['source'] == 'rosbag2'


@pytest.mark.parallel  # lockstep: no bound on the wall clock
def test_transmissibility_cli_errors_are_one_clear_line(graph_run, tmp_path):
    bag, _ = graph_run

    def cli(*args):
        return subprocess.run(
            [sys.executable, '-m', 'pneutdc_analysis.transmissibility', *args],
            capture_output=True,
            text=True,
            timeout=120,
        )

    proc = cli('--active', str(bag), '--payload-topic', '/nope', '--out', str(tmp_path / 'a'))
    assert proc.returncode == 2 and 'Traceback' not in proc.stderr
    assert '/nope' in proc.stderr and '/payload/accel' in proc.stderr  # lists what is there
    proc = cli(
        '--active', str(bag), '--payload-topic', '/chamber/pressure', '--out', str(tmp_path / 'b')
    )
    assert proc.returncode == 2 and 'FluidPressure' in proc.stderr and 'Imu' in proc.stderr
    for skip in ('-1', 'nan', 'inf'):  # (-1 once went into summary.json as the start)
        proc = cli('--active', str(bag), '--skip', skip, '--out', str(tmp_path / 's'))
        assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
        assert f'--skip must be a number >= 0, got {float(skip)}' in proc.stderr, proc.stderr
    proc = cli('--active', str(bag), '--resolution', '0.05', '--out', str(tmp_path / 'c'))
    assert proc.returncode == 2 and 'too short' in proc.stderr
    proc = cli('--active', str(bag), '--out', str(tmp_path / 'd'), '--no-plots')
    assert proc.returncode == 0, proc.stderr
    assert 'active' in proc.stdout


@pytest.mark.parallel  # lockstep: no bound on the wall clock
@pytest.mark.parametrize('intra', [False, True], ids=['dds', 'in_process'])
def test_single_process_graph_gives_the_same_record(tmp_path, offline, intra):
    # --single-process: every node in one process on one executor; lockstep stays exact,
    # also with the messages delivered in-process (--intra-process, design.md F9)
    spec = _spec(tmp_path, 'single')
    env = dict(
        os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(spec.domain_id)
    )
    code = subprocess.run(
        [
            sys.executable,
            '-c',
            'import sys; from pneutdc_bringup.launcher import main; sys.exit(main(sys.argv[1:]))',
            '--single-process',
            '--duration',
            str(DURATION),
            '--record',
            str(tmp_path / 'bag1'),
            '--domain-id',
            str(spec.domain_id),
            *(['--intra-process'] if intra else []),
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert code.returncode == 0, code.stderr[-3000:]
    s = bags.read_series(tmp_path / 'bag1', {'/payload/accel': 'imu.z'})
    assert np.array_equal(s['/payload/accel'].values, offline['payload_accel'])


def test_realtime_graph_runs_and_tdc_can_be_switched_live(tmp_path):
    # Realtime mode, TDC switched on with ~/enable and a gain refused live with its reason.
    # set up as a lab's realtime loop is recommended (SCHED_FIFO, one CPU:
    # tests/graph/graphutil.py; the chain in one process, its messages in-process:
    # docs/benchmarks.md); the other realtime graph tests run a process per node
    from dataclasses import replace

    import graphutil
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_srvs.srv import SetBool

    spec = graphutil.spec(tmp_path, 'rt', clock_mode='realtime', duration=12.0)
    spec = replace(spec, compose='per-mount', intra_process=True)
    spec.overrides['tdc_controller']['enabled'] = False
    from pneutdc_bringup.launcher import GraphProcess

    graph = GraphProcess(spec)
    graph.start()
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=spec.domain_id)
    node = rclpy.create_node('test_client', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        enable = node.create_client(SetBool, '/tdc_controller/enable')
        params = node.create_client(SetParameters, '/tdc_controller/set_parameters')
        t_end = time.monotonic() + 30
        while not (enable.service_is_ready() and params.service_is_ready()):
            ex.spin_once(timeout_sec=0.1)
            assert time.monotonic() < t_end, 'tdc_controller services never appeared'

        def call(client, request):
            future = client.call_async(request)
            while not future.done():
                ex.spin_once(timeout_sec=0.1)
            return future.result()

        def set_gain(value):
            p = Parameter(
                name='gain',
                value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value),
            )
            return call(params, SetParameters.Request(parameters=[p])).results[0]

        bad = set_gain(80000.0)
        assert not bad.successful and '(0, 69102)' in bad.reason
        assert set_gain(30000.0).successful
        # switched on 3 s into the plant's 12 s run, and the plant still running after: the
        # services can be found late under load, and a TDC switched on after the run leaves
        # blend 0 throughout the bag
        graphutil.started(graph)
        time.sleep(3.0)
        res = call(enable, SetBool.Request(data=True))
        assert res.success and 'on' in res.message
        assert 'finished: ' not in graph.log('plant_sim'), 'TDC switched on after the run'
        assert graph.wait_for('plant_sim', timeout=60) == 0
        time.sleep(1.5)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        graph.stop()
    s = bags.read_series(
        tmp_path / 'rt_bag', {'/tdc/pressure_demand': 'joint:blend', '/payload/accel': 'imu.z'}
    )
    blend = s['/tdc/pressure_demand'].values
    # off, then switched on live (the TDC's and compensator's logs say why if not)
    why = graph.log('chain')[-4000:]
    assert blend[0] == 0.0 and blend[-1] == 1.0, why
    stamps = s['/payload/accel'].stamp_ns
    assert np.all(np.diff(stamps) == 1_000_000)  # realtime stamps are the sample times
    plant_log = graph.log('plant_sim')
    assert 'finished: 12000 samples' in plant_log
    # The plant acted on the command of sample k - 1 at sample k, as the offline loop does:
    # replayed with that latency from the recorded commands, its pressure fits the recorded
    # one better than with any longer latency (not exactly: a command that missed its tick
    # was held, and a pause of the host holds several). A command queue left standing in
    # the plant (the valve acting on commands 10 samples old, 470 after a burst of second
    # answers, while the loop latency read 0.08 ms) fitted a longer latency, and made this
    # loop diverge (design.md F10).
    err = graphutil.replay_errors(tmp_path / 'rt_bag', spec, lags=(0, 1, 2, 5, 10))
    assert min(err, key=err.get) == 0, err
