"""The command latency a simulated loop really had, found by replaying its plant.

The valve command (``valve/command``, std_msgs/Float64) carries no stamp, so ``plant_sim``
takes a command to answer the newest sample it published before it took it: its loop
latency is a lower bound, and it cannot see commands queued before the plant took them
(docs/design.md, finding F10: the valve acted on commands 10 to 470 samples old while the
latency read 0.08 ms). The simulated plant is deterministic (its noise is seeded), so the
latency it really had can be found afterwards: build the plant again from the run's
parameters, drive it with the commands the compensator sent (``valve/command_stamped``
carries the stamp of the sample each one answers) applied ``lag`` samples later than the
design's one-sample latency (the command of sample k - 1 - lag acts at sample k, as the
lockstep loop and the offline simulator apply it with ``lag`` = 0), and compare its chamber
pressure with the recorded one. At the latency the loop had, the replay *is* the record
(but for commands that missed their tick, which the valve held); every other latency drifts
away from it.

ROS-free but for reading the bag (:mod:`pneutdc_analysis.bags`). The simulated plant only:
a real rig is not deterministic.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pneutdc_common import topics
from pneutdc_common.errors import RecordError
from pneutdc_plant.config import build_plant

__all__ = ['DEFAULT_LAGS', 'bag_replay_errors', 'best_lag', 'replay_errors']

#: Extra latencies tried [samples]: the design's (0), a queue of one or two, and longer.
DEFAULT_LAGS = (0, 1, 2, 5, 10)


def replay_errors(
    plant_values: Mapping[str, Any],
    pressure: np.ndarray,
    command_index: np.ndarray,
    commands: np.ndarray,
    lags: Iterable[int] = DEFAULT_LAGS,
) -> dict[int, float]:
    """RMS distance of the replayed chamber pressure from the recorded one, per extra latency.

    Parameters
    ----------
    plant_values : mapping
        ``plant_sim``'s parameter values of the run (``sample_rate``, the plant model, the
        ground, its ``seed``, the valve's ``valve_bias_voltage``).
    pressure : numpy.ndarray
        The recorded chamber pressure of every sample from the first [Pa] (absolute or
        dynamic: only its changes from the first sample are compared).
    command_index : numpy.ndarray
        For each recorded command, the index of the sample it answers (its stamp minus the
        first sample's, over the sample period). A sample answered twice keeps the last.
    commands : numpy.ndarray
        The valve commands [V], one per ``command_index``.
    lags : iterable of int
        Extra latencies to try [samples] (>= 0): the command of sample k - 1 - lag acts at
        sample k. A sample with no command recorded holds the bias voltage.

    Returns
    -------
    dict
        lag -> rms error [Pa] over the samples from the first command off the bias to the
        end (the bias alone says nothing about the latency).

    Raises
    ------
    RecordError
        No command left the bias voltage, a lag is negative, or a command answers a sample
        outside the record.

    Examples
    --------
    >>> from pneutdc_analysis.graphvalues import graph_values
    >>> values = graph_values()['plant_sim']
    >>> rng = np.random.default_rng(0)
    >>> volts = values['valve_bias_voltage'] + 0.02 * rng.standard_normal(300)
    >>> plant = build_plant(values)
    >>> recorded = []
    >>> for k in range(300):                     # the valve acting 2 samples late (lag 2)
    ...     if k > 0:
    ...         plant.advance(volts[k - 3] if k >= 3 else values['valve_bias_voltage'])
    ...     recorded.append(plant.measure().chamber_pressure)
    >>> err = replay_errors(values, np.array(recorded), np.arange(300), volts, (0, 2))
    >>> best_lag(err), err[2]
    (2, 0.0)
    """
    pressure = np.asarray(pressure, dtype=float)
    index = np.asarray(command_index, dtype=np.int64)
    n = pressure.size
    if index.size and (index.min() < 0 or index.max() >= n):
        raise RecordError(f'a command answers a sample outside the record of {n} samples')
    bias = float(plant_values['valve_bias_voltage'])
    applied = np.full(n, bias)
    applied[index] = np.asarray(commands, dtype=float)
    moved = np.flatnonzero(applied != bias)
    if not moved.size:
        raise RecordError('no command left the bias voltage: the latency cannot be seen')
    recorded = pressure - pressure[0]
    out: dict[int, float] = {}
    for lag in lags:
        lag = int(lag)
        if lag < 0:
            raise RecordError(f'an extra latency must be >= 0 samples, got {lag}')
        plant = build_plant(plant_values)
        replayed = np.empty(n)
        for k in range(n):
            if k > 0:
                j = k - 1 - lag
                plant.advance(applied[j] if j >= 0 else bias)
            replayed[k] = plant.measure().chamber_pressure
        err = (replayed - replayed[0] - recorded)[moved[0] :]
        out[lag] = float(np.sqrt(np.mean(err * err)))
    return out


def best_lag(errors: Mapping[int, float]) -> int:
    """The extra latency [samples] whose replay fits best (the smallest error)."""
    return min(errors, key=lambda lag: (errors[lag], lag))


def bag_replay_errors(
    bag: str | Path,
    plant_values: Mapping[str, Any],
    lags: Sequence[int] = DEFAULT_LAGS,
    namespace: str = '',
) -> dict[int, float]:
    """:func:`replay_errors` of a recorded single-mount run.

    Parameters
    ----------
    bag : str or Path
        A bag with ``chamber/pressure`` and ``valve/command_stamped`` (both recorded by
        default).
    plant_values : mapping
        ``plant_sim``'s parameter values of the run.
    lags : sequence of int
        Extra latencies to try [samples].
    namespace : str
        The graph's namespace ('' for none).

    Raises
    ------
    RecordError
        A topic is missing or empty (named), or as :func:`replay_errors`.
    """
    from pneutdc_analysis import bags

    prefix = '/' + namespace.strip('/') + '/' if namespace.strip('/') else '/'
    p_topic = prefix + topics.CHAMBER_PRESSURE
    c_topic = prefix + topics.VALVE_COMMAND_STAMPED
    series = bags.read_series(
        bag, {p_topic: 'fluid_pressure', c_topic: 'joint:' + topics.VALVE_NAMES[0]}
    )
    p, c = series[p_topic], series[c_topic]  # (read_series names a topic missing or empty)
    if p.stamp_ns is None or c.stamp_ns is None:  # (both types have a header)
        raise RecordError(f'{bag}: {p_topic} and {c_topic} must carry sample stamps')
    period = int(round(1e9 / float(plant_values['sample_rate'])))
    index = (c.stamp_ns - p.stamp_ns[0]) // period
    return replay_errors(plant_values, p.values, index, c.values, lags)
