"""The valve_excitation node's safety wiring, in process (real rclpy, no mocks).

The excitation core is tested in ``tests/pneutdc_actuator/test_excitation.py``; the node in
a lockstep graph against the offline record in ``tests/pneutdc_bringup/test_commission.py``.
"""

from __future__ import annotations

MS = 1_000_000


def _node(ctx, **params):
    from rclpy.parameter import Parameter

    from pneutdc_actuator.excitation_node import ValveExcitationNode

    overrides = [Parameter('activation_requires_input', value=False), Parameter('seed', value=1)]
    overrides += [Parameter(k, value=v) for k, v in params.items()]
    node = ValveExcitationNode(context=ctx, parameter_overrides=overrides)
    sent: list[bytes] = []
    node.pub.publish = sent.append  # what would go to the valve (the real publisher stays)
    return node, sent


def _volts(raw: bytes) -> float:
    from pneutdc_common.cdr import decode_float64

    return decode_float64(raw)


def test_it_refuses_to_start_while_the_tdc_is_active(ctx, activate):
    from sensor_msgs.msg import FluidPressure
    from std_msgs.msg import Bool

    node, _ = _node(ctx)
    try:
        node._on_tdc_active(Bool(data=True))
        activate_failed = False
        try:
            activate(node, {'chamber/pressure': FluidPressure})
        except AssertionError:
            activate_failed = True
        assert activate_failed and node.state == 'inactive'
        assert 'tdc/active is true' in (node.activation_refused or ''), node.activation_refused
    finally:
        node.destroy_node()


def test_an_error_on_diagnostics_stops_the_run_and_the_valve_goes_to_bias(ctx, activate):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from sensor_msgs.msg import FluidPressure

    from pneutdc_common.cdr import PressureCodec

    node, sent = _node(ctx, lead_in=0.0, duration=30.0, amplitude=0.05)
    try:
        activate(node, {'chamber/pressure': FluidPressure})
        bias = node.config.idle
        p0 = node.values['static_pressure']
        pressure = PressureCodec('chamber', 0.0)
        for k in range(500):
            node._on_pressure(pressure.encode(k * MS, p0))
        driven = [_volts(b) for b in sent]
        assert len(driven) == 500 and max(abs(v - bias) for v in driven) > 0.01
        error = DiagnosticStatus(level=DiagnosticStatus.ERROR, name='/plant_sim: plant',
                                 message='test: chamber overpressure')  # fmt: skip
        node._on_diagnostics(DiagnosticArray(status=[error]))
        sent.clear()
        for k in range(500, 600):
            node._on_pressure(pressure.encode(k * MS, p0))
        assert [_volts(b) for b in sent] == [bias] * 100  # the very next sample, and on
        outcome = node.outcome()
        assert outcome['state'] == 'stopped'
        assert 'ERROR on /diagnostics from /plant_sim' in outcome['reason']
    finally:
        node.destroy_node()


def test_a_pressure_excursion_stops_the_run(ctx, activate):
    from sensor_msgs.msg import FluidPressure

    from pneutdc_common.cdr import PressureCodec

    node, sent = _node(ctx, lead_in=0.0, duration=30.0)
    try:
        activate(node, {'chamber/pressure': FluidPressure})
        limit = node.values['pressure_limit']
        p0 = node.values['static_pressure']
        pressure = PressureCodec('chamber', 0.0)
        for k in range(100):
            node._on_pressure(pressure.encode(k * MS, p0))
        node._on_pressure(pressure.encode(100 * MS, p0 + 2.0 * limit))
        sent.clear()
        node._on_pressure(pressure.encode(101 * MS, p0))
        assert [_volts(b) for b in sent] == [node.config.idle]
        assert node.outcome()['state'] == 'stopped'
    finally:
        node.destroy_node()
