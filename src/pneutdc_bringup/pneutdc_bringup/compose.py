"""Several pneutdc nodes in one process on one executor, as ROS 2 composition groups them.

``python -m pneutdc_bringup.compose [--intra-process] NODE[@NAMESPACE]... --ros-args ...`` builds
each named node
(in its namespace) and spins them all on the process's one executor through
:func:`pneutdc_common.ros.spin.run`: the nodes stay separate rclpy nodes, with their own
parameters (each parameter file section applies to the node's fully qualified name), topics,
services and lifecycle, and only share the process. ``pneutdc-launch --table --compose``
starts its processes this way (``docs/table.md``)::

    python -m pneutdc_bringup.compose state_estimator@mount_fl tdc_controller@mount_fl
        actuator_compensator@mount_fl --ros-args --params-file config/pneutdc.yaml

(one command line).

A node that drives its executor (the realtime plant) drives the process's one executor; the
others are served between its ticks.

``--intra-process`` delivers the messages between the process's nodes in-process instead of
through DDS (:mod:`pneutdc_common.ros.local`; ``docs/design.md``, finding F9): the same
topics, QoS and graph, a sixth of the CPU per message.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import functools
import importlib
import sys
from typing import Any

from pneutdc_common.errors import ConfigurationError

__all__ = ['COMPOSABLE', 'main', 'node_class', 'parse_nodes']

#: Node name -> Python module of every node that can be composed (in package order).
COMPOSABLE: dict[str, str] = {
    'plant_sim': 'pneutdc_plant.plant_sim_node',
    'sensor_bridge': 'pneutdc_plant.sensor_bridge_node',
    'state_estimator': 'pneutdc_controller.state_estimator_node',
    'tdc_controller': 'pneutdc_controller.tdc_controller_node',
    'table_controller': 'pneutdc_controller.table_controller_node',
    'actuator_compensator': 'pneutdc_actuator.compensator_node',
    'recorder': 'pneutdc_analysis.recorder_node',
}


def node_class(node: str) -> Any:
    """The node class of ``node`` (the one ``*Node`` class its module exports).

    Raises
    ------
    ConfigurationError
        For a name that is not a pneutdc node.
    """
    if node not in COMPOSABLE:
        raise ConfigurationError(
            f'compose: unknown node {node!r} (nodes: {", ".join(COMPOSABLE)})'
        )
    module = importlib.import_module(COMPOSABLE[node])
    classes = [
        getattr(module, name)
        for name in getattr(module, '__all__', [])
        if name.endswith('Node') and isinstance(getattr(module, name), type)
    ]
    if len(classes) != 1:
        raise ConfigurationError(f'{COMPOSABLE[node]} must export exactly one *Node class')
    return classes[0]


def parse_nodes(items: Sequence[str]) -> list[tuple[str, str]]:
    """``['state_estimator@mount_fl', 'plant_sim']`` -> ``[(node, namespace), ...]``.

    Examples
    --------
    >>> parse_nodes(['state_estimator@mount_fl', 'plant_sim'])
    [('state_estimator', '/mount_fl'), ('plant_sim', '/')]
    """
    out = []
    for item in items:
        node, _, namespace = item.partition('@')
        if node not in COMPOSABLE:
            raise ConfigurationError(
                f'compose: unknown node {node!r} in {item!r} (nodes: {", ".join(COMPOSABLE)})'
            )
        out.append((node, '/' + namespace.strip('/')))
    if len(set(out)) != len(out):
        raise ConfigurationError(f'compose: a node is named twice in {" ".join(items)}')
    return out


def factories(nodes: Sequence[tuple[str, str]]) -> list[Callable[[], Any]]:
    """One factory per (node, namespace): the node class with that namespace."""
    return [functools.partial(node_class(n), namespace=ns) for n, ns in nodes]


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: the node list, then ``--ros-args`` for all of them."""
    from pneutdc_common.ros.spin import run

    args = list(sys.argv[1:] if argv is None else argv)
    cut = args.index('--ros-args') if '--ros-args' in args else len(args)
    names = args[:cut]
    intra = '--intra-process' in names
    names = [n for n in names if n != '--intra-process']
    try:
        nodes = parse_nodes(names)
        if not nodes:
            raise ConfigurationError('compose: name at least one node (NODE[@NAMESPACE])')
        built = factories(nodes)
    except ConfigurationError as exc:
        print(f'error: {exc}', file=sys.stderr, flush=True)
        return 2
    if not intra:
        return run(built, ['pneutdc-compose', *args[cut:]])
    from pneutdc_common.ros import local

    bus = local.enable()
    code = run(built, ['pneutdc-compose', *args[cut:]])
    print(
        f'pneutdc-compose: in-process: {bus.delivered} messages delivered, '
        f'{bus.sent_to_dds} also sent over DDS (to subscriptions outside the process)',
        file=sys.stderr,
        flush=True,
    )
    return code


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
