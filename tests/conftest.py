"""Shared fixtures of the pneutdc test suite (every package's tests and the graph tests).

Imports of pneutdc packages happen inside the fixtures, so a package's own tests run with
only that package and its dependencies installed (``colcon test --packages-select``).
"""

from __future__ import annotations

import os

import pytest

os.environ.setdefault('MPLBACKEND', 'Agg')

#: Modules whose tests start ROS nodes but hold no bound on the wall clock (lockstep graphs,
#: parameters, packaging, in-process delivery): ``make test`` runs them beside each other.
#: Every other test marked ``ros`` is marked ``alone`` here: it runs a loop on the wall clock
#: or bounds a reaction time, and ``make test`` runs it by itself, after the rest
#: (docs/testing.md, "How the suite runs").
PARALLEL_ROS_MODULES = frozenset(
    {
        'tests/packaging/test_colcon_ros2_run.py',
        'tests/pneutdc_bringup/test_precedence.py',
        'tests/pneutdc_common/test_local.py',
        'tests/pneutdc_bringup/test_demo.py',
        'tests/pneutdc_bringup/test_launcher_cli.py',
        'tests/graph/test_table_graph.py',
        'tests/pneutdc_bringup/test_launch_lifecycle.py',
    }
)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark ``alone`` every ``ros`` test outside :data:`PARALLEL_ROS_MODULES`.

    A test of another module marked ``parallel`` (a lockstep run among realtime ones) is not.
    """
    root = config.rootpath
    for item in items:
        if item.get_closest_marker('ros') is None or item.get_closest_marker('parallel'):
            continue
        module = item.path.relative_to(root).as_posix() if item.path.is_relative_to(root) else ''
        if module not in PARALLEL_ROS_MODULES:
            item.add_marker(pytest.mark.alone)


@pytest.fixture(scope='session')
def table1():
    """Table 1 plant of the paper."""
    from pneutdc_plant.parameters import IsolatorParameters

    return IsolatorParameters()


@pytest.fixture(scope='session')
def default_values():
    """Parameter values of the whole graph (declarations and the graph's parameter file)."""
    from pneutdc_analysis.graphvalues import graph_values

    return graph_values()


class SettableClock:
    """A clock [s] that a test sets by hand: time for the ROS-free safety classes."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def clock() -> SettableClock:
    """A clock at 0 s that the test moves (``clock.t = ...``)."""
    return SettableClock()


@pytest.fixture
def ctx():
    """An rclpy context in a domain of its own, for a node driven in process."""
    import rclpy

    from pneutdc_common.ros.domain import pick_domain_id, release_domain_id

    domain = pick_domain_id()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)
        release_domain_id(domain)


@pytest.fixture
def activate(ctx):
    """``activate(node, {topic: msg_type})``: give a managed node's inputs a publisher each (in
    this context) and drive it to active through its lifecycle; the helper stays alive."""
    import rclpy

    helpers = []

    def _activate(node, inputs):
        helper = rclpy.create_node(f'test_inputs_{len(helpers)}', context=ctx)
        helper.pubs = [helper.create_publisher(t, name, 10) for name, t in inputs.items()]
        helpers.append(helper)
        if node.state == 'unconfigured':
            node.trigger_configure()
        node.trigger_activate()
        assert node.state == 'active', node.activation_refused
        return node

    yield _activate
    for helper in helpers:
        helper.destroy_node()
