"""Shared fixtures of the pneutdc test suite."""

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
    """Parameter values of the whole graph from config/pneutdc.yaml."""
    from pneutdc_analysis.graphvalues import graph_values

    return graph_values()
