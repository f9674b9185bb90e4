"""State estimator: reset and state, exactly (what the mutation run found unchecked).

Each test says which broken implementation it catches.
"""

from __future__ import annotations

import pytest

from pneutdc_common.errors import ParameterError
from pneutdc_common.filters import modified_integrator
from pneutdc_controller.estimator import EstimatorConfig, StateEstimator


def test_reset_returns_every_filter_and_integrator_to_zero():
    # Catches a reset that leaves a filter at a non-zero steady state or skips a part.
    est = StateEstimator(EstimatorConfig())
    for _ in range(50):
        est.step(0.3, 40.0)
    est.reset()
    assert est.get_state() == [0.0] * 8
    assert est.step(0.0, 0.0) == (0.0, 0.0, 0.0, 0.0)


def test_state_round_trip_and_pass_through_filters():
    # Catches a state layout mixed up between the parts, or a pass-through that takes state.
    est = StateEstimator(EstimatorConfig())
    for v in (0.1, -0.4, 0.25):
        est.step(v, 10.0 * v)
    copy = StateEstimator(EstimatorConfig())
    copy.set_state(est.get_state())
    assert copy.step(0.05, 1.0) == est.step(0.05, 1.0)
    raw = StateEstimator(EstimatorConfig(lowpass_cutoff=0.0))
    assert len(raw.get_state()) == 4  # the two integrators only
    raw.reset()
    assert raw.step(0.5, 7.0).pressure == 7.0 and raw.step(0.5, 7.0).accel == 0.5
    with pytest.raises(ValueError, match=r'^a pass-through filter has no state$'):
        raw.accel_filter.set_state([1.0])
    raw.accel_filter.set_state([])


@pytest.mark.parametrize(
    ('bad', 'message'),
    [
        ({'sample_rate': 0.0}, 'sample_rate must be > 0 Hz, got 0.0'),
        ({'lowpass_cutoff': -1.0}, 'lowpass_cutoff must be >= 0 Hz, got -1.0'),
        (
            {'lowpass_cutoff': 500.0},
            'lowpass_cutoff 500 Hz must be below the Nyquist frequency 500 Hz',
        ),
        ({'lowpass_order': 0}, 'lowpass_order must be >= 1, got 0'),
        ({'integrator_corner': -1.0}, 'integrator_corner must be >= 0 Hz, got -1.0'),
        (
            {'integrator_corner': 500.0},
            'integrator_corner 500 Hz must be below the Nyquist frequency',
        ),
        (
            {'integrator_method': 'euler'},
            "integrator_method must be one of bilinear, backward_diff, zoh, got 'euler'",
        ),
    ],
)
def test_estimator_config_refusals_name_the_parameter_and_its_unit(bad, message):
    # Catches a refusal whose message loses the parameter's name or unit.
    with pytest.raises(ParameterError) as err:
        EstimatorConfig(**bad)
    assert str(err.value) == message


def test_estimator_uses_its_configured_order_method_and_limits():
    # Catches the filter order or the integrator method not passed on, or Nyquist limits
    # tighter than fs/2.
    est = StateEstimator(EstimatorConfig(lowpass_order=4, lowpass_cutoff=499.0))
    assert len(est.get_state()) == 4 + 4 + 2 + 2
    assert EstimatorConfig(integrator_corner=499.0, lowpass_order=1).lowpass_order == 1
    outs = {}
    for method in ('bilinear', 'zoh', 'backward_diff'):
        e = StateEstimator(EstimatorConfig(integrator_method=method))
        outs[method] = [e.step(1.0, 0.0).velocity for _ in range(3)]
        # and the displacement is integrated the same way as the velocity (Eq. 12 twice)
        want = modified_integrator(0.5, 1000.0, method)
        for integ in (e.velocity_integrator, e.displacement_integrator):
            assert (integ.b0, integ.b1, integ.a1) == (want.b0, want.b1, want.a1), method
    assert len({tuple(v) for v in outs.values()}) == 3
