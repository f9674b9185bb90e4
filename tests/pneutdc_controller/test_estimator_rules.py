"""State estimator: reset and state, exactly (what the mutation run found unchecked).

Each test says which broken implementation it catches.
"""

from __future__ import annotations

import pytest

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
