"""Ground generators (decision D2: band-limited random, exact rms, seeded)."""

from __future__ import annotations

import numpy as np
import pytest

from pneutdc_common.errors import ParameterError
from pneutdc_plant.criteria import CRITERIA, criterion, third_octave_bands
from pneutdc_plant.ground import (
    band_limited_random,
    criterion_shaped,
    from_config,
    random_signal,
    replay,
    sine,
    sweep,
)


def _spectral_derivative(x, fs):
    f = np.fft.rfftfreq(x.size, 1 / fs)
    return np.fft.irfft(np.fft.rfft(x) * 2j * np.pi * f, x.size)


def test_random_ground_has_exact_rms_band_and_derivatives():
    g = band_limited_random(20.0, 30e-6, (0.5, 100.0), seed=3)
    assert g.rms_velocity() == pytest.approx(30e-6, rel=1e-12)
    spec = np.abs(np.fft.rfft(g.velocity))
    f = np.fft.rfftfreq(len(g), 1e-3)
    assert spec[(f > 100.5) | (f < 0.45)].max() < 1e-12 * spec.max()
    assert np.allclose(_spectral_derivative(g.velocity, 1000), g.acceleration, atol=1e-15)
    assert np.allclose(_spectral_derivative(g.displacement, 1000), g.velocity, atol=1e-15)
    assert g.periodic


def test_random_ground_is_reproducible_and_seed_dependent():
    a = band_limited_random(5.0, seed=1).acceleration
    assert np.array_equal(a, band_limited_random(5.0, seed=1).acceleration)
    assert not np.array_equal(a, band_limited_random(5.0, seed=2).acceleration)


def test_criterion_shaped_ground_has_the_criterion_in_every_third_octave_band():
    g = criterion_shaped(60.0, 'VC-C', (1.0, 80.0), seed=4)
    centres, edges = third_octave_bands(1.0, 80.0)
    spec = np.fft.rfft(g.velocity)
    f = np.fft.rfftfreq(len(g), 1e-3)
    for lo, hi in edges:
        lines = (f >= lo) & (f < hi)
        band = np.sqrt(2 * np.sum(np.abs(spec[lines]) ** 2)) / len(g)
        assert band == pytest.approx(12.5e-6, rel=1e-9)


def test_criteria_table_values_from_spec_section5():
    um = 1e-6
    expected = {
        'VC-A': 50,
        'VC-B': 25,
        'VC-C': 12.5,
        'VC-D': 6.25,
        'VC-E': 3.12,
        'VC-F': 1.56,
        'VC-J': 0.097,
        'VC-M': 0.012,
        'ISO operating theatre': 100,
        'ISO office': 400,
        'ISO residential day': 200,
        'ISO workshop': 800,
    }
    for name, level in expected.items():
        assert CRITERIA[name].velocity == pytest.approx(level * um)
    # VC-A relaxes below 8 Hz at constant acceleration and is undefined below 4 Hz
    vca = criterion('vc-a')
    assert vca.level(4.0) == pytest.approx(100 * um)
    assert np.isnan(vca.level(2.0))
    assert criterion('VC-C').level(1.0) == pytest.approx(12.5 * um)
    with pytest.raises(ParameterError, match='unknown vibration criterion'):
        criterion('VC-Z')


def test_sine_sweep_replay():
    s = sine(2.0, 5.0, 10e-6)
    assert s.rms_velocity() == pytest.approx(10e-6, rel=1e-9) and s.periodic
    w = sweep(10.0, 1.0, 50.0, 10e-6)
    assert not w.periodic and np.max(np.abs(w.velocity)) == pytest.approx(np.sqrt(2) * 10e-6, 1e-3)
    r = replay(s.acceleration, 1000.0)
    assert np.allclose(r.velocity, s.velocity, atol=1e-9 * 1e-5)


def test_ground_errors_name_the_problem():
    with pytest.raises(ParameterError, match='Nyquist'):
        band_limited_random(1.0, band=(1.0, 600.0))
    with pytest.raises(ParameterError, match='NaN/inf'):
        replay(np.array([0.0, 1.0, np.nan, 2.0, 3.0]))
    with pytest.raises(ParameterError, match='ground kind'):
        from_config('earthquake', 1.0)
    with pytest.raises(ParameterError, match='no line'):
        criterion_shaped(1.0, 'VC-C', (1.0, 10.0))


def test_random_signal_rms_is_exact():
    x = random_signal(30.0, 1.6, (0.1, 15.0), seed=9)
    assert np.sqrt(np.mean(x**2)) == pytest.approx(1.6, rel=1e-12)
