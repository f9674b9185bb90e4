"""The isolator of Eq. (2)/(3), advanced one sample at a time by exact discretisation.

The model is written in the relative coordinate z = x_p - x_b, which turns the base
displacement and velocity inputs of Eq. (3) into a single base-acceleration input:

    m z'' + c_d z' + k z = -m a_b(t) + Ap p_tc(t),     a_p = a_b + z''

Over each sample interval the inputs are polynomials in time and the state update is the
exact solution for them (an augmented matrix exponential computed once):

* base acceleration: the cubic through the samples k-1, k, k+1, k+2 (``'cubic'``, default),
  the straight line through k, k+1 (``'linear'``) or the value at k held (``'zoh'``);
* chamber pressure: the straight line between the pressures at the two ends of the interval
  (the actuator supplies both), which is exact for a held pressure and, for the valve's
  first-order response to a held voltage, exact up to a relative error of (a h)^2 / 2 ~ 5e-9.

The cubic treats the ground as the smooth signal it is: the sampled transmissibility agrees
with the analytic one to 0.23 % at 100 Hz (0.1 % at 80 Hz), where the straight line is 3.3 %
low and the held value 1.6 % high with a half-sample (18 degree) lag
(``tests/pneutdc_plant/test_plant_models.py::test_isolator_discretisation_error_to_100hz``
measures these from the discrete transfer function).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math

import numpy as np
from scipy.linalg import expm

from pneutdc_common.errors import ParameterError
from pneutdc_common.validation import as_positive
from pneutdc_plant.parameters import IsolatorParameters

__all__ = ['BASE_INTERPOLATIONS', 'DiscreteIsolator', 'Isolator', 'discretise']

#: Base-acceleration interpolations: name -> (samples behind, samples ahead) of sample k.
BASE_INTERPOLATIONS: dict[str, tuple[int, int]] = {
    'cubic': (1, 2),
    'linear': (0, 1),
    'zoh': (0, 0),
}


@dataclass(frozen=True)
class DiscreteIsolator:
    """Exact one-step update matrices of the isolator.

    ``state[k+1] = phi @ state[k] + base_gain @ a_b[k-behind .. k+ahead]
    + pressure_gain @ [p(t_k), p(t_k+1)]``, state = [z, z'].
    """

    phi: np.ndarray
    base_gain: np.ndarray
    pressure_gain: np.ndarray
    behind: int
    ahead: int
    sample_period: float


def _lagrange_coefficients(nodes: Sequence[float]) -> np.ndarray:
    """Matrix mapping samples at ``nodes`` to the coefficients c_n of sum c_n s^n."""
    vander = np.vander(np.asarray(nodes, dtype=float), len(nodes), increasing=True)
    return np.linalg.inv(vander)


def discretise(
    params: IsolatorParameters, sample_period: float, base_interpolation: str = 'cubic'
) -> DiscreteIsolator:
    """Return the exact discrete-time update of the isolator for polynomial inputs.

    Parameters
    ----------
    params : IsolatorParameters
        Table 1 plant.
    sample_period : float
        h [s].
    base_interpolation : {'cubic', 'linear', 'zoh'}
        How the base acceleration varies between samples (see the module notes).

    Returns
    -------
    DiscreteIsolator
    """
    h = as_positive('sample_period', sample_period, 's')
    if base_interpolation not in BASE_INTERPOLATIONS:
        raise ParameterError(
            f'base_interpolation must be one of {", ".join(BASE_INTERPOLATIONS)}, '
            f'got {base_interpolation!r}'
        )
    behind, ahead = BASE_INTERPOLATIONS[base_interpolation]
    m, c, k = params.payload_mass, params.diaphragm_damping, params.stiffness
    a = np.array([[0.0, 1.0], [-k / m, -c / m]])
    b = np.array([[0.0, 0.0], [-1.0, params.piston_area / m]])  # inputs: a_b, p_tc
    order = 4  # input polynomials up to degree 3
    n_in = 2
    size = 2 + n_in * order
    aug = np.zeros((size, size))
    aug[:2, :2] = a * h
    aug[:2, 2 : 2 + n_in] = b * h
    for i in range(order - 1):
        r = 2 + n_in * i
        aug[r : r + n_in, r + n_in : r + 2 * n_in] = np.eye(n_in)
    full = expm(aug)
    phi = full[:2, :2]
    # derivative_gain[n] maps the n-th derivative (w.r.t. s = tau/h) at s = 0 to z(1).
    derivative_gain = [full[:2, 2 + n_in * n : 2 + n_in * (n + 1)] for n in range(order)]
    # A polynomial sum c_n s^n has n-th derivative n! c_n at s = 0.
    coeff_gain = [derivative_gain[n] * math.factorial(n) for n in range(order)]

    nodes = list(range(-behind, ahead + 1))
    if len(nodes) == 1:
        base_gain = coeff_gain[0][:, [0]]
    else:
        lag = _lagrange_coefficients(nodes)  # (degree+1) x samples
        base_gain = sum(np.outer(coeff_gain[n][:, 0], lag[n]) for n in range(len(nodes)))
    # pressure: straight line from p(t_k) to p(t_k+1): c0 = p0, c1 = p1 - p0
    g0, g1 = coeff_gain[0][:, 1], coeff_gain[1][:, 1]
    pressure_gain = np.column_stack([g0 - g1, g1])
    return DiscreteIsolator(
        phi=phi,
        base_gain=np.asarray(base_gain),
        pressure_gain=pressure_gain,
        behind=behind,
        ahead=ahead,
        sample_period=h,
    )


class Isolator:
    """Payload on one air spring, stepped at the sample rate (Eq. 2, exact discretisation).

    Parameters
    ----------
    params : IsolatorParameters
        Table 1 plant.
    sample_rate : float
        Samples per second [Hz] (1000 in the paper).
    base_interpolation : {'cubic', 'linear', 'zoh'}
        Shape of the base acceleration between samples.

    Notes
    -----
    The state is the relative displacement z and velocity z' (payload minus base) [m, m/s].
    :meth:`payload_accel` gives the absolute payload acceleration (what the payload
    accelerometer measures) from Eq. (2): m a_p = -c_d z' - k z + Ap p_tc.

    Examples
    --------
    >>> iso = Isolator(IsolatorParameters(), 1000.0)
    >>> iso.advance((0.0, 0.0, 0.0, 0.0), 100.0, 100.0)   # 100 Pa held for 1 ms
    >>> iso.relative_velocity > 0
    True
    """

    def __init__(
        self,
        params: IsolatorParameters,
        sample_rate: float = 1000.0,
        base_interpolation: str = 'cubic',
    ) -> None:
        self.params = params
        self.sample_rate = as_positive('sample_rate', sample_rate, 'Hz')
        self.model = discretise(params, 1.0 / self.sample_rate, base_interpolation)
        phi, bg, pg = self.model.phi, self.model.base_gain, self.model.pressure_gain
        # Plain floats for the hot path (numpy scalars are ~20x slower per operation).
        self._phi = (float(phi[0, 0]), float(phi[0, 1]), float(phi[1, 0]), float(phi[1, 1]))
        self._base0 = tuple(float(v) for v in bg[0])
        self._base1 = tuple(float(v) for v in bg[1])
        self._p = (float(pg[0, 0]), float(pg[0, 1]), float(pg[1, 0]), float(pg[1, 1]))
        self._k_over_m = params.stiffness / params.payload_mass
        self._c_over_m = params.diaphragm_damping / params.payload_mass
        self._ap_over_m = params.piston_area / params.payload_mass
        self.relative_displacement = 0.0
        self.relative_velocity = 0.0

    def get_state(self) -> list[float]:
        """[z, z'], relative displacement [m] and velocity [m/s].

        (:class:`~pneutdc_common.state.Stateful`)
        """
        return [self.relative_displacement, self.relative_velocity]

    def set_state(self, values: Sequence[float]) -> None:
        """Set [z, z']."""
        z, v = values
        self.relative_displacement, self.relative_velocity = float(z), float(v)

    @property
    def behind(self) -> int:
        """Base samples before k that :meth:`advance` needs."""
        return self.model.behind

    @property
    def ahead(self) -> int:
        """Base samples after k that :meth:`advance` needs."""
        return self.model.ahead

    def reset(self, displacement: float = 0.0, velocity: float = 0.0) -> None:
        """Set the relative state [m, m/s]."""
        self.relative_displacement = float(displacement)
        self.relative_velocity = float(velocity)

    def payload_accel(self, chamber_pressure: float) -> float:
        """Absolute payload acceleration [m/s^2] at the current state (Eq. 2).

        Parameters
        ----------
        chamber_pressure : float
            Dynamic chamber pressure p_tc acting now [Pa].
        """
        return (
            -self._k_over_m * self.relative_displacement
            - self._c_over_m * self.relative_velocity
            + self._ap_over_m * chamber_pressure
        )

    def advance(
        self, base_accel: Sequence[float], pressure_start: float, pressure_end: float
    ) -> None:
        """Advance the state by one sample period.

        Parameters
        ----------
        base_accel : sequence of float
            Base acceleration samples k-behind .. k+ahead [m/s^2].
        pressure_start, pressure_end : float
            Dynamic chamber pressure at the start and end of the interval [Pa].
        """
        z, v = self.relative_displacement, self.relative_velocity
        f00, f01, f10, f11 = self._phi
        p00, p01, p10, p11 = self._p
        nz = f00 * z + f01 * v + p00 * pressure_start + p01 * pressure_end
        nv = f10 * z + f11 * v + p10 * pressure_start + p11 * pressure_end
        for g0, g1, a in zip(self._base0, self._base1, base_accel, strict=True):
            nz += g0 * a
            nv += g1 * a
        self.relative_displacement = nz
        self.relative_velocity = nv
