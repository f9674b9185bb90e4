"""The rig side follows one valve commander (issue "Safety holes", item 4; the rig side of
issue 14: it must go safe on its own). ROS-free core, then the real sensor bridge and the
realtime plant in processes of their own with a forger in the domain."""

from __future__ import annotations

import json
import math
import time

import pytest

from pneutdc_common.paramspec import defaults
from pneutdc_plant.bridge import BRIDGE_PARAMETERS
from pneutdc_plant.pacing import SoleCommander

BIAS = float(defaults(BRIDGE_PARAMETERS)['valve_bias_voltage'])


def test_one_publisher_is_followed_two_hold_the_bias_and_are_named():
    sole = SoleCommander(2.5)
    assert sole.output(3.0) == 3.0  # before any check: nothing known against it
    sole.publishers(0)
    assert sole.output(3.0) == 3.0 and not sole.blocked  # none (yet) is no crowd
    sole.publishers(2, ['/a', '/b'])
    assert [sole.output(v) for v in (0.0, 5.0, 3.0)] == [2.5, 2.5, 2.5]
    assert sole.message('/valve/command') == (
        '/valve/command: 2 publishers (/a, /b): valve at bias while more than one commands it'
    )
    sole.publishers(3, ['/a', '/b', '/c'])  # the same episode: counted once
    assert sole.events == 1 and sole.bias_outputs == 3
    sole.publishers(1)
    assert sole.output(3.0) == 3.0 and sole.message('/valve/command') is None
    assert sole.names == ()
    sole.publishers(2)  # a second episode, names not known
    assert sole.events == 2 and sole.output(1.0) == 2.5
    assert sole.message('/v') == '/v: 2 publishers: valve at bias while more than one commands it'


def _probe(prefix: str, monkeypatch):
    """A domain and namespace of the test's own, and a 'controller' node here in them.

    Returns (env of the node processes, namespace, context, controller node, executor).
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rosutil import ros_env, unique_domain_id, unique_namespace

    domain = unique_domain_id()
    ns = unique_namespace(prefix)
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    monkeypatch.delenv('ROS_LOCALHOST_ONLY', raising=False)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    controller = Node('controller', namespace=ns, context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(controller)
    return ros_env(domain), ns, ctx, controller, executor


def _errors(node, status: str, into: list) -> None:
    """Collect (monotonic time, message) of every ERROR of the status named ``status``."""
    from diagnostic_msgs.msg import DiagnosticArray

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            level = st.level[0] if isinstance(st.level, bytes | bytearray) else int(st.level)
            if st.name == status and level == 2:
                into.append((time.monotonic(), st.message))

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 50)


@pytest.mark.ros
@pytest.mark.timeout(90)
def test_the_bridge_holds_the_bias_without_commands_and_with_two_commanders(tmp_path, monkeypatch):
    # The real sensor bridge (a process of its own), scans from a DAQ played here (~200 Hz),
    # and a controller node here commanding 3 V, then a forger commanding 0 V beside it:
    # - before the first command the DAQ output is the bias (armed from the first scan);
    # - with two commanders it holds the bias (not the last command of either), and
    #   /diagnostics names both; when the forger is gone it follows the controller again;
    # - when the commands stop and the scans go on, the bias within 10 scans and 10 ms.
    from rclpy.node import Node
    from rosutil import start_node, stop
    from std_msgs.msg import Float64, Float64MultiArray

    from pneutdc_common.ros.qos import CONTROL_QOS

    env, ns, ctx, controller, executor = _probe('sole', monkeypatch)
    out: list[tuple[float, float]] = []
    errors: list[tuple[float, str]] = []
    _errors(controller, f'{ns}/sensor_bridge: bridge', errors)
    cmd = controller.create_publisher(Float64, 'valve/command', CONTROL_QOS)
    daq = controller.create_publisher(Float64MultiArray, 'daq/analog_in', CONTROL_QOS)
    sub = controller.create_subscription(
        Float64, 'daq/analog_out', lambda m: out.append((time.monotonic(), m.data)), CONTROL_QOS
    )
    bridge = start_node(
        'pneutdc_plant.sensor_bridge_node',
        ['--ros-args', '-r', f'__ns:={ns}'],
        env,
        tmp_path / 'bridge.log',
    )
    forger = None
    scans = [0]
    last_command = [0.0]

    def command_for(seconds: float, *pubs) -> None:
        # every 5 ms a scan and the commands, the replies taken in between
        t_next = time.monotonic()
        t_end = t_next + seconds
        while t_next < t_end:
            scans[0] += 1  # a valid scan: 0 V on each sensor, the DAQ's counter
            daq.publish(Float64MultiArray(data=[0.0, 0.0, 0.0, float(scans[0])]))
            for pub, value in pubs:
                pub.publish(Float64(data=value))
                last_command[0] = time.monotonic()
            t_next += 0.005
            while (left := t_next - time.monotonic()) > 0:
                executor.spin_once(timeout_sec=left)
            assert bridge.poll() is None, bridge.log_path.read_text()[-2000:]

    try:
        t_end = time.monotonic() + 30
        while not (
            cmd.get_subscription_count()
            and sub.get_publisher_count()
            and daq.get_subscription_count()
        ):
            assert time.monotonic() < t_end, 'the bridge never matched the probe'
            executor.spin_once(timeout_sec=0.05)
        # the bias is the rig's: not settable live (2.0 V would make every safe state drain)
        from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
        from rcl_interfaces.srv import SetParameters

        params = controller.create_client(SetParameters, f'{ns}/sensor_bridge/set_parameters')
        assert params.wait_for_service(timeout_sec=20.0), 'no set_parameters of the bridge'
        value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=2.0)
        future = params.call_async(
            SetParameters.Request(parameters=[Parameter(name='valve_bias_voltage', value=value)])
        )
        executor.spin_until_future_complete(future, timeout_sec=20.0)
        refused = future.result().results[0]
        assert not refused.successful and 'read-only' in refused.reason, refused
        command_for(0.5)  # scans, no command yet
        before = list(out)
        command_for(1.0, (cmd, 3.0))
        assert out and out[-1][1] == 3.0, out[-5:]  # one commander: followed
        forger = Node('forger', namespace=ns, context=ctx)
        executor.add_node(forger)
        forged = forger.create_publisher(Float64, 'valve/command', CONTROL_QOS)
        t_forger = time.monotonic()
        while not forged.get_subscription_count():
            assert time.monotonic() < t_forger + 10, 'the bridge never matched the forger'
            executor.spin_once(timeout_sec=0.01)
        t_matched = time.monotonic()
        command_for(2.0, (cmd, 3.0), (forged, 0.0))
        executor.remove_node(forger)
        forger.destroy_node()
        forger = None
        t_gone = time.monotonic()
        command_for(3.0, (cmd, 3.0))
        stopped = last_command[0]
        n_stopped = scans[0]
        command_for(1.0)  # the commands stop, the scans go on
    finally:
        if forger is not None:
            forger.destroy_node()
        code = stop(bridge)
        executor.shutdown()
        controller.destroy_node()
        ctx.try_shutdown()
    log = bridge.log_path.read_text()
    assert code == 0, log[-2000:]
    during = [v for t, v in out if t_matched + 0.3 < t < t_gone]
    # the bridge counts the publishers every 0.1 s: from 0.3 s after the forger's first
    # command could arrive, every output is the bias: neither 0 V (the forger) nor 3 V
    assert during and set(during) == {BIAS}, sorted(set(during))
    # and not one of the forger's 0 V got out, even before that: the bridge also counts the
    # publishers on every command
    assert 0.0 not in [v for t, v in out if t > t_forger], 'a forged command reached the DAQ'
    first_error = [(t, m) for t, m in errors if t > t_forger and 'publishers' in m]
    assert first_error, (errors, log[-2000:])
    assert first_error[0][0] - t_matched < 1.0, first_error[0][0] - t_matched  # on the change
    # named once DDS knows the nodes' names (it can find the endpoints first: 'not named yet')
    named = [m for _, m in first_error if f'{ns}/controller' in m and f'{ns}/forger' in m]
    assert named, first_error
    assert 'valve at bias while more than one commands it' in named[0]
    # the forger gone: the controller's commands are followed again (DDS takes a moment to
    # see the forger's node leave)
    after = [v for t, v in out if t_gone + 2.0 < t <= stopped]
    assert after and set(after) == {3.0}, sorted(set(after))
    assert 'the valve follows the commands again' in log
    # before the first command: the bias (the DAQ's own output at power-on need not be)
    assert before and set(v for _, v in before) == {BIAS}, before[:5]
    # the commands stopped: the bias on every scan after 10 scans and 10 ms without one
    # (the scans come every ~5 ms here: the 11th scan, ~55 ms later; 0.3 s allows for the
    # host's pauses of up to ~56 ms)
    late = [(t, v) for t, v in out if t > stopped]
    assert late and late[-1][1] == BIAS, late[-5:]
    first_bias = next(t for t, v in late if v == BIAS)
    assert first_bias - stopped < 0.3, first_bias - stopped
    assert scans[0] - n_stopped > 11
    assert 'valve/command: none for 10 scans: valve output at bias' in log


@pytest.mark.ros
@pytest.mark.timeout(90)
def test_the_realtime_plant_holds_the_bias_while_two_nodes_command_it(tmp_path, monkeypatch):
    # plant_sim, realtime, alone (it starts without a controller after start_delay): a
    # controller here commands 2.6 V; 1 s into the run a forger commands 0 V beside it. The
    # plant's valve input is the bias from the forger's first command on (it counts the
    # publishers on every command, not only every 0.1 s), /diagnostics names both, and its
    # run statistics count it.
    from rclpy.node import Node
    from rosutil import start_node, stop
    from std_msgs.msg import Float64

    from pneutdc_common.ros.qos import CONTROL_QOS

    env, ns, ctx, controller, executor = _probe('sole_plant', monkeypatch)
    errors: list[tuple[float, str]] = []
    _errors(controller, f'{ns}/plant_sim: plant', errors)
    cmd = controller.create_publisher(Float64, 'valve/command', CONTROL_QOS)
    stats = tmp_path / 'stats.json'
    plant = start_node(
        'pneutdc_plant.plant_sim_node',
        ['--ros-args', '-r', f'__ns:={ns}', '-p', 'clock_mode:=realtime']
        + ['-p', 'duration:=5.0', '-p', 'start_delay:=1.0', '-p', f'stats_file:={stats}'],
        env,
        tmp_path / 'plant.log',
    )
    forger = forged = None
    try:
        t_end = time.monotonic() + 40
        t_next = time.monotonic()
        t_run = t_matched = None
        while plant.poll() is None:
            assert time.monotonic() < t_end, 'the plant did not finish'
            if t_run is None and 'realtime run' in plant.log_path.read_text():
                t_run = time.monotonic()
            if t_matched is None and cmd.get_subscription_count():
                t_matched = time.monotonic()
            late = max(t_run or math.inf, t_matched or math.inf) + 1.0
            if forger is None and time.monotonic() > late:  # 1 s of the controller alone
                forger = Node('forger', namespace=ns, context=ctx)
                forged = forger.create_publisher(Float64, 'valve/command', CONTROL_QOS)
                executor.add_node(forger)
            cmd.publish(Float64(data=2.6))  # every 2 ms
            if forged is not None:
                forged.publish(Float64(data=0.0))
            t_next += 0.002
            while (left := t_next - time.monotonic()) > 0:
                executor.spin_once(timeout_sec=left)
    finally:
        code = stop(plant)
        executor.shutdown()
        if forger is not None:
            forger.destroy_node()
        controller.destroy_node()
        ctx.try_shutdown()
    log = plant.log_path.read_text()
    assert code == 0, log[-2000:]
    assert forger is not None, 'the run was over before the forger came'
    # named once DDS knows the nodes' names (it can find the endpoints first: 'not named yet')
    named = [m for _, m in errors if f'{ns}/controller' in m and f'{ns}/forger' in m]
    assert named, (errors, log[-2000:])
    assert '2 publishers' in named[0], named[0]
    result = json.loads(stats.read_text())
    assert result['samples_published'] == 5000, result
    assert result['second_commander_events'] == 1, result
    assert result['bias_on_second_commander'] > 1000, result  # the last seconds of the run
    # the valve got the controller's 2.6 V, then the bias: not one of the forger's 0 V
    assert result['applied_command_max'] == 2.6, result
    assert result['applied_command_min'] == 2.5, result


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_a_forger_beside_an_in_process_chain_never_reaches_the_valve(tmp_path, monkeypatch):
    # The whole graph in one process with in-process delivery (--single-process
    # --intra-process), realtime: there the plant counts the command topic's publishers
    # every 0.1 s only, not on every command (commanders.CommanderWatch), because what DDS
    # brings on a topic the process publishes itself is dropped. A forger here commanding
    # 0 V from 1.5 s into the run: the plant holds the bias while it is there, names it,
    # and not one of its 0 V reaches the valve.
    import subprocess
    import sys

    from rclpy.node import Node
    from std_msgs.msg import Float64

    from pneutdc_common.ros.qos import CONTROL_QOS

    env, ns, ctx, controller, executor = _probe('sole_local', monkeypatch)
    domain = env['ROS_DOMAIN_ID']
    stats = tmp_path / 'stats.json'
    log = tmp_path / 'launch.log'
    cmd = [
        sys.executable,
        '-c',
        'import sys; from pneutdc_bringup.launcher import main; sys.exit(main(sys.argv[1:]))',
        '--single-process',
        '--intra-process',
        '--clock',
        'realtime',
        '--duration',
        '6',
        '--domain-id',
        domain,
        '--set',
        f'plant_sim.stats_file={stats}',
    ]
    forger = None
    with log.open('w') as out:
        graph = subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT)
    try:
        t_end = time.monotonic() + 60
        t_run = None
        forged = None
        while graph.poll() is None:
            assert time.monotonic() < t_end, 'the graph did not finish'
            if t_run is None and 'realtime run' in log.read_text():
                t_run = time.monotonic()
            if forger is None and t_run is not None and time.monotonic() > t_run + 1.5:
                forger = Node('forger', context=ctx)
                forged = forger.create_publisher(Float64, '/valve/command', CONTROL_QOS)
                executor.add_node(forger)
            if forged is not None:
                forged.publish(Float64(data=0.0))
            executor.spin_once(timeout_sec=0.002)
    finally:
        if graph.poll() is None:
            graph.kill()
        graph.wait(timeout=20)
        executor.shutdown()
        if forger is not None:
            forger.destroy_node()
        controller.destroy_node()
        ctx.try_shutdown()
    text = log.read_text()
    assert forger is not None, 'the run was over before the forger came'
    result = json.loads(stats.read_text())
    assert result['samples_published'] == 6000, result
    assert result['second_commander_events'] >= 1, result
    assert result['bias_on_second_commander'] > 1000, result  # the last seconds of the run
    # the valve never got the forger's 0 V (the chain's commands are about the bias)
    assert result['applied_command_min'] > 1.0, result
    assert '/forger' in text and 'valve at bias while more than one commands it' in text, text[
        -3000:
    ]
