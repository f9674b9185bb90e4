"""The state estimator node's wiring, in process: decoding, pairing, staleness, publishing.

The staleness rule itself is unit-tested in ``tests/pneutdc_common/test_safety.py``; this
checks that the node feeds it and withholds (and resumes) the estimate accordingly.
"""

from __future__ import annotations

import time

MS = 1_000_000


def test_estimator_withholds_the_estimate_only_while_a_channel_is_stale(ctx, activate):
    """The real node, in process: a burst makes chamber/pressure stale (estimate withheld,
    ERROR); the late messages and the next in-step samples bring it back."""
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import FluidPressure, Imu

    from pneutdc_common.cdr import ImuCodec, PressureCodec
    from pneutdc_controller.state_estimator_node import StateEstimatorNode

    node = StateEstimatorNode(
        context=ctx,
        parameter_overrides=[
            Parameter('stale_time', value=0.001),
            Parameter('activation_requires_input', value=False),
        ],
    )
    activate(node, {'payload/accel': Imu, 'chamber/pressure': FluidPressure})
    published: list[bytes] = []
    node.pub.publish = published.append  # count what the node would send
    imu, pressure = ImuCodec('payload', 0.0), PressureCodec('chamber', 0.0)
    p0 = node.conventions.static_pressure

    def accel(k):
        node._on_accel(imu.encode(k * MS, 0.01))

    def press(k):
        node._on_pressure(pressure.encode(k * MS, p0 + 1.0))

    for k in range(50):
        accel(k)
        press(k)
    assert len(published) == 50 and node.stale is None
    for k in range(50, 60):  # burst: accel ahead, pressure silent for > 1 period
        accel(k)
        time.sleep(0.0005)
    assert node.stale == 'chamber/pressure'
    withheld = node.suppressed
    assert withheld > 0
    for k in range(50, 60):  # the pressure backlog, late
        press(k)
    n = len(published)
    for k in range(60, 100):
        accel(k)
        press(k)
    assert node.stale is None, 'the estimator stayed latched on a channel that is back'
    assert len(published) - n == 40
    assert node.suppressed == withheld
    node.destroy_node()
