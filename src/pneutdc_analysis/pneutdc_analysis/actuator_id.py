"""Simulated actuator experiments of Section 3.2: FRF_VP and the Eq. (14) fit, FRF_DP.

* :func:`identify_valve` drives the simulated valve with a random voltage about its bias
  (Fig. 6-8) and fits G(s) = K e^{-s tau} / (s + a) to FRF_VP = G_VP / G_VV (Eq. 13-14);
* :func:`pressure_tracking` drives the compensator with a random desired pressure (up to
  15 Hz, 1.6 / 8 / 80 Pa rms) and measures FRF_DP = G_DP / G_DD (Eq. 16), its delay from
  the phase slope (Eq. 17) and its phase error at low frequency (Fig. 10-12).

Both use the same valve, sensor and compensator objects as the closed loop, and the same
command latency.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pneutdc_actuator.compensator import PressureCompensator
from pneutdc_actuator.config import compensator_config
from pneutdc_analysis import spectral
from pneutdc_plant.actuator import ValveActuator
from pneutdc_plant.config import build_valve
from pneutdc_plant.ground import random_signal
from pneutdc_plant.sensors import SensorModel

__all__ = ['TrackingResult', 'ValveIdentification', 'identify_valve', 'pressure_tracking']


@dataclass(frozen=True)
class ValveIdentification:
    """FRF_VP of the simulated valve and its Eq. (14) fit."""

    frf: spectral.FrequencyResponse
    fit: spectral.FirstOrderFit
    voltage_rms: float
    pressure_rms: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary."""
        return {
            'gain': self.fit.gain,
            'pole': self.fit.pole,
            'delay': self.fit.delay,
            'fit_band': [self.fit.low, self.fit.high],
            'fit_rms_error': self.fit.rms_error,
            'voltage_rms': self.voltage_rms,
            'pressure_rms': self.pressure_rms,
            'averages': self.frf.averages,
            'resolution': self.frf.resolution,
            'paper': {'gain': 2.718e4, 'pole': 0.1045, 'source': 'Eq. (14)'},
        }


@dataclass(frozen=True)
class TrackingResult:
    """FRF_DP of the compensated actuator at one desired-pressure level."""

    frf: spectral.FrequencyResponse
    desired_rms: float
    delay: float
    low_frequency_phase_error: float
    feedforward: bool
    feedback: bool

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary."""
        return {
            'desired_rms': self.desired_rms,
            'feedforward': self.feedforward,
            'feedback': self.feedback,
            'delay_from_phase_slope': self.delay,
            'mean_abs_phase_error_0.5-2Hz_deg': self.low_frequency_phase_error,
            'gain_at_5Hz': float(np.interp(5.0, self.frf.frequency, self.frf.magnitude)),
            'min_coherence_0.5-15Hz': spectral.min_coherence(self.frf, 0.5, 15.0),
        }


def identify_valve(
    plant_values: Mapping[str, Any],
    duration: float = 400.0,
    voltage_rms: float = 3.13e-2,
    band: tuple[float, float] = (0.05, 50.0),
    seed: int = 0,
    resolution: float = 0.05,
    fit_band: tuple[float, float] = (0.5, 15.0),
) -> ValveIdentification:
    """Random voltage into the valve, FRF_VP (Eq. 13) and the first-order fit (Eq. 14).

    Parameters
    ----------
    plant_values : mapping
        ``plant_sim`` parameter values (valve and pressure-sensor noise are used).
    duration : float
        Record length [s].
    voltage_rms : float
        rms of the random voltage about the bias [V] (paper Fig. 8: 3.13e-2 V).
    band : (float, float)
        Band of the random voltage [Hz].
    seed : int
        Seed of the voltage and the sensor noise.
    resolution : float
        Frequency resolution of FRF_VP [Hz].
    fit_band : (float, float)
        Band of the Eq. (14) fit [Hz] (paper: 0.5-15 Hz).
    """
    fs = plant_values['sample_rate']
    params = build_valve(plant_values)
    valve = ValveActuator(params, fs)
    sensor = SensorModel(plant_values['pressure_noise'], 0.0, seed + 1)
    volts = random_signal(duration, voltage_rms, band, seed, fs)
    latency = int(plant_values['command_latency'])
    pending = deque([0.0] * latency)
    pressure = np.empty(volts.size)
    bias = params.bias_voltage
    for i, v in enumerate(volts.tolist()):
        pressure[i] = sensor.measure(valve.pressure)
        pending.append(v)
        valve.advance(bias + pending.popleft())
    # 2/3 overlap: the pole a (9.6 s time constant) scatters 1.3 % at 1/2 overlap, 0.5 % at 2/3
    frf = spectral.frf_h1(volts, pressure, fs, resolution=resolution, overlap=2 / 3)
    fit = spectral.fit_first_order(frf, *fit_band)
    return ValveIdentification(frf, fit, voltage_rms, float(np.std(pressure)))


def pressure_tracking(
    values: Mapping[str, Mapping[str, Any]],
    desired_rms: float,
    duration: float = 200.0,
    band: tuple[float, float] = (0.1, 15.0),
    seed: int = 0,
    feedforward: bool = True,
    feedback: bool = True,
    resolution: float = 0.2,
    delay_band: tuple[float, float] = (2.0, 15.0),
) -> TrackingResult:
    """Random desired pressure through compensator and valve: FRF_DP (Eq. 16), Eq. (17).

    Parameters
    ----------
    values : mapping
        Graph parameter values (``plant_sim`` and ``actuator_compensator`` are used).
    desired_rms : float
        rms of the desired dynamic pressure [Pa] (paper: 1.6, 8 and 80 Pa).
    duration, band, seed, resolution
        Record length [s], band of the random desired pressure [Hz], seed, FRF resolution.
    feedforward, feedback : bool
        Compensator paths in use (Fig. 12 compares feedforward alone with both).
    delay_band : (float, float)
        Band of the phase-slope delay estimate (Eq. 17) [Hz].
    """
    plant_values = values['plant_sim']
    fs = plant_values['sample_rate']
    valve = ValveActuator(build_valve(plant_values), fs)
    sensor = SensorModel(plant_values['pressure_noise'], 0.0, seed + 1)
    comp_values = dict(values['actuator_compensator'], feedforward=feedforward, feedback=feedback)
    comp = PressureCompensator(compensator_config(comp_values))
    desired = random_signal(duration, desired_rms, band, seed, fs)
    latency = int(plant_values['command_latency'])
    pending = deque([comp.config.bias_voltage] * latency)
    measured = np.empty(desired.size)
    for i, d in enumerate(desired.tolist()):
        p = sensor.measure(valve.pressure)
        measured[i] = p
        pending.append(comp.step(d, p))
        valve.advance(pending.popleft())
    frf = spectral.frf_h1(desired, measured, fs, resolution=resolution)
    delay = spectral.delay_from_phase(frf, *delay_band)
    low = frf.band(0.5, 2.0)
    phase_error = float(np.degrees(np.mean(np.abs(frf.phase()[low]))))
    return TrackingResult(frf, desired_rms, delay, phase_error, feedforward, feedback)
