"""The two control structures of the four-mount table, as ROS-free cores (``docs/table.md``).

*Per mount* (:class:`PerMountController`): four copies of the single-mount chain, each mount's
:class:`~pneutdc_controller.estimator.StateEstimator` and
:class:`~pneutdc_controller.tdc.TimeDelayController` on its own accelerometer and chamber
pressure. Each TDC treats the coupling through the top as part of the unknown dynamics. One
gain b serves every mode a mount takes part in, so Eq. (10) has to hold for the lightest of
them: with B = Ap E M^-1 E^T the mount accelerations per unit chamber pressures, b < m_min / Ap
with m_min = 1 / lambda_max(E M^-1 E^T) (:attr:`TableModel.lightest_mount_mass`). The warp
combination of the four pressures moves nothing, so no TDC sees it: it is a marginal mode.

*Modal* (:class:`ModalController`): heave, pitch and roll of the top about its centre of gravity
from the four accelerometers (the sensing matrix G = (E^T E)^-1 E^T of the mount positions,
:mod:`pneutdc_common.rigid`), one estimator and one TDC per mode, each with its own reference
model and its own gain bound, and an actuation matrix T that maps the three modal pressures to
four chamber pressures with no warp component. About the CoG the mass matrix is
diag(M, J_pitch, J_roll), and T = A^-1 E (E^T E)^-1 D makes the input matrix diagonal,
E^T A T = D: mode j obeys M_j q_j'' = D_j pi_j + (unknown dynamics), so Eq. (10) gives
b_j < M_j / D_j, the modal mass or inertia over the effective area D_j. Each column of T is
scaled so that its largest entry is 1 (a modal pressure of 1 Pa puts at most 1 Pa in a
chamber; for a symmetric table heave is +1 Pa in all four). The TDC's u(t - L) is the modal
pressure measured, pi = D^-1 E^T A p (decision D3), paired with the modal acceleration in one
estimator per mode (decision D4).

In the TDC's configuration (:class:`~pneutdc_controller.tdc.TdcConfig`) a mode's
``payload_mass`` is M_j [kg or kg m^2] and its ``piston_area`` is D_j [m^2 or m^3], so the
gain checks of Eq. (10) hold in modal units.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields, replace
import math
from typing import Any

import numpy as np

from pneutdc_common.conventions import ACCEL_PARAMETERS, PRESSURE_PARAMETERS, STAMP_PARAMETERS
from pneutdc_common.errors import ParameterError
from pneutdc_common.paramspec import ParamSpec
from pneutdc_common.rigid import (
    MODE_NAMES,
    MOUNT_NAMES,
    cog_reach,
    kinematic_matrix,
    mount_positions,
    sensing_matrix,
    warp_combination,
)
from pneutdc_common.shared import MANAGED_PARAMETERS
from pneutdc_common.state import Stateful, concat_state, split_state
from pneutdc_common.validation import as_finite, as_positive
from pneutdc_controller.config import ESTIMATOR_PARAMETERS, TDC_PARAMETERS
from pneutdc_controller.estimator import EstimatorConfig, StateEstimator
from pneutdc_controller.tdc import TdcConfig, TimeDelayController

__all__ = [
    'MODAL_DEFAULTS',
    'MODAL_ONLY',
    'PER_MOUNT_ONLY',
    'STRUCTURES',
    'TABLE_CONTROLLER_NODE_PARAMETERS',
    'TABLE_CONTROLLER_PARAMETERS',
    'ModalController',
    'ModalDecomposition',
    'PerMountController',
    'TableModel',
    'build_modal_controller',
    'modal_base_tdc_config',
    'modal_estimator_configs',
    'modal_tdc_configs',
    'per_mount_tdc_config',
    'structure_parameter_problem',
    'table_model',
]

#: The control structures of the four-mount table.
STRUCTURES = ('modal', 'per_mount')

S = ParamSpec

#: The modal structure's defaults per mode: (gain fraction, low-pass cut-off [Hz], low-pass
#: order). Every mode keeps the paper's settings: Eq. (10) at its bound and the 40 Hz
#: second-order Butterworth of ``state_estimator`` (docs/table.md: what changes pitch and
#: roll).
MODAL_DEFAULTS: dict[str, tuple[float, float, int]] = {
    'heave': (1.0, 40.0, 2),
    'pitch': (1.0, 40.0, 2),
    'roll': (1.0, 40.0, 2),
}

#: Parameters of the four-mount table's controller side: the structure, the controller's
#: knowledge of the top (defaults equal the plant's), the modal reference models and gains.
#: The estimator and TDC settings not named here are those of ``state_estimator`` and
#: ``tdc_controller``.
TABLE_CONTROLLER_PARAMETERS: tuple[ParamSpec, ...] = (
    S(
        'structure',
        'modal',
        'modal: one TDC per heave, pitch, roll; per_mount: four single-mount chains',
        choices=STRUCTURES,
        read_only=True,
    ),
    S('mass', 348.0, "controller's value of the top's mass M", 'kg', 1e-3, 1e6, read_only=True),
    S(
        'inertia_pitch',
        41.76,
        "controller's value of J about the y axis through the centre of gravity",
        'kg m^2',
        1e-6,
        1e6,
        read_only=True,
    ),
    S(
        'inertia_roll',
        23.49,
        "controller's value of J about the x axis through the centre of gravity",
        'kg m^2',
        1e-6,
        1e6,
        read_only=True,
    ),
    S(
        'cog_x',
        0.08,
        "controller's value of the centre of gravity's x offset from the mounts centre",
        'm',
        -10.0,
        10.0,
        read_only=True,
    ),
    S(
        'cog_y',
        -0.05,
        "controller's value of the centre of gravity's y offset from the mounts centre",
        'm',
        -10.0,
        10.0,
        read_only=True,
    ),
    S('mount_x', 0.5, 'the mounts are at x = +-mount_x', 'm', 1e-3, 10.0, read_only=True),
    S('mount_y', 0.35, 'the mounts are at y = +-mount_y', 'm', 1e-3, 10.0, read_only=True),
    S(
        'piston_area',
        2.518e-3,
        "controller's value of Ap of every mount",
        'm^2',
        1e-6,
        10.0,
        read_only=True,
    ),
    S(
        'gain_fraction',
        1.0,
        'per_mount: b of every mount TDC over its Eq. (10) bound m_min / Ap (the modal gains '
        'are heave/pitch/roll_gain_fraction); stable range (0, 2)',
        '',
        1e-3,
        1.999,
        read_only=True,
    ),
    S(
        'per_mount_gain',
        0.0,
        'per_mount: b of every mount TDC; 0: gain_fraction x m_min / Ap (Eq. 10 for the '
        'lightest mode a mount takes part in)',
        'Pa s^2/m',
        0.0,
        1e7,
        read_only=True,
    ),
    *(
        spec
        for mode in MODE_NAMES
        for spec in (
            S(
                f'{mode}_reference_frequency',
                0.5,
                f'modal: fm of the {mode} reference model',
                'Hz',
                1e-3,
                100.0,
                read_only=True,
            ),
            S(
                f'{mode}_reference_damping',
                1.0,
                f'modal: zeta of the {mode} reference model',
                '',
                0.0,
                10.0,
                read_only=True,
            ),
            S(
                f'{mode}_gain_fraction',
                MODAL_DEFAULTS[mode][0],
                f'modal: b of the {mode} TDC over its Eq. (10) bound M_j / D_j; stable '
                'range (0, 2)',
                '',
                1e-3,
                1.999,
                read_only=True,
            ),
            S(
                f'{mode}_lowpass_cutoff',
                MODAL_DEFAULTS[mode][1],
                f'modal: Butterworth cut-off of the {mode} estimator on its (acceleration, '
                'pressure) pair; 0 disables it (docs/table.md: the trade-off)',
                'Hz',
                0.0,
                1e4,
                read_only=True,
            ),
            S(
                f'{mode}_lowpass_order',
                MODAL_DEFAULTS[mode][2],
                f'modal: Butterworth order of the {mode} estimator',
                '',
                1.0,
                8.0,
                read_only=True,
            ),
        )
    ),
)


def _named(specs: Sequence[ParamSpec], *names: str) -> tuple[ParamSpec, ...]:
    by_name = {s.name: s for s in specs}
    return tuple(by_name[n] for n in names)


#: The modal structure's estimator and TDC settings shared by its three modes (the same
#: names and defaults as ``state_estimator``'s and ``tdc_controller``'s, but its own: the
#: modal controller is one node, ``table_controller``, and reads only its own section).
MODAL_PARAMETERS: tuple[ParamSpec, ...] = _named(
    ESTIMATOR_PARAMETERS, 'integrator_corner', 'integrator_method', 'filter_pressure'
) + _named(
    TDC_PARAMETERS,
    'delay_samples',
    'delayed_input',
    'output_limit',
    'ramp_time',
    'divergence_accel',
    'divergence_time',
    'windup_margin',
)

#: What only the ``table_controller`` node reads (its inputs, its safety, its lifecycle);
#: the offline table simulator does not use these.
MODAL_NODE_PARAMETERS: tuple[ParamSpec, ...] = (
    *(
        S(
            f'static_pressure_{mount}',
            0.0,
            f'absolute static pressure P0 of mount {mount}: its chamber/pressure minus this is '
            'its dynamic pressure (pneutdc-launch --table sets it from the plant; 0: not '
            'given, the node does not configure)',
            'Pa',
            0.0,
            2.0e6,
            read_only=True,
        )
        for mount in MOUNT_NAMES
    ),
    S(
        'stale_samples',
        5,
        'a mount channel missing for more than this many samples is stale: the modal TDCs '
        'trip off (valves to bias) and diagnostics say which topic',
        'samples',
        1.0,
        1000.0,
        read_only=True,
    ),
    *_named(ESTIMATOR_PARAMETERS, 'stale_time', 'input_timeout', 'accel_range', 'pressure_range'),
    _named(TDC_PARAMETERS, 'enabled')[0],
    *ACCEL_PARAMETERS,
    *PRESSURE_PARAMETERS,
    *STAMP_PARAMETERS,
    *MANAGED_PARAMETERS,
)


@dataclass(frozen=True)
class TableModel:
    """The controller's knowledge of the top (SI units).

    Parameters
    ----------
    mass : float
        M [kg].
    inertia_pitch, inertia_roll : float
        J about the CoG axes parallel to y and x [kg m^2].
    cog_x, cog_y : float
        CoG offset from the mounts' centre [m].
    mount_x, mount_y : float
        Mounts at (+-mount_x, +-mount_y) [m].
    piston_area : float
        Ap of every mount [m^2].

    Examples
    --------
    >>> m = TableModel()
    >>> [round(b) for b in m.gain_bounds]         # Eq. (10) per mode: M_j / D_j
    [45015, 8292, 6663]
    >>> round(m.lightest_mount_mass, 1)            # kg: per-mount b < m_min / Ap
    39.5
    """

    mass: float = 348.0
    inertia_pitch: float = 41.76
    inertia_roll: float = 23.49
    cog_x: float = 0.08
    cog_y: float = -0.05
    mount_x: float = 0.5
    mount_y: float = 0.35
    piston_area: float = 2.518e-3

    def __post_init__(self) -> None:
        as_positive('mass', self.mass, 'kg')
        as_positive('inertia_pitch', self.inertia_pitch, 'kg m^2')
        as_positive('inertia_roll', self.inertia_roll, 'kg m^2')
        as_finite('cog_x', self.cog_x, 'm')
        as_finite('cog_y', self.cog_y, 'm')
        as_positive('piston_area', self.piston_area, 'm^2')
        as_positive('mount_x', self.mount_x, 'm')
        as_positive('mount_y', self.mount_y, 'm')
        pattern = self.force_patterns
        if np.any(pattern[:, 0] <= 0.0):
            reach = cog_reach(self.cog_x, self.cog_y, self.mount_x, self.mount_y)
            raise ParameterError(
                f'cog_x = {self.cog_x:g} m, cog_y = {self.cog_y:g} m: |cog_x| / mount_x + '
                f'|cog_y| / mount_y must be < 1 (heave would pull on a mount), got {reach:.3g}'
            )

    @property
    def positions(self) -> np.ndarray:
        """Mount positions (4, 2) [m]."""
        return mount_positions(self.mount_x, self.mount_y)

    @property
    def kinematics(self) -> np.ndarray:
        """E about the CoG (4, 3): mount displacement = E [z_cog, theta, phi]."""
        return kinematic_matrix(self.positions, (self.cog_x, self.cog_y))

    @property
    def modal_masses(self) -> np.ndarray:
        """M_j: mass and inertias of heave, pitch, roll about the CoG [kg, kg m^2, kg m^2]."""
        return np.array([self.mass, self.inertia_pitch, self.inertia_roll])

    @property
    def force_patterns(self) -> np.ndarray:
        """E (E^T E)^-1 (4, 3): mount forces giving a unit modal force, no warp [1, 1/m]."""
        e = self.kinematics
        return e @ np.linalg.inv(e.T @ e)

    @property
    def lightest_mount_mass(self) -> float:
        """m_min = 1 / lambda_max(E M^-1 E^T): the lightest mode seen at a mount [kg]."""
        e = self.kinematics
        mobility = e @ np.diag(1.0 / self.modal_masses) @ e.T
        return 1.0 / float(np.max(np.linalg.eigvalsh(mobility)))

    @property
    def actuation(self) -> np.ndarray:
        """T (4, 3): chamber pressures [Pa] per modal pressure [Pa]; no warp, max |T_ij| = 1."""
        pattern = self.force_patterns / self.piston_area
        return pattern / np.max(np.abs(pattern), axis=0)

    @property
    def effective_areas(self) -> np.ndarray:
        """D_j = (E^T A T)_jj: modal force per modal pressure [m^2, m^3, m^3]."""
        return np.diag(self.kinematics.T @ (self.piston_area * self.actuation))

    @property
    def gain_bounds(self) -> np.ndarray:
        """M_j / D_j, the Eq. (10) bound of each mode's TDC gain [Pa s^2/m, Pa s^2/rad]."""
        return self.modal_masses / self.effective_areas

    @property
    def arms(self) -> np.ndarray:
        """Largest distance of a mount from the CoG along x and y (1 for heave) [-, m, m]."""
        e = self.kinematics
        return np.array([1.0, np.max(np.abs(e[:, 1])), np.max(np.abs(e[:, 2]))])


class ModalDecomposition:
    """Sensing and actuation matrices of the modal structure (stateless, floats in and out).

    Parameters
    ----------
    model : TableModel
        The controller's knowledge of the top.

    Examples
    --------
    >>> d = ModalDecomposition(TableModel(cog_x=0.0, cog_y=0.0))
    >>> d.modal_accel([1.0, 1.0, 1.0, 1.0])                  # heave only
    [1.0, 0.0, 0.0]
    >>> d.chamber_pressures([2.0, 0.0, 0.0])
    [2.0, 2.0, 2.0, 2.0]
    >>> d.warp([1.0, -1.0, -1.0, 1.0])
    1.0
    """

    def __init__(self, model: TableModel) -> None:
        self.model = model
        e = model.kinematics
        area = model.piston_area
        self.sensing = sensing_matrix(e)
        self.actuation = model.actuation
        d = model.effective_areas
        self.pressure_projection = (e.T * area) / d[:, None]
        self.warp_row = warp_combination(e)
        self._g = [tuple(float(v) for v in row) for row in self.sensing]
        self._p = [tuple(float(v) for v in row) for row in self.pressure_projection]
        self._t = [tuple(float(v) for v in row) for row in self.actuation]
        self._w = tuple(float(v) for v in self.warp_row)

    def modal_accel(self, accels: Sequence[float]) -> list[float]:
        """[z_cog'', theta'', phi''] [m/s^2, rad/s^2] from the four mount accelerations."""
        a0, a1, a2, a3 = accels
        return [g0 * a0 + g1 * a1 + g2 * a2 + g3 * a3 for g0, g1, g2, g3 in self._g]

    def modal_pressure(self, pressures: Sequence[float]) -> list[float]:
        """The modal pressures pi = D^-1 E^T A p [Pa] that the chamber pressures produce."""
        p0, p1, p2, p3 = pressures
        return [c0 * p0 + c1 * p1 + c2 * p2 + c3 * p3 for c0, c1, c2, c3 in self._p]

    def chamber_pressures(self, modal: Sequence[float]) -> list[float]:
        """Chamber pressures p = T pi [Pa] for the modal pressures [Pa] (no warp)."""
        h, p, r = modal
        return [t0 * h + t1 * p + t2 * r for t0, t1, t2 in self._t]

    def warp(self, pressures: Sequence[float]) -> float:
        """Amplitude of the warp pattern in four chamber pressures [Pa]."""
        return sum(w * p for w, p in zip(self._w, pressures, strict=True))


def _tdc_parts(
    estimators: Sequence[StateEstimator], tdcs: Sequence[TimeDelayController]
) -> list[Stateful]:
    return [*estimators, *tdcs]


class ModalController:
    """Heave, pitch and roll TDC of the top (the modal structure), one sample at a time.

    Parameters
    ----------
    decomposition : ModalDecomposition
        Sensing and actuation matrices.
    estimators : sequence of three StateEstimator
        One per mode (heave, pitch, roll), on the (modal acceleration, modal pressure) pair.
    tdcs : sequence of three TimeDelayController
        One per mode, configured by :func:`modal_tdc_configs`.

    Notes
    -----
    A fault of one mode's TDC (divergence) trips the other two at the same sample: the top is
    one body. :meth:`enable` re-arms all three.
    """

    def __init__(
        self,
        decomposition: ModalDecomposition,
        estimators: Sequence[StateEstimator],
        tdcs: Sequence[TimeDelayController],
    ) -> None:
        if len(estimators) != 3 or len(tdcs) != 3:
            raise ParameterError('the modal controller needs 3 estimators and 3 TDCs')
        self.decomposition = decomposition
        self.estimators = list(estimators)
        self.tdcs = list(tdcs)
        self.references = [0.0, 0.0, 0.0]
        #: Modal demands of the last sample [Pa].
        self.modal_demand = [0.0, 0.0, 0.0]
        self._origin: str | None = None

    @property
    def blends(self) -> list[float]:
        """The ramp factor each mount's compensator sees (the largest of the three)."""
        b = max(t.blend for t in self.tdcs)
        return [b, b, b, b]

    @property
    def fault(self) -> str | None:
        """Why the modes tripped: the mode that tripped first and its reason (None if none)."""
        if all(t.fault is None for t in self.tdcs):
            return None
        if self._origin is not None:
            return self._origin
        for mode, tdc in zip(MODE_NAMES, self.tdcs, strict=True):
            if tdc.fault is not None:
                return f'{mode}: {tdc.fault}'
        return None  # pragma: no cover

    @property
    def limited(self) -> int:
        """Samples at the output limit, summed over the modes."""
        return sum(t.limited for t in self.tdcs)

    @property
    def enabled(self) -> bool:
        """True when the three TDCs are switched on (the output may still be ramping)."""
        return all(t.enabled for t in self.tdcs)

    @property
    def active(self) -> bool:
        """True while any mode's output is not identically zero."""
        return any(t.active for t in self.tdcs)

    @property
    def trips(self) -> int:
        """Trips recorded by the modes' fault latches (one fault trips all three: T6)."""
        return sum(len(t.latch.trips) for t in self.tdcs)

    def enable(self, immediately: bool = False) -> None:
        """Switch all three TDCs on (bumpless unless ``immediately``); clears a fault."""
        self._origin = None
        for t in self.tdcs:
            t.enable(immediately)

    def trip(self, reason: str, stamp_ns: int | None = None) -> None:
        """Switch all three off at once for ``reason`` (latched until :meth:`enable`).

        For what the node finds (a stale or silent input, a compensator in its safe state);
        the divergence of a mode trips the others in :meth:`step`.
        """
        if self._origin is None:
            self._origin = reason
        for t in self.tdcs:
            t.trip(reason, immediately=True, stamp_ns=stamp_ns)
        self.modal_demand = [0.0, 0.0, 0.0]

    def reset(self) -> None:
        """Start from rest: estimators and delay lines cleared, the TDCs off."""
        for est in self.estimators:
            est.reset()
        for t in self.tdcs:
            t.reset()
        self.modal_demand = [0.0, 0.0, 0.0]

    def disable(self, immediately: bool = False) -> None:
        """Switch all three off."""
        for t in self.tdcs:
            t.disable(immediately)

    def get_state(self) -> list[float]:
        """Estimators (heave, pitch, roll), then the TDCs' delay lines (Stateful)."""
        return concat_state(_tdc_parts(self.estimators, self.tdcs))

    def set_state(self, values: Sequence[float]) -> None:
        """Set the state from :meth:`get_state`'s layout."""
        split_state(_tdc_parts(self.estimators, self.tdcs), values)

    def step(self, accels: Sequence[float], pressures: Sequence[float]) -> list[float]:
        """Desired chamber pressures [Pa] from the four mount accelerations and pressures.

        Parameters
        ----------
        accels : sequence of four float
            Measured payload accelerations at the mounts [m/s^2].
        pressures : sequence of four float
            Measured dynamic chamber pressures [Pa].
        """
        dec = self.decomposition
        accel = dec.modal_accel(accels)
        pressure = dec.modal_pressure(pressures)
        demand = self.modal_demand
        for j, (est, tdc) in enumerate(zip(self.estimators, self.tdcs, strict=True)):
            x, v, a, p = est.step(accel[j], pressure[j])
            demand[j] = tdc.step(x, v, a, p, self.references[j])
        if self._origin is None and any(t.fault is not None for t in self.tdcs):
            self._origin = self.fault
            for t in self.tdcs:
                if t.fault is None:
                    t.trip(f'another mode tripped ({self._origin})', immediately=True)
        if self._origin is not None:
            demand = [0.0, 0.0, 0.0]
            self.modal_demand = demand
        return dec.chamber_pressures(demand)


class PerMountController:
    """Four single-mount chains (the per-mount structure), stepped together.

    Parameters
    ----------
    estimators : sequence of four StateEstimator
        One per mount, order :data:`~pneutdc_common.rigid.MOUNT_NAMES`.
    tdcs : sequence of four TimeDelayController
        One per mount, configured by :func:`per_mount_tdc_config`.

    Notes
    -----
    The mounts do not know of each other, as four copies of the node chain under their own
    namespaces would not: a fault trips only its own mount.
    """

    def __init__(
        self, estimators: Sequence[StateEstimator], tdcs: Sequence[TimeDelayController]
    ) -> None:
        if len(estimators) != 4 or len(tdcs) != 4:
            raise ParameterError('the per-mount controller needs 4 estimators and 4 TDCs')
        self.estimators = list(estimators)
        self.tdcs = list(tdcs)
        self.references = [0.0, 0.0, 0.0, 0.0]

    @property
    def blends(self) -> list[float]:
        """Each mount's TDC ramp factor."""
        return [t.blend for t in self.tdcs]

    @property
    def fault(self) -> str | None:
        """The first mount's fault (None when none tripped)."""
        for name, tdc in zip(MOUNT_NAMES, self.tdcs, strict=True):
            if tdc.fault is not None:
                return f'mount {name}: {tdc.fault}'
        return None

    @property
    def limited(self) -> int:
        """Samples at the output limit, summed over the mounts."""
        return sum(t.limited for t in self.tdcs)

    def enable(self, immediately: bool = False) -> None:
        """Switch the four TDCs on."""
        for t in self.tdcs:
            t.enable(immediately)

    def disable(self, immediately: bool = False) -> None:
        """Switch the four off."""
        for t in self.tdcs:
            t.disable(immediately)

    def get_state(self) -> list[float]:
        """Estimators (four mounts), then the TDCs' delay lines (Stateful)."""
        return concat_state(_tdc_parts(self.estimators, self.tdcs))

    def set_state(self, values: Sequence[float]) -> None:
        """Set the state from :meth:`get_state`'s layout."""
        split_state(_tdc_parts(self.estimators, self.tdcs), values)

    def step(self, accels: Sequence[float], pressures: Sequence[float]) -> list[float]:
        """Each mount's Eq. (9) on its own measurements: desired chamber pressures [Pa]."""
        out = []
        for i, (est, tdc) in enumerate(zip(self.estimators, self.tdcs, strict=True)):
            x, v, a, p = est.step(accels[i], pressures[i])
            out.append(tdc.step(x, v, a, p, self.references[i]))
        return out


def table_model(values: Mapping[str, Any]) -> TableModel:
    """The controller's :class:`TableModel` from ``table_controller`` parameter values."""
    return TableModel(
        mass=values['mass'],
        inertia_pitch=values['inertia_pitch'],
        inertia_roll=values['inertia_roll'],
        cog_x=values['cog_x'],
        cog_y=values['cog_y'],
        mount_x=values['mount_x'],
        mount_y=values['mount_y'],
        piston_area=values['piston_area'],
    )


def modal_tdc_configs(
    model: TableModel, base: TdcConfig, values: Mapping[str, Any]
) -> list[TdcConfig]:
    """Heave, pitch and roll TDC configs: ``base`` with each mode's gain and reference model.

    b_j = ``<mode>_gain_fraction`` x M_j / D_j; ``payload_mass`` and ``piston_area`` become
    M_j and D_j (Eq. 10 in modal units); the divergence threshold of a rotation is ``base``'s
    divided by the mode's arm, so the same acceleration at the farthest mount trips it.
    """
    out = []
    masses, areas, arms = model.modal_masses, model.effective_areas, model.arms
    for j, mode in enumerate(MODE_NAMES):
        fraction = float(values[f'{mode}_gain_fraction'])
        if not 0.0 < fraction < 2.0:
            raise ParameterError(f'{mode}_gain_fraction must be in (0, 2), got {fraction:g}')
        out.append(
            replace(
                base,
                gain=fraction * float(masses[j] / areas[j]),
                reference_frequency=values[f'{mode}_reference_frequency'],
                reference_damping=values[f'{mode}_reference_damping'],
                payload_mass=float(masses[j]),
                piston_area=float(areas[j]),
                divergence_accel=base.divergence_accel / float(arms[j]),
            )
        )
    return out


def modal_estimator_configs(values: Mapping[str, Any]) -> list[EstimatorConfig]:
    """Heave, pitch and roll estimator configs from ``table_controller`` values.

    Each mode has its own low-pass (``<mode>_lowpass_cutoff``, ``<mode>_lowpass_order``) on
    its (acceleration, pressure) pair (decision D4); the modified integrator (Eq. 12) and the
    pressure filtering are common.
    """
    return [
        EstimatorConfig(
            sample_rate=values['sample_rate'],
            lowpass_cutoff=values[f'{mode}_lowpass_cutoff'],
            lowpass_order=int(values[f'{mode}_lowpass_order']),
            integrator_corner=values['integrator_corner'],
            integrator_method=values['integrator_method'],
            filter_pressure=values['filter_pressure'],
        )
        for mode in MODE_NAMES
    ]


def modal_base_tdc_config(values: Mapping[str, Any]) -> TdcConfig:
    """The TDC settings the three modes share (delay, limits, ramp, divergence), Eq. (9).

    The gain, reference model and Eq. (10) bound of each mode come on top of it
    (:func:`modal_tdc_configs`).
    """
    return TdcConfig(
        gain=1.0,  # (each mode's own, below)
        delay_samples=int(values['delay_samples']),
        delayed_input=values['delayed_input'],
        output_limit=values['output_limit'],
        ramp_time=values['ramp_time'],
        divergence_accel=values['divergence_accel'],
        divergence_time=values['divergence_time'],
        windup_margin=values['windup_margin'],
        sample_rate=values['sample_rate'],
    )


def build_modal_controller(values: Mapping[str, Any]) -> ModalController:
    """The modal structure of ``table_controller`` values (with the shared ``sample_rate``).

    The object both the ``table_controller`` node and the offline table simulator step.
    """
    model = table_model(values)
    configs = modal_tdc_configs(model, modal_base_tdc_config(values), values)
    return ModalController(
        ModalDecomposition(model),
        [StateEstimator(c) for c in modal_estimator_configs(values)],
        [TimeDelayController(c) for c in configs],
    )


def per_mount_tdc_config(
    model: TableModel, base: TdcConfig, values: Mapping[str, Any]
) -> TdcConfig:
    """Each mount's TDC config: ``base`` with b = per_mount_gain or gain_fraction m_min / Ap.

    ``payload_mass`` becomes m_min (:attr:`TableModel.lightest_mount_mass`), so a gain at or
    above 2 m_min / Ap is refused.
    """
    m_min = model.lightest_mount_mass
    gain = float(values['per_mount_gain'])
    if gain == 0.0:
        gain = float(values['gain_fraction']) * m_min / model.piston_area
    if not math.isfinite(gain) or gain <= 0.0:
        raise ParameterError(f'per_mount_gain must be > 0 Pa s^2/m, got {gain:g}')
    return replace(base, gain=gain, payload_mass=m_min, piston_area=model.piston_area)


#: Every parameter of the ``table_controller`` section and node: the structure, the
#: knowledge of the top, the modal settings, and what only the node reads.
TABLE_CONTROLLER_NODE_PARAMETERS: tuple[ParamSpec, ...] = (
    TABLE_CONTROLLER_PARAMETERS + MODAL_PARAMETERS + MODAL_NODE_PARAMETERS
)

#: ``table_controller`` parameters that only the per-mount structure reads (its gain).
PER_MOUNT_ONLY: tuple[str, ...] = ('gain_fraction', 'per_mount_gain')
#: ``table_controller`` parameters that only the modal structure reads.
MODAL_ONLY: tuple[str, ...] = tuple(
    s.name
    for s in TABLE_CONTROLLER_NODE_PARAMETERS
    if s.name not in PER_MOUNT_ONLY
    and s.name not in ('structure', *(f.name for f in fields(TableModel)))
)


def structure_parameter_problem(structure: str, given: Sequence[str]) -> str | None:
    """Why ``table_controller`` parameters given by name do not fit ``structure`` (None: fit).

    The knowledge of the top serves both structures; the gain of the four mount TDCs only
    the per-mount one (it runs today's ``tdc_controller`` nodes), the modal settings only the
    modal one. A value the chosen structure does not read would be silently ignored.

    Examples
    --------
    >>> structure_parameter_problem('modal', ['mass', 'pitch_gain_fraction']) is None
    True
    >>> print(structure_parameter_problem('modal', ['per_mount_gain'])[:61])
    table_controller.per_mount_gain is read by the per_mount stru
    """
    if structure not in STRUCTURES:
        return f'structure must be one of {", ".join(STRUCTURES)}, got {structure!r}'
    other = MODAL_ONLY if structure == 'per_mount' else PER_MOUNT_ONLY
    wrong = [name for name in given if name in other]
    if not wrong:
        return None
    names = ', '.join(f'table_controller.{n}' for n in wrong)
    which = 'modal' if structure == 'per_mount' else 'per_mount'
    verb = 'is' if len(wrong) == 1 else 'are'
    return f'{names} {verb} read by the {which} structure only, and the structure is {structure}'
