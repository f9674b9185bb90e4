"""A simulated rig that is not the paper's, and its records computed offline.

:data:`OFF_PAPER_RIG` is the table ``pneutdc-commission`` commissions when no real rig is
given: ``plant_sim`` parameters (its *hidden truth*) that differ from the paper's Table 1 and
Eq. (14) the way a lab's table would. The identification never reads them; the tests and the
benchmark compare what it finds with them.

The record functions step the same objects as the node graph, in the same order, so they
give the arrays a lockstep graph records (``tests/pneutdc_bringup/test_commission.py`` checks
an excitation bag of the graph against :func:`excitation_record` value for value):

* :func:`excitation_record`: ``plant_sim`` driven by ``valve_excitation`` (target valve);
* :func:`tracking_record`: ``valve_excitation`` (target pressure_demand) through
  ``actuator_compensator`` into the valve.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pneutdc_actuator.excitation import ExcitationRun
from pneutdc_actuator.excitation_config import excitation_config
from pneutdc_plant.config import build_isolator, residual_delay, transport_for_residual

__all__ = ['OFF_PAPER_RIG', 'Record', 'excitation_record', 'rig_truth', 'tracking_record']

#: ``plant_sim`` parameters of the off-paper rig: the valve 40 % stronger and its pole 40 %
#: lower than Eq. (14), a residual delay of 8 ms instead of 13 ms, a payload 30 % heavier,
#: a diaphragm 2.2 times stiffer and more damped than Table 1.
OFF_PAPER_RIG: dict[str, Any] = {
    'valve_gain': 3.805e4,  # Pa/(V s), paper 2.718e4 (+40 %)
    'valve_pole': 0.0627,  # rad/s, paper 0.1045 (-40 %)
    'transport_delay': 0.006,  # s: residual delay 8 ms (paper 13 ms)
    'payload_mass': 113.1,  # kg, paper 87 (+30 %)
    'diaphragm_stiffness': 2.5e4,  # N/m, paper 1.12e4
    'diaphragm_damping': 350.0,  # N s/m, paper 287
}


def rig_truth(plant_values: Mapping[str, Any]) -> dict[str, float]:
    """What identification should find for ``plant_values`` (``plant_sim``'s parameters).

    K, a, the residual delay (:func:`pneutdc_plant.config.residual_delay`), f_n, the damping
    ratio, m, k, c and m/A_p.
    """
    iso = build_isolator(plant_values)
    return {
        'valve_gain': float(plant_values['valve_gain']),
        'valve_pole': float(plant_values['valve_pole']),
        'residual_delay': residual_delay(plant_values),
        'natural_frequency': iso.natural_frequency,
        'damping_ratio': iso.damping_ratio,
        'payload_mass': iso.payload_mass,
        'stiffness': iso.stiffness,
        'damping': iso.diaphragm_damping,
        'mass_per_area': iso.mass_per_area,
    }


def transport_delay_for(plant_values: Mapping[str, Any], residual: float) -> float:
    """``transport_delay`` [s] that gives the residual delay ``residual`` [s]."""
    return transport_for_residual(plant_values, residual)


@dataclass(frozen=True)
class Record:
    """Arrays of an offline record, as a bag of the graph would hold them.

    ``command`` is the valve voltage [V] (or, for a tracking record, the desired pressure
    [Pa]) answering the sample of the same index; ``pressure`` the absolute chamber
    pressure [Pa]; ``base`` and ``payload`` the accelerations [m/s^2].
    """

    sample_rate: float
    command: np.ndarray
    pressure: np.ndarray
    base: np.ndarray
    payload: np.ndarray
    valve_voltage: np.ndarray


def excitation_record(
    plant_values: Mapping[str, Any],
    excitation_values: Mapping[str, Any],
    duration: float,
) -> Record:
    """``duration`` s of ``plant_sim`` driven by ``valve_excitation`` (target valve), offline.

    Parameters
    ----------
    plant_values : mapping
        ``plant_sim`` parameter values.
    excitation_values : mapping
        ``valve_excitation`` parameter values (with ``sample_rate``).
    duration : float
        Simulated time [s] (the lead-in, the excitation and what follows).
    """
    from pneutdc_plant.config import build_plant

    plant = build_plant(plant_values)
    run = ExcitationRun(
        excitation_config(excitation_values),
        excitation_values['max_gap'],
        excitation_values['pressure_limit'],
    )
    fs = float(plant_values['sample_rate'])
    p0 = float(plant_values['static_pressure'])
    period = int(round(1e9 / fs))
    idle = run.config.idle
    pending = deque(
        [float(plant_values['valve_bias_voltage'])] * int(plant_values['command_latency'])
    )
    n = int(round(duration * fs))
    cols = np.empty((4, n))
    for k in range(n):
        meas = plant.measure()
        stamp = k * period
        absolute = p0 + meas.chamber_pressure
        if k == 0:
            run.start(stamp)
        run.check_pressure(absolute)
        command = run.command(stamp) if run.active else idle
        cols[:, k] = (command, absolute, meas.base_accel, meas.payload_accel)
        pending.append(command)
        plant.advance(pending.popleft())
    return Record(fs, cols[0], cols[1], cols[2], cols[3], cols[0])


def tracking_record(
    values: Mapping[str, Mapping[str, Any]],
    excitation_values: Mapping[str, Any],
    duration: float,
) -> Record:
    """A random desired pressure through the compensator into the valve (FRF_DP), offline.

    ``values`` are the graph's parameter values (``plant_sim``, ``actuator_compensator``);
    ``excitation_values`` those of ``valve_excitation`` with target ``pressure_demand``.
    """
    from pneutdc_analysis.scenarios import valve_supervisor
    from pneutdc_plant.config import build_plant

    plant_values = values['plant_sim']
    plant = build_plant(plant_values)
    supervisor = valve_supervisor(values, plant)  # type: ignore[arg-type]
    run = ExcitationRun(
        excitation_config(excitation_values),
        excitation_values['max_gap'],
        excitation_values['pressure_limit'],
    )
    fs = float(plant_values['sample_rate'])
    p0 = float(plant_values['static_pressure'])
    period = int(round(1e9 / fs))
    bias = float(values['actuator_compensator']['bias_voltage'])
    pending = deque([bias] * int(plant_values['command_latency']))
    n = int(round(duration * fs))
    cols = np.empty((5, n))
    for k in range(n):
        meas = plant.measure()
        stamp = k * period
        absolute = p0 + meas.chamber_pressure
        if k == 0:
            run.start(stamp)
        run.check_pressure(absolute)
        desired = run.command(stamp) if run.active else 0.0
        blend = 1.0 if run.active else 0.0
        volts = supervisor.lockstep_sample(stamp, desired, blend, absolute - p0)
        cols[:, k] = (desired, absolute, meas.base_accel, meas.payload_accel, volts)
        pending.append(volts)
        plant.advance(pending.popleft())
    return Record(fs, cols[0], cols[1], cols[2], cols[3], cols[4])


def write_record_bag(
    record: Record,
    path: str | Path,
    p0: float,
    *,
    kind: str = 'excitation',
    namespace: str = '',
    accelerations: bool = True,
) -> Path:
    """Write an offline record as the bag the graph would record (the project's writer).

    ``kind`` ``excitation``: ``valve/command`` and ``valve/command_stamped``; ``tracking``:
    ``tdc/pressure_demand`` (blend 1 while the demand is not idle) and the valve command;
    ``passive``: the valve command only. Always ``chamber/pressure``; ``base/accel`` and
    ``payload/accel`` with ``accelerations``. ``p0`` is unused by the encoding (the record is
    absolute already) and
    kept for the caller's bookkeeping.
    """
    from pneutdc_analysis.bags import BagWriter, TopicSpec
    from pneutdc_common import topics as t
    from pneutdc_common.cdr import FloatCodec, ImuCodec, NamedVectorCodec, PressureCodec

    del p0
    ns = '/' + namespace.strip('/') if namespace.strip('/') else ''
    name = {k: f'{ns}/{v}' for k, v in vars(t).items() if k.isupper() and isinstance(v, str)}
    specs = [
        TopicSpec(name['CHAMBER_PRESSURE'], 'sensor_msgs/msg/FluidPressure'),
        TopicSpec(name['VALVE_COMMAND'], 'std_msgs/msg/Float64'),
    ]
    if accelerations:
        specs += [
            TopicSpec(name['BASE_ACCEL'], 'sensor_msgs/msg/Imu'),
            TopicSpec(name['PAYLOAD_ACCEL'], 'sensor_msgs/msg/Imu'),
        ]
    if kind == 'excitation':
        specs.append(TopicSpec(name['VALVE_COMMAND_STAMPED'], 'sensor_msgs/msg/JointState'))
    elif kind == 'tracking':
        specs.append(TopicSpec(name['PRESSURE_DEMAND'], 'sensor_msgs/msg/JointState'))
    base, payload = ImuCodec('base', 2.5e-11), ImuCodec('payload', 2.5e-11)
    pressure = PressureCodec('chamber', 2.5e-3)
    stamped = NamedVectorCodec('chamber', t.VALVE_NAMES)
    demand = NamedVectorCodec('chamber', t.DEMAND_NAMES)
    period = int(round(1e9 / record.sample_rate))
    out = Path(path)
    with BagWriter(out, specs, flush_period=60.0, min_free_bytes=0) as w:
        for k in range(record.command.size):
            stamp = k * period
            if accelerations:
                w.write(name['BASE_ACCEL'], stamp, base.encode(stamp, float(record.base[k])))
                w.write(
                    name['PAYLOAD_ACCEL'], stamp, payload.encode(stamp, float(record.payload[k]))
                )
            w.write(
                name['CHAMBER_PRESSURE'], stamp, pressure.encode(stamp, float(record.pressure[k]))
            )
            volts = float(record.valve_voltage[k])
            w.write(name['VALVE_COMMAND'], stamp + 1, FloatCodec.encode(volts))
            if kind == 'excitation':
                w.write(name['VALVE_COMMAND_STAMPED'], stamp + 1, stamped.encode(stamp, (volts,)))
            elif kind == 'tracking':
                d = float(record.command[k])
                w.write(name['PRESSURE_DEMAND'], stamp + 1, demand.encode(stamp, (d, 1.0)))
    return out


def loop_record(
    values: Mapping[str, Mapping[str, Any]], scenario_name: str, duration: float
) -> Record:
    """The closed loop of scenario ``passive`` or ``all`` offline (the graph's passive/active run).

    ``command`` and ``valve_voltage`` are the valve command, ``pressure`` absolute.
    """
    from pneutdc_analysis.scenarios import apply_scenario, build_loop, scenario

    chosen = scenario(scenario_name)
    loop = build_loop(apply_scenario(values, chosen), chosen)  # type: ignore[arg-type]
    result = loop.run(duration)
    p0 = float(values['plant_sim']['static_pressure'])
    volts = result['valve_voltage']
    return Record(
        float(values['plant_sim']['sample_rate']),
        volts,
        p0 + result['chamber_pressure'],
        result['base_accel'],
        result['payload_accel'],
        volts,
    )
