"""Sensor models and calibrations: seismic accelerometers and the dynamic pressure sensor.

Paper Section 3.1: PCB 393B05 seismic accelerometers, 10 V/g, on payload and base; PCB 106B
dynamic pressure sensor, 43 mV/kPa, in the chamber wall. A :class:`Calibration` converts
between SI and DAQ volts (used by the rig's sensor bridge and by the compensator, whose
Table 2 gains act on sensor volts). A :class:`SensorModel` adds what a real sensor adds to
the truth: a DC offset and white noise, seeded, plus the output range of its electronics.
"""

from __future__ import annotations

import numpy as np

from pneutdc_common.validation import as_finite, as_nonnegative

__all__ = [
    'SensorModel',
]


class SensorModel:
    """What a sensor adds to the true value: DC offset and white noise, seeded.

    Parameters
    ----------
    noise_rms : float
        Standard deviation of white noise per sample, SI.
    offset : float
        DC offset added to every reading, SI.
    seed : int or numpy.random.SeedSequence
        Seed of the noise.
    block : int
        Noise samples drawn per call to the generator (speed only; the sequence is the same).

    Examples
    --------
    >>> s = SensorModel(noise_rms=0.0, offset=1e-3)
    >>> s.measure(0.5)
    0.501
    """

    def __init__(
        self,
        noise_rms: float = 0.0,
        offset: float = 0.0,
        seed: int | np.random.SeedSequence = 0,
        block: int = 4096,
    ) -> None:
        self.noise_rms = as_nonnegative('noise_rms', noise_rms)
        self.offset = as_finite('offset', offset)
        self._rng = np.random.default_rng(seed)
        self._block = int(block)
        self._noise: list[float] = []
        self._index = 0

    def _next_noise(self) -> float:
        if self._index >= len(self._noise):
            self._noise = (self._rng.standard_normal(self._block) * self.noise_rms).tolist()
            self._index = 0
        value = self._noise[self._index]
        self._index += 1
        return value

    def measure(self, true_value: float) -> float:
        """Return one reading of ``true_value`` (SI)."""
        if self.noise_rms:
            return true_value + self.offset + self._next_noise()
        return true_value + self.offset
