"""Parameters of the ``state_estimator`` and ``tdc_controller`` nodes and their core configs.

One declaration per parameter (:class:`~pneutdc_common.paramspec.ParamSpec`), mirrored by
``config/pneutdc.yaml``; :func:`estimator_config` and :func:`tdc_config` build the frozen
configs (which check the cross-parameter rules) for the nodes and the offline simulator alike.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pneutdc_common.conventions import ACCEL_PARAMETERS, PRESSURE_PARAMETERS, STAMP_PARAMETERS
from pneutdc_common.filters import INTEGRATOR_METHODS
from pneutdc_common.paramspec import ParamSpec
from pneutdc_common.shared import MANAGED_PARAMETERS
from pneutdc_controller.estimator import EstimatorConfig
from pneutdc_controller.tdc import DELAYED_INPUTS, TdcConfig

__all__ = [
    'ESTIMATOR_NODE_PARAMETERS',
    'ESTIMATOR_PARAMETERS',
    'TDC_NODE_PARAMETERS',
    'TDC_PARAMETERS',
    'estimator_config',
    'tdc_config',
]

S = ParamSpec
_E = EstimatorConfig()
_T = TdcConfig()

#: Parameters of the state estimator (Section 3.1).
ESTIMATOR_PARAMETERS: tuple[ParamSpec, ...] = (
    S(
        'lowpass_cutoff',
        _E.lowpass_cutoff,
        '2nd-order Butterworth cut-off on the acceleration '
        '(and pressure); 0 disables; below Nyquist',
        'Hz',
        0.0,
        1e4,
        read_only=True,
    ),
    S('lowpass_order', _E.lowpass_order, 'Butterworth order', '', 1.0, 8.0, read_only=True),
    S(
        'integrator_corner',
        _E.integrator_corner,
        'a/2pi of the modified integrator 1/(s+a), Eq. (12); 0 = ideal integrator',
        'Hz',
        0.0,
        100.0,
        read_only=True,
    ),
    S(
        'integrator_method',
        _E.integrator_method,
        'discretisation of the integrators',
        choices=INTEGRATOR_METHODS,
        read_only=True,
    ),
    S(
        'filter_pressure',
        _E.filter_pressure,
        'apply the same low-pass to the chamber pressure so '
        'the delayed (acceleration, pressure) pair stays consistent',
        read_only=True,
    ),
    S(
        'stale_samples',
        5,
        'a channel missing for more than this many samples is stale: the estimate is no '
        'longer published (downstream goes safe) and diagnostics say which topic',
        'samples',
        1.0,
        1000.0,
        read_only=True,
    ),
    S(
        'stale_time',
        0.05,
        'a channel more than stale_samples behind is stale once the other channel has kept '
        'arriving this long without it (a pause of the whole machine does not count)',
        's',
        0.0,
        10.0,
        read_only=True,
    ),
    S(
        'input_timeout',
        0.5,
        'no input at all for this long (wall clock, once running): diagnostics ERROR',
        's',
        0.001,
        60.0,
        read_only=True,
    ),
    S(
        'accel_range',
        4.9,
        'largest accepted |payload acceleration|; beyond it a sample is rejected '
        '(PCB 393B05: +/-0.5 g)',
        'm/s^2',
        1e-6,
        1e4,
        read_only=True,
    ),
    S(
        'pressure_range',
        1.16e5,
        'largest accepted |dynamic chamber pressure|; beyond it a sample is rejected '
        '(PCB 106B at 43 mV/kPa: +/-5 V = +/-116 kPa)',
        'Pa',
        1e-3,
        1e7,
        read_only=True,
    ),
)

#: Parameters of the time delay controller (Eqs. 8-10).
TDC_PARAMETERS: tuple[ParamSpec, ...] = (
    S(
        'gain',
        _T.gain,
        'b, TDC gain (second element of Bc+); stable range (0, 2 m/Ap), warning above m/Ap',
        'Pa s^2/m',
        0.0,
        1e7,
    ),
    S(
        'reference_frequency',
        _T.reference_frequency,
        'fm, natural frequency of the reference model',
        'Hz',
        1e-3,
        100.0,
    ),
    S('reference_damping', _T.reference_damping, 'zeta of the reference model', '', 0.0, 10.0),
    S(
        'delay_samples',
        _T.delay_samples,
        'L, time delay of the TDC in samples',
        'samples',
        1.0,
        1000.0,
        read_only=True,
    ),
    S(
        'delayed_input',
        _T.delayed_input,
        "source of u(t-L): measured chamber pressure or the controller's own past command",
        choices=DELAYED_INPUTS,
        read_only=True,
    ),
    S('output_limit', _T.output_limit, 'clamp of the desired dynamic pressure', 'Pa', 1e-3, 1e6),
    S('ramp_time', _T.ramp_time, 'bumpless enable/disable ramp', 's', 0.0, 60.0),
    S(
        'divergence_accel',
        _T.divergence_accel,
        '|payload acceleration| that counts as diverging',
        'm/s^2',
        1e-6,
        100.0,
    ),
    S(
        'divergence_time',
        _T.divergence_time,
        'averaging time of the divergence detector (acceleration over divergence_accel, demand '
        'windup_margin from the measured pressure, or at output_limit); 0 disables it',
        's',
        0.0,
        10.0,
    ),
    S(
        'windup_margin',
        _T.windup_margin,
        'delayed_input commanded: the stored command stays within this of the measured '
        'pressure (anti-windup)',
        'Pa',
        1e-3,
        1e6,
    ),
    S(
        'stale_samples',
        5,
        'a gap of more than this many samples in the state estimate trips TDC off',
        'samples',
        1.0,
        1000.0,
        read_only=True,
    ),
    S(
        'input_timeout',
        0.5,
        'no state estimate for this long (wall clock, once running) trips TDC off',
        's',
        0.001,
        60.0,
        read_only=True,
    ),
    S(
        'payload_mass',
        _T.payload_mass,
        "controller's value of m (for the bound on b)",
        'kg',
        1e-3,
        1e5,
        read_only=True,
    ),
    S(
        'piston_area',
        _T.piston_area,
        "controller's value of Ap (for the bound on b)",
        'm^2',
        1e-6,
        10.0,
        read_only=True,
    ),
    S('enabled', False, 'TDC on at start (otherwise switch on with the ~/enable service)'),
)


def estimator_config(values: Mapping[str, Any]) -> EstimatorConfig:
    """EstimatorConfig from parameter values (plus ``sample_rate`` from the shared section)."""
    return EstimatorConfig(
        sample_rate=values['sample_rate'],
        lowpass_cutoff=values['lowpass_cutoff'],
        lowpass_order=int(values['lowpass_order']),
        integrator_corner=values['integrator_corner'],
        integrator_method=values['integrator_method'],
        filter_pressure=values['filter_pressure'],
    )


def tdc_config(values: Mapping[str, Any]) -> TdcConfig:
    """TdcConfig from parameter values (raises ParameterError, e.g. for b out of range)."""
    return TdcConfig(
        gain=values['gain'],
        reference_frequency=values['reference_frequency'],
        reference_damping=values['reference_damping'],
        delay_samples=int(values['delay_samples']),
        delayed_input=values['delayed_input'],
        output_limit=values['output_limit'],
        ramp_time=values['ramp_time'],
        divergence_accel=values['divergence_accel'],
        divergence_time=values['divergence_time'],
        windup_margin=values['windup_margin'],
        sample_rate=values['sample_rate'],
        payload_mass=values['payload_mass'],
        piston_area=values['piston_area'],
    )


#: Everything the ``state_estimator`` node declares besides the shared parameters.
ESTIMATOR_NODE_PARAMETERS: tuple[ParamSpec, ...] = (
    ESTIMATOR_PARAMETERS
    + ACCEL_PARAMETERS
    + PRESSURE_PARAMETERS
    + STAMP_PARAMETERS
    + MANAGED_PARAMETERS
)
#: Everything the ``tdc_controller`` node declares besides the shared parameters.
TDC_NODE_PARAMETERS: tuple[ParamSpec, ...] = TDC_PARAMETERS + MANAGED_PARAMETERS
