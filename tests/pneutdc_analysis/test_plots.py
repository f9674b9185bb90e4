"""Each plot function writes a real PNG file (pneutdc_analysis.plots)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pneutdc_analysis.octave import ThirdOctaveSpectrum
from pneutdc_analysis.plots import (
    plot_coherence,
    plot_frf,
    plot_third_octave,
    plot_time_history,
    plot_transmissibility,
)
from pneutdc_analysis.spectral import FirstOrderFit, FrequencyResponse, frf_h1
from pneutdc_common.errors import ParameterError
from pneutdc_plant.criteria import third_octave_bands

PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'
MIN_BYTES = 10_000


def _assert_png(path: Path) -> None:
    assert path.is_file()
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    assert len(data) > MIN_BYTES


def _passive() -> FrequencyResponse:
    """Analytic passive transmissibility (2.5 Hz, zeta 0.1) with a low-coherence start."""
    f = np.arange(0.0, 100.01, 0.2)
    wn, zeta = 2 * np.pi * 2.51, 0.10
    s = 2j * np.pi * f
    t = (2 * zeta * wn * s + wn**2) / (s**2 + 2 * zeta * wn * s + wn**2)
    coherence = np.clip(f / 1.4, 0.0, 1.0) * 0.98
    return FrequencyResponse.from_arrays(f, t, coherence)


def _measured() -> FrequencyResponse:
    rng = np.random.default_rng(0)
    x = rng.standard_normal(10_000)
    y = np.convolve(x, [0.5, 0.3, 0.2])[: x.size] + 0.05 * rng.standard_normal(x.size)
    return frf_h1(x, y, 1000.0, resolution=1.0)


def test_plot_transmissibility_writes_png(tmp_path):
    passive = _passive()
    active = FrequencyResponse.from_arrays(passive.frequency, passive.response * 0.1)
    f = np.geomspace(0.5, 100, 200)
    out = plot_transmissibility(
        {'passive': passive, 'TDC': active, 'measured': _measured()},
        tmp_path / 'sub' / 'transmissibility.png',
        analytic={'reference model': (f, 1 / (1 + 1j * f / 0.5) ** 2)},
        title='Fig. 14',
    )
    assert out == tmp_path / 'sub' / 'transmissibility.png'
    _assert_png(out)


def test_plot_coherence_writes_png(tmp_path):
    out = plot_coherence({'passive': _passive(), 'measured': _measured()}, tmp_path / 'c.png')
    _assert_png(out)


def test_plot_frf_writes_png_with_fit(tmp_path):
    f = np.arange(0.2, 20.0, 0.2)
    model = FirstOrderFit(2.718e4, 0.1045, 0.012, 0.0, 0.5, 15.0)
    frf = FrequencyResponse.from_arrays(f, model.response(f) * (1 + 0.01 * np.sin(f)))
    out = plot_frf(
        {'FRF_VP': frf},
        tmp_path / 'frf.png',
        fits={'FRF_VP': model},
        magnitude_label='|P/V| [Pa/V]',
        title='Fig. 8',
    )
    _assert_png(out)


def test_plot_third_octave_writes_png(tmp_path):
    centres, edges = third_octave_bands(1.0, 100.0)
    floor = ThirdOctaveSpectrum(centres, edges, 10e-6 / np.sqrt(centres))
    payload = ThirdOctaveSpectrum(centres, edges, 0.5e-6 / centres)
    out = plot_third_octave({'floor': floor, 'payload': payload}, str(tmp_path / 'oct.png'))
    assert isinstance(out, Path)
    _assert_png(out)


def test_plot_time_history_writes_png_with_zoom_and_markers(tmp_path):
    t = np.arange(0.0, 60.0, 0.01)
    rng = np.random.default_rng(1)
    payload = np.where(t < 50.0, np.sin(2 * np.pi * 3 * t), 0.05 * rng.standard_normal(t.size))
    out = plot_time_history(
        t,
        {'payload': payload, 'base': 0.3 * rng.standard_normal(t.size)},
        tmp_path / 'th.png',
        markers={'TDC on': 50.0},
        zoom=(48.0, 54.0),
        title='Fig. 18',
    )
    _assert_png(out)
    _assert_png(plot_time_history(t, {'payload': payload}, tmp_path / 'th2.png'))


def test_plot_arguments_are_checked(tmp_path):
    with pytest.raises(ParameterError, match='empty'):
        plot_transmissibility({}, tmp_path / 'x.png')
    with pytest.raises(ParameterError, match='shape'):
        plot_time_history(np.arange(10.0), {'a': np.zeros(9)}, tmp_path / 'x.png')
    with pytest.raises(ParameterError, match='zoom'):
        plot_time_history(np.arange(10.0), {'a': np.zeros(10)}, tmp_path / 'x.png', zoom=(5, 1))
    assert not (tmp_path / 'x.png').exists()
