"""Compensator and supervisor rules the mutation run found unchecked, exactly.

Each test says which broken implementation it catches.
"""

from __future__ import annotations

import pytest

from pneutdc_actuator.compensator import CompensatorConfig, PressureCompensator
from pneutdc_actuator.supervisor import ValveSupervisor

MS = 1_000_000
BIAS = 2.5


def test_hold_clears_the_saturated_flag():
    # Catches hold() leaving the valve marked as clamped (the watchdog would count it).
    comp = PressureCompensator(CompensatorConfig())
    comp.step(1e6, 0.0)
    assert comp.saturated
    assert comp.hold() == BIAS and not comp.saturated and comp.output == BIAS


def test_reconfigure_rebuilds_the_derivatives_only_when_their_corner_changes():
    # Catches a reconfigure that never (or always) rebuilds the derivative filters, or one
    # that builds them with the wrong corner or sample rate.
    comp = PressureCompensator(CompensatorConfig())
    comp.step(10.0, 0.0)
    kept = comp.get_state()
    comp.reconfigure(CompensatorConfig(proportional_gain=5.0))
    assert comp.get_state() == kept and comp.config.proportional_gain == 5.0
    comp.reconfigure(CompensatorConfig(derivative_cutoff=50.0))
    assert comp.get_state() == [0.0] * 4
    ref = PressureCompensator(CompensatorConfig(derivative_cutoff=50.0))
    assert [comp.step(v, 0.0) for v in (1.0, 4.0, -2.0)] == [
        ref.step(v, 0.0) for v in (1.0, 4.0, -2.0)
    ]


def _sup(clock, warm_up=3, **config):
    comp = PressureCompensator(CompensatorConfig(**config))
    return ValveSupervisor(comp, MS, 5, 0.5, warm_up=warm_up, clock=clock)


def test_after_a_re_arm_the_warm_up_counts_from_zero_again(clock):
    # Catches a re-arm that keeps part of the demand count (driving one demand too early).
    sup = _sup(clock)
    for k in range(10):
        clock.t = k * 1e-3
        sup.lockstep_sample(k * MS, 10.0, 1.0, 0.0)
    sup.trip('test')
    clock.t = 0.010
    assert sup.lockstep_sample(10 * MS, 10.0, 0.0, 0.0) == BIAS  # the TDC seen off: re-arm
    assert sup.state == 'passive' and sup.fault is None and sup.demands_seen == 0
    states = []
    for k in range(11, 16):
        clock.t = k * 1e-3
        sup.lockstep_sample(k * MS, 10.0, 1.0, 0.0)
        states.append(sup.state)
    assert states == ['warming', 'warming', 'driving', 'driving', 'driving']


def test_reconfigure_applies_a_new_saturation_time(clock):
    # Catches a supervisor that keeps the old watchdog weight after a live change.
    sup = _sup(clock, saturation_time=0.1)
    sup.reconfigure(CompensatorConfig(saturation_time=0.0))
    for k in range(300):
        clock.t = k * 1e-3
        volts = sup.lockstep_sample(k * MS, 1e6, 1.0, 0.0)
    assert sup.fault is None and volts == 5.0 and sup.core.config.saturation_time == 0.0
    sup.reconfigure(CompensatorConfig(saturation_time=0.01))  # 10 samples: half in 7
    for k in range(300, 320):
        clock.t = k * 1e-3
        sup.lockstep_sample(k * MS, 1e6, 1.0, 0.0)
    assert sup.fault.startswith('valve clamped at 0-5 V in more than half of the last 0.01 s')


@pytest.mark.parametrize(('saturation_time', 'trip_at'), [(0.1, 69), (0.02, 14), (0.004, 3)])
def test_the_saturation_watchdog_trips_at_the_sample_its_mean_gives(
    clock, saturation_time, trip_at
):
    # Catches a watchdog that can never trip (threshold 0.5 -> 1.5), one 2x too eager, or a
    # wrong averaging weight: the mean of "clamped" over n = saturation_time * fs samples,
    # 1 - (1 - 1/n)^k, first exceeds 1/2 at k = ceil(ln 2 / -ln(1 - 1/n)).
    sup = _sup(clock, warm_up=0, saturation_time=saturation_time)
    volts = []
    for k in range(200):
        clock.t = k * 1e-3
        volts.append(sup.lockstep_sample(k * MS, 1e6, 1.0, 0.0))
        if sup.fault:
            break
    assert len(volts) == trip_at and volts[-1] == BIAS and set(volts[:-1]) == {5.0}
    assert sup.latch.last.time == pytest.approx((trip_at - 1) * 1e-3)
