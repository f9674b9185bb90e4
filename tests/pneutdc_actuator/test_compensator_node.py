"""The compensator node's wiring, in process: decoding, plausibility, supervisor, publishing.

The safety rules themselves are unit-tested in ``tests/pneutdc_actuator/test_supervisor.py``.
"""

from __future__ import annotations

import time

MS = 1_000_000


def _compensator(ctx, activate, **overrides):
    """An active compensator in process whose valve commands are collected, and its codecs.

    Returns (node, sent commands, pressure codec, demand codec, static pressure [Pa]).
    """
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import FluidPressure, JointState

    from pneutdc_actuator.compensator_node import CompensatorNode
    from pneutdc_common.cdr import NamedVectorCodec, PressureCodec
    from pneutdc_common.topics import DEMAND_NAMES

    values = {'stale_time': 0.001, 'activation_requires_input': False, **overrides}
    node = CompensatorNode(
        context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in values.items()]
    )
    activate(node, {'tdc/pressure_demand': JointState, 'chamber/pressure': FluidPressure})
    sent: list[bytes] = []
    node.pub.publish = sent.append
    pressure, demand = PressureCodec('chamber', 0.0), NamedVectorCodec('chamber', DEMAND_NAMES)
    return node, sent, pressure, demand, node.conventions.static_pressure


def test_compensator_counts_forged_inputs_and_is_not_tripped_by_them(ctx, activate):
    """Fault 2 at the compensator, in process: a chamber-pressure message stamped 10 s ahead
    is rejected and counted, not taken as "the demand is 10 000 samples old" (which tripped
    the valve to bias in a fault-injection run); an out-of-range demand is counted also while
    the compensator is in its safe state."""

    from pneutdc_actuator.supervisor import WARM_UP

    node, _, pressure, demand, p0 = _compensator(ctx, activate)
    for k in range(WARM_UP + 50):
        node._on_pressure(pressure.encode(k * MS, p0 + 1.0))
        node._on_demand(demand.encode(k * MS, (1.0, 1.0)))
    assert node.supervisor.fault is None and node.supervisor.state == 'driving'
    time.sleep(0.003)  # the last demand is older than a period: a stale check would trip
    node._on_pressure(pressure.encode((WARM_UP + 10_000) * MS, p0 + 1.0))
    assert node.supervisor.fault is None, node.supervisor.fault
    assert node.pairer.counters.far_ahead == {'pressure': 1}
    node.supervisor.trip('test: safe state')
    node._on_demand(demand.encode((WARM_UP + 60) * MS, (1e12, 1.0)))
    assert node.pairer.counters.out_of_range == {'demand': 1}
    node.destroy_node()


def test_a_sample_answered_at_bias_is_not_commanded_again_when_its_demand_comes_late(
    ctx, activate
):
    """The realtime graph test's TDC trip, at its first cause: a TDC held off for a while
    (a live parameter set) made the compensator answer the pressure samples at bias; when
    the TDC's demands for those samples came, the pairing delivered each of them again (with
    the pressure held) and the compensator sent a second command for 458 samples in a burst.
    The valve's queue then held them ahead of the real commands."""

    node, sent, pressure, demand, p0 = _compensator(ctx, activate, stale_samples=5)
    for k in range(60):  # TDC off (blend 0): the valve at bias, one command per sample
        node._on_pressure(pressure.encode(k * MS, p0 + 1.0))
        node._on_demand(demand.encode(k * MS, (0.0, 0.0)))
    assert len(sent) == 60
    time.sleep(0.003)  # the TDC held off: its demand is older than stale_time
    # 60-64 wait for their demand; from 65 on (6 samples old) it is stale: bias
    for k in range(60, 80):
        node._on_pressure(pressure.encode(k * MS, p0 + 1.0))
    assert node.supervisor.safe_commands == 15 and len(sent) == 60 + 15
    for k in range(60, 81):  # the TDC catches up: 60-64 are paired and answered once each
        node._on_demand(demand.encode(k * MS, (0.0, 0.0)))
    node._on_pressure(pressure.encode(80 * MS, p0 + 1.0))
    assert len(sent) == 60 + 15 + 5 + 1, len(sent)  # not 65-79 a second time
    assert node.supervisor.superseded == 15
    node.destroy_node()


def test_a_second_publisher_of_the_valve_command_is_named_and_sends_the_valve_to_bias(
    ctx, activate
):
    """Tried as a hostile user: a foreign node publishing valve/command drove the valve while
    the compensator, in its safe state, blamed the drift on its bias ("the bias does not hold
    the chamber"). The valve cannot tell two drivers apart: the compensator names the other
    publisher as an input error, goes to its safe state if it drives, and says so."""
    import rclpy
    from std_msgs.msg import Float64

    from pneutdc_actuator.supervisor import WARM_UP

    node, _, pressure, demand, p0 = _compensator(ctx, activate)
    for k in range(WARM_UP + 10):
        node._on_pressure(pressure.encode(k * MS, p0 + 1.0))
        node._on_demand(demand.encode(k * MS, (1.0, 1.0)))
    assert node.supervisor.state == 'driving' and node.input_errors() == []
    intruder = rclpy.create_node('intruder', context=ctx)
    intruder.create_publisher(Float64, '/valve/command', 10)
    t_end = time.monotonic() + 10.0
    while not node.input_errors():
        assert time.monotonic() < t_end, 'the second publisher was never seen'
        time.sleep(0.02)
    (error,) = node.input_errors()
    assert error.startswith('/valve/command: also published by /intruder'), error
    node.on_input_errors(node.input_errors())
    assert node.supervisor.state == 'tripped' and 'also published by /intruder' in (
        node.supervisor.fault or ''
    )
    intruder.destroy_node()
    node.destroy_node()
