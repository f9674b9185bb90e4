"""The safety holes a hostile or careless user found, each over the real node processes.

Every test starts the graph (``pneutdc_bringup.launcher``) in a DDS domain of its own and
asserts the outcome from the recorded bag and the nodes' own answers and reports.
"""

from __future__ import annotations

from pathlib import Path
import time

import graphutil
import numpy as np
import pytest
from rosutil import Client

from pneutdc_analysis import bags
from pneutdc_bringup.launcher import GraphProcess

pytestmark = [pytest.mark.ros, pytest.mark.slow]

BIAS = graphutil.BIAS


def test_the_safe_state_cannot_be_made_unsafe_by_the_bias(tmp_path):
    """Item 1. The bias is the valve's hold voltage: a live change larger than
    bias_step_limit is refused (any change while the valve is driven: the commissioning
    session of ``test_own_driver.py``); and a
    bias that does not hold (here 2.44 V on a valve that holds at 2.5 V) drains the chamber
    with every status saying "valve at bias": an ERROR names the drift and the bias."""
    spec = graphutil.spec(tmp_path, 'bias', clock_mode='lockstep', duration=12.0)
    spec.overrides['tdc_controller']['enabled'] = False
    spec.overrides.setdefault('actuator_compensator', {})['bias_voltage'] = 2.44
    graph = GraphProcess(spec)
    graph.start()
    client = Client(spec.domain_id)
    answers = {}
    seen: list[str] = []
    from diagnostic_msgs.msg import DiagnosticArray

    client.node.create_subscription(
        DiagnosticArray,
        '/diagnostics',
        lambda m: seen.extend(st.message for st in m.status if 'compensator' in st.name),
        50,
    )
    try:
        graphutil.started(graph)
        t_end = time.monotonic() + 60.0
        while not any('drifts' in m for m in seen):  # the drain is seen while it happens
            assert time.monotonic() < t_end, seen[-3:]
            client.ex.spin_once(timeout_sec=0.1)
        set_bias = lambda v: client.set_parameter('actuator_compensator', 'bias_voltage', v)  # noqa: E731
        answers['big_step'] = set_bias(2.0).results[0]
        answers['small_step'] = set_bias(2.47).results[0]
        assert graph.wait_for('plant_sim', timeout=120) == 0
        time.sleep(1.0)
    finally:
        client.close()
        graph.stop()
    big, small = answers['big_step'], answers['small_step']
    assert not big.successful, big
    assert 'bias_voltage 2 V is 0.44 V from 2.44 V, more than bias_step_limit 0.05 V' in big.reason
    assert small.successful, small.reason  # (refused while driven: test_own_driver.py)
    drift = [
        d
        for d in graphutil.diagnostics(tmp_path / 'bias_bag')
        if d[1].endswith('actuator_compensator: compensator') and d[2] == 2
    ]
    assert drift, 'no ERROR for the chamber draining at a bias that does not hold'
    assert 'chamber pressure drifts by -' in drift[0][3], drift[0][3]
    assert 'with the valve at its bias 2.44 V' in drift[0][3], drift[0][3]
    # the drift is real: the chamber lost more than the band before the operator's fix
    p = bags.read_series(tmp_path / 'bias_bag', {'/chamber/pressure': 'fluid_pressure'})
    pressure = p['/chamber/pressure'].values
    assert pressure[:500].mean() - pressure.min() > 5000.0
    assert np.all(np.isfinite(pressure))


def _children(pid: int) -> list[int]:
    out = []
    for task in Path(f'/proc/{pid}/task').iterdir():
        text = (task / 'children').read_text().split()
        out += [int(x) for x in text]
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f'/proc/{pid}/stat').read_text().split(')')[-1].split()[0]
    except FileNotFoundError:
        return False
    return state != 'Z'


@pytest.mark.parametrize('how', ['SIGKILL', 'SIGHUP'])
def test_no_node_outlives_its_launcher(tmp_path, how):
    """Item 2. SIGKILL of pneutdc-launch (nothing it can catch): every node sees it die
    (PR_SET_PDEATHSIG) and stops as on Ctrl-C: the valve's last command is the bias, the
    recorder closes a readable bag. SIGHUP (the terminal closed) is a normal stop."""
    import os
    import signal
    import subprocess
    import sys

    from pneutdc_common.ros.domain import pick_domain_id, release_domain_id

    domain = pick_domain_id()
    logs, bag = tmp_path / 'logs', tmp_path / 'bag'
    env = {**os.environ, 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    launcher = subprocess.Popen(
        [
            str(Path(sys.executable).parent / 'pneutdc-launch'),
            *('--mode', 'active', '--clock', 'realtime', '--duration', '0'),
            *('--record', str(bag), '--log-dir', str(logs), '--domain-id', str(domain)),
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        t_end = time.monotonic() + 60.0
        plant = logs / 'plant_sim.log'
        while ' run, ' not in (plant.read_text() if plant.exists() else ''):
            assert launcher.poll() is None and time.monotonic() < t_end, launcher.stderr
            time.sleep(0.1)
        time.sleep(2.0)
        nodes = _children(launcher.pid)
        assert len(nodes) == 5, nodes
        launcher.send_signal(getattr(signal, how))
        launcher.wait(timeout=30)
        t_end = time.monotonic() + 15.0
        while any(_alive(p) for p in nodes):
            assert time.monotonic() < t_end, [p for p in nodes if _alive(p)]
            time.sleep(0.1)
    finally:
        for p in _children(launcher.pid) if launcher.poll() is None else []:
            os.kill(p, signal.SIGKILL)
        if launcher.poll() is None:
            launcher.kill()
        release_domain_id(domain)
    assert 'the last valve command was the bias' in (logs / 'actuator_compensator.log').read_text()
    assert 'closed ' in (logs / 'recorder.log').read_text()
    s = bags.read_series(bag, {'/payload/accel': 'imu.z', '/valve/command': 'float64'})
    assert s['/payload/accel'].values.size > 1000
    assert s['/valve/command'].values[-1] == BIAS
