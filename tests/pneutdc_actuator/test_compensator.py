"""Pressure compensator (Section 3.2, Eq. 14-15, Table 2; decision D6)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneutdc_actuator.compensator import CompensatorConfig, PressureCompensator, ValveModel
from pneutdc_common.errors import ParameterError


def test_no_error_no_demand_gives_bias():
    comp = PressureCompensator()
    assert comp.step(0.0, 0.0) == 2.5


def test_feedforward_is_inverse_eq14():
    # G^-1(s) d = (d' + a d) / K with the backward-difference derivative.
    comp = PressureCompensator(CompensatorConfig(feedback=False))
    d = [0.0, 10.0, 20.0]
    out = [comp.step(v, 0.0) for v in d]
    assert out[2] - 2.5 == pytest.approx((10.0 / 1e-3 + 0.1045 * 20.0) / 2.718e4, rel=1e-12)


def test_pd_acts_on_sensor_volts_table2():
    # Decision D6: e in pressure-sensor volts (43 mV/kPa), Kp = 15, Kd = 0.1.
    comp = PressureCompensator(CompensatorConfig(feedforward=False))
    comp.step(0.0, 0.0)
    v = comp.step(0.0, -10.0)  # 10 Pa below desired -> e = 0.43 mV
    e = 4.3e-4
    assert v - 2.5 == pytest.approx(15 * e + 0.1 * e / 1e-3, rel=1e-12)
    pa = PressureCompensator(CompensatorConfig(feedforward=False, error_units='pascal'))
    assert pa.config.error_scale == 1.0


def test_saturation_clamps_and_counts():
    comp = PressureCompensator()
    assert comp.step(1e6, 0.0) == 5.0 and comp.saturated and comp.saturations == 1
    assert comp.step(-1e6, 0.0) == 0.0 and comp.saturations == 2


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_non_finite_input_never_reaches_the_valve(bad):
    comp = PressureCompensator()
    assert comp.step(bad, 0.0) == 2.5
    assert comp.step(0.0, bad) == 2.5
    assert comp.rejected == 2


def test_config_errors():
    with pytest.raises(ParameterError, match='error_units'):
        CompensatorConfig(error_units='psi')
    with pytest.raises(ParameterError, match='derivative_cutoff 600 Hz must be below Nyquist'):
        CompensatorConfig(derivative_cutoff=600.0)
    with pytest.raises(ParameterError, match='proportional_gain must be >= 0'):
        CompensatorConfig(proportional_gain=-1.0)


def test_valve_model_frequency_response():
    g = ValveModel()
    f = np.array([0.5, 15.0])
    expected = 2.718e4 / (2j * np.pi * f + 0.1045)
    assert np.allclose(g.frequency_response(f), expected)
