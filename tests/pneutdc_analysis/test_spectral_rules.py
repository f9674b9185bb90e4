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
    fit_first_order,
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


def test_a_wrapped_model_frf_carries_what_from_arrays_says():
    # Catches from_arrays recording averages, nperseg, overlap, window, sample rate or the
    # output PSD wrongly, a resolution from the wrong bins, or lists kept in the wrong dtype.
    frf = FrequencyResponse.from_arrays([0, 2, 4, 5], [1, 2, -3, 1j], [1, 0, 1, 1], sample_rate=8)
    assert frf.frequency.dtype == float and frf.coherence.dtype == float
    assert frf.response.dtype == complex and frf.cross_psd.dtype == complex
    assert frf.output_psd.tolist() == [1.0, 4.0, 9.0, 1.0]
    assert frf.input_psd.tolist() == [1.0] * 4
    assert (frf.averages, frf.nperseg, frf.overlap, frf.window) == (0, 0, 0.0, 'none')
    assert frf.resolution == 2.0 and frf.sample_rate == 8.0
    one = FrequencyResponse.from_arrays([3.0], [1.0])
    assert np.isnan(one.resolution) and np.isnan(one.sample_rate)
    assert FrequencyResponse.from_arrays([1.0, 1.5], [1.0, 1.0]).resolution == 0.5
    f = np.array([1.0, 2.0, 3.0])
    h = np.exp(-2j * np.pi * f * 0.01) * np.exp(1j * np.array([0.3, 0.0, 0.0]))
    nan_first = FrequencyResponse.from_arrays(f, h, [float('nan'), 0.5, 0.5])
    assert delay_from_phase(nan_first, 1.0, 3.0) == pytest.approx(0.01)  # NaN weighs nothing


def _model_frf(coherence=None, wobble=0.0):
    f = np.linspace(0.5, 15.0, 30)
    model = FirstOrderFit(2.718e4, 0.1045, 0.012, 0.0, 0.5, 15.0)
    h = model.response(f) * (1 + wobble * np.sin(7 * f))
    return FrequencyResponse.from_arrays(f, h, coherence), model, f


def test_each_weighting_weighs_bins_as_documented_and_rms_error_is_the_residual():
    # Catches a weighting branch taken for another, weights clipped wrongly or inverted in
    # the residual, or an rms_error that is not sqrt(mean |H/G - 1|^2) of the fit.
    coherence = np.linspace(0.3, 0.999, 30)
    frf, _, f = _model_frf(coherence, wobble=0.02)
    fits = {w: fit_first_order(frf, weighting=w) for w in ('snr', 'coherence', 'none')}
    assert len({round(fit.gain, 3) for fit in fits.values()}) == 3  # three different fits
    for w, fit in fits.items():
        rel = frf.response / fit.response(f) - 1
        assert fit.rms_error == pytest.approx(np.sqrt(np.mean(np.abs(rel) ** 2)), rel=1e-12)
        # the fit is the weighted least-squares optimum: no nearby gain does better
        weights = {'snr': coherence / (1 - coherence), 'coherence': coherence, 'none': 1.0}[w]

        def cost(gain, fit=fit, weights=weights):
            g = FirstOrderFit(gain, fit.pole, fit.delay, 0.0, 0.5, 15.0).response(f)
            return np.sum(weights * np.abs(frf.response / g - 1) ** 2)

        assert cost(fit.gain) <= min(cost(fit.gain * 1.001), cost(fit.gain / 1.001))
    assert fit_first_order(frf, weighting='snr') == fits['snr']  # the default is snr
    assert fit_first_order(frf).gain == fits['snr'].gain


def test_fit_first_order_refusals():
    # Catches a band with 0 Hz, three bins refused, zero coherence or a zero FRF accepted.
    frf, _, _ = _model_frf()
    assert fit_first_order(frf, 0.5, 1.5).gain > 0  # exactly three bins
    with pytest.raises(RecordError, match='holds 2 bins; a first-order fit needs 3'):
        fit_first_order(frf, 0.5, 1.0)
    zero_hz = FrequencyResponse.from_arrays(np.arange(0.0, 5.0), np.ones(5) + 1j)
    with pytest.raises(RecordError, match='^the fitted band must not contain 0 Hz$'):
        fit_first_order(zero_hz, 0.0, 4.0)
    frf0, _, _ = _model_frf(np.zeros(30))
    with pytest.raises(RecordError, match='^coherence is zero at every bin of 0.5-15 Hz$'):
        fit_first_order(frf0)
    with pytest.raises(RecordError, match='^coherence is zero at every bin of 0.5-15 Hz$'):
        fit_first_order(frf0, weighting='coherence')
    flat = FrequencyResponse.from_arrays(np.linspace(1, 5, 5), np.zeros(5, complex))
    with pytest.raises(RecordError, match=r'^the FRF magnitude over 1-5 Hz is zero'):
        fit_first_order(flat, 1.0, 5.0, weighting='none')


def test_min_coherence_counts_a_nan_bin_as_zero():
    # Catches a NaN bin counted as fully coherent.
    from pneutdc_analysis.spectral import min_coherence

    frf = FrequencyResponse.from_arrays(np.arange(4.0), np.ones(4), [0.9, np.nan, 0.8, 0.7])
    assert min_coherence(frf, 0.0, 3.0) == 0.0
    assert min_coherence(frf, 2.0, 3.0) == 0.7


def test_band_errors_name_the_band_the_axis_and_the_first_bad_bin():
    # Catches messages that misreport the axis span, the first non-finite bin, or the band.
    from pneutdc_analysis.spectral import band_rms
    from pneutdc_common.errors import ParameterError

    frf = FrequencyResponse.from_arrays(np.arange(5.0), np.ones(5))
    with pytest.raises(RecordError) as err:
        band_rms(frf, 50.0, 60.0)
    assert str(err.value) == 'no frequency bin in the band 50-60 Hz (axis 0-4 Hz, resolution 1 Hz)'
    empty = FrequencyResponse.from_arrays(np.zeros(0), np.zeros(0))
    with pytest.raises(RecordError, match=r'\(axis empty, resolution nan Hz\)$'):
        band_rms(empty, 1.0, 2.0)
    bad = FrequencyResponse.from_arrays(np.arange(5.0), [1, 1, np.nan, np.nan, 1])
    with pytest.raises(RecordError) as err:
        band_rms(bad, 1.0, 4.0)
    assert str(err.value) == (
        'frequency response is not finite at 2 Hz inside the band 1-4 Hz (zero input power there)'
    )
    with pytest.raises(ParameterError) as err:
        band_rms(frf, 3.0, 2.0)
    assert str(err.value) == 'band limits must satisfy 0 <= low <= high, got 3.0, 2.0 Hz'


def test_the_start_removes_a_whole_turn_of_phase_and_weighs_bins():
    # Catches a start that keeps (or adds) a 2 pi offset of the first bin's unwrapped phase,
    # unweighted or inversely weighted phase fitting, and the delay basis used when no delay
    # is fitted. With a 0.6 s delay the first bin's phase is past -pi: np.angle wraps it.
    f = np.linspace(0.5, 15.0, 146)
    omega = 2 * np.pi * f
    model = FirstOrderFit(2.718e4, 0.1045, 0.6, 0.0, 0.5, 15.0)
    h = model.response(f)
    gain, pole, tau = _initial_guess(omega, h, np.ones(f.size), True)
    assert tau == pytest.approx(0.6, abs=2e-4) and pole == pytest.approx(0.1045, rel=0.02)
    weights = np.linspace(0.1, 10.0, f.size)
    phase = np.unwrap(np.angle(h)) + np.pi / 2
    phase -= 2 * np.pi * np.round(phase[0] / (2 * np.pi))
    for fit_delay, basis in ((True, [1 / omega, -omega]), (False, [1 / omega])):
        a = np.column_stack(basis) * np.sqrt(weights)[:, None]
        coef = np.linalg.lstsq(a, phase * np.sqrt(weights), rcond=None)[0]
        start = _initial_guess(omega, h, weights, fit_delay)
        assert start[1] == pytest.approx(coef[0], rel=1e-9)
        assert start[2] == (pytest.approx(coef[1], rel=1e-9) if fit_delay else 0.0)


def test_fit_first_order_is_exact_on_a_model_and_accepts_what_it_should():
    # Catches solver settings that stop short of the documented ~1e-9, a band near 0 Hz or a
    # gain below 1 refused, and a NaN coherence bin given full weight.
    from pneutdc_analysis.spectral import fit_first_order

    f = np.linspace(0.1, 15.0, 150)
    for gain in (2.718e4, 0.5):
        model = FirstOrderFit(gain, 0.1045, 0.012, 0.0, 0.1, 15.0)
        fit = fit_first_order(FrequencyResponse.from_arrays(f, model.response(f)), 0.1, 15.0)
        assert fit.gain == pytest.approx(gain, rel=1e-9)
        assert fit.pole == pytest.approx(0.1045, rel=1e-9)
        assert fit.delay == pytest.approx(0.012, rel=1e-9)
    model = FirstOrderFit(2.718e4, 0.1045, 0.012, 0.0, 0.5, 15.0)
    g = np.linspace(0.5, 15.0, 30)
    h = model.response(g)
    h[0] *= 1.5  # a bad bin, with unknown (NaN) coherence
    coherence = np.full(30, 0.99)
    coherence[0] = np.nan
    fit = fit_first_order(FrequencyResponse.from_arrays(g, h, coherence))
    assert fit.gain == pytest.approx(2.718e4, rel=1e-6)


def test_frf_defaults_and_real_responses_wrapped_as_complex():
    # Catches a default resolution other than the paper's 0.2 Hz, and a real response kept
    # real by from_arrays.
    from pneutdc_analysis.spectral import frf_h1

    x = np.random.default_rng(2).standard_normal(20_000)
    frf = frf_h1(x, x, 1000.0)
    assert frf.resolution == 0.2 and frf.nperseg == 5000
    assert FrequencyResponse.from_arrays([1.0, 2.0], [3.0, 4.0]).response.dtype == complex


def test_segmenting_at_its_bounds_and_its_refusals_word_for_word():
    # Catches an overlap of 0 or a sample rate below 1 Hz refused, a one-sample segment
    # raised to two, the overlap capped anywhere but nperseg - 1, and refusals without text.
    from pneutdc_analysis.spectral import segmenting
    from pneutdc_common.errors import ParameterError

    assert segmenting(1000.0, 1.0, 0.0, 1, 'hann')[:2] == (1000, 0)
    assert segmenting(0.5, 0.1, 0.5, 1, 'hann')[:2] == (5, 2)
    assert segmenting(10.0, 10.0, 0.5, 1, 'boxcar')[:2] == (1, 0)
    assert segmenting(1000.0, 1.0, 0.9999, 1, 'hann')[:2] == (1000, 999)
    bad = [
        ((0.0, 1.0, 0.5, 1, 'hann'), 'sample_rate must be a positive number of Hz, got 0.0'),
        ((1e3, -1.0, 0.5, 1, 'hann'), 'resolution must be a positive number of Hz, got -1.0'),
        ((1e3, 1.0, 1.0, 1, 'hann'), 'overlap must be a fraction in [0, 1), got 1.0'),
        ((1e3, 1.0, 0.5, 0, 'hann'), 'min_averages must be an integer >= 1, got 0'),
        ((1e3, 1.0, 0.5, 1, 'nope'), "unknown window 'nope' for scipy.signal.get_window: "),
    ]
    for args, message in bad:
        with pytest.raises(ParameterError) as refused:
            segmenting(*args)
        assert str(refused.value).startswith(message), args


def test_frf_h1_uses_the_window_and_detrending_it_was_given():
    # Catches the window or the detrending left to scipy's defaults (hann, constant).
    from scipy import signal

    from pneutdc_analysis.spectral import frf_h1

    x = np.random.default_rng(4).standard_normal(8000) + np.linspace(0.0, 5.0, 8000)
    frf = frf_h1(x, x, 1000.0, resolution=1.0, window='boxcar', detrend='linear')
    _, gxx = signal.welch(x, 1000.0, window='boxcar', nperseg=1000, detrend='linear')
    assert np.allclose(frf.input_psd, gxx, rtol=1e-12, atol=0) and frf.window == 'boxcar'
