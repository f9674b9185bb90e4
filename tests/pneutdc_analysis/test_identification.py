"""Identification from records of a rig whose hidden parameters are off the paper.

The records come from :mod:`pneutdc_analysis.rig`, which steps the objects of the node graph
in its order (``tests/pneutdc_bringup/test_commission.py`` checks a lockstep excitation bag
against it value for value), at reduced length; ``benchmarks/bench_identify.py`` prints the
full-length errors.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneutdc_analysis import identification as idf
from pneutdc_analysis import rig, spectral
from pneutdc_analysis.graphvalues import graph_values
from pneutdc_common.errors import RecordError

FS = 1000.0


@pytest.fixture(scope='module')
def values():
    return graph_values(overrides={'plant_sim': rig.OFF_PAPER_RIG})


@pytest.fixture(scope='module')
def truth(values):
    return rig.rig_truth(values['plant_sim'])


def _excitation(values, duration, amplitude=0.0313, seed=0, plant=None):
    exc = dict(values['valve_excitation'], duration=duration, lead_in=0.0, taper=0.5,
               amplitude=amplitude, seed=seed)  # fmt: skip
    return rig.excitation_record(plant or values['plant_sim'], exc, duration)


@pytest.fixture(scope='module')
def record(values):
    return _excitation(values, 100.0)


def test_the_valve_off_the_paper_is_identified_from_100_s(record, truth):
    fit = idf.identify_valve(record.command, record.pressure, FS)
    assert abs(fit.gain.value / truth['valve_gain'] - 1) < 0.01
    assert abs(fit.pole.value / truth['valve_pole'] - 1) < 0.10
    assert abs(fit.residual_delay.value - truth['residual_delay']) < 1.5e-3
    # the intervals are finite and hold the pole and the delay (K is biased by ~2e-4: the
    # continuous Eq. 14 fitted to a zero-order-hold valve)
    assert fit.blocks >= 3
    assert fit.pole.low < truth['valve_pole'] < fit.pole.high
    assert fit.residual_delay.low - 1e-4 < truth['residual_delay'] < fit.residual_delay.high + 1e-4
    assert fit.coherence_median > 0.99


def test_a_20_ms_valve_is_identified_too(values):
    plant = dict(values['plant_sim'], transport_delay=0.018)
    r = _excitation(values, 60.0, plant=plant)
    fit = idf.identify_valve(r.command, r.pressure, FS, resolution=0.1)
    assert abs(fit.residual_delay.value - 0.020) < 1.5e-3
    assert abs(fit.gain.value / plant['valve_gain'] - 1) < 0.10
    assert abs(fit.pole.value / plant['valve_pole'] - 1) < 0.10


def test_identification_agrees_with_the_actuator_id_scenario_on_the_papers_valve():
    """The paper's valve: the offline scenario (Figs. 7-8) and the record the graph makes."""
    from pneutdc_analysis.actuator_id import identify_valve as scenario_fit

    paper = graph_values()
    r = _excitation(paper, 60.0)
    ours = idf.identify_valve(r.command, r.pressure, FS)
    theirs = scenario_fit(paper['plant_sim'], duration=60.0)
    assert abs(ours.gain.value / theirs.fit.gain - 1) < 0.01
    assert abs(ours.pole.value / theirs.fit.pole - 1) < 0.10
    assert abs(ours.delay.value - theirs.fit.delay) < 1e-4
    assert abs(ours.gain.value / 2.718e4 - 1) < 0.01 and abs(ours.pole.value / 0.1045 - 1) < 0.10
    assert abs(ours.residual_delay.value - 0.013) < 1e-3  # the paper's 13 ms (Eq. 17)


def test_m_over_ap_and_the_isolator_from_the_excitation_record(record, truth):
    mpa = idf.identify_mass_per_area(record.base, record.pressure, record.payload, FS)
    assert abs(mpa.mass_per_area.value / truth['mass_per_area'] - 1) < 0.02
    assert abs(mpa.natural_frequency / truth['natural_frequency'] - 1) < 0.03
    assert abs(mpa.damping_ratio / truth['damping_ratio'] - 1) < 0.15


def test_the_isolator_from_a_short_passive_record(values, truth):
    r = rig.loop_record(values, 'passive', 30.0)
    fit = idf.identify_isolator(r.base, r.payload, FS, resolution=0.2)
    assert abs(fit.natural_frequency.value / truth['natural_frequency'] - 1) < 0.03
    assert abs(fit.damping_ratio.value / truth['damping_ratio'] - 1) < 0.15
    fit = idf.with_mass(fit, truth['payload_mass'], 'given')
    assert abs(fit.stiffness.value / truth['stiffness'] - 1) < 0.06
    assert abs(fit.damping.value / truth['damping'] - 1) < 0.15


def test_amplitude_dependence_is_measured_and_flagged(values):
    plant = dict(values['plant_sim'], amplitude_exponent=-0.1, amplitude_reference=100.0)
    fits = [
        idf.identify_valve(r.command, r.pressure, FS, resolution=0.2)
        for r in (_excitation(values, 25.0, a, plant=plant) for a in (0.0313, 0.0939))
    ]
    dep = idf.amplitude_dependence(fits)
    assert dep.significant
    assert dep.pressure_rms[1] > 2.5 * dep.pressure_rms[0]
    assert -0.15 < dep.exponent < -0.05  # the valve's K ~ p_rms^-0.1
    flat = [
        idf.identify_valve(r.command, r.pressure, FS, resolution=0.2)
        for r in (_excitation(values, 25.0, a) for a in (0.0313, 0.0939))
    ]
    assert abs(idf.amplitude_dependence(flat).exponent) < 0.01
    with pytest.raises(RecordError, match='two amplitudes'):
        idf.amplitude_dependence(flat[:1])


def test_the_compensated_actuator_with_the_identified_model(values, truth):
    comp = dict(values['actuator_compensator'], model_gain=truth['valve_gain'],
                model_pole=truth['valve_pole'])  # fmt: skip
    tuned = {**values, 'actuator_compensator': comp}
    exc = dict(values['valve_excitation'], target='pressure_demand', demand_amplitude=8.0,
               band_low=0.1, band_high=15.0, duration=30.0, lead_in=1.0)  # fmt: skip
    r = rig.tracking_record(tuned, exc, 31.0)
    chk = idf.check_compensation(r.command[1000:], r.pressure[1000:], FS)
    assert abs(chk.delay.value - truth['residual_delay']) < 1.5e-3  # Eq. (17)
    assert 0.8 < chk.gain_at_5hz < 1.3  # FF + PD feedback: some overshoot


def test_stable_range_recommended_gain_and_the_papers_parameters_unstable(values, truth):
    identified = {n: dict(v) for n, v in values.items()}
    identified['actuator_compensator'].update(model_gain=truth['valve_gain'],
                                              model_pole=truth['valve_pole'])  # fmt: skip
    identified['tdc_controller'].update(payload_mass=truth['payload_mass'])
    gains, radius, bound = idf.stable_gain_range(identified, n_gains=30)
    assert bound == pytest.approx(truth['mass_per_area'])
    rec = idf.recommend_gain(gains, radius, bound, values)
    assert rec.gain == pytest.approx(truth['mass_per_area'])
    assert rec.margin_up >= 1.5 and rec.radius_at_gain < 1.0
    assert idf.loop_radius(values) > 1.0  # the paper's valve model on this valve: unstable


def test_the_overlay_isolates_the_rig_as_the_paper_and_the_defaults_do_not(values, truth):
    """Offline closed loop (bit for bit the lockstep graph): rms 1.6-10 Hz >= 6x, 1.6-100 >= 5x."""
    tuned = {n: dict(v) for n, v in values.items()}
    tuned['actuator_compensator'].update(model_gain=truth['valve_gain'],
                                         model_pole=truth['valve_pole'])  # fmt: skip
    tuned['tdc_controller'].update(gain=truth['mass_per_area'], payload_mass=truth['payload_mass'])
    passive = rig.loop_record(values, 'passive', 22.0)
    active = rig.loop_record(tuned, 'all', 22.0)
    default = rig.loop_record(values, 'all', 22.0)

    def bands(r):
        t = spectral.transmissibility(r.base[2000:], r.payload[2000:], FS, resolution=0.5)
        return spectral.band_rms(t, 1.6, 10.0), spectral.band_rms(t, 1.6, 100.0)

    p, a, d = bands(passive), bands(active), bands(default)
    assert p[0] / a[0] >= 6.0 and p[1] / a[1] >= 5.0
    assert p[0] / d[0] < 2.0  # the paper's parameters: the TDC sits at its limit


@pytest.mark.parametrize('case', ['short', 'coherence', 'model'])
def test_bad_records_are_refused_in_one_line(values, record, case):
    if case == 'short':
        args, words = (record.command[:15000], record.pressure[:15000]), 'too short'
    elif case == 'coherence':
        rng = np.random.default_rng(1)
        args, words = (record.command, rng.standard_normal(record.command.size)), 'coherence'
    else:
        plant = dict(values['plant_sim'], tube_cutoff=1.0)  # a long tube: not first order
        r = _excitation(values, 40.0, plant=plant)
        args, words = (r.command, r.pressure), 'did not converge'
    with pytest.raises(RecordError, match=words) as info:
        idf.identify_valve(*args, FS, resolution=0.1)
    assert '\n' not in str(info.value)


def test_estimate_interval_and_mass_from_static_pressure():
    e = idf.Estimate.of(10.0, 1.0, 5, 'Pa')
    assert e.low < 10.0 < e.high and math.isclose(e.high - 10.0, 10.0 - e.low)
    assert math.isnan(idf.Estimate.of(10.0, 1.0, 1).low)
    assert idf.mass_from_static_pressure(3.51e5, 2.518e-3) == pytest.approx(64.1, abs=0.1)


def test_samples_the_bag_lost_are_gaps_no_segment_spans(record, truth):
    """NaN marks a lost message (the loader puts samples on their stamp grid); joining the two
    sides of each gap instead would put a phase jump into the segments that a = 0.06 rad/s
    (about 1 degree of phase at 0.5 Hz) does not survive."""
    rng = np.random.default_rng(4)
    v, p = record.command.copy(), record.pressure.copy()
    lost = np.zeros(v.size, dtype=bool)
    for start in rng.integers(0, v.size - 300, 5):
        lost[start : start + rng.integers(20, 300)] = True
    v[lost] = np.nan
    fit = idf.identify_valve(v, p, FS)
    assert abs(fit.gain.value / truth['valve_gain'] - 1) < 0.01
    assert abs(fit.pole.value / truth['valve_pole'] - 1) < 0.10
    assert abs(fit.residual_delay.value - truth['residual_delay']) < 1.5e-3
    joined = idf.identify_valve(record.command[~lost], record.pressure[~lost], FS)
    assert abs(joined.pole.value / truth['valve_pole'] - 1) > 0.2  # the gaps joined
    with pytest.raises(RecordError, match='without a gap'):
        idf.identify_valve(np.where(np.arange(v.size) % 5000 == 0, np.nan, v), p, FS)
