"""MIMO H1 and multiple coherence."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from pneutdc_analysis.mimo import mimo_h1, row_errors
from pneutdc_analysis.spectral import frf_h1
from pneutdc_common.errors import RecordError

FS = 1000.0


def _system(n=120_000, noise=0.0, seed=0):
    """Two correlated white inputs through known short FIR paths to two outputs."""
    rng = np.random.default_rng(seed)
    u = rng.standard_normal((n, 2))
    x = np.column_stack([u[:, 0], 0.8 * u[:, 0] + 0.6 * u[:, 1]])  # correlated inputs
    paths = {(0, 0): [1.0, 0.5, -0.25], (0, 1): [-2.0], (1, 1): [0.5, 0.25]}
    y = np.zeros((n, 2))
    for (i, j), taps in paths.items():
        y[:, i] += signal.lfilter(taps, [1.0], x[:, j])
    y += noise * rng.standard_normal(y.shape)
    return x, y, paths


def _truth(paths, f):
    z = np.exp(-2j * np.pi * f / FS)
    true = np.zeros((f.size, 2, 2), dtype=complex)
    for (i, j), taps in paths.items():
        true[:, i, j] = sum(t * z**k for k, t in enumerate(taps))
    return true


def test_mimo_h1_separates_correlated_inputs_where_single_input_h1_cannot():
    x, y, paths = _system()
    h = mimo_h1(x, y, FS, resolution=1.0)
    true = _truth(paths, h.frequency)
    band = (h.frequency > 0.5) & (h.frequency < 400.0)
    # the window's leakage of the short paths is all that is left (two taps of 1000)
    np.testing.assert_allclose(h.response[band], true[band], atol=0.01)
    assert h.multiple_coherence[band].min() > 0.999
    assert row_errors(h, true, band=(1.0, 400.0))['max_relative_error'] < 0.01
    # one input at a time lumps the other, correlated input into its path
    siso = frf_h1(x[:, 0], y[:, 0], FS, resolution=1.0)
    assert np.abs(siso.response[band] - true[band, 0, 0]).min() > 1.0


def test_multiple_coherence_is_the_share_of_output_power_the_inputs_explain():
    x, y, paths = _system(noise=1.0)
    h = mimo_h1(x, y, FS, resolution=2.0)
    band = (h.frequency > 1.0) & (h.frequency < 400.0)
    true = _truth(paths, h.frequency[band])
    inputs = np.array([[1.0, 0.8], [0.8, 1.0]])  # covariance of the white inputs
    for i in range(2):
        signal_power = np.einsum('fj,jk,fk->f', true[:, i].conj(), inputs, true[:, i]).real
        expected = signal_power / (signal_power + 1.0)  # unit white noise on the output
        measured = h.multiple_coherence[band, i]
        assert abs(measured.mean() - expected.mean()) < 0.01  # 199 bins of ~0.04 scatter
        np.testing.assert_allclose(measured, expected, atol=0.15)
    # with one input it is the ordinary coherence of frf_h1
    one = mimo_h1(x[:, :1], y[:, :1], FS, resolution=2.0)
    siso = frf_h1(x[:, 0], y[:, 0], FS, resolution=2.0)
    np.testing.assert_allclose(one.multiple_coherence[1:, 0], siso.coherence[1:], rtol=1e-9)
    np.testing.assert_allclose(one.response[1:, 0, 0], siso.response[1:], rtol=1e-9)
    element = h.element(0, 1)
    np.testing.assert_array_equal(element.coherence, h.multiple_coherence[:, 0])
    assert element.averages == h.averages


def test_records_too_short_for_the_number_of_inputs_are_refused():
    x, y, _ = _system(n=3000)
    with pytest.raises(RecordError, match='3 inputs need at least 3 averages, it gives 2'):
        mimo_h1(np.column_stack([x, x[:, 0]]), y, FS, resolution=0.5)
    with pytest.raises(RecordError, match='same length'):
        mimo_h1(x, y[:-1], FS)
    bad = x.copy()
    bad[7, 1] = np.nan
    with pytest.raises(RecordError, match='channel 1 has a non-finite value at sample 7'):
        mimo_h1(bad, y, FS)
