"""The controller chain behind a lab's own driver (``tests/graph/own_driver.py``), for real.

The three controller nodes are started from their console scripts with only remaps and
``config/own_driver.example.yaml`` (after the shipped ``config/pneutdc.yaml``); the driver
publishes best effort, gravity on z, gauge pressure stamped 0.3 ms after the accelerometer,
on its own topics and frames, on its own 1 kHz wall clock, with physics of its own.

* ``test_the_chain_closes_the_loop_behind_a_labs_own_driver``: 60 s of the driver; from its
  own log, the table isolates at least 5x better 1.6-10 Hz with TDC on, and nothing trips.
* The *commissioning session* (one run, the module's ``session`` fixture, its claims tested
  one by one): ``-p`` and a lab's own file beat the shipped files; a plain rclpy client
  drives the lifecycle through ``~/change_state`` / ``~/get_state`` (activation refused with
  the reason while no input flows; inactive -> active -> back while the driver runs, the
  valve at bias whenever the chain is not active); a live integer set into a double
  parameter; then the driver changes its conventions under the running loop (gravity,
  gauge/absolute, frame, stamp skew) and each change is named by an ERROR on /diagnostics
  within 1 s with the valve at bias until the operator switches TDC on again; and a node
  whose QoS cannot match the driver's says so.
"""

from __future__ import annotations

from pathlib import Path
import subprocess
import sys
import time

import graphutil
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
CHAIN = ('state_estimator', 'tdc_controller', 'actuator_compensator')
REMAP = {
    'state_estimator': ['payload/accel:=/lab/imu_table', 'chamber/pressure:=/lab/chamber_gauge'],
    'tdc_controller': [],
    'actuator_compensator': [
        'chamber/pressure:=/lab/chamber_gauge',
        'valve/command:=/lab/valve_volts',
    ],
}
BIAS = 2.5
ERROR = 2
RT_PRIORITY = graphutil.RT_PRIORITY
S = 1_000_000_000  # ns per s


class Lab:
    """The driver and the controller nodes, each its own process, in a domain of its own."""

    def __init__(
        self, tmp: Path, files=(), node_args=None, realtime: bool = False, watch_valve=True
    ) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from std_msgs.msg import Bool, Float64

        self.tmp = tmp
        self.realtime = realtime
        self.domain = pick_domain_id()
        self.env = ros_env(self.domain)
        self.procs: dict[str, subprocess.Popen] = {}
        self.client = Client(self.domain)
        #: (wall ns, node, level, message, values) of every status on /diagnostics
        self.history: list[tuple[int, str, int, str, dict]] = []
        #: (the node's own stamp of the array [ns], node, level, message) of every status
        self.published: list[tuple[int, str, int, str]] = []
        self.status: dict[str, tuple[int, str, dict]] = {}
        self.valve: list[tuple[int, float]] = []
        self.tdc_active: list[tuple[int, bool]] = []
        node = self.client.node
        node.create_subscription(DiagnosticArray, '/diagnostics', self._diag, 100)
        if watch_valve:  # (1 kHz into this process: a third of a CPU here)
            node.create_subscription(Float64, '/lab/valve_volts', self._valve, 200)
        from pneutdc_common.ros.qos import LATCHED_QOS

        node.create_subscription(
            Bool,
            '/tdc/active',
            lambda m: self.tdc_active.append((time.time_ns(), m.data)),
            LATCHED_QOS,
        )
        self.driver_t0: int | None = None
        self.driver_seen: int | None = None
        for name in CHAIN:
            args = ['--ros-args', '--params-file', str(SHIPPED), '--params-file', str(EXAMPLE)]
            for f in files:
                args += ['--params-file', str(f)]
            for remap in REMAP[name]:
                args += ['-r', remap]
            args += (node_args or {}).get(name, [])
            self.start(name, BIN / name, args)

    # -- processes ------------------------------------------------------------------------
    def start(self, key: str, exe: Path, args) -> None:
        out = open(self.tmp / f'{key}.log', 'w')
        cmd = [str(exe), *args] if exe.suffix != '.py' else [sys.executable, str(exe), *args]
        # the controller chain as a lab runs a 1 kHz loop: SCHED_FIFO (on every CPU: the three
        # nodes need 1.2 CPUs here). The lab's driver is theirs: it runs as it is, at normal
        # priority. (The commissioning session drives the lifecycle and QoS at normal
        # priority, as an operator's desk would; see ORDINARY_PC_STALE_TIME.)
        if key in CHAIN and self.realtime:
            cmd = ['chrt', '-f', str(RT_PRIORITY + 1), *cmd]
        proc = subprocess.Popen(cmd, env=self.env, stdout=out, stderr=subprocess.STDOUT)
        proc.log_file = out
        self.procs[key] = proc

    def start_driver(self, seconds: float, schedule: str = '') -> None:
        self.log = self.tmp / 'driver.npz'
        args = ['--log', str(self.log), '--seconds', str(seconds), '--schedule', schedule]
        self.driver_launched = time.time_ns()
        self.start('driver', DRIVER, args)
        self.wait(lambda: self._driver_started() is not None, 20.0, 'the driver started')
        self.driver_t0 = self._driver_started()

    def _driver_started(self) -> int | None:
        for line in (self.tmp / 'driver.log').read_text().splitlines():
            if line.startswith('started '):
                return int(line.split()[1])
        return None

    def driver_changes(self) -> list[tuple[str, int]]:
        """(change, wall ns) of every change the driver made, from its own output."""
        out = []
        for line in (self.tmp / 'driver.log').read_text().splitlines():
            if line.startswith('change '):
                _, name, _, ns = line.split()
                out.append((name, int(ns)))
        return out

    def tail(self, key: str) -> str:
        path = self.tmp / f'{key}.log'
        return path.read_text()[-3000:] if path.exists() else ''

    def close(self) -> None:
        self.client.close()
        for proc in self.procs.values():
            stop(proc)
        release_domain_id(self.domain)

    # -- what the test process sees -------------------------------------------------------
    def _diag(self, msg) -> None:
        now = time.time_ns()
        stamp = msg.header.stamp.sec * S + msg.header.stamp.nanosec
        for st in msg.status:
            level = st.level[0] if isinstance(st.level, bytes | bytearray) else int(st.level)
            values = {kv.key: kv.value for kv in st.values}
            node = st.name.split(':')[0]
            self.status[node] = (level, st.message, values)
            self.history.append((now, node, level, st.message, values))
            self.published.append((stamp, node, level, st.message))

    def _valve(self, msg) -> None:
        self.valve.append((time.time_ns(), msg.data))

    def message(self, node: str) -> tuple[int, str, dict]:
        return self.status.get(f'/{node}', (-1, '', {}))

    def spin_once(self, timeout: float) -> None:
        self.client.ex.spin_once(timeout_sec=timeout)
        if self.driver_seen is None and self.client.node.count_publishers('/lab/imu_table'):
            self.driver_seen = time.time_ns()  # the driver's publisher discovered here

    def spin(self, seconds: float) -> None:
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            self.spin_once(0.01)

    def wait(self, condition, timeout: float, what: str) -> None:
        t_end = time.monotonic() + timeout
        while not condition():
            assert time.monotonic() < t_end, f'{what} within {timeout} s; {self.status}'
            for key, proc in self.procs.items():
                assert proc.poll() is None or key == 'driver', (key, self.tail(key))
            self.spin_once(0.02)

    def until(self, driver_seconds: float) -> None:
        """Spin until the driver's clock reads ``driver_seconds``."""
        assert self.driver_t0 is not None
        left = (self.driver_t0 + driver_seconds * S - time.time_ns()) / S
        if left > 0:
            self.spin(left)

    def retry(self, attempt, timeout: float, what: str):
        """Call ``attempt`` every 0.2 s until it returns something true; that value."""
        t_end = time.monotonic() + timeout
        while True:
            result = attempt()
            if result:
                return result
            assert time.monotonic() < t_end, f'{what} within {timeout} s; {self.status}'
            self.spin(0.2)

    def valve_between(self, t0: int, t1: int) -> np.ndarray:
        return np.array([v for t, v in self.valve if t0 <= t < t1])

    def enable(self, on: bool = True):
        from std_srvs.srv import SetBool

        cli = self.client.client(SetBool, '/tdc_controller/enable')
        return self.client.call(cli, SetBool.Request(data=on))


def band_rms(floor: np.ndarray, table: np.ndarray, lo: float = 1.6, hi: float = 10.0) -> float:
    """rms of |H1| over [lo, hi] Hz, from the driver's own log (scipy, 0.5 Hz resolution)."""
    f, pxy = signal.csd(floor, table, fs=1000.0, nperseg=2000)
    _, pxx = signal.welch(floor, fs=1000.0, nperseg=2000)
    band = (f >= lo) & (f <= hi)
    return float(np.sqrt(np.mean(np.abs(pxy[band] / pxx[band]) ** 2)))


#: A lab PC without realtime scheduling, as the commissioning session's: the staleness time
#: the example overlay's "ordinary PC" needs here. With the chain, the driver and this process
#: at normal priority the 2-vCPU VM is saturated (driver 56 %, estimator 44 %, compensator
#: 44 %, TDC 31 % of a CPU, 0 % idle, measured with top): a node that falls behind catches up
#: only slowly through its queue (keep last 5000), and the estimate and the demand reached the
#: compensator up to 232 samples behind the pressure (finding F6 in docs/design.md): with the
#: default 50 ms a stale demand and, rightly, a trip. A dead chain is still caught within this
#: time; the 5 ms reaction is shown with the loop at SCHED_FIFO (tests/graph/test_faults.py).
ORDINARY_PC_STALE_TIME = 0.2


def test_the_chain_closes_the_loop_behind_a_labs_own_driver(tmp_path):
    """60 s behind the driver, the chain at SCHED_FIFO with the shipped staleness limits."""
    # the driver logs what it applied; this process does not follow the valve at 1 kHz
    lab = Lab(tmp_path, watch_valve=False, realtime=True)
    try:
        lab.start_driver(60.0)

        def active():
            return [lab.message(n)[2].get('lifecycle') for n in CHAIN] == ['active'] * 3

        lab.wait(active, 20.0, 'the chain activated itself (autostart) behind the driver')
        est = lab.message('state_estimator')[2]
        assert abs(float(est['static_pressure_pa']) - 3.51e5) < 50.0  # measured (gauge + atm)
        lab.until(22.0)
        answer = lab.enable()
        assert answer.success, answer.message
        lab.wait(lambda: lab.procs['driver'].poll() is not None, 60.0, 'the driver finished')
        for node in ('tdc_controller', 'actuator_compensator'):
            level, message, values = lab.message(node)
            assert values.get('fault') in ('None', ''), (node, message)
            assert int(values['trips']) == 0, (node, message)
        assert [a for _, a in lab.tdc_active][-1] is True
    finally:
        lab.close()
    log = np.load(lab.log)
    floor, table, volts = log['floor'], log['table'], log['volts']
    # The windows follow the driver's record, not this process's clock: a driver that fell
    # behind the wall clock (CI under load: 3.5 s by 22 s) got the enable at its sample
    # 18 547, and a passive window fixed at 4-21 s took 2.5 s of the active table in (rms
    # 1.08 instead of 1.23: the only failure of this test seen, in CI). The TDC came on at
    # the first valve input that is not the bias.
    moved = np.flatnonzero(np.abs(volts[4000:] - volts[4000]) > 1e-9)
    assert moved.size, 'the valve never left its bias: the TDC never came on'
    on = 4000 + int(moved[0])
    assert 15_000 <= on <= 30_000, on  # (enabled 22 s after the driver's start)
    passive = band_rms(floor[4000:on], table[4000:on])
    active = band_rms(floor[on + 6000 :], table[on + 6000 :])  # after the transient
    assert passive > 1.0, passive  # the resonance of the passive table
    assert passive / active >= 5.0, (passive, active, on)


# -- the commissioning session ------------------------------------------------------------
#: (driver second, change): the driver's conventions change under the running loop.
SCHEDULE = (
    (14.0, 'gravity_off'),
    (18.0, 'none'),
    (22.0, 'absolute'),
    (26.0, 'none'),
    (30.0, 'frame'),
    (34.0, 'none'),
    (38.0, 'skew'),
    (42.0, 'none'),
)
#: What the ERROR of each change must name, and the node that names it.
NAMES = {
    'gravity_off': ('state_estimator', 'accel_gravity'),
    'absolute': ('state_estimator', 'pressure_reference'),
    'frame': ('state_estimator', "comes in frame 'imu_elsewhere'"),
    'skew': ('state_estimator', 'pair_tolerance'),
}
LAB_FILE = """\
'/**/state_estimator':
  ros__parameters:
    stale_samples: 9
'/**/tdc_controller':
  ros__parameters:
    gain: 25000.0
    ramp_time: 0.3
'/**/actuator_compensator':
  ros__parameters:
    stale_samples: 9
"""
MINUS_P = {
    'state_estimator': {'stale_samples': 7},
    'tdc_controller': {'gain': 30000.0},
    'actuator_compensator': {'stale_samples': 8},
}


@pytest.fixture(scope='module')
def session(tmp_path_factory):
    """One commissioning session against the lab's driver; what was seen, for the tests."""
    tmp = tmp_path_factory.mktemp('session')
    (tmp / 'lab.yaml').write_text(LAB_FILE)
    node_args = {
        name: ['-p', 'autostart:=false']
        + [a for k, v in MINUS_P[name].items() for a in ('-p', f'{k}:={v}')]
        for name in CHAIN
    }
    # an ordinary PC's staleness time, as for the loop test (ORDINARY_PC_STALE_TIME)
    node_args['actuator_compensator'] += ['-p', f'stale_time:={ORDINARY_PC_STALE_TIME}']
    lab = Lab(tmp, files=[tmp / 'lab.yaml'], node_args=node_args)
    qos_check = [
        '--ros-args', '--params-file', str(SHIPPED), '--params-file', str(EXAMPLE),
        '-r', '__ns:=/qos_check', '-r', 'payload/accel:=/lab/imu_table',
        '-r', 'chamber/pressure:=/lab/chamber_gauge',
        '-p', 'qos_overrides./lab/imu_table.subscription.reliability:=reliable',
    ]  # fmt: skip
    lab.start('qos_check', BIN / 'state_estimator', qos_check)
    seen: dict = {'states': []}
    try:
        c = lab.client
        for name in CHAIN:
            seen['states'].append((name, c.get_state(f'/{name}')))
        extra = {
            'state_estimator': ['pressure_reference'],
            'tdc_controller': ['ramp_time'],
            'actuator_compensator': ['pressure_reference'],
        }
        seen['parameters'] = {
            name: c.get_parameters(f'/{name}', [*MINUS_P[name], 'autostart', *extra[name]])
            for name in CHAIN
        }
        seen['configured'] = [c.change_state(f'/{n}', 'configure') for n in CHAIN]
        seen['states'] += [(n, c.get_state(f'/{n}')) for n in CHAIN]
        seen['activate_without_input'] = c.change_state('/state_estimator', 'activate')
        lab.wait(
            lambda: lab.message('state_estimator')[2].get('activation_refused', 'None') != 'None',
            5.0,
            'the refusal on /diagnostics',
        )
        seen['refusal'] = lab.message('state_estimator')
        seen['state_after_refusal'] = c.get_state('/state_estimator')

        lab.start_driver(46.0, ','.join(f'{t:g}:{x}' for t, x in SCHEDULE))
        t = lab.driver_t0
        # the driver publishes from its first sample, as a lab's does; the inactive
        # compensator answers each pressure sample with the bias once discovery has joined
        # them (in CI, with the session's processes starting, that took more than 0.5 s)
        lab.wait(lambda: any(tv > t for tv, _ in lab.valve[-5:]), 10.0, 'bias while inactive')
        first = time.time_ns()
        lab.spin(1.5)
        seen['inactive'] = (first + S // 10, first + 3 * S // 2)
        for name in CHAIN:  # in the order the data flows, each once its input flows
            lab.retry(lambda n=name: c.change_state(f'/{n}', 'activate'), 8.0, f'{name} up')
        seen['states'] += [(n, c.get_state(f'/{n}')) for n in CHAIN]
        seen['enable'] = lab.enable()
        t_enable = time.time_ns()
        lab.spin(3.5)
        seen['driving'] = (t_enable + S // 2, t_enable + 7 * S // 2)
        seen['deactivate_compensator'] = c.change_state('/actuator_compensator', 'deactivate')
        t_off = time.time_ns()
        seen['states'].append(('actuator_compensator', c.get_state('/actuator_compensator')))
        lab.spin(2.0)
        seen['compensator_inactive'] = (t_off + S // 5, time.time_ns())
        seen['tdc_after_deactivate'] = lab.message('tdc_controller')
        seen['deactivate_rest'] = [
            c.change_state(f'/{n}', 'deactivate') for n in ('tdc_controller', 'state_estimator')
        ]
        seen['states'] += [(n, c.get_state(f'/{n}')) for n in CHAIN]
        # a transition that does not exist from here (a careless lifecycle manager): refused
        seen['deactivate_inactive'] = c.change_state('/tdc_controller', 'deactivate')
        for name in CHAIN:
            lab.retry(lambda n=name: c.change_state(f'/{n}', 'activate'), 5.0, f'{name} back')
        seen['states'] += [(n, c.get_state(f'/{n}')) for n in CHAIN]
        seen['live_int'] = c.set_parameter('tdc_controller', 'gain', 31000)
        seen['gain_after_live_int'] = c.get_parameters('/tdc_controller', ['gain'])['gain']
        seen['enable_again'] = lab.enable()
        lab.spin(1.0)
        seen['bias_while_driven'] = c.set_parameter('actuator_compensator', 'bias_voltage', 2.48)
        seen['enables'] = {}
        for at, change in SCHEDULE:
            if change == 'none':  # the operator switches TDC on again once it can be
                lab.until(at + 1.5)
                seen['enables'][at] = (time.time_ns(), lab.retry(
                    lambda: (answer := lab.enable()).success and answer, 4.0, f'enable at {at}'
                ))  # fmt: skip
        lab.wait(lambda: lab.procs['driver'].poll() is not None, 30.0, 'the driver finished')
        seen['changes'] = lab.driver_changes()
        seen['qos_estimates'] = lab.message('qos_check/state_estimator')
    finally:
        lab.close()
    seen['lab'] = lab
    return seen


def test_minus_p_and_a_labs_own_file_beat_the_shipped_files(session):
    """ROS precedence: the shipped file and the example, then the lab's file, then ``-p``."""
    for name in CHAIN:
        got = session['parameters'][name]
        for key, value in MINUS_P[name].items():
            assert got[key] == value, (name, key, got)
        assert got['autostart'] is False, name
        if 'pressure_reference' in got:
            assert got['pressure_reference'] == 'gauge', name  # from the example overlay
    assert session['parameters']['tdc_controller']['ramp_time'] == 0.3  # the lab's file


def test_activation_is_refused_with_the_reason_while_no_input_flows(session):
    assert session['configured'] == [True, True, True]
    assert session['activate_without_input'] is False
    level, message, values = session['refusal']
    assert '/lab/imu_table: no publisher' in values['activation_refused'], values
    assert session['state_after_refusal'] == 'inactive'


def test_the_lifecycle_takes_the_chain_inactive_to_active_and_back(session):
    lab = session['lab']
    states = session['states']
    assert states[:3] == [(n, 'unconfigured') for n in CHAIN]
    assert states[3:6] == [(n, 'inactive') for n in CHAIN]
    assert states[6:9] == [(n, 'active') for n in CHAIN]
    assert states[9] == ('actuator_compensator', 'inactive')
    assert states[10:13] == [(n, 'inactive') for n in CHAIN]
    assert states[13:16] == [(n, 'active') for n in CHAIN]
    inactive = lab.valve_between(*session['inactive'])
    assert inactive.size > 1000 and np.all(inactive == BIAS), inactive[inactive != BIAS][:5]
    assert session['enable'].success, session['enable'].message
    driving = lab.valve_between(*session['driving'])
    assert driving.size > 2000 and driving.std() > 1e-3, driving.std()  # the valve is driven
    assert session['deactivate_compensator'] is True
    off = lab.valve_between(*session['compensator_inactive'])
    assert off.size > 1000 and np.all(off == BIAS), off[off != BIAS][:5]
    level, message, values = session['tdc_after_deactivate']
    assert level == ERROR and 'actuator_compensator is inactive' in message, message
    assert session['deactivate_rest'] == [True, True]
    assert session['deactivate_inactive'] is False  # refused, and the node lives on


def test_a_live_integer_is_accepted_into_a_double_parameter(session):
    result = session['live_int'].results[0]
    assert result.successful, result.reason
    assert session['gain_after_live_int'] == 31000.0
    assert isinstance(session['gain_after_live_int'], float)
    assert session['enable_again'].success, session['enable_again'].message


def test_the_bias_cannot_change_while_the_valve_is_driven(session):
    result = session['bias_while_driven'].results[0]
    assert not result.successful
    assert 'bias_voltage cannot change while the valve is driven (TDC on)' in result.reason


@pytest.mark.parametrize('change', sorted(NAMES))
def test_a_convention_error_is_named_within_1_s_and_the_valve_goes_to_bias(session, change):
    lab = session['lab']
    changes = session['changes']
    assert [name for name, _ in changes] == [c for _, c in SCHEDULE]
    i = [name for name, _ in changes].index(change)
    t_change, t_restore = changes[i][1], changes[i + 1][1]
    node, words = NAMES[change]
    named = [
        (t, m)
        for t, n, level, m, _ in lab.history
        if n == f'/{node}' and level == ERROR and words in m and t_change <= t < t_restore
    ]
    assert named, f'no ERROR naming {words!r} from {node} after {change}'
    latency = (named[0][0] - t_change) / S
    assert latency <= 1.0, (latency, named[0][1])
    at = SCHEDULE[i + 1][0]
    t_enable, answer = session['enables'][at]
    # The estimator withholds its estimate at the error; the compensator finds the demand
    # stale after the session's stale_time (an ordinary PC's, ORDINARY_PC_STALE_TIME) and goes
    # to bias, the TDC trips on its safe state: both within stale_time + 0.2 s.
    settled = named[0][0] + int((ORDINARY_PC_STALE_TIME + 0.2) * S)
    bias = lab.valve_between(settled, t_enable)  # until the operator's enable
    assert bias.size > 1000 and np.all(bias == BIAS), bias[bias != BIAS][:5]
    active = [(t, a) for t, a in lab.tdc_active if t < settled]
    seen = [
        ((t - t_change) / S, n, level, m)
        for t, n, level, m, _ in lab.history
        if t_change <= t < named[0][0] + S and n == '/tdc_controller'
    ]
    assert active and active[-1][1] is False, (  # tdc/active tells the truth
        (active[-1][0] - t_change) / S,
        seen,
    )
    assert answer.success


def test_an_incompatible_qos_is_an_error_that_names_the_fix(session):
    lab = session['lab']
    errors = [
        (t, m)
        for t, n, level, m, _ in lab.history
        if n == '/qos_check/state_estimator' and level == ERROR and 'incompatible QoS' in m
    ]
    assert errors, session['qos_estimates']
    assert 'qos_overrides./lab/imu_table.subscription' in errors[0][1]
    level, message, values = session['qos_estimates']
    # named within ERROR_LATENCY (0.1 s) of the node's own QoS event: when that event comes
    # is DDS discovery's (the test process saw the driver's publisher 0.0-1.7 s before this
    # node's endpoints matched, in CI under load)
    since = float(values['incompatible_qos_since'])
    assert since >= lab.driver_launched / S, (since, lab.driver_launched)
    # judged by the node's own stamp of the array that first said so, not by when it reached
    # this process: a status published before this process's reader had matched the node's
    # writer never comes here (volatile), and the next one does (once, in CI, 3.3 s later)
    # (+0.1 s: the VM's host pausing vCPUs up to ~56 ms)
    first = min(
        t
        for t, n, level, m in lab.published
        if n == '/qos_check/state_estimator' and level == ERROR and 'incompatible QoS' in m
    )
    assert first / S - since <= 0.1 + 0.1, (first / S - since, errors[0][0] / S - since)
    assert values['lifecycle'] == 'inactive'  # it never activated on a topic it cannot read
