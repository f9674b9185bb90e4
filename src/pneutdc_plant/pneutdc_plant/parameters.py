"""Physical parameters of the isolator (paper Table 1) and what derives from them.

Source: Y.-H. Shin, K.-J. Kim, "Performance enhancement of pneumatic vibration isolation
tables in low frequency range by time delay control", J. Sound Vib. 321 (2009) 537-553,
Table 1 and Section 2.1.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from pneutdc_common.errors import ParameterError
from pneutdc_common.validation import as_positive

__all__ = ['PAPER_GAIN_BOUND', 'IsolatorParameters']


#: The TDC gain bound the paper prints in Eq. (10). It is *not* m/Ap of Table 1
#: (87 / 2.518e-3 = 34 551); pneutdc computes m/Ap and reports this value only for comparison.
PAPER_GAIN_BOUND = 39714.0


@dataclass(frozen=True)
class IsolatorParameters:
    """Single-chamber air spring carrying one payload (Table 1), SI units.

    Parameters
    ----------
    payload_mass : float
        m, payload on this mount (a quarter of a four-mount table) [kg].
    air_density : float
        rho [kg/m^3] (Table 1; not used by the linear model, kept for completeness).
    dynamic_viscosity : float
        mu [N s/m^2] (Table 1; not used by the linear model).
    gas_constant : float
        R [J/(kg K)] (Table 1; not used by the linear model).
    heat_capacity_ratio : float
        kappa, specific heat ratio [-].
    temperature : float
        T0 [K] (Table 1; not used by the linear model).
    static_pressure : float
        P0, absolute static chamber pressure [Pa].
    chamber_volume : float
        V [m^3].
    piston_area : float
        Ap, effective piston area [m^2].
    diaphragm_damping : float
        c_d, equivalent viscous damping of the diaphragm [N s/m].
    diaphragm_stiffness : float
        k_d, real part of the diaphragm's complex stiffness [N/m].

    Examples
    --------
    >>> p = IsolatorParameters()
    >>> round(p.chamber_stiffness)
    10462
    >>> round(p.natural_frequency, 2), round(p.damping_ratio, 3)
    (2.51, 0.105)
    >>> round(p.mass_per_area)
    34551
    """

    payload_mass: float = 87.0
    air_density: float = 5.97
    dynamic_viscosity: float = 1.79e-5
    gas_constant: float = 286.9
    heat_capacity_ratio: float = 1.4
    temperature: float = 288.1
    static_pressure: float = 3.51e5
    chamber_volume: float = 2.978e-4
    piston_area: float = 2.518e-3
    diaphragm_damping: float = 287.0
    diaphragm_stiffness: float = 1.12e4

    def __post_init__(self) -> None:
        units = {
            'payload_mass': 'kg',
            'air_density': 'kg/m^3',
            'dynamic_viscosity': 'N s/m^2',
            'gas_constant': 'J/(kg K)',
            'heat_capacity_ratio': '',
            'temperature': 'K',
            'static_pressure': 'Pa',
            'chamber_volume': 'm^3',
            'piston_area': 'm^2',
            'diaphragm_damping': 'N s/m',
            'diaphragm_stiffness': 'N/m',
        }
        for name, unit in units.items():
            object.__setattr__(self, name, as_positive(name, getattr(self, name), unit))

    @property
    def chamber_stiffness(self) -> float:
        """k_s = kappa P0 Ap^2 / V, stiffness of the air in the chamber [N/m] (Eq. 1)."""
        return (
            self.heat_capacity_ratio
            * self.static_pressure
            * self.piston_area**2
            / self.chamber_volume
        )

    @property
    def stiffness(self) -> float:
        """K = k_s + k_d, total stiffness of the mount [N/m] (Eq. 2)."""
        return self.chamber_stiffness + self.diaphragm_stiffness

    @property
    def natural_frequency(self) -> float:
        """Undamped natural frequency sqrt(k/m) / 2 pi [Hz]."""
        return math.sqrt(self.stiffness / self.payload_mass) / (2.0 * math.pi)

    @property
    def damping_ratio(self) -> float:
        """Damping ratio c_d / (2 sqrt(k m)) [-]."""
        return self.diaphragm_damping / (2.0 * math.sqrt(self.stiffness * self.payload_mass))

    @property
    def mass_per_area(self) -> float:
        """M / Ap, the TDC gain bound of Eq. (10) computed from Table 1 [Pa s^2/m]."""
        return self.payload_mass / self.piston_area

    def transmissibility(self, frequency: np.ndarray) -> np.ndarray:
        """Passive transmissibility (c s + k) / (m s^2 + c s + k) at ``frequency`` [Hz].

        Parameters
        ----------
        frequency : array_like
            Frequencies [Hz].

        Returns
        -------
        numpy.ndarray
            Complex transmissibility from base to payload motion (any derivative order).
        """
        s = 2j * np.pi * np.asarray(frequency, dtype=float)
        c, k, m = self.diaphragm_damping, self.stiffness, self.payload_mass
        return (c * s + k) / (m * s * s + c * s + k)


def absolute_static_pressure(value: float, node: str) -> float:
    """The static pressure a sensor-side node publishes around [Pa]; 0 is refused.

    ``static_pressure: 0`` asks the state estimator to measure P0; the plant simulator and
    the rig bridge *publish* the absolute chamber pressure, so they need the value itself.

    Raises
    ------
    ParameterError
        For 0, naming the node.
    """
    if value <= 0.0:
        raise ParameterError(
            f'{node}: static_pressure {value:g}: 0 (measure P0) is for the controller nodes; '
            f'{node} publishes the absolute chamber pressure and needs P0 itself [Pa]'
        )
    return float(value)
