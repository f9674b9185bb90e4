"""The whole table: a rigid top on four isolators of Eq. (2)/(3), stepped one sample at a time.

The paper treats one isolator carrying a quarter of the payload. Here the payload is a rigid
top of mass M with inertias J_pitch, J_roll about its centre of gravity (CoG), carried by four
air springs at the mounts (:data:`pneutdc_common.rigid.MOUNT_NAMES`). Each mount is the
isolator of Eq. (2), with its own valve-tube-chamber and sensors: the force it puts on the top is

    F_i = -c_d (w_i' - b_i') - k_i (w_i - b_i) + Ap p_i,      k_i = kappa P0_i Ap^2 / V + k_d

with w_i the top's motion at the mount (:mod:`pneutdc_common.rigid`: w = E q, q = [z, theta,
phi] about the mounts' centre O), b_i the floor under it and p_i its dynamic chamber pressure.
The top obeys

    M_O q'' = E^T F,     M_O = M [1, cx, cy]^T [1, cx, cy] + diag(0, J_pitch, J_roll)

(cx, cy the CoG offset from O). The static loads F0 are the ones without warp (the least-squares
solution of E^T F0 = M g [1, cx, cy]), and each static pressure follows its load, with the
gauge pressure proportional to it: P0_i = P_atm + (P0 - P_atm) F0_i / (m g), m and P0 the
reference mount of Table 1 (87 kg at 3.51e5 Pa). A heavier mount is stiffer.

**Exact discretisation, as for the single mount.** In the relative coordinate r = q - G b (G the
sensing matrix, G b the floor's heave, pitch and roll) the floor enters through its
acceleration, except for its warp s = c b (:func:`~pneutdc_common.rigid.warp_combination`),
which loads the springs directly:

    M_O (r'' + G b'') = -C_q r' - K_q r + E^T C w s' + E^T K w s + E^T A p

(C_q = E^T C E, K_q = E^T K E, w the warp pattern). Over each sample the floor accelerations
are the cubic through samples k-1..k+2 and the pressures straight lines, and the update is the
exact solution (an augmented matrix exponential computed once), with [s, s'] taken from the
floor record at t_k. With identical mounts, no CoG offset and the same floor under every mount
the heave row is the single mount's Eq. (2) with m = M / 4, and the plant equals
:class:`~pneutdc_plant.plant.PlantSimulator` to round-off
(``tests/pneutdc_plant/test_table_plant.py::test_the_symmetric_table_is_the_single_mount``).

Sensors per mount: base and payload accelerometers, the chamber pressure sensor, each with the
single mount's noise model and its own seed. The order per sample is the single mount's:
:meth:`TablePlant.measure` at t_k, then :meth:`TablePlant.advance` with the four commands held
over [t_k, t_k+1).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
import math

import numpy as np
from scipy.linalg import expm

from pneutdc_common.errors import ParameterError
from pneutdc_common.paramspec import ParamSpec
from pneutdc_common.rigid import (
    MOUNT_NAMES,
    cog_reach,
    kinematic_matrix,
    mount_positions,
    sensing_matrix,
    warp_combination,
    warp_pattern,
)
from pneutdc_common.state import concat_state, split_state
from pneutdc_common.validation import as_finite, as_positive
from pneutdc_plant.ground import GroundMotion
from pneutdc_plant.isolator import BASE_INTERPOLATIONS
from pneutdc_plant.parameters import IsolatorParameters
from pneutdc_plant.plant import Actuator, PlantSample, PlantTruth, SensorNoise
from pneutdc_plant.sensors import SensorModel

__all__ = [
    'GRAVITY',
    'TABLE_PARAMETERS',
    'FloorMotion',
    'TableParameters',
    'TablePlant',
    'compose_floor',
    'discretise_table',
]

#: Standard gravity [m/s^2] (static loads only).
GRAVITY = 9.80665

S = ParamSpec

#: Parameters of the four-mount table (declared by ``plant_sim`` with the single-mount ones;
#: used by :func:`pneutdc_plant.config.build_table`, the single-mount plant ignores them).
TABLE_PARAMETERS: tuple[ParamSpec, ...] = (
    S(
        'table_mass',
        348.0,
        'four-mount table: mass of the rigid top with its payload (4 x 87 kg)',
        'kg',
        1e-3,
        1e6,
        read_only=True,
    ),
    S(
        'table_inertia_pitch',
        41.76,
        'four-mount table: inertia about the y axis through the centre of gravity '
        '(default: a uniform 1.2 m long top, M L^2 / 12)',
        'kg m^2',
        1e-6,
        1e6,
        read_only=True,
    ),
    S(
        'table_inertia_roll',
        23.49,
        'four-mount table: inertia about the x axis through the centre of gravity '
        '(default: a uniform 0.9 m wide top, M W^2 / 12)',
        'kg m^2',
        1e-6,
        1e6,
        read_only=True,
    ),
    S(
        'table_cog_x',
        0.08,
        'four-mount table: x offset of the centre of gravity from the mounts centre',
        'm',
        -10.0,
        10.0,
        read_only=True,
    ),
    S(
        'table_cog_y',
        -0.05,
        'four-mount table: y offset of the centre of gravity from the mounts centre',
        'm',
        -10.0,
        10.0,
        read_only=True,
    ),
    S(
        'table_mount_x',
        0.5,
        'four-mount table: the mounts are at x = +-table_mount_x',
        'm',
        1e-3,
        10.0,
        read_only=True,
    ),
    S(
        'table_mount_y',
        0.35,
        'four-mount table: the mounts are at y = +-table_mount_y',
        'm',
        1e-3,
        10.0,
        read_only=True,
    ),
    S(
        'atmospheric_pressure',
        101325.0,
        'four-mount table: ambient pressure; each static gauge pressure is proportional to '
        'its mount load (static_pressure for payload_mass)',
        'Pa',
        0.0,
        1e6,
        read_only=True,
    ),
    S(
        'floor_pitch_rms_rate',
        2e-5,
        'four-mount table: rms angular velocity of the floor tilt about y (band-limited random '
        'in the ground band, its own seed)',
        'rad/s',
        0.0,
        1.0,
        read_only=True,
    ),
    S(
        'floor_roll_rms_rate',
        2e-5,
        'four-mount table: rms angular velocity of the floor tilt about x (band-limited random '
        'in the ground band, its own seed)',
        'rad/s',
        0.0,
        1.0,
        read_only=True,
    ),
    S(
        'floor_incoherent_rms_velocity',
        3e-6,
        'four-mount table: rms velocity of the floor motion under each mount that is '
        'independent of the other mounts (band-limited random in the ground band)',
        'm/s',
        0.0,
        1.0,
        read_only=True,
    ),
)


@dataclass(frozen=True)
class TableParameters:
    """A rigid top on four air springs (SI units).

    Parameters
    ----------
    mount : IsolatorParameters
        The reference air spring (Table 1): its ``payload_mass`` is the load at which its
        ``static_pressure`` holds; every mount has its area, volume, damping and k_d.
    mass : float
        M, the top with its payload [kg].
    inertia_pitch, inertia_roll : float
        J about the axes through the CoG parallel to y (pitch) and x (roll) [kg m^2].
    cog_x, cog_y : float
        CoG offset from the mounts' centre O [m].
    mount_x, mount_y : float
        The mounts are at (+-mount_x, +-mount_y) [m].
    atmospheric_pressure : float
        P_atm [Pa]; the gauge pressure P0_i - P_atm of each mount is proportional to its load.

    Examples
    --------
    >>> t = TableParameters(IsolatorParameters())
    >>> [round(m, 1) for m in t.mount_loads]           # kg per mount, fl fr rl rr
    [88.5, 113.3, 60.7, 85.5]
    >>> [round(f, 2) for f in t.modal_frequencies]     # Hz, undamped
    [2.46, 3.41, 3.66]
    """

    mount: IsolatorParameters
    mass: float = 348.0
    inertia_pitch: float = 41.76
    inertia_roll: float = 23.49
    cog_x: float = 0.08
    cog_y: float = -0.05
    mount_x: float = 0.5
    mount_y: float = 0.35
    atmospheric_pressure: float = 101325.0

    def __post_init__(self) -> None:
        as_positive('table_mass', self.mass, 'kg')
        as_positive('table_inertia_pitch', self.inertia_pitch, 'kg m^2')
        as_positive('table_inertia_roll', self.inertia_roll, 'kg m^2')
        as_finite('table_cog_x', self.cog_x, 'm')
        as_finite('table_cog_y', self.cog_y, 'm')
        as_positive('table_mount_x', self.mount_x, 'm')
        as_positive('table_mount_y', self.mount_y, 'm')
        p_atm = as_finite('atmospheric_pressure', self.atmospheric_pressure, 'Pa')
        if not 0.0 <= p_atm < self.mount.static_pressure:
            raise ParameterError(
                f'atmospheric_pressure must be in [0, static_pressure) = '
                f'[0, {self.mount.static_pressure:g}) Pa, got {p_atm:g}'
            )
        loads = self.static_loads
        worst = int(np.argmin(loads))
        if loads[worst] <= 0.0:
            reach = cog_reach(self.cog_x, self.cog_y, self.mount_x, self.mount_y)
            raise ParameterError(
                f'table_cog_x = {self.cog_x:g} m, table_cog_y = {self.cog_y:g} m leaves mount '
                f'{MOUNT_NAMES[worst]} a load of {loads[worst]:.4g} N: |table_cog_x| / '
                f'table_mount_x + |table_cog_y| / table_mount_y must be < 1, got {reach:.3g}'
            )

    # -- geometry -------------------------------------------------------------------------
    @property
    def positions(self) -> np.ndarray:
        """Mount positions (4, 2) [m], order :data:`~pneutdc_common.rigid.MOUNT_NAMES`."""
        return mount_positions(self.mount_x, self.mount_y)

    @property
    def kinematics(self) -> np.ndarray:
        """E (4, 3) about the mounts' centre O: mount displacement = E [z, theta, phi]."""
        return kinematic_matrix(self.positions)

    @property
    def static_loads(self) -> np.ndarray:
        """F0_i, the static force on each mount [N]: E^T F0 = M g [1, cx, cy], no warp."""
        e = self.kinematics
        weight = self.mass * GRAVITY
        return e @ np.linalg.solve(e.T @ e, weight * np.array([1.0, self.cog_x, self.cog_y]))

    @property
    def mount_loads(self) -> list[float]:
        """F0_i / g, the load on each mount [kg]."""
        return [float(f) / GRAVITY for f in self.static_loads]

    @property
    def mounts(self) -> tuple[IsolatorParameters, ...]:
        """Each mount's isolator: Table 1 with its load and its static pressure.

        P0_i = P0 + (P0 - P_atm) (m_i - m) / m, written so that a mount with the reference
        load m keeps P0 exactly.
        """
        ref = self.mount
        gauge = ref.static_pressure - self.atmospheric_pressure
        out = []
        for m_i in self.mount_loads:
            p0 = ref.static_pressure + gauge * (m_i - ref.payload_mass) / ref.payload_mass
            out.append(replace(ref, payload_mass=m_i, static_pressure=p0))
        return tuple(out)

    @property
    def static_pressures(self) -> list[float]:
        """P0_i of each mount [Pa, absolute]."""
        return [m.static_pressure for m in self.mounts]

    # -- dynamics (about O) ---------------------------------------------------------------
    @property
    def mass_matrix(self) -> np.ndarray:
        """M_O (3, 3) for q = [z, theta, phi] about O [kg, kg m, kg m^2]."""
        c = np.array([1.0, self.cog_x, self.cog_y])
        return self.mass * np.outer(c, c) + np.diag([0.0, self.inertia_pitch, self.inertia_roll])

    @property
    def stiffness_matrix(self) -> np.ndarray:
        """K_q = E^T diag(k_i) E (3, 3)."""
        e = self.kinematics
        return e.T @ np.diag([m.stiffness for m in self.mounts]) @ e

    @property
    def damping_matrix(self) -> np.ndarray:
        """C_q = E^T diag(c_d) E (3, 3)."""
        e = self.kinematics
        return e.T @ np.diag([m.diaphragm_damping for m in self.mounts]) @ e

    @property
    def modal_frequencies(self) -> list[float]:
        """Undamped natural frequencies of the passive top, ascending [Hz]."""
        w2 = np.linalg.eigvals(np.linalg.solve(self.mass_matrix, self.stiffness_matrix))
        return sorted(float(np.sqrt(v.real)) / (2.0 * math.pi) for v in w2)

    def transmissibility(self, frequency: np.ndarray) -> np.ndarray:
        """Passive 3 x 3 transmissibility from floor to top [z, theta, phi] about O.

        H(s) = (M_O s^2 + C_q s + K_q)^-1 (C_q s + K_q), for a rigid floor motion (heave, pitch,
        roll of the floor under the mounts).

        Parameters
        ----------
        frequency : array_like
            Frequencies [Hz].

        Returns
        -------
        numpy.ndarray
            Complex, shape (n, 3, 3): ``H[f, i, j]`` from floor mode j to top mode i.
        """
        s = 2j * np.pi * np.asarray(frequency, dtype=float)
        m, c, k = self.mass_matrix, self.damping_matrix, self.stiffness_matrix
        out = np.empty((s.size, 3, 3), dtype=complex)
        for n, sn in enumerate(s.ravel()):
            out[n] = np.linalg.solve(m * sn * sn + c * sn + k, c * sn + k)
        return out


@dataclass(frozen=True)
class FloorMotion:
    """Vertical floor motion under each of the four mounts, sampled at ``sample_rate``.

    Parameters
    ----------
    sample_rate : float
        [Hz].
    displacement, velocity, acceleration : numpy.ndarray
        Shape (n, 4) [m, m/s, m/s^2], one column per mount.
    periodic : bool
        True when the record repeats seamlessly (the plant wraps around).
    description : str
        Human-readable origin.
    meta : dict
        The parts it was composed of.
    """

    sample_rate: float
    displacement: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    periodic: bool = True
    description: str = ''
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        shape = np.shape(self.acceleration)
        if len(shape) != 2 or shape[1] != 4 or shape[0] < 4:
            raise ParameterError(f'floor records must have shape (n >= 4, 4), got {shape}')
        for name in ('displacement', 'velocity'):
            if np.shape(getattr(self, name)) != shape:
                raise ParameterError(f'floor {name} has shape {np.shape(getattr(self, name))}')

    def __len__(self) -> int:
        return int(np.shape(self.acceleration)[0])

    def mount(self, i: int) -> GroundMotion:
        """The floor under mount ``i`` as a single-mount :class:`GroundMotion`."""
        return GroundMotion(
            self.sample_rate,
            np.ascontiguousarray(self.displacement[:, i]),
            np.ascontiguousarray(self.velocity[:, i]),
            np.ascontiguousarray(self.acceleration[:, i]),
            periodic=self.periodic,
            description=f'{self.description}, mount {MOUNT_NAMES[i]}',
        )


def compose_floor(
    positions: np.ndarray,
    common: GroundMotion,
    pitch: GroundMotion | None = None,
    roll: GroundMotion | None = None,
    incoherent: Sequence[GroundMotion] | None = None,
) -> FloorMotion:
    """Floor motion per mount: common vertical part + tilt about both axes + incoherent parts.

    b_i(t) = b(t) + x_i theta_f(t) + y_i phi_f(t) + n_i(t), with theta_f, phi_f the floor's
    slopes (the "displacement" of ``pitch`` and ``roll`` [rad]) and n_i independent per mount.

    Parameters
    ----------
    positions : numpy.ndarray
        Mount positions (4, 2) [m].
    common : GroundMotion
        Vertical motion shared by all mounts [m].
    pitch, roll : GroundMotion, optional
        Floor tilt about y and x [rad, rad/s, rad/s^2].
    incoherent : sequence of four GroundMotion, optional
        Each mount's own part [m].
    """
    pos = np.asarray(positions, dtype=float)
    n = len(common)
    parts: list[tuple[np.ndarray, GroundMotion]] = [(np.ones(4), common)]
    if pitch is not None:
        parts.append((pos[:, 0], pitch))
    if roll is not None:
        parts.append((pos[:, 1], roll))
    incoherent = list(incoherent or [])
    if incoherent and len(incoherent) != 4:
        raise ParameterError(f'incoherent floor motion needs 4 records, got {len(incoherent)}')
    for i, g in enumerate(incoherent):
        parts.append((np.eye(4)[i], g))
    arrays = []
    for attr in ('displacement', 'velocity', 'acceleration'):
        total = np.zeros((n, 4))
        for weights, g in parts:
            if len(g) != n or g.sample_rate != common.sample_rate:
                raise ParameterError('every part of the floor motion needs the same samples')
            total += np.outer(getattr(g, attr), weights)
        arrays.append(total)
    described = [common.description]
    if pitch is not None:
        described.append(f'pitch tilt {pitch.rms_velocity() * 1e6:.3g} urad/s rms')
    if roll is not None:
        described.append(f'roll tilt {roll.rms_velocity() * 1e6:.3g} urad/s rms')
    if incoherent:
        rms = max(g.rms_velocity() for g in incoherent)
        described.append(f'incoherent {rms * 1e6:.3g} um/s rms per mount')
    return FloorMotion(
        common.sample_rate,
        arrays[0],
        arrays[1],
        arrays[2],
        periodic=all(g.periodic for _, g in parts),
        description='; '.join(described),
        meta={
            'common': common.meta,
            'pitch_rms_rate': pitch.rms_velocity() if pitch is not None else 0.0,
            'roll_rms_rate': roll.rms_velocity() if roll is not None else 0.0,
            'incoherent_rms_velocity': [g.rms_velocity() for g in incoherent],
        },
    )


@dataclass(frozen=True)
class DiscreteTable:
    """Exact one-step update of the top's relative state x = [r, r'] (6).

    ``x[k+1] = step @ [x[k], s_k, s'_k, b''[k-behind..k+ahead] (node-major, 4 per node),
    p_start (4), p_end (4)]``; ``accel @ [x, s, s', p (4)]`` is the top's acceleration at
    the four mounts.
    """

    step: np.ndarray
    accel: np.ndarray
    behind: int
    ahead: int
    sample_period: float


def _polynomial_hold(
    a: np.ndarray, b_base: np.ndarray, b_pressure: np.ndarray, h: float, nodes: list[int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact update for base inputs on the polynomial through ``nodes``, pressures linear.

    The same construction as :func:`pneutdc_plant.isolator.discretise`, for several states
    and inputs: returns phi (n, n), the base gain (n, len(nodes), n_base) and the pressure
    gain (n, 2 n_p) for [p_start, p_end].
    """
    n = a.shape[0]
    n_b, n_p = b_base.shape[1], b_pressure.shape[1]
    n_in = n_b + n_p
    order = 4  # input polynomials up to degree 3
    size = n + n_in * order
    aug = np.zeros((size, size))
    aug[:n, :n] = a * h
    aug[:n, n : n + n_in] = np.hstack([b_base, b_pressure]) * h
    for i in range(order - 1):
        r = n + n_in * i
        aug[r : r + n_in, r + n_in : r + 2 * n_in] = np.eye(n_in)
    full = expm(aug)
    coeff = [full[:n, n + n_in * m : n + n_in * (m + 1)] * math.factorial(m) for m in range(order)]
    vander = np.vander(np.asarray(nodes, dtype=float), len(nodes), increasing=True)
    lag = np.linalg.inv(vander)  # row m: coefficient of s^m from the samples at the nodes
    base = np.zeros((n, len(nodes), n_b))
    for m in range(len(nodes)):
        base += coeff[m][:, None, :n_b] * lag[m][None, :, None]
    g0, g1 = coeff[0][:, n_b:], coeff[1][:, n_b:]
    return full[:n, :n], base, np.hstack([g0 - g1, g1])


def discretise_table(
    table: TableParameters, sample_period: float, base_interpolation: str = 'cubic'
) -> DiscreteTable:
    """The exact discrete update of the top for polynomial floor and pressure inputs.

    Parameters
    ----------
    table : TableParameters
        The top and its mounts.
    sample_period : float
        h [s].
    base_interpolation : {'cubic', 'linear', 'zoh'}
        Floor acceleration between samples (as :func:`pneutdc_plant.isolator.discretise`).
    """
    h = as_positive('sample_period', sample_period, 's')
    if base_interpolation not in BASE_INTERPOLATIONS:
        raise ParameterError(
            f'base_interpolation must be one of {", ".join(BASE_INTERPOLATIONS)}, '
            f'got {base_interpolation!r}'
        )
    behind, ahead = BASE_INTERPOLATIONS[base_interpolation]
    e = table.kinematics
    g = sensing_matrix(e)
    w = warp_pattern(e)
    c_w = warp_combination(e)
    mounts = table.mounts
    k = np.diag([m.stiffness for m in mounts])
    c = np.diag([m.diaphragm_damping for m in mounts])
    area = np.diag([m.piston_area for m in mounts])
    m_inv = np.linalg.inv(table.mass_matrix)
    kq, cq = e.T @ k @ e, e.T @ c @ e
    # relative state [r (3), r' (3)] plus the floor's warp [s, s'] (taken from the record)
    a = np.zeros((8, 8))
    a[0:3, 3:6] = np.eye(3)
    a[3:6, 0:3] = -m_inv @ kq
    a[3:6, 3:6] = -m_inv @ cq
    a[3:6, 6] = m_inv @ e.T @ k @ w
    a[3:6, 7] = m_inv @ e.T @ c @ w
    a[6, 7] = 1.0
    b_base = np.zeros((8, 4))
    b_base[3:6] = -g
    b_base[7] = c_w
    b_pressure = np.zeros((8, 4))
    b_pressure[3:6] = m_inv @ e.T @ area
    phi, base, pressure = _polynomial_hold(
        a, b_base, b_pressure, h, list(range(-behind, ahead + 1))
    )
    step = np.hstack([phi[:6], base[:6].reshape(6, -1), pressure[:6]])
    accel = e @ np.hstack([a[3:6, :8], b_pressure[3:6]])  # b'' cancels in E (r'' + G b'')
    return DiscreteTable(step, accel, behind, ahead, h)


class TablePlant:
    """Floor + rigid top + four actuators + four sensor sets at a fixed sample rate.

    Parameters
    ----------
    table : TableParameters
        The top and its mounts.
    actuators : sequence of four Actuator
        One valve (volts) or ideal actuator (pascals) per mount, order ``MOUNT_NAMES``.
    floor : FloorMotion
        Floor motion under each mount.
    noise : SensorNoise
        Noise and offsets of every mount's three sensors.
    seed : int
        Seed of the sensor noise; each mount's sensors draw from their own stream.
    base_interpolation : {'cubic', 'linear', 'zoh'}
        See :mod:`pneutdc_plant.isolator`.

    Examples
    --------
    >>> from pneutdc_plant.actuator import IdealPressureActuator
    >>> from pneutdc_plant.ground import band_limited_random
    >>> t = TableParameters(IsolatorParameters())
    >>> floor = compose_floor(t.positions, band_limited_random(2.0, seed=3))
    >>> plant = TablePlant(t, [IdealPressureActuator() for _ in range(4)], floor,
    ...                    SensorNoise(0, 0, 0))
    >>> len(plant.measure()), plant.advance([0.0] * 4), plant.index
    (4, None, 1)
    """

    def __init__(
        self,
        table: TableParameters,
        actuators: Sequence[Actuator],
        floor: FloorMotion,
        noise: SensorNoise | None = None,
        seed: int = 0,
        base_interpolation: str = 'cubic',
    ) -> None:
        if len(actuators) != 4:
            raise ParameterError(f'the table needs 4 actuators, got {len(actuators)}')
        self.params = table
        self.floor = floor
        self.sample_rate = float(floor.sample_rate)
        self.actuators = list(actuators)
        self.noise = noise if noise is not None else SensorNoise()
        self.model = discretise_table(table, 1.0 / self.sample_rate, base_interpolation)
        self.kinematics = table.kinematics
        self.sensing = sensing_matrix(self.kinematics)
        self.warp = warp_combination(self.kinematics)
        n = self.noise
        self._sensors = []
        for i in range(4):
            seeds = np.random.SeedSequence([int(seed), 0x544142, i]).spawn(3)
            self._sensors.append(
                (
                    SensorModel(n.base_accel_noise, n.base_accel_offset, seeds[0]),
                    SensorModel(n.payload_accel_noise, n.payload_accel_offset, seeds[1]),
                    SensorModel(n.pressure_noise, n.pressure_offset, seeds[2]),
                )
            )
        behind, ahead = self.model.behind, self.model.ahead
        acc = np.asarray(floor.acceleration, dtype=float)
        if floor.periodic:
            pre = acc[len(acc) - behind :] if behind else acc[:0]
            post = acc[:ahead]
        else:
            pre, post = np.repeat(acc[:1], behind, 0), np.repeat(acc[-1:], ahead, 0)
        self._padded = np.vstack([pre, acc, post])
        self._width = behind + ahead + 1
        self._n = len(acc)
        self._warp_d = floor.displacement @ self.warp
        self._warp_v = floor.velocity @ self.warp
        self._step = self.model.step
        self._accel = self.model.accel
        self._state = np.zeros(6)
        self._vector = np.zeros(self._step.shape[1])
        self._accel_in = np.zeros(12)
        self._b0 = 8
        self._p0 = 8 + 4 * self._width
        self.index = 0

    @property
    def time(self) -> float:
        """Time of the current sample [s]."""
        return self.index / self.sample_rate

    def _floor_index(self, k: int) -> int:
        if k < self._n:
            return k
        return k % self._n if self.floor.periodic else self._n - 1

    def _payload_accel(self, g: int) -> np.ndarray:
        v = self._accel_in
        v[:6] = self._state
        v[6] = self._warp_d[g]
        v[7] = self._warp_v[g]
        v[8:] = [a.pressure for a in self.actuators]
        return self._accel @ v

    def measure(self) -> tuple[PlantSample, ...]:
        """Sensor readings of the four mounts at the current sample."""
        g = self._floor_index(self.index)
        accel = self._payload_accel(g).tolist()
        base = self._padded[g + self.model.behind].tolist()
        out = []
        for i, (b_sensor, p_sensor, c_sensor) in enumerate(self._sensors):
            out.append(
                PlantSample(
                    self.index,
                    b_sensor.measure(base[i]),
                    p_sensor.measure(accel[i]),
                    c_sensor.measure(self.actuators[i].pressure),
                )
            )
        return tuple(out)

    def modal_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The top's true [z, theta, phi] about O and its rate [m, rad; m/s, rad/s]."""
        g = self._floor_index(self.index)
        f = self.floor
        q = self._state[:3] + self.sensing @ f.displacement[g]
        v = self._state[3:] + self.sensing @ f.velocity[g]
        return q, v

    def truth(self) -> tuple[PlantTruth, ...]:
        """True state at each mount at the current sample (absolute motion)."""
        g = self._floor_index(self.index)
        f = self.floor
        q, v = self.modal_state()
        disp = (self.kinematics @ q).tolist()
        vel = (self.kinematics @ v).tolist()
        accel = self._payload_accel(g).tolist()
        base = self._padded[g + self.model.behind].tolist()
        return tuple(
            PlantTruth(
                float(f.displacement[g, i]),
                float(f.velocity[g, i]),
                base[i],
                disp[i],
                vel[i],
                accel[i],
                self.actuators[i].pressure,
            )
            for i in range(4)
        )

    def get_state(self) -> list[float]:
        """[r, r'] of the top (6), then each actuator's state.

        (:class:`~pneutdc_common.state.Stateful`; the floor and the sensor noise are inputs.)
        """
        return self._state.tolist() + concat_state(self.actuators)

    def set_state(self, values: Sequence[float]) -> None:
        """Set the top and actuator state from :meth:`get_state`'s layout."""
        self._state = np.array([float(v) for v in values[:6]])
        split_state(self.actuators, values[6:])

    def advance(self, commands: Sequence[float]) -> None:
        """Hold the four commands (valve volts or pressures) over one interval; go to t_k+1."""
        g = self._floor_index(self.index)
        v = self._vector
        starts, ends = [], []
        for act, command in zip(self.actuators, commands, strict=True):
            start, end = act.advance(command)
            starts.append(start)
            ends.append(end)
        v[:6] = self._state
        v[6] = self._warp_d[g]
        v[7] = self._warp_v[g]
        v[self._b0 : self._p0] = self._padded[g : g + self._width].ravel()
        v[self._p0 : self._p0 + 4] = starts
        v[self._p0 + 4 :] = ends
        self._state = self._step @ v
        self.index += 1
