"""The realtime plant starts its run only once its consumers are there, a recorder not counted.

Real processes over loopback DDS. The plant waits for the estimator (a subscriber of
payload/accel), the compensator (a subscriber of chamber/pressure, as the estimator, and the
publisher of valve/command) and, with ``wait_for_recorder``, the recorder. The recorder
subscribes to the sensor topics too: counted as a consumer, a recorder that came up before
the estimator let the run start without it, and the estimator's first samples were lost (the
load test saw 337 samples published before the estimator's reader was there, which its
accounting could not name). Here the estimator never comes: the plant must wait out its
``start_delay`` and say that it starts without a controller, not start as if all were there.
The same for a lab's own observer (``ros2 bag record``, a plotter): a node that subscribes to
the sensor topics and publishes nothing of the loop.
"""

from __future__ import annotations

import re

import graphutil
from graphutil import started
import pytest

from pneutdc_bringup.launcher import GraphProcess

pytestmark = [pytest.mark.ros, pytest.mark.slow]

START_DELAY = 8.0  # s (discovery takes a few seconds here: the old count started before it)


def test_a_recorder_is_not_taken_for_the_estimator_at_the_start(tmp_path):
    spec = graphutil.spec(
        tmp_path, 'start', nodes=['plant_sim', 'actuator_compensator', 'recorder'],
        clock_mode='realtime', duration=1.0, start_delay=START_DELAY,
        wait_for_recorder=False,  # (it would wait for the estimate's publisher: not this test)
    )  # fmt: skip
    spec.manage_lifecycle = False  # (the compensator autostarts; no chain to wait for)
    graph = GraphProcess(spec)
    graph.start()
    try:
        started(graph)
        assert graph.procs['plant_sim'].wait(timeout=30) == 0
    finally:
        graph.stop()
    log = graph.log('plant_sim')
    waited = re.search(r'no controller after ([0-9.]+) s.*: starting anyway', log)
    assert waited, log[-2000:]
    assert float(waited.group(1)) >= START_DELAY


def test_a_labs_own_observer_is_not_taken_for_the_estimator_at_the_start(tmp_path):
    # an rclpy node here subscribed to both sensor topics, publishing nothing of the loop,
    # as `ros2 bag record` would be; counted as a consumer it let the run start at once
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import FluidPressure, Imu

    from pneutdc_common.ros.qos import CONTROL_QOS

    spec = graphutil.spec(
        tmp_path, 'observed', nodes=['plant_sim', 'actuator_compensator'],
        clock_mode='realtime', duration=1.0, start_delay=START_DELAY,
    )  # fmt: skip
    spec.manage_lifecycle = False
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=spec.domain_id)
    observer = rclpy.create_node('lab_bag_recorder', context=ctx)
    observer.create_subscription(Imu, '/payload/accel', lambda m: None, CONTROL_QOS)
    observer.create_subscription(FluidPressure, '/chamber/pressure', lambda m: None, CONTROL_QOS)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(observer)
    graph = GraphProcess(spec)
    graph.start()
    try:
        plant = graph.procs['plant_sim']
        while plant.poll() is None:
            executor.spin_once(timeout_sec=0.05)
        assert plant.returncode == 0
    finally:
        graph.stop()
        executor.shutdown()
        observer.destroy_node()
        ctx.try_shutdown()
    log = graph.log('plant_sim')
    waited = re.search(r'no controller after ([0-9.]+) s.*: starting anyway', log)
    assert waited, log[-2000:]
    assert float(waited.group(1)) >= START_DELAY
