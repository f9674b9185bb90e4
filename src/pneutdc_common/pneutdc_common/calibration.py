"""Sensor calibrations: volts <-> SI, and the paper's sensors.

Paper Section 3.1: PCB 393B05 seismic accelerometers, 10 V/g, on payload and base; PCB 106B
dynamic pressure sensor, 43 mV/kPa, in the chamber wall. A :class:`Calibration` converts
between SI and DAQ volts (used by the rig's sensor bridge and by the compensator, whose
Table 2 gains act on sensor volts).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any

from pneutdc_common.errors import ParameterError
from pneutdc_common.validation import as_finite, as_positive

__all__ = [
    'ACCELEROMETER_SENSITIVITY',
    'PRESSURE_SENSITIVITY',
    'STANDARD_GRAVITY',
    'Calibration',
    'accelerometer_calibration',
    'pressure_calibration',
]

#: Standard gravity [m/s^2] (used to convert the accelerometers' 10 V/g).
STANDARD_GRAVITY = 9.80665


#: PCB 393B05 sensitivity, 10 V/g, in V per m/s^2.
ACCELEROMETER_SENSITIVITY = 10.0 / STANDARD_GRAVITY

#: PCB 106B sensitivity, 43 mV/kPa, in V per Pa.
PRESSURE_SENSITIVITY = 43e-3 / 1e3


@dataclass(frozen=True)
class Calibration:
    """Linear sensor calibration: ``volts = sign * sensitivity * (value - offset)``.

    Parameters
    ----------
    sensitivity : float
        Volts per SI unit (V per m/s^2, V per Pa).
    offset : float
        Value (SI) that reads 0 V; subtracted before scaling.
    sign : float
        +1 or -1 (a sensor mounted upside down reads -1).
    full_scale : float
        Output range of the electronics, +/- volts; beyond it the reading is out of range.
    unit : str
        SI unit of the measured quantity.

    Examples
    --------
    >>> cal = pressure_calibration()
    >>> round(cal.to_volts(1000.0), 6)                  # 1 kPa -> 43 mV
    0.043
    >>> round(cal.to_si(0.043), 9)
    1000.0
    """

    sensitivity: float
    offset: float = 0.0
    sign: float = 1.0
    full_scale: float = 10.0
    unit: str = ''

    def __post_init__(self) -> None:
        object.__setattr__(
            self, 'sensitivity', as_positive('sensitivity', self.sensitivity, f'V per {self.unit}')
        )
        object.__setattr__(self, 'offset', as_finite('offset', self.offset, self.unit))
        object.__setattr__(self, 'full_scale', as_positive('full_scale', self.full_scale, 'V'))
        if self.sign not in (1.0, -1.0, 1, -1):
            raise ParameterError(f'calibration sign must be +1 or -1, got {self.sign!r}')
        object.__setattr__(self, 'sign', float(self.sign))

    @property
    def range_si(self) -> float:
        """Largest magnitude (about the offset) that the electronics can output, SI."""
        return self.full_scale / self.sensitivity

    def to_volts(self, value: float) -> float:
        """SI value -> sensor output volts."""
        return self.sign * self.sensitivity * (value - self.offset)

    def to_si(self, volts: float) -> float:
        """Sensor output volts -> SI value."""
        return self.sign * volts / self.sensitivity + self.offset

    def in_range(self, volts: float) -> bool:
        """True when ``volts`` is finite and inside +/- full scale."""
        return math.isfinite(volts) and abs(volts) <= self.full_scale


def accelerometer_calibration(**overrides: float) -> Calibration:
    """PCB 393B05 calibration (10 V/g, +/-5 V output: +/-0.49 g)."""
    values: dict[str, Any] = {
        'sensitivity': ACCELEROMETER_SENSITIVITY,
        'full_scale': 5.0,
        'unit': 'm/s^2',
    }
    values.update(overrides)
    return Calibration(**values)


def pressure_calibration(**overrides: float) -> Calibration:
    """PCB 106B calibration (43 mV/kPa, +/-5 V output: +/-116 kPa dynamic)."""
    values: dict[str, Any] = {'sensitivity': PRESSURE_SENSITIVITY, 'full_scale': 5.0, 'unit': 'Pa'}
    values.update(overrides)
    return Calibration(**values)
