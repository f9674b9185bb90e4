"""The command latency of a simulated loop, found by replaying its plant (design.md F10)."""

from __future__ import annotations

import numpy as np
import pytest

from pneutdc_analysis.bags import BagWriter, TopicSpec
from pneutdc_analysis.graphvalues import graph_values
from pneutdc_analysis.replay import bag_replay_errors, best_lag, replay_errors
from pneutdc_common import topics
from pneutdc_common.cdr import NamedVectorCodec, PressureCodec
from pneutdc_common.errors import RecordError
from pneutdc_plant.config import build_plant

N = 1500
T0 = 1_760_000_000_000_000_000
MS = 1_000_000


@pytest.fixture(scope='module')
def values():
    return graph_values()['plant_sim']


def _run(values, lag: int, held=()):
    """A plant driven with random commands that act ``lag`` samples late; ``held``: samples
    whose command missed its tick (the valve held the one before)."""
    bias = values['valve_bias_voltage']
    volts = bias + 0.03 * np.random.default_rng(1).standard_normal(N)
    volts[:100] = bias  # a passive start: the replay compares from the first command off it
    plant = build_plant(values)
    pressure, last = [], bias
    for k in range(N):
        if k > 0:
            j = k - 1 - lag
            if k not in held:
                last = volts[j] if j >= 0 else bias
            plant.advance(last)
        pressure.append(values['static_pressure'] + plant.measure().chamber_pressure)
    return np.array(pressure), volts


@pytest.mark.parametrize('lag', [0, 3])
def test_the_replay_is_the_record_at_the_latency_the_loop_had(values, lag):
    # Catches a replay that applies the command of sample k - lag (one sample early), compares
    # absolute with dynamic pressure, or starts the comparison inside the passive lead-in.
    pressure, volts = _run(values, lag)
    err = replay_errors(values, pressure, np.arange(N), volts, (0, 1, 3, 5))
    assert err[lag] < 1e-9  # (the absolute pressure less its first sample: rounding only)
    assert best_lag(err) == lag
    assert all(e > 0.01 for k, e in err.items() if k != lag), err


def test_held_commands_leave_the_true_latency_the_best_fit(values):
    # A tick whose command missed it (the valve held the one before) makes the replay
    # inexact, not wrong: the latency the loop had still fits best.
    pressure, volts = _run(values, 0, held={400, 401, 402, 900})
    err = replay_errors(values, pressure, np.arange(N), volts, (0, 1, 2))
    assert 0.0 < err[0] < err[1] < err[2], err
    assert best_lag(err) == 0


def test_a_bag_is_replayed_as_its_arrays(values, tmp_path):
    # The commands by the stamp of the sample they answer, a sample answered twice keeps the
    # last answer (the compensator's second answer of design.md F10), and every other topic
    # left aside.
    pressure, volts = _run(values, 2)
    p_codec = PressureCodec('chamber', 1.0)
    c_codec = NamedVectorCodec('chamber', topics.VALVE_NAMES)
    p_topic, c_topic = '/' + topics.CHAMBER_PRESSURE, '/' + topics.VALVE_COMMAND_STAMPED
    specs = [
        TopicSpec(p_topic, 'sensor_msgs/msg/FluidPressure'),
        TopicSpec(c_topic, 'sensor_msgs/msg/JointState'),
    ]
    with BagWriter(tmp_path / 'bag', specs, min_free_bytes=0, flush_period=60.0) as w:
        for k in range(N):
            t = T0 + k * MS
            w.write(p_topic, t, p_codec.encode(t, float(pressure[k])))
            if k == 700:  # a wrong first answer, then the right one
                w.write(c_topic, t, c_codec.encode(t, (0.0,)))
            w.write(c_topic, t, c_codec.encode(t, (float(volts[k]),)))
    err = bag_replay_errors(tmp_path / 'bag', values, (0, 2))
    assert err == replay_errors(values, pressure, np.arange(N), volts, (0, 2))
    assert best_lag(err) == 2 and err[2] < 1e-6  # (the bag stores the pressure as a double)


def test_what_cannot_be_replayed_is_refused_with_the_reason(values, tmp_path):
    bias = values['valve_bias_voltage']
    flat = np.full(10, 351000.0)
    with pytest.raises(RecordError, match='no command left the bias'):
        replay_errors(values, flat, np.arange(10), np.full(10, bias))
    with pytest.raises(RecordError, match='outside the record of 10 samples'):
        replay_errors(values, flat, np.array([3, 10]), np.array([bias, 2.6]))
    with pytest.raises(RecordError, match='>= 0 samples, got -1'):
        replay_errors(values, flat, np.arange(10), np.full(10, 2.6), (-1,))
    specs = [TopicSpec('/' + topics.CHAMBER_PRESSURE, 'sensor_msgs/msg/FluidPressure')]
    with BagWriter(tmp_path / 'bag', specs, min_free_bytes=0, flush_period=60.0):
        pass
    with pytest.raises(RecordError, match='topic /valve/command_stamped not found'):
        bag_replay_errors(tmp_path / 'bag', values)
