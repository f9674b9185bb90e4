"""Parameters of the ``plant_sim`` node and the offline plant, and the models built from them.

:data:`PLANT_PARAMETERS` is the single declaration: the node declares each entry as a ROS 2
parameter, ``config/pneutdc.yaml`` mirrors it, and :func:`build_plant` turns a set of values
into the same :class:`~pneutdc_plant.plant.PlantSimulator` for the node and the simulator.
:data:`SHARED_PARAMETERS` are read by every node (the ``/**`` section of the YAML).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from pneutdc_common.paramspec import ParamSpec, apply_overrides
from pneutdc_common.shared import FRAME_ID_PARAMETERS, SHARED_PARAMETERS
from pneutdc_plant.actuator import IdealPressureActuator, ValveActuator, ValveParameters
from pneutdc_plant.ground import GROUND_KINDS, GroundMotion, band_limited_random, from_config
from pneutdc_plant.isolator import BASE_INTERPOLATIONS
from pneutdc_plant.parameters import IsolatorParameters
from pneutdc_plant.plant import Actuator, PlantSimulator, SensorNoise
from pneutdc_plant.table import (
    TABLE_PARAMETERS,
    FloorMotion,
    TableParameters,
    TablePlant,
    compose_floor,
)

__all__ = [
    'PLANT_PARAMETERS',
    'build_ground',
    'build_isolator',
    'build_floor',
    'build_plant',
    'build_table',
    'build_table_parameters',
    'build_valve',
    'plant_values',
    'residual_delay',
    'transport_for_residual',
]

#: Samples of delay the compensated actuator adds to transport delay and command latency:
#: half a sample of the DAC's zero-order hold and half of the backward-difference derivative.
HOLD_AND_DERIVATIVE_SAMPLES = 1

S = ParamSpec


_TABLE1 = IsolatorParameters()
_VALVE = ValveParameters()

#: Parameters of the simulated plant (node ``plant_sim``).
PLANT_PARAMETERS: tuple[ParamSpec, ...] = (
    S(
        'clock_mode',
        'lockstep',
        'lockstep: deterministic, publishes /clock; realtime: 1 kHz wall clock',
        choices=('lockstep', 'realtime'),
        read_only=True,
    ),
    S(
        'command_latency',
        1,
        'samples from reading sample k to its valve command taking effect '
        '(lockstep; realtime is 1 by construction)',
        'samples',
        0.0,
        100.0,
        read_only=True,
    ),
    S(
        'duration',
        0.0,
        'stop after this much simulated time (0: run until shut down)',
        's',
        0.0,
        1e7,
        read_only=True,
    ),
    S(
        'start_delay',
        20.0,
        'wait up to this long for the controller (and the recorder, if waited for) before '
        'the first sample; then start anyway with the valve at bias',
        's',
        0.0,
        600.0,
        read_only=True,
    ),
    S(
        'wait_for_recorder',
        False,
        'lockstep: start only once the recorder reports every recorded topic has a publisher '
        '(pneutdc-launch sets this when it records)',
        read_only=True,
    ),
    S(
        'wait_for_active',
        '',
        'lockstep: comma-separated managed nodes (e.g. state_estimator,tdc_controller,'
        'actuator_compensator) that must report active on ~/get_state before the first '
        'sample (pneutdc-launch sets this)',
        read_only=True,
    ),
    S(
        'deactivate_at_end',
        '',
        'comma-separated managed nodes asked to deactivate (~/change_state), in this order, '
        'each once the previous answered, after the last sample of a run with a duration '
        'was answered, so that the end of the samples is not a silence fault '
        '(pneutdc-launch sets this: the TDC first)',
        read_only=True,
    ),
    S(
        'command_timeout',
        1.0,
        'lockstep: wall time to wait for a valve command before holding the '
        'last one and counting it missing',
        's',
        0.001,
        60.0,
    ),
    S(
        'stats_file',
        '',
        'write run statistics (samples, commands, missing/late, latency percentiles) as JSON '
        'to this file when the run ends',
        read_only=True,
    ),
    S(
        'clock_period',
        1,
        'publish /clock every this many samples (lockstep)',
        'samples',
        1.0,
        1000.0,
        read_only=True,
    ),
    S(
        'payload_mass',
        _TABLE1.payload_mass,
        'm, payload on the mount (Table 1)',
        'kg',
        1e-3,
        1e5,
        read_only=True,
    ),
    S(
        'chamber_volume',
        _TABLE1.chamber_volume,
        'V, chamber volume (Table 1)',
        'm^3',
        1e-7,
        10.0,
        read_only=True,
    ),
    S(
        'piston_area',
        _TABLE1.piston_area,
        'Ap, effective piston area (Table 1)',
        'm^2',
        1e-6,
        10.0,
        read_only=True,
    ),
    S(
        'heat_capacity_ratio',
        _TABLE1.heat_capacity_ratio,
        'kappa (Table 1)',
        '',
        1.0,
        2.0,
        read_only=True,
    ),
    S(
        'diaphragm_damping',
        _TABLE1.diaphragm_damping,
        'c_d, diaphragm damping (Table 1)',
        'N s/m',
        0.0,
        1e7,
        read_only=True,
    ),
    S(
        'diaphragm_stiffness',
        _TABLE1.diaphragm_stiffness,
        'k_d, diaphragm stiffness (Table 1)',
        'N/m',
        0.0,
        1e9,
        read_only=True,
    ),
    S(
        'base_interpolation',
        'cubic',
        'shape of the base acceleration between samples',
        choices=tuple(BASE_INTERPOLATIONS),
        read_only=True,
    ),
    S(
        'actuator',
        'valve',
        'valve: G(s) + delay + 0-5 V (commands in volts); ideal: the chamber '
        'pressure is the command (Pa)',
        choices=('valve', 'ideal'),
        read_only=True,
    ),
    S(
        'valve_gain',
        _VALVE.gain,
        'K of the true valve-tube-chamber, Eq. (14)',
        'Pa/(V s)',
        1.0,
        1e9,
        read_only=True,
    ),
    S(
        'valve_pole',
        _VALVE.pole,
        'a of the true valve-tube-chamber, Eq. (14)',
        'rad/s',
        0.0,
        1e4,
        read_only=True,
    ),
    S(
        'transport_delay',
        _VALVE.transport_delay,
        'unmodelled valve/tube transport delay',
        's',
        0.0,
        1.0,
        read_only=True,
    ),
    S(
        'tube_cutoff',
        _VALVE.tube_cutoff,
        'extra first-order tube lag corner (0: none)',
        'Hz',
        0.0,
        500.0,
        read_only=True,
    ),
    S(
        'amplitude_exponent',
        _VALVE.amplitude_exponent,
        'amplitude dependence of the valve gain, K (p_rms/p_ref)^exponent (0: none)',
        '',
        -2.0,
        2.0,
        read_only=True,
    ),
    S(
        'amplitude_reference',
        _VALVE.amplitude_reference,
        'p_ref of the amplitude dependence',
        'Pa',
        1e-3,
        1e6,
        read_only=True,
    ),
    S(
        'valve_bias_voltage',
        _VALVE.bias_voltage,
        'valve voltage that holds P0 in the true valve',
        'V',
        -10.0,
        10.0,
        read_only=True,
    ),
    S(
        'valve_min_voltage',
        _VALVE.min_voltage,
        'lower end of the valve input range',
        'V',
        -10.0,
        10.0,
        read_only=True,
    ),
    S(
        'valve_max_voltage',
        _VALVE.max_voltage,
        'upper end of the valve input range',
        'V',
        -10.0,
        10.0,
        read_only=True,
    ),
    S(
        'payload_accel_noise',
        5e-6,
        'payload accelerometer white noise, rms per sample',
        'm/s^2',
        0.0,
        10.0,
        read_only=True,
    ),
    S(
        'base_accel_noise',
        5e-6,
        'base accelerometer white noise, rms per sample',
        'm/s^2',
        0.0,
        10.0,
        read_only=True,
    ),
    S(
        'pressure_noise',
        0.05,
        'pressure sensor white noise, rms per sample',
        'Pa',
        0.0,
        1e4,
        read_only=True,
    ),
    S(
        'payload_accel_offset',
        0.0,
        'payload accelerometer DC offset',
        'm/s^2',
        -10.0,
        10.0,
        read_only=True,
    ),
    S(
        'base_accel_offset',
        0.0,
        'base accelerometer DC offset',
        'm/s^2',
        -10.0,
        10.0,
        read_only=True,
    ),
    S('pressure_offset', 0.0, 'pressure sensor DC offset', 'Pa', -1e5, 1e5, read_only=True),
    S('ground_kind', 'random', 'ground excitation', choices=GROUND_KINDS, read_only=True),
    S(
        'ground_rms_velocity',
        30e-6,
        'rms base velocity (random, sine, sweep)',
        'm/s',
        0.0,
        1.0,
        read_only=True,
    ),
    S(
        'ground_band_low',
        0.5,
        'lower edge of the ground spectrum (or sweep start)',
        'Hz',
        0.0,
        500.0,
        read_only=True,
    ),
    S(
        'ground_band_high',
        100.0,
        'upper edge of the ground spectrum (or sweep stop)',
        'Hz',
        0.01,
        500.0,
        read_only=True,
    ),
    S(
        'ground_criterion',
        'VC-C',
        'criterion the ground is shaped to (ground_kind criterion)',
        read_only=True,
    ),
    S(
        'ground_frequency',
        5.0,
        'frequency of the sine excitation',
        'Hz',
        0.01,
        500.0,
        read_only=True,
    ),
    S(
        'ground_period',
        400.0,
        'length of the generated ground record; it repeats after this',
        's',
        1.0,
        7200.0,
        read_only=True,
    ),
    S(
        'seed',
        0,
        'seed of the ground record and the sensor noise',
        '',
        0.0,
        2.0**31,
        read_only=True,
    ),
    *TABLE_PARAMETERS,
    *FRAME_ID_PARAMETERS,
)


def plant_values(overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Defaults of :data:`PLANT_PARAMETERS` and :data:`SHARED_PARAMETERS` plus overrides."""
    return apply_overrides('plant_sim', SHARED_PARAMETERS + PLANT_PARAMETERS, overrides)


def residual_delay(values: Mapping[str, Any]) -> float:
    """Residual delay of the compensated actuator [s] (the ~13 ms of Eq. 17).

    transport_delay + (command_latency + 1) / sample_rate: the delay FRF_DP shows with the
    exact inverse-model feedforward (``pneutdc-sim actuator_id`` measures it).
    """
    latency = int(values['command_latency']) + HOLD_AND_DERIVATIVE_SAMPLES
    return float(values['transport_delay']) + latency / float(values['sample_rate'])


def transport_for_residual(values: Mapping[str, Any], residual: float) -> float:
    """Transport delay [s] that gives the residual delay ``residual`` [s] (inverse of above)."""
    latency = int(values['command_latency']) + HOLD_AND_DERIVATIVE_SAMPLES
    return max(0.0, float(residual) - latency / float(values['sample_rate']))


def build_isolator(values: Mapping[str, Any]) -> IsolatorParameters:
    """Table 1 plant with the configured values (the unused Table 1 entries keep defaults)."""
    return IsolatorParameters(
        payload_mass=values['payload_mass'],
        static_pressure=values['static_pressure'],
        chamber_volume=values['chamber_volume'],
        piston_area=values['piston_area'],
        heat_capacity_ratio=values['heat_capacity_ratio'],
        diaphragm_damping=values['diaphragm_damping'],
        diaphragm_stiffness=values['diaphragm_stiffness'],
    )


def build_valve(values: Mapping[str, Any]) -> ValveParameters:
    """True valve-tube-chamber with the configured values."""
    return ValveParameters(
        gain=values['valve_gain'],
        pole=values['valve_pole'],
        transport_delay=values['transport_delay'],
        bias_voltage=values['valve_bias_voltage'],
        min_voltage=values['valve_min_voltage'],
        max_voltage=values['valve_max_voltage'],
        tube_cutoff=values['tube_cutoff'],
        amplitude_exponent=values['amplitude_exponent'],
        amplitude_reference=values['amplitude_reference'],
    )


def build_ground(values: Mapping[str, Any], duration: float | None = None) -> GroundMotion:
    """Ground record of ``duration`` seconds (default ``ground_period``)."""
    return from_config(
        values['ground_kind'],
        values['ground_period'] if duration is None else duration,
        rms_velocity=values['ground_rms_velocity'],
        band=(values['ground_band_low'], values['ground_band_high']),
        criterion_name=values['ground_criterion'],
        frequency=values['ground_frequency'],
        seed=int(values['seed']),
        sample_rate=values['sample_rate'],
    )


def build_plant(values: Mapping[str, Any], ground: GroundMotion | None = None) -> PlantSimulator:
    """The simulated plant described by ``values`` (see :data:`PLANT_PARAMETERS`)."""
    fs = values['sample_rate']
    actuator: Actuator
    if values['actuator'] == 'ideal':
        actuator = IdealPressureActuator()
    else:
        actuator = ValveActuator(build_valve(values), fs)
    noise = SensorNoise(
        payload_accel_noise=values['payload_accel_noise'],
        base_accel_noise=values['base_accel_noise'],
        pressure_noise=values['pressure_noise'],
        payload_accel_offset=values['payload_accel_offset'],
        base_accel_offset=values['base_accel_offset'],
        pressure_offset=values['pressure_offset'],
    )
    return PlantSimulator(
        build_isolator(values),
        actuator,
        ground if ground is not None else build_ground(values),
        noise,
        seed=int(values['seed']),
        base_interpolation=values['base_interpolation'],
    )


def build_table_parameters(values: Mapping[str, Any]) -> TableParameters:
    """The four-mount table of ``values`` (the ``table_*`` parameters on the Table 1 mount)."""
    return TableParameters(
        build_isolator(values),
        mass=values['table_mass'],
        inertia_pitch=values['table_inertia_pitch'],
        inertia_roll=values['table_inertia_roll'],
        cog_x=values['table_cog_x'],
        cog_y=values['table_cog_y'],
        mount_x=values['table_mount_x'],
        mount_y=values['table_mount_y'],
        atmospheric_pressure=values['atmospheric_pressure'],
    )


def _part_seed(seed: int, part: int) -> int:
    """Seed of one part of the floor motion, derived from ``seed`` (the common part's)."""
    return int(np.random.SeedSequence([int(seed), 0x464C52, part]).generate_state(1)[0])


def build_floor(
    values: Mapping[str, Any], table: TableParameters, duration: float | None = None
) -> FloorMotion:
    """Floor motion under the four mounts: :func:`build_ground` under every mount, plus tilt.

    The common vertical part is the single mount's ground (same kind, seed and record); the
    tilts about both axes and each mount's incoherent part are band-limited random velocity
    in the ground band, each with its own seed derived from ``seed``. ``ground_kind`` none
    makes all of them zero.
    """
    common = build_ground(values, duration)
    length = values['ground_period'] if duration is None else duration
    none = values['ground_kind'] == 'none'
    band = (values['ground_band_low'], values['ground_band_high'])
    seed, fs = int(values['seed']), values['sample_rate']

    def part(rms: float, index: int) -> GroundMotion:
        return band_limited_random(length, 0.0 if none else rms, band, _part_seed(seed, index), fs)

    pitch = part(values['floor_pitch_rms_rate'], 0)
    roll = part(values['floor_roll_rms_rate'], 1)
    incoherent = [part(values['floor_incoherent_rms_velocity'], 2 + i) for i in range(4)]
    return compose_floor(table.positions, common, pitch, roll, incoherent)


def build_table(values: Mapping[str, Any], floor: FloorMotion | None = None) -> TablePlant:
    """The simulated four-mount table described by ``values`` (see :data:`TABLE_PARAMETERS`).

    Every mount gets the actuator, valve and sensors of :func:`build_plant`; the floor is
    :func:`build_floor` unless given.
    """
    table = build_table_parameters(values)
    fs = values['sample_rate']
    actuators: list[Actuator] = []
    for _ in range(4):
        if values['actuator'] == 'ideal':
            actuators.append(IdealPressureActuator())
        else:
            actuators.append(ValveActuator(build_valve(values), fs))
    noise = SensorNoise(
        payload_accel_noise=values['payload_accel_noise'],
        base_accel_noise=values['base_accel_noise'],
        pressure_noise=values['pressure_noise'],
        payload_accel_offset=values['payload_accel_offset'],
        base_accel_offset=values['base_accel_offset'],
        pressure_offset=values['pressure_offset'],
    )
    return TablePlant(
        table,
        actuators,
        floor if floor is not None else build_floor(values, table),
        noise,
        seed=int(values['seed']),
        base_interpolation=values['base_interpolation'],
    )
