"""``pneutdc-launch``: start the whole node graph without ``ros2 launch``.

Each node runs as its own process (``python -m <module> --ros-args ...``) with one log file
per node, in an isolated DDS domain if asked; Ctrl-C (or the plant reaching its
``duration``) stops the nodes in order, the recorder last, so its bag is closed. With
``--single-process`` (or ``--compose all``) every node runs in this process on one executor;
with ``--compose per-mount`` the chain (estimator, TDC, compensator) runs in one process, its
messages in-process with ``--intra-process`` (the recommended realtime setting on one CPU,
``docs/design.md`` F12).

Examples::

    pneutdc-launch --mode active --duration 60 --record runs/active_bag
    pneutdc-launch --mode passive --clock realtime --duration 30 --domain-id auto
    pneutdc-launch --single-process --duration 10 --set tdc_controller.gain=30000
    pneutdc-launch --clock realtime --rt-priority 50 --cpus 1 --compose per-mount --intra-process
    pneutdc-launch --host-a NS_A --host-b NS_B --duration 10 --record runs/two_hosts

Exit status: 0 the run completed as asked; 1 a node failed; 2 bad input or a chain that
did not come up; 3 an active run tripped (each trip is printed); 130 Ctrl-C.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
import math
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time
from typing import Any

import yaml

from pneutdc_analysis.graphvalues import (
    NODE_PARAMETERS,
    default_config_path,
    graph_values,
    parse_set,
)
from pneutdc_bringup.chain import CHAIN, ChainManager, LifecycleError, RemoteChainManager
from pneutdc_common import topics
from pneutdc_common.cli import ArgumentParser, directory_argument, path_argument
from pneutdc_common.errors import ConfigurationError, PneutdcError
from pneutdc_common.ros.domain import resolve_domain_id
from pneutdc_common.ros.spin import LAUNCHER_PID_ENV

__all__ = [
    'NODES',
    'NODE_ENVIRONMENT',
    'write_overrides',
    'GraphProcess',
    'LaunchSpec',
    'launch',
    'main',
    'node_command',
    'node_environment',
    'experiment_overrides',
]

#: Node name -> Python module of its console script (in package order).
NODES: dict[str, str] = {
    'plant_sim': 'pneutdc_plant.plant_sim_node',
    'sensor_bridge': 'pneutdc_plant.sensor_bridge_node',
    'state_estimator': 'pneutdc_controller.state_estimator_node',
    'tdc_controller': 'pneutdc_controller.tdc_controller_node',
    'actuator_compensator': 'pneutdc_actuator.compensator_node',
    'valve_excitation': 'pneutdc_actuator.excitation_node',
    'recorder': 'pneutdc_analysis.recorder_node',
    'fake_daq': 'pneutdc_plant.fake_daq',
}
#: The managed (lifecycle) nodes of the control chain.
#: The sample sources pneutdc-launch can start (started once the chain is configured).
SOURCES = ('plant_sim', 'sensor_bridge')
#: The rig side: the sample sources and the simulated DAQ behind the bridge (realtime
#: priority of the plant, not of the chain).
RIG_SIDE = (*SOURCES, 'fake_daq')
#: Start order (the recorder first so it sees the first sample; the plant last).
START_ORDER = (
    'recorder',
    'state_estimator',
    'tdc_controller',
    'actuator_compensator',
    'valve_excitation',
    'sensor_bridge',
    'fake_daq',
    'plant_sim',
)
#: Niceness of the recorder: it uses the CPU the control loop leaves idle and catches up
#: from its queue (reliable QoS; the loop publishers keep the last 5000 samples,
#: :data:`~pneutdc_common.ros.qos.CONTROL_QOS`).
RECORDER_NICE = 10
#: Stop order after the plant is done (the recorder last so it writes everything).
STOP_ORDER = (
    'fake_daq',
    'plant_sim',
    'sensor_bridge',
    'valve_excitation',
    'actuator_compensator',
    'tdc_controller',
    'state_estimator',
    'recorder',
)


#: Seconds the loop nodes have to become active when the launcher drives their lifecycle.
LIFECYCLE_TIMEOUT = 30.0


@dataclass
class LaunchSpec:
    """What to start.

    Parameters
    ----------
    nodes : sequence of str
        Node names (keys of :data:`NODES`).
    params_file : Path
        ROS 2 parameter YAML for every node (the shipped ``config/pneutdc.yaml``).
    extra_params : sequence of Path
        A lab's own parameter files, given after ``params_file`` (they win over it).
    overrides : mapping
        ``{node: {param: value}}`` passed as ``-p node:param:=value``.
    domain_id : int, optional
        ROS_DOMAIN_ID of every process (None: inherit).
    namespace : str
        Namespace of every node ('' for none).
    log_dir : Path, optional
        One ``<node>.log`` per node; None sends the output to this terminal.
    rt_priority : int
        SCHED_FIFO priority of the plant (or sensor bridge); the estimator, TDC and
        compensator run one level above it, so each sample passes through the whole chain
        before the plant takes the next one (0: normal scheduling). The recorder always
        runs at normal priority (nice 10) so logging never delays the loop.
    executor : str
        'events' or 'single'.
    manage_lifecycle : bool
        Start the loop nodes with ``autostart: false`` and drive their lifecycle from the
        launcher (:class:`~pneutdc_bringup.chain.ChainManager`); False: they autostart.
    lifecycle_timeout : float
        Seconds the chain has to come up before the launch fails with the reason.
    cpus : str, optional
        CPU list (``taskset -c``) for the control-loop processes, e.g. ``'1'``: on a virtual
        machine whose vCPUs the host pauses one at a time, a loop kept on one vCPU pauses as
        a whole instead of seeing one node stall while the others run on.
    hosts : mapping
        ``{node: network namespace}``: the node runs on that "host" (``ip netns exec NS``,
        :mod:`pneutdc_bringup.hosts`), with ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``. Empty:
        every node on this machine's own network. When set, every node must have one, and
        the launcher's lifecycle manager joins the namespace of the chain.
    transport : str, optional
        Fast DDS builtin transports of every node (``FASTDDS_BUILTIN_TRANSPORTS``:
        ``'UDPv4'``, ``'SHM'``, ``'DEFAULT'``). None: Fast DDS's default (shared memory and
        UDPv4) on one host; ``'UDPv4'`` across hosts, because namespaces of one machine
        share ``/dev/shm``, and with shared memory a "pulled cable" would not cut the data.
    compose : {'none', 'per-mount'}
        How the nodes are grouped into processes: one per node (``'none'``), or the chain
        (estimator, TDC, compensator) in one process on one executor (``'per-mount'``, as
        the table's ``--compose per-mount`` groups each mount's chain), the rest one each.
    intra_process : bool
        With ``compose='per-mount'``: the chain's nodes exchange their messages in-process,
        not through DDS (:mod:`pneutdc_common.ros.local`, design.md F9).
    """

    nodes: Sequence[str]
    params_file: Path
    extra_params: Sequence[Path] = ()
    overrides: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    domain_id: int | None = None
    namespace: str = ''
    log_dir: Path | None = None
    rt_priority: int = 0
    executor: str = 'events'
    cpus: str | None = None
    manage_lifecycle: bool = True
    lifecycle_timeout: float = LIFECYCLE_TIMEOUT
    hosts: Mapping[str, str] = field(default_factory=dict)
    transport: str | None = None
    compose: str = 'none'
    intra_process: bool = False

    def __post_init__(self) -> None:
        if self.compose not in SINGLE_COMPOSE:
            raise ConfigurationError(
                f'compose {self.compose!r}: must be one of {", ".join(SINGLE_COMPOSE)} '
                '(the single mount in one process: --single-process)'
            )
        if self.intra_process and self.compose == 'none':
            raise ConfigurationError(
                'intra_process with compose none: only nodes sharing a process can exchange '
                'their messages in-process (--compose per-mount)'
            )
        if self.transport is not None and self.transport not in TRANSPORTS:
            raise ConfigurationError(
                f'transport {self.transport!r}: must be one of {", ".join(TRANSPORTS)}'
            )
        if self.hosts:
            missing = [n for n in self.nodes if n not in self.hosts]
            if missing:
                raise ConfigurationError(
                    f'hosts: no network namespace for {", ".join(missing)} (across hosts, '
                    'every node needs one)'
                )

    def manager_netns(self) -> str | None:
        """The namespace the lifecycle manager joins: the chain's (None: this machine's)."""
        if not self.hosts:
            return None
        where = {self.hosts[n] for n in CHAIN if n in self.nodes}
        if len(where) > 1:
            raise ConfigurationError(
                'hosts: the chain nodes (state_estimator, tdc_controller, '
                'actuator_compensator) must run on one host'
            )
        return next(iter(where), None)

    def processes(self) -> list[tuple[str, list[str]]]:
        """(process name, its nodes) in :data:`START_ORDER`: one per node, or the chain as one.

        Examples
        --------
        >>> nodes = ['plant_sim', *CHAIN, 'recorder']
        >>> spec = LaunchSpec(nodes, Path('p.yaml'), compose='per-mount')
        >>> spec.processes()
        [('recorder', ['recorder']), ('chain', ['state_estimator', 'tdc_controller', \
'actuator_compensator']), ('plant_sim', ['plant_sim'])]
        """
        out: list[tuple[str, list[str]]] = []
        chain = [n for n in CHAIN if n in self.nodes]
        for node in START_ORDER:
            if node not in self.nodes:
                continue
            if self.compose == 'per-mount' and node in chain:
                if node == chain[0]:
                    out.append((CHAIN_PROCESS, chain))
                continue
            out.append((node, [node]))
        return out


#: ``--compose`` of the single mount (``'all'`` is ``--single-process``).
SINGLE_COMPOSE = ('none', 'per-mount')
#: Name of the process holding the chain with ``--compose per-mount`` (single mount).
CHAIN_PROCESS = 'chain'

#: Values of ``FASTDDS_BUILTIN_TRANSPORTS`` a launch accepts.
TRANSPORTS = ('DEFAULT', 'UDPv4', 'SHM', 'LARGE_DATA')
#: The transport across hosts when none is given (see :class:`LaunchSpec`).
ACROSS_HOSTS_TRANSPORT = 'UDPv4'


def _ros_value(value: Any) -> str:
    text = yaml.safe_dump(value, default_flow_style=True).strip()
    return text.removesuffix('...').strip()


#: The sensor inputs of the chain nodes: best effort by default (a lab's own driver), made
#: reliable where pneutdc-launch starts the sample source itself (plant_sim, sensor_bridge:
#: reliable publishers), so that no sample is dropped when a node falls behind.
RELIABLE_INPUTS: dict[str, tuple[str, ...]] = {
    'state_estimator': (topics.PAYLOAD_ACCEL, topics.CHAMBER_PRESSURE),
    'actuator_compensator': (topics.CHAMBER_PRESSURE,),
    'valve_excitation': (topics.CHAMBER_PRESSURE,),
}


def reliable_inputs(namespace: str = '') -> dict[str, dict[str, str]]:
    """``qos_overrides`` parameters that make the chain's sensor inputs reliable.

    Examples
    --------
    >>> reliable_inputs('lab1')['actuator_compensator']
    {'qos_overrides./lab1/chamber/pressure.subscription.reliability': 'reliable'}
    """
    ns = '/' + namespace.strip('/') if namespace.strip('/') else ''
    return {
        node: {
            f'qos_overrides.{ns}/{topic}.subscription.reliability': 'reliable' for topic in names
        }
        for node, names in RELIABLE_INPUTS.items()
    }


def write_overrides(spec: LaunchSpec, directory: Path) -> Path:
    """Write ``spec.overrides`` as a parameter file with ``/**/<node>`` keys.

    ``/**/<node>`` matches the node in any namespace, where ``-p node:param:=value`` and a
    plain ``node:`` section do not.
    """
    data: dict[str, Any] = {}
    overrides = {node: dict(values) for node, values in spec.overrides.items()}
    for node, values in reliable_inputs(spec.namespace).items():
        overrides[node] = {**values, **overrides.get(node, {})}
    if spec.manage_lifecycle:  # the launcher drives the transitions (an explicit --set wins)
        for node in CHAIN:
            if node in spec.nodes:
                overrides[node] = {'autostart': False, **overrides.get(node, {})}
    for node, values in overrides.items():
        key = '/**' if node == '**' else f'/**/{node}'
        data[key] = {'ros__parameters': dict(values)}
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / 'overrides.yaml'
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def ros_args(spec: LaunchSpec, overrides_file: Path | None = None) -> list[str]:
    """``--ros-args``: the parameter file, the overrides file, the namespace."""
    args = ['--ros-args', '--params-file', str(spec.params_file)]
    for extra in spec.extra_params:
        args += ['--params-file', str(extra)]
    if overrides_file is not None:
        args += ['--params-file', str(overrides_file)]
    if spec.namespace:
        args += ['-r', f'__ns:=/{spec.namespace.strip("/")}']
    return args


def node_command(spec: LaunchSpec, node: str, overrides_file: Path | None = None) -> list[str]:
    """Command line that starts ``node`` as its own process (or :data:`CHAIN_PROCESS`)."""
    if node == CHAIN_PROCESS:
        return process_command(spec, node, dict(spec.processes())[node], overrides_file)
    cmd = [sys.executable, '-m', NODES[node], *ros_args(spec, overrides_file)]
    return _scheduled(spec, node, cmd)


def process_command(
    spec: LaunchSpec, name: str, members: Sequence[str], overrides_file: Path | None = None
) -> list[str]:
    """Command line of a process holding ``members`` (:mod:`pneutdc_bringup.compose`)."""
    if len(members) == 1 and name == members[0]:
        return node_command(spec, name, overrides_file)
    cmd = [sys.executable, '-m', 'pneutdc_bringup.compose']
    if spec.intra_process:
        cmd.append('--intra-process')
    cmd += [*members, *ros_args(spec, overrides_file)]
    return _scheduled(spec, members[0], cmd)


def _scheduled(spec: LaunchSpec, node: str, cmd: list[str]) -> list[str]:
    """``cmd`` with the priority, CPUs and host of ``node`` (the first of its process)."""
    if node == 'recorder':
        # logging must not delay the loop; the recorder is left free to run on any CPU
        # (pinned to the other CPU, it held up the loop's DDS traffic: the plant then received
        # 3 % of its commands, measured here)
        return _on_host(spec, node, ['nice', '-n', str(RECORDER_NICE), *cmd])
    if spec.rt_priority:
        chain = node not in RIG_SIDE
        cmd = ['chrt', '-f', str(spec.rt_priority + (1 if chain else 0)), *cmd]
    if spec.cpus:
        cmd = ['taskset', '-c', spec.cpus, *cmd]
    return _on_host(spec, node, cmd)


def _on_host(spec: LaunchSpec, node: str, cmd: list[str]) -> list[str]:
    ns = spec.hosts.get(node)
    return ['ip', 'netns', 'exec', ns, *cmd] if ns else cmd


#: Environment every node process gets: numpy/scipy's BLAS on one thread. A 1 kHz node does
#: only tiny matrix work, and a BLAS worker pool under SCHED_FIFO livelocks: the main thread
#: spin-waits for workers of the same priority that can never run (two realtime plants on two
#: CPUs then hang at 100 % CPU). Values already set in the environment are kept.
NODE_ENVIRONMENT: dict[str, str] = {
    'OPENBLAS_NUM_THREADS': '1',
    'OMP_NUM_THREADS': '1',
    'MKL_NUM_THREADS': '1',
}


def graph_environment(domain_id: int | None, executor: str = 'events') -> dict[str, str]:
    """Environment of the node processes: localhost discovery, the domain, one BLAS thread.

    :data:`NODE_ENVIRONMENT` fills in what the caller's environment does not set.
    """
    env = {**NODE_ENVIRONMENT, **os.environ}
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = env.get('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env['PNEUTDC_EXECUTOR'] = executor
    env['PYTHONUNBUFFERED'] = '1'
    env[LAUNCHER_PID_ENV] = str(os.getpid())  # the nodes end when the launcher is gone
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    return env


def node_environment(spec: LaunchSpec, node: str, env: Mapping[str, str]) -> dict[str, str]:
    """``env`` with what ``node`` needs on its host: discovery range and transport.

    On a host of its own a node discovers the others on the link (``SUBNET``) over UDPv4
    unless ``spec.transport`` says otherwise; on this machine ``spec.transport`` (if any).

    Raises
    ------
    ConfigurationError
        ``spec.transport`` for a node on this machine whose discovery range is
        ``LOCALHOST`` (the default): rmw_fastrtps then chooses the transports itself
        (shared memory and UDPv4 on 127.0.0.1) and ``FASTDDS_BUILTIN_TRANSPORTS`` would be
        ignored silently (measured: the node still maps its shared-memory ports).
    """
    out = dict(env)
    transport = spec.transport
    if node in spec.hosts:
        out['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SUBNET'
        out.pop('ROS_LOCALHOST_ONLY', None)
        transport = transport or ACROSS_HOSTS_TRANSPORT
    if transport is not None:
        if out.get('ROS_AUTOMATIC_DISCOVERY_RANGE') == 'LOCALHOST':
            raise ConfigurationError(
                f'transport {transport}: no effect with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST '
                '(rmw_fastrtps then sets its own: shared memory and UDPv4 on 127.0.0.1); set '
                'ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET to choose the transport on one host'
            )
        out['FASTDDS_BUILTIN_TRANSPORTS'] = transport
    return out


class GraphProcess:
    """The running node processes of one launch."""

    def __init__(self, spec: LaunchSpec) -> None:
        self.spec = spec
        self.procs: dict[str, subprocess.Popen] = {}
        self._logs: list[Any] = []
        self.started_at = time.monotonic()
        #: (s after the start, node, fault) of each trip of the managed chain during the run
        #: (set by :func:`launch` when the run ends; None when unknown)
        self.trips: list[tuple[float, str, str]] | None = None
        self.manager: ChainManager | RemoteChainManager | None = None

    def start(self) -> None:
        """Start every node in :data:`START_ORDER`."""
        self.started_at = time.monotonic()
        env = graph_environment(self.spec.domain_id, self.spec.executor)
        for node in self.spec.nodes:  # refuse a setting that would have no effect, up front
            node_environment(self.spec, node, env)
        if self.spec.log_dir is not None:
            self.spec.log_dir.mkdir(parents=True, exist_ok=True)
            where = self.spec.log_dir
        else:
            import tempfile

            self._tmp = tempfile.TemporaryDirectory(prefix='pneutdc-launch-')
            where = Path(self._tmp.name)
        overrides = write_overrides(self.spec, where)
        managed = [n for n in CHAIN if n in self.spec.nodes]
        manage = self.spec.manage_lifecycle and bool(managed)
        for name, members in self.spec.processes():
            if manage and members[0] in RIG_SIDE and self.manager is None:
                # the chain is configured first, so the compensator answers the first
                # sample (with the bias, until it is active)
                self._start_manager(managed, env)
            self._spawn(name, members, overrides, env)
        if manage and self.manager is None:  # no sample source of ours (a lab's driver)
            self._start_manager(managed, env)
        if self.manager is not None:
            self.manager.activate(
                self.spec.lifecycle_timeout, alive=self.first_failed, on_wait=self.say_waiting
            )

    def _start_manager(self, managed: Sequence[str], env: Mapping[str, str]) -> None:
        ns = self.spec.manager_netns()
        if ns is None:
            os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = env['ROS_AUTOMATIC_DISCOVERY_RANGE']
            self.manager = ChainManager(self.spec.domain_id, self.spec.namespace, managed)
        else:  # on the chain's host: a process of its own (DDS keeps to its first network)
            self.manager = RemoteChainManager(
                self.spec.domain_id,
                self.spec.namespace,
                managed,
                ['ip', 'netns', 'exec', ns],
                node_environment(self.spec, managed[0], env),
            )
        self.manager.configure(alive=self.first_failed)

    def enable(self, on: bool) -> tuple[bool, str]:
        """The operator's explicit TDC on/off (``tdc_controller/enable``): (success, message).

        Sent from the chain's host (across hosts, by the manager there).
        """
        if self.manager is None:
            raise LifecycleError('enable: the launcher does not manage the chain')
        return self.manager.enable(on)

    def _spawn(
        self, name: str, members: Sequence[str], overrides: Path, env: dict[str, str]
    ) -> None:
        out = self.open_log(name)
        self.procs[name] = subprocess.Popen(
            process_command(self.spec, name, members, overrides),
            env=node_environment(self.spec, members[0], env),
            stdout=out,
            stderr=subprocess.STDOUT if out is not None else None,
            start_new_session=True,  # Ctrl-C reaches the launcher only; it stops the nodes
        )

    def say_waiting(self, node: str, reason: str) -> None:
        """Tell the user what a node waits for before it activates (one line)."""
        print(
            f'pneutdc-launch: waiting up to {self.spec.lifecycle_timeout:g} s for {node} to '
            f'become active: {reason}',
            file=sys.stderr,
            flush=True,
        )

    def first_failed(self) -> str | None:
        """The first process that has exited with a non-zero status (None: none)."""
        failed = self.failed()
        return next(iter(failed), None)

    def failed(self) -> dict[str, int]:
        """Nodes that have exited with a non-zero status."""
        return {n: p.returncode for n, p in self.procs.items() if p.poll() not in (None, 0)}

    def wait_for(self, node: str, timeout: float | None = None, poll: float = 0.1) -> int | None:
        """Wait for ``node`` to exit (None on timeout); stop early if another node fails."""
        t_end = None if timeout is None else time.monotonic() + timeout
        proc = self.procs[node]
        while proc.poll() is None:
            if self.failed():
                return None
            if t_end is not None and time.monotonic() > t_end:
                return None
            if self.manager is not None:
                self.manager.spin(poll)  # the chain's /diagnostics: its trips
            else:
                time.sleep(poll)
        return proc.returncode

    def stop_order(self) -> list[str]:
        """The order in which the processes get SIGINT: :data:`STOP_ORDER`.

        A process holding several nodes stops at the place of the first of them there.
        """
        names = {m: name for name, members in self.spec.processes() for m in members}
        order: list[str] = []
        for node in STOP_ORDER:
            name = names.get(node)
            if name is not None and name not in order:
                order.append(name)
        return order

    def stop(self, grace: float = 10.0) -> dict[str, int | None]:
        """Deactivate the chain (compensator first); SIGINT the nodes; SIGKILL the rest.

        The nodes get SIGINT in :meth:`stop_order`, each ``grace`` seconds to end.
        """
        if self.manager is not None:
            try:
                self.manager.bring_down()
            finally:
                self.manager.close()
                self.manager = None
        for node in self.stop_order():
            proc = self.procs.get(node)
            if proc is None or proc.poll() is not None:
                continue
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=grace)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        self.close_logs()
        return {n: p.returncode for n, p in self.procs.items()}

    def open_log(self, name: str) -> Any:
        """The log file of process ``name`` opened for writing (None without a log directory)."""
        if self.spec.log_dir is None:
            return None
        out = open(self.spec.log_dir / f'{name}.log', 'w')
        self._logs.append(out)
        return out

    def close_logs(self) -> None:
        """Close every log file opened by :meth:`open_log`."""
        for f in self._logs:
            f.close()
        self._logs.clear()

    def log(self, node: str) -> str:
        """Text of a node's log (empty without a log directory)."""
        if self.spec.log_dir is None:
            return ''
        path = self.spec.log_dir / f'{node}.log'
        return path.read_text() if path.exists() else ''


def launch(
    spec: LaunchSpec,
    timeout: float | None = None,
    until: str = 'plant_sim',
    drain: float = 1.5,
) -> tuple[int, GraphProcess]:
    """Start the graph, wait for ``until`` to finish (or Ctrl-C / timeout), stop it.

    ``drain`` seconds pass between ``until`` finishing and the other nodes being stopped, so
    the recorder receives what is still in flight (reliable QoS retransmits only while the
    publisher lives). Returns the exit status (0 when ``until`` finished and every node
    stopped cleanly) and the finished :class:`GraphProcess`.
    """
    graph = GraphProcess(spec)
    status = 0
    try:
        try:
            graph.start()
        except LifecycleError:
            graph.stop()
            raise
        code = graph.wait_for(until, timeout)
        if graph.manager is not None:  # the run is over: stop driving before the drain, so
            ended = time.monotonic()  # the end of the samples is not a silence fault
            seen = graph.manager.trips
            graph.trips = (
                None
                if seen is None
                else [(t - graph.started_at, node, fault) for t, node, fault in seen if t <= ended]
            )
            graph.manager.bring_down()
        if code != 0:
            status = 1
        elif 'recorder' in spec.nodes:
            time.sleep(drain)
    except KeyboardInterrupt:
        status = 130
    finally:
        codes = graph.stop()
    bad = {n: c for n, c in codes.items() if c not in (0, None, -signal.SIGINT)}
    if bad and status == 0:
        status = 1
    return status, graph


def run_single_process(spec: LaunchSpec, intra_process: bool = False) -> int:
    """Every node in this process, on one executor (``--single-process``).

    ``intra_process``: their messages in-process, not through DDS (``--intra-process``).
    ``spec.rt_priority`` and ``spec.cpus`` apply to this process (:func:`own_scheduling`).
    """
    from dataclasses import replace
    import tempfile

    from pneutdc_common.ros.spin import run

    factories = [_factory(node) for node in START_ORDER if node in spec.nodes]
    # one executor: the loop nodes activate themselves (autostart), in data-flow order
    spec = replace(spec, manage_lifecycle=False)
    env = graph_environment(spec.domain_id, spec.executor)
    os.environ.update(node_environment(spec, spec.nodes[0], env) if spec.nodes else env)
    os.environ.pop(LAUNCHER_PID_ENV)  # the nodes run in this process: nothing to outlive
    own_scheduling(spec.rt_priority, spec.cpus)  # as chrt/taskset would for a node process
    if intra_process:
        from pneutdc_common.ros import local

        local.enable()
    with tempfile.TemporaryDirectory(prefix='pneutdc-launch-') as tmp:
        overrides = write_overrides(spec, spec.log_dir or Path(tmp))
        return run(factories, ['pneutdc-launch', *ros_args(spec, overrides)], spec.executor)


def _factory(node: str) -> Any:
    import importlib

    module = importlib.import_module(NODES[node])
    classes = [
        getattr(module, name)
        for name in getattr(module, '__all__', [])
        if name.endswith('Node') and isinstance(getattr(module, name), type)
    ]
    if len(classes) != 1:
        raise ConfigurationError(f'{NODES[node]} must export exactly one *Node class')
    return classes[0]


#: The order in which the plant deactivates the chain after its last sample: the TDC first
#: (it stops demanding), then the compensator (the valve to bias), then the estimator.
END_ORDER = ('tdc_controller', 'actuator_compensator', 'state_estimator')


def experiment_overrides(
    clock_mode: str,
    duration: float | None,
    *,
    tdc_enabled: bool = True,
    bag: Path | str | None = None,
    storage: str | None = None,
    stats_file: Path | str | None = None,
    extra: Mapping[str, Mapping[str, Any]] | None = None,
) -> dict[str, dict[str, Any]]:
    """Parameter overrides of one experiment on the simulated graph.

    The plant's clock mode and duration [s] (None: the YAML's), the TDC on or off, and, with
    ``bag``, the recorder's path (and ``storage``) with the plant waiting for it to be ready.
    ``stats_file`` is where the plant writes its run statistics. ``extra``
    (``{node: {param: value}}``) is applied last and wins.

    In lockstep the plant starts only once the managed chain is active (``wait_for_active``),
    and the chain activates without waiting for input (nothing flows before the plant
    starts): every node handles the first sample, as in the offline simulator.

    Examples
    --------
    >>> plant = experiment_overrides('realtime', 5.0, bag='runs/b')['plant_sim']
    >>> plant['clock_mode'], plant['wait_for_recorder'], plant['duration']
    ('realtime', True, 5.0)
    >>> plant['deactivate_at_end']  # the plant ends the chain's run after its last sample
    'tdc_controller,actuator_compensator,state_estimator'
    """
    plant: dict[str, Any] = {'clock_mode': clock_mode, 'wait_for_recorder': bag is not None}
    if duration is not None:
        plant['duration'] = duration
    if stats_file is not None:
        plant['stats_file'] = str(stats_file)
    out: dict[str, dict[str, Any]] = {
        'plant_sim': plant,
        'tdc_controller': {'enabled': tdc_enabled},
    }
    if duration:
        plant['deactivate_at_end'] = ','.join(END_ORDER)
    if clock_mode == 'lockstep':
        plant['wait_for_active'] = ','.join(CHAIN)
        for node in CHAIN:
            out.setdefault(node, {})['activation_requires_input'] = False
    if bag is not None:
        out['recorder'] = {'path': str(bag)}
        if storage is not None:
            out['recorder']['storage'] = storage
    for node, values in (extra or {}).items():
        out.setdefault(node, {}).update(values)
    return out


def check_paths(args: argparse.Namespace) -> None:
    """What can be checked before any node starts: the files, the bag, the namespace.

    Raises
    ------
    ConfigurationError
        One line naming the option and the value.
    """
    if args.params is not None and not Path(args.params).is_file():
        what = 'a directory, not a file' if Path(args.params).is_dir() else 'no such file'
        raise ConfigurationError(f'--params {args.params}: {what}')
    if args.duration is not None:
        d = args.duration
        if not (math.isfinite(d) and 0.0 <= d <= MAX_DURATION):
            raise ConfigurationError(
                f'--duration {d:g}: must be a finite number of seconds in 0 .. {MAX_DURATION:g} '
                '(0: until stopped)'
            )
        if 0.0 < d < 1e-3:
            raise ConfigurationError(f'--duration {d:g}: shorter than one sample (1 ms)')
    if not 0 <= args.rt_priority <= MAX_RT_PRIORITY:
        raise ConfigurationError(
            f'--rt-priority {args.rt_priority}: must be 1 .. {MAX_RT_PRIORITY} (the chain runs '
            'one level above it; SCHED_FIFO ends at 99), or 0 for normal scheduling'
        )
    if args.cpus is not None and not args.cpus.strip():
        raise ConfigurationError(f'--cpus {args.cpus!r}: empty')
    if args.log_dir is not None and Path(args.log_dir).exists() and not args.log_dir.is_dir():
        raise ConfigurationError(f'--log-dir {args.log_dir}: exists and is not a directory')
    if args.storage is not None and args.record is None:
        raise ConfigurationError(
            f'--storage {args.storage}: only with --record (the bag it would be the format of)'
        )
    if args.record is not None and Path(args.record).exists():
        raise ConfigurationError(
            f'--record {args.record}: already exists; a bag is never overwritten, choose a new '
            'path'
        )
    if args.record is not None:
        creatable_parent(Path(args.record), '--record')
    ns = args.namespace or ''
    if ns and not re.fullmatch(r'/?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*/?', ns):
        raise ConfigurationError(
            f'--namespace {ns!r}: a ROS namespace is names of letters, digits and _ (not '
            'starting with a digit) separated by /'
        )
    if len(ns.strip('/')) > MAX_NAMESPACE:
        raise ConfigurationError(
            f'--namespace {ns[:20]}... ({len(ns.strip("/"))} characters): at most '
            f'{MAX_NAMESPACE}, so that every topic and service name of the nodes stays within '
            "ROS's 247"
        )


def creatable_parent(path: Path, option: str) -> None:
    """Refuse ``path`` (one line) if its missing parent directories could not be made.

    The parents are made by :func:`make_parent` when the run starts (``--record runs/a`` in a
    fresh clone); what would fail then (an ancestor that is a file, or not writable) is
    refused now, before any node starts.
    """
    ancestor = path.absolute().parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise ConfigurationError(f'{option} {path}: {ancestor} is not a directory')
    if ancestor != path.absolute().parent and not os.access(ancestor, os.W_OK | os.X_OK):
        raise ConfigurationError(
            f'{option} {path}: cannot make its directory: {ancestor} is not writable'
        )


def make_parent(path: Path | None) -> None:
    """Make the missing parent directories of ``path`` (a bag about to be recorded)."""
    if path is not None:
        try:
            Path(path).absolute().parent.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise ConfigurationError(
                f'--record {path}: cannot make its directory: {err.strerror or err}'
            ) from None


#: The plant's ``duration`` range [s]: its declaration's.
MAX_DURATION = float(
    next(spec.high or 0.0 for spec in NODE_PARAMETERS['plant_sim'] if spec.name == 'duration')
)
#: The plant's SCHED_FIFO priority at most: the chain runs one level above (99 at most).
MAX_RT_PRIORITY = 98
#: Characters of ``--namespace`` at most: ROS names end at 247 characters, and the longest
#: name below a node (``/<node>/get_available_transitions`` and the like) needs about 60.
MAX_NAMESPACE = 150

#: Parameters rclpy declares on every node (not pneutdc's to check in a lab's file).
ROS_OWN_PARAMETERS = ('qos_overrides', 'use_sim_time', 'start_type_description_service')

#: A ``--set`` of these parameters contradicts the option that sets them.
SET_BY_OPTION = {
    ('plant_sim', 'duration'): '--duration',
    ('sensor_bridge', 'duration'): '--duration',
    ('plant_sim', 'clock_mode'): '--clock',
    ('tdc_controller', 'enabled'): '--mode',
    ('table_controller', 'enabled'): '--mode',
    ('recorder', 'path'): '--record',
    ('recorder', 'storage'): '--storage',
}


def check_set_against_options(
    args: argparse.Namespace, given: Mapping[str, Mapping[str, Any]]
) -> None:
    """Refuse a ``--set`` of a parameter that an option given as well sets (one must lose).

    Examples
    --------
    >>> args = argparse.Namespace(duration=1.0, clock=None, mode=None, record=None, storage=None)
    >>> check_set_against_options(args, {'plant_sim': {'duration': 3.0}})
    Traceback (most recent call last):
    ...
    pneutdc_common.errors.ConfigurationError: --set plant_sim.duration=3.0 and --duration 1.0: \
both set the plant's duration; give one of them
    >>> check_set_against_options(args, {'plant_sim': {'seed': 3}})  # nothing to contradict
    """
    for node, values in given.items():
        for name, value in values.items():
            option = SET_BY_OPTION.get((node, name))
            if option is None:
                continue
            attr = option.lstrip('-').replace('-', '_')
            if getattr(args, attr, None) is None:
                continue  # the option not given: the --set is the only word on it
            raise ConfigurationError(
                f'--set {node}.{name}={value} and {option} {getattr(args, attr)}: both set the '
                f"{'plant' if node == 'plant_sim' else node}'s {name}; give one of them"
            )


def _section_pattern(key: str) -> re.Pattern[str]:
    """The node names a section of a parameter file reaches (rcl's rules: ``/**``, ``*``)."""
    key = key if key.startswith('/') else '/' + key
    out = ''
    for token in key.strip('/').split('/'):
        if token == '**':
            out += '(/[^/]+)*'
        else:
            out += '/' + re.escape(token).replace(r'\*', '[^/]*')
    return re.compile(out or '/')


def check_params_file(path: Path, nodes: Sequence[str], namespace: str = '') -> None:
    """A lab's ``--params`` file, before any node starts: readable, laid out, and used.

    Every section must reach a node of this run (``nodes`` fully qualified, e.g.
    ``/lab1/tdc_controller``): a section that reaches none would be ignored by ROS without a
    word (a ``tdc_controller:`` section under ``--namespace lab1``, a misspelt name). A
    section for a pneutdc node this run does not start (the commissioning overlay's
    ``plant_sim`` on a rig) is said in a note on stderr and left out. The values are then
    checked as the nodes would check them (unknown parameters, ranges, types),
    ``qos_overrides`` left to the nodes.

    Raises
    ------
    ConfigurationError
        One line naming the file, the section and what to do.
    ParameterError
        A value the node would refuse.
    """
    from pneutdc_common.paramspec import load_parameter_file

    load_parameter_file(path)  # text, YAML, the <node>: {ros__parameters: ...} layout
    sections = yaml.safe_load(Path(path).read_text()) or {}
    by_node: dict[str, dict[str, Any]] = {}
    ns = '/' + namespace.strip('/') if namespace.strip('/') else ''
    for key, body in sections.items():
        key = str(key)
        base = key.rsplit('/', 1)[-1]
        if not any(_section_pattern(key).fullmatch(n) for n in nodes):
            if base not in NODE_PARAMETERS and base != '**':
                why = f'no node is named {base!r} (nodes: {", ".join(NODE_PARAMETERS)})'
            elif any(n.rsplit('/', 1)[-1] == base for n in nodes):
                target = next(n for n in nodes if n.rsplit('/', 1)[-1] == base)
                under = f' (--namespace {ns.lstrip("/")})' if ns else ''
                why = f"it does not reach {target}{under}: name it '/**/{base}' or '{target}'"
            else:  # a lab-wide overlay (the commissioning's has plant_sim for the rig too)
                print(
                    f'pneutdc-launch: note: --params {path}: section {key!r} is for {base}, '
                    'which this run does not start',
                    file=sys.stderr,
                )
                continue
            raise ConfigurationError(f'--params {path}: section {key!r}: {why}')
        params = dict((body or {}).get('ros__parameters') or {})
        for name in ROS_OWN_PARAMETERS:  # rclpy's own; the nodes check QoS on their topics
            params.pop(name, None)
        by_node.setdefault('**' if base == '**' else base, {}).update(params)
    try:
        graph_values(overrides=by_node)
    except PneutdcError as exc:  # an unknown parameter, a value out of range
        raise ConfigurationError(f'--params {path}: {exc}') from None


def cpu_list(text: str) -> set[int]:
    """The CPUs of a ``--cpus`` list as ``taskset -c`` reads it (``1``, ``0-1``, ``0,2-3``).

    Raises
    ------
    ConfigurationError
        For a list that is not one, or that names a CPU this process may not run on.

    Examples
    --------
    >>> sorted(cpu_list('0')), sorted(cpu_list('0-0,0'))
    ([0], [0])
    >>> cpu_list('one')
    Traceback (most recent call last):
    ...
    pneutdc_common.errors.ConfigurationError: --cpus 'one': a CPU list as taskset -c takes \
it (e.g. 1, 0-1, 0,2-3)
    """
    import re

    out: set[int] = set()
    if not re.fullmatch(r'\d+(-\d+)?(,\d+(-\d+)?)*', text.strip()):
        raise ConfigurationError(
            f'--cpus {text!r}: a CPU list as taskset -c takes it (e.g. 1, 0-1, 0,2-3)'
        )
    for part in text.strip().split(','):
        first, _, last = part.partition('-')
        out.update(range(int(first), int(last or first) + 1))
    allowed = os.sched_getaffinity(0)
    if not out or not out <= allowed:
        raise ConfigurationError(
            f'--cpus {text!r}: CPU {min(out - allowed)} is not one this machine lets us use '
            f'(CPUs {",".join(map(str, sorted(allowed)))})'
        )
    return out


def own_scheduling(rt_priority: int, cpus: str | None) -> None:
    """``--rt-priority`` and ``--cpus`` for this process (``--single-process``).

    What ``chrt -f`` and ``taskset -c`` do for a node process, done to the launcher's own
    before the nodes exist: the CPUs to every thread (the threads the imports started
    included), SCHED_FIFO to this one, which every thread it starts inherits; :class:`~\
pneutdc_common.ros.spin.RealtimeHold` then keeps Fast DDS's threads from starting at the
    loop's priority, as in a node process.

    Raises
    ------
    ConfigurationError
        A bad CPU list, or SCHED_FIFO not permitted (no root, no ``CAP_SYS_NICE``).
    """
    if cpus:
        allowed = cpu_list(cpus)
        # every thread, not only this one: the imports have started some already (the BLAS
        # library's pool), and a thread keeps the affinity it was created with
        for tid in os.listdir('/proc/self/task'):
            try:
                os.sched_setaffinity(int(tid), allowed)
            except ProcessLookupError:  # the thread has ended
                continue
    if rt_priority:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt_priority))
        except OSError as exc:  # (PermissionError among them)
            raise ConfigurationError(
                f'--rt-priority {rt_priority}: SCHED_FIFO refused here ({exc.strerror}); it '
                'needs root or CAP_SYS_NICE, and a priority in 1..99'
            ) from None


def lifecycle_timeout(args: argparse.Namespace) -> float:
    """``--lifecycle-timeout`` [s], :data:`LIFECYCLE_TIMEOUT` when not given.

    Raises
    ------
    ConfigurationError
        For a value that is not a positive number of seconds.
    """
    import math

    value = args.lifecycle_timeout
    if value is None:
        return LIFECYCLE_TIMEOUT
    if not (math.isfinite(value) and value > 0):
        raise ConfigurationError(
            f'--lifecycle-timeout {value:g}: a positive, finite number of seconds'
        )
    return float(value)


def build_spec(args: argparse.Namespace) -> LaunchSpec:
    """LaunchSpec from the command line."""
    if args.single_process:
        for option, given, why in (
            (
                '--log-dir',
                args.log_dir is not None,
                "every node logs to this one process's terminal, there is no <node>.log to "
                'write; redirect the output, or run one process per node',
            ),
            (
                '--lifecycle-timeout',
                args.lifecycle_timeout is not None,
                'the nodes of one process activate themselves, no lifecycle is driven that '
                'could time out',
            ),
        ):
            if given:
                raise ConfigurationError(f'{option} with --single-process: {why}')
    if args.cpus:
        cpu_list(args.cpus)  # a bad list is refused before any node starts
    if args.rig and args.clock == 'lockstep':
        raise ConfigurationError(
            "--clock lockstep with --rig: a rig runs on its DAQ's clock (realtime)"
        )
    if args.fake_daq and not args.rig:
        raise ConfigurationError('--fake-daq: only with --rig (the simulated DAQ behind a bridge)')
    clock = args.clock or ('realtime' if args.rig else 'lockstep')
    nodes = [
        'sensor_bridge' if args.rig else 'plant_sim',
        'state_estimator',
        'tdc_controller',
        'actuator_compensator',
    ]
    if args.record:
        nodes.append('recorder')
    check_paths(args)
    if args.params is not None:
        ns = '/' + args.namespace.strip('/') if args.namespace.strip('/') else ''
        fake = ['fake_daq'] if args.fake_daq else []
        check_params_file(args.params, [f'{ns}/{n}' for n in nodes + fake], args.namespace)
    hosts = host_map(args, nodes)
    if args.fake_daq:
        nodes.append('fake_daq')
        if hosts:
            hosts['fake_daq'] = hosts['sensor_bridge']
    set_values = parse_set(args.set, nodes)
    check_set_against_options(args, set_values)
    overrides = experiment_overrides(
        clock,
        args.duration,
        tdc_enabled=args.mode != 'passive',
        bag=args.record or None,
        storage=args.storage,
        extra=set_values,
    )
    if args.rig and args.duration is not None:
        overrides.setdefault('sensor_bridge', {}).setdefault('duration', args.duration)
    if args.fake_daq:
        overrides['fake_daq'] = {'clock_mode': 'realtime'}
        if args.duration is not None:
            overrides['fake_daq']['duration'] = args.duration
    domain_id = resolve_domain_id(args.domain_id)
    return LaunchSpec(
        nodes=nodes,
        params_file=default_config_path(),
        extra_params=[args.params] if args.params else [],
        overrides=overrides,
        domain_id=domain_id,
        namespace=args.namespace,
        log_dir=args.log_dir,
        rt_priority=args.rt_priority,
        executor=args.executor,
        cpus=args.cpus,
        lifecycle_timeout=lifecycle_timeout(args),
        hosts=hosts,
        transport=args.transport,
        compose=args.compose or 'none',
        intra_process=args.intra_process and not args.single_process,
    )


def host_map(args: argparse.Namespace, nodes: Sequence[str]) -> dict[str, str]:
    """``{node: namespace}`` from ``--host-a``, ``--host-b``, ``--host-a-nodes`` ({} without).

    Raises
    ------
    ConfigurationError
        One line: a missing or unknown namespace, a node not in the graph, the chain split.
    """
    a, b = args.host_a, args.host_b
    if a is None and b is None:
        if args.host_a_nodes is not None:
            raise ConfigurationError('--host-a-nodes: only with --host-a and --host-b')
        return {}
    if a is None or b is None:
        raise ConfigurationError('--host-a and --host-b: give both (two network namespaces)')
    if args.single_process:
        raise ConfigurationError(
            '--host-a/--host-b: not with --single-process or --compose all (one process runs '
            'on one host; --compose per-mount puts the chain in one process on host b)'
        )
    known = _netns_list()
    for opt, ns in (('--host-a', a), ('--host-b', b)):
        if ns not in known:
            raise ConfigurationError(
                f'{opt} {ns}: no such network namespace (ip netns list: '
                f'{", ".join(known) or "none"})'
            )
    wanted = args.host_a_nodes
    on_a = [n.strip() for n in wanted.split(',') if n.strip()] if wanted else [nodes[0]]
    for n in on_a:
        if n not in nodes:
            raise ConfigurationError(
                f'--host-a-nodes {wanted}: no node {n!r} in this graph (nodes: {", ".join(nodes)})'
            )
    if any(n in on_a for n in CHAIN):
        raise ConfigurationError(
            f'--host-a-nodes {wanted}: the chain ({", ".join(CHAIN)}) runs on host b'
        )
    return {n: a if n in on_a else b for n in nodes}


def _netns_list() -> list[str]:
    try:
        out = subprocess.run(
            ['ip', 'netns', 'list'], capture_output=True, text=True, timeout=10
        ).stdout
    except OSError as exc:
        raise ConfigurationError(f'--host-a/--host-b: cannot run ip netns list: {exc}') from exc
    return [line.split()[0] for line in out.splitlines() if line.strip()]


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Parse the command line."""
    p = ArgumentParser(
        prog='pneutdc-launch',
        description='Start the pneutdc node graph (one process per node, or as --compose '
        'groups them) without ros2 launch.',
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=__doc__.split('Examples::', 1)[1],
    )
    p.add_argument(
        '--mode',
        choices=('passive', 'active'),
        help='TDC off or on from the start (default active)',
    )
    p.add_argument(
        '--clock',
        choices=('lockstep', 'realtime'),
        help='the simulated plant: lockstep (default) or on the wall clock; --rig: the DAQ '
        'sets the clock (realtime)',
    )
    p.add_argument('--duration', type=float, help='simulated seconds, then stop (0: forever)')
    p.add_argument(
        '--record', type=path_argument, help='record the control-loop topics to this bag'
    )
    p.add_argument(
        '--storage',
        choices=('mcap', 'sqlite3'),
        help="with --record: the bag's storage plugin (default: the recorder's storage "
        'parameter, mcap unless a --params file or --set says otherwise)',
    )
    p.add_argument(
        '--params',
        type=Path,
        help='a parameter YAML of your own, given after config/pneutdc.yaml (it wins)',
    )
    p.add_argument(
        '--set',
        action='append',
        default=[],
        metavar='NODE.PARAM=VALUE',
        help='parameter override (repeatable)',
    )
    p.add_argument('--domain-id', help="ROS_DOMAIN_ID for the graph, or 'auto'")
    p.add_argument('--namespace', default='', help='namespace of every node')
    p.add_argument('--log-dir', type=directory_argument, help='write one <node>.log per node here')
    p.add_argument(
        '--single-process',
        action='store_true',
        help='run every node in this process on one executor',
    )
    p.add_argument(
        '--rt-priority',
        type=int,
        default=0,
        help='SCHED_FIFO priority of the plant; the controller nodes run one above '
        '(needs permission)',
    )
    p.add_argument('--cpus', help="CPU list for the control-loop processes (taskset), e.g. '1'")
    p.add_argument('--executor', choices=('events', 'single'), default='events')
    p.add_argument(
        '--lifecycle-timeout',
        type=float,
        help='seconds the loop nodes have to become active (the launcher drives their '
        'lifecycle) before the launch fails with the reason (default 30)',
    )
    p.add_argument(
        '--rig',
        action='store_true',
        help='use the sensor_bridge to a real DAQ instead of the simulated plant',
    )
    p.add_argument(
        '--fake-daq',
        action='store_true',
        help='with --rig: also start fake_daq (the simulated plant behind a DAQ interface, '
        'realtime)',
    )
    p.add_argument(
        '--transport',
        choices=TRANSPORTS,
        help='Fast DDS builtin transports of every node (FASTDDS_BUILTIN_TRANSPORTS); '
        'default: shared memory + UDPv4 on one host, UDPv4 across hosts',
    )
    p.add_argument(
        '--host-a',
        metavar='NETNS',
        help='network namespace of host a, the rig side (see "Running across machines" in '
        'the README); needs --host-b',
    )
    p.add_argument(
        '--host-b', metavar='NETNS', help='network namespace of host b, the controller side'
    )
    p.add_argument(
        '--host-a-nodes',
        metavar='NODE,...',
        help='nodes on host a (default: the sample source, plant_sim or sensor_bridge, and '
        'fake_daq); every other node runs on host b',
    )
    table = p.add_argument_group('the four-mount table (docs/table.md)')
    table.add_argument(
        '--table',
        action='store_true',
        help='run the four-mount table (plant_sim plant: table, one chain per mount namespace)',
    )
    table.add_argument(
        '--structure',
        choices=('per-mount', 'modal'),
        default=None,
        help='per-mount: four copies of the chain; modal: table_controller and four '
        'compensators (default modal)',
    )
    table.add_argument(
        '--compose',
        choices=('none', 'per-mount', 'all'),
        default=None,
        help='processes: one per node, one per mount chain, or one for everything (the '
        'table: default per-mount, its recorder in its own process, with --intra-process in '
        "the plant's; the single mount: default none, per-mount puts the estimator, TDC and "
        'compensator in one process, all is --single-process)',
    )
    table.add_argument(
        '--intra-process',
        action='store_true',
        help='nodes sharing a process exchange their messages in-process, not through DDS '
        '(docs/design.md F9); with --table or --single-process',
    )
    return p.parse_args(argv)


def _sigterm_as_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


#: Exit status of an active run in which the chain tripped (the table ended passive).
EXIT_TRIPPED = 3


def _report_trips(trips: list[tuple[float, str, str]] | None, mode: str, status: int) -> int:
    """Print the run's trips; an active run that tripped exits :data:`EXIT_TRIPPED`."""
    for at, node, fault in trips or []:
        line = f'{node} tripped {at:.1f} s after the start: {fault}'
        print(f'pneutdc-launch: {line}', file=sys.stderr)
    if trips and mode == 'active' and status == 0:
        print(
            f'pneutdc-launch: the active run tripped {len(trips)} time(s): the table was '
            'passive after the first (exit status 3)',
            file=sys.stderr,
        )
        return EXIT_TRIPPED
    return status


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``pneutdc-launch``."""
    args = parse_args(argv)
    if args.structure is not None and not args.table:
        print(
            f'pneutdc-launch: error: --structure {args.structure}: an option of the four-mount '
            'table (with --table)',
            file=sys.stderr,
        )
        return 2
    if args.single_process and args.compose is not None:
        print(
            f'pneutdc-launch: error: --compose {args.compose} with --single-process: every node '
            'already runs in this one process',
            file=sys.stderr,
        )
        return 2
    if not args.table and args.compose == 'all':  # the single mount in one process
        args.single_process, args.compose = True, None
    shared = args.table or args.single_process or args.compose == 'per-mount'
    if args.intra_process and not shared:
        print(
            'pneutdc-launch: error: --intra-process: only where nodes share a process '
            '(--compose per-mount or all, --single-process, or --table); without --compose '
            'the single mount runs one process per node',
            file=sys.stderr,
        )
        return 2
    if args.table:
        from pneutdc_bringup.table_launch import table_main

        signal.signal(signal.SIGTERM, _sigterm_as_interrupt)
        return table_main(args)
    if not args.single_process:
        # SIGTERM and SIGHUP (the terminal closed) stop the nodes like Ctrl-C does (they run
        # in sessions of their own); SIGKILL cannot be caught: the nodes see the launcher die
        # (PR_SET_PDEATHSIG, pneutdc_common.ros.spin.die_with_launcher) and stop themselves.
        signal.signal(signal.SIGTERM, _sigterm_as_interrupt)
        signal.signal(signal.SIGHUP, _sigterm_as_interrupt)
    try:
        spec = build_spec(args)
        make_parent(args.record)
        if args.single_process:
            return run_single_process(spec, intra_process=args.intra_process)
        if spec.domain_id is not None:
            print(f'ROS_DOMAIN_ID={spec.domain_id}', file=sys.stderr)
        until = 'sensor_bridge' if args.rig else 'plant_sim'
        if spec.hosts:
            print(
                'pneutdc-launch: across hosts: '
                + ', '.join(f'{n}@{ns}' for n, ns in spec.hosts.items()),
                file=sys.stderr,
            )
        status, graph = launch(spec, until=until)
        for node, code in graph.failed().items():
            print(f'pneutdc-launch: {node} exited with status {code}', file=sys.stderr)
            tail = graph.log(node).strip().splitlines()[-5:]
            for line in tail:
                print(f'  {node}: {line}', file=sys.stderr)
        return _report_trips(graph.trips, args.mode or 'active', status)
    except LifecycleError as exc:
        hint = ' (--rig: is the DAQ driver publishing daq/analog_in?)' if args.rig else ''
        print(f'pneutdc-launch: error: {exc}{hint}', file=sys.stderr)
        return 2
    except PneutdcError as exc:
        print(f'pneutdc-launch: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
