"""The TDC law (Eq. 9) and its safety rules, exactly, one sample at a time.

Each test says which broken implementation it catches. The law is checked against Eq. (9)
written out by hand with a reference model that is *not* critically damped and a non-zero
command, so the 2 zeta wm x' and Bm r terms are both exercised.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneutdc_common.errors import ParameterError
from pneutdc_controller.tdc import TdcConfig, TimeDelayController


def eq9(u_then, a_then, x, v, r, b, fm, zeta, bm=None):
    wm = 2 * math.pi * fm
    bm = wm**2 if bm is None else bm
    return u_then + b * (-a_then - wm**2 * x - 2 * zeta * wm * v + bm * r)


@pytest.mark.parametrize(
    ('zeta', 'fm', 'command_gain'), [(0.3, 0.5, math.nan), (1.7, 0.8, 12.5), (0.0, 2.0, -3.0)]
)
def test_eq9_with_any_reference_damping_frequency_and_command_gain(zeta, fm, command_gain):
    # Catches 2 zeta wm -> 2 wm (the damping ratio dropped), wm^2 -> wm, a missing or
    # mis-signed Bm r term, and Bm not defaulting to wm^2.
    cfg = TdcConfig(
        gain=20000.0,
        reference_frequency=fm,
        reference_damping=zeta,
        command_gain=command_gain,
        ramp_time=0.0,
        divergence_time=0.0,
        delay_samples=2,
    )
    tdc = TimeDelayController(cfg)
    tdc.enable()
    bm = None if math.isnan(command_gain) else command_gain
    rng = np.random.default_rng(11)
    past = [(0.0, 0.0), (0.0, 0.0)]
    for _ in range(12):
        x, v, a, p, r = rng.standard_normal(5) * [1e-6, 1e-5, 1e-3, 1.0, 1e-6]
        a_then, p_then = past[-2]
        u = tdc.step(x, v, a, p, reference=r)
        assert u == pytest.approx(eq9(p_then, a_then, x, v, r, 20000.0, fm, zeta, bm), abs=1e-12)
        assert tdc.output == u
        past.append((a, p))


def test_a_set_point_is_held_with_the_default_command_gain():
    # Catches Bm r with the wrong gain: at x = r and rest, Eq. (9) asks for no change at all.
    tdc = TimeDelayController(TdcConfig(ramp_time=0.0, divergence_time=0.0))
    tdc.enable()
    tdc.step(2e-3, 0.0, 0.0, 40.0, reference=2e-3)
    assert tdc.step(2e-3, 0.0, 0.0, 40.0, reference=2e-3) == pytest.approx(40.0, abs=1e-12)


def test_commanded_input_is_kept_within_the_windup_margin_of_the_measured_pressure():
    # Catches a back-calculation that stores the raw demand (integrator windup), the margin
    # added with the wrong sign, or a measured-mode controller that stores its own output.
    cfg = TdcConfig(delayed_input='commanded', ramp_time=0.0, divergence_time=0.0)
    tdc = TimeDelayController(cfg)
    tdc.enable()
    big = tdc.step(-1e-2, 0.0, 0.0, 0.0)  # 3454 Pa wanted, the valve delivered nothing
    assert big == pytest.approx(35000.0 * (2 * math.pi * 0.5) ** 2 * 1e-2)
    assert tdc.step(0.0, 0.0, 0.0, 0.0) == 500.0  # the stored input: pressure + margin
    tdc.step(1e-2, 0.0, 0.0, 100.0)  # far below the measured 100 Pa
    assert tdc.step(0.0, 0.0, 0.0, 0.0) == -400.0  # 100 - 500
    small = tdc.step(1e-5, 0.0, 0.0, 0.0)  # within the margin: its own output is stored
    assert tdc.step(0.0, 0.0, 0.0, 0.0) == pytest.approx(small)
    measured = TimeDelayController(TdcConfig(ramp_time=0.0, divergence_time=0.0))
    measured.enable()
    measured.step(-1e-2, 0.0, 0.0, 7.0)
    assert measured.step(0.0, 0.0, 0.0, 0.0) == 7.0  # the measured pressure of the last sample


def test_an_output_at_the_limit_is_clamped_both_ways_and_counted():
    # Catches a one-sided clamp, a limit applied before the ramp, or limited not counted.
    tdc = TimeDelayController(TdcConfig(output_limit=50.0, ramp_time=0.0, divergence_time=0.0))
    tdc.enable()
    assert tdc.step(-1.0, 0.0, 0.0, 0.0) == 50.0
    assert tdc.step(1.0, 0.0, 0.0, 0.0) == -50.0
    tdc.step(0.0, 0.0, 0.0, 49.0)
    assert tdc.step(0.0, 0.0, 0.0, 0.0) == 49.0  # inside the limit: untouched
    assert tdc.limited == 2


@pytest.mark.parametrize('source', ['accel', 'gap'])
def test_divergence_trips_at_the_sample_the_mean_square_rule_gives(source):
    # Catches a detector 100x too lax (or never run), a wrong averaging weight, the wrong
    # ratio, or a trip that is not immediate. A ratio of 2 held from the first sample: the
    # mean square 4 (1 - (1 - 1/50)^k) first exceeds 1 at k = 15 (0.98^15 = 0.739 < 0.75).
    t = [0.0]
    tdc = TimeDelayController(TdcConfig(gain=1000.0, ramp_time=0.0), clock=lambda: t[0])
    tdc.enable()
    if source == 'accel':  # |accel| = 2 x divergence_accel, the demand follows the pressure
        args = (0.0, 0.0, 0.2, 0.0)
    else:  # the demand 1000 Pa (2 x windup_margin) from a measured pressure that stays 0
        args = (-1000.0 / (1000.0 * (2 * math.pi * 0.5) ** 2), 0.0, 0.0, 0.0)
    k = 0
    while tdc.fault is None and k < 100:
        k += 1
        t[0] = k * 1e-3
        out = tdc.step(*args)
    assert k == 15
    assert out != 0.0 and tdc.blend == 0.0 and not tdc.enabled  # off at once, no ramp
    assert tdc.fault.startswith('divergence: over the last 0.05 s')
    assert tdc.latch.last.time == pytest.approx(0.015)
    assert tdc.step(*args) == 0.0  # the next demand is zero, and it stays off


def test_just_below_the_divergence_limit_never_trips():
    # Catches a detector that is too strict: ratio 0.99 for ever stays below 1 in mean square.
    tdc = TimeDelayController(TdcConfig(gain=1.0, ramp_time=0.0))
    tdc.enable()
    for _ in range(2000):
        tdc.step(0.0, 0.0, 0.099, 0.0)
    assert tdc.fault is None and tdc.enabled


def test_divergence_is_only_judged_while_the_output_acts_and_can_be_disabled():
    # Catches a detector that trips a switched-off controller, or one that ignores
    # divergence_time = 0.
    off = TimeDelayController(TdcConfig(ramp_time=0.0))
    for _ in range(200):
        off.step(0.0, 0.0, 10.0, 0.0)
    assert off.fault is None
    disabled = TimeDelayController(TdcConfig(ramp_time=0.0, divergence_time=0.0))
    disabled.enable()
    for _ in range(200):
        disabled.step(0.0, 0.0, 10.0, 0.0)
    assert disabled.fault is None


def test_re_enabling_after_a_trip_starts_the_delay_line_afresh():
    # Catches stale pre-trip samples used after a re-arm (a jump in the first demand).
    tdc = TimeDelayController(TdcConfig(gain=1000.0, ramp_time=0.0, divergence_time=0.01))
    tdc.enable()
    while tdc.fault is None:
        tdc.step(0.0, 0.0, 5.0, 300.0)
    tdc.enable()
    assert tdc.fault is None and tdc.enabled
    # the first step after the re-arm pairs with itself: u = p + b (-a - ...)
    assert tdc.step(0.0, 0.0, 0.001, 20.0) == pytest.approx(20.0 - 1000.0 * 0.001)
    assert tdc.step(0.0, 0.0, 0.0, 0.0) == pytest.approx(20.0 - 1000.0 * 0.001)


def test_ramp_and_switch_states():
    # Catches a ramp that jumps, overshoots 1, goes below 0, or a wrong active/enabled flag.
    tdc = TimeDelayController(TdcConfig(ramp_time=0.004, divergence_time=0.0))
    assert not tdc.enabled and not tdc.active and tdc.blend == 0.0
    tdc.enable()
    assert tdc.enabled and tdc.active and tdc.blend == 0.0
    blends = []
    for _ in range(6):
        tdc.step(0.0, 0.0, 0.0, 0.0)
        blends.append(tdc.blend)
    assert blends == pytest.approx([0.25, 0.5, 0.75, 1.0, 1.0, 1.0])
    tdc.disable()
    assert not tdc.enabled and tdc.active
    for expected in (0.75, 0.5, 0.25, 0.0, 0.0):
        tdc.step(0.0, 0.0, 0.0, 0.0)
        assert tdc.blend == pytest.approx(expected)
    assert not tdc.active
    tdc.enable(immediately=True)
    assert tdc.blend == 1.0
    tdc.disable(immediately=True)
    assert tdc.blend == 0.0 and not tdc.active
    tdc.enable(immediately=True)
    tdc.trip('a node found its input stale')  # a trip ramps off unless asked otherwise
    tdc.step(0.0, 0.0, 0.0, 0.0)
    assert tdc.blend == pytest.approx(0.75) and tdc.fault == 'a node found its input stale'
    instant = TimeDelayController(TdcConfig(ramp_time=0.0005))  # under a sample: at once
    instant.enable()
    instant.step(0.0, 0.0, 0.0, 0.0)
    assert instant.blend == 1.0


def test_delay_line_state_round_trip_and_reconfigure():
    # Catches a state in the wrong order, set_state that ignores the slot, a reconfigure that
    # loses the running state or refills the delay line with the wrong sample.
    cfg = TdcConfig(gain=1000.0, ramp_time=0.0, divergence_time=0.0, delay_samples=3)
    tdc = TimeDelayController(cfg)
    tdc.enable()
    for i in range(5):
        tdc.step(0.0, 0.0, float(i), 10.0 * i)
    assert tdc.get_state() == [2.0, 3.0, 4.0, 20.0, 30.0, 40.0]  # oldest first
    other = TimeDelayController(cfg)
    other.enable()
    other.set_state(tdc.get_state())
    assert other.get_state() == tdc.get_state()
    assert other.step(0.0, 0.0, 0.0, 0.0) == tdc.step(0.0, 0.0, 0.0, 0.0) == 20.0 - 2000.0
    with pytest.raises(ValueError, match=r'^6 state values expected, got 2$'):
        other.set_state([1.0, 2.0])
    # a longer delay: every slot starts from the newest sample
    tdc.step(0.0, 0.0, 0.5, 7.0)
    tdc.reconfigure(TdcConfig(gain=1000.0, ramp_time=0.0, divergence_time=0.0, delay_samples=5))
    assert tdc.get_state() == [0.5] * 5 + [7.0] * 5
    tdc.step(0.0, 0.0, 1.0, 50.0)
    assert tdc.get_state()[4] == 1.0 and tdc.get_state()[9] == 50.0
    tdc.reset()
    assert tdc.get_state() == [0.0] * 10
    # same delay, new gain: the delay line is kept
    before = tdc.get_state()
    tdc.reconfigure(TdcConfig(gain=2000.0, ramp_time=0.0, divergence_time=0.0, delay_samples=5))
    assert tdc.get_state() == before and tdc.step(0.0, 0.0, 0.0, 0.0) == 0.0
    tdc.enable(immediately=True)
    tdc.step(0.0, 0.0, 0.0, 3.0)
    tdc.reset()
    assert tdc.get_state() == [0.0] * 10 and not tdc.active and tdc.output == 0.0


def test_config_limits_and_derived_values():
    # Catches a bound of m/Ap instead of 2 m/Ap, a missing Nyquist check, or an unchecked
    # output limit, ramp, divergence or windup setting.
    cfg = TdcConfig()
    assert cfg.mass_per_area == pytest.approx(87.0 / 2.518e-3)
    assert cfg.reference_omega == pytest.approx(math.pi)
    assert TdcConfig(gain=69000.0).warnings  # inside (0, 2 m/Ap), above m/Ap
    assert not TdcConfig(gain=34000.0, payload_mass=87.0).warnings
    for bad in (
        {'gain': 69200.0},
        {'gain': -1.0},
        {'gain': math.nan},
        {'reference_frequency': 500.0},
        {'output_limit': 0.0},
        {'ramp_time': -0.1},
        {'divergence_accel': 0.0},
        {'divergence_time': -1.0},
        {'windup_margin': 0.0},
        {'command_gain': math.inf},
        {'sample_rate': 0.0},
        {'payload_mass': 0.0},
        {'piston_area': 0.0},
        {'delay_samples': 1.5},
    ):
        with pytest.raises(ParameterError):
            TdcConfig(**bad)
    TdcConfig(reference_frequency=499.0, reference_damping=0.0, ramp_time=0.0)


def _trip_sample(tdc, args, limit=400):
    k = 0
    while tdc.fault is None and k < limit:
        k += 1
        tdc.step(*args)
    return k


def _first_over_one(ratios, weight):
    """The documented rule: ms <- (1 - w) ms + w r^2, trip at the first ms > 1."""
    ms = 0.0
    for k, r in enumerate(ratios, start=1):
        ms = (1 - weight) * ms + weight * r * r
        if ms > 1.0:
            return k
    return None


def test_divergence_uses_the_demand_before_the_ramp_and_the_clamped_demand_at_the_limit():
    # Catches the gap taken from the ramped output (blind while ramping), from the unclamped
    # demand at the limit, or with the pressure added instead of subtracted.
    wm2 = (2 * math.pi * 0.5) ** 2
    x = -1000.0 / (1000.0 * wm2)  # b wm^2 |x| = 1000 Pa
    ramping = TimeDelayController(TdcConfig(gain=1000.0, ramp_time=1.0))
    ramping.enable()
    assert _trip_sample(ramping, (x, 0.0, 0.0, 0.0)) == 15  # 2 margins away, ramp or not
    clamped = TimeDelayController(TdcConfig(gain=1000.0, ramp_time=0.0, output_limit=600.0))
    clamped.enable()
    # the demand held at 600 Pa: ratio max(600/500, 600/600) = 1.2 from the first sample
    assert _trip_sample(clamped, (x, 0.0, 0.0, 0.0)) == _first_over_one([1.2] * 400, 0.02)
    offset = TimeDelayController(TdcConfig(gain=1000.0, ramp_time=0.0))
    offset.enable()
    # measured pressure 300 Pa: u = 0 + 1000 at the first sample, then 300 + 1000
    ratios = [abs(1000.0 - 300.0) / 500.0] + [abs(1300.0 - 300.0) / 500.0] * 399
    assert _trip_sample(offset, (x, 0.0, 0.0, 300.0)) == _first_over_one(ratios, 0.02)


def test_one_sample_divergence_averaging_and_a_mean_square_of_exactly_one():
    # Catches an averaging window of at least 2 samples, or a trip at a mean square of 1.
    tdc = TimeDelayController(TdcConfig(gain=1.0, ramp_time=0.0, divergence_time=0.001))
    tdc.enable()
    for _ in range(5):
        tdc.step(0.0, 0.0, 0.1, 0.0)  # |accel| exactly divergence_accel: ratio 1
    assert tdc.fault is None
    tdc.step(0.0, 0.0, 0.101, 0.0)  # 1 % above: with one sample of averaging, it trips
    assert tdc.fault is not None


def test_outputs_at_the_limit_are_not_counted_as_limited():
    # Catches a clamp that counts an output exactly at the limit, or a count that is set.
    wm2 = (2 * math.pi * 0.5) ** 2
    tdc = TimeDelayController(
        TdcConfig(gain=1000.0, output_limit=100.0, ramp_time=0.0, divergence_time=0.0)
    )
    tdc.enable()
    tdc.step(0.0, 0.0, 0.0, 100.0)
    assert tdc.step(0.0, 0.0, 0.0, -100.0) == 100.0  # exactly the limit
    assert tdc.step(0.0, 0.0, 0.0, 0.0) == -100.0
    assert tdc.limited == 0 and wm2 > 0
    for _ in range(3):
        tdc.step(-1.0, 0.0, 0.0, 0.0)
    assert tdc.limited == 3
    assert TimeDelayController().output == 0.0


def test_a_ramp_of_one_and_a_half_samples_and_a_stored_command_at_the_pressure():
    # Catches a ramp shorter than 2 samples treated as instant, and the back-calculation
    # direction chosen wrongly when the ramped output equals the measured pressure.
    tdc = TimeDelayController(TdcConfig(ramp_time=0.0015, divergence_time=0.0))
    tdc.enable()
    tdc.step(0.0, 0.0, 0.0, 0.0)
    assert tdc.blend == pytest.approx(1 / 1.5)
    wm2 = (2 * math.pi * 0.5) ** 2
    cmd = TimeDelayController(
        TdcConfig(gain=1000.0, delayed_input='commanded', ramp_time=0.002, divergence_time=0.0)
    )
    cmd.enable()
    # u = 1200 Pa with the output ramped to half: 600 Pa, the measured pressure exactly;
    # the gap 1200 - 600 is beyond the 500 Pa margin: the stored command is 600 - 500
    assert cmd.step(-1200.0 / (1000.0 * wm2), 0.0, 0.0, 600.0) == pytest.approx(600.0)
    assert cmd.step(0.0, 0.0, 0.0, 0.0) == pytest.approx(100.0)


@pytest.mark.parametrize(
    ('bad', 'message'),
    [
        ({'sample_rate': 0.0}, 'sample_rate must be > 0 Hz, got 0.0'),
        ({'payload_mass': -1.0}, 'payload_mass must be > 0 kg, got -1.0'),
        ({'piston_area': 0.0}, 'piston_area must be > 0 m^2, got 0.0'),
        ({'gain': math.inf}, 'gain must be finite, got inf Pa s^2/m'),
        ({'reference_frequency': 0.0}, 'reference_frequency must be > 0 Hz, got 0.0'),
        ({'reference_frequency': 500.0}, 'reference_frequency 500 Hz must be below Nyquist'),
        ({'delay_samples': 1.5}, 'delay_samples must be a whole number samples, got 1.5'),
        ({'command_gain': math.inf}, 'command_gain must be finite, got inf 1/s^2'),
        ({'output_limit': 0.0}, 'output_limit must be > 0 Pa, got 0.0'),
        ({'ramp_time': -1.0}, 'ramp_time must be >= 0 s, got -1.0'),
        ({'divergence_accel': 0.0}, 'divergence_accel must be > 0 m/s^2, got 0.0'),
        ({'divergence_time': -1.0}, 'divergence_time must be >= 0 s, got -1.0'),
        ({'windup_margin': 0.0}, 'windup_margin must be > 0 Pa, got 0.0'),
    ],
)
def test_config_refusals_name_the_parameter_and_its_unit(bad, message):
    # Catches a refusal whose message loses the parameter's name or unit.
    with pytest.raises(ParameterError) as err:
        TdcConfig(**bad)
    assert str(err.value) == message


def test_gain_bounds_are_exact():
    # Catches 2 m/Ap accepted, or a warning at b = m/Ap exactly.
    bound = 87.0 / 2.518e-3
    with pytest.raises(ParameterError, match=r'must be in \(0, 2 m/Ap\)'):
        TdcConfig(gain=2 * bound)
    assert not TdcConfig(gain=bound).warnings
    assert TdcConfig(gain=bound * (1 + 1e-12)).warnings


def test_a_demand_pinned_at_the_limit_counts_towards_divergence():
    # Catches the |demand|/limit term left out of the divergence ratio: pinned at the limit
    # alone the mean square tends to 1 from below and never trips; pinned while the payload
    # shakes at 1.05 x divergence_accel every other sample, it does (without the term the
    # mean square would settle near 0.55).
    def run(shake):
        tdc = TimeDelayController(TdcConfig(gain=1000.0, ramp_time=0.0, output_limit=100.0))
        tdc.enable()
        for k in range(600):
            accel = 0.105 if shake and k % 2 else 0.0
            tdc.step(-1.0, 0.0, accel, 100.0)  # far beyond the limit; the valve delivers it
        return tdc.fault

    assert run(shake=False) is None
    assert run(shake=True) is not None


@pytest.mark.parametrize('sign', [1.0, -1.0])
def test_a_demand_exactly_at_the_limit_is_judged_by_its_clamped_ramped_output(sign):
    # Catches a demand exactly at the limit taken as inside it: while ramping in, the gap is
    # then taken from the unramped demand. Here u = +/-600 Pa = the limit every other sample
    # (the measured pressure alternates +/-600 and 0 Pa, u(t-L) = the last one); the other
    # samples have a gap of 600 Pa = 1.2 margins either way. Judged by the ramped output the
    # mean square settles near 0.72; by the demand it would reach 1.44 and trip.
    tdc = TimeDelayController(TdcConfig(gain=1000.0, ramp_time=1.0, output_limit=600.0))
    tdc.enable()
    for k in range(300):
        tdc.step(0.0, 0.0, 0.0, sign * 600.0 if k % 2 == 0 else 0.0)
    assert tdc.fault is None
