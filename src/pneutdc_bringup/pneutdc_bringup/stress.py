"""A bounded, self-stopping CPU load for stress tests and benchmarks (ROS-free).

``start_load`` starts ``workers`` processes (multiprocessing, ``spawn``) that each spin for
``duty`` of every 10 ms and sleep the rest. They stop by themselves ``seconds`` after the
call (an absolute CLOCK_MONOTONIC deadline, so a slow start does not stretch the load), when
:meth:`LoadHandle.stop` is called, or when the process that started them dies (each worker
polls its parent pid every period), so a crashed test or benchmark never leaves a CPU hog
behind. By default worker i is pinned to the i-th CPU this process may use, so two workers
on a 2-core machine load both cores whatever the scheduler would have done.

Command line::

    python -m pneutdc_bringup.stress --seconds 10 --workers 2 --duty 1.0

Examples
--------
>>> load = start_load(0.2, workers=1, duty=0.5)
>>> load.join(timeout=30)
True
>>> load.exit_codes
[0]
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import math
import multiprocessing as mp
import os
import signal
import sys
import time
from typing import Any

__all__ = ['PERIOD_S', 'LoadHandle', 'main', 'start_load']

#: Length of one busy + sleep cycle [s].
PERIOD_S = 0.010


def _worker(
    index: int,
    t_end: float,
    duty: float,
    parent: int,
    stop: Any,
    busy: Any,
    used: Any,
    began: Any,
    cpu: int | None,
) -> None:
    """Spin ``duty`` of every period until ``t_end``, a stop request, or the parent's death."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
        except OSError:
            pass  # a CPU taken away since: run unpinned
    spin = duty * PERIOD_S
    spent = 0.0
    cpu0 = time.process_time()
    cycle = began[index] = time.monotonic()
    while True:
        now = time.monotonic()
        if now >= t_end or stop.is_set() or os.getppid() != parent:
            break
        busy_until = min(now + spin, t_end)
        while time.monotonic() < busy_until:
            pass
        spent += time.monotonic() - now
        cycle += PERIOD_S
        rest = min(cycle, t_end) - time.monotonic()
        if rest > 0:
            stop.wait(rest)
        elif rest < -PERIOD_S:
            cycle = time.monotonic()  # preempted for a whole period: do not try to catch up
    busy[index] = spent
    used[index] = time.process_time() - cpu0


class LoadHandle:
    """The running load of :func:`start_load`.

    Attributes
    ----------
    seconds : float
        Length of the load [s] from the :func:`start_load` call.
    duty : float
        Fraction of every period each worker spins.
    deadline : float
        ``time.monotonic()`` at which the workers stop by themselves.
    processes : list of multiprocessing.Process
        The workers.
    cpus : list of int or None
        CPU each worker is pinned to (None: not pinned).
    """

    def __init__(
        self,
        seconds: float,
        duty: float,
        deadline: float,
        processes: list[Any],
        cpus: list[int | None],
        stop_event: Any,
        busy: Any,
        used: Any,
        began: Any,
    ) -> None:
        self.seconds = seconds
        self.duty = duty
        self.deadline = deadline
        self.processes = processes
        self.cpus = cpus
        self._stop = stop_event
        self._busy = busy
        self._used = used
        self._began = began

    @property
    def pids(self) -> list[int]:
        """Process ids of the workers."""
        return [p.pid for p in self.processes]

    @property
    def exit_codes(self) -> list[int | None]:
        """Exit code of every worker (None while it runs)."""
        return [p.exitcode for p in self.processes]

    def is_alive(self) -> bool:
        """True while any worker runs."""
        return any(p.is_alive() for p in self.processes)

    def busy_seconds(self) -> list[float]:
        """Wall seconds each worker spent in its spin phase (set when it stops; 0 before)."""
        return list(self._busy)

    def start_times(self) -> list[float]:
        """``time.monotonic()`` at which each worker began to spin (0 until it has)."""
        return list(self._began)

    def cpu_seconds(self) -> list[float]:
        """CPU seconds each worker got while it ran (set when it stops; 0 before).

        Less than :meth:`busy_seconds` when other processes competed for the CPU.
        """
        return list(self._used)

    def join(self, timeout: float | None = None) -> bool:
        """Wait for the workers to stop by themselves.

        Parameters
        ----------
        timeout : float, optional
            Longest wait [s] (None: until ``deadline`` has passed and they have stopped).

        Returns
        -------
        bool
            True if every worker has stopped.
        """
        t_end = None if timeout is None else time.monotonic() + timeout
        for p in self.processes:
            left = None if t_end is None else max(0.0, t_end - time.monotonic())
            p.join(left)
        return not self.is_alive()

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the load now (idempotent); kill workers that have not stopped in ``timeout`` s.

        Parameters
        ----------
        timeout : float
            Grace period [s] before SIGKILL.
        """
        self._stop.set()
        if not self.join(timeout):
            for p in self.processes:
                if p.is_alive():
                    p.kill()
                    p.join(1.0)

    def __enter__(self) -> LoadHandle:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def start_load(
    seconds: float,
    workers: int | None = None,
    duty: float = 1.0,
    *,
    pin: bool = True,
) -> LoadHandle:
    """Start a CPU load that stops by itself.

    Parameters
    ----------
    seconds : float
        How long the load lasts [s], counted from this call (> 0, finite).
    workers : int, optional
        Number of busy processes (default ``os.cpu_count()``: every core).
    duty : float
        Fraction of every 10 ms period each worker spins, in [0, 1]; it sleeps the rest.
    pin : bool
        Pin worker i to the i-th CPU of this process's affinity mask (round robin).

    Returns
    -------
    LoadHandle
        ``.stop()`` ends it early, ``.join()`` waits for its end; also a context manager.

    Raises
    ------
    ValueError
        For ``seconds`` not > 0 and finite, ``workers`` < 1, or ``duty`` outside [0, 1].

    Notes
    -----
    The workers are started with multiprocessing's ``spawn`` method (a fork of a process
    that runs DDS threads could deadlock), which imports the caller's main module in each
    worker: call this from a module, a test, or a script whose work is under
    ``if __name__ == '__main__':``, as multiprocessing requires.
    """
    seconds = float(seconds)
    duty = float(duty)
    workers = (os.cpu_count() or 1) if workers is None else int(workers)
    if not (math.isfinite(seconds) and seconds > 0):
        raise ValueError(f'stress load: seconds must be > 0 and finite, got {seconds}')
    if workers < 1:
        raise ValueError(f'stress load: workers must be >= 1, got {workers}')
    if not (0.0 <= duty <= 1.0):
        raise ValueError(f'stress load: duty must be in [0, 1], got {duty}')
    allowed = sorted(os.sched_getaffinity(0)) if pin and hasattr(os, 'sched_getaffinity') else []
    cpus: list[int | None] = [
        allowed[i % len(allowed)] if allowed else None for i in range(workers)
    ]
    ctx = mp.get_context('spawn')  # no fork of a process that may run DDS threads
    stop_event = ctx.Event()
    busy = ctx.Array('d', workers, lock=False)
    used = ctx.Array('d', workers, lock=False)
    began = ctx.Array('d', workers, lock=False)
    deadline = time.monotonic() + seconds
    procs = [
        ctx.Process(
            target=_worker,
            args=(i, deadline, duty, os.getpid(), stop_event, busy, used, began, cpus[i]),
            name=f'pneutdc-stress-{i}',
            daemon=True,
        )
        for i in range(workers)
    ]
    for p in procs:
        p.start()
    return LoadHandle(seconds, duty, deadline, procs, cpus, stop_event, busy, used, began)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: start the load, wait for its end (Ctrl-C stops it), print a summary.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit status (2 for a bad argument).
    """
    p = argparse.ArgumentParser(
        prog='python -m pneutdc_bringup.stress',
        description='Bounded, self-stopping CPU load: N processes spin D of every 10 ms.',
    )
    p.add_argument('--seconds', type=float, required=True, help='length of the load [s]')
    p.add_argument(
        '--workers', type=int, default=os.cpu_count(), help='busy processes (default: cores)'
    )
    p.add_argument('--duty', type=float, default=1.0, help='busy fraction of each 10 ms')
    p.add_argument('--no-pin', action='store_true', help='do not pin worker i to CPU i')
    args = p.parse_args(argv)
    try:
        load = start_load(args.seconds, args.workers, args.duty, pin=not args.no_pin)
    except ValueError as exc:
        print(f'stress: error: {exc}', file=sys.stderr)
        return 2
    t0 = time.monotonic()
    try:
        load.join(args.seconds + 30.0)
    except KeyboardInterrupt:
        pass
    finally:
        load.stop()
    wall = time.monotonic() - t0
    pinned = ', '.join('-' if c is None else str(c) for c in load.cpus)
    cpu = ', '.join(f'{c:.2f}' for c in load.cpu_seconds())
    print(
        f'stress: {len(load.cpus)} workers (CPUs {pinned}) at duty {args.duty:g} for '
        f'{wall:.2f} s; CPU {cpu} s'
    )
    return 0


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
