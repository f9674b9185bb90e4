"""The simulated valve, the ideal actuator and the isolator: every branch, exactly.

Each test says which broken implementation it catches.
"""

from __future__ import annotations

import math

import pytest

from pneutdc_common.errors import ParameterError
from pneutdc_plant.actuator import IdealPressureActuator, ValveActuator, ValveParameters
from pneutdc_plant.isolator import Isolator
from pneutdc_plant.parameters import IsolatorParameters

H = 1e-3


def test_valve_zoh_gain_with_a_pole_and_as_a_pure_integrator():
    # Catches a wrong exact-ZOH gain K (1 - e^{-a h}) / a, or the integrator case a = 0.
    for pole in (0.1045, 40.0, 0.0):
        valve = ValveActuator(ValveParameters(pole=pole, transport_delay=0.0), 1000.0)
        p = [valve.advance(2.6)[1] for _ in range(5)]
        for n, got in enumerate(p, start=1):
            if pole:
                want = 2.718e4 * 0.1 * (1 - math.exp(-pole * H * n)) / pole
            else:
                want = 2.718e4 * 0.1 * H * n
            assert got == pytest.approx(want, rel=1e-12)
    fresh = ValveActuator(ValveParameters(bias_voltage=2.25))
    assert fresh.sample_rate == 1000.0 and fresh.last_voltage == 2.25 and fresh.pressure == 0.0
    with pytest.raises(ParameterError, match=r'^sample_rate must be > 0 Hz, got 0.0$'):
        ValveActuator(ValveParameters(), 0.0)


def test_valve_tube_lag_is_a_first_order_lag_of_the_valve_pressure():
    # Catches a tube lag with the wrong corner, sign, or mixing of start and valve pressure.
    fc = 20.0
    valve = ValveActuator(ValveParameters(transport_delay=0.0, tube_cutoff=fc), 1000.0)
    bare = ValveActuator(ValveParameters(transport_delay=0.0), 1000.0)
    lag = math.exp(-2 * math.pi * fc * H)
    end = 0.0
    for _ in range(4):
        start, got = valve.advance(3.0)
        inner = bare.advance(3.0)[1]
        assert start == end
        end = lag * end + (1 - lag) * inner
        assert got == pytest.approx(end, rel=1e-12)


def test_valve_amplitude_gain_follows_the_running_rms():
    # Catches the ratio p_rms / p_ref inverted, the power replaced by a product, the gain
    # replaced instead of scaled, or a 1 s running mean square with the wrong time constant.
    params = ValveParameters(
        transport_delay=0.0, amplitude_exponent=0.5, amplitude_reference=10.0, pole=0.0
    )
    valve = ValveActuator(params, 1000.0)
    decay = math.exp(-H)
    mean_square, p = 10.0**2, 0.0
    for _ in range(50):
        gain = 2.718e4 * H * (math.sqrt(mean_square) / 10.0) ** 0.5
        p = p + gain * 1.0
        mean_square = decay * mean_square + (1 - decay) * p * p
        assert valve.advance(3.5)[1] == pytest.approx(p, rel=1e-12)


def test_valve_range_is_inclusive_and_every_clamp_is_counted():
    # Catches a clamp (and count) at exactly the range ends, or saturations set, not added.
    valve = ValveActuator(ValveParameters(transport_delay=0.0), 1000.0)
    valve.advance(5.0)
    valve.advance(0.0)
    assert valve.saturations == 0 and valve.last_voltage == 0.0
    for v in (5.5, 6.0, -0.5, math.nan, math.inf):
        valve.advance(v)
    assert valve.saturations == 5


def test_valve_reset_and_state_round_trip():
    # Catches a reset that leaves the delay line, the lag, the rms or the counts, and a
    # set_state that swaps the lag state and the chamber pressure.
    params = ValveParameters(transport_delay=0.003, tube_cutoff=30.0, amplitude_exponent=0.2)
    valve = ValveActuator(params, 1000.0)
    fresh = ValveActuator(params, 1000.0)
    for v in (2.9, 3.1, 6.0, 2.2, 2.7):
        valve.advance(v)
    state = valve.get_state()
    assert len(state) == 5 and state[0] != state[1]
    copy = ValveActuator(params, 1000.0)
    copy.set_state(state)
    assert copy.get_state() == state
    with pytest.raises(ValueError, match=r'^5 state values expected, got 2$'):
        copy.set_state(state[:2])
    valve.reset()
    assert valve.get_state() == [0.0] * 5 and valve.pressure == 0.0 and valve.saturations == 0
    assert [valve.advance(3.0) for _ in range(6)] == [fresh.advance(3.0) for _ in range(6)]


def test_ideal_actuator_starts_and_resets_at_zero():
    # Catches a non-zero start or reset of the ideal actuator's pressure or saturation count.
    act = IdealPressureActuator()
    assert act.pressure == 0.0 and act.saturations == 0 and act.get_state() == [0.0]
    act.advance(4.0)
    act.reset()
    assert act.pressure == 0.0
    act.set_state([2.0])
    assert act.get_state() == [2.0]


def test_isolator_reset_sets_the_relative_state(table1):
    # Catches a reset that ignores its arguments or has non-zero defaults.
    iso = Isolator(table1, 1000.0)
    iso.reset(1e-3, -2e-3)
    assert iso.get_state() == [1e-3, -2e-3]
    assert iso.payload_accel(0.0) == pytest.approx(
        -table1.stiffness / 87.0 * 1e-3 + table1.diaphragm_damping / 87.0 * 2e-3
    )
    iso.reset()
    assert iso.get_state() == [0.0, 0.0]
    assert isinstance(table1, IsolatorParameters)


@pytest.mark.parametrize(
    ('bad', 'message'),
    [
        ({'gain': 0.0}, 'gain must be > 0 Pa/(V s), got 0.0'),
        ({'pole': -1.0}, 'pole must be >= 0 rad/s, got -1.0'),
        ({'transport_delay': -1.0}, 'transport_delay must be >= 0 s, got -1.0'),
        ({'tube_cutoff': -1.0}, 'tube_cutoff must be >= 0 Hz, got -1.0'),
        ({'amplitude_exponent': math.inf}, 'amplitude_exponent must be finite, got inf'),
        ({'amplitude_reference': 0.0}, 'amplitude_reference must be > 0 Pa, got 0.0'),
        ({'min_voltage': math.nan}, 'min_voltage must be finite, got nan V'),
        ({'max_voltage': math.inf}, 'max_voltage must be finite, got inf V'),
        ({'bias_voltage': math.inf}, 'bias_voltage must be finite, got inf V'),
        (
            {'min_voltage': 1.0, 'max_voltage': 1.0, 'bias_voltage': 1.0},
            'min_voltage (1.0 V) must be below max_voltage (1.0 V)',
        ),
    ],
)
def test_valve_parameter_refusals_name_the_parameter_and_its_unit(bad, message):
    # Catches a refusal whose message loses the parameter's name or unit, or an empty range.
    with pytest.raises(ParameterError) as err:
        ValveParameters(**bad)
    assert str(err.value) == message


def test_valve_bias_may_sit_at_either_end_of_the_range():
    # Catches a bias range that excludes its ends.
    assert ValveParameters(bias_voltage=0.0).bias_voltage == 0.0
    assert ValveParameters(bias_voltage=5.0).bias_voltage == 5.0
    assert ValveParameters(tube_cutoff=3.0).tube_cutoff == 3.0


def test_isolator_interpolations_settings_and_inputs_are_checked(table1):
    # Catches the interpolation argument dropped, the sample period not recorded, a message
    # without its name or unit, base samples of the wrong count taken silently, or defaults
    # other than the paper's (1 kHz, cubic) and parameters not kept.
    from pneutdc_plant.isolator import discretise

    default = Isolator(table1)
    assert default.params is table1 and default.sample_rate == 1000.0
    assert (default.behind, default.ahead, default.model.sample_period) == (1, 2, 1e-3)

    for name, (behind, ahead) in {'zoh': (0, 0), 'linear': (0, 1), 'cubic': (1, 2)}.items():
        iso = Isolator(table1, 1000.0, name)
        assert (iso.behind, iso.ahead) == (behind, ahead)
        assert iso.model.sample_period == 1e-3
        with pytest.raises(ValueError):
            iso.advance([0.0] * (behind + ahead + 2), 0.0, 0.0)
    with pytest.raises(ParameterError, match=r'^sample_rate must be > 0 Hz, got 0.0$'):
        Isolator(table1, 0.0)
    with pytest.raises(ParameterError, match=r'^sample_period must be > 0 s, got 0.0$'):
        discretise(table1, 0.0)
    with pytest.raises(
        ParameterError, match=r"^base_interpolation must be one of cubic, linear, zoh, got 'x'$"
    ):
        discretise(table1, 1e-3, 'x')


def test_isolator_pressure_ramp_over_one_step_matches_the_ode(table1):
    # Catches a wrong pressure gain for a pressure that changes within the step (the straight
    # line from p(t_k) to p(t_k+1)): checked against an independent ODE integration.
    from scipy.integrate import solve_ivp

    m, c, k = table1.payload_mass, table1.diaphragm_damping, table1.stiffness
    ap = table1.piston_area

    def rhs(t, y):
        p = 1000.0 * t / H  # 0 -> 1000 Pa over the step
        return [y[1], (-c * y[1] - k * y[0] + ap * p) / m]

    ref = solve_ivp(rhs, (0.0, H), [0.0, 0.0], rtol=1e-12, atol=1e-18).y[:, -1]
    iso = Isolator(table1, 1000.0, 'zoh')
    iso.advance([0.0], 0.0, 1000.0)
    assert iso.get_state() == pytest.approx(list(ref), rel=1e-7)
