"""Shared fixtures of the pneutdc test suite (every package's tests and the graph tests).

Imports of pneutdc packages happen inside the fixtures, so a package's own tests run with
only that package and its dependencies installed (``colcon test --packages-select``).
"""

from __future__ import annotations

import os

import pytest

os.environ.setdefault('MPLBACKEND', 'Agg')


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
