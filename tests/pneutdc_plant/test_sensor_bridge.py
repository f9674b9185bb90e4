"""Sensor bridge: the core conversions (no ROS) and the real fake_daq -> sensor_bridge graph.

Reference values: PCB 393B05 accelerometers 10 V/g, PCB 106B pressure sensor 43 mV/kPa
(paper Section 3.1), valve input 0-5 V (Section 3.2), standard gravity 9.80665 m/s^2.
"""

from __future__ import annotations

import math
import time

import pytest

from pneutdc_common.calibration import accelerometer_calibration, pressure_calibration
from pneutdc_common.errors import ParameterError
from pneutdc_common.paramspec import defaults
from pneutdc_plant.bridge import (
    BRIDGE_PARAMETERS,
    BridgeConfig,
    BridgeSample,
    ChannelMap,
    Rejection,
    SensorBridge,
    bridge_config,
)
from pneutdc_plant.config import PLANT_PARAMETERS, build_plant, plant_values
from pneutdc_plant.fake_daq import (
    FAULT_LOST,
    FAULT_NAN,
    FAULT_NONE,
    FAULT_OUT_OF_RANGE,
    fake_daq_parameters,
    fault_at,
)

G = 9.80665  # standard gravity [m/s^2]
NAN = float('nan')


def values(**overrides):
    v = defaults(BRIDGE_PARAMETERS)
    v.update(overrides)
    return v


def make(**overrides) -> SensorBridge:
    return SensorBridge(bridge_config(values(**overrides)))


# -- conversions ----------------------------------------------------------------------------
def test_default_calibrations_are_the_papers_sensors():
    cfg = bridge_config(values())
    assert cfg.payload_accel == accelerometer_calibration()
    assert cfg.base_accel == accelerometer_calibration()
    assert cfg.pressure == pressure_calibration()
    assert cfg.channels == ChannelMap(0, 1, 2, 3)


def test_accelerometers_read_10_volts_per_g():
    b = make()
    s = b.convert([10.0 / 2, -1.0, 0.0, 0.0])  # 0.5 g payload, -0.1 g base
    assert isinstance(s, BridgeSample)
    assert s.payload_accel == pytest.approx(0.5 * G, rel=1e-12)
    assert s.base_accel == pytest.approx(-0.1 * G, rel=1e-12)


def test_pressure_sensor_reads_43_millivolts_per_kilopascal():
    s = make().convert([0.0, 0.0, 0.043, 0.0])
    assert s.chamber_pressure == pytest.approx(1000.0, rel=1e-12)
    s = make().convert([0.0, 0.0, -2.15, 0.0])  # -50 kPa dynamic
    assert s.chamber_pressure == pytest.approx(-50e3, rel=1e-12)


def test_offsets_and_sign_apply():
    b = make(payload_accel_cal_offset=0.2, pressure_cal_offset=-100.0, base_accel_sign=-1)
    s = b.convert([0.0, 1.0, 0.043, 0.0])
    assert s.payload_accel == pytest.approx(0.2, abs=1e-15)  # 0 V reads the offset
    assert s.base_accel == pytest.approx(-0.1 * G, rel=1e-12)  # upside down
    assert s.chamber_pressure == pytest.approx(900.0, rel=1e-12)


def test_conversion_inverts_the_calibration_to_rounding():
    cfg = bridge_config(values(payload_accel_sign=-1, base_accel_cal_offset=0.01))
    b = SensorBridge(cfg)
    for n, (a, x, p) in enumerate([(1e-3, -2e-4, 12.5), (-0.3, 0.7, -4e4), (0.0, 0.0, 0.0)]):
        scan = [cfg.payload_accel.to_volts(a), cfg.base_accel.to_volts(x)]
        scan += [cfg.pressure.to_volts(p), float(n)]
        s = b.convert(scan)
        assert s.payload_accel == pytest.approx(a, rel=1e-12, abs=1e-15)
        assert s.base_accel == pytest.approx(x, rel=1e-12, abs=1e-15)
        assert s.chamber_pressure == pytest.approx(p, rel=1e-12, abs=1e-9)


def test_bridge_reproduces_the_simulated_plant_readings():
    """Plant reading -> fake DAQ volts -> bridge SI equals the reading (what plant_sim sends)."""
    v = plant_values({'ground_period': 2.0, 'payload_accel_offset': 1e-3})
    plant = build_plant(v)
    cfg = bridge_config({**defaults(BRIDGE_PARAMETERS), 'pressure_sign': -1})
    b = SensorBridge(cfg)
    for k in range(500):
        m = plant.measure()
        scan = [
            cfg.payload_accel.to_volts(m.payload_accel),
            cfg.base_accel.to_volts(m.base_accel),
            cfg.pressure.to_volts(m.chamber_pressure),
            float(k),
        ]
        s = b.convert(scan)
        assert isinstance(s, BridgeSample), s
        assert s.index == k
        assert s.payload_accel == pytest.approx(m.payload_accel, rel=1e-12, abs=1e-18)
        assert s.base_accel == pytest.approx(m.base_accel, rel=1e-12, abs=1e-18)
        assert s.chamber_pressure == pytest.approx(m.chamber_pressure, rel=1e-12, abs=1e-9)
        plant.advance(2.5 + 0.1 * math.sin(k / 20))


# -- rejection ------------------------------------------------------------------------------
def test_out_of_range_scans_are_rejected_and_counted():
    b = make()
    assert isinstance(b.convert([5.0, 0.0, 0.0, 0.0]), BridgeSample)  # at full scale: kept
    r = b.convert([0.0, 5.01, 0.0, 1.0])
    assert r == Rejection('out_of_range', 'base_accel', 1, 5.01)
    r = b.convert([0.0, 0.0, -6.0, 2.0])
    assert (r.reason, r.channel) == ('out_of_range', 'pressure')
    b2 = make(pressure_full_scale=10.0)
    assert isinstance(b2.convert([0.0, 0.0, -6.0, 0.0]), BridgeSample)
    c = b.counters
    assert (c.scans, c.accepted, c.rejected['out_of_range']) == (3, 1, 2)
    assert c.rejected_channels == {'base_accel': 1, 'pressure': 1}


@pytest.mark.parametrize('bad', [NAN, math.inf, -math.inf])
def test_non_finite_scans_are_rejected(bad):
    b = make()
    r = b.convert([0.0, 0.0, bad, 0.0])
    assert isinstance(r, Rejection)
    assert (r.reason, r.channel) == ('non_finite', 'pressure')
    assert b.counters.rejected['non_finite'] == 1
    assert b.counters.accepted == 0


def test_short_scan_is_rejected():
    b = make()
    assert b.convert([0.0, 0.0, 0.0]).reason == 'short_scan'  # counter channel 3 missing
    b = make(counter_channel=-1)
    assert isinstance(b.convert([0.0, 0.0, 0.0]), BridgeSample)
    assert b.convert([0.0, 0.0]).reason == 'short_scan'
    assert b.counters.rejected['short_scan'] == 1


# -- counter --------------------------------------------------------------------------------
def test_counter_gaps_duplicates_and_backwards_are_counted():
    b = make()
    out = [b.convert([0.0, 0.0, 0.0, float(n)]) for n in (10, 11, 14, 15, 15, 12, 18)]
    kinds = [o.reason if isinstance(o, Rejection) else o.index for o in out]
    assert kinds == [0, 1, 4, 5, 'counter_duplicate', 'counter_backwards', 8]
    assert [o.lost for o in out if isinstance(o, BridgeSample)] == [0, 0, 2, 0, 2]
    c = b.counters
    assert (c.counter_gaps, c.lost_samples) == (2, 4)
    assert (c.rejected['counter_duplicate'], c.rejected['counter_backwards']) == (1, 1)


def test_rejected_scan_with_valid_counter_is_not_a_gap():
    b = make()
    b.convert([0.0, 0.0, 0.0, 0.0])
    assert b.convert([NAN, 0.0, 0.0, 1.0]).reason == 'non_finite'
    s = b.convert([0.0, 0.0, 0.0, 2.0])
    assert (s.index, s.lost, b.counters.counter_gaps) == (2, 0, 0)


@pytest.mark.parametrize('bad', [NAN, -1.0, 3.5, math.inf])
def test_invalid_counter_is_rejected(bad):
    b = make()
    r = b.convert([0.0, 0.0, 0.0, bad])
    assert (r.reason, r.channel) == ('counter_invalid', 'counter')


def test_without_counter_scans_are_counted_including_rejected_ones():
    b = make(counter_channel=-1)
    assert b.convert([0.0, 0.0, 0.0]).index == 0
    assert b.convert([9.0, 0.0, 0.0]).index == 1  # rejected, still sample 1
    assert b.convert([0.0, 0.0, 0.0]).index == 2
    assert b.counters.counter_gaps == 0


def test_counter_given_out_of_band():
    b = make(counter_channel=-1)
    assert b.convert([0.0, 0.0, 0.0], counter=5).index == 0
    s = b.convert([0.0, 0.0, 0.0], counter=8)
    assert (s.index, s.counter, s.lost) == (3, 8, 2)


# -- valve ----------------------------------------------------------------------------------
def test_valve_output_clamps_to_0_5_volts_and_nan_gives_bias():
    b = make()
    got = [b.valve_output(x) for x in (7.0, -1.0, 2.0, 5.0, 0.0, NAN, math.inf, -math.inf)]
    assert got == [5.0, 0.0, 2.0, 5.0, 0.0, 2.5, 2.5, 2.5]
    c = b.counters
    assert (c.clamped_high, c.clamped_low, c.non_finite_commands, c.commands) == (1, 1, 3, 8)
    assert math.isinf(b.last_command) and b.last_output == 2.5
    assert b.hold_output() == 2.5 and c.held_outputs == 1


def test_valve_range_and_bias_are_parameters():
    b = make(valve_min_voltage=1.0, valve_max_voltage=4.0, valve_bias_voltage=2.0)
    assert [b.valve_output(x) for x in (0.5, 4.5, NAN, 3.0)] == [1.0, 4.0, 2.0, 3.0]


# -- configuration errors -------------------------------------------------------------------
def test_configuration_errors_name_the_parameter_and_value():
    with pytest.raises(ParameterError, match="'payload_accel_channel'.*'pressure_channel'.*2"):
        bridge_config(values(payload_accel_channel=2))
    with pytest.raises(ParameterError, match="'counter_channel'.*1"):
        bridge_config(values(counter_channel=1))
    with pytest.raises(ParameterError, match="'base_accel_sign' must be \\+1 or -1, got 0"):
        bridge_config(values(base_accel_sign=0))
    with pytest.raises(ParameterError, match='pressure_sensitivity must be > 0'):
        bridge_config(values(pressure_sensitivity=0.0))
    with pytest.raises(ParameterError, match='valve_min_voltage .*5.0 V.* below'):
        bridge_config(values(valve_min_voltage=5.0))
    with pytest.raises(ParameterError, match='valve_bias_voltage must be in .*got 6.0'):
        bridge_config(values(valve_bias_voltage=6.0))
    with pytest.raises(ParameterError, match="'pressure_channel' must be a channel index"):
        ChannelMap(pressure=-1)
    with pytest.raises(ParameterError):
        BridgeConfig(valve_min_voltage=NAN)


def test_parameters_shared_with_the_plant_agree():
    plant = {s.name: s for s in PLANT_PARAMETERS}
    shared = [s for s in BRIDGE_PARAMETERS if s.name in plant]
    assert {s.name for s in shared} >= {'valve_min_voltage', 'valve_bias_voltage', 'duration'}
    for s in shared:
        assert (s.default, s.unit) == (plant[s.name].default, plant[s.name].unit), s.name
    names = [s.name for s in fake_daq_parameters()]
    assert len(names) == len(set(names))
    assert len(BRIDGE_PARAMETERS) == len({s.name for s in BRIDGE_PARAMETERS})


def test_fault_schedule():
    faults = [fault_at(k, 5, 3, 2) for k in range(11)]
    assert faults == [0, 0, 1, 2, 1, 3, 2, 0, 1, 2, 3]
    assert fault_at(0, 1, 1, 1) == FAULT_NONE


# -- the real processes ---------------------------------------------------------------------
N_SAMPLES = 1500  # 1.5 s of DAQ time at 1 kHz
SKIP, NAN_EVERY, OOR_EVERY = 101, 89, 97
P0 = 3.51e5
CLAMP_AT = {50: 7.0, 60: -1.0, 70: NAN}  # payload message number -> command sent [V]
NORMAL_COMMAND = 2.6


def expected_faults():
    faults = [fault_at(k, SKIP, NAN_EVERY, OOR_EVERY) for k in range(N_SAMPLES)]
    gaps = sum(
        1 for k in range(1, N_SAMPLES) if faults[k] != FAULT_LOST and faults[k - 1] == FAULT_LOST
    )
    return faults, gaps


@pytest.mark.ros
def test_fake_daq_through_bridge(tmp_path, monkeypatch):
    """Real fake_daq and sensor_bridge processes; a probe node here plays the controller."""
    from diagnostic_msgs.msg import DiagnosticArray
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rosutil import ros_env, start_node, stop, unique_domain_id, unique_namespace
    from sensor_msgs.msg import FluidPressure, Imu
    from std_msgs.msg import Float64, Float64MultiArray

    from pneutdc_common.ros.messages import ns_from_stamp
    from pneutdc_common.ros.qos import CONTROL_QOS

    domain = unique_domain_id()
    env = ros_env(domain)
    ns = unique_namespace('bridge_test')  # apart even from a graph that shares the domain
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    monkeypatch.delenv('ROS_LOCALHOST_ONLY', raising=False)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = Node('bridge_probe', namespace=ns, context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)

    got: dict[str, list] = {'payload': [], 'base': [], 'pressure': [], 'out': []}
    refs: dict[int, tuple[float, ...]] = {}
    diag: list[dict[str, str]] = []
    cmd_pub = node.create_publisher(Float64, 'valve/command', CONTROL_QOS)

    def on_payload(msg: Imu) -> None:
        n = len(got['payload'])
        got['payload'].append(
            (ns_from_stamp(msg.header.stamp), msg.linear_acceleration.z, msg.header.frame_id)
        )
        cmd_pub.publish(Float64(data=CLAMP_AT.get(n, NORMAL_COMMAND)))

    def on_imu(key):
        return lambda msg: got[key].append(
            (ns_from_stamp(msg.header.stamp), msg.linear_acceleration.z, msg.header.frame_id)
        )

    def on_pressure(msg: FluidPressure) -> None:
        got['pressure'].append(
            (ns_from_stamp(msg.header.stamp), msg.fluid_pressure, msg.header.frame_id)
        )

    def on_ref(msg: Float64MultiArray) -> None:
        refs[int(msg.data[0])] = tuple(msg.data[1:])

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name == f'{ns}/sensor_bridge: bridge':
                diag.append({kv.key: kv.value for kv in st.values})

    from_bridge = [
        node.create_subscription(Imu, 'payload/accel', on_payload, CONTROL_QOS),
        node.create_subscription(Imu, 'base/accel', on_imu('base'), CONTROL_QOS),
        node.create_subscription(FluidPressure, 'chamber/pressure', on_pressure, CONTROL_QOS),
        node.create_subscription(
            Float64, 'daq/analog_out', lambda m: got['out'].append(m.data), CONTROL_QOS
        ),
    ]
    node.create_subscription(Float64MultiArray, 'daq/reference', on_ref, CONTROL_QOS)
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 50)

    calib = ['-r', f'__ns:={ns}', '-p', 'payload_accel_sign:=-1']
    calib += ['-p', 'base_accel_cal_offset:=0.01']
    fake_args = [
        '--ros-args',
        *calib,
        '-p', f'duration:={N_SAMPLES / 1000.0}',
        '-p', 'counter_start:=1000',
        '-p', f'fault_skip_every:={SKIP}',
        '-p', f'fault_nan_every:={NAN_EVERY}',
        '-p', f'fault_out_of_range_every:={OOR_EVERY}',
        '-p', 'reference_topic:=daq/reference',
        '-p', 'start_delay:=15.0',
    ]  # fmt: skip
    t_start = time.monotonic()
    wall_start_ns = time.time_ns()
    bridge = start_node(
        'pneutdc_plant.sensor_bridge_node', ['--ros-args', *calib], env, tmp_path / 'bridge.log'
    )
    faults, gaps = expected_faults()
    published = sum(f != FAULT_LOST for f in faults)
    accepted = [k for k, f in enumerate(faults) if f == FAULT_NONE]
    rejected = published - len(accepted)
    fake = None
    try:
        deadline = t_start + 30.0
        # the bridge's first messages are lost unless it is matched with the probe first
        while time.monotonic() < deadline and not (
            all(sub.get_publisher_count() > 0 for sub in from_bridge)
            and cmd_pub.get_subscription_count() > 0
        ):
            assert bridge.poll() is None, bridge.log_path.read_text()[-3000:]
            executor.spin_once(timeout_sec=0.05)
        fake = start_node('pneutdc_plant.fake_daq', fake_args, env, tmp_path / 'fake_daq.log')
        while fake.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert fake.poll() == 0, fake.log_path.read_text()[-3000:]
        t_run = time.monotonic() - t_start
        # the bridge's 1 Hz diagnostics eventually show every scan
        while time.monotonic() < deadline and not (
            diag and int(diag[-1]['scans_received']) == published
        ):
            executor.spin_once(timeout_sec=0.05)
        for _ in range(10):  # collect anything still in flight
            executor.spin_once(timeout_sec=0.01)
    finally:
        bridge_rc = stop(bridge)
        if fake is not None:
            stop(fake)
        executor.shutdown()
        node.destroy_node()
        ctx.try_shutdown()
    logs = bridge.log_path.read_text()[-3000:]
    assert bridge_rc == 0, logs
    assert t_run < 30.0
    # in lockstep the DAQ waited for no reply it did not get: a lost scan expects none
    # (a pacing that waits for one per simulated sample holds 1 s per lost scan here)
    finished = [x for x in fake.log_path.read_text().splitlines() if 'finished:' in x]
    assert finished and finished[-1].endswith(', 0 missing'), finished

    # every sample's reference reached the probe
    assert sorted(refs) == [1000 + k for k in range(N_SAMPLES)]
    # only the good scans were forwarded, stamped t0 + n * 1 ms (n from the counter)
    period = 1_000_000
    for key in ('payload', 'base', 'pressure'):
        stamps = [m[0] for m in got[key]]
        assert stamps == sorted(stamps), key
        t0 = stamps[0]
        assert all((s - t0) % period == 0 for s in stamps), key
        assert [(s - t0) // period for s in stamps] == accepted, key
    assert abs(got['payload'][0][0] - wall_start_ns) < 30e9  # t0 is wall time
    # SI values equal the plant readings (what plant_sim would publish), to rounding
    t0 = got['payload'][0][0]
    for (s, z, frame), (_, xb, fb), (_, p, fc) in zip(
        got['payload'], got['base'], got['pressure'], strict=True
    ):
        k = (s - t0) // period
        ref_payload, ref_base, ref_pressure, fault = refs[1000 + k]
        assert fault == FAULT_NONE
        assert z == pytest.approx(ref_payload, rel=1e-12, abs=1e-15), k
        assert xb == pytest.approx(ref_base, rel=1e-12, abs=1e-15), k
        assert p == pytest.approx(P0 + ref_pressure, rel=0, abs=1e-6), k
        assert (frame, fb, fc) == ('payload', 'base', 'chamber')
    # a 7 V command leaves as 5 V, -1 V as 0 V, NaN as the 2.5 V bias; one output per scan
    out = got['out']
    assert all(0.0 <= x <= 5.0 for x in out), [x for x in out if not 0.0 <= x <= 5.0]
    assert 5.0 in out and 0.0 in out and 2.5 in out and 7.0 not in out
    assert len(out) == published  # answers to good scans (probe) + holds for rejected ones
    # the counts on /diagnostics
    d = {k: int(v) for k, v in diag[-1].items() if k.startswith(('scans', 'rej', 'counter'))}
    n_nan = faults.count(FAULT_NAN)
    n_oor = faults.count(FAULT_OUT_OF_RANGE)
    assert n_nan > 10 and n_oor > 10 and gaps > 10  # the schedule really injects faults
    assert d['scans_received'] == published
    assert d['scans_accepted'] == len(accepted)
    assert d['scans_rejected'] == rejected
    assert d['rejected_non_finite'] == n_nan
    assert d['rejected_channel_pressure'] == n_nan
    assert d['rejected_out_of_range'] == n_oor
    assert d['rejected_channel_base_accel'] == n_oor
    assert d['counter_gaps'] == gaps
    assert int(diag[-1]['lost_samples']) == faults.count(FAULT_LOST)
    assert int(diag[-1]['clamped_high']) == 1
    assert int(diag[-1]['clamped_low']) == 1
    assert int(diag[-1]['non_finite_commands']) == 1
    assert int(diag[-1]['commands_received']) == len(accepted)  # one per good scan, no others
    assert int(diag[-1]['held_outputs']) == rejected


@pytest.mark.ros
def test_bridge_node_shell_in_process():
    """The node's own logic, callbacks called directly: duration, hold on reject, errors."""
    import rclpy
    from rclpy.parameter import Parameter
    from rosutil import unique_domain_id
    from std_msgs.msg import Float64, Float64MultiArray

    from pneutdc_plant.sensor_bridge_node import SensorBridgeNode

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=unique_domain_id(offset=1))
    try:
        node = SensorBridgeNode(
            context=ctx,
            parameter_overrides=[
                Parameter('duration', value=0.004),
                Parameter('counter_channel', value=-1),
            ],
        )
        held = []
        node.pub_out.publish = lambda msg: held.append(msg.data)  # what goes to the DAQ
        node._on_command(Float64(data=9.0))
        for scan in ([0.0, 0.0, 0.0], [0.0, NAN, 0.0], [0.0, 0.0, 0.0]):
            node._on_scan(Float64MultiArray(data=scan))
        assert not node.done  # 3 of 4 samples
        assert held == [5.0, 5.0]  # clamped command, then held for the NaN scan
        node._on_scan(Float64MultiArray(data=[0.0, 0.0, 0.0]))
        assert node.done and node.last_index == 3
        assert node.bridge.counters.as_dict()['rejected_non_finite'] == 1
        node.destroy_node()
        with pytest.raises(ParameterError, match="'base_accel_channel' and 'pressure_channel'"):
            SensorBridgeNode(
                context=ctx, parameter_overrides=[Parameter('pressure_channel', value=1)]
            )
    finally:
        ctx.try_shutdown()


def test_the_sensor_side_nodes_refuse_a_static_pressure_to_be_measured():
    """``static_pressure: 0`` (the estimator measures P0) cannot drive a node that publishes
    the absolute pressure: the bridge and the plant say so instead of publishing p + 0."""
    from pneutdc_common.errors import ParameterError
    from pneutdc_plant.parameters import absolute_static_pressure

    assert absolute_static_pressure(3.51e5, 'sensor_bridge') == 3.51e5
    with pytest.raises(ParameterError, match='sensor_bridge: static_pressure 0: 0 .measure P0'):
        absolute_static_pressure(0.0, 'sensor_bridge')


@pytest.mark.ros
def test_the_bridge_node_refuses_static_pressure_0(ctx):
    from rclpy.parameter import Parameter

    from pneutdc_common.errors import ParameterError
    from pneutdc_plant.sensor_bridge_node import SensorBridgeNode

    with pytest.raises(ParameterError, match='static_pressure 0'):
        SensorBridgeNode(
            context=ctx, parameter_overrides=[Parameter('static_pressure', value=0.0)]
        )
