"""The excitation core: signals (rms, band, steps, sweep) and the safety state machine.

Stamps are sample times [ns]; nothing here sleeps or needs rclpy.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneutdc_actuator.excitation import (
    PAPER_VOLTAGE_RMS,
    ExcitationConfig,
    ExcitationRun,
    excitation_signal,
    stepped_sine_frequencies,
)
from pneutdc_common.errors import ParameterError

MS = 1_000_000


def test_random_signal_has_the_rms_exactly_and_its_power_in_the_band():
    cfg = ExcitationConfig(duration=40.0, band_low=0.5, band_high=20.0, taper=0.0, seed=3)
    x = excitation_signal(cfg)
    assert x.size == 40_000
    assert math.isclose(float(np.sqrt(np.mean(x**2))), PAPER_VOLTAGE_RMS, rel_tol=1e-12)
    spectrum = np.abs(np.fft.rfft(x)) ** 2
    f = np.fft.rfftfreq(x.size, 1e-3)
    inside = (f >= 0.5) & (f <= 20.0)
    assert spectrum[~inside].sum() < 1e-20 * spectrum[inside].sum()  # flat in the band only
    flat = spectrum[inside]
    assert np.allclose(flat, flat[0])
    again = excitation_signal(cfg)
    other = excitation_signal(
        ExcitationConfig(duration=40.0, band_low=0.5, band_high=20.0, seed=4)
    )
    assert np.array_equal(x, again) and not np.allclose(x[:1000], other[:1000])


def test_taper_fades_in_and_out_and_keeps_the_rms():
    x = excitation_signal(ExcitationConfig(duration=20.0, taper=2.0, amplitude=0.05))
    assert abs(x[0]) < 1e-4 and abs(x[-1]) < 1e-4
    assert math.isclose(float(np.sqrt(np.mean(x**2))), 0.05, rel_tol=1e-12)


def test_stepped_sine_holds_whole_cycles_at_log_spaced_frequencies():
    cfg = ExcitationConfig(signal='stepped_sine', band_low=0.5, band_high=20.0, duration=24.0,
                           steps=6, taper=0.0)  # fmt: skip
    freqs = stepped_sine_frequencies(cfg)
    step = 24.0 / 6
    assert np.allclose(freqs * step, np.round(freqs * step))  # whole cycles per step
    assert freqs[0] == pytest.approx(0.5) and freqs[-1] == pytest.approx(20.0)
    x = excitation_signal(cfg)
    edges = np.round(np.linspace(0, x.size, freqs.size + 1)).astype(int)
    for f, a, b in zip(freqs, edges[:-1], edges[1:], strict=True):
        seg = x[a:b]
        spec = np.abs(np.fft.rfft(seg))
        assert np.fft.rfftfreq(seg.size, 1e-3)[np.argmax(spec)] == pytest.approx(f)
    assert math.isclose(float(np.sqrt(np.mean(x**2))), cfg.amplitude, rel_tol=1e-12)


def test_log_sweep_covers_the_band():
    cfg = ExcitationConfig(signal='sweep', band_low=1.0, band_high=50.0, duration=20.0)
    x = excitation_signal(cfg)
    first = np.abs(np.fft.rfft(x[1000:3000]))
    last = np.abs(np.fft.rfft(x[-3000:-1000]))
    f = np.fft.rfftfreq(2000, 1e-3)
    assert f[np.argmax(first)] < 3.0 and f[np.argmax(last)] > 25.0


@pytest.mark.parametrize(
    ('changes', 'words'),
    [
        ({'band_low': 10.0, 'band_high': 5.0}, 'band_low < band_high'),
        ({'band_high': 600.0}, 'sample_rate/2'),
        ({'duration': 10.0, 'band_low': 0.05}, 'duration >= 1/band_low'),
        ({'taper': 30.0, 'duration': 40.0}, 'at most half the duration'),
        ({'signal': 'square'}, 'signal must be one of'),
        ({'bias_voltage': 6.0}, 'must hold the bias'),
    ],
)
def test_a_config_that_cannot_run_is_refused_in_one_line(changes, words):
    with pytest.raises(ParameterError, match=words) as info:
        ExcitationConfig(**{'duration': 40.0, **changes})
    assert '\n' not in str(info.value)


def test_an_excitation_that_would_leave_the_valve_range_is_refused():
    with pytest.raises(ParameterError, match='outside the valve range') as info:
        ExcitationRun(ExcitationConfig(duration=40.0, amplitude=1.0, bias_voltage=4.5))
    assert '4.5' in str(info.value) or 'bias' in str(info.value)


def test_run_states_bias_lead_in_signal_done():
    cfg = ExcitationConfig(duration=20.0, lead_in=1.0)
    run = ExcitationRun(cfg)
    assert run.command(0) == 2.5 and run.state == 'idle'
    run.start(5 * MS)
    values = [run.command((5 + k) * MS) for k in range(22_000)]
    assert run.state == 'done'
    assert values[:1000] == [2.5] * 1000  # lead-in: the bias
    assert np.allclose(np.array(values[1000:21_000]) - 2.5, run.signal)
    assert values[21_000:] == [2.5] * 1000  # done: the bias
    assert run.samples_excited == 20_000 and run.progress == 1.0
    run.start(0)  # a finished run does not restart by itself
    assert run.state == 'done' and run.command(30_000 * MS) == 2.5


def test_stop_is_latched_and_every_later_sample_gets_the_bias():
    run = ExcitationRun(ExcitationConfig(duration=20.0, lead_in=0.0))
    run.start(0)
    assert run.command(100 * MS) != 2.5
    run.stop('ERROR on /diagnostics from /plant_sim: test')
    run.stop('a second reason')
    assert run.reason == 'ERROR on /diagnostics from /plant_sim: test'
    assert {run.command(k * MS) for k in range(101, 5000)} == {2.5}
    run.start(6000 * MS)
    assert run.state == 'stopped' and run.command(6001 * MS) == 2.5


def test_stamps_backwards_get_the_bias_and_a_jump_stops_the_run():
    run = ExcitationRun(ExcitationConfig(duration=20.0, lead_in=0.0), max_gap=0.5)
    run.start(0)
    for k in range(1001):
        run.command(k * MS)
    assert run.command(999 * MS) == 2.5 and run.rejected == 1
    assert run.command(1001 * MS) != 2.5
    assert run.command(2000 * MS) == 2.5  # 1 s ahead, more than max_gap
    assert run.state == 'stopped' and 'jumped' in (run.reason or '')


def test_a_pressure_excursion_or_a_non_finite_pressure_stops_the_run():
    run = ExcitationRun(ExcitationConfig(duration=20.0, lead_in=0.0), pressure_limit=500.0)
    run.start(0)
    run.check_pressure(3.51e5)
    run.check_pressure(3.51e5 + 499.0)
    assert run.active
    run.check_pressure(3.51e5 + 501.0)
    assert run.state == 'stopped' and 'pressure_limit' in (run.reason or '')
    run = ExcitationRun(ExcitationConfig(duration=20.0, lead_in=0.0), pressure_limit=500.0)
    run.start(0)
    run.check_pressure(math.nan)
    assert run.state == 'stopped'


def test_valve_commands_are_clamped_and_never_nan():
    cfg = ExcitationConfig(duration=20.0, lead_in=0.0, amplitude=0.01, bias_voltage=0.03,
                           min_voltage=0.0)  # fmt: skip
    with pytest.raises(ParameterError):
        ExcitationRun(cfg)  # the peak leaves the range: refused before anything runs
    run = ExcitationRun(ExcitationConfig(duration=20.0, lead_in=0.0))
    run.start(0)
    out = np.array([run.command(k * MS) for k in range(20_000)])
    assert np.all(np.isfinite(out)) and out.min() >= 0.0 and out.max() <= 5.0


def test_a_pressure_demand_run_is_idle_at_zero_pascal():
    run = ExcitationRun(ExcitationConfig(target='pressure_demand', amplitude=8.0, duration=20.0,
                                         band_low=0.1, band_high=15.0, lead_in=1.0))  # fmt: skip
    assert run.command(0) == 0.0
    run.start(0)
    out = np.array([run.command(k * MS) for k in range(21_000)])
    assert np.all(out[:1000] == 0.0)
    assert math.isclose(float(np.sqrt(np.mean(out[1000:] ** 2))), 8.0, rel_tol=1e-9)
