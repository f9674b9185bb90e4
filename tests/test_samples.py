"""The node-boundary sample checks: StampPairer, and the state estimator's staleness.

Issue "Reliability", faults 1, 2 and 7: bad samples are rejected and counted, lost samples
are held over and never processed twice, and a stale channel withholds the estimate only as
long as it is stale. The last test is the regression for a latch measured in
``benchmarks/bench_faults.py``: after a burst (a host pause) that made the chamber pressure
look stale, every later pressure message came "too late" for the samples already delivered
without it, was rejected, and the estimate stayed withheld for the rest of the run.
"""

from __future__ import annotations

import math
import time

import pytest

from pneutdc_common.errors import ParameterError
from pneutdc_common.samples import StampPairer

MS = 1_000_000
CHANNELS = ('accel', 'pressure')


@pytest.fixture
def ctx():
    """An rclpy context in a domain of its own, for a node driven in process."""
    import rclpy

    from pneutdc_bringup.launcher import pick_domain_id, release_domain_id

    domain = pick_domain_id()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)
        release_domain_id(domain)


def _pair(p: StampPairer, k: int, a: float = 0.0, pr: float = 0.0) -> list:
    p.push('accel', k * MS, (a,))
    return p.push('pressure', k * MS, (pr,))


def test_pairs_by_stamp_in_any_arrival_order():
    p = StampPairer(CHANNELS, MS)
    assert p.push('pressure', 0, (5.0,)) == []
    (s,) = p.push('accel', 0, (0.1,))
    assert s.stamp == 0 and s.values == {'accel': (0.1,), 'pressure': (5.0,)} and not s.held


@pytest.mark.parametrize(
    'value, table',
    [
        (math.nan, 'non_finite'),
        (math.inf, 'non_finite'),
        (-math.inf, 'non_finite'),
        (11.0, 'out_of_range'),
    ],
)
def test_bad_values_are_rejected_counted_and_never_delivered(value, table):
    p = StampPairer(CHANNELS, MS, limits={'accel': 10.0})
    _pair(p, 0)
    assert p.push('accel', MS, (value,)) == []
    assert getattr(p.counters, table) == {'accel': 1}
    delivered = p.push('pressure', MS, (1.0,)) + _pair(p, 2, a=0.5)
    # sample 1 goes out with the accel held over from sample 0, never with the bad value
    assert [s.stamp for s in delivered] == [MS, 2 * MS]
    assert delivered[0].values['accel'] == (0.0,) and delivered[0].held == ('accel',)


def test_backwards_and_duplicate_stamps_are_rejected_and_never_processed_twice():
    p = StampPairer(CHANNELS, MS)
    for k in range(3):
        _pair(p, k)
    assert p.push('accel', 1 * MS, (9.0,)) == []  # backwards
    assert p.push('accel', 2 * MS, (9.0,)) == []  # duplicate of a delivered sample
    assert p.counters.stale_stamp == {'accel': 2}
    assert [s.stamp for s in _pair(p, 3)] == [3 * MS]


def test_lost_samples_are_held_over_up_to_max_fill():
    p = StampPairer(CHANNELS, MS, max_fill=5)
    _pair(p, 0, a=1.0, pr=2.0)
    out = _pair(p, 4, a=3.0, pr=4.0)  # 1, 2, 3 lost
    assert [s.stamp // MS for s in out] == [1, 2, 3, 4]
    assert all(s.values == {'accel': (1.0,), 'pressure': (2.0,)} for s in out[:3])
    assert p.counters.filled == 3


def test_a_jump_is_rejected_until_the_stream_has_clearly_restarted():
    p = StampPairer(CHANNELS, MS, max_ahead=100, resync=3)
    _pair(p, 0)
    assert p.push('accel', 10_000 * MS, (0.0,)) == []
    assert p.counters.far_ahead == {'accel': 1}
    assert p.behind(5) == (), 'a rejected jump must not make the other channel look stale'


def test_bad_configuration_is_refused():
    with pytest.raises(ParameterError, match='period'):
        StampPairer(CHANNELS, 0)
    with pytest.raises(ParameterError, match='unknown channel'):
        StampPairer(CHANNELS, MS).push('velocity', 0, (0.0,))


def test_a_channel_flushed_by_a_burst_recovers_from_its_late_messages():
    """The burst: accel 8 samples ahead, pressure silent; the caller flushes; then the
    pressure backlog comes (too late to pair) and the stream runs in step again."""
    p = StampPairer(CHANNELS, MS, max_pending=1000)
    for k in range(3):
        _pair(p, k)
    for k in range(3, 11):
        p.push('accel', k * MS, (0.0,))
    assert p.behind(5) == ('pressure',)
    flushed = p.flush()
    assert [s.stamp // MS for s in flushed] == list(range(3, 11))
    assert all(s.held == ('pressure',) for s in flushed)
    for k in range(3, 11):  # the backlog: rejected (already delivered), but alive
        assert p.push('pressure', k * MS, (0.0,)) == []
    assert p.counters.stale_stamp == {'pressure': 8}
    assert p.behind(5) == ()
    for k in range(11, 20):
        (s,) = _pair(p, k)
        assert not s.held, f'sample {k} still held after the channel came back'


def test_estimator_withholds_the_estimate_only_while_a_channel_is_stale(ctx):
    """The real node, in process: a burst makes chamber/pressure stale (estimate withheld,
    ERROR); the late messages and the next in-step samples bring it back."""
    from pneutdc_common.cdr import ImuCodec, PressureCodec
    from pneutdc_controller.state_estimator_node import StateEstimatorNode

    node = StateEstimatorNode(context=ctx)
    published: list[bytes] = []
    node.pub.publish = published.append  # count what the node would send
    imu, pressure = ImuCodec('payload', 0.0), PressureCodec('chamber', 0.0)
    p0 = node.p0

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


def test_compensator_counts_forged_inputs_and_is_not_tripped_by_them(ctx):
    """Fault 2 at the compensator, in process: a chamber-pressure message stamped 10 s ahead
    is rejected and counted, not taken as "the demand is 10 000 samples old" (which tripped
    the valve to bias in a fault-injection run); an out-of-range demand is counted also while
    the compensator is in its safe state."""

    from pneutdc_actuator.compensator_node import DEMAND_NAMES, WARM_UP, CompensatorNode
    from pneutdc_common.cdr import NamedVectorCodec, PressureCodec

    node = CompensatorNode(context=ctx)
    sent: list[bytes] = []
    node.pub.publish = sent.append
    pressure, demand = PressureCodec('chamber', 0.0), NamedVectorCodec('chamber', DEMAND_NAMES)
    for k in range(WARM_UP + 50):
        node._on_pressure(pressure.encode(k * MS, node.p0 + 1.0))
        node._on_demand(demand.encode(k * MS, (1.0, 1.0)))
    assert node.core.fault is None and node._demands_seen >= WARM_UP
    time.sleep(0.003)  # the last demand is older than a period: a stale check would trip
    node._on_pressure(pressure.encode((WARM_UP + 10_000) * MS, node.p0 + 1.0))
    assert node.core.fault is None, node.core.fault
    assert node.pairer.counters.far_ahead == {'pressure': 1}
    node._trip('test: safe state')
    node._on_demand(demand.encode((WARM_UP + 60) * MS, (1e12, 1.0)))
    assert node.pairer.counters.out_of_range == {'demand': 1}
    node.destroy_node()
