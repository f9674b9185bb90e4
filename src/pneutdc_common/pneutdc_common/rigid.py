"""Kinematics of a rigid table top on four vertical mounts: heave, pitch, roll and warp.

Shared by the plant (:mod:`pneutdc_plant.table`), the controller
(:mod:`pneutdc_controller.modal`) and the analysis, so the three agree on the mount order, the
sign conventions and the warp combination (``docs/table.md``).

Coordinates: x along the top's length (front +x), y along its width (left +y), z up. A point
(x, y) of the top moves vertically by

    w(x, y) = z + (x - x0) theta + (y - y0) phi

with z the heave of the reference point (x0, y0) [m], theta the pitch (the slope dw/dx, a
rotation about the y axis, +x edge up) [rad] and phi the roll (the slope dw/dy, a rotation about
the x axis, +y edge up) [rad]. For the mounts this is w = E q with q = [z, theta, phi] and the
*kinematic matrix* E, one row [1, x_i - x0, y_i - y0] per mount.

Four mounts and three degrees of freedom leave one combination that no motion of the top
produces: the *warp* pattern, the null space of E^T. A set of mount forces (or chamber
pressures) along it moves nothing but twists the top. For a rectangle of mounts it is
(+1, -1, -1, +1) in the order :data:`MOUNT_NAMES`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pneutdc_common.errors import ParameterError
from pneutdc_common.validation import as_finite, as_positive

__all__ = [
    'MODE_NAMES',
    'MOUNT_NAMES',
    'cog_reach',
    'kinematic_matrix',
    'mount_positions',
    'sensing_matrix',
    'warp_combination',
    'warp_pattern',
]

#: The mounts, in the order of every four-vector: front left, front right, rear left, rear right.
MOUNT_NAMES = ('fl', 'fr', 'rl', 'rr')
#: The rigid-body modes of the top, in the order of every three-vector.
MODE_NAMES = ('heave', 'pitch', 'roll')


def mount_positions(half_x: float, half_y: float) -> np.ndarray:
    """Positions (x, y) [m] of four mounts at (+-half_x, +-half_y), in :data:`MOUNT_NAMES` order.

    Parameters
    ----------
    half_x, half_y : float
        Half the mount spacing along x (length) and y (width) [m].

    Examples
    --------
    >>> mount_positions(0.5, 0.35).tolist()
    [[0.5, 0.35], [0.5, -0.35], [-0.5, 0.35], [-0.5, -0.35]]
    """
    a = as_positive('mount half spacing x', half_x, 'm')
    b = as_positive('mount half spacing y', half_y, 'm')
    return np.array([[a, b], [a, -b], [-a, b], [-a, -b]])


def cog_reach(cog_x: float, cog_y: float, half_x: float, half_y: float) -> float:
    """|cog_x| / half_x + |cog_y| / half_y: below 1 every mount carries a share of the load.

    With the centre of gravity at (cog_x, cog_y) [m] over four mounts at (+-half_x, +-half_y)
    [m], the static load of the least loaded mount is (1 - reach) / 4 of the weight; at 1 or
    beyond, heave would pull on a mount.

    Examples
    --------
    >>> round(cog_reach(0.08, -0.05, 0.5, 0.35), 6)  # the default table: 0.16 + 0.143
    0.302857
    """
    return abs(cog_x) / half_x + abs(cog_y) / half_y


def kinematic_matrix(positions: np.ndarray, origin: Sequence[float] = (0.0, 0.0)) -> np.ndarray:
    """E: mount displacements w = E [z, theta, phi] for the reference point ``origin``.

    Parameters
    ----------
    positions : numpy.ndarray
        Mount positions, shape (n, 2) [m], n >= 3, not all on one line.
    origin : (float, float)
        Reference point (x0, y0) of the heave coordinate [m].

    Returns
    -------
    numpy.ndarray
        Shape (n, 3), rows [1, x_i - x0, y_i - y0].

    Examples
    --------
    >>> kinematic_matrix(mount_positions(0.5, 0.35))[0].tolist()
    [1.0, 0.5, 0.35]
    """
    pos = np.asarray(positions, dtype=float)
    if pos.ndim != 2 or pos.shape[1] != 2 or pos.shape[0] < 3:
        raise ParameterError(f'mount positions must have shape (n >= 3, 2), got {pos.shape}')
    x0 = as_finite('reference x', origin[0], 'm')
    y0 = as_finite('reference y', origin[1], 'm')
    e = np.column_stack([np.ones(len(pos)), pos[:, 0] - x0, pos[:, 1] - y0])
    if np.linalg.matrix_rank(e) < 3:
        raise ParameterError('the mounts lie on one line: heave, pitch and roll are not defined')
    return e


def sensing_matrix(kinematics: np.ndarray) -> np.ndarray:
    """G = (E^T E)^-1 E^T: heave, pitch, roll from the mounts' motions (least squares).

    G E = I; a motion of the top is recovered exactly and the warp part of n readings (their
    component along :func:`warp_pattern`) is ignored.

    Examples
    --------
    >>> g = sensing_matrix(kinematic_matrix(mount_positions(0.5, 0.35)))
    >>> g[0].tolist()                       # heave: the mean of the four
    [0.25, 0.25, 0.25, 0.25]
    """
    e = np.asarray(kinematics, dtype=float)
    return np.linalg.solve(e.T @ e, e.T)


def _det3(m: np.ndarray) -> float:
    """Determinant of a 3 x 3 matrix by the rule of Sarrus (plain products, no pivoting)."""
    return float(
        m[0, 0] * (m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1])
        - m[0, 1] * (m[1, 0] * m[2, 2] - m[1, 2] * m[2, 0])
        + m[0, 2] * (m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0])
    )


def warp_pattern(kinematics: np.ndarray) -> np.ndarray:
    """The warp pattern: the null space of E^T, scaled so its largest entry is +1 (first > 0).

    Only defined for four mounts (one combination is left over by three modes).

    Examples
    --------
    >>> warp_pattern(kinematic_matrix(mount_positions(0.5, 0.35))).round(12).tolist()
    [1.0, -1.0, -1.0, 1.0]
    """
    e = np.asarray(kinematics, dtype=float)
    if e.shape != (4, 3):
        raise ParameterError(f'the warp pattern needs four mounts, got {e.shape[0]}')
    # The null vector of the 3 x 4 matrix E^T by cofactors (exact for symmetric layouts).
    w = np.array([(-1.0) ** i * _det3(np.delete(e, i, axis=0)) for i in range(4)])
    w = w / np.max(np.abs(w))
    first = np.flatnonzero(np.abs(w) > 1e-12)[0]
    return w if w[first] > 0 else -w


def warp_combination(kinematics: np.ndarray) -> np.ndarray:
    """Row c with c v = the warp amplitude of a four-vector v (c = w^T / (w^T w)).

    ``v`` minus E G v is ``warp_pattern * (c @ v)``: the amplitude of the warp pattern in v
    (for a rectangle (v_fl - v_fr - v_rl + v_rr) / 4).

    Examples
    --------
    >>> c = warp_combination(kinematic_matrix(mount_positions(0.5, 0.35)))
    >>> float(c @ [1.0, -1.0, -1.0, 1.0]), float(c @ [3.0, 3.0, 3.0, 3.0])
    (1.0, 0.0)
    """
    w = warp_pattern(kinematics)
    return w / float(w @ w)
