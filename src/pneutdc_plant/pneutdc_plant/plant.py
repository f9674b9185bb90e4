"""The simulated plant: ground, isolator, actuator and sensors, stepped one sample at a time.

This is the object the offline simulator and the ``plant_sim`` node both run, so a node graph
and an offline run compare sample for sample. At sample k:

1. :meth:`PlantSimulator.measure` returns what the sensors read at t_k (base and payload
   acceleration, dynamic chamber pressure), with offsets and noise;
2. :meth:`PlantSimulator.advance` holds the actuator command over [t_k, t_k+1) and moves the
   isolator, the actuator and the ground to t_k+1.

The command is a valve voltage for :class:`~pneutdc_plant.actuator.ValveActuator` and a
chamber pressure for the ideal actuator of the paper's Fig. 3.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np

from pneutdc_common.state import concat_state, split_state
from pneutdc_common.validation import as_finite, as_nonnegative
from pneutdc_plant.ground import GroundMotion
from pneutdc_plant.isolator import Isolator
from pneutdc_plant.parameters import IsolatorParameters
from pneutdc_plant.sensors import SensorModel

__all__ = ['Actuator', 'PlantSample', 'PlantSimulator', 'PlantTruth', 'SensorNoise']


class Actuator(Protocol):
    """What the plant needs of an actuator (valve or ideal)."""

    pressure: float
    saturations: int

    def advance(self, command: float) -> tuple[float, float]:
        """Hold ``command`` for one sample; return chamber pressure at start and end [Pa]."""
        ...

    def reset(self) -> None:
        """Return to the static operating point."""
        ...

    def get_state(self) -> list[float]:
        """Dynamic state (:class:`~pneutdc_common.state.Stateful`)."""
        ...

    def set_state(self, values: Sequence[float]) -> None:
        """Set the dynamic state."""
        ...


class PlantSample(NamedTuple):
    """Sensor readings at one sample (SI units)."""

    index: int  # type: ignore[assignment]  # the sample number (shadows tuple.index)
    base_accel: float
    payload_accel: float
    chamber_pressure: float


class PlantTruth(NamedTuple):
    """True state at one sample (SI units; absolute motion unless named relative)."""

    base_displacement: float
    base_velocity: float
    base_accel: float
    payload_displacement: float
    payload_velocity: float
    payload_accel: float
    chamber_pressure: float


@dataclass(frozen=True)
class SensorNoise:
    """Noise (rms per sample) and DC offsets of the three sensors, SI units.

    Defaults are of the order of the paper's sensors at 1 kHz: PCB 393B05 broadband
    resolution ~4 ug rms (we use 5e-6 m/s^2 per sample) and PCB 106B resolution ~0.07 Pa
    (we use 0.05 Pa). Offsets default to zero.
    """

    payload_accel_noise: float = 5e-6
    base_accel_noise: float = 5e-6
    pressure_noise: float = 0.05
    payload_accel_offset: float = 0.0
    base_accel_offset: float = 0.0
    pressure_offset: float = 0.0

    def __post_init__(self) -> None:
        for name in ('payload_accel_noise', 'base_accel_noise', 'pressure_noise'):
            object.__setattr__(self, name, as_nonnegative(name, getattr(self, name)))
        for name in ('payload_accel_offset', 'base_accel_offset', 'pressure_offset'):
            object.__setattr__(self, name, as_finite(name, getattr(self, name)))


class PlantSimulator:
    """Ground + isolator + actuator + sensors at a fixed sample rate.

    Parameters
    ----------
    isolator : IsolatorParameters
        Table 1 plant.
    actuator : Actuator
        :class:`~pneutdc_plant.actuator.ValveActuator` (voltage commands) or
        :class:`~pneutdc_plant.actuator.IdealPressureActuator` (pressure commands).
    ground : GroundMotion
        Base motion; periodic records wrap around, others hold their last sample.
    noise : SensorNoise
        Sensor noise and offsets.
    seed : int
        Seed of the sensor noise (the ground carries its own seed).
    base_interpolation : {'cubic', 'linear', 'zoh'}
        See :mod:`pneutdc_plant.isolator`.

    Examples
    --------
    >>> from pneutdc_plant.actuator import ValveActuator, ValveParameters
    >>> from pneutdc_plant.ground import band_limited_random
    >>> plant = PlantSimulator(IsolatorParameters(), ValveActuator(ValveParameters()),
    ...                        band_limited_random(2.0, seed=3), SensorNoise(0, 0, 0))
    >>> s = plant.measure(); plant.advance(2.5); plant.index
    1
    """

    def __init__(
        self,
        isolator: IsolatorParameters,
        actuator: Actuator,
        ground: GroundMotion,
        noise: SensorNoise | None = None,
        seed: int = 0,
        base_interpolation: str = 'cubic',
    ) -> None:
        self.params = isolator
        self.ground = ground
        self.sample_rate = float(ground.sample_rate)
        self.isolator = Isolator(isolator, self.sample_rate, base_interpolation)
        self.actuator = actuator
        self.noise = noise if noise is not None else SensorNoise()
        seeds = np.random.SeedSequence([int(seed), 0x504E54]).spawn(3)
        n = self.noise
        self._payload_sensor = SensorModel(n.payload_accel_noise, n.payload_accel_offset, seeds[0])
        self._base_sensor = SensorModel(n.base_accel_noise, n.base_accel_offset, seeds[1])
        self._pressure_sensor = SensorModel(n.pressure_noise, n.pressure_offset, seeds[2])
        behind, ahead = self.isolator.behind, self.isolator.ahead
        acc = ground.acceleration.tolist()
        if ground.periodic:
            pre = acc[len(acc) - behind :] if behind else []
            post = acc[:ahead]
        else:
            pre, post = [acc[0]] * behind, [acc[-1]] * ahead
        self._padded = pre + acc + post
        self._width = behind + ahead + 1
        self._n = len(acc)
        self._velocity = ground.velocity.tolist()
        self._displacement = ground.displacement.tolist()
        self.index = 0

    @property
    def time(self) -> float:
        """Time of the current sample [s]."""
        return self.index / self.sample_rate

    def _ground_index(self, k: int) -> int:
        if k < self._n:
            return k
        return k % self._n if self.ground.periodic else self._n - 1

    def measure(self) -> PlantSample:
        """Sensor readings at the current sample."""
        g = self._ground_index(self.index)
        pressure = self.actuator.pressure
        payload = self.isolator.payload_accel(pressure)
        base = self._padded[g + self.isolator.behind]
        return PlantSample(
            self.index,
            self._base_sensor.measure(base),
            self._payload_sensor.measure(payload),
            self._pressure_sensor.measure(pressure),
        )

    def truth(self) -> PlantTruth:
        """True state at the current sample."""
        g = self._ground_index(self.index)
        iso = self.isolator
        pressure = self.actuator.pressure
        base_d, base_v = self._displacement[g], self._velocity[g]
        return PlantTruth(
            base_d,
            base_v,
            self._padded[g + iso.behind],
            base_d + iso.relative_displacement,
            base_v + iso.relative_velocity,
            iso.payload_accel(pressure),
            pressure,
        )

    def get_state(self) -> list[float]:
        """Isolator [z, z'] then actuator state (:class:`~pneutdc_common.state.Stateful`).

        The ground record and the sensor noise are inputs, not state.
        """
        return concat_state((self.isolator, self.actuator))

    def set_state(self, values: Sequence[float]) -> None:
        """Set the isolator and actuator state from :meth:`get_state`'s layout."""
        split_state((self.isolator, self.actuator), values)

    def advance(self, command: float) -> None:
        """Hold ``command`` (valve volts or pressure) over one interval; move to t_k+1."""
        start, end = self.actuator.advance(command)
        g = self._ground_index(self.index)
        self.isolator.advance(self._padded[g : g + self._width], start, end)
        self.index += 1
