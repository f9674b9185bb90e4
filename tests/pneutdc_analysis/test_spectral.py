"""H1 estimation, band figures, phase-slope delay and Eq. 14 fit (pneutdc_analysis.spectral)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from pneutdc_analysis.spectral import (
    FirstOrderFit,
    FrequencyResponse,
    band_mean,
    band_rms,
    delay_from_phase,
    fit_first_order,
    frf_h1,
    min_coherence,
    peak,
    segment_count,
    transmissibility,
)
from pneutdc_common.errors import ParameterError, RecordError

FS = 1000.0
# Eq. 14, the identified valve-to-chamber model: G = K / (jw + a).
K_VALVE = 2.718e4
A_VALVE = 0.1045


def _resonator(f_n: float = 20.0, zeta: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """Discrete 2nd-order low-pass (bilinear) with a resonance at f_n."""
    wn = 2 * np.pi * f_n
    return signal.bilinear([wn**2], [1.0, 2 * zeta * wn, wn**2], FS)


def test_frf_h1_equals_exact_discrete_response_where_coherent():
    b, a = _resonator()
    x = np.random.default_rng(11).standard_normal(100_000)
    y = signal.lfilter(b, a, x)
    frf = frf_h1(x, y, FS, resolution=0.2)  # 39 averages
    _, exact = signal.freqz(b, a, worN=frf.frequency, fs=FS)
    # Even noise-free, the system's memory across segment starts leaves 1 - gamma^2 ~ 1e-3
    # near the resonance and a random error of sqrt((1 - gamma^2) / (2 n gamma^2)) ~ 0.3 %
    # per bin; the largest over 1000 bins stays below 0.75 % for 10 seeds tried.
    band = (frf.frequency >= 0.5) & (frf.frequency <= 200.0)
    coherent = band & (frf.coherence > 0.99)
    # The comparison must cover nearly the whole band, or it would prove nothing.
    assert coherent.sum() > 0.95 * band.sum()
    rel = np.abs(frf.response[coherent] / exact[coherent] - 1)
    assert rel.max() < 0.01
    assert frf.resolution == pytest.approx(0.2)
    assert frf.nperseg == 5000


def test_averages_reported_equal_segment_count_at_half_overlap():
    rng = np.random.default_rng(0)
    for n, resolution, expected in ((100_000, 0.2, 39), (12_345, 1.0, 23)):
        x = rng.standard_normal(n)
        frf = frf_h1(x, x, FS, resolution=resolution, overlap=0.5)
        nperseg = round(FS / resolution)
        assert frf.averages == expected
        assert frf.averages == segment_count(n, nperseg, nperseg // 2)
        assert frf.overlap == pytest.approx(0.5)


def test_segment_count_edge_cases():
    assert segment_count(5000, 5000, 2500) == 1
    assert segment_count(7499, 5000, 2500) == 1
    assert segment_count(7500, 5000, 2500) == 2
    assert segment_count(4999, 5000, 2500) == 0
    assert segment_count(10_000, 1000, 0) == 10
    # a one-sample segment is the least there is, and allowed (catches nperseg > 1 required)
    assert segment_count(10, 1, 0) == 10
    for nperseg, noverlap in ((1000, 1000), (0, 0), (1000, -1)):  # the refusal, word for word
        with pytest.raises(ParameterError) as err:
            segment_count(10_000, nperseg, noverlap)
        assert str(err.value) == (
            'segments need nperseg >= 1 and 0 <= noverlap < nperseg, '
            f'got nperseg={nperseg}, noverlap={noverlap}'
        )


def test_too_short_record_names_needed_samples():
    x = np.random.default_rng(1).standard_normal(4000)
    with pytest.raises(RecordError, match=r'4000 samples \(4 s.*needs 5000 samples'):
        frf_h1(x, x, FS, resolution=0.2)
    # 50 averages at 0.2 Hz with 50 % overlap need 5000 + 49 * 2500 samples.
    x = np.random.default_rng(1).standard_normal(40_000)
    with pytest.raises(RecordError, match=r'127500 samples \(127.5 s\).*gives 15'):
        frf_h1(x, x, FS, resolution=0.2, min_averages=50)


def test_non_finite_sample_is_named_by_index():
    x = np.random.default_rng(2).standard_normal(20_000)
    bad = x.copy()
    bad[1234] = np.nan
    with pytest.raises(RecordError, match=r'input record .*nan.* at sample 1234'):
        frf_h1(bad, x, FS)
    bad[1234] = 0.0
    bad[777] = np.inf
    with pytest.raises(RecordError, match=r'output record .*inf.* at sample 777'):
        frf_h1(x, bad, FS)


def test_mismatched_lengths_raise():
    x = np.zeros(20_000)
    with pytest.raises(RecordError, match='20000 and 19999'):
        frf_h1(x, x[:-1], FS)
    with pytest.raises(RecordError, match='1-D'):
        frf_h1(x.reshape(2, -1), x.reshape(2, -1), FS)


@pytest.mark.parametrize(
    'kwargs',
    [
        {'resolution': 0.0},
        {'resolution': -1.0},
        {'overlap': 1.0},
        {'overlap': -0.1},
        {'window': 'no-such-window'},
        {'min_averages': 0},
    ],
)
def test_bad_arguments_raise_parameter_error(kwargs):
    x = np.random.default_rng(3).standard_normal(20_000)
    with pytest.raises(ParameterError):
        frf_h1(x, x, FS, **kwargs)
    with pytest.raises(ParameterError):
        frf_h1(x, x, 0.0)


def test_transmissibility_is_h1_from_base_to_payload():
    rng = np.random.default_rng(4)
    base = rng.standard_normal(30_000)
    payload = signal.lfilter(*_resonator(), base)
    t = transmissibility(base, payload, FS, resolution=0.5)
    h = frf_h1(base, payload, FS, resolution=0.5)
    np.testing.assert_array_equal(t.response, h.response)
    # H1(B->X) * H1(X->B) = G_BX G_XB / (G_BB G_XX) = coherence: real, so the cross
    # spectrum is taken with the same orientation both ways (phase of output vs input).
    inv = transmissibility(payload, base, FS, resolution=0.5)
    np.testing.assert_allclose(t.response[1:] * inv.response[1:], t.coherence[1:], atol=1e-9)
    # Phase of a low-pass is a lag: negative below the 20 Hz resonance.
    assert np.all(np.angle(t.response[t.band(1.0, 19.0)]) < 0)


def _constructed() -> FrequencyResponse:
    f = np.arange(0.0, 6.0)  # 0..5 Hz
    h = np.array([100.0, 3.0, 4.0j, -12.0, 1.0, 50.0])
    coh = np.array([0.0, 0.9, 0.5, 0.99, 0.7, 0.1])
    return FrequencyResponse.from_arrays(f, h, coh)


def test_band_rms_mean_coherence_peak_on_known_values():
    frf = _constructed()
    # Bins 1..4 Hz inclusive: |H| = 3, 4, 12, 1.
    assert band_rms(frf, 1.0, 4.0) == pytest.approx(np.sqrt((9 + 16 + 144 + 1) / 4), rel=1e-12)
    assert band_mean(frf, 1.0, 4.0) == pytest.approx(5.0, rel=1e-12)
    assert min_coherence(frf, 1.0, 4.0) == pytest.approx(0.5)
    assert peak(frf, 1.0, 4.0) == (3.0, 12.0)
    # Inclusive limits: a single bin.
    assert band_rms(frf, 2.0, 2.0) == pytest.approx(4.0)
    assert peak(frf, 0.0, 5.0) == (0.0, 100.0)


def test_band_figures_raise_when_no_bin_in_band():
    frf = _constructed()
    for func in (band_rms, band_mean, min_coherence, peak):
        with pytest.raises(RecordError, match='no frequency bin in the band 1.2-1.8 Hz'):
            func(frf, 1.2, 1.8)
    with pytest.raises(ParameterError):
        band_rms(frf, 4.0, 1.0)


def test_magnitude_phase_and_band_mask():
    f = np.linspace(0.0, 10.0, 101)
    frf = FrequencyResponse.from_arrays(f, np.exp(-2j * np.pi * f * 0.3))
    np.testing.assert_allclose(frf.magnitude, 1.0)
    np.testing.assert_allclose(frf.phase(), -2 * np.pi * f * 0.3, atol=1e-12)
    assert np.all(np.abs(frf.phase(unwrap=False)) <= np.pi)
    mask = frf.band(1.0, 2.0)
    assert mask.sum() == 11 and f[mask][0] == pytest.approx(1.0)


def test_delay_from_phase_recovers_13_sample_delay():
    x = np.random.default_rng(5).standard_normal(60_000)
    y = np.roll(x, 13)
    frf = frf_h1(x, y, FS, resolution=0.2)
    for weighted in (True, False):
        tau = delay_from_phase(frf, 1.0, 100.0, weighted=weighted)
        assert abs(tau - 0.013) < 0.2e-3


def test_delay_from_phase_needs_two_bins():
    with pytest.raises(RecordError, match='at least 2'):
        delay_from_phase(_constructed(), 2.0, 2.0)


def test_first_order_fit_recovers_exact_model():
    f = np.arange(0.5, 15.0 + 1e-9, 0.2)
    model = FirstOrderFit(K_VALVE, A_VALVE, 0.012, 0.0, 0.5, 15.0)
    fit = fit_first_order(FrequencyResponse.from_arrays(f, model.response(f)))
    assert fit.gain == pytest.approx(K_VALVE, rel=1e-6)
    assert fit.pole == pytest.approx(A_VALVE, rel=1e-6)
    assert fit.delay == pytest.approx(0.012, rel=1e-6)
    assert fit.rms_error < 1e-9
    assert (fit.low, fit.high) == (0.5, 15.0)


def test_first_order_fit_without_delay():
    f = np.arange(0.5, 15.0 + 1e-9, 0.2)
    model = FirstOrderFit(K_VALVE, A_VALVE, 0.0, 0.0, 0.5, 15.0)
    fit = fit_first_order(FrequencyResponse.from_arrays(f, model.response(f)), fit_delay=False)
    assert fit.delay == 0.0
    assert fit.gain == pytest.approx(K_VALVE, rel=1e-6)
    assert fit.pole == pytest.approx(A_VALVE, rel=1e-6)


def test_first_order_fit_on_noise_free_simulated_record():
    """White voltage through the ZOH-discretised Eq. 14 model plus a 12-sample delay."""
    num, den, _ = signal.cont2discrete(([K_VALVE], [1.0, A_VALVE]), 1 / FS, method='zoh')
    u = np.random.default_rng(1).standard_normal(400_000)  # 400 s at 1 kHz
    p = signal.lfilter(np.ravel(num), den, u)
    p = np.concatenate([np.zeros(12), p[:-12]])
    # Overlap 2/3: see fit_first_order Notes (the pole scatters ~1.3 % rms at 50 % overlap).
    frf = frf_h1(u, p, FS, resolution=0.05, overlap=2 / 3)
    fit = fit_first_order(frf, 0.5, 15.0)
    assert fit.gain == pytest.approx(K_VALVE, rel=0.01)
    assert fit.pole == pytest.approx(A_VALVE, rel=0.015)
    # 12 samples plus the half sample of the zero-order hold.
    assert fit.delay == pytest.approx(0.0125, abs=0.1e-3)
    assert fit.rms_error < 0.01


def test_first_order_fit_argument_errors():
    f = np.arange(0.5, 15.0, 0.2)
    frf = FrequencyResponse.from_arrays(f, 1 / (2j * np.pi * f))
    with pytest.raises(ParameterError, match='weighting'):
        fit_first_order(frf, weighting='magic')
    with pytest.raises(RecordError, match='needs 3'):
        fit_first_order(frf, 1.0, 1.3)


def test_too_short_record_messages_name_the_segments_and_their_duration():
    # Catches the one-segment wording used for several, a duration or overlap printed
    # multiplied instead of divided, and "; it gives 0" added when no segment fits.
    x = np.random.default_rng(1).standard_normal(4000)
    with pytest.raises(RecordError) as one:
        frf_h1(x, x, FS, resolution=0.2)
    assert str(one.value) == (
        'record of 4000 samples (4 s at 1000 Hz) is too short for 0.2 Hz resolution: '
        'one hann segment needs 5000 samples (5 s)'
    )
    x = np.random.default_rng(1).standard_normal(40_000)
    with pytest.raises(RecordError) as many:
        frf_h1(x, x, FS, resolution=0.2, min_averages=50)
    assert str(many.value) == (
        'record of 40000 samples (40 s at 1000 Hz) is too short for 0.2 Hz resolution: '
        '50 hann segments with 50% overlap need 127500 samples (127.5 s); it gives 15'
    )


def test_frf_h1_averages_with_the_overlap_it_was_given_and_names_its_window():
    # Catches the spectra taken with scipy's default overlap (half a segment) whatever the
    # overlap asked, while the segment count reports the one asked; and a lost window name.
    x = np.random.default_rng(3).standard_normal(20_000)
    y = np.convolve(x, [0.5, 0.3, 0.2])[: x.size]
    frf = frf_h1(x, y, FS, resolution=1.0, overlap=0.75)
    assert frf.nperseg == 1000 and frf.averages == 77 and frf.window == 'hann'
    _, gxx = signal.welch(x, FS, window='hann', nperseg=1000, noverlap=750)
    assert np.allclose(frf.input_psd, gxx, rtol=1e-12, atol=0)


def test_a_first_order_fit_that_does_not_converge_says_so(monkeypatch):
    # Catches the failure raised without its reason (least_squares limited to one
    # evaluation here, so that it stops before converging).
    from scipy import optimize

    real = optimize.least_squares
    monkeypatch.setattr(optimize, 'least_squares', lambda *a, **k: real(*a, **k, max_nfev=1))
    f = np.arange(0.5, 15.0 + 1e-9, 0.2)
    model = FirstOrderFit(K_VALVE, A_VALVE, 0.012, 0.0, 0.5, 15.0)
    with pytest.raises(RecordError, match=r'first-order fit over 0.5-15 Hz failed: \S'):
        fit_first_order(FrequencyResponse.from_arrays(f, model.response(f)))


def test_a_bin_with_no_input_power_is_nan_without_a_warning():
    # Catches a zero input PSD taken as a valid bin (H1 = G_xy there instead of NaN), and a
    # division by it (a RuntimeWarning for every analysis of a band-limited excitation).
    import warnings

    from pneutdc_analysis.spectral import h1_from_spectra

    f = np.array([0.0, 1.0, 2.0])
    gxx = np.array([0.0, 4.0, np.nan])
    gyy = np.array([1.0, 1.0, 1.0])
    gxy = np.array([0.0 + 0j, 2.0 + 0j, 1.0 + 0j])
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        frf = h1_from_spectra(
            f, gxx, gyy, gxy, averages=1, nperseg=3, noverlap=0, window='hann', sample_rate=3.0
        )
    empty = frf.response[[0, 2]]
    assert np.all(np.isnan(empty.real) & np.isnan(empty.imag)) and frf.response[1] == 0.5
    assert np.isnan(frf.coherence[0]) and frf.coherence[1] == 1.0
    assert frf.sample_rate == 3.0 and frf.resolution == 1.0


def test_a_coherence_a_rounding_error_above_one_is_one():
    # Catches the coherence clipped at anything but 1 (|G_xy|^2 = G_xx G_yy, up to rounding,
    # for a record with no noise).
    from pneutdc_analysis.spectral import h1_from_spectra

    one = np.ones(2)
    frf = h1_from_spectra(
        np.arange(2.0),
        one,
        one,
        one * (1 + 1e-9) + 0j,
        averages=1,
        nperseg=2,
        noverlap=0,
        window='hann',
        sample_rate=2.0,
    )
    assert np.all(frf.coherence == 1.0)


def test_a_frequency_response_of_mismatched_shapes_is_refused_with_the_shapes():
    # Catches the shape check passing a 1-D array of the wrong length, and messages that
    # name the wrong number of points (or fail to be made) for a scalar axis.
    import dataclasses

    frf = FrequencyResponse.from_arrays(np.arange(3.0), np.ones(3) + 0j)
    with pytest.raises(ParameterError) as short:
        dataclasses.replace(frf, response=np.ones(2) + 0j)
    assert str(short.value) == (
        'FrequencyResponse.response must be 1-D with the 3 points of the frequency axis, '
        'got shape (2,)'
    )
    with pytest.raises(ParameterError) as scalar:
        dataclasses.replace(frf, frequency=np.float64(1.0))
    assert str(scalar.value) == (
        'FrequencyResponse.frequency must be 1-D with the 0 points of the frequency axis, '
        'got shape ()'
    )
    with pytest.raises(ParameterError) as cross:
        dataclasses.replace(frf, cross_psd=np.ones(2) + 0j)
    assert str(cross.value) == 'FrequencyResponse.cross_psd must have shape (3,), got (2,)'
