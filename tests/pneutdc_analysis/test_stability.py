"""Stability analysis: discrete closed-loop poles and the stable range of b (Eq. 10, Eq. 18)."""

from __future__ import annotations

import numpy as np
import pytest

from pneutdc_analysis.graphvalues import graph_values
from pneutdc_analysis.scenarios import SCENARIOS, apply_scenario
from pneutdc_analysis.stability import closed_loop_poles, gain_sweep, stable_intervals
from pneutdc_plant.config import transport_for_residual


@pytest.fixture(scope='module')
def values():
    return graph_values()


@pytest.fixture(scope='module')
def sweep(values):
    return gain_sweep(values, SCENARIOS['all'], [0.001, 0.013, 0.020], n_gains=60)


#: Upper limit of the stable b with measured u(t-L) and the 13 ms residual delay (bisection).
UPPER_13MS = 61010.0


def _radius(values, gain, delay=0.013):
    trial = apply_scenario(values, SCENARIOS['all'])
    plant = trial['plant_sim']
    plant['transport_delay'] = transport_for_residual(plant, delay)
    trial['tdc_controller'].update(gain=gain, delayed_input='measured')
    return closed_loop_poles(trial, SCENARIOS['all']).radius


def _covers(intervals, b):
    return any(lo <= b <= hi for lo, hi in intervals)


def test_measured_delayed_input_is_stable_at_35000_with_13ms(sweep, values):
    # Must show 7, decision D3: measured u(t-L) keeps b = 35 000 stable at 13 ms.
    i13 = 1
    measured = sweep.intervals('measured', i13)
    assert _covers(measured, 35000.0)
    assert len(measured) == 1
    lo, hi = measured[0]
    assert lo == sweep.gains[0]  # stable down to the smallest b of the grid
    # The upper limit, beyond Eq. (10)'s m/Ap but below the neutral-delay bound 2 m/Ap:
    # b = 61 010 by bisection of the poles (docs/reproduction.md). The grid's last stable
    # point lies within one step below it, and the grid goes on unstable above it.
    step = sweep.gains[1] - sweep.gains[0]
    assert UPPER_13MS - step < hi <= UPPER_13MS < sweep.gains[-1]
    assert sweep.mass_per_area < hi
    assert _radius(values, UPPER_13MS - 50.0) < 1.0 < _radius(values, UPPER_13MS + 50.0)


def test_commanded_delayed_input_is_only_stable_for_tiny_b(sweep):
    # The textbook Eq. (8) (controller's own past command) with the lagging actuator.
    commanded = sweep.intervals('commanded', 1)
    assert not _covers(commanded, 35000.0) and not _covers(commanded, 15000.0)
    assert commanded and max(hi for _, hi in commanded) < 5000.0
    # the shorter the residual delay, the wider the commanded range
    hi_1ms = max(hi for _, hi in sweep.intervals('commanded', 0))
    assert hi_1ms > max(hi for _, hi in commanded)
    assert not sweep.intervals('commanded', 2) or max(
        hi for _, hi in sweep.intervals('commanded', 2)
    ) <= max(hi for _, hi in commanded)


def test_filtering_the_acceleration_only_is_unstable(values):
    # Decision D4: an inconsistent (filtered a, raw p) pair breaks the loop.
    v = {n: dict(x) for n, x in values.items()}
    v['state_estimator']['filter_pressure'] = False
    poles = closed_loop_poles(apply_scenario(v, SCENARIOS['all']), SCENARIOS['all'])
    assert not poles.stable


def test_pd_error_in_pascal_is_unstable(values):
    # Decision D6: Table 2 gains on an error in Pa give an unstable pressure loop.
    for units, stable in (('sensor_volts', True), ('kilopascal', False), ('pascal', False)):
        v = {n: dict(x) for n, x in values.items()}
        v['actuator_compensator']['error_units'] = units
        poles = closed_loop_poles(apply_scenario(v, SCENARIOS['all']), SCENARIOS['all'])
        assert poles.stable is stable, units


def test_ideal_loop_is_stable_up_to_the_neutral_bound(values):
    # Ideal TDC: stable for b in (0, 2 m/Ap) (|1 - b Ap/m| < 1); Eq. (10) gives m/Ap.
    sw = gain_sweep(values, SCENARIOS['ideal'], [0.0], modes=('measured',), n_gains=40)
    ((lo, hi),) = sw.intervals('measured', 0)
    assert lo == sw.gains[0] and hi == sw.gains[-1]  # the whole grid inside (0, 2 m/Ap)
    # and the limit is the neutral bound: stable at 98 % of 2 m/Ap, unstable at 99.9 %
    ideal = apply_scenario(values, SCENARIOS['ideal'])
    radius = {}
    for share in (0.98, 0.999):
        trial = {node: dict(v) for node, v in ideal.items()}
        trial['tdc_controller']['gain'] = share * 2 * sw.mass_per_area
        radius[share] = closed_loop_poles(trial, SCENARIOS['ideal']).radius
    assert radius[0.98] < 1.0 < radius[0.999]


def test_stable_intervals_helper():
    g = np.arange(6.0)
    assert stable_intervals(g, np.array([0, 1, 1, 0, 1, 1], bool)) == [(1.0, 2.0), (4.0, 5.0)]
    assert stable_intervals(g, np.zeros(6, bool)) == []
