"""Controller cores: filters and estimator (Section 3.1, Eq. 12), TDC (Eqs. 8-10)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from pneutdc_common.errors import ParameterError
from pneutdc_common.filters import butterworth_lowpass, modified_integrator, realisable_derivative
from pneutdc_controller.estimator import EstimatorConfig, StateEstimator
from pneutdc_controller.tdc import TdcConfig, TimeDelayController

FS = 1000.0


def test_butterworth_is_minus_3db_at_40hz_and_stepping_equals_process():
    # Section 3.1: 2nd-order Butterworth, 40 Hz cut-off.
    filt = butterworth_lowpass(40.0, FS)
    _, h = signal.sosfreqz(filt.sos, worN=[40.0, 5.0], fs=FS)
    assert 20 * np.log10(abs(h[0])) == pytest.approx(-3.0103, abs=1e-3)
    assert abs(h[1]) == pytest.approx(1.0, abs=1e-3)
    x = np.random.default_rng(0).standard_normal(3000)
    stepped = np.array([filt.step(v) for v in x[:1500]])
    batch = filt.process(x[1500:])
    ref = signal.sosfilt(filt.sos, x)
    assert np.allclose(np.concatenate([stepped, batch]), ref, rtol=0, atol=1e-12)


def test_cutoff_above_nyquist_is_refused():
    with pytest.raises(ParameterError, match='below the Nyquist frequency 500 Hz'):
        butterworth_lowpass(600.0, FS)
    with pytest.raises(ParameterError, match='Nyquist'):
        EstimatorConfig(lowpass_cutoff=500.0)


def test_modified_integrator_is_1_over_s_plus_a():
    # Eq. (12): 1/s -> 1/(s + a), a = 2 pi 0.5 Hz; bilinear discretisation.
    mi = modified_integrator(0.5, FS)
    a = 2 * math.pi * 0.5
    b, den = [mi.b0, mi.b1], [1.0, mi.a1]
    # bilinear frequency warping: relative error ~ (w T)^2 / 12 (0.13 % at 20 Hz)
    for f in (1.0, 5.0, 20.0):
        _, h = signal.freqz(b, den, worN=[f], fs=FS)
        warp = (2 * math.pi * f / FS) ** 2 / 12
        assert abs(h[0]) == pytest.approx(abs(1 / (2j * math.pi * f + a)), rel=1.2 * warp + 1e-6)
    x = np.random.default_rng(1).standard_normal(500)
    stepped = [mi.step(v) for v in x[:250]]
    assert np.allclose(np.r_[stepped, mi.process(x[250:])], signal.lfilter(b, den, x), atol=1e-14)


def test_accelerometer_offset_bounded_by_modified_integration_but_drifts_ideal():
    # Must show 6 (Section 3.1): a 1e-3 m/s^2 offset; 1/(s+a) twice gives e/a^2, 1/s gives e t^2/2.
    offset = 1e-3
    t_end = 60.0
    n = int(t_end * FS)
    results = {}
    for corner in (0.5, 0.0):
        est = StateEstimator(EstimatorConfig(integrator_corner=corner))
        disp = np.array([est.step(offset, 0.0).displacement for _ in range(n)])
        results[corner] = disp
    a = 2 * math.pi * 0.5
    assert np.max(np.abs(results[0.5])) < 1.01 * offset / a**2
    assert results[0.5][-1] == pytest.approx(offset / a**2, rel=1e-3)
    assert results[0.0][-1] == pytest.approx(offset * t_end**2 / 2, rel=1e-3)
    assert results[0.0][-1] > 1000 * results[0.5][-1]


def test_estimator_filters_pressure_like_acceleration_by_default():
    # SPEC section 3 decision: the (acceleration, pressure) pair gets the same filter.
    est = StateEstimator(EstimatorConfig())
    raw = StateEstimator(EstimatorConfig(filter_pressure=False))
    x = np.sin(2 * np.pi * 30 * np.arange(200) / FS)
    for v in x:
        e = est.step(v, v)
        r = raw.step(v, v)
    assert e.accel == e.pressure
    assert r.pressure == x[-1] and r.accel != x[-1]


def test_realisable_derivative():
    d = realisable_derivative(0.0, FS)
    assert [d.step(k * 1e-3) for k in range(3)] == [0.0, 1.0, 1.0]
    filt = realisable_derivative(100.0, FS)
    ramp = [filt.step(k * 1e-3) for k in range(200)]
    assert ramp[-1] == pytest.approx(1.0, rel=1e-6)


def test_tdc_config_validation_names_the_bound():
    # Issue 4/SPEC: b in (0, 2 m/Ap), warning above m/Ap, L >= 1, fm > 0, zeta >= 0.
    with pytest.raises(ParameterError, match=r'\(0, 69102\) Pa s\^2/m .* got 70000'):
        TdcConfig(gain=70000.0)
    with pytest.raises(ParameterError, match='got 0'):
        TdcConfig(gain=0.0)
    # the paper's experimental b = 35 000 is above m/Ap = 34 551 of Table 1: warned, accepted
    assert 'exceeds m/Ap = 34551' in TdcConfig(gain=35000.0).warnings[0]
    assert not TdcConfig(gain=30000.0).warnings
    with pytest.raises(ParameterError, match='delay_samples must be >= 1'):
        TdcConfig(delay_samples=0)
    with pytest.raises(ParameterError, match='reference_frequency must be > 0'):
        TdcConfig(reference_frequency=0.0)
    with pytest.raises(ParameterError, match='reference_damping must be >= 0'):
        TdcConfig(reference_damping=-0.1)
    with pytest.raises(ParameterError, match='delayed_input'):
        TdcConfig(delayed_input='guess')


def test_tdc_law_is_eq9_with_the_pair_from_l_samples_ago():
    cfg = TdcConfig(gain=30000.0, delay_samples=3, ramp_time=0.0)
    tdc = TimeDelayController(cfg)
    tdc.enable()
    rng = np.random.default_rng(5)
    history = []
    for k in range(10):
        x, v, a, p = rng.standard_normal(4) * [1e-6, 1e-5, 1e-3, 1.0]
        u = tdc.step(x, v, a, p)
        wm = 2 * math.pi * 0.5
        a_old, p_old = history[k - 3][2:] if k >= 3 else (0.0, 0.0)
        expected = p_old + 30000.0 * (-a_old - wm**2 * x - 2 * wm * v)
        assert u == pytest.approx(expected, rel=1e-12, abs=1e-12)
        history.append((x, v, a, p))


def test_tdc_commanded_mode_uses_its_own_past_output():
    tdc = TimeDelayController(TdcConfig(delayed_input='commanded', ramp_time=0.0))
    tdc.enable()
    u1 = tdc.step(0.0, 0.0, -1e-3, 123.0)
    u2 = tdc.step(0.0, 0.0, 0.0, 456.0)
    assert u1 == 0.0
    assert u2 == pytest.approx(u1 + 35000.0 * 1e-3)


def test_tdc_bumpless_ramp_and_output_limit():
    tdc = TimeDelayController(TdcConfig(ramp_time=0.01, output_limit=50.0))
    assert tdc.step(1e-6, 0, 0, 0) == 0.0 and not tdc.active
    tdc.enable()
    outs = [tdc.step(-1e-6, 0.0, 0.0, 0.0) for _ in range(12)]
    full = 35000.0 * (2 * math.pi * 0.5) ** 2 * 1e-6
    assert outs[0] == pytest.approx(full / 10) and outs[-1] == pytest.approx(full)
    assert np.all(np.diff(outs[:10]) > 0)
    tdc.disable()
    offs = [tdc.step(-1e-6, 0.0, 0.0, 0.0) for _ in range(12)]
    assert offs[-1] == 0.0 and not tdc.active
    tdc.enable(immediately=True)
    assert tdc.step(-1.0, 0.0, 0.0, 0.0) == 50.0 and tdc.limited == 1
