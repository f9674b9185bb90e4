"""When the valve may be driven: the compensator's safety state machine (ROS-free).

The compensator of Fig. 9 turns the TDC's desired chamber pressure into a valve voltage.
:class:`ValveSupervisor` decides, sample by sample, whether it may: it is the only way the
``actuator_compensator`` node and the offline simulator drive the valve, so both switch,
trip and re-arm at the same sample.

States (:attr:`ValveSupervisor.state`):

``passive``
    The TDC is off (``blend`` = 0): the valve holds its bias voltage, the passive table.
``warming``
    The TDC is on but its demand has not been established yet (fewer than ``warm_up``
    demands since start or re-arm, e.g. while the graph starts up): a demand that is missing
    or stale holds the valve at bias *without* latching a fault. So does a stale demand while
    passive: the valve is at bias anyway, and the TDC itself refuses to switch on while its
    input is missing.
``driving``
    Feedforward + PD feedback drive the valve (:class:`~pneutdc_actuator.compensator.\
PressureCompensator`).
``tripped``
    A fault latched: the valve is at bias on every pressure sample until the TDC has been
    seen off (a demand with ``blend`` = 0), that is until an explicit re-arm.

Faults, each with its reason on ``/diagnostics``:

* the demand is stale: the newest demand is more than ``stale_samples`` samples (by
  stamp) behind the measured pressure, and pressure samples have kept arriving for
  ``stale_time`` without a demand (:class:`~pneutdc_common.safety.Starvation`: a pause of
  the whole process and the burst after it are not staleness): the estimator or the TDC
  stopped;
* no chamber pressure for ``input_timeout`` seconds (the plant or the sensor stopped);
* the valve was clamped in more than half of the samples over ``saturation_time``
  (the loop no longer controls the pressure).

The safe state itself is watched: the bias is the valve's *hold* voltage, a property of the
rig (identified at commissioning). A bias that does not hold drains or fills the chamber
while everything says "safe": :class:`HoldDrift` raises ERROR when the chamber pressure
drifts with the valve at bias, and :func:`bias_change_problem` refuses a live bias change
while the valve is driven, or one larger than ``bias_step_limit``.

Time is an injected clock (seconds): ``time.monotonic`` in the node, the table time in the
simulator and in the unit tests, which therefore check every rule exactly, in sample time,
without sleeping.
"""

from __future__ import annotations

import time

from pneutdc_actuator.compensator import CompensatorConfig, PressureCompensator
from pneutdc_common.safety import Clock, FaultLatch, SilenceWatchdog, Starvation
from pneutdc_common.validation import as_int_at_least, as_positive

__all__ = ['STATES', 'WARM_UP', 'HoldDrift', 'ValveSupervisor', 'bias_change_problem']

#: Demands that must have arrived (since start or re-arm) before a stale demand latches a
#: fault; before that, a missing demand only holds the valve at bias (start-up of the graph).
WARM_UP = 200
#: The states of :class:`ValveSupervisor` (see the module docstring).
STATES = ('passive', 'warming', 'driving', 'tripped')
#: What to do with an input message: pair it, or answer it with the bias voltage.
PAIR, BIAS = 'pair', 'bias'


class ValveSupervisor:
    """The compensator's on/off, staleness, saturation and re-arm logic.

    Parameters
    ----------
    compensator : PressureCompensator
        The feedforward + PD law it drives (Fig. 9).
    period_ns : int
        Sample period [ns].
    stale_samples : int
        A demand more than this many samples behind the measured pressure is stale.
    input_timeout : float
        Seconds without a chamber pressure sample that trip the valve to bias.
    stale_time : float, optional
        Seconds of pressure samples without a demand before a demand that trails is stale
        (default one sample period).
    warm_up : int
        Demands needed after start or re-arm before a stale demand latches a fault.
    clock : callable, optional
        Time source [s] (default ``time.monotonic``).
    check_period : float
        Period of :meth:`check` [s] (the node's silence timer).

    Examples
    --------
    >>> from pneutdc_actuator.compensator import CompensatorConfig
    >>> t = [0.0]
    >>> sup = ValveSupervisor(PressureCompensator(CompensatorConfig()), 1_000_000, 5, 0.5,
    ...                       warm_up=2, clock=lambda: t[0])
    >>> for k in range(4):                      # TDC on, demand and pressure in step
    ...     t[0] = k * 1e-3
    ...     v = sup.lockstep_sample(k * 1_000_000, 0.0, 1.0, 0.0)
    >>> sup.state, v
    ('driving', 2.5)
    >>> for k in range(4, 11):                  # the demand stops, the pressure goes on
    ...     t[0] = k * 1e-3
    ...     what = sup.pressure(k * 1_000_000)
    >>> sup.state, what
    ('tripped', 'bias')
    >>> sup.fault
    'tdc/pressure_demand stale: the newest is 6 samples older than chamber/pressure (limit 5), \
none for 6 ms of pressure samples (stale_time 1 ms)'
    >>> sup.demand(11 * 1_000_000, 0.0)          # the TDC seen off: re-armed
    'rearmed'
    """

    def __init__(
        self,
        compensator: PressureCompensator,
        period_ns: int,
        stale_samples: int,
        input_timeout: float,
        warm_up: int = WARM_UP,
        clock: Clock = time.monotonic,
        check_period: float = 0.01,
        stale_time: float | None = None,
    ) -> None:
        self.core = compensator
        self.period_ns = as_int_at_least('period_ns', period_ns, 1, 'ns')
        self.stale_samples = as_int_at_least('stale_samples', stale_samples, 1, 'samples')
        self.warm_up = as_int_at_least('warm_up', warm_up, 0, 'demands')
        as_positive('input_timeout', input_timeout, 's')
        self._stale_ns = self.stale_samples * self.period_ns
        self._period_s = self.period_ns / 1e9
        self.stale_time = self._period_s if stale_time is None else float(stale_time)
        self._starvation = Starvation(5 * self._period_s, clock)
        self.latch = FaultLatch(clock)
        self.pressure_watchdog = SilenceWatchdog(input_timeout, check_period, clock)
        self.engaged = False
        self._sat_level = 0.0
        self._sat_weight = self._saturation_weight()
        #: Stamp [ns] of the newest demand taken (None before the first).
        self.last_demand: int | None = None
        self._first_pressure: int | None = None
        #: Demands taken since start or the last re-arm.
        self.demands_seen = 0
        #: Pressure samples answered with the bias voltage (tripped, or warming up).
        self.safe_commands = 0
        #: Newest stamp [ns] whose pressure was answered with the bias (-1: none since the
        #: pairing started): its demand, should it come later, is not commanded again.
        self.answered_at_bias = -1
        #: Paired samples not commanded a second time (:meth:`answered`).
        self.superseded = 0

    def _saturation_weight(self) -> float:
        n = int(round(self.core.config.saturation_time * self.core.config.sample_rate))
        return 1.0 / n if n > 0 else 0.0

    def reconfigure(self, config: CompensatorConfig) -> None:
        """Apply new compensator gains or limits (a live parameter change)."""
        self.core.reconfigure(config)
        self._sat_weight = self._saturation_weight()

    # -- state ----------------------------------------------------------------------------
    @property
    def fault(self) -> str | None:
        """The latched fault (None when none holds)."""
        return self.latch.fault

    @property
    def state(self) -> str:
        """One of :data:`STATES`."""
        if self.latch.tripped:
            return 'tripped'
        if self.engaged:
            return 'driving' if self.demands_seen >= self.warm_up else 'warming'
        return 'passive'

    def trip(self, reason: str, stamp_ns: int | None = None) -> float:
        """Latch ``reason``; the valve goes to bias at once. Returns the bias voltage."""
        self.latch.trip(reason, stamp_ns)
        self.engaged = False
        return self.core.hold()

    def _rearm(self) -> None:
        self.latch.clear()
        self.engaged = False
        self._sat_level = 0.0
        self.demands_seen = 0

    # -- inputs ---------------------------------------------------------------------------
    def demand(self, stamp: int, blend: float) -> str:
        """A demand with valid values arrived: ``'pair'`` it, or not (tripped).

        While tripped, a demand with ``blend`` = 0 (the TDC seen off) re-arms: returns
        ``'rearmed'`` (the caller forgets its pairing state); any other returns ``'hold'``.
        The caller pairs a ``'pair'`` demand and calls :meth:`demand_taken` once the
        pairing accepted its stamp (a forged far-ahead stamp is not taken).
        """
        if not self.latch.tripped:
            return PAIR
        if self.last_demand is None or stamp > self.last_demand:
            self.last_demand = stamp
            self._starvation.arrived()
        if blend == 0.0:
            self._rearm()
            return 'rearmed'
        return 'hold'

    def demand_taken(self, stamp: int) -> None:
        """The demand with ``stamp`` was accepted by the pairing: it is the newest real one."""
        self.last_demand = stamp
        self._starvation.arrived()
        self.demands_seen += 1

    def pressure(self, stamp: int) -> str:
        """A plausible chamber pressure sample arrived: ``'pair'`` it, or answer with bias.

        Judges the staleness of the demand against it: while the valve is driven a stale
        demand trips it to bias; while passive or warming up it only holds it at bias.
        """
        self.pressure_watchdog.arrived()
        self._starvation.other_arrived()
        if self._first_pressure is None:
            self._first_pressure = stamp
        if not self.latch.tripped and self._demand_stale(stamp):
            if not self.engaged or self.demands_seen < self.warm_up:
                # passive (the valve is at bias anyway), or the demand is not established
                # yet: answer with the bias, clocked by the pressure, without a fault
                self.core.hold()
                self.safe_commands += 1
                self.answered_at_bias = max(self.answered_at_bias, stamp)
                return BIAS
            lag = (stamp - (self.last_demand or self._first_pressure)) // self.period_ns
            self.trip(
                f'tdc/pressure_demand stale: the newest is {lag} samples older than '
                f'chamber/pressure (limit {self.stale_samples}), none for '
                f'{self._starvation.starved * 1e3:.0f} ms of pressure samples (stale_time '
                f'{self.stale_time * 1e3:g} ms)',
                stamp,
            )
        if self.latch.tripped:
            self.safe_commands += 1
            self.answered_at_bias = max(self.answered_at_bias, stamp)
            return BIAS
        return PAIR

    def answered(self, stamp: int, pressure_held: bool) -> bool:
        """Whether a paired sample was answered already, with the bias: not to command again.

        A pressure sample answered at bias because its demand was stale (or the valve
        tripped) gets no second command when its demand comes later and the pairing delivers
        the sample with that pressure held: a second command for it would reach the valve
        late, in a burst, ahead of the commands of the samples that follow (458 such
        commands once, in the realtime graph test). Counted in :attr:`superseded`.

        Parameters
        ----------
        stamp : int
            The paired sample's stamp [ns].
        pressure_held : bool
            The pairing delivered it with the pressure held (its demand came late).

        Examples
        --------
        >>> from pneutdc_actuator.compensator import CompensatorConfig, PressureCompensator
        >>> sup = ValveSupervisor(PressureCompensator(CompensatorConfig()), 1_000_000, 5, 0.5)
        >>> sup.answered_at_bias = 7_000_000   # the pressure of sample 7 got the bias
        >>> sup.answered(7_000_000, True), sup.answered(8_000_000, True), sup.superseded
        (True, False, 1)
        >>> sup.answered(6_000_000, False)     # its pressure was not held: a fresh pair
        False
        """
        if pressure_held and stamp <= self.answered_at_bias:
            self.superseded += 1
            return True
        return False

    def restart_pairing(self) -> None:
        """The caller's pairing starts again (a re-arm, a reset): no sample was answered."""
        self.answered_at_bias = -1

    @property
    def longest_starvation(self) -> float:
        """The longest the demand has been missing while pressure samples came [s]."""
        return self._starvation.longest

    def _demand_stale(self, stamp: int) -> bool:
        """True when the demand is more than ``stale_samples`` samples old at ``stamp``.

        In sample time (stamps) and in the time the pressure samples kept coming without a
        demand (``stale_time``): a demand that stops is found stale at the 6th pressure sample
        with the defaults of 5 samples and one period; a burst of samples after a pause of the
        process, with the controller close behind, is not stale.
        """
        if self.last_demand is None:
            first = self._first_pressure if self._first_pressure is not None else stamp
            return stamp - first > self._stale_ns
        if stamp - self.last_demand <= self._stale_ns:
            return False
        return self._starvation.starved >= self.stale_time

    def check(self) -> bool:
        """Periodic check (every ``check_period``): True if the pressure silence tripped it."""
        silent = self.pressure_watchdog.check()
        if silent is None or self.latch.tripped:
            return False
        self.trip(f'chamber/pressure: no sample for {silent:.3f} s')
        return True

    # -- the valve command ----------------------------------------------------------------
    def command(self, desired: float, measured: float, active: bool) -> float:
        """Valve voltage for one paired sample, following the TDC's on/off state.

        While the TDC is off (``active`` False) the valve holds its bias voltage and a fault
        is cleared (re-armed). When it comes on, the compensator restarts from rest
        (bumpless) and runs. After a fault the valve stays at bias until the TDC is seen off.
        """
        core = self.core
        if not active:
            if self.latch.tripped:
                self._rearm()
            self.engaged = False
            self._sat_level = 0.0
            return core.hold()
        if self.latch.tripped:
            return core.hold()
        if not self.engaged:
            core.reset()
            self.engaged = True
        volts = core.step(desired, measured)
        w = self._sat_weight
        if w:
            self._sat_level = (1.0 - w) * self._sat_level + (w if core.saturated else 0.0)
            if self._sat_level > 0.5:
                return self.trip(
                    f'valve clamped at {core.config.min_voltage:g}-'
                    f'{core.config.max_voltage:g} V in more than half of the last '
                    f'{core.config.saturation_time:g} s'
                )
        return volts

    def lockstep_sample(self, stamp: int, desired: float, blend: float, measured: float) -> float:
        """One sample of a loop whose inputs arrive in step (the offline simulator).

        The pressure of sample ``stamp`` first, then its demand, then the command: the order
        in which they reach the node in a lockstep graph.
        """
        answer = self.pressure(stamp)
        if self.demand(stamp, blend) != PAIR:
            return self.core.output
        self.demand_taken(stamp)
        if answer == BIAS:  # warming up: this sample was answered with the bias
            return self.core.output
        return self.command(desired, measured, blend > 0.0)


def bias_change_problem(old: float, new: float, engaged: bool, step_limit: float) -> str | None:
    """Why the bias voltage may not change live from ``old`` to ``new`` [V] (None: it may).

    Parameters
    ----------
    old, new : float
        The bias voltage now and the one asked for [V].
    engaged : bool
        Whether the valve is being driven (TDC on).
    step_limit : float
        Largest live change [V] (``bias_step_limit``).

    Examples
    --------
    >>> bias_change_problem(2.5, 2.52, False, 0.05) is None
    True
    >>> print(bias_change_problem(2.5, 2.0, False, 0.05)[:68])
    bias_voltage 2 V is 0.5 V from 2.5 V, more than bias_step_limit 0.05
    """
    if new == old:
        return None
    if engaged:
        return (
            f'bias_voltage cannot change while the valve is driven (TDC on): '
            f'switch TDC off first (asked {new:g} V, now {old:g} V)'
        )
    if abs(new - old) > step_limit:
        return (
            f'bias_voltage {new:g} V is {abs(new - old):.3g} V from {old:g} V, more than '
            f"bias_step_limit {step_limit:g} V: the bias is the valve's hold voltage "
            '(identified at commissioning); step it, or restart with the new value'
        )
    return None


class HoldDrift:
    """Whether the chamber pressure drifts while the valve sits at its bias (the hold).

    With the valve at a bias that holds, the chamber pressure stays at P0 but for the
    vibration (hundreds of pascals). The mean over 0.1 s is compared with a reference taken
    at the start of the hold and taken again every ``drift_time``: a difference beyond
    ``band`` *away from P0* is a drift (a wrong bias, a leak), named with its size until the
    hold ends. A chamber that relaxes toward P0 (after a trip from an excursion: the
    valve-tube-chamber's own time constant 1/a, Eq. 14, is about 10 s) is not drifting.

    Parameters
    ----------
    band : float
        Largest change of the mean pressure within ``drift_time`` [Pa] (0: off).
    drift_time : float
        Seconds after which the reference is taken again [s].
    sample_rate : float
        Samples per second [Hz].
    bias : float
        The bias voltage, named in the message [V].

    Examples
    --------
    >>> d = HoldDrift(5000.0, 5.0, 1000.0, 2.0)
    >>> for k in range(3000):              # draining at 8.7 kPa/s (a 0.5 V low bias)
    ...     d.add(-8.7 * k)
    >>> d.problem.split(':')[0]
    'chamber pressure drifts by -25.2 kPa in 2.9 s with the valve at its bias 2 V'
    >>> d.reset()
    >>> for k in range(3000):              # relaxing from +20 kPa toward P0: not a drift
    ...     d.add(20e3 * 0.9999 ** k)
    >>> d.problem is None
    True
    """

    def __init__(self, band: float, drift_time: float, sample_rate: float, bias: float) -> None:
        self.band = float(band)
        self.window = max(1, int(round(drift_time * sample_rate)))
        self.fs = float(sample_rate)
        self.bias = float(bias)
        self._mean_n = max(1, int(round(0.1 * sample_rate)))
        self.reset()

    def reset(self, bias: float | None = None) -> None:
        """The hold starts (again): forget the reference."""
        if bias is not None:
            self.bias = float(bias)
        self._sum, self._n = 0.0, 0
        self._ref: float | None = None
        self._age = 0
        #: What is wrong (None while the pressure holds).
        self.problem: str | None = None

    def add(self, pressure: float) -> None:
        """One dynamic chamber pressure sample [Pa] with the valve at bias."""
        if self.band <= 0.0 or pressure != pressure:  # off, or NaN
            return
        self._sum += pressure
        self._n += 1
        self._age += 1
        if self._n < self._mean_n:
            return
        mean = self._sum / self._n
        self._sum, self._n = 0.0, 0
        if self._ref is None:
            self._ref, self._age = mean, 0
            return
        # compared first, then retaken: the mean that closes a window is compared with its
        # reference too (retaken first, a drift_time of one mean compared nothing at all)
        drift = mean - self._ref
        if abs(drift) > self.band and abs(mean) > abs(self._ref):
            self.problem = (
                f'chamber pressure drifts by {drift / 1e3:+.3g} kPa in {self._age / self.fs:.2g} '
                f's with the valve at its bias {self.bias:g} V: the bias does not hold the '
                'chamber (identify the hold voltage) or the chamber leaks'
            )
        elif self._age >= self.window and self.problem is None:
            self._ref, self._age = mean, 0
