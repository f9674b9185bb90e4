"""Shared fixtures of the pneutdc test suite (every package's tests and the graph tests).

Imports of pneutdc packages happen inside the fixtures, so a package's own tests run with
only that package and its dependencies installed (``colcon test --packages-select``).
"""

from __future__ import annotations

import os

import pytest

os.environ.setdefault('MPLBACKEND', 'Agg')

#: Test modules that judge wall-clock behaviour (realtime graphs, timeouts, the DAQ bridge,
#: threads' priorities, the two hosts) or take the machine for themselves. Run over two
#: workers (``make test``: ``pytest -n 2``), they form one group that one worker runs one
#: after another at normal priority, while the other tests (offline, lockstep, analysis)
#: run beside them at nice 19, children included: a realtime test shares the machine only
#: with work the kernel puts behind it. See docs/testing.md.
WALL_CLOCK = (
    'tests/graph/',
    'tests/packaging/test_colcon_ros2_run.py',
    'tests/pneutdc_analysis/test_faults_recording.py',
    'tests/pneutdc_bringup/test_demo.py',
    'tests/pneutdc_bringup/test_launch_lifecycle.py',
    'tests/pneutdc_bringup/test_launcher_cli.py',
    'tests/pneutdc_bringup/test_live_view.py',
    'tests/pneutdc_bringup/test_precedence.py',
    'tests/pneutdc_common/test_dds_profile.py',
    'tests/pneutdc_common/test_dds_threads.py',
    'tests/pneutdc_controller/test_table_controller_node.py',
    'tests/pneutdc_plant/test_command_timeout.py',
    'tests/pneutdc_plant/test_pacing.py',
    'tests/pneutdc_plant/test_sensor_bridge.py',
)
#: Niceness of the tests outside :data:`WALL_CLOCK` when the suite runs over workers.
BESIDE_NICE = 19


def _wall_clock(item: pytest.Item) -> bool:
    rel = os.path.relpath(str(item.path), str(item.config.rootpath)).replace(os.sep, '/')
    return rel.startswith(WALL_CLOCK)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Put the wall-clock tests in one xdist group (one worker, one after another)."""
    for item in items:
        if _wall_clock(item):
            item.add_marker(pytest.mark.xdist_group('wall_clock'))


@pytest.fixture(autouse=True)
def _priority(request: pytest.FixtureRequest):
    """Over workers: a test outside the wall-clock group runs at nice 19, children too."""
    if 'PYTEST_XDIST_WORKER' not in os.environ or os.geteuid() != 0:
        yield  # one process (or no right to return to nice 0): as it is
        return
    nice = 0 if _wall_clock(request.node) else BESIDE_NICE
    os.setpriority(os.PRIO_PROCESS, 0, nice)
    try:
        yield
    finally:
        os.setpriority(os.PRIO_PROCESS, 0, 0)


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
