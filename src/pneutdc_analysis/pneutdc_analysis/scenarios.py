"""Named simulation scenarios (paper Fig. 3, 17, 18) and the loop built from a configuration.

A scenario is the graph configuration (``config/pneutdc.yaml``) plus a few overrides and the
choice of where the TDC takes its signals from. :func:`build_loop` builds a
:class:`~pneutdc_analysis.simulator.ClosedLoop` from the same parameter values the nodes
declare, so the offline simulator and the node graph run identical objects.

=====================  =================================================================
scenario               what differs from the full system
=====================  =================================================================
passive                TDC off, valve at its bias voltage
ideal                  true states, ideal actuator, no filter, b = m/Ap (Fig. 3)
actuator_lag           true states, compensated valve with the residual delay (Fig. 17)
lowpass                true states, ideal actuator, 40 Hz low-pass on the pair (Fig. 17)
modified_integration   states by modified integration, ideal actuator (Fig. 17)
all                    estimator + compensated valve, b = 35 000 (Fig. 17 / Fig. 14)
transient              as ``all``, TDC switched on at 50 s (Fig. 18)
=====================  =================================================================
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from pneutdc_actuator.compensator import PressureCompensator
from pneutdc_actuator.config import compensator_config
from pneutdc_actuator.supervisor import ValveSupervisor
from pneutdc_analysis.graphvalues import GraphValues
from pneutdc_analysis.simulator import ClosedLoop
from pneutdc_common.errors import ParameterError
from pneutdc_controller.config import estimator_config, tdc_config
from pneutdc_controller.estimator import StateEstimator
from pneutdc_controller.tdc import TimeDelayController
from pneutdc_plant.config import build_isolator, build_plant
from pneutdc_plant.ground import GroundMotion
from pneutdc_plant.plant import PlantSimulator

__all__ = ['CLOSED_LOOP_SCENARIOS', 'FIG17_SET', 'SCENARIOS', 'Scenario', 'build_loop', 'scenario']

#: Sentinel gain: use m/Ap computed from the plant parameters (the paper's simulations).
MASS_PER_AREA = 'm/Ap'

_NO_NOISE = {'payload_accel_noise': 0.0, 'base_accel_noise': 0.0, 'pressure_noise': 0.0}


@dataclass(frozen=True)
class Scenario:
    """One named simulation.

    Parameters
    ----------
    name, description, figure : str
        Identification; ``figure`` is the paper figure it reproduces.
    tdc : bool
        Whether TDC is switched on (from the start unless ``enable_at`` is set).
    state_source, pair_source : {'estimator', 'truth'}
        Signals given to the TDC (see :class:`~pneutdc_analysis.simulator.ClosedLoop`).
    overrides : mapping
        ``{node: {parameter: value}}`` applied on top of the configuration; a TDC ``gain`` of
        ``'m/Ap'`` means m/Ap of the plant.
    enable_at : float, optional
        Recorded time at which TDC is switched on [s].
    """

    name: str
    description: str
    figure: str
    tdc: bool = True
    state_source: str = 'estimator'
    pair_source: str = 'estimator'
    overrides: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    enable_at: float | None = None


def _ideal_actuator(extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    values = {'actuator': 'ideal', 'command_latency': 0}
    values.update(extra or {})
    return values


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario(
            'passive',
            'passive isolator: TDC off, valve held at its bias voltage',
            'Fig. 3/14/17 (passive)',
            tdc=False,
        ),
        Scenario(
            'ideal',
            'ideal TDC: true states, ideal actuator, no filter, b = m/Ap',
            'Fig. 3',
            state_source='truth',
            pair_source='truth',
            overrides={
                'plant_sim': _ideal_actuator(_NO_NOISE),
                'state_estimator': {'lowpass_cutoff': 0.0},
                'tdc_controller': {'gain': MASS_PER_AREA},
            },
        ),
        Scenario(
            'actuator_lag',
            'true states, compensated valve with the residual delay, b = m/Ap',
            'Fig. 17 (actuator dynamics)',
            state_source='truth',
            pair_source='truth',
            overrides={'tdc_controller': {'gain': MASS_PER_AREA}},
        ),
        Scenario(
            'lowpass',
            'true states, ideal actuator, 40 Hz Butterworth on the (a, p) pair, b = m/Ap',
            'Fig. 17 (low-pass filter)',
            state_source='truth',
            overrides={'plant_sim': _ideal_actuator(), 'tdc_controller': {'gain': MASS_PER_AREA}},
        ),
        Scenario(
            'modified_integration',
            'states from modified integration of the measured '
            'acceleration, ideal actuator, no filter, b = m/Ap',
            'Fig. 17 (modified integration)',
            overrides={
                'plant_sim': _ideal_actuator(),
                'state_estimator': {'lowpass_cutoff': 0.0},
                'tdc_controller': {'gain': MASS_PER_AREA},
            },
        ),
        Scenario(
            'all',
            'estimator (40 Hz low-pass + modified integration), compensated valve '
            'with the residual delay, b from the configuration (35 000)',
            'Fig. 17 (all factors) / Fig. 14',
        ),
        Scenario(
            'transient',
            'as all, TDC switched on while the table runs',
            'Fig. 18',
            tdc=False,
            enable_at=50.0,
        ),
    )
}

#: The closed-loop scenarios of the paper's Fig. 17 (with passive and ideal of Fig. 3).
FIG17_SET = ('passive', 'ideal', 'actuator_lag', 'lowpass', 'modified_integration', 'all')
#: Every scenario that is a closed-loop time simulation.
CLOSED_LOOP_SCENARIOS = tuple(SCENARIOS)


def scenario(name: str) -> Scenario:
    """Look up a scenario by name, with the list of names in the error."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ParameterError(f'unknown scenario {name!r}; known: {", ".join(SCENARIOS)}') from None


def apply_scenario(
    values: GraphValues,
    chosen: Scenario,
    user: Mapping[str, Mapping[str, Any]] | None = None,
) -> GraphValues:
    """Copy of ``values`` with the scenario's overrides, then ``user``'s (resolving 'm/Ap').

    ``user`` holds what was asked for explicitly (command-line options), so it wins over the
    scenario's definition (``ideal --b 20000`` runs the ideal loop at b = 20 000).
    """
    result = {node: dict(v) for node, v in values.items()}
    for node, extra in chosen.overrides.items():
        result[node].update(extra)
    for node, extra in (user or {}).items():
        result[node].update(extra)
    tdc = result['tdc_controller']
    if tdc['gain'] == MASS_PER_AREA:
        tdc['gain'] = build_isolator(result['plant_sim']).mass_per_area
    return result


def valve_supervisor(values: GraphValues, plant: PlantSimulator) -> ValveSupervisor:
    """The compensator under its supervisor, as the ``actuator_compensator`` node builds it.

    Its clock is the table time, so its staleness and silence rules run in sample time.
    """
    comp = values['actuator_compensator']
    return ValveSupervisor(
        PressureCompensator(compensator_config(comp)),
        int(round(1e9 / comp['sample_rate'])),
        int(comp['stale_samples']),
        comp['input_timeout'],
        clock=lambda: plant.time,
    )


def build_loop(
    values: GraphValues,
    chosen: Scenario,
    ground: GroundMotion | None = None,
) -> ClosedLoop:
    """The closed loop of ``chosen`` for the (already scenario-applied) parameter ``values``."""
    plant_values = values['plant_sim']
    plant = build_plant(plant_values, ground)
    estimator = StateEstimator(estimator_config(values['state_estimator']))
    tdc = TimeDelayController(tdc_config(values['tdc_controller']))
    compensator = None
    if plant_values['actuator'] == 'valve':
        compensator = valve_supervisor(values, plant)
    loop = ClosedLoop(
        plant,
        estimator,
        tdc,
        compensator,
        command_latency=int(plant_values['command_latency']),
        state_source=chosen.state_source,
        pair_source=chosen.pair_source,
        static_pressure=plant_values['static_pressure'],
    )
    if chosen.tdc and chosen.enable_at is None:
        tdc.enable(immediately=True)  # already running when the record starts
    return loop
