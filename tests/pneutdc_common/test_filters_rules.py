"""Filters: whole-array processing against stepping, resets and state layouts, exactly.

Each test says which broken implementation it catches.
"""

from __future__ import annotations

import numpy as np
import pytest

from pneutdc_common.filters import (
    butterworth_lowpass,
    modified_integrator,
    realisable_derivative,
)

RNG = np.random.default_rng(3)


@pytest.mark.parametrize('n', [0, 1, 2, 7])
def test_first_order_process_continues_like_stepping(n):
    # Catches process() keeping the wrong last input/output (x[1] for x[-1]), a length-1
    # array passed through unfiltered, or a state that stepping does not continue from.
    x = RNG.standard_normal(n + 5)
    for make in (lambda: modified_integrator(0.5, 1e3), lambda: realisable_derivative(5.0, 1e3)):
        stepped, arrays = make(), make()
        want = [stepped.step(float(v)) for v in x]
        got = list(arrays.process(x[:2])) + list(arrays.process(x[2 : 2 + n]))
        got += [arrays.step(float(v)) for v in x[2 + n :]]
        assert got == pytest.approx(want, rel=1e-12, abs=1e-15)
        assert arrays.get_state() == pytest.approx(stepped.get_state(), rel=1e-12, abs=1e-15)
        assert arrays.output == pytest.approx(want[-1], rel=1e-12, abs=1e-15)


def test_second_order_process_continues_like_stepping_and_state_round_trips():
    # Catches a process() that loses its state, set_state that mixes the sections' two
    # variables or skips values, and a wrong state count check.
    x = RNG.standard_normal(40)
    stepped, arrays = butterworth_lowpass(40.0, 1e3, 4), butterworth_lowpass(40.0, 1e3, 4)
    want = [stepped.step(float(v)) for v in x]
    got = list(arrays.process(x[:25])) + [arrays.step(float(v)) for v in x[25:]]
    assert got == pytest.approx(want, rel=1e-12, abs=1e-15)
    state = stepped.get_state()
    assert len(state) == 4 and len(set(state)) == 4
    copy = butterworth_lowpass(40.0, 1e3, 4)
    copy.set_state(state)
    assert copy.get_state() == state
    assert copy.step(0.3) == stepped.step(0.3)
    with pytest.raises(ValueError, match=r'^4 state values expected, got 3$'):
        copy.set_state(state[:3])


@pytest.mark.parametrize('value', [0.0, 2.5, -7.0])
def test_reset_is_the_steady_state_of_a_constant_input(value):
    # Catches a reset that ignores its value, scales it wrongly, or a default other than 0.
    f = butterworth_lowpass(40.0, 1e3)
    f.step(100.0)
    f.reset(value)
    assert [f.step(value) for _ in range(3)] == pytest.approx([value] * 3, abs=1e-12)
    g = butterworth_lowpass(40.0, 1e3)
    g.step(100.0)
    g.reset()
    assert g.get_state() == [0.0, 0.0]
