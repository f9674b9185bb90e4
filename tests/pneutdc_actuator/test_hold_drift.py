"""The hold-drift monitor of the valve supervisor at its boundaries (ROS-free, exact).

At 10 Hz a mean is one sample (0.1 s), so every figure below is exact. Each test says which
broken implementation it catches.
"""

from __future__ import annotations

import math

from pneutdc_actuator.supervisor import HoldDrift


def _feed(d: HoldDrift, values) -> list[str | None]:
    out = []
    for v in values:
        d.add(v)
        out.append(d.problem)
    return out


def test_a_step_of_exactly_the_band_is_no_drift_and_a_hair_more_is():
    # Catches the band made inclusive, a mean that keeps 1 Pa of the last one, and a hold
    # that starts with 1 Pa (or one sample) already summed.
    for reset_first in (False, True):
        d = HoldDrift(500.0, 10.0, 10.0, 2.5)
        if reset_first:
            d.add(99.0)
            d.reset()
        assert _feed(d, [1000.0, 1500.0, 1500.0]) == [None] * 3
        d.reset()
        out = _feed(d, [1000.0, 1500.5])
        assert out[0] is None and out[1] is not None


def test_the_message_names_the_drift_in_kpa_the_time_and_the_bias():
    # Catches the kPa off by a part in 1000 and a bias lost at reset.
    d = HoldDrift(500.0, 10.0, 10.0, 2.5)
    d.reset(bias=3.0)
    _feed(d, [1000.0, 1500.0, 2000.0])
    assert d.problem.startswith('chamber pressure drifts by +1 kPa in 0.2 s')
    assert 'with the valve at its bias 3 V' in d.problem


def test_a_swing_through_p0_of_the_same_size_is_not_away_from_p0():
    # |mean| == |reference|: not a drift away from P0. Catches >= there.
    d = HoldDrift(500.0, 10.0, 10.0, 2.5)
    assert _feed(d, [6000.0, -6000.0]) == [None, None]
    d.reset()
    assert _feed(d, [6000.0, -6000.5])[1] is not None


def test_the_reference_is_taken_again_after_exactly_drift_time():
    # A ramp of 1 Pa a sample, the window 10 samples (1 s at 10 Hz): the mean that closes a
    # window is 10 Pa from its reference, then the reference is retaken. Catches the retake
    # one sample late (> instead of >=: 11 Pa), never (only while there is a problem), and
    # one sample early (age counted from 1: 9 Pa).
    d = HoldDrift(10.0, 1.0, 10.0, 2.5)
    assert _feed(d, [1000.0 + k for k in range(60)]) == [None] * 60
    d = HoldDrift(9.5, 1.0, 10.0, 2.5)
    out = _feed(d, [1000.0 + k for k in range(12)])
    assert out[:10] == [None] * 10 and out[10] is not None  # 10 Pa, 10 samples on


def test_off_with_a_band_of_zero_and_any_positive_band_is_on():
    # Catches the band test inverted (off only when also NaN), strict, or at 1 Pa.
    d = HoldDrift(0.0, 10.0, 10.0, 2.5)
    assert _feed(d, [0.0, 1e6, 2e6]) == [None] * 3
    d = HoldDrift(0.5, 10.0, 10.0, 2.5)
    assert _feed(d, [0.0, 0.75])[1] is not None


def test_a_nan_sample_is_skipped_and_does_not_blind_the_monitor():
    # Catches NaN taken into the mean (every later comparison false: never a drift).
    d = HoldDrift(500.0, 10.0, 10.0, 2.5)
    out = _feed(d, [1000.0, math.nan, 1200.0, 1600.0])
    assert out[:3] == [None] * 3 and out[3] is not None


def test_a_drift_time_of_one_mean_compares_each_mean_with_the_one_before():
    # 0.1 s at 10 Hz (the shortest hold_drift_time allowed): one sample. Catches the
    # reference retaken before the comparison (at that setting nothing was ever compared)
    # and the window rounded up to two samples.
    d = HoldDrift(150.0, 0.1, 10.0, 2.5)
    assert _feed(d, [0.0, 100.0, 200.0, 300.0]) == [None] * 4  # 100 Pa a mean: within
    d = HoldDrift(150.0, 0.1, 10.0, 2.5)
    out = _feed(d, [0.0, 100.0, 300.0])
    assert out[:2] == [None, None] and out[2] is not None  # 200 Pa in one mean


def test_a_mean_is_over_a_tenth_of_a_second():
    # At 20 Hz a mean is two samples. Catches a mean of one sample, or of two at 10 Hz.
    d = HoldDrift(500.0, 10.0, 20.0, 2.5)
    # means: (1000 + 1000) / 2, then (1000 + 2002) / 2 = 1501: a drift of 501 at the 4th
    out = _feed(d, [1000.0, 1000.0, 1000.0, 2002.0])
    assert out[:3] == [None] * 3 and out[3] is not None
    d = HoldDrift(500.0, 10.0, 20.0, 2.5)
    assert _feed(d, [1000.0, 1000.0, 1000.0, 2000.0]) == [None] * 4  # mean 1500: not > 500


def test_a_retaken_reference_starts_a_full_window():
    # The reference retaken at sample 10; sample 20 closes the next window, 1 s later.
    # Catches the new window started at an age of 1 (it would close at sample 19 and name
    # 0.2 s of drift at sample 20).
    d = HoldDrift(10.0, 1.0, 10.0, 2.5)
    ramp = [1000.0 + k for k in range(11)]  # 10 Pa in the first window: within, retaken
    values = ramp + [1010.0] * 9 + [1020.5]
    out = _feed(d, values)
    assert out[:20] == [None] * 20
    assert out[20].startswith('chamber pressure drifts by +0.0105 kPa in 1 s'), out[20]
