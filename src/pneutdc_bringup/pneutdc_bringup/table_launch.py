"""``pneutdc-launch --table``: the four-mount table's node graph, its structure and grouping.

The plant is ``plant_sim`` with ``plant: table`` (each mount's topics under ``mount_fl`` ...
``mount_rr``). The control structure (``--structure``, ``docs/table.md``):

* ``per-mount``: four copies of today's chain (``state_estimator``, ``tdc_controller``,
  ``actuator_compensator``), unchanged, one per mount namespace; each TDC's gain is the
  per-mount one of ``table_controller`` (decision T4: ``gain_fraction`` x m_min / Ap, or
  ``per_mount_gain``), the same value :func:`~pneutdc_controller.modal.per_mount_tdc_config`
  gives the offline simulator;
* ``modal``: one ``table_controller`` (heave, pitch and roll TDCs) and the four mounts'
  unchanged ``actuator_compensator`` nodes.

How the nodes are grouped into processes is a launch choice (``--compose``), as ROS 2
composition makes it; every process spins one executor
(:func:`pneutdc_common.ros.spin.run`, through :mod:`pneutdc_bringup.compose`):

* ``none``: one process per node;
* ``per-mount``: one process per mount's nodes (per mount: its chain; modal: its
  compensator), the plant and ``table_controller`` each in their own;
* ``all``: the plant and every controller node in one process.

The recorder always runs in a process of its own at nice 10 (a bag write must not delay the
loop). Each mount's chain is given its mount's static pressure P0_i (decision T1, computed
from the plant parameters), and the launcher drives the loop nodes' lifecycle
(:class:`~pneutdc_bringup.chain.NodesManager`) except with ``--compose all``, where the plant
shares the process and the nodes configure and activate themselves (as ``--single-process``).
A value that the chosen structure would not read is refused with one line (exit 2).
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Any

import yaml

from pneutdc_analysis.graphvalues import (
    GraphValues,
    default_config_path,
    graph_values,
    parse_set,
)
from pneutdc_bringup.chain import LifecycleError, NodesManager
from pneutdc_bringup.launcher import (
    RECORDER_NICE,
    GraphProcess,
    LaunchSpec,
    check_params_file,
    check_paths,
    check_set_against_options,
    cpu_list,
    graph_environment,
    lifecycle_timeout,
    make_parent,
)
from pneutdc_common import topics
from pneutdc_common.errors import ConfigurationError, PneutdcError
from pneutdc_common.paramspec import load_parameter_file
from pneutdc_common.rigid import MOUNT_NAMES
from pneutdc_common.ros.domain import resolve_domain_id
from pneutdc_controller.config import tdc_config
from pneutdc_controller.modal import per_mount_tdc_config, structure_parameter_problem, table_model
from pneutdc_plant.config import build_table_parameters

__all__ = [
    'COMPOSE',
    'STRUCTURES',
    'TableGraph',
    'TableSpec',
    'launch_table',
    'managed_nodes',
    'processes',
    'recorded_topics',
    'table_main',
    'table_parameters',
]

#: ``--structure`` choices and the control structure each names (pneutdc_controller.modal).
STRUCTURES = {'per-mount': 'per_mount', 'modal': 'modal'}
#: ``--compose`` choices.
COMPOSE = ('none', 'per-mount', 'all')
#: The single-mount chain, run per mount by the per-mount structure.
CHAIN = ('state_estimator', 'tdc_controller', 'actuator_compensator')
#: The nodes a table graph may run (``--set`` names one of them).
TABLE_NODES = (
    'plant_sim',
    'table_controller',
    'state_estimator',
    'tdc_controller',
    'actuator_compensator',
    'recorder',
)
#: Name of the process holding the plant with ``--compose all``.
ALL = 'table'


def _fq(node: str, ns: str = '') -> str:
    return f'/{ns}/{node}' if ns else f'/{node}'


def controller_nodes(structure: str) -> list[tuple[str, str]]:
    """(node, namespace) of the managed loop nodes, in data-flow order.

    Examples
    --------
    >>> controller_nodes('modal')[:2]
    [('table_controller', ''), ('actuator_compensator', 'mount_fl')]
    """
    if structure == 'modal':
        return [('table_controller', '')] + [
            ('actuator_compensator', ns) for ns in topics.MOUNT_NAMESPACES
        ]
    return [(node, ns) for node in CHAIN for ns in topics.MOUNT_NAMESPACES]


def managed_nodes(structure: str) -> list[str]:
    """Fully qualified names of the managed loop nodes, in data-flow order."""
    return [_fq(n, ns) for n, ns in controller_nodes(structure)]


def end_order(structure: str) -> list[str]:
    """The loop nodes in the order the plant deactivates them after its last sample.

    The TDCs first (``table_controller``, or every mount's ``tdc_controller``), so that none
    sees its compensator go inactive under it; then the compensators, then the estimators.

    Examples
    --------
    >>> end_order('modal')[:2]
    ['/table_controller', '/mount_fl/actuator_compensator']
    >>> end_order('per_mount')[0], end_order('per_mount')[-1]
    ('/mount_fl/tdc_controller', '/mount_rr/state_estimator')
    """
    rank = {'table_controller': 0, 'tdc_controller': 0, 'actuator_compensator': 1}
    nodes = sorted(controller_nodes(structure), key=lambda item: rank.get(item[0], 2))
    return [_fq(n, ns) for n, ns in nodes]


def processes(
    structure: str, compose: str, record: bool = False, intra_process: bool = False
) -> list[tuple[str, list[tuple[str, str]]]]:
    """The processes to start, in start order: (name, [(node, namespace), ...]).

    The recorder first (it sees the first sample), the controllers, the plant last. With
    ``intra_process`` the recorder shares the plant's process (what it records is delivered
    there in-process) instead of a process of its own.

    Examples
    --------
    >>> [name for name, _ in processes('per_mount', 'per-mount')]
    ['mount_fl', 'mount_fr', 'mount_rl', 'mount_rr', 'plant_sim']
    >>> processes('modal', 'all')
    [('table', [('table_controller', ''), ('actuator_compensator', 'mount_fl'), \
('actuator_compensator', 'mount_fr'), ('actuator_compensator', 'mount_rl'), \
('actuator_compensator', 'mount_rr'), ('plant_sim', '')])]
    """
    if compose not in COMPOSE:
        raise ConfigurationError(f'--compose must be one of {", ".join(COMPOSE)}, got {compose!r}')
    nodes = controller_nodes(structure)
    out: list[tuple[str, list[tuple[str, str]]]] = []
    if record and not intra_process:
        out.append(('recorder', [('recorder', '')]))
    plant = [('plant_sim', '')]
    if record and intra_process:
        plant.insert(0, ('recorder', ''))
    if compose == 'all':
        out.append((ALL, [*nodes, *plant]))
        return out
    if compose == 'none':
        out += [(f'{ns}.{n}' if ns else n, [(n, ns)]) for n, ns in nodes]
    else:
        outside = [(n, ns) for n, ns in nodes if not ns]
        out += [(n, [(n, ns)]) for n, ns in outside]
        for mount in topics.MOUNT_NAMESPACES:
            out.append((mount, [(n, ns) for n, ns in nodes if ns == mount]))
    out.append(('plant_sim', plant))
    return out


def recorded_topics(structure: str) -> str:
    """The recorder's ``topics`` for the table: every mount's loop topics, with their types.

    Per mount: the three sensors, the demand, the valve command and the valve state; the TDC
    state (``tdc/active``: per mount, or the modal controller's); ``/diagnostics``.
    """
    per_mount = (
        topics.BASE_ACCEL,
        topics.PAYLOAD_ACCEL,
        topics.CHAMBER_PRESSURE,
        topics.PRESSURE_DEMAND,
        topics.VALVE_COMMAND,
        topics.VALVE_STATE,
    )
    count = range(len(MOUNT_NAMES))
    names = [(topics.mount_topic(i, t), t) for i in count for t in per_mount]
    if structure == 'per_mount':
        names += [(topics.mount_topic(i, topics.TDC_ACTIVE), topics.TDC_ACTIVE) for i in count]
    else:
        names.append((topics.TDC_ACTIVE, topics.TDC_ACTIVE))
    names.append((topics.DIAGNOSTICS, topics.DIAGNOSTICS))
    return ','.join(f'{name}:{topics.LOOP_TOPICS[base]}' for name, base in names)


@dataclass
class TableSpec:
    """One run of the table's graph.

    Parameters
    ----------
    structure : {'modal', 'per_mount'}
        The control structure.
    compose : {'none', 'per-mount', 'all'}
        How the nodes are grouped into processes.
    clock_mode : {'lockstep', 'realtime'}
        The plant's clock.
    duration : float, optional
        Simulated seconds (None: the parameter files').
    tdc_enabled : bool
        TDC on from the start (active) or off (passive: every valve at bias).
    bag : Path, optional
        Record to this bag.
    user : mapping
        ``{node: {param: value}}``, the ``--set`` values (applied to every mount's node).
    launch : LaunchSpec
        Parameter files, domain, log directory, priorities, CPUs, executor, lifecycle.
    storage, stats_file
        The bag's storage plugin; where the plant writes its run statistics.
    intra_process : bool
        Messages between the nodes of one process in-process, not through DDS
        (:mod:`pneutdc_common.ros.local`); the recorder then shares the plant's process.
    """

    structure: str
    compose: str
    clock_mode: str
    duration: float | None
    launch: LaunchSpec
    tdc_enabled: bool = True
    bag: Path | None = None
    storage: str | None = None
    stats_file: Path | None = None
    user: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    intra_process: bool = False

    @property
    def managed(self) -> bool:
        """Whether the launcher drives the lifecycle (not when the plant shares the process)."""
        return self.launch.manage_lifecycle and self.compose != 'all'


def _given(spec: TableSpec) -> dict[str, dict[str, Any]]:
    """Every value given for the graph: the lab's files, then ``--set`` (which wins)."""
    out: dict[str, dict[str, Any]] = {}
    for path in spec.launch.extra_params:
        for node, values in load_parameter_file(path).items():
            out.setdefault(node, {}).update(values)
    for node, user in spec.user.items():
        out.setdefault(node, {}).update(user)
    return out


def check_given(spec: TableSpec, given: Mapping[str, Mapping[str, Any]]) -> None:
    """Refuse a value the chosen structure would not read (one line, exit 2).

    Raises
    ------
    ConfigurationError
        Naming the parameter, its value and why it would be ignored.
    """
    structure = spec.structure
    problem = structure_parameter_problem(structure, list(given.get('table_controller', {})))
    if problem is not None:
        raise ConfigurationError(problem)
    chosen = given.get('table_controller', {}).get('structure')
    if chosen is not None and chosen != structure:
        raise ConfigurationError(
            f'table_controller.structure = {chosen!r}, but --structure is '
            f'{structure.replace("_", "-")}: the launch option chooses the structure'
        )
    if given.get('plant_sim', {}).get('plant', 'table') != 'table':
        raise ConfigurationError(
            f'plant_sim.plant = {given["plant_sim"]["plant"]!r} with --table: the table is '
            'plant: table'
        )
    if 'sensor_bridge' in given:
        raise ConfigurationError('sensor_bridge settings with --table: the table is simulated')
    unread = ('state_estimator', 'tdc_controller') if structure == 'modal' else ()
    for node in unread:
        if given.get(node):
            name, value = next(iter(given[node].items()))
            raise ConfigurationError(
                f'{node}.{name} = {value!r}: no {node} runs in the modal structure (its '
                "estimator and TDC settings are table_controller's, docs/table.md)"
            )
    if structure == 'per_mount':
        for name in ('gain', 'payload_mass', 'piston_area'):
            if name in given.get('tdc_controller', {}):
                raise ConfigurationError(
                    f'tdc_controller.{name} = {given["tdc_controller"][name]!r}: each mount '
                    "TDC's gain and its Eq. (10) bound come from table_controller "
                    '(gain_fraction, per_mount_gain; decision T4)'
                )
    for node in ('state_estimator', 'actuator_compensator', 'table_controller'):
        for name in given.get(node, {}):
            if name == 'static_pressure' or name.startswith('static_pressure_'):
                raise ConfigurationError(
                    f"{node}.{name}: each mount's static pressure follows its load (decision "
                    'T1); pneutdc-launch --table sets it from the plant parameters'
                )


def table_values(spec: TableSpec) -> GraphValues:
    """The graph's parameter values (declarations, the shipped file, the lab's, ``--set``)."""
    given = _given(spec)
    check_given(spec, given)
    # QoS overrides are the nodes' to check against their topics (not pneutdc parameters)
    given = {
        node: {k: v for k, v in values.items() if not k.startswith('qos_overrides.')}
        for node, values in given.items()
    }
    plant = {**given.get('plant_sim', {}), 'plant': 'table'}
    return graph_values(spec.launch.params_file, {**given, 'plant_sim': plant})


def _reliable(topic_names: Sequence[str]) -> dict[str, str]:
    return {f'qos_overrides./{t}.subscription.reliability': 'reliable' for t in topic_names}


def table_parameters(spec: TableSpec) -> dict[str, dict[str, Any]]:
    """``{fully qualified node: {param: value}}`` of every node of the run.

    The experiment (clock, duration, TDC on or off, the bag), what the table needs of each
    node (P0_i, the per-mount gain, reliable sensor inputs, the lifecycle) and the ``--set``
    values on top.
    """
    values = table_values(spec)
    table = build_table_parameters(values['plant_sim'])
    p0 = table.static_pressures
    structure = spec.structure
    user = {node: dict(v) for node, v in spec.user.items()}
    lockstep = spec.clock_mode == 'lockstep'
    managed = managed_nodes(structure)
    lifecycle: dict[str, Any] = {}
    if spec.managed:
        lifecycle['autostart'] = False
    if lockstep:
        lifecycle['activation_requires_input'] = False
    plant: dict[str, Any] = {
        'plant': 'table',
        'clock_mode': spec.clock_mode,
        'wait_for_recorder': spec.bag is not None,
    }
    if spec.duration is not None:
        plant['duration'] = spec.duration
    if spec.duration and spec.compose != 'all':
        # the run is over: the chain stops driving (not a silence fault); in one process
        # the executor's end of run deactivates the nodes (pneutdc_common.ros.spin.spin)
        plant['deactivate_at_end'] = ','.join(end_order(structure))
    if spec.stats_file is not None:
        plant['stats_file'] = str(spec.stats_file)
    if lockstep:
        plant['wait_for_active'] = ','.join(managed)
    out: dict[str, dict[str, Any]] = {'/plant_sim': {**plant, **user.get('plant_sim', {})}}
    for i, ns in enumerate(topics.MOUNT_NAMESPACES):
        accel = topics.mount_topic(i, topics.PAYLOAD_ACCEL)
        pressure = topics.mount_topic(i, topics.CHAMBER_PRESSURE)
        if structure == 'per_mount':
            knowledge = values['table_controller']
            tdc = per_mount_tdc_config(
                table_model(knowledge), tdc_config(values['tdc_controller']), knowledge
            )
            out[_fq('state_estimator', ns)] = {
                'static_pressure': p0[i],
                **_reliable([accel, pressure]),
                **lifecycle,
                **user.get('state_estimator', {}),
            }
            out[_fq('tdc_controller', ns)] = {
                'gain': tdc.gain,
                'payload_mass': tdc.payload_mass,
                'piston_area': tdc.piston_area,
                'enabled': spec.tdc_enabled,
                **lifecycle,
                **user.get('tdc_controller', {}),
            }
        out[_fq('actuator_compensator', ns)] = {
            'static_pressure': p0[i],
            **_reliable([pressure]),
            **lifecycle,
            **user.get('actuator_compensator', {}),
        }
    if structure == 'modal':
        sensors = [
            topics.mount_topic(i, t)
            for i in range(len(MOUNT_NAMES))
            for t in (topics.PAYLOAD_ACCEL, topics.CHAMBER_PRESSURE)
        ]
        out['/table_controller'] = {
            **{f'static_pressure_{m}': p for m, p in zip(MOUNT_NAMES, p0, strict=True)},
            **_reliable(sensors),
            'enabled': spec.tdc_enabled,
            **lifecycle,
            **user.get('table_controller', {}),
        }
    if spec.bag is not None:
        recorder: dict[str, Any] = {'path': str(spec.bag), 'topics': recorded_topics(structure)}
        if spec.storage is not None:
            recorder['storage'] = spec.storage
        out['/recorder'] = {**recorder, **user.get('recorder', {})}
    if '**' in user:
        out['/**'] = dict(user['**'])  # last: node sections first (docs/design.md, F3)
    return out


def write_table_overrides(spec: TableSpec, directory: Path) -> Path:
    """Write :func:`table_parameters` as a parameter file with fully qualified node keys."""
    data = {node: {'ros__parameters': values} for node, values in table_parameters(spec).items()}
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / 'table_overrides.yaml'
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


class TableGraph(GraphProcess):
    """The running processes of one table launch (``procs`` keyed by process name)."""

    def __init__(self, spec: TableSpec) -> None:
        super().__init__(spec.launch)
        self.table = spec
        self.layout = processes(
            spec.structure, spec.compose, spec.bag is not None, spec.intra_process
        )
        #: The process that holds the plant (the run ends when it does).
        self.plant_process = next(n for n, members in self.layout if ('plant_sim', '') in members)

    def command(self, name: str, members: Sequence[tuple[str, str]], overrides: Path) -> list[str]:
        """Command line of one process: its nodes, the parameter files, priority and CPUs."""
        launch = self.spec
        cmd = [sys.executable, '-m', 'pneutdc_bringup.compose']
        if self.table.intra_process and len(members) > 1:
            cmd.append('--intra-process')
        cmd += [f'{n}@{ns}' if ns else n for n, ns in members]
        cmd += ['--ros-args', '--params-file', str(launch.params_file)]
        for extra in launch.extra_params:
            cmd += ['--params-file', str(extra)]
        cmd += ['--params-file', str(overrides)]
        if name == 'recorder':
            return ['nice', '-n', str(RECORDER_NICE), *cmd]
        if launch.rt_priority:
            chain = name != self.plant_process
            cmd = ['chrt', '-f', str(launch.rt_priority + (1 if chain else 0)), *cmd]
        if launch.cpus:
            cmd = ['taskset', '-c', launch.cpus, *cmd]
        return cmd

    def start(self) -> None:
        """Start every process in order; configure the chain before the plant, activate it."""
        launch = self.spec
        env = graph_environment(launch.domain_id, launch.executor)
        if launch.log_dir is not None:
            launch.log_dir.mkdir(parents=True, exist_ok=True)
            where = launch.log_dir
        else:
            import tempfile

            self._tmpdir = tempfile.TemporaryDirectory(prefix='pneutdc-table-')
            where = Path(self._tmpdir.name)
        overrides = write_table_overrides(self.table, where)
        managed = managed_nodes(self.table.structure)
        for name, members in self.layout:
            if self.table.managed and name == self.plant_process:
                os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = env['ROS_AUTOMATIC_DISCOVERY_RANGE']
                self.manager = NodesManager(launch.domain_id, managed)
                self.manager.configure(alive=self.first_failed)
            out = self.open_log(name)
            self.procs[name] = subprocess.Popen(
                self.command(name, members, overrides),
                env=env,
                stdout=out,
                stderr=subprocess.STDOUT if out is not None else None,
                start_new_session=True,
            )
        if self.manager is not None:
            self.manager.activate(
                launch.lifecycle_timeout, alive=self.first_failed, on_wait=self.say_waiting
            )

    def stop_order(self) -> list[str]:
        """The plant first (to bias), then the controllers, the recorder last."""
        order = [self.plant_process]
        order += [n for n, _ in self.layout if n not in (self.plant_process, 'recorder')]
        order += [n for n, _ in self.layout if n == 'recorder']
        return order


def launch_table(
    spec: TableSpec, timeout: float | None = None, drain: float = 1.5
) -> tuple[int, TableGraph]:
    """Start the table's graph, wait for the plant to finish (or Ctrl-C / timeout), stop it.

    As :func:`pneutdc_bringup.launcher.launch`: returns the exit status (0 when the plant
    finished and every process stopped cleanly) and the finished :class:`TableGraph`.
    """
    graph = TableGraph(spec)
    status = 0
    try:
        try:
            graph.start()
        except LifecycleError:
            graph.stop()
            raise
        code = graph.wait_for(graph.plant_process, timeout)
        if graph.manager is not None:  # the run is over: stop driving before the drain
            graph.manager.bring_down()
        if code != 0:
            status = 1
        elif spec.bag is not None:
            time.sleep(drain)
    except KeyboardInterrupt:
        status = 130
    finally:
        codes = graph.stop()
    bad = {n: c for n, c in codes.items() if c not in (0, None, -signal.SIGINT)}
    if bad and status == 0:
        status = 1
    return status, graph


def table_spec(args: argparse.Namespace) -> TableSpec:
    """TableSpec from ``pneutdc-launch --table`` options."""
    for option, given in (
        ('--rig', args.rig),
        ('--single-process', args.single_process),
        ('--namespace', bool(args.namespace)),
        ('--transport', args.transport is not None),
        ('--host-a', args.host_a is not None),
        ('--host-b', args.host_b is not None),
    ):
        if given:
            hint = ' (--compose all: one process)' if option == '--single-process' else ''
            raise ConfigurationError(f'{option} with --table: not for the table{hint}')
    check_paths(args)
    if args.cpus:
        cpu_list(args.cpus)  # a bad list is refused before any process starts
    if args.compose == 'all' and args.lifecycle_timeout is not None:
        raise ConfigurationError(
            '--lifecycle-timeout with --compose all: the nodes of one process activate '
            'themselves, no lifecycle is driven that could time out'
        )
    structure = STRUCTURES[args.structure or 'modal']
    user = parse_set(args.set, TABLE_NODES)
    check_set_against_options(args, user)
    if args.params is not None:
        members = processes(structure, args.compose or 'per-mount', args.record is not None)
        check_params_file(args.params, [_fq(n, ns) for _, group in members for n, ns in group])
    launch = LaunchSpec(
        nodes=(),
        params_file=default_config_path(),
        extra_params=[args.params] if args.params else [],
        domain_id=resolve_domain_id(args.domain_id),
        log_dir=args.log_dir,
        rt_priority=args.rt_priority,
        executor=args.executor,
        cpus=args.cpus,
        lifecycle_timeout=lifecycle_timeout(args),
    )
    return TableSpec(
        structure=structure,
        compose=args.compose or 'per-mount',
        clock_mode=args.clock or 'lockstep',
        duration=args.duration,
        launch=launch,
        tdc_enabled=args.mode != 'passive',
        bag=args.record or None,
        storage=args.storage,
        user=user,
        intra_process=args.intra_process,
    )


def table_main(args: argparse.Namespace) -> int:
    """``pneutdc-launch --table``: start the table's graph; exit status as the launcher's."""
    try:
        spec = table_spec(args)
        make_parent(args.record)
        table_parameters(spec)  # every refusal before a process starts
        if spec.launch.domain_id is not None:
            print(f'ROS_DOMAIN_ID={spec.launch.domain_id}', file=sys.stderr)
        status, graph = launch_table(spec)
        for name, code in graph.failed().items():
            print(f'pneutdc-launch: {name} exited with status {code}', file=sys.stderr)
            for line in graph.log(name).strip().splitlines()[-5:]:
                print(f'  {name}: {line}', file=sys.stderr)
        return status
    except PneutdcError as exc:
        print(f'pneutdc-launch: error: {exc}', file=sys.stderr)
        return 2


def with_launch(spec: TableSpec, **changes: Any) -> TableSpec:
    """``spec`` with some launch settings changed (a benchmark's groupings)."""
    return replace(spec, launch=replace(spec.launch, **changes))
