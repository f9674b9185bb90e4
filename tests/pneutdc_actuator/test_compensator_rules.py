"""Compensator and supervisor rules the mutation run found unchecked, exactly.

Each test says which broken implementation it catches.
"""

from __future__ import annotations

import pytest

from pneutdc_actuator.compensator import CompensatorConfig, PressureCompensator, ValveModel
from pneutdc_actuator.supervisor import ValveSupervisor
from pneutdc_common.errors import ParameterError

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


@pytest.mark.parametrize(
    ('saturation_time', 'trip_at'), [(0.1, 69), (0.02, 14), (0.004, 3), (0.002, 2)]
)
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


def test_supervisor_settings_are_checked_with_their_names_and_units(clock):
    # Catches a message without the name or unit, or a minimum off by one.
    comp = PressureCompensator(CompensatorConfig())
    with pytest.raises(ParameterError, match=r'^period_ns must be >= 1 ns, got 0$'):
        ValveSupervisor(comp, 0, 5, 0.5)
    with pytest.raises(ParameterError, match=r'^stale_samples must be >= 1 samples, got 0$'):
        ValveSupervisor(comp, MS, 0, 0.5)
    with pytest.raises(ParameterError, match=r'^warm_up must be >= 0 demands, got -1$'):
        ValveSupervisor(comp, MS, 5, 0.5, warm_up=-1)
    with pytest.raises(ParameterError, match=r'^input_timeout must be > 0 s, got 0.0$'):
        ValveSupervisor(comp, MS, 5, 0.0)
    sup = ValveSupervisor(comp, 1, 1, 0.5, warm_up=0, clock=clock)
    assert (sup.period_ns, sup.stale_samples, sup.warm_up) == (1, 1, 0)
    assert sup.state == 'passive' and sup.safe_commands == 0 and sup.demands_seen == 0


def test_the_silence_check_runs_every_10_ms_by_default(clock):
    # Catches a default check period other than 10 ms: a check 40 ms after the previous one
    # is late (more than 3 periods) and gives no verdict.
    sup = _sup(clock)
    sup.pressure(0)
    sup.check()
    clock.t = 0.04
    sup.check()
    clock.t = 0.6  # silent for 0.6 s, but this check comes 560 ms after the last: no verdict
    assert not sup.check() and sup.pressure_watchdog.late_checks == 2
    clock.t = 0.61
    assert sup.check() and sup.fault.startswith('chamber/pressure: no sample for 0.610 s')


def test_a_demand_is_stale_one_period_after_its_arrival_not_at_exactly_one(clock):
    # Catches a staleness that is inclusive of one period, or a period off by 1e-9.
    sup = _sup(clock, warm_up=0)
    clock.t = 0.0
    for k in range(10):
        sup.lockstep_sample(k * MS, 10.0, 1.0, 0.0)  # in one burst at t = 0
    assert sup.pressure(15 * MS) == 'pair'  # 6 samples ahead, the demand came 0 s ago
    clock.t = 0.001
    assert sup.pressure(16 * MS) == 'pair'  # silent for exactly one period: not yet
    clock.t = 0.0011
    assert sup.pressure(17 * MS) == 'bias' and sup.state == 'tripped'


def test_without_any_demand_the_sixth_pressure_sample_after_the_first_is_stale(clock):
    # Catches a staleness counted from stamp 0 instead of the first pressure sample, or
    # one that is inclusive of stale_samples.
    sup = _sup(clock, warm_up=0)
    t0 = 10_000 * MS
    verdicts = []
    for k in range(8):
        clock.t = 10.0 + k * 1e-3
        verdicts.append(sup.pressure(t0 + k * MS))
    assert verdicts == ['pair'] * 6 + ['bias'] * 2
    assert sup.safe_commands == 2


def test_safe_commands_count_every_sample_answered_with_bias(clock):
    # Catches safe_commands set or stepped by the wrong amount while warming or tripped.
    sup = _sup(clock, warm_up=100)
    for k in range(10):  # no demand yet, warming: 6th sample on is held at bias
        clock.t = k * 1e-3
        sup.pressure(k * MS)
    assert sup.safe_commands == 4 and sup.fault is None
    sup.trip('test')
    for k in range(10, 13):
        clock.t = k * 1e-3
        sup.pressure(k * MS)
    assert sup.safe_commands == 7


def test_demands_seen_while_tripped_keep_the_staleness_clock(clock):
    # Catches demands while tripped not recorded (the re-armed valve would find its demand
    # stale at once), or a repeated stamp taken as a newer demand.
    sup = _sup(clock, warm_up=5)
    sup.trip('test')  # tripped before any demand
    clock.t = 0.010
    assert sup.demand(10 * MS, 1.0) == 'hold'
    clock.t = 0.020
    assert sup.demand(10 * MS, 0.0) == 'rearmed'  # the same stamp again: not newer
    assert sup.last_demand == 10 * MS and sup.last_demand_time == 0.010
    clock.t = 0.0205
    assert sup.pressure(16 * MS) == 'bias'  # 6 behind, silent since 0.010: stale (warming)
    sup2 = _sup(clock, warm_up=5)
    sup2.trip('test')
    for k in range(30, 40):
        clock.t = k * 1e-3
        sup2.demand(k * MS, 1.0)  # demands go on while tripped
    sup2.demand(40 * MS, 0.0)
    assert sup2.pressure(41 * MS) == 'pair'  # re-armed with a fresh demand


def test_a_one_sample_saturation_window_trips_at_the_first_clamp(clock):
    # Catches a window of one sample treated as "off".
    sup = _sup(clock, warm_up=0, saturation_time=0.001)
    assert sup.lockstep_sample(0, 1e6, 1.0, 0.0) == BIAS
    assert sup.fault.startswith('valve clamped')


def test_a_new_compensator_rests_at_bias():
    # Catches a compensator that starts marked clamped or with leftover path voltages.
    comp = PressureCompensator(CompensatorConfig(bias_voltage=2.0))
    assert comp.output == 2.0 and not comp.saturated
    assert comp.feedforward_voltage == 0.0 and comp.feedback_voltage == 0.0
    assert comp.saturations == 0 and comp.rejected == 0


def test_reset_starts_the_derivatives_from_the_given_constant_inputs():
    # Catches a bumpless reset that starts a derivative from zero instead of the inputs, or
    # from a non-zero output, or non-zero defaults.
    cfg = CompensatorConfig(derivative_cutoff=50.0)
    comp = PressureCompensator(cfg)
    comp.step(300.0, -40.0)
    comp.reset(120.0, 20.0)
    ff = 0.1045 * 120.0 / 2.718e4  # d' = 0: only the pole term of G^-1
    fb = 15.0 * 43e-6 * (120.0 - 20.0)  # e' = 0: only Kp e
    assert comp.step(120.0, 20.0) == pytest.approx(2.5 + ff + fb, rel=1e-12)
    comp.step(300.0, -40.0)
    comp.reset()
    assert comp.step(0.0, 0.0) == 2.5


@pytest.mark.parametrize(
    ('bad', 'message'),
    [
        ({'sample_rate': 0.0}, 'sample_rate must be > 0 Hz, got 0.0'),
        ({'model_gain': 0.0}, 'model_gain must be > 0 Pa/(V s), got 0.0'),
        ({'model_pole': -1.0}, 'model_pole must be >= 0 rad/s, got -1.0'),
        ({'proportional_gain': -1.0}, 'proportional_gain must be >= 0 V/V, got -1.0'),
        ({'derivative_gain': -1.0}, 'derivative_gain must be >= 0 V s/V, got -1.0'),
        ({'sensor_sensitivity': 0.0}, 'sensor_sensitivity must be > 0 V/Pa, got 0.0'),
        ({'derivative_cutoff': -1.0}, 'derivative_cutoff must be >= 0 Hz, got -1.0'),
        ({'derivative_cutoff': 500.0}, 'derivative_cutoff 500 Hz must be below Nyquist 500 Hz'),
        ({'min_voltage': float('nan')}, 'min_voltage must be finite, got nan V'),
        ({'max_voltage': float('inf')}, 'max_voltage must be finite, got inf V'),
        ({'bias_voltage': float('inf')}, 'bias_voltage must be finite, got inf V'),
        (
            {'min_voltage': 1.0, 'max_voltage': 1.0, 'bias_voltage': 1.0},
            'min_voltage (1.0 V) must be below max_voltage (1.0 V)',
        ),
        ({'bias_voltage': 6.0}, 'bias_voltage must be in [0.0, 5.0] V, got 6.0 V'),
        ({'saturation_time': -1.0}, 'saturation_time must be >= 0 s, got -1.0'),
    ],
)
def test_compensator_config_refusals_name_the_parameter_and_its_unit(bad, message):
    # Catches a refusal whose message loses the parameter's name or unit (or the model's).
    with pytest.raises(ParameterError) as err:
        CompensatorConfig(**bad)
    assert str(err.value) == message


def test_compensator_config_boundaries_and_valve_model_refusals():
    # Catches a Nyquist limit tighter than fs/2, a bias range without its ends, or the model
    # checked with its arguments swapped.
    assert CompensatorConfig(derivative_cutoff=499.0).derivative_cutoff == 499.0
    assert CompensatorConfig(bias_voltage=0.0).bias_voltage == 0.0
    assert CompensatorConfig(bias_voltage=5.0).bias_voltage == 5.0
    assert CompensatorConfig(model_gain=3.0, model_pole=0.0).model_pole == 0.0
    with pytest.raises(ParameterError, match=r'^model_pole must be >= 0 rad/s, got -1.0$'):
        CompensatorConfig(model_gain=3.0, model_pole=-1.0)
    with pytest.raises(ParameterError, match=r'^model_gain must be > 0 Pa/\(V s\), got 0.0$'):
        ValveModel(gain=0.0)
    with pytest.raises(ParameterError, match=r'^model_pole must be >= 0 rad/s, got -1.0$'):
        ValveModel(pole=-1.0)


@pytest.mark.parametrize('bias', [0.0, 5.0])
def test_a_command_exactly_at_a_range_end_is_not_a_saturation(bias):
    # Catches a clamp (and count) of a command exactly at the valve's range end, or path
    # voltages and output that are not recorded.
    comp = PressureCompensator(CompensatorConfig(bias_voltage=bias))
    assert comp.step(0.0, 0.0) == bias
    assert not comp.saturated and comp.saturations == 0 and comp.output == bias
    volts = comp.step(10.0, 4.0)
    assert comp.output == volts
    assert comp.feedforward_voltage == pytest.approx((10.0 * 1000.0 + 0.1045 * 10.0) / 2.718e4)
    assert comp.feedback_voltage == pytest.approx(43e-6 * 6.0 * (15.0 + 0.1 * 1000.0))


def test_reset_clears_the_path_voltages_the_output_and_the_clamp_flag():
    # Catches a reset that leaves the last path voltages, output or clamped flag behind.
    comp = PressureCompensator(CompensatorConfig())
    comp.step(1e6, 0.0)
    assert comp.saturated and comp.feedforward_voltage != 0.0 and comp.feedback_voltage != 0.0
    comp.reset(5.0, 1.0)
    assert comp.output == 2.5 and comp.saturated is False
    assert comp.feedforward_voltage == 0.0 and comp.feedback_voltage == 0.0
