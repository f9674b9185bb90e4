"""In-process delivery (``pneutdc_common.ros.local``) over the real rclpy and Fast DDS.

The nodes under test share this process (as ``compose --intra-process`` runs them); a
subscriber or a foreign publisher in a separate process stands for the rest of the graph.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.ros

_PEER = r"""
import sys, time, rclpy
from std_msgs.msg import Float64
from pneutdc_common.ros.qos import CONTROL_QOS
role, seconds = sys.argv[1], float(sys.argv[2])
rclpy.init()
node = rclpy.create_node('peer_' + role)
got = []
if role == 'sub':
    node.create_subscription(Float64, '/x', lambda m: got.append(m.data), CONTROL_QOS)
else:
    pub = node.create_publisher(Float64, '/x', CONTROL_QOS)
print('ready', flush=True)
end = time.monotonic() + seconds
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.01)
    if role == 'pub':
        pub.publish(Float64(data=-1.0))
print(len(got), flush=True)
"""


@pytest.fixture
def bus():
    from pneutdc_common.ros import local

    yield local.enable()
    local.disable()


def _nodes(ctx, *names):
    from rclpy.experimental import EventsExecutor

    from pneutdc_common.ros.spin import NodeShell

    nodes = [NodeShell(name, context=ctx) for name in names]
    ex = EventsExecutor(context=ctx)
    for n in nodes:
        ex.add_node(n)
    return nodes, ex


def _spin(ex, seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.01)


def _peer(ctx, role, seconds):
    env = {**os.environ, 'ROS_DOMAIN_ID': str(ctx.get_domain_id())}
    proc = subprocess.Popen(
        [sys.executable, '-c', _PEER, role, str(seconds)],
        env=env,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout.readline().strip() == 'ready'
    return proc


def _wait(condition, ex, timeout=10.0):
    end = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < end, 'timed out'
        ex.spin_once(timeout_sec=0.05)


def test_a_publish_reaches_the_process_subscriptions_in_process_after_it_returns(ctx, bus):
    from std_msgs.msg import Float64

    from pneutdc_common.cdr import decode_float64
    from pneutdc_common.ros.local import LocalPublisher
    from pneutdc_common.ros.qos import CONTROL_QOS

    (a, b), ex = _nodes(ctx, 'a', 'b')
    pub = a.create_publisher(Float64, '/x', CONTROL_QOS)
    typed, raw = [], []
    b.create_subscription(Float64, '/x', typed.append, CONTROL_QOS)
    b.create_subscription(Float64, '/x', raw.append, CONTROL_QOS, raw=True)
    assert isinstance(pub, LocalPublisher)
    _wait(lambda: pub.get_subscription_count() == 2, ex)  # real DDS endpoints: the same graph
    sent = [Float64(data=float(i)) for i in range(300)]
    for msg in sent:
        pub.publish(msg)
        # no callback inside the publish: the executor's next turn runs it
        assert len(typed) == len(raw) < 300
        ex.spin_once(timeout_sec=0.0)
    _spin(ex, 0.3)  # nothing more comes over DDS (no duplicate)
    assert [m.data for m in typed] == [float(i) for i in range(300)]
    assert all(t is not s for t, s in zip(typed, sent, strict=True))  # a copy, not the object
    assert [decode_float64(r) for r in raw] == [float(i) for i in range(300)]
    assert bus.delivered == 600 and bus.sent_to_dds == 0


def test_latched_and_shared_topics_and_an_incompatible_qos_stay_with_dds(ctx, bus):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.publisher import Publisher
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Bool, Float64

    from pneutdc_common.ros.qos import CONTROL_QOS, LATCHED_QOS

    (a, b), ex = _nodes(ctx, 'a', 'b')
    assert type(a.create_publisher(Bool, '/latched', LATCHED_QOS)) is Publisher
    assert type(a.create_publisher(DiagnosticArray, '/diagnostics', 10)) is Publisher
    best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    pub = a.create_publisher(Float64, '/x', best_effort)
    got = []
    b.create_subscription(Float64, '/x', got.append, CONTROL_QOS)  # reliable: DDS refuses
    for i in range(20):
        pub.publish(Float64(data=float(i)))
    _spin(ex, 0.3)
    assert got == [] and bus.delivered == 0


def test_a_subscriber_in_another_process_gets_every_message_over_dds_and_the_local_one_once(
    ctx, bus
):
    from std_msgs.msg import Float64

    from pneutdc_common.ros.qos import CONTROL_QOS

    (a, b), ex = _nodes(ctx, 'a', 'b')
    pub = a.create_publisher(Float64, '/x', CONTROL_QOS)
    got = []
    b.create_subscription(Float64, '/x', got.append, CONTROL_QOS)
    peer = _peer(ctx, 'sub', 6.0)
    try:
        _wait(lambda: pub.get_subscription_count() == 2, ex)
        time.sleep(1.1)  # the publisher looks for outside subscriptions once a second
        for i in range(200):
            pub.publish(Float64(data=float(i)))
            ex.spin_once(timeout_sec=0.0)
        _spin(ex, 0.5)
        assert [m.data for m in got] == [float(i) for i in range(200)]  # no DDS duplicate
        assert bus.sent_to_dds == 200
        out, _ = peer.communicate(timeout=20)
    finally:
        peer.kill()
        peer.wait()
    assert int(out.split()[-1]) == 200


def test_a_foreign_publisher_never_reaches_a_topic_the_process_publishes(ctx, bus):
    from std_msgs.msg import Float64

    from pneutdc_common.ros.qos import CONTROL_QOS

    (a, b), ex = _nodes(ctx, 'a', 'b')
    pub = a.create_publisher(Float64, '/x', CONTROL_QOS)
    got = []
    b.create_subscription(Float64, '/x', got.append, CONTROL_QOS)
    peer = _peer(ctx, 'pub', 4.0)  # publishes -1.0 at ~100 Hz
    try:
        _wait(lambda: b.count_publishers('/x') == 2, ex)  # the graph sees it (one-publisher check)
        for i in range(100):
            pub.publish(Float64(data=float(i)))
            _spin(ex, 0.005)
    finally:
        peer.kill()
        peer.wait()
    assert [m.data for m in got] == [float(i) for i in range(100)]


def test_without_the_bus_nothing_changes(ctx):
    from rclpy.publisher import Publisher
    from std_msgs.msg import Float64

    from pneutdc_common.ros import local
    from pneutdc_common.ros.qos import CONTROL_QOS

    assert local.bus() is None
    (a,), _ = _nodes(ctx, 'a')
    assert type(a.create_publisher(Float64, '/x', CONTROL_QOS)) is Publisher


def test_a_lockstep_like_chain_leaves_the_executor_turns_for_its_timers(ctx, bus):
    # a callback that publishes again at once (the lockstep plant's next sample): the queue
    # never empties, yet the executor's timer still runs between turns of TURN deliveries
    from std_msgs.msg import Float64

    from pneutdc_common.ros.local import TURN
    from pneutdc_common.ros.qos import CONTROL_QOS

    (a,), ex = _nodes(ctx, 'a')
    pub = a.create_publisher(Float64, '/x', CONTROL_QOS)
    count, ticks = [0], []
    a.create_subscription(
        Float64,
        '/x',
        lambda m: (count.__setitem__(0, count[0] + 1), pub.publish(m)),
        CONTROL_QOS,
    )
    a.create_timer(0.01, lambda: ticks.append(count[0]))
    pub.publish(Float64(data=1.0))
    _spin(ex, 0.5)
    assert count[0] > 5 * TURN and len(ticks) >= 10
    assert ticks[-1] > ticks[0]  # the chain went on between the timer's calls


def test_the_recorder_never_falls_behind_by_more_than_the_backlog_and_gets_everything(ctx, bus):
    # the lockstep chain above with a background subscriber (the recorder's place): the loop
    # never leaves the CPU, yet the background is at most BACKLOG (+ a turn) behind, and what
    # is still queued when the process ends is delivered before it closes (finish)
    from rclpy.experimental import EventsExecutor
    from std_msgs.msg import Float64

    from pneutdc_common.ros.local import BACKLOG, TURN
    from pneutdc_common.ros.qos import CONTROL_QOS
    from pneutdc_common.ros.spin import NodeShell

    class Background(NodeShell):
        local_background = True

    a = NodeShell('a', context=ctx)
    rec = Background('rec', context=ctx)
    ex = EventsExecutor(context=ctx)
    ex.add_node(a)
    ex.add_node(rec)
    pub = a.create_publisher(Float64, '/x', CONTROL_QOS)
    sent, got, behind = [0], [], [0]

    def again(m):
        sent[0] += 1
        pub.publish(Float64(data=float(sent[0])))

    a.create_subscription(Float64, '/x', again, CONTROL_QOS)
    rec.create_subscription(
        Float64,
        '/x',
        lambda m: (got.append(m.data), behind.__setitem__(0, max(behind[0], sent[0] - len(got)))),
        CONTROL_QOS,
    )
    pub.publish(Float64(data=0.0))
    _spin(ex, 0.5)
    assert sent[0] > 5 * BACKLOG
    assert BACKLOG / 2 < behind[0] <= BACKLOG + TURN + 1
    bus.finish()
    assert got == [float(i) for i in range(len(got))] and len(got) >= sent[0]


def test_a_publish_from_another_thread_is_delivered_on_the_executor_thread(ctx, bus):
    import threading

    from std_msgs.msg import Float64

    from pneutdc_common.ros.qos import CONTROL_QOS

    (a, b), ex = _nodes(ctx, 'a', 'b')
    pub = a.create_publisher(Float64, '/x', CONTROL_QOS)
    got = []
    b.create_subscription(
        Float64, '/x', lambda m: got.append((m.data, threading.get_ident())), CONTROL_QOS
    )
    worker = threading.Thread(
        target=lambda: [pub.publish(Float64(data=float(i))) for i in range(50)]
    )
    worker.start()
    worker.join()
    assert got == []  # nothing ran on the publishing thread
    _spin(ex, 0.3)
    assert [v for v, _ in got] == [float(i) for i in range(50)]
    assert {t for _, t in got} == {threading.get_ident()}
