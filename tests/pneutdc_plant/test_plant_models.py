"""Plant cores: Table 1, the isolator (Eq. 2/3), valve (Eq. 14), sensors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneutdc_common.calibration import (
    ACCELEROMETER_SENSITIVITY,
    accelerometer_calibration,
    pressure_calibration,
)
from pneutdc_common.errors import ParameterError
from pneutdc_plant.actuator import IdealPressureActuator, ValveActuator, ValveParameters
from pneutdc_plant.isolator import Isolator, discretise
from pneutdc_plant.parameters import PAPER_GAIN_BOUND, IsolatorParameters
from pneutdc_plant.sensors import SensorModel


def test_table1_derived_values_match_eq1_and_table1(table1):
    # Table 1 and Eq. (1): k_s = kappa P0 Ap^2 / V = 10 462 N/m, f_n = 2.51 Hz, zeta = 0.10
    assert table1.chamber_stiffness == pytest.approx(10462.17, rel=1e-5)
    assert table1.stiffness == pytest.approx(10462.17 + 11200.0, rel=1e-6)
    assert table1.natural_frequency == pytest.approx(2.511, abs=5e-4)
    assert table1.damping_ratio == pytest.approx(0.1045, abs=5e-4)


def test_gain_bound_is_computed_not_the_papers_39714(table1):
    # Decision D1: m/Ap from Table 1 is 34 551, the paper prints 39 714.
    assert table1.mass_per_area == pytest.approx(87.0 / 2.518e-3, rel=1e-12)
    assert round(table1.mass_per_area) == 34551
    assert abs(table1.mass_per_area - PAPER_GAIN_BOUND) > 5000


def test_bad_plant_parameter_names_value_and_unit():
    with pytest.raises(ParameterError, match=r'payload_mass must be > 0 kg, got -1.0'):
        IsolatorParameters(payload_mass=-1.0)
    with pytest.raises(ParameterError, match='piston_area must be finite'):
        IsolatorParameters(piston_area=float('nan'))


def _discrete_transmissibility(params, interp, freq):
    d = discretise(params, 1e-3, interp)
    out = []
    for f in freq:
        z = np.exp(2j * np.pi * f * 1e-3)
        g = sum(d.base_gain[:, j] * z ** (j - d.behind) for j in range(d.base_gain.shape[1]))
        s = np.linalg.solve(z * np.eye(2) - d.phi, g)
        out.append(
            -params.stiffness / params.payload_mass * s[0]
            - params.diaphragm_damping / params.payload_mass * s[1]
        )
    return np.array(out)


@pytest.mark.parametrize(
    ('interp', 'max_error_100hz'),
    [('cubic', 0.0025), ('linear', 0.034), ('zoh', 0.017)],
)
def test_isolator_discretisation_error_to_100hz(table1, interp, max_error_100hz):
    # Issue 2: the isolator must be accurate to 100 Hz; the module docstring quotes these errors.
    freq = np.array([1.0, 2.5, 10.0, 50.0, 80.0, 100.0])
    sampled = _discrete_transmissibility(table1, interp, freq)
    err = np.abs(np.abs(sampled / table1.transmissibility(freq)) - 1.0)
    assert err[-1] == pytest.approx(max_error_100hz, rel=0.15)
    if interp == 'cubic':
        assert err.max() < 0.0025
        phase = np.angle(sampled / table1.transmissibility(freq), deg=True)
        assert np.abs(phase).max() < 0.01


def test_isolator_static_deflection_under_constant_pressure(table1):
    # Eq. (2) at rest: k z = Ap p, so 100 Pa lifts the payload by Ap*100/k.
    iso = Isolator(table1, 1000.0)
    for _ in range(20000):
        iso.advance((0.0, 0.0, 0.0, 0.0), 100.0, 100.0)
    assert iso.relative_displacement == pytest.approx(
        table1.piston_area * 100.0 / table1.stiffness, rel=1e-6
    )
    assert iso.payload_accel(100.0) == pytest.approx(0.0, abs=1e-9)


def test_isolator_constant_base_acceleration_gives_static_sag(table1):
    # m z'' + c z' + k z = -m a_b: a constant 0.1 m/s^2 gives z = -m a_b / k.
    iso = Isolator(table1, 1000.0)
    for _ in range(20000):
        iso.advance((0.1, 0.1, 0.1, 0.1), 0.0, 0.0)
    assert iso.relative_displacement == pytest.approx(-87.0 * 0.1 / table1.stiffness, rel=1e-6)


def test_valve_step_response_matches_eq14_with_transport_delay():
    # Eq. (14): P/V = K/(s + a); a held 0.1 V step gives K/a (1 - e^{-a t}) after the delay.
    params = ValveParameters(transport_delay=0.012)
    valve = ValveActuator(params, 1000.0)
    pressures = []
    for _ in range(3000):
        pressures.append(valve.advance(params.bias_voltage + 0.1)[1])
    p = np.array(pressures)
    assert np.all(p[:11] == 0.0) and p[12] > 0.0
    t = (np.arange(1, 3001) - 12) / 1000.0
    expected = np.where(t > 0, params.gain / params.pole * 0.1 * (1 - np.exp(-params.pole * t)), 0)
    assert np.allclose(p, expected, rtol=1e-9, atol=1e-9)


def test_valve_clamps_to_0_5_volts_and_counts_and_nan_is_bias():
    valve = ValveActuator(ValveParameters(transport_delay=0.0), 1000.0)
    valve.advance(7.0)
    assert valve.last_voltage == 5.0 and valve.saturations == 1
    valve.advance(-1.0)
    assert valve.last_voltage == 0.0 and valve.saturations == 2
    valve.advance(float('nan'))
    assert valve.last_voltage == 2.5 and valve.saturations == 3


def test_valve_amplitude_dependence_changes_gain():
    # Optional amplitude dependence (paper Fig. 7): exponent 0 is the linear valve.
    lin = ValveActuator(ValveParameters(transport_delay=0.0), 1000.0)
    amp = ValveActuator(
        ValveParameters(transport_delay=0.0, amplitude_exponent=-0.5, amplitude_reference=10.0),
        1000.0,
    )
    for _ in range(2000):
        lin.advance(2.6)
        amp.advance(2.6)
    assert amp.pressure < lin.pressure * 0.9


def test_valve_parameters_refuse_bias_outside_range():
    with pytest.raises(ParameterError, match=r'bias_voltage must be in \[0.0, 5.0\] V, got 6.0'):
        ValveParameters(bias_voltage=6.0)


def test_ideal_actuator_holds_the_command():
    act = IdealPressureActuator()
    assert act.advance(3.0) == (3.0, 3.0)
    assert act.advance(float('inf')) == (0.0, 0.0)


def test_calibrations_are_the_papers_sensors():
    # Section 3.1: 10 V/g accelerometers, 43 mV/kPa pressure sensor.
    acc = accelerometer_calibration()
    assert acc.to_volts(9.80665) == pytest.approx(10.0, rel=1e-12)
    assert ACCELEROMETER_SENSITIVITY == pytest.approx(10.0 / 9.80665)
    pres = pressure_calibration(offset=100.0, sign=-1)
    assert pres.to_volts(1100.0) == pytest.approx(-0.043)
    assert pres.to_si(pres.to_volts(1234.5)) == pytest.approx(1234.5)
    assert pres.in_range(4.9) and not pres.in_range(5.1) and not pres.in_range(float('nan'))
    with pytest.raises(ParameterError, match='sign must be'):
        pressure_calibration(sign=2)


def test_sensor_noise_is_seeded_and_has_its_rms():
    a = SensorModel(noise_rms=1e-3, offset=0.5, seed=7)
    b = SensorModel(noise_rms=1e-3, offset=0.5, seed=7)
    xa = np.array([a.measure(0.0) for _ in range(20000)])
    xb = np.array([b.measure(0.0) for _ in range(20000)])
    assert np.array_equal(xa, xb)
    assert xa.mean() == pytest.approx(0.5, abs=5e-5)
    assert xa.std() == pytest.approx(1e-3, rel=0.03)
    assert not math.isnan(xa.sum())
