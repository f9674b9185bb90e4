"""One-third octave band velocity and vibration-criterion checks (pneutdc_analysis.octave)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pneutdc_analysis.octave import (
    ThirdOctaveSpectrum,
    classify,
    criterion_met,
    third_octave_velocity,
)
from pneutdc_common.errors import ParameterError, RecordError
from pneutdc_plant.criteria import criterion, third_octave_bands

FS = 1000.0


def _sine_acceleration(f0: float, v_rms: float, n: int) -> np.ndarray:
    """Acceleration of a velocity sine with rms v_rms [m/s] at f0 [Hz]."""
    t = np.arange(n) / FS
    return v_rms * math.sqrt(2) * 2 * np.pi * f0 * np.cos(2 * np.pi * f0 * t + 0.3)


def test_sine_gives_its_rms_in_its_band_and_nothing_far_away():
    v_rms = 20e-6
    spec = third_octave_velocity(_sine_acceleration(5.0, v_rms, 120_000), FS)
    i = int(np.argmin(np.abs(spec.centres - 5.0)))
    assert spec.velocity[i] == pytest.approx(v_rms, rel=0.02)
    far = np.abs(np.arange(spec.centres.size) - i) >= 2
    assert np.all(spec.velocity[far] < 1e-3 * v_rms)
    assert spec.total_rms == pytest.approx(v_rms, rel=0.02)


def test_band_limited_white_velocity_sums_to_total_rms():
    n = 120_000
    rng = np.random.default_rng(3)
    spectrum = np.fft.rfft(rng.standard_normal(n))
    freq = np.fft.rfftfreq(n, 1 / FS)
    spectrum[(freq < 1.5) | (freq > 60.0)] = 0.0
    velocity = np.fft.irfft(spectrum, n)
    acceleration = np.fft.irfft(spectrum * 2j * np.pi * freq, n)  # exact derivative
    spec = third_octave_velocity(acceleration, FS, 1.0, 100.0)
    assert np.sum(spec.velocity**2) == pytest.approx(np.mean(velocity**2), rel=0.03)


def test_default_resolution_gives_four_bins_in_the_lowest_band():
    spec = third_octave_velocity(_sine_acceleration(5.0, 1e-6, 60_000), FS, 1.0, 100.0)
    width = spec.edges[0, 1] - spec.edges[0, 0]
    assert width / spec.resolution >= 4
    assert width / spec.resolution < 4.01


def test_record_too_short_for_lowest_band_names_needed_length():
    _, edges = third_octave_bands(1.0, 100.0)
    needed = math.ceil(4 * FS / (edges[0, 1] - edges[0, 0]))
    with pytest.raises(RecordError, match=f'{needed} samples'):
        third_octave_velocity(np.zeros(needed - 1), FS)
    # The same record is enough once the lowest band is 2 Hz.
    third_octave_velocity(np.zeros(needed - 1), FS, low=2.0)
    with pytest.raises(RecordError, match='20000 samples'):
        third_octave_velocity(np.zeros(10_000), FS, low=2.0, resolution=0.05)


def test_bad_records_and_arguments():
    acc = np.zeros(30_000)
    acc[4321] = np.nan
    with pytest.raises(RecordError, match='sample 4321'):
        third_octave_velocity(acc, FS)
    with pytest.raises(ParameterError, match='Nyquist'):
        third_octave_velocity(np.zeros(30_000), 150.0, 1.0, 100.0)
    with pytest.raises(ParameterError, match='coarser'):
        third_octave_velocity(np.zeros(30_000), FS, resolution=0.5)


def _at_criterion(name: str) -> ThirdOctaveSpectrum:
    centres, edges = third_octave_bands(1.0, 100.0)
    level = np.asarray(criterion(name).level(centres))
    # Bands where the criterion is undefined (100 Hz) carry a large level that must be ignored.
    velocity = np.where(np.isfinite(level), level, 1e-3)
    return ThirdOctaveSpectrum(centres, edges, velocity)


def test_classify_spectrum_exactly_at_vc_c():
    spec = _at_criterion('VC-C')
    assert criterion_met(spec, 'VC-C')
    assert not criterion_met(spec, 'VC-D')
    assert criterion_met(spec, 'VC-A')
    assert classify(spec) == 'VC-C'


def test_classify_none_and_most_stringent():
    centres, edges = third_octave_bands(1.0, 80.0)
    loud = ThirdOctaveSpectrum(centres, edges, np.full(centres.size, 1e-2))
    assert classify(loud) is None
    quiet = ThirdOctaveSpectrum(centres, edges, np.full(centres.size, 1e-9))
    assert classify(quiet) == 'VC-M'
    # Vibration below 4 Hz fails VC-C but not VC-A/VC-B (defined from 4 Hz).
    low_heavy = np.where(centres < 3.5, 100e-6, 1e-6)
    assert classify(ThirdOctaveSpectrum(centres, edges, low_heavy)) == 'VC-B'


def test_criterion_met_without_defined_band_raises():
    centres, edges = third_octave_bands(125.0, 200.0)
    spec = ThirdOctaveSpectrum(centres, edges, np.zeros(centres.size))
    with pytest.raises(RecordError, match='VC-C'):
        criterion_met(spec, 'VC-C')
    assert classify(spec) is None
    with pytest.raises(ParameterError):
        criterion_met(_at_criterion('VC-C'), 'VC-Z')


def test_to_dict_is_json_serialisable():
    spec = third_octave_velocity(_sine_acceleration(10.0, 1e-6, 60_000), FS, 1.0, 20.0)
    data = json.loads(json.dumps(spec.to_dict()))
    assert data['centres'] == pytest.approx(spec.centres.tolist())
    assert len(data['edges']) == spec.centres.size and len(data['edges'][0]) == 2
    assert data['velocity'] == pytest.approx(spec.velocity.tolist())
    assert data['units']['velocity'] == 'm/s'


def test_fractional_bin_weighting_integrates_flat_density_exactly():
    from pneutdc_analysis.octave import _band_power

    _, edges = third_octave_bands(1.0, 100.0)
    df = 1000.0 / 17_271  # bins that do not line up with any band edge
    frequency = np.arange(0.0, 500.0, df)
    power = _band_power(frequency, np.ones(frequency.size), df, edges)
    # A flat density of 1 /Hz integrates to the band width, however the edges cut the bins.
    np.testing.assert_allclose(power, edges[:, 1] - edges[:, 0], rtol=1e-10)
