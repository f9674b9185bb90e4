"""Discrete filters: 40 Hz Butterworth, modified integrator 1/(s+a) (Eq. 12), derivatives."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from pneutdc_common.errors import ParameterError
from pneutdc_common.filters import butterworth_lowpass, modified_integrator, realisable_derivative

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


def test_realisable_derivative():
    d = realisable_derivative(0.0, FS)
    assert [d.step(k * 1e-3) for k in range(3)] == [0.0, 1.0, 1.0]
    filt = realisable_derivative(100.0, FS)
    ramp = [filt.step(k * 1e-3) for k in range(200)]
    assert ramp[-1] == pytest.approx(1.0, rel=1e-6)
