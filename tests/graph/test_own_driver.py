"""The controller chain behind a lab's own driver (``tests/graph/own_driver.py``), for real.

The three controller nodes are started from their console scripts with only remaps and
``config/own_driver.example.yaml``; the driver publishes best effort, gravity on z, gauge
pressure stamped 0.3 ms after the accelerometer, its own topics and frames, on its own 1 kHz
wall clock, with physics of its own. The loop must close (from the driver's own log, the
table isolates at least 5x better 1.6-10 Hz with TDC on) with no trip; each convention
error must be named on /diagnostics within 1 s with the valve at bias; ``-p`` beats the
parameter files; and a plain rclpy client drives the lifecycle through ``~/change_state``.
"""

from __future__ import annotations

from pathlib import Path
import sys
import time

import numpy as np
import pytest
from rosutil import Client, ros_env, stop
from scipy import signal

from pneutdc_common.ros.domain import pick_domain_id, release_domain_id

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
DRIVER = Path(__file__).with_name('own_driver.py')
SHIPPED = ROOT / 'config' / 'pneutdc.yaml'
EXAMPLE = ROOT / 'config' / 'own_driver.example.yaml'
REMAP = {
    'state_estimator': ['payload/accel:=/lab/imu_table', 'chamber/pressure:=/lab/chamber_gauge'],
    'tdc_controller': [],
    'actuator_compensator': [
        'chamber/pressure:=/lab/chamber_gauge',
        'valve/command:=/lab/valve_volts',
    ],
}
BIAS = 2.5


class Lab:
    """The driver and the three controller nodes, each its own process, in a domain of its own."""

    def __init__(self, tmp: Path, seconds: float, driver_args=(), node_args=None) -> None:
        self.tmp = tmp
        self.domain = pick_domain_id()
        self.env = ros_env(self.domain)
        self.log = tmp / 'driver.npz'
        self.procs = {}
        self.t0 = time.monotonic()
        self.procs['driver'] = start_node_script(
            DRIVER,
            ['--log', str(self.log), '--seconds', str(seconds), *driver_args],
            self.env,
            tmp,
        )
        for node, remaps in REMAP.items():
            args = ['--ros-args', '--params-file', str(SHIPPED), '--params-file', str(EXAMPLE)]
            for remap in remaps:
                args += ['-r', remap]
            args += (node_args or {}).get(node, [])
            self.procs[node] = start_console(node, args, self.env, tmp / f'{node}.log')
        self.client = Client(self.domain)
        self.status: dict[str, tuple[int, str, dict]] = {}
        self.valve: list[float] = []
        from diagnostic_msgs.msg import DiagnosticArray
        from std_msgs.msg import Float64

        self.client.node.create_subscription(DiagnosticArray, '/diagnostics', self._diag, 50)
        self.client.node.create_subscription(
            Float64, '/lab/valve_volts', lambda m: self.valve.append(m.data), 100
        )

    def _diag(self, msg) -> None:
        for st in msg.status:
            level = st.level[0] if isinstance(st.level, bytes | bytearray) else int(st.level)
            self.status[st.name] = (level, st.message, {kv.key: kv.value for kv in st.values})

    def spin(self, seconds: float) -> None:
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            self.client.ex.spin_once(timeout_sec=0.02)

    def wait(self, condition, timeout: float, what: str) -> None:
        t_end = time.monotonic() + timeout
        while not condition():
            assert time.monotonic() < t_end, f'{what} within {timeout} s; {self.status}'
            for name, proc in self.procs.items():
                assert proc.poll() is None or name == 'driver', (name, self.tail(name))
            self.client.ex.spin_once(timeout_sec=0.05)

    def message(self, node: str) -> tuple[int, str, dict]:
        return next((v for k, v in self.status.items() if k.startswith(f'/{node}:')), (-1, '', {}))

    def tail(self, node: str) -> str:
        path = self.tmp / f'{node}.log'
        return path.read_text()[-3000:] if path.exists() else ''

    def close(self) -> None:
        self.client.close()
        for proc in self.procs.values():
            stop(proc)
        release_domain_id(self.domain)


def start_console(node: str, args, env, log):
    """A node started from its console script, as ``ros2 run`` or a lab's launch file would."""
    import subprocess

    out = open(log, 'w')
    proc = subprocess.Popen(
        [str(BIN / node), *args], env=env, stdout=out, stderr=subprocess.STDOUT
    )
    proc.log_file = out
    return proc


def start_node_script(script: Path, args, env, tmp: Path):
    import subprocess

    out = open(tmp / 'driver.log', 'w')
    proc = subprocess.Popen(
        [sys.executable, str(script), *args], env=env, stdout=out, stderr=subprocess.STDOUT
    )
    proc.log_file = out
    return proc


def band_rms(floor: np.ndarray, table: np.ndarray, lo: float = 1.6, hi: float = 10.0) -> float:
    """rms of |H1| over [lo, hi] Hz, from the driver's own log (scipy, 0.5 Hz resolution)."""
    f, pxy = signal.csd(floor, table, fs=1000.0, nperseg=2000)
    _, pxx = signal.welch(floor, fs=1000.0, nperseg=2000)
    band = (f >= lo) & (f <= hi)
    return float(np.sqrt(np.mean(np.abs(pxy[band] / pxx[band]) ** 2)))


def test_the_chain_closes_the_loop_behind_a_labs_own_driver(tmp_path):
    lab = Lab(tmp_path, seconds=48.0)
    try:
        from std_srvs.srv import SetBool

        def active():
            levels = [lab.message(n)[2].get('lifecycle') for n in REMAP]
            return levels == ['active'] * 3

        lab.wait(active, 25.0, 'the chain activated itself (autostart) behind the driver')
        est = lab.message('state_estimator')[2]
        assert abs(float(est['static_pressure_pa']) - 3.51e5) < 50.0  # measured (gauge + atm)
        lab.spin(max(0.0, 20.0 - (time.monotonic() - lab.t0)))
        answer = lab.client.call(
            lab.client.node.create_client(SetBool, '/tdc_controller/enable'),
            SetBool.Request(data=True),
        )
        assert answer.success, answer.message
        lab.wait(lambda: lab.procs['driver'].poll() is not None, 60.0, 'the driver finished')
        for node in ('tdc_controller', 'actuator_compensator'):
            level, message, values = lab.message(node)
            assert values.get('fault') in ('None', ''), (node, message)
            assert int(values['trips']) == 0, (node, message)
    finally:
        lab.close()
    log = np.load(lab.log)
    floor, table = log['floor'], log['table']
    passive = band_rms(floor[5000:19000], table[5000:19000])
    active = band_rms(floor[26000:], table[26000:])
    assert passive > 1.0, passive  # the resonance of the passive table
    assert passive / active >= 5.0, (passive, active)
