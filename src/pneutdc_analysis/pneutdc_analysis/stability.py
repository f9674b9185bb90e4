"""Stability of the discrete closed loop: poles, and the stable range of the TDC gain b.

The loop of :class:`~pneutdc_analysis.simulator.ClosedLoop` is linear apart from its clamps,
so its one-sample transition matrix (from :func:`~pneutdc_analysis.simulator.linearise`, the
very objects the simulator steps) has the discrete closed-loop poles as eigenvalues. A
configuration is stable when every pole lies inside the unit circle, apart from one
*marginal* pole at z = 1 that every configuration with the modified integrator has: a
constant chamber pressure offset moves the payload to a new static height, which the
integrators 1/(s + a) cannot see (they reject DC), so nothing pulls it back. That mode does not
grow; in a lab the table's levelling valves set the static height.

:func:`gain_sweep` scans b over (0, 2 m/Ap): the neutral-type delay equation of TDC,
(m/Ap) x''(t) = (m/Ap - b) x''(t - L) + ..., bounds any stable b by 2 m/Ap; Eq. (10) of the
paper gives the tighter sufficient bound m/Ap.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pneutdc_analysis.graphvalues import GraphValues
from pneutdc_analysis.scenarios import Scenario, apply_scenario, build_loop
from pneutdc_analysis.simulator import linearise
from pneutdc_plant.config import build_isolator, transport_for_residual
from pneutdc_plant.ground import band_limited_random

__all__ = [
    'MARGINAL_TOLERANCE',
    'GainSweep',
    'Poles',
    'closed_loop_poles',
    'gain_sweep',
    'stable_intervals',
]

#: Poles within this distance of z = 1 are the marginal static-height mode.
MARGINAL_TOLERANCE = 1e-6


@dataclass(frozen=True)
class Poles:
    """Discrete closed-loop poles of one configuration."""

    poles: np.ndarray
    marginal: int
    radius: float

    @property
    def stable(self) -> bool:
        """All poles inside the unit circle except the marginal static-height mode."""
        return self.radius < 1.0

    def to_dict(self) -> dict[str, object]:
        """JSON-friendly summary."""
        return {
            'stable': self.stable,
            'spectral_radius': self.radius,
            'marginal_poles_at_1': self.marginal,
            'n_poles': int(self.poles.size),
        }


def _linear_values(values: GraphValues) -> GraphValues:
    out = {node: dict(v) for node, v in values.items()}
    plant = out['plant_sim']
    plant.update(
        ground_kind='none',
        payload_accel_noise=0.0,
        base_accel_noise=0.0,
        pressure_noise=0.0,
        amplitude_exponent=0.0,
    )
    return out


def closed_loop_poles(applied: GraphValues, chosen: Scenario) -> Poles:
    """Poles of the loop of scenario ``chosen`` with configuration ``applied``.

    ``applied`` already includes the scenario's overrides
    (:func:`~pneutdc_analysis.scenarios.apply_scenario`); ``chosen`` gives the signal sources.
    Ground motion and sensor noise do not affect the poles and are switched off; the
    amplitude dependence of the valve (non-linear) is switched off.
    """
    applied = _linear_values(applied)
    fs = applied['plant_sim']['sample_rate']
    ground = band_limited_random(0.01, 0.0, sample_rate=fs)
    loop = build_loop(applied, chosen, ground)
    loop.tdc.enable(immediately=True)
    poles = np.linalg.eigvals(linearise(loop))
    mags = np.abs(poles)
    near_one = np.abs(poles - 1.0) < MARGINAL_TOLERANCE
    others = mags[~near_one]
    radius = float(others.max()) if others.size else 0.0
    return Poles(poles=poles, marginal=int(near_one.sum()), radius=radius)


def stable_intervals(gains: np.ndarray, stable: np.ndarray) -> list[tuple[float, float]]:
    """Contiguous [first, last] sampled gains where ``stable`` is True."""
    intervals: list[tuple[float, float]] = []
    start: float | None = None
    for i, ok in enumerate(stable):
        if ok and start is None:
            start = float(gains[i])
        elif not ok and start is not None:
            intervals.append((start, float(gains[i - 1])))
            start = None
    if start is not None:
        intervals.append((start, float(gains[-1])))
    return intervals


@dataclass(frozen=True)
class GainSweep:
    """Spectral radius against b for each delayed-input mode and residual delay."""

    gains: np.ndarray
    residual_delays: np.ndarray
    modes: tuple[str, ...]
    radius: dict[str, np.ndarray]  # mode -> array (n_delays, n_gains)
    mass_per_area: float
    command_latency: int

    def intervals(self, mode: str, delay_index: int) -> list[tuple[float, float]]:
        """Stable intervals of b for one mode and residual delay."""
        return stable_intervals(self.gains, self.radius[mode][delay_index] < 1.0)

    def to_dict(self) -> dict[str, object]:
        """JSON-friendly summary: stable ranges per mode and residual delay."""
        table = {}
        for mode in self.modes:
            table[mode] = {
                f'{d * 1e3:g} ms': [list(iv) for iv in self.intervals(mode, i)]
                for i, d in enumerate(self.residual_delays)
            }
        return {
            'mass_per_area': self.mass_per_area,
            'two_mass_per_area': 2 * self.mass_per_area,
            'gain_grid': [float(self.gains[0]), float(self.gains[-1]), int(self.gains.size)],
            'command_latency_samples': self.command_latency,
            'stable_ranges': table,
        }


def gain_sweep(
    values: GraphValues,
    chosen: Scenario,
    residual_delays: Sequence[float],
    modes: Sequence[str] = ('measured', 'commanded'),
    n_gains: int = 120,
    progress=None,
) -> GainSweep:
    """Spectral radius of the loop over b in (0, 2 m/Ap) for each mode and residual delay.

    Parameters
    ----------
    values : GraphValues
        Configuration of the graph.
    chosen : Scenario
        Scenario whose loop is analysed (normally ``all``).
    residual_delays : sequence of float
        Residual actuator delays [s] (:func:`pneutdc_plant.config.residual_delay`).
    modes : sequence of str
        ``delayed_input`` values to compare.
    n_gains : int
        Number of gains, evenly spaced strictly inside (0, 2 m/Ap).
    """
    base = apply_scenario(values, chosen)
    plant = base['plant_sim']
    latency = int(plant['command_latency'])
    bound = build_isolator(plant).mass_per_area
    gains = np.linspace(0.0, 2.0 * bound, n_gains + 2)[1:-1]
    delays = np.asarray(residual_delays, dtype=float)
    radius: dict[str, np.ndarray] = {}
    for mode in modes:
        grid = np.zeros((delays.size, gains.size))
        for i, delay in enumerate(delays):
            for j, gain in enumerate(gains):
                trial = {node: dict(v) for node, v in base.items()}
                trial['plant_sim']['transport_delay'] = transport_for_residual(plant, delay)
                trial['tdc_controller'].update(gain=float(gain), delayed_input=mode)
                grid[i, j] = closed_loop_poles(trial, chosen).radius
                if progress is not None:
                    progress(1)
        radius[mode] = grid
    return GainSweep(gains, delays, tuple(modes), radius, bound, latency)
