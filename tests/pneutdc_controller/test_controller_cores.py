"""Controller cores: the estimator (Section 3.1, Eq. 12) and TDC (Eqs. 8-10)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneutdc_common.errors import ParameterError
from pneutdc_controller.estimator import EstimatorConfig, StateEstimator
from pneutdc_controller.tdc import TdcConfig, TimeDelayController

FS = 1000.0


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


def test_estimator_cutoff_at_nyquist_is_refused():
    with pytest.raises(ParameterError, match='Nyquist'):
        EstimatorConfig(lowpass_cutoff=500.0)


def test_estimator_filters_pressure_like_acceleration_by_default():
    # Decision D4: the (acceleration, pressure) pair gets the same filter.
    est = StateEstimator(EstimatorConfig())
    raw = StateEstimator(EstimatorConfig(filter_pressure=False))
    x = np.sin(2 * np.pi * 30 * np.arange(200) / FS)
    for v in x:
        e = est.step(v, v)
        r = raw.step(v, v)
    assert e.accel == e.pressure
    assert r.pressure == x[-1] and r.accel != x[-1]


def test_tdc_config_validation_names_the_bound():
    # Eq. (10) and decision D1: b in (0, 2 m/Ap), warning above m/Ap, L >= 1, fm > 0, zeta >= 0.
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


def test_every_trip_goes_through_one_latch_until_enable():
    """Divergence found by the core and a stale input found by the node share one record."""
    t = [0.0]
    tdc = TimeDelayController(TdcConfig(ramp_time=0.0, divergence_time=0.01), clock=lambda: t[0])
    tdc.enable()
    for k in range(20):  # the payload shaking at 10x divergence_accel
        t[0] = k * 1e-3
        tdc.step(0.0, 0.0, 1.0, 0.0)
    assert tdc.fault.startswith('divergence') and not tdc.enabled and tdc.blend == 0.0
    first = tdc.latch.last
    tdc.trip('payload/state_estimate stale', stamp_ns=5)
    assert tdc.fault == first.reason and len(tdc.latch.trips) == 1  # the first cause stays
    tdc.enable()
    assert tdc.fault is None and tdc.enabled
    tdc.trip('payload/state_estimate stale', stamp_ns=5)
    assert [x.reason for x in tdc.latch.trips][-1] == 'payload/state_estimate stale'
    assert tdc.latch.last.stamp_ns == 5 and not tdc.enabled
