"""Offline closed loop at the sample rate, built from the same core objects as the nodes.

One call of :meth:`ClosedLoop.step` is one sample of the node graph:

1. the plant's sensors are read at t_k (:meth:`PlantSimulator.measure`);
2. the state estimator filters and integrates the payload acceleration (Section 3.1);
3. the TDC computes the desired chamber pressure (Eq. 9);
4. the compensator turns it into a valve voltage (Fig. 9), or the ideal actuator takes the
   pressure itself;
5. the command reaches the plant after ``command_latency`` samples (1 by default: the
   command computed from sample k is held from t_k+1, as on the real-time graph and on a
   DAQ that writes its output at the next tick) and the plant advances to t_k+1.

Everything in the loop is linear except the clamps, so :func:`linearise` obtains the exact
one-sample transition matrix of the loop by stepping it from unit states;
:mod:`pneutdc_analysis.stability` takes its eigenvalues as the discrete closed-loop poles.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from pneutdc_actuator.supervisor import ValveSupervisor
from pneutdc_common.errors import InstabilityError, ParameterError
from pneutdc_common.state import Stateful, concat_state, split_state
from pneutdc_controller.estimator import StateEstimator
from pneutdc_controller.tdc import TimeDelayController
from pneutdc_plant.plant import PlantSimulator

__all__ = [
    'SIGNAL_SOURCES',
    'ClosedLoop',
    'SimulationResult',
    'SteppedLoop',
    'lead_in',
    'linearise',
    'record_plan',
    'transition_matrix',
]

#: Where the TDC takes its states and its delayed (acceleration, pressure) pair from.
SIGNAL_SOURCES = ('estimator', 'truth')

#: Recorded channels: name -> unit.
CHANNELS = {
    'time': 's',
    'base_accel': 'm/s^2',
    'payload_accel': 'm/s^2',
    'chamber_pressure': 'Pa',
    'desired_pressure': 'Pa',
    'valve_voltage': 'V',
    'payload_displacement': 'm',
    'payload_velocity': 'm/s',
    'estimated_displacement': 'm',
    'estimated_velocity': 'm/s',
    'tdc_blend': '',
}


@dataclass
class SimulationResult:
    """Time series of a run (SI units), plus run metadata.

    ``channels`` maps each name of :data:`CHANNELS` to an array; ``base_accel``,
    ``payload_accel`` and ``chamber_pressure`` are what the sensors read, the
    ``payload_displacement``/``payload_velocity`` are the truth.
    """

    sample_rate: float
    channels: dict[str, np.ndarray]
    meta: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.channels[name]

    def __len__(self) -> int:
        return len(self.channels['time'])

    def save_npz(self, path: str) -> None:
        """Write the channels to a compressed ``.npz`` file."""
        arrays: dict[str, Any] = {'sample_rate': self.sample_rate, **self.channels}
        np.savez_compressed(path, **arrays)


class ClosedLoop:
    """Plant, estimator, TDC and compensator wired as in the paper's Fig. 5.

    Parameters
    ----------
    plant : PlantSimulator
        The simulated table.
    estimator : StateEstimator
        Section 3.1 estimator (also used for the delayed pair when ``pair_source`` is
        'estimator').
    tdc : TimeDelayController
        Eq. (9).
    compensator : ValveSupervisor or None
        The Fig. 9 compensator under its safety supervisor (the object the
        ``actuator_compensator`` node steps); None when the plant has the ideal pressure
        actuator, which then receives the desired pressure itself.
    command_latency : int
        Samples between reading sample k and the command taking effect (>= 0).
    state_source, pair_source : {'estimator', 'truth'}
        Where the TDC gets x_p, x_p' and the delayed (x_p'', p) pair from. 'truth' is for the
        paper's idealised simulations only.
    divergence_limit : float
        |payload acceleration| above which the run stops with InstabilityError [m/s^2].
    static_pressure : float, optional
        P0 [Pa]. The nodes exchange the *absolute* chamber pressure (sensor_msgs/FluidPressure
        convention) and subtract P0; given P0, the loop rounds the measured pressure the same
        way, (P0 + p) - P0, so that it and the node graph agree bit for bit.
    """

    def __init__(
        self,
        plant: PlantSimulator,
        estimator: StateEstimator,
        tdc: TimeDelayController,
        compensator: ValveSupervisor | None = None,
        command_latency: int = 1,
        state_source: str = 'estimator',
        pair_source: str = 'estimator',
        divergence_limit: float = 50.0,
        static_pressure: float | None = None,
    ) -> None:
        for name, value in (('state_source', state_source), ('pair_source', pair_source)):
            if value not in SIGNAL_SOURCES:
                raise ParameterError(f'{name} must be one of {SIGNAL_SOURCES}, got {value!r}')
        if int(command_latency) != command_latency or command_latency < 0:
            raise ParameterError(
                f'command_latency must be a whole number >= 0, got {command_latency}'
            )
        self.plant = plant
        self.estimator = estimator
        self.tdc = tdc
        self.compensator = compensator
        self.command_latency = int(command_latency)
        self.state_source = state_source
        self.pair_source = pair_source
        self.divergence_limit = float(divergence_limit)
        self._idle = compensator.core.config.bias_voltage if compensator is not None else 0.0
        self._period_ns = int(round(1e9 / plant.sample_rate))
        self._pending: deque[float] = deque([self._idle] * self.command_latency)
        self.reference = 0.0
        self._needs_truth = state_source == 'truth' or pair_source == 'truth'
        self._p0 = static_pressure

    @property
    def idle_command(self) -> float:
        """Command of the passive table: bias voltage (valve) or zero pressure (ideal)."""
        return self._idle

    def step(self) -> tuple[Any, ...]:
        """Run one sample; return (measurement, estimate, desired pressure, command)."""
        plant = self.plant
        meas = plant.measure()
        measured_pressure = meas.chamber_pressure
        if self._p0 is not None:
            measured_pressure = (self._p0 + measured_pressure) - self._p0
        est = self.estimator.step(meas.payload_accel, measured_pressure)
        if self._needs_truth:
            truth = plant.truth()
            if self.state_source == 'truth':
                x, v = truth.payload_displacement, truth.payload_velocity
            else:
                x, v = est.displacement, est.velocity
            if self.pair_source == 'truth':
                a, p = truth.payload_accel, truth.chamber_pressure
            else:
                a, p = est.accel, est.pressure
        else:
            x, v, a, p = est
        tdc = self.tdc
        desired = tdc.step(x, v, a, p, self.reference)
        comp = self.compensator
        if comp is None:
            command = desired
        else:
            stamp = plant.index * self._period_ns
            command = comp.lockstep_sample(stamp, desired, tdc.blend, measured_pressure)
        if self.command_latency:
            self._pending.append(command)
            applied = self._pending.popleft()
        else:
            applied = command
        plant.advance(applied)
        return meas, est, desired, command

    def _parts(self) -> list[Stateful]:
        parts: list[Stateful] = [self.plant, self.estimator]
        if self.compensator is not None:
            parts.append(self.compensator.core)
        parts.append(self.tdc)
        return parts

    def get_state(self) -> list[float]:
        """Plant, commands in flight (about the idle command), estimator, compensator, TDC.

        (:class:`~pneutdc_common.state.Stateful`: the linear state of the whole loop.)
        """
        state = self.plant.get_state() + [v - self._idle for v in self._pending]
        return state + concat_state(self._parts()[1:])

    def set_state(self, values: Sequence[float]) -> None:
        """Set the loop's state from :meth:`get_state`'s layout."""
        n_plant = len(self.plant.get_state())
        n_pending = len(self._pending)
        self.plant.set_state(values[:n_plant])
        self._pending = deque(v + self._idle for v in values[n_plant : n_plant + n_pending])
        split_state(self._parts()[1:], values[n_plant + n_pending :])

    def exact_pressure(self) -> None:
        """Stop rounding the measured pressure through P0 + p (see ``static_pressure``)."""
        self._p0 = None

    def enable(self) -> None:
        """Switch TDC on (bumpless; the compensator engages at the same sample)."""
        self.tdc.enable()

    def disable(self) -> None:
        """Switch TDC off (ramps to passive)."""
        self.tdc.disable()

    def run(
        self,
        duration: float,
        settle: float = 0.0,
        enable_at: float | None = None,
        progress: Any = None,
    ) -> SimulationResult:
        """Simulate ``settle`` seconds unrecorded, then record ``duration`` seconds.

        Parameters
        ----------
        duration : float
            Recorded length [s].
        settle : float
            Unrecorded lead-in so start-up transients die out [s].
        enable_at : float, optional
            Recorded time at which TDC is switched on (transient runs); None leaves the TDC
            as it is.
        progress : callable, optional
            Called as ``progress(samples_done)`` every 1000 samples (e.g. ``tqdm.update``).

        Raises
        ------
        InstabilityError
            When the payload acceleration exceeds ``divergence_limit``.
        """
        fs = self.plant.sample_rate
        n_settle, n, k_on = record_plan(fs, duration, settle, enable_at)
        step = self.step
        limit = self.divergence_limit

        def settle_step(t: float) -> None:
            meas = step()[0]
            if not abs(meas.payload_accel) < limit:
                raise InstabilityError(self._diverged(meas.payload_accel, t))

        lead_in(settle_step, n_settle, fs, settle, progress)
        cols: dict[str, list[float]] = {name: [] for name in CHANNELS}
        base, payload, pressure = (
            cols['base_accel'],
            cols['payload_accel'],
            cols['chamber_pressure'],
        )
        desired_c, volts = cols['desired_pressure'], cols['valve_voltage']
        est_x, est_v, blend = (
            cols['estimated_displacement'],
            cols['estimated_velocity'],
            cols['tdc_blend'],
        )
        true_x, true_v = cols['payload_displacement'], cols['payload_velocity']
        truth = self.plant.truth
        tdc = self.tdc
        for i in range(n):
            if i == k_on:
                self.enable()
            tr = truth()
            meas, est, desired, command = step()
            if not abs(meas.payload_accel) < limit:
                raise InstabilityError(self._diverged(meas.payload_accel, i / fs))
            base.append(meas.base_accel)
            payload.append(meas.payload_accel)
            pressure.append(meas.chamber_pressure)
            desired_c.append(desired)
            volts.append(command)
            est_x.append(est.displacement)
            est_v.append(est.velocity)
            true_x.append(tr.payload_displacement)
            true_v.append(tr.payload_velocity)
            blend.append(tdc.blend)
            if progress is not None and i % 1000 == 999:
                progress(1000)
        cols['time'] = (np.arange(n) / fs).tolist()
        channels = {name: np.asarray(values, dtype=float) for name, values in cols.items()}
        return SimulationResult(fs, channels)

    def _diverged(self, value: float, t: float) -> str:
        return (
            f'payload acceleration reached {value:.3g} m/s^2 at t = {t:.3f} s '
            f'(limit {self.divergence_limit:g}): the closed loop is unstable with '
            f'b = {self.tdc.config.gain:g}, delayed_input = {self.tdc.config.delayed_input}'
        )


def record_plan(
    sample_rate: float, duration: float, settle: float, enable_at: float | None
) -> tuple[int, int, int | None]:
    """Samples of a run: ``(lead-in, record, recorded sample at which TDC goes on or None)``.

    Raises
    ------
    ParameterError
        When ``duration`` gives no sample at ``sample_rate`` [Hz].
    """
    n = int(round(duration * sample_rate))
    if n < 1:
        raise ParameterError(f'duration {duration} s gives no samples at {sample_rate} Hz')
    k_on = None if enable_at is None else int(round(enable_at * sample_rate))
    return int(round(settle * sample_rate)), n, k_on


def lead_in(
    step: Callable[[float], None],
    samples: int,
    sample_rate: float,
    settle: float,
    progress: Callable[[int], Any] | None,
) -> None:
    """The unrecorded lead-in: ``step(t)`` for each sample, t [s] negative, before the record.

    ``progress(1000)`` is called every 1000 samples.
    """
    for i in range(samples):
        step(i / sample_rate - settle)
        if progress is not None and i % 1000 == 999:
            progress(1000)


def linearise(loop: ClosedLoop, epsilon: float = 1e-6) -> np.ndarray:
    """One-sample transition matrix of the loop with zero ground motion and no noise.

    Every state variable is set to ``epsilon`` in turn (the others zero), the loop is
    stepped once and the new state divided by ``epsilon`` gives that column. The clamps are
    never reached at this amplitude, so the result is exact for the linear loop.

    The loop is modified; build a fresh one for simulation. The plant must have a
    ground motion of zero amplitude and noise-free sensors; the TDC must be fully on.
    """
    plant = loop.plant
    if np.any(plant.ground.acceleration != 0.0):
        raise ParameterError('linearise needs a plant with zero ground motion')
    if plant.noise.payload_accel_noise or plant.noise.pressure_noise:
        raise ParameterError('linearise needs noise-free sensors')
    if loop.tdc.blend != 1.0:
        raise ParameterError('linearise needs the TDC fully enabled (ramp finished)')
    loop.exact_pressure()  # the absolute-pressure rounding of the messages is not dynamics
    if loop.compensator is not None:
        loop.step()  # engage the compensator (its bumpless start resets the derivatives)
    return transition_matrix(loop, epsilon)


class SteppedLoop(Stateful, Protocol):
    """A loop with a Stateful state that advances one sample per :meth:`step`."""

    def step(self) -> Any:
        """Advance one sample."""
        ...


def transition_matrix(loop: SteppedLoop, epsilon: float = 1e-6) -> np.ndarray:
    """One-sample transition matrix of a linear loop about zero, through its Stateful state.

    Every state variable is set to ``epsilon`` in turn (the others zero), the loop is
    stepped once and the new state divided by ``epsilon`` gives that column. The loop's
    inputs must be zero (no ground motion, no noise).
    """
    total = len(loop.get_state())
    matrix = np.zeros((total, total))
    for column in range(total):
        unit = [0.0] * total
        unit[column] = epsilon
        loop.set_state(unit)
        loop.step()
        matrix[:, column] = np.asarray(loop.get_state()) / epsilon
    if not np.all(np.isfinite(matrix)):
        raise InstabilityError('linearisation produced non-finite entries')
    return matrix
