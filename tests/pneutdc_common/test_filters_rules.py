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


def test_filter_constructors_refuse_with_names_units_and_exact_limits():
    # Catches messages without name or unit, Nyquist limits tighter or looser than fs/2, an
    # order check that lets 0 or 1.5 through or refuses 1, and a malformed sos accepted.
    from pneutdc_common.errors import ParameterError
    from pneutdc_common.filters import SecondOrderSections

    cases = [
        (lambda: butterworth_lowpass(40.0, 0.0), 'sample_rate must be > 0 Hz, got 0.0'),
        (lambda: butterworth_lowpass(0.0, 1e3), 'lowpass_cutoff must be > 0 Hz, got 0.0'),
        (
            lambda: butterworth_lowpass(500.0, 1e3),
            'lowpass_cutoff 500 Hz must be below the Nyquist frequency 500 Hz',
        ),
        (
            lambda: butterworth_lowpass(40.0, 1e3, 0),
            'lowpass_order must be a whole number >= 1, got 0',
        ),
        (
            lambda: butterworth_lowpass(40.0, 1e3, 1.5),
            'lowpass_order must be a whole number >= 1, got 1.5',
        ),
        (lambda: realisable_derivative(5.0, 0.0), 'sample_rate must be > 0 Hz, got 0.0'),
        (lambda: realisable_derivative(-1.0, 1e3), 'derivative_cutoff must be >= 0 Hz, got -1.0'),
        (
            lambda: realisable_derivative(500.0, 1e3),
            'derivative_cutoff 500 Hz must be below Nyquist 500 Hz',
        ),
        (lambda: modified_integrator(0.5, 0.0), 'sample_rate must be > 0 Hz, got 0.0'),
        (lambda: modified_integrator(-1.0, 1e3), 'integrator_corner must be >= 0 Hz, got -1.0'),
        (  # a corner exactly at Nyquist is refused (2 pi 500 == pi 1000 in binary too)
            lambda: modified_integrator(500.0, 1e3),
            'integrator_corner 500 Hz must be below Nyquist 500 Hz',
        ),
        (
            lambda: modified_integrator(0.5, 1e3, 'euler'),
            "integrator_method must be one of bilinear, backward_diff, zoh, got 'euler'",
        ),
        (lambda: SecondOrderSections([[1.0, 2.0, 3.0]]), 'sos must have shape (n, 6), got (1, 3)'),
        (
            lambda: SecondOrderSections([[1.0, 0.0, 0.0, 2.0, 0.0, 0.0]]),
            'sos sections must be normalised (a0 = 1)',
        ),
    ]
    for make, message in cases:
        with pytest.raises(ParameterError) as err:
            make()
        assert str(err.value) == message
    assert len(butterworth_lowpass(499.0, 1e3, 1).get_state()) == 2
    assert abs(modified_integrator(499.0, 1e3).a1) < 1  # just below Nyquist: accepted, stable
    assert realisable_derivative(499.0, 1e3).b0 > 0
    sos = SecondOrderSections([[1, 0, 0, 1, 0, 0]])  # ints are taken as floats
    assert sos.step(0.5) == 0.5 and sos.sos.dtype == float


def test_realisable_derivative_has_its_corner_where_configured():
    # Catches a time constant other than 1 / (2 pi fc): |H| at fc is 2 pi fc / sqrt(2).
    from scipy import signal

    d = realisable_derivative(20.0, 1000.0)
    _, h = signal.freqz([d.b0, d.b1], [1.0, d.a1], worN=[20.0], fs=1000.0)
    assert abs(h[0]) == pytest.approx(2 * np.pi * 20.0 / np.sqrt(2), rel=0.01)


@pytest.mark.parametrize('method', ['bilinear', 'backward_diff', 'zoh'])
def test_each_discretisation_of_the_modified_integrator_is_the_textbook_one(method):
    # Catches the two numerator coefficients swapped or one taken twice (bilinear has
    # b0 = b1 and cannot tell; zoh has b0 = 0 and backward_diff b1 = 0), a pole or a
    # method other than the one asked for: 1/(s + a) with T = 1 ms, a = 2 pi 0.5 rad/s.
    fs, corner = 1e3, 0.5
    a, t = 2.0 * np.pi * corner, 1.0 / fs
    want = {
        'bilinear': (t / (2 + a * t), t / (2 + a * t), -(2 - a * t) / (2 + a * t)),
        'backward_diff': (t / (1 + a * t), 0.0, -1.0 / (1 + a * t)),
        'zoh': (0.0, (1 - np.exp(-a * t)) / a, -np.exp(-a * t)),
    }[method]
    mi = modified_integrator(corner, fs, method)
    assert (mi.b0, mi.b1, mi.a1) == pytest.approx(want, rel=1e-9, abs=1e-15)
