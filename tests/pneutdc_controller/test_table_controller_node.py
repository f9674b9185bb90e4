"""``table_controller``'s safety, in process with the real rclpy: trips, refusals, re-arm.

The node is driven as the four-mount graph drives it (each mount's payload/accel and
chamber/pressure, and each compensator's latched valve/state), message by message through its
own callbacks; what it publishes on each mount's ``tdc/pressure_demand`` is captured. One
fault must trip all three modes (decision T6), every mount's demand then carries ``blend`` 0
(each compensator sends its valve to bias), ``~/enable`` is refused with the reason while the
cause lasts, and nothing re-arms by itself. The modal controller's rules are unit-tested in
``tests/pneutdc_controller/test_modal.py``; the lockstep graph in ``tests/graph``.
"""

from __future__ import annotations

import time

import pytest

from pneutdc_common import topics
from pneutdc_common.cdr import ImuCodec, PressureCodec, decode_named
from pneutdc_common.rigid import MOUNT_NAMES

MS = 1_000_000
#: Static pressures of the four mounts [Pa] (fl, fr, rl, rr; an off-centre load).
P0 = (228_600.0, 214_300.0, 236_100.0, 221_800.0)
pytestmark = pytest.mark.ros


class Rig:
    """The table_controller node, its inputs and what it publishes."""

    def __init__(self, ctx, activate, **overrides) -> None:
        from rclpy.parameter import Parameter
        from sensor_msgs.msg import FluidPressure, Imu

        from pneutdc_controller.table_controller_node import TableControllerNode

        # each mount's absolute static pressure P0_i (the launcher gives the plant's; any
        # plausible values serve: the node reads each chamber's pressure about its own)
        p0 = P0
        params = [
            Parameter(f'static_pressure_{m}', value=float(p))
            for m, p in zip(MOUNT_NAMES, p0, strict=True)
        ]
        params.append(Parameter('activation_requires_input', value=False))
        params += [Parameter(k, value=v) for k, v in overrides.items()]
        self.node = node = TableControllerNode(context=ctx, parameter_overrides=params)
        inputs = {}
        for i in range(4):
            inputs[topics.mount_topic(i, topics.PAYLOAD_ACCEL)] = Imu
            inputs[topics.mount_topic(i, topics.CHAMBER_PRESSURE)] = FluidPressure
        activate(node, inputs)
        self.p0 = p0
        self.sent: list[list[bytes]] = [[] for _ in range(4)]
        for i, pub in enumerate(node.pubs):
            pub.publish = self.sent[i].append
        # what rclpy calls with each message's bytes (the input watch, then the node's own)
        self.accel = [w.subscription.callback for w in node.accel]
        self.pressure = [w.subscription.callback for w in node.pressure]
        self.valve_cb = [node._valve_callback(i) for i in range(4)]
        self.imu, self.fp = ImuCodec('payload', 0.0), PressureCodec('chamber', 0.0)
        self.k = 0

    def valve(self, i: int, state: str, fault: str = '') -> None:
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

        msg = DiagnosticStatus(message=f'{state} (test)')
        msg.values = [KeyValue(key='state', value=state), KeyValue(key='fault', value=fault)]
        self.valve_cb[i](msg)

    def all_valves(self, state: str) -> None:
        for i in range(4):
            self.valve(i, state)

    def samples(self, n: int, silent: tuple[str, ...] = (), pace: float = 0.0) -> None:
        """``n`` samples of every channel but ``silent`` (``'pressure_rl'``...), at rest."""
        for _ in range(n):
            t = self.k * MS
            for i, m in enumerate(MOUNT_NAMES):
                if f'accel_{m}' not in silent:
                    self.accel[i](self.imu.encode(t, 0.0))  # at rest (accel_gravity 0)
                if f'pressure_{m}' not in silent:
                    self.pressure[i](self.fp.encode(t, self.p0[i]))
            self.k += 1
            if pace:
                time.sleep(pace)

    def enable(self, on: bool = True):
        from std_srvs.srv import SetBool

        return self.node._on_enable(SetBool.Request(data=on), SetBool.Response())

    def blends(self, last: int = 1) -> list[float]:
        """The blend of the last ``last`` demands of every mount."""
        out = []
        for sent in self.sent:
            for raw in sent[-last:]:
                decoded = decode_named(raw, topics.DEMAND_NAMES)
                assert decoded is not None
                out.append(decoded[1][1])
        return out

    def published(self) -> int:
        return min(len(s) for s in self.sent)


@pytest.fixture
def rig(ctx, activate):
    r = Rig(ctx, activate)
    yield r
    r.node.destroy_node()


def armed(rig: Rig) -> None:
    """Every compensator driving, the modes switched on and flowing."""
    rig.all_valves('driving')
    rig.samples(5)
    answer = rig.enable()
    assert answer.success, answer.message
    rig.samples(300)
    assert rig.node.core.enabled and rig.node.core.fault is None
    assert max(rig.blends()) > 0.0, 'the modes never blended in'


def test_a_compensator_in_its_safe_state_trips_all_three_modes_until_an_explicit_re_arm(rig):
    armed(rig)
    rig.valve(3, 'tripped', 'chamber/pressure: no sample for 0.010 s')
    fault = rig.node.core.fault
    assert fault is not None and 'mount_rr/actuator_compensator in its safe state' in fault
    assert 'no sample for 0.010 s' in fault
    n = rig.published()
    rig.samples(200)
    # every mount's demand from the trip on: blend 0 (each valve at bias), all four
    assert rig.published() - n == 200 and set(rig.blends(200)) == {0.0}
    # the re-arm is refused, naming the compensator, while it is in its safe state
    answer = rig.enable()
    assert not answer.success
    assert 'mount_rr/actuator_compensator is tripped' in answer.message, answer.message
    # the compensator recovers (re-armed on its own side): nothing re-arms here by itself
    rig.valve(3, 'passive')
    rig.samples(200)
    assert set(rig.blends(200)) == {0.0} and not rig.node.core.enabled
    answer = rig.enable()
    assert answer.success, answer.message
    rig.samples(300)
    assert rig.node.core.fault is None and min(rig.blends()) > 0.0


def test_a_stale_mount_input_trips_all_modes_and_names_the_mount(rig):
    armed(rig)
    # mount rl's pressure sensor stops; the seven other channels go on, 1 ms apart, for
    # longer than stale_time (the starvation that makes a trailing channel stale)
    starve = rig.node.values['stale_time']
    rig.samples(10, silent=('pressure_rl',), pace=0.001)
    assert rig.node.core.fault is None, 'stale before stale_time had passed'
    t0 = time.monotonic()
    while rig.node.core.fault is None and time.monotonic() - t0 < starve + 0.5:
        rig.samples(1, silent=('pressure_rl',), pace=0.001)
    assert time.monotonic() - t0 < starve + 0.1, 'the trip came late'
    fault = rig.node.core.fault
    assert fault is not None and 'mount_rl/chamber/pressure stale' in fault, fault
    assert rig.node.core.trips == 3  # one fault, every mode tripped (T6)
    assert not any(t.enabled for t in rig.node.core.tdcs)
    assert set(rig.blends(5)) == {0.0}


def test_silent_inputs_trip_by_the_watchdog(rig):
    armed(rig)
    timeout = rig.node.values['input_timeout']
    time.sleep(timeout + 0.05)
    rig.node._watch()  # the watchdog's timer callback
    fault = rig.node.core.fault
    assert fault is not None and fault.startswith('mount inputs: no sample for'), fault
    assert not rig.node.core.enabled
    rig.samples(50)  # the inputs come back: still tripped, every demand at blend 0
    assert set(rig.blends(50)) == {0.0} and rig.node.core.fault is not None


def test_enable_is_refused_without_every_compensators_valve_state(rig):
    rig.samples(5)
    answer = rig.enable()
    assert not answer.success and 'no mount_fl/valve/state' in answer.message, answer.message
    for i in range(3):
        rig.valve(i, 'driving')
    answer = rig.enable()
    assert not answer.success and 'no mount_rr/valve/state' in answer.message, answer.message
    rig.valve(3, 'tripped', 'test')
    answer = rig.enable()
    assert not answer.success and 'mount_rr/actuator_compensator is tripped' in answer.message
    rig.samples(50)
    assert set(rig.blends(50)) == {0.0}, 'a refused enable drove the valves'


def test_a_second_publisher_on_a_mount_input_trips_and_is_named(rig, ctx):
    import rclpy
    from sensor_msgs.msg import Imu

    armed(rig)
    topic = topics.mount_topic(1, topics.PAYLOAD_ACCEL)
    intruder = rclpy.create_node('intruder', context=ctx)
    intruder.create_publisher(Imu, topic, 10)
    try:
        deadline = time.monotonic() + 10.0
        while rig.node.core.fault is None and time.monotonic() < deadline:
            rig.node._watch_errors()  # the input check's timer callback
            rig.samples(1)
            time.sleep(0.01)
        fault = rig.node.core.fault
        assert fault is not None and topic in fault and 'intruder' in fault, fault
        rig.samples(20)
        assert set(rig.blends(20)) == {0.0}
    finally:
        intruder.destroy_node()
