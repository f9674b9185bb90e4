"""Parameters of the ``valve_excitation`` node and the excitation config built from them."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pneutdc_actuator.excitation import (
    EXCITATION_SIGNALS,
    EXCITATION_TARGETS,
    PAPER_VOLTAGE_RMS,
    ExcitationConfig,
)
from pneutdc_common.conventions import PRESSURE_PARAMETERS
from pneutdc_common.paramspec import ParamSpec
from pneutdc_common.shared import MANAGED_PARAMETERS

__all__ = ['EXCITATION_NODE_PARAMETERS', 'EXCITATION_PARAMETERS', 'excitation_config']

S = ParamSpec
_E = ExcitationConfig()

#: Parameters of the excitation (Section 3.2: FRF_VP, Eq. 13, and FRF_DP, Eq. 16).
EXCITATION_PARAMETERS: tuple[ParamSpec, ...] = (
    S(
        'target',
        _E.target,
        'valve: a voltage about the bias on valve/command (FRF_VP, Eq. 13); pressure_demand: '
        'a desired pressure on tdc/pressure_demand for the compensator (FRF_DP, Eq. 16)',
        choices=EXCITATION_TARGETS,
        read_only=True,
    ),
    S(
        'signal',
        _E.signal,
        'band-limited random, stepped sine (log-spaced) or logarithmic sweep',
        choices=EXCITATION_SIGNALS,
        read_only=True,
    ),
    S(
        'amplitude',
        PAPER_VOLTAGE_RMS,
        'rms of the valve voltage about the bias (target valve; the paper: 31.3 mV)',
        'V',
        0.0,
        5.0,
        read_only=True,
    ),
    S(
        'demand_amplitude',
        8.0,
        'rms of the desired pressure (target pressure_demand; the paper: 1.6, 8, 80 Pa)',
        'Pa',
        0.0,
        1e5,
        read_only=True,
    ),
    S(
        'band_low',
        _E.band_low,
        'lower edge of the random band, first frequency of the stepped sine and the sweep',
        'Hz',
        1e-4,
        1e4,
        read_only=True,
    ),
    S(
        'band_high',
        _E.band_high,
        'upper edge of the random band, last frequency of the stepped sine and the sweep',
        'Hz',
        1e-4,
        1e4,
        read_only=True,
    ),
    S('duration', _E.duration, 'length of the excitation', 's', 0.01, 1e5, read_only=True),
    S(
        'lead_in',
        _E.lead_in,
        'idle command (bias, or no demand) from the first pressure sample to the excitation',
        's',
        0.0,
        3600.0,
        read_only=True,
    ),
    S('taper', _E.taper, 'raised-cosine fade in and out', 's', 0.0, 3600.0, read_only=True),
    S('steps', _E.steps, 'frequencies of the stepped sine', '', 1.0, 1000.0, read_only=True),
    S('seed', _E.seed, 'seed of the random phases', '', 0.0, 2.0**31, read_only=True),
    S(
        'bias_voltage',
        _E.bias_voltage,
        'valve voltage that holds P0: the idle command',
        'V',
        -10.0,
        10.0,
        read_only=True,
    ),
    S(
        'min_voltage',
        _E.min_voltage,
        'valve range, low end (a valve excitation that would leave the range is refused)',
        'V',
        -10.0,
        10.0,
        read_only=True,
    ),
    S('max_voltage', _E.max_voltage, 'valve range, high end', 'V', -10.0, 10.0, read_only=True),
    S(
        'pressure_limit',
        20000.0,
        'stop (idle command) when the chamber pressure moves further than this from its '
        'value at the start of the run (0: no limit)',
        'Pa',
        0.0,
        1e6,
        read_only=True,
    ),
    S(
        'max_gap',
        1.0,
        'stop when a pressure stamp is further ahead of the previous one than this',
        's',
        0.001,
        3600.0,
        read_only=True,
    ),
    S(
        'stop_on_error',
        True,
        'stop at once on an ERROR on /diagnostics from another node of the namespace '
        '(and refuse to start while one stands)',
        read_only=True,
    ),
    S(
        'stats_file',
        '',
        'write the outcome of the run (state, reason, samples excited, clamps) as JSON to this '
        'file when the run ends',
        read_only=True,
    ),
)

_FRAME = next(s for s in PRESSURE_PARAMETERS if s.name == 'chamber_frame_id')

#: Everything the ``valve_excitation`` node declares besides the shared parameters.
EXCITATION_NODE_PARAMETERS: tuple[ParamSpec, ...] = (
    EXCITATION_PARAMETERS + (_FRAME,) + MANAGED_PARAMETERS
)


def excitation_config(values: Mapping[str, Any]) -> ExcitationConfig:
    """ExcitationConfig from parameter values (plus ``sample_rate`` from the shared section).

    Raises
    ------
    ParameterError
        For a combination the excitation cannot run (band, duration, taper, valve range).
    """
    valve = values['target'] == 'valve'
    return ExcitationConfig(
        sample_rate=values['sample_rate'],
        signal=values['signal'],
        target=values['target'],
        amplitude=values['amplitude'] if valve else values['demand_amplitude'],
        band_low=values['band_low'],
        band_high=values['band_high'],
        duration=values['duration'],
        lead_in=values['lead_in'],
        taper=values['taper'],
        steps=int(values['steps']),
        seed=int(values['seed']),
        bias_voltage=values['bias_voltage'],
        min_voltage=values['min_voltage'],
        max_voltage=values['max_voltage'],
    )
