"""Parameters of the ``actuator_compensator`` node and the compensator config built from them."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pneutdc_actuator.compensator import ERROR_UNITS, CompensatorConfig
from pneutdc_common.conventions import PRESSURE_PARAMETERS, STAMP_PARAMETERS
from pneutdc_common.paramspec import ParamSpec
from pneutdc_common.shared import MANAGED_PARAMETERS

__all__ = ['COMPENSATOR_NODE_PARAMETERS', 'COMPENSATOR_PARAMETERS', 'compensator_config']

S = ParamSpec
_C = CompensatorConfig()

#: Parameters of the pressure compensator (Section 3.2, Table 2).
COMPENSATOR_PARAMETERS: tuple[ParamSpec, ...] = (
    S(
        'model_gain',
        _C.model_gain,
        'K of the valve model G(s) = K/(s+a), Eq. (14)',
        'Pa/(V s)',
        1.0,
        1e9,
    ),
    S('model_pole', _C.model_pole, 'a of the valve model, Eq. (14)', 'rad/s', 0.0, 1e4),
    S(
        'proportional_gain',
        _C.proportional_gain,
        'Kp of the PD feedback, Table 2',
        'V/V',
        0.0,
        1e6,
    ),
    S('derivative_gain', _C.derivative_gain, 'Kd of the PD feedback, Table 2', 'V s/V', 0.0, 1e4),
    S(
        'error_units',
        _C.error_units,
        'units of the pressure error the PD gains act on',
        choices=ERROR_UNITS,
    ),
    S(
        'sensor_sensitivity',
        _C.sensor_sensitivity,
        'pressure sensor sensitivity (43 mV/kPa)',
        'V/Pa',
        1e-9,
        1.0,
    ),
    S(
        'derivative_cutoff',
        _C.derivative_cutoff,
        'corner of the realisable derivatives (0: backward difference); below Nyquist',
        'Hz',
        0.0,
        1e4,
    ),
    S(
        'bias_voltage',
        _C.bias_voltage,
        'valve voltage that holds P0 (the passive command)',
        'V',
        -10.0,
        10.0,
    ),
    S(
        'bias_step_limit',
        0.05,
        'largest live change of bias_voltage (and none while the valve is driven): the bias '
        "is the valve's hold voltage, a property of the rig",
        'V',
        0.0,
        1.0,
    ),
    S(
        'hold_drift_band',
        5000.0,
        'with the valve at bias, a chamber pressure moving further than this from P0 within '
        'hold_drift_time is an ERROR naming the drift and the bias (0: off)',
        'Pa',
        0.0,
        1e6,
    ),
    S(
        'hold_drift_time',
        5.0,
        'the window of hold_drift_band',
        's',
        0.1,
        600.0,
    ),
    S(
        'min_voltage',
        _C.min_voltage,
        'valve range, low end (commands are clamped)',
        'V',
        -10.0,
        10.0,
    ),
    S('max_voltage', _C.max_voltage, 'valve range, high end', 'V', -10.0, 10.0),
    S('feedforward', _C.feedforward, 'use the inverse-model feedforward'),
    S('feedback', _C.feedback, 'use the PD feedback'),
    S(
        'saturation_time',
        _C.saturation_time,
        'valve clamped in more than half of the samples over this time: trip to bias; 0 = off',
        's',
        0.0,
        10.0,
    ),
    S(
        'stale_samples',
        5,
        'a desired pressure older than this many samples (by stamp, against the measured '
        'pressure) trips the valve to bias',
        'samples',
        1.0,
        1000.0,
        read_only=True,
    ),
    S(
        'stale_time',
        0.05,
        'a desired pressure more than stale_samples behind is stale once pressure samples '
        'have kept arriving this long without a demand (a pause of the whole machine does '
        'not count)',
        's',
        0.0,
        10.0,
        read_only=True,
    ),
    S(
        'input_timeout',
        0.5,
        'no chamber pressure for this long (wall clock, once running): trip, valve to bias',
        's',
        0.001,
        60.0,
        read_only=True,
    ),
    S(
        'pressure_range',
        1.16e5,
        'largest accepted |dynamic chamber pressure| or |desired pressure| at the node '
        'boundary; beyond it a sample is rejected',
        'Pa',
        1e-3,
        1e7,
        read_only=True,
    ),
)


#: Everything the ``actuator_compensator`` node declares besides the shared parameters.
COMPENSATOR_NODE_PARAMETERS: tuple[ParamSpec, ...] = (
    COMPENSATOR_PARAMETERS + PRESSURE_PARAMETERS + STAMP_PARAMETERS + MANAGED_PARAMETERS
)


def compensator_config(values: Mapping[str, Any]) -> CompensatorConfig:
    """CompensatorConfig from parameter values (plus ``sample_rate`` from the shared section)."""
    return CompensatorConfig(
        sample_rate=values['sample_rate'],
        model_gain=values['model_gain'],
        model_pole=values['model_pole'],
        proportional_gain=values['proportional_gain'],
        derivative_gain=values['derivative_gain'],
        error_units=values['error_units'],
        sensor_sensitivity=values['sensor_sensitivity'],
        derivative_cutoff=values['derivative_cutoff'],
        bias_voltage=values['bias_voltage'],
        min_voltage=values['min_voltage'],
        max_voltage=values['max_voltage'],
        feedforward=values['feedforward'],
        feedback=values['feedback'],
        saturation_time=values['saturation_time'],
    )
