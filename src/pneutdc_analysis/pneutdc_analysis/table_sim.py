"""Offline closed loop of the four-mount table, built from the same core objects as the nodes.

:class:`TableLoop` is :class:`~pneutdc_analysis.simulator.ClosedLoop` for the whole table. One
call of :meth:`TableLoop.step` is one sample, in the single-mount graph's order:

1. the plant's twelve sensors are read at t_k (:meth:`~pneutdc_plant.table.TablePlant.measure`);
2. the control structure turns the four payload accelerations and chamber pressures into four
   desired chamber pressures: four single-mount chains
   (:class:`~pneutdc_controller.modal.PerMountController`) or the modal TDCs
   (:class:`~pneutdc_controller.modal.ModalController`);
3. each mount's compensator, under its own
   :class:`~pneutdc_actuator.supervisor.ValveSupervisor`, turns its demand into a valve
   voltage (or the ideal actuator takes the pressure);
4. the commands reach the plant after ``command_latency`` samples and the plant advances.

The loop is linear apart from its clamps, so :func:`linearise_table` gives its exact one-sample
transition matrix and :func:`table_poles` its discrete closed-loop poles (``docs/table.md``).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
import time
from typing import Any

import numpy as np

from pneutdc_actuator.compensator import PressureCompensator
from pneutdc_actuator.config import compensator_config
from pneutdc_actuator.supervisor import ValveSupervisor
from pneutdc_analysis.graphvalues import GraphValues
from pneutdc_analysis.simulator import lead_in, record_plan, transition_matrix
from pneutdc_analysis.stability import MARGINAL_TOLERANCE, Poles
from pneutdc_common.errors import InstabilityError, ParameterError
from pneutdc_common.rigid import warp_combination
from pneutdc_common.state import Stateful, concat_state, split_state
from pneutdc_controller.config import estimator_config, tdc_config
from pneutdc_controller.estimator import StateEstimator
from pneutdc_controller.modal import (
    STRUCTURES,
    ModalController,
    PerMountController,
    build_modal_controller,
    per_mount_tdc_config,
    table_model,
)
from pneutdc_controller.tdc import TimeDelayController
from pneutdc_plant.config import build_floor, build_table, build_table_parameters
from pneutdc_plant.table import FloorMotion, TablePlant

__all__ = [
    'TableLoop',
    'TableResult',
    'build_table_loop',
    'linearise_table',
    'simulate_table',
    'table_poles',
]

#: Per-mount channels of a record (each an (n, 4) array) and their units.
MOUNT_CHANNELS = {
    'base_accel': 'm/s^2',
    'payload_accel': 'm/s^2',
    'chamber_pressure': 'Pa',
    'true_pressure': 'Pa',
    'desired_pressure': 'Pa',
    'valve_voltage': 'V',
}

Controller = ModalController | PerMountController


@dataclass
class TableResult:
    """Records of a table run (SI units) and run metadata.

    ``channels`` holds ``time`` (n) and each of :data:`MOUNT_CHANNELS` as an (n, 4) array
    (sensor readings for the accelerations and ``chamber_pressure``, the true pressures in
    ``true_pressure``, the demands and the commands), for the first ``n`` samples of the run;
    ``warp`` holds the true and the measured warp pressure [Pa] of every sample of the run.
    """

    sample_rate: float
    channels: dict[str, np.ndarray]
    warp_true: np.ndarray
    warp_measured: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.channels[name]

    def __len__(self) -> int:
        return len(self.channels['time'])

    def save_npz(self, path: str) -> None:
        """Write the channels and the warp records to a compressed ``.npz`` file."""
        arrays: dict[str, Any] = {
            'sample_rate': self.sample_rate,
            'warp_true': self.warp_true,
            'warp_measured': self.warp_measured,
            **self.channels,
        }
        np.savez_compressed(path, **arrays)


class TableLoop:
    """Table, control structure and four compensators, as the four-mount node graph runs them.

    Parameters
    ----------
    plant : TablePlant
        The simulated table.
    controller : ModalController or PerMountController
        The control structure.
    compensators : sequence of four ValveSupervisor, or None
        Each mount's compensator under its supervisor; None for the ideal actuator (the
        demands are the commands).
    command_latency : int
        Samples between reading sample k and its commands taking effect (>= 0).
    divergence_limit : float
        |payload acceleration| at any mount that stops the run [m/s^2].
    static_pressures : sequence of four float, optional
        P0_i [Pa]: the measured pressure is rounded as the nodes' absolute-pressure messages
        round it, (P0_i + p) - P0_i (see :class:`~pneutdc_analysis.simulator.ClosedLoop`).
    """

    def __init__(
        self,
        plant: TablePlant,
        controller: Controller,
        compensators: Sequence[ValveSupervisor] | None = None,
        command_latency: int = 1,
        divergence_limit: float = 50.0,
        static_pressures: Sequence[float] | None = None,
    ) -> None:
        if int(command_latency) != command_latency or command_latency < 0:
            raise ParameterError(
                f'command_latency must be a whole number >= 0, got {command_latency}'
            )
        if compensators is not None and len(compensators) != 4:
            raise ParameterError(f'the table needs 4 compensators, got {len(compensators)}')
        self.plant = plant
        self.controller = controller
        self.compensators = list(compensators) if compensators is not None else None
        self.command_latency = int(command_latency)
        self.divergence_limit = float(divergence_limit)
        self._idle = (
            [c.core.config.bias_voltage for c in self.compensators]
            if self.compensators is not None
            else [0.0] * 4
        )
        self._period_ns = int(round(1e9 / plant.sample_rate))
        self._pending: deque[list[float]] = deque(
            [list(self._idle) for _ in range(self.command_latency)]
        )
        self._p0 = list(static_pressures) if static_pressures is not None else None
        self._warp = tuple(float(v) for v in warp_combination(plant.kinematics))

    @property
    def structure(self) -> str:
        """'modal' or 'per_mount'."""
        return 'modal' if isinstance(self.controller, ModalController) else 'per_mount'

    def step(self) -> tuple[Any, ...]:
        """Run one sample; return (measurements, measured pressures, demands, commands)."""
        plant = self.plant
        meas = plant.measure()
        accels = [m.payload_accel for m in meas]
        if self._p0 is not None:
            pressures = [
                (p0 + m.chamber_pressure) - p0 for p0, m in zip(self._p0, meas, strict=True)
            ]
        else:
            pressures = [m.chamber_pressure for m in meas]
        desired = self.controller.step(accels, pressures)
        comps = self.compensators
        if comps is None:
            commands = desired
        else:
            stamp = plant.index * self._period_ns
            blends = self.controller.blends
            commands = [
                comp.lockstep_sample(stamp, desired[i], blends[i], pressures[i])
                for i, comp in enumerate(comps)
            ]
        if self.command_latency:
            self._pending.append(commands)
            applied = self._pending.popleft()
        else:
            applied = commands
        plant.advance(applied)
        return meas, pressures, desired, commands

    def _parts(self) -> list[Stateful]:
        parts: list[Stateful] = [self.controller]
        if self.compensators is not None:
            parts.extend(c.core for c in self.compensators)
        return parts

    def get_state(self) -> list[float]:
        """Plant, commands in flight (about idle), controller, compensators (Stateful)."""
        pending = [v - i for cmds in self._pending for v, i in zip(cmds, self._idle, strict=True)]
        return self.plant.get_state() + pending + concat_state(self._parts())

    def set_state(self, values: Sequence[float]) -> None:
        """Set the loop's state from :meth:`get_state`'s layout."""
        n_plant = len(self.plant.get_state())
        n_pending = 4 * len(self._pending)
        self.plant.set_state(values[:n_plant])
        flat = list(values[n_plant : n_plant + n_pending])
        self._pending = deque(
            [v + i for v, i in zip(flat[4 * k : 4 * k + 4], self._idle, strict=True)]
            for k in range(len(self._pending))
        )
        split_state(self._parts(), values[n_plant + n_pending :])

    def exact_pressure(self) -> None:
        """Stop rounding the measured pressures through P0_i + p."""
        self._p0 = None

    def enable(self, immediately: bool = False) -> None:
        """Switch the TDCs on (the compensators engage at the same sample)."""
        self.controller.enable(immediately)

    def disable(self) -> None:
        """Switch the TDCs off (ramp to passive)."""
        self.controller.disable()

    def run(
        self,
        duration: float,
        settle: float = 0.0,
        keep: float | None = None,
        enable_at: float | None = None,
        progress: Any = None,
    ) -> TableResult:
        """Simulate ``settle`` seconds unrecorded, then ``duration`` seconds recorded.

        Parameters
        ----------
        duration : float
            Recorded length [s]; the warp pressures are kept for all of it.
        settle : float
            Unrecorded lead-in [s].
        keep : float, optional
            Keep every channel for only the first ``keep`` seconds of the record (long warp
            runs); default all of it.
        enable_at : float, optional
            Recorded time at which the TDCs are switched on.
        progress : callable, optional
            Called as ``progress(1000)`` every 1000 samples.

        Raises
        ------
        InstabilityError
            When a payload acceleration exceeds ``divergence_limit``.
        """
        fs = self.plant.sample_rate
        n_settle, n, k_on = record_plan(fs, duration, settle, enable_at)
        n_keep = n if keep is None else min(n, max(1, int(round(keep * fs))))
        limit = self.divergence_limit
        step = self.step
        lead_in(lambda t: self._check(step()[0], limit, t), n_settle, fs, settle, progress)
        rows = np.empty((n_keep, 24))
        warp = np.empty((n, 2))
        w0, w1, w2, w3 = self._warp
        actuators = self.plant.actuators
        for i in range(n):
            if i == k_on:
                self.enable()
            true_p = [a.pressure for a in actuators]
            meas, pressures, desired, commands = step()
            self._check(meas, limit, i / fs)
            warp[i, 0] = w0 * true_p[0] + w1 * true_p[1] + w2 * true_p[2] + w3 * true_p[3]
            warp[i, 1] = (
                w0 * pressures[0] + w1 * pressures[1] + w2 * pressures[2] + w3 * pressures[3]
            )
            if i < n_keep:
                rows[i] = (
                    *(m.base_accel for m in meas),
                    *(m.payload_accel for m in meas),
                    *(m.chamber_pressure for m in meas),
                    *true_p,
                    *desired,
                    *commands,
                )
            if progress is not None and i % 1000 == 999:
                progress(1000)
        channels = {'time': np.arange(n_keep) / fs}
        for j, name in enumerate(MOUNT_CHANNELS):
            channels[name] = np.ascontiguousarray(rows[:, 4 * j : 4 * j + 4])
        return TableResult(fs, channels, warp[:, 0].copy(), warp[:, 1].copy())

    def _check(self, meas: Sequence[Any], limit: float, t: float) -> None:
        for m in meas:
            if not abs(m.payload_accel) < limit:
                raise InstabilityError(
                    f'payload acceleration reached {m.payload_accel:.3g} m/s^2 at t = {t:.3f} s '
                    f'(limit {limit:g}): the {self.structure} loop of the table is unstable'
                )


def _supervisors(values: GraphValues, plant: TablePlant) -> list[ValveSupervisor]:
    """Each mount's compensator under its supervisor, as ``actuator_compensator`` builds it."""
    comp = values['actuator_compensator']
    return [
        ValveSupervisor(
            PressureCompensator(compensator_config(comp)),
            int(round(1e9 / comp['sample_rate'])),
            int(comp['stale_samples']),
            comp['input_timeout'],
            clock=lambda: plant.time,
        )
        for _ in range(4)
    ]


def build_controller(values: GraphValues, structure: str) -> Controller:
    """The control structure ``structure`` ('modal' or 'per_mount') for ``values``.

    Modal: the ``table_controller`` section alone (the node of that name reads only it).
    Per mount: four copies of ``state_estimator`` and ``tdc_controller`` (the nodes the
    per-mount graph runs), with the gain of ``table_controller`` (``gain_fraction`` or
    ``per_mount_gain``, decision T4).
    """
    if structure not in STRUCTURES:
        raise ParameterError(
            f'structure must be one of {", ".join(STRUCTURES)}, got {structure!r}'
        )
    knowledge = values['table_controller']
    if structure == 'modal':
        return build_modal_controller(knowledge)
    model = table_model(knowledge)
    config = per_mount_tdc_config(model, tdc_config(values['tdc_controller']), knowledge)
    est = estimator_config(values['state_estimator'])
    return PerMountController(
        [StateEstimator(est) for _ in range(4)], [TimeDelayController(config) for _ in range(4)]
    )


def build_table_loop(
    values: GraphValues,
    structure: str | None = None,
    floor: FloorMotion | None = None,
    tdc: bool = True,
) -> TableLoop:
    """The table's closed loop for ``values`` (``structure`` defaults to the configured one).

    With ``tdc`` the TDCs are on from the start (as ``ClosedLoop`` for the active scenarios);
    otherwise the table is passive (valves at bias).
    """
    plant_values = values['plant_sim']
    plant = build_table(plant_values, floor)
    controller = build_controller(
        values, structure or str(values['table_controller']['structure'])
    )
    compensators = _supervisors(values, plant) if plant_values['actuator'] == 'valve' else None
    loop = TableLoop(
        plant,
        controller,
        compensators,
        command_latency=int(plant_values['command_latency']),
        static_pressures=plant.params.static_pressures,
    )
    if tdc:
        controller.enable(immediately=True)
    return loop


def linearise_table(loop: TableLoop, epsilon: float = 1e-6) -> np.ndarray:
    """One-sample transition matrix of the table loop with zero floor motion and no noise.

    As :func:`~pneutdc_analysis.simulator.linearise`: the loop is modified; the plant must
    have a floor of zero motion and noise-free sensors, and the TDCs must be fully on.
    """
    plant = loop.plant
    if np.any(plant.floor.acceleration != 0.0):
        raise ParameterError('linearise_table needs a table with zero floor motion')
    if plant.noise.payload_accel_noise or plant.noise.pressure_noise:
        raise ParameterError('linearise_table needs noise-free sensors')
    if any(b != 1.0 for b in loop.controller.blends):
        raise ParameterError('linearise_table needs the TDCs fully enabled (ramp finished)')
    loop.exact_pressure()
    if loop.compensators is not None:
        loop.step()  # engage the compensators (bumpless start)
    return transition_matrix(loop, epsilon)


def _linear_values(values: GraphValues) -> GraphValues:
    out = {node: dict(v) for node, v in values.items()}
    out['plant_sim'].update(
        ground_kind='none',
        payload_accel_noise=0.0,
        base_accel_noise=0.0,
        pressure_noise=0.0,
        amplitude_exponent=0.0,
    )
    return out


def table_poles(values: GraphValues, structure: str) -> Poles:
    """Discrete closed-loop poles of the table loop with ``structure``.

    Floor motion and sensor noise do not affect the poles and are switched off. Poles within
    :data:`~pneutdc_analysis.stability.MARGINAL_TOLERANCE` of z = 1 are counted as marginal:
    the static height, pitch and roll that the modified integrators cannot see (three), and
    with the per-mount structure the warp of the chamber pressures (a fourth).
    """
    linear = _linear_values(values)
    plant_values = linear['plant_sim']
    table = build_table_parameters(plant_values)
    floor = build_floor(plant_values, table, duration=1.0)
    loop = build_table_loop(linear, structure, floor)
    poles = np.linalg.eigvals(linearise_table(loop))
    near_one = np.abs(poles - 1.0) < MARGINAL_TOLERANCE
    others = np.abs(poles[~near_one])
    radius = float(others.max()) if others.size else 0.0
    return Poles(poles=poles, marginal=int(near_one.sum()), radius=radius)


def simulate_table(
    values: GraphValues,
    structure: str | None,
    duration: float,
    settle: float = 10.0,
    keep: float | None = None,
    tdc: bool = True,
    progress: Any = None,
    floor: FloorMotion | None = None,
) -> TableResult:
    """Run the table for ``settle`` + ``duration`` seconds; return the record with metadata.

    ``structure`` None takes the configured one; ``tdc`` False runs the passive table.
    """
    loop = build_table_loop(values, structure, floor, tdc=tdc)
    t0 = time.perf_counter()
    result = loop.run(duration, settle, keep=keep, progress=progress)
    wall = time.perf_counter() - t0
    plant = loop.plant
    controller = loop.controller
    result.meta.update(
        structure=loop.structure if tdc else 'passive',
        duration=duration,
        settle=settle,
        wall_time=wall,
        real_time_factor=(duration + settle) / wall if wall > 0 else None,
        floor=plant.floor.description,
        tdc_gains=[t.config.gain for t in controller.tdcs] if tdc else None,
        tdc_warnings=sorted({w for t in controller.tdcs for w in t.config.warnings}),
        valve_saturations=[a.saturations for a in plant.actuators],
        tdc_limited=controller.limited,
        tdc_fault=controller.fault,
        compensator_faults=[c.fault for c in loop.compensators]
        if loop.compensators is not None
        else None,
    )
    return result
