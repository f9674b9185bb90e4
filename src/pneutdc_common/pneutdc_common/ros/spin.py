"""Running node processes: one executor per process, spinning, a clean shutdown.

:func:`run` creates one executor per process and spins it until Ctrl-C / SIGTERM /
``rclpy.shutdown``, then closes and destroys the nodes cleanly. What it needs of a node is
the :class:`RunnableNode` protocol.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import gc
import os
import sys
import time
from typing import Any, ClassVar, Protocol

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from pneutdc_common.errors import ParameterError, PneutdcError
from pneutdc_common.ros import local
from pneutdc_common.ros.dds import use_profile
from pneutdc_common.ros.local import LocalTransport
from pneutdc_common.ros.parameters import command_line

__all__ = [
    'NodeShell',
    'RealtimeHold',
    'RunnableNode',
    'SpinGuard',
    'drain_after_signal',
    'flush_reliable',
    'make_executor',
    'run',
    'running',
    'spin',
]


#: Seconds a node's reliable publishers get, at the end of a process, for every subscriber
#: (a lagging recorder on another host) to acknowledge the last samples.
FLUSH_TIMEOUT = 5.0


def flush_reliable(
    node: Node, publishers: Sequence[Any], timeout: float = FLUSH_TIMEOUT
) -> list[str]:
    """Wait until every subscriber has acknowledged what ``publishers`` sent (one deadline).

    A reliable writer retransmits only while its process lives: a node that ends right
    after its last sample (the plant at the end of a run) would take the samples a lagging
    reader has not acknowledged yet with it. Returns the topics not acknowledged within
    ``timeout`` [s] and logs a warning naming them (a reader there may miss the end).
    """
    from rclpy.duration import Duration

    deadline = time.monotonic() + timeout
    late = []
    for pub in publishers:
        left = max(0.0, deadline - time.monotonic())
        if not pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
            late.append(pub.topic_name)
    if late:
        node.get_logger().warning(
            f'not acknowledged within {timeout:g} s by every subscriber: {", ".join(late)} '
            '(a reader there may miss the last samples)'
        )
    return late


class RunnableNode(Protocol):
    """What :func:`run` needs of a node.

    ``done`` ends the spin; a node whose ``drives_executor`` is True has a clock of its own
    (the realtime plant) and spins the process's executor in :meth:`spin_with`; ``close``
    runs before ``destroy_node`` (close a bag, wait for acknowledgements).
    """

    done: bool

    @property
    def drives_executor(self) -> bool:
        """True for a node with a clock of its own that spins the executor itself."""
        ...

    @property
    def context(self) -> Context:
        """The node's rclpy context."""
        ...

    def spin_with(self, executor: Any) -> None:
        """Drive ``executor`` until the node is done (only if ``drives_executor``)."""
        ...

    def close(self) -> None:
        """Release what the node holds, before it is destroyed."""
        ...

    def destroy_node(self) -> None:
        """Rclpy's own clean-up."""
        ...


class NodeShell(LocalTransport, Node):
    """Base of the pneutdc node shells: an rclpy node with :class:`RunnableNode` defaults.

    Its publishers and subscriptions deliver in-process when the process has switched that
    on (:mod:`pneutdc_common.ros.local`).
    """

    #: Whether this node spins the executor itself (see :meth:`spin_with`).
    drives_executor: ClassVar[bool] = False

    def __init__(self, node_name: str, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.done = False

    def spin_with(self, executor: Any) -> None:
        """Nodes that drive their executor override this (and set ``drives_executor``)."""
        raise NotImplementedError(f'{self.get_name()} does not drive an executor')

    def close(self) -> None:
        """Called by :func:`run` before ``destroy_node``; nothing to do by default."""


def make_executor(kind: str | None = None) -> Any:
    """One executor for the process: 'events' (default) or 'single'.

    ``PNEUTDC_EXECUTOR`` overrides the default. The EventsExecutor costs about a third of the
    CPU per message of the SingleThreadedExecutor (``docs/benchmarks.md``).
    """
    kind = kind or os.environ.get('PNEUTDC_EXECUTOR', 'events')
    if kind == 'events':
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    if kind == 'single':
        return SingleThreadedExecutor()
    raise ParameterError(f'executor must be events or single, got {kind!r}')


def spin(executor: Any, nodes: Sequence[RunnableNode] = (), drain: float = 1.0) -> None:
    """Spin until shutdown, or until a node sets its ``done`` attribute.

    ``EventsExecutor.spin()`` of the rclpy 7.1.6 wheels dispatches one callback and then
    blocks (measured here), so both executors are driven by ``spin_once`` on the same,
    persistent executor (which is what ``spin`` does internally). When several nodes share
    the executor, it keeps spinning ``drain`` seconds after the first is done so the others
    (the recorder) handle the last messages.
    """
    deadline = None
    guard = SpinGuard()
    while running():
        if deadline is None and any(n.done for n in nodes):
            if len(nodes) == 1:
                return
            deadline = time.monotonic() + drain
            for n in nodes:  # the run is over: the loop nodes stop driving (no silence trip)
                end = getattr(n, 'end_of_run', None)
                if end is not None:
                    end()
        if deadline is not None and time.monotonic() > deadline:
            return
        t0 = time.perf_counter()
        executor.spin_once(timeout_sec=0.1)
        guard.after(time.perf_counter() - t0)


def drain_after_signal(executor: Any, nodes: Sequence[Any]) -> None:
    """After a stop signal, spin the longest ``stop_drain`` [s] of ``nodes`` more.

    Every process of a graph gets the signal at once when its launcher dies (or the terminal
    closes): a recorder that closed its bag at once would miss what the others publish as
    they stop, the valve's last command (the bias) above all. A node that sets
    ``stop_drain`` keeps taking messages that long; the other nodes are not affected.
    """
    drain = max((float(getattr(n, 'stop_drain', 0.0)) for n in nodes), default=0.0)
    if drain <= 0.0 or running() or not rclpy.ok():
        return
    deadline = time.monotonic() + drain
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)


class RealtimeHold:
    """Keep a SCHED_FIFO process at normal priority while its DDS threads are created.

    A process started under ``chrt -f N`` (``--rt-priority``) gives every thread it
    creates that priority. Fast DDS's asynchronous writer thread (``dds.asyn.*``) was seen
    spinning from the moment it existed (finding F4), and at the loop's priority, on the
    loop's CPU, it kept the main thread of the same priority off the CPU for good: the
    node never came up, and every later process on that CPU waited behind it. So the main
    thread drops to normal priority before the DDS participant exists (:meth:`hold`):
    every DDS thread starts at normal priority, with time slicing. Once the nodes exist
    (:meth:`release`), every thread gets the loop's priority back, the helper included:
    Fast DDS sends a reliable writer's repairs from that thread, and below the loop's
    priority they starved (a link-down test across hosts failed 3 of 3 with it at normal
    priority, 2 of 3 at SCHED_FIFO 1).

    Fast DDS's own threads (named ``dds.*``) get the priority under SCHED_RR, the others
    under the process's policy. The asynchronous writer also spun after start-up, at the
    loop's priority: it busy-waits for another thread of the process to finish removing a
    sample, and that thread, runnable at the same priority on the same CPU, never got the
    CPU under SCHED_FIFO, so the node stopped for good (the plant's main thread in a
    publish, its ``dds.asyn.0.0`` at 100 % CPU). Under SCHED_RR the spinner gives the CPU
    to equal-priority threads after its time slice (``sched_rr_timeslice_ms``, 100 ms by
    default), the waiting thread finishes and the spin ends. A thread that blocks each
    period never uses up a slice, so for a thread that is not spinning SCHED_RR and
    SCHED_FIFO schedule alike. Linux only; a process at normal priority is left as it is.
    """

    #: Prefix of the names Fast DDS gives its threads (``dds.asyn.0.0``, ``dds.shm.7011``).
    DDS_THREAD_PREFIX = 'dds.'

    def __init__(self) -> None:
        self.policy: int | None = None
        self.priority = 0

    def hold(self) -> bool:
        """Drop the calling thread to normal priority if it is realtime; True if it was."""
        import os

        if not hasattr(os, 'sched_getscheduler'):
            return False
        policy = os.sched_getscheduler(0)
        if policy not in (os.SCHED_FIFO, os.SCHED_RR):
            return False
        self.policy, self.priority = policy, os.sched_getparam(0).sched_priority
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        return True

    def release(self) -> list[int]:
        """Give the held priority back to every thread of the process; their ids.

        Threads named :attr:`DDS_THREAD_PREFIX` get it under SCHED_RR, the others under
        the held policy.
        """
        import os

        if self.policy is None:
            return []
        changed = []
        for tid, name in _thread_names().items():
            policy = os.SCHED_RR if name.startswith(self.DDS_THREAD_PREFIX) else self.policy
            try:
                os.sched_setscheduler(int(tid), policy, os.sched_param(self.priority))
                changed.append(int(tid))
            except OSError:  # the thread has ended
                continue
        self.policy = None
        return changed


def _thread_names() -> dict[str, str]:
    """``{thread id: name}`` of this process's threads (empty where /proc is missing)."""
    import os

    out = {}
    try:
        tids = os.listdir('/proc/self/task')
    except OSError:
        return {}
    for tid in tids:
        try:
            with open(f'/proc/self/task/{tid}/comm') as f:
                out[tid] = f.read().strip()
        except OSError:
            continue
    return out


class SpinGuard:
    """Keeps a spin loop from burning a CPU if the executor stops blocking.

    A ``spin_once`` that handles a callback takes tens of microseconds; one that returns in
    a few microseconds again and again did nothing and did not wait. Seen once here with the
    EventsExecutor: under SCHED_FIFO such a loop would starve every other task of its CPU.
    After 200 such returns in a row the loop sleeps 1 ms (counted in :attr:`stalls`).
    """

    def __init__(self, fast: float = 20e-6, run: int = 200) -> None:
        self.fast = fast
        self.run = run
        self._count = 0
        self.stalls = 0

    def after(self, elapsed: float) -> None:
        """Call after each ``spin_once`` with the time it took [s]."""
        if elapsed >= self.fast:
            self._count = 0
            return
        self._count += 1
        if self._count >= self.run:
            self._count = 0
            self.stalls += 1
            time.sleep(0.001)


#: Set by ``pneutdc-launch`` in the environment of the processes it starts: its pid.
LAUNCHER_PID_ENV = 'PNEUTDC_LAUNCHER_PID'


def die_with_launcher() -> None:
    """A node started by ``pneutdc-launch`` gets SIGTERM when the launcher is gone.

    ``prctl(PR_SET_PDEATHSIG, SIGTERM)`` (Linux), then a check that the parent is still the
    launcher (it may have died before the call): a killed launcher leaves no node behind,
    and each node closes as on Ctrl-C (the compensator's last command is the bias, the
    recorder closes its bag). A node started otherwise (``ros2 run``) is not affected.
    """
    import ctypes
    import signal

    launcher = os.environ.get(LAUNCHER_PID_ENV)
    if not launcher or not sys.platform.startswith('linux'):
        return
    libc = ctypes.CDLL(None, use_errno=True)
    pr_set_pdeathsig = 1
    libc.prctl(pr_set_pdeathsig, int(signal.SIGTERM), 0, 0, 0)
    if os.getppid() != int(launcher):
        raise SystemExit(f'error: pneutdc-launch (pid {launcher}) is gone: not starting')


#: Set by SIGINT, SIGTERM or SIGHUP: the spin loops end at their next turn.
_STOP: list[int] = []


def running() -> bool:
    """Whether the process should go on: rclpy is up and no stop signal came.

    The spin loops of this package and of the nodes that drive their executor (the plant's
    tick loop) test this at every turn: a signal ends the loop between two callbacks, never
    inside one.
    """
    return not _STOP and rclpy.ok()


def _interrupt(signum: int, frame: Any) -> None:
    _STOP.append(signum)


def run(
    factories: Sequence[Callable[[], RunnableNode]],
    args: Sequence[str] | None = None,
    executor: str | None = None,
) -> int:
    """Init rclpy, build the nodes, spin one executor, shut down cleanly; return exit code.

    A configuration error while building a node is printed as one line (no traceback) and
    gives exit code 2. Ctrl-C, SIGTERM and SIGHUP end the spin and return 0.

    The signals are handled here, not by rclpy (whose handler shuts the context down at
    once): every node's ``close`` runs with the context still up, so its last messages go
    out (the compensator's and the bridge's bias, the recorder's last samples).
    A process started by ``pneutdc-launch`` also gets SIGTERM when the launcher dies
    (``PR_SET_PDEATHSIG``, set by the launcher): nothing outlives it.
    """
    import signal

    from rclpy.signals import SignalHandlerOptions

    die_with_launcher()
    try:
        use_profile()  # before the DDS participant exists (finding F7)
    except PneutdcError as exc:
        print(f'error: {exc}', file=sys.stderr, flush=True)
        return 2
    argv = list(args) if args is not None else list(sys.argv)
    realtime = RealtimeHold()
    realtime.hold()  # no DDS thread starts at the loop's priority (finding F4)
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, _interrupt)
    command_line.extend(argv)
    nodes: list[RunnableNode] = []
    code = 0
    try:
        try:
            for factory in factories:
                nodes.append(factory())
        except KeyboardInterrupt:
            return 0
        except PneutdcError as exc:
            print(f'error: {exc}', file=sys.stderr, flush=True)
            return 2
        ex = make_executor(executor)
        for node in nodes:
            assert isinstance(node, Node), f'{node!r} is not an rclpy node'
            ex.add_node(node)
        realtime.release()  # the loop's priority back, to every thread (finding F4)
        # Everything built so far (the plant's ground record: ~10^6 Python floats in lists)
        # lives for the whole run; keep the cyclic garbage collector from scanning it: its
        # full passes otherwise stall a 1 kHz loop by ~50 ms.
        gc.collect()
        gc.freeze()
        drivers = [n for n in nodes if n.drives_executor]
        try:
            if drivers:
                drivers[0].spin_with(ex)  # a node with a clock of its own drives the executor
            spin(ex, nodes)  # (after a driver: only the drain of the other nodes)
            drain_after_signal(ex, nodes)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        except RuntimeError:  # rclpy's RCLError
            if rclpy.ok():
                raise
            # Ctrl-C/SIGTERM shut the context down between two calls of a timer or of the
            # realtime loop, so a publish found it invalid: that is the normal end.
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            signal.signal(sig, signal.SIG_IGN)  # closing: a second signal must not cut it
        bus = local.bus()
        if bus is not None and nodes and nodes[0].context.ok():
            bus.finish()  # what was published in-process reaches the recorder before it closes
        for node in nodes:
            try:
                node.close()
            except RuntimeError:  # rclpy's RCLError
                if node.context.ok():
                    raise
                # Ctrl-C/SIGTERM shut the context down while the node was closing
                # (e.g. waiting for acknowledgements): nothing is left to send.
            node.destroy_node()
        rclpy.try_shutdown()
    return code
