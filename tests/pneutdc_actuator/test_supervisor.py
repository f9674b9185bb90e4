"""ValveSupervisor: when the valve may be driven, stepped in table time (no ROS, no sleeping).

Every rule of the compensator's safety state machine, with exact sample counts: a stale
demand trips at the 6th pressure sample with stale_samples = 5, warm-up holds without a
fault, the fault latches until the TDC is seen off, silence and saturation trip.
"""

from __future__ import annotations

import pytest

from pneutdc_actuator.compensator import CompensatorConfig, PressureCompensator
from pneutdc_actuator.supervisor import WARM_UP, ValveSupervisor, bias_change_problem

MS = 1_000_000
BIAS = 2.5


def make(clock, warm_up: int = 10, **config: float) -> ValveSupervisor:
    """A supervisor in table time (``clock``, set by the test one period per sample)."""
    comp = PressureCompensator(CompensatorConfig(**config))
    return ValveSupervisor(comp, MS, 5, 0.5, warm_up=warm_up, clock=clock)


def run_in_step(sup, clock, start, stop, desired=10.0, blend=1.0, measured=0.0):
    volts = []
    for k in range(start, stop):
        clock.t = k * 1e-3
        volts.append(sup.lockstep_sample(k * MS, desired, blend, measured))
    return volts


def test_passive_while_the_tdc_is_off_and_driving_once_it_is_on(clock):
    sup = make(clock)
    assert run_in_step(sup, clock, 0, 20, blend=0.0) == [BIAS] * 20
    assert sup.state == 'passive' and not sup.latch.trips
    volts = run_in_step(sup, clock, 20, 40, desired=100.0)
    assert sup.state == 'driving'
    assert all(v > BIAS for v in volts)  # 100 Pa wanted: the valve opens


def test_a_demand_that_stops_trips_at_the_sixth_pressure_sample_and_stays_at_bias(clock):
    sup = make(clock)
    run_in_step(sup, clock, 0, 50, desired=100.0)
    last_demand = 49
    verdicts = []
    for k in range(50, 70):  # pressure samples only: the TDC (or the estimator) died
        clock.t = k * 1e-3
        verdicts.append(sup.pressure(k * MS))
    first_bias = 50 + verdicts.index('bias')
    # 5 samples of slack, the 6th is stale (a rule off by one, or 10x too lax, fails here)
    assert first_bias - last_demand == 6
    assert verdicts[first_bias - 50 :] == ['bias'] * (70 - first_bias)
    assert sup.state == 'tripped' and sup.core.output == BIAS
    assert sup.fault.startswith('tdc/pressure_demand stale: the newest is 6 samples')
    assert sup.latch.last.stamp_ns == first_bias * MS


def test_a_sample_answered_at_bias_is_not_commanded_again_when_its_demand_comes(clock):
    # TDC off: the demand stops for a while (a live parameter set held the TDC), the
    # pressure samples are answered with the bias; when their demands come late, each such
    # sample is answered already (its pressure held by the pairing): no second command
    sup = make(clock)
    run_in_step(sup, clock, 0, 50, blend=0.0)
    verdicts = []
    for k in range(50, 70):
        clock.t = k * 1e-3
        verdicts.append(sup.pressure(k * MS))
    assert sup.state == 'passive' and 'bias' in verdicts  # passive: bias, no fault
    first = 50 + verdicts.index('bias')
    assert sup.answered_at_bias == 69 * MS
    # those before `first` waited for their demand (the pairing pairs both fresh): commanded
    waited = [k for k in range(50, first) if sup.answered(k * MS, pressure_held=False)]
    assert waited == [] and first - 50 == 5  # 5 samples of slack
    # those answered at bias come with their pressure held: not commanded again
    late = [k for k in range(first, 70) if sup.answered(k * MS, pressure_held=True)]
    assert late == list(range(first, 70)) and sup.superseded == 70 - first
    assert not sup.answered(70 * MS, pressure_held=True)  # not answered yet: commanded
    sup.restart_pairing()  # a re-arm: the pairing starts again
    assert not sup.answered(69 * MS, pressure_held=True)


def test_the_fault_latches_until_the_tdc_is_seen_off(clock):
    sup = make(clock)
    run_in_step(sup, clock, 0, 50, desired=100.0)
    for k in range(50, 60):
        clock.t = k * 1e-3
        sup.pressure(k * MS)
    assert sup.state == 'tripped'
    # the TDC comes back on by itself (or a forger publishes blend 1): not re-armed
    assert run_in_step(sup, clock, 60, 200, desired=100.0) == [BIAS] * 140
    assert sup.state == 'tripped'
    assert sup.demand(200 * MS, 0.0) == 'rearmed'  # the TDC off: an explicit re-arm
    assert sup.state == 'passive' and sup.fault is None
    volts = run_in_step(sup, clock, 201, 220, desired=100.0)
    assert sup.state == 'driving' and volts[-1] > BIAS


def test_during_warm_up_a_missing_demand_holds_bias_without_a_fault(clock):
    sup = make(clock, warm_up=WARM_UP)
    for k in range(30):  # the graph starting: pressure flows, no demand yet
        clock.t = k * 1e-3
        what = sup.pressure(k * MS)
    assert what == 'bias' and sup.fault is None and sup.safe_commands > 0
    run_in_step(sup, clock, 30, 30 + WARM_UP - 1)
    for k in range(500, 520):  # a gap before the demand is established: still no fault
        clock.t = k * 1e-3
        sup.pressure(k * MS)
    assert sup.fault is None and sup.state == 'warming'
    run_in_step(sup, clock, 520, 521)
    assert sup.demands_seen == WARM_UP and sup.state == 'driving'
    for k in range(521, 530):
        clock.t = k * 1e-3
        sup.pressure(k * MS)
    assert sup.state == 'tripped'  # established: now the same gap latches


def test_a_burst_of_pressure_samples_is_not_a_stale_demand(clock):
    """The plant catching up after a pause: 8 pressure samples, the demand a moment behind."""
    sup = make(clock)
    run_in_step(sup, clock, 0, 50)
    clock.t = 0.0495  # within one period of the last demand's arrival
    assert [sup.pressure(k * MS) for k in range(50, 58)] == ['pair'] * 8
    assert sup.fault is None


def test_chamber_pressure_silence_trips_after_input_timeout(clock):
    sup = make(clock)
    run_in_step(sup, clock, 0, 50)
    t0 = clock.t
    tripped_at = None
    while clock.t < t0 + 1.0:
        clock.t = round(clock.t + 0.01, 9)
        if sup.check():
            tripped_at = clock.t - t0
            break
    assert tripped_at == pytest.approx(0.51)  # 0.5 s timeout, checked every 10 ms
    assert sup.fault.startswith('chamber/pressure: no sample for')


def test_a_valve_pegged_for_half_the_saturation_time_trips_it_to_bias(clock):
    sup = make(clock, saturation_time=0.1)
    volts = run_in_step(sup, clock, 0, 200, desired=1e5)  # asks far more than the valve gives
    k_trip = next(i for i, v in enumerate(volts) if sup.latch.trips and v == BIAS)
    assert sup.fault.startswith('valve clamped at 0-5 V')
    # mean of "clamped" over 0.1 s above 1/2: 69 samples of a pegged valve (1 - 0.99**n > 0.5)
    assert 60 <= k_trip <= 75
    assert volts[k_trip:] == [BIAS] * (200 - k_trip)


def test_no_saturation_trip_when_the_watchdog_is_off(clock):
    sup = make(clock, saturation_time=0.0)
    volts = run_in_step(sup, clock, 0, 500, desired=1e5)
    assert sup.fault is None and volts[-1] == 5.0


def test_a_live_bias_change_of_exactly_the_step_limit_is_allowed_and_more_refused():
    # Catches an exclusive step limit (a change of exactly bias_step_limit refused), and a
    # change allowed while TDC drives the valve. Values exact in binary.
    assert bias_change_problem(2.5, 2.75, False, 0.25) is None
    assert bias_change_problem(2.5, 2.25, False, 0.25) is None
    refused = bias_change_problem(2.5, 2.875, False, 0.25)
    assert refused.startswith('bias_voltage 2.875 V is 0.375 V from 2.5 V, more than')
    assert bias_change_problem(2.5, 2.5, True, 0.25) is None  # no change: nothing to refuse
    assert 'switch TDC off first' in bias_change_problem(2.5, 2.75, True, 0.25)


def test_a_stale_demand_trip_names_the_starvation_in_milliseconds():
    # Catches the starvation printed with a wrong scale (at 6 ms a part in 1000 does not show
    # in the rounded figure; at 750 ms it does).
    from pneutdc_actuator.compensator import CompensatorConfig, PressureCompensator

    t = [0.0]
    sup = ValveSupervisor(
        PressureCompensator(CompensatorConfig()),
        1_000_000,
        5,
        5.0,
        warm_up=2,
        clock=lambda: t[0],
        stale_time=0.75,
    )
    for k in range(4):  # TDC on, demand and pressure in step
        t[0] = k * 1e-3
        sup.lockstep_sample(k * 1_000_000, 0.0, 1.0, 0.0)
    k = 4
    while sup.state != 'tripped' and k < 2000:  # the demand stops, the pressure goes on
        t[0] = k * 1e-3
        sup.pressure(k * 1_000_000)
        k += 1
    assert sup.fault == (
        'tdc/pressure_demand stale: the newest is 750 samples older than chamber/pressure '
        '(limit 5), none for 750 ms of pressure samples (stale_time 750 ms)'
    )


@pytest.mark.parametrize(('stale_periods', 'trips_at_pause'), [(6.5, False), (6.0, True)])
def test_a_pause_of_the_pressure_counts_five_periods_of_starvation_not_its_length(
    stale_periods, trips_at_pause
):
    # 1 period of starvation, then a pause of 10: 1 + 5 = 6 periods counted. Catches the
    # pause bound at 6 periods or at 5 / period, and a period off by a part in 1e9 (a period
    # of 1/512 s keeps every time exact in binary, so 6 periods is exactly 6 periods).
    from pneutdc_actuator.compensator import CompensatorConfig, PressureCompensator

    period_ns = 1_953_125
    p = period_ns / 1e9
    t = [0.0]
    sup = ValveSupervisor(
        PressureCompensator(CompensatorConfig()),
        period_ns,
        5,
        5.0,
        warm_up=2,
        clock=lambda: t[0],
        stale_time=stale_periods * p,
    )
    for k in range(4):
        t[0] = k * p
        sup.lockstep_sample(k * period_ns, 0.0, 1.0, 0.0)
    t[0] = 4 * p
    sup.pressure(4 * period_ns)  # the demand has stopped: 1 period of starvation
    t[0] = 14 * p  # the pressure pauses 10 periods (the process held off)
    sup.pressure(14 * period_ns)
    assert (sup.state == 'tripped') == trips_at_pause
    t[0] = 15 * p
    sup.pressure(15 * period_ns)
    assert sup.state == 'tripped'
