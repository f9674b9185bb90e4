"""Spectral estimation: the phase-slope delay and the fit's closed-form start, exactly.

Each test says which broken implementation it catches.
"""

from __future__ import annotations

import numpy as np
import pytest

from pneutdc_analysis.spectral import (
    FirstOrderFit,
    FrequencyResponse,
    _initial_guess,
    delay_from_phase,
)
from pneutdc_common.errors import RecordError


def _delayed(f, delay, coherence):
    h = np.exp(-2j * np.pi * f * delay)
    return FrequencyResponse.from_arrays(f, h, coherence)


def test_delay_from_phase_weights_bins_by_coherence_by_default():
    # Catches unweighted fitting by default, the weights ignored in the line fit, or the
    # weights used when weighted=False.
    f = np.linspace(1.0, 10.0, 10)
    coherence = np.full(f.size, 0.999)
    coherence[-1] = 0.05  # a noisy last bin whose phase is off
    frf = _delayed(f, 0.013, coherence)
    h = frf.response.copy()
    h[-1] *= np.exp(-1j * 0.5)
    frf = FrequencyResponse.from_arrays(f, h, coherence)
    weighted = delay_from_phase(frf, 1.0, 10.0)
    plain = delay_from_phase(frf, 1.0, 10.0, weighted=False)
    assert weighted == delay_from_phase(frf, 1.0, 10.0, weighted=True)
    assert abs(weighted - 0.013) < 1e-4 < abs(plain - 0.013)
    w = coherence / (1 - coherence)
    omega = 2 * np.pi * f
    slope = np.polyfit(omega, np.unwrap(np.angle(h)), 1, w=np.sqrt(w))[0]
    assert weighted == pytest.approx(-slope, rel=1e-12)


def test_delay_from_phase_needs_two_bins_and_some_coherence():
    # Catches a band of two bins refused, or an all-zero coherence band accepted.
    f = np.array([1.0, 2.0, 3.0])
    frf = _delayed(f, 0.02, np.full(3, 0.9))
    assert delay_from_phase(frf, 1.0, 2.0) == pytest.approx(0.02, rel=1e-12)
    with pytest.raises(RecordError, match='holds 1 bin; a phase slope needs at least 2'):
        delay_from_phase(frf, 1.5, 2.5)
    with pytest.raises(RecordError, match='coherence is zero at every bin of 1-3 Hz'):
        delay_from_phase(_delayed(f, 0.02, np.zeros(3)), 1.0, 3.0)


@pytest.mark.parametrize('delay', [0.0, 0.012, 0.09])
def test_the_fits_closed_form_start_is_near_the_model(delay):
    # Catches a start whose phase is not referred to -pi/2, keeps a 2 pi offset, or whose
    # pole basis is wrong: from an exact Eq. (14) FRF the start is within 2 % of K, a, tau.
    f = np.linspace(0.5, 15.0, 146)
    model = FirstOrderFit(2.718e4, 0.1045, delay, 0.0, 0.5, 15.0)
    omega = 2 * np.pi * f
    h = model.response(f) * np.exp(-2j * np.pi * 3)  # a whole turn more: same response
    gain, pole, tau = _initial_guess(omega, h, np.ones(f.size), True)
    assert gain == pytest.approx(2.718e4, rel=0.02)
    assert pole == pytest.approx(0.1045, rel=0.02)
    assert tau == pytest.approx(delay, abs=2e-4)
    start = _initial_guess(omega, h, np.ones(f.size), False)
    assert start[2] == 0.0
    if delay == 0.0:
        assert start[1] == pytest.approx(0.1045, rel=0.02)
