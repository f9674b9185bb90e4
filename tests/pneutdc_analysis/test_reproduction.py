"""The paper's simulation results (Fig. 3, 10, 12, 17, 18; Eq. 10, 14, 17, 18) from the simulator.

Each test names the figure or the decision of docs/design.md it checks. Runs are shorter
than the defaults of ``pneutdc-sim`` (130 s) to keep the suite fast; tolerances allow for that.
"""

from __future__ import annotations

import numpy as np
import pytest

from pneutdc_analysis.actuator_id import identify_valve, pressure_tracking
from pneutdc_analysis.graphvalues import graph_values
from pneutdc_analysis.report import Record, analyse_transmissibility
from pneutdc_analysis.runs import simulate
from pneutdc_analysis.scenarios import SCENARIOS, apply_scenario, build_loop
from pneutdc_analysis.spectral import transmissibility
from pneutdc_analysis.transient import resonance_settling
from pneutdc_common.errors import InstabilityError
from pneutdc_plant.config import build_isolator, residual_delay

pytestmark = pytest.mark.slow


def _record(run):
    return Record(run['base_accel'], run['payload_accel'], run.sample_rate)


@pytest.fixture(scope='module')
def values():
    return graph_values()


@pytest.fixture(scope='module')
def passive(values):
    return simulate(values, 'passive', 80.0, 10.0)


@pytest.fixture(scope='module')
def all_factors(values, passive):
    run = simulate(values, 'all', 80.0, 10.0)
    return analyse_transmissibility(_record(passive), _record(run)).summary


def test_passive_matches_analytic_transmissibility_fig3(values):
    # Must show 1 (Fig. 3, Table 1): |(cs+k)/(ms^2+cs+k)| within 3 % over 1-100 Hz
    # wherever coherence > 0.99; 0.05 Hz resolution keeps the Hann bias at the peak small.
    run = simulate(values, 'passive', 400.0, 10.0)
    frf = transmissibility(run['base_accel'], run['payload_accel'], 1000.0, resolution=0.05)
    table1 = build_isolator(values['plant_sim'])
    mask = frf.band(1.0, 100.0) & (frf.coherence > 0.99)
    assert mask.sum() > 0.9 * frf.band(1.0, 100.0).sum()
    err = np.abs(frf.magnitude[mask] / np.abs(table1.transmissibility(frf.frequency[mask])) - 1)
    assert err.max() < 0.03
    f_peak = frf.frequency[frf.band(0.5, 100.0)][np.argmax(frf.magnitude[frf.band(0.5, 100.0)])]
    assert 2.3 <= f_peak <= 3.2


def _ideal_analytic(table1, frequency, delay, fm=0.5, zeta=1.0):
    # Eq. (9) with true states and an ideal actuator cancels c(x'-xb') + k(x-xb) up to its
    # change over the effective delay:
    # m x'' = -(1 - e^{-s delay})(cs + k)(x - xb) - m(wm^2 x + 2 zeta wm x')
    s = 2j * np.pi * frequency
    m, c, k = table1.payload_mass, table1.diaphragm_damping, table1.stiffness
    wm = 2 * np.pi * fm
    e = (1 - np.exp(-s * delay)) * (c * s + k)
    return np.abs(e / (m * s**2 + e + m * (wm**2 + 2 * zeta * wm * s)))


@pytest.mark.parametrize(('fs', 'mean_ratio_below'), [(1000.0, 0.10), (10000.0, 0.01)])
def test_ideal_tdc_follows_eq9_and_the_papers_one_percent_needs_a_short_delay(
    fs, mean_ratio_below
):
    # Must show 2 (Fig. 3): ideal TDC, true states, ideal actuator, b = m/Ap. The sampled loop
    # cancels the unknown dynamics with an effective delay of L + 1 samples (L, half a sample of
    # command hold, half a sample because the accelerometer samples the force held since the
    # last command); that cancellation error limits the mean active/passive ratio over 0.5-100 Hz
    # to ~9 % at 1 kHz. The paper's "< 1 %" is reached for L = 0.1 ms (10 kHz). Both runs agree
    # with the analytic closed loop.
    values = graph_values(overrides={'**': {'sample_rate': fs}})
    duration = 60.0 if fs == 1000.0 else 30.0
    p = simulate(values, 'passive', duration, 5.0)
    a = simulate(values, 'ideal', duration, 5.0)
    analysis = analyse_transmissibility(_record(p), _record(a))
    ratio = analysis.summary['improvement']['mean_active_over_passive_0.5-100Hz']
    assert ratio < mean_ratio_below
    frf = analysis.curves['active']
    band = frf.band(1.0, 100.0)
    expected = _ideal_analytic(build_isolator(values['plant_sim']), frf.frequency[band], 2.0 / fs)
    assert np.median(np.abs(frf.magnitude[band] / expected - 1)) < 0.05


def test_all_factors_meets_the_experiment_figures_fig14_fig17(all_factors):
    # Must show 3 (Fig. 17 "all", Fig. 14): estimator + compensated valve (13 ms), b = 35 000.
    # Bounds from the seed-to-seed spread of these 80 s records (8 seeds, docs/reproduction.md,
    # "Seed-to-seed spread"): improvement 8.93-9.40 (1.6-10 Hz) and 7.00-7.37 (1.6-100 Hz),
    # active rms 0.1490-0.1491 and 0.05618-0.05620, passive better in 97.4-98.0 % of the
    # 10-40 Hz bins. Each bound sits about 3.5 standard deviations outside the spread; the
    # paper: 9.3 / 8.3. A lost damping term, a mis-scaled gain or H2 for H1 moves them out.
    s = all_factors
    assert 0.145 <= s['active']['rms_1.6-10Hz'] <= 0.153
    assert 0.0545 <= s['active']['rms_1.6-100Hz'] <= 0.058
    assert 8.5 <= s['improvement']['rms_1.6-10Hz'] <= 9.9
    assert 6.7 <= s['improvement']['rms_1.6-100Hz'] <= 7.7
    # the lag costs isolation above 10 Hz: passive better in 97 % of the bins (the docs' share)
    assert s['passive_better_10-40Hz']['fraction_of_bins'] >= 0.97


def test_all_factors_is_stable_by_its_poles(values):
    from pneutdc_analysis.stability import closed_loop_poles

    poles = closed_loop_poles(apply_scenario(values, SCENARIOS['all']), SCENARIOS['all'])
    assert poles.stable and poles.marginal == 1


def test_transient_resonance_dies_within_1_5_s_fig18(values):
    # Must show 4 (Fig. 18): TDC switched on at 50 s while the table runs. Over 8 seeds this
    # run settles in 0.42-1.01 s (this seed: 1.0 s), stays at 0.70-1.22 of the active level
    # afterwards, and the passive level is 7.6-10.8x the active one (docs/reproduction.md);
    # the paper's table took about 2 s. A slower or weaker loop fails these bounds.
    run = simulate(values, 'transient', 70.0, 5.0, enable_at=50.0)
    res = resonance_settling(run['time'], run['payload_accel'], 50.0, 1000.0)
    assert res.settle_time < 1.5
    assert res.residual_ratio < 1.5  # and it stays down
    assert res.passive_level > 6 * res.active_level
    blend = run['tdc_blend']
    assert blend[49990] == 0.0 and blend[50200] == 1.0  # bumpless 0.1 s ramp


def test_actuator_identification_recovers_eq14(values):
    # Must show 5 (Fig. 8, Eq. 14): random voltage into the simulated valve, fit over 0.5-15 Hz.
    ident = identify_valve(values['plant_sim'], duration=400.0, seed=0)
    assert ident.fit.gain == pytest.approx(2.718e4, rel=0.03)
    assert ident.fit.pole == pytest.approx(0.1045, rel=0.03)


def test_compensated_actuator_delay_and_low_frequency_phase_fig10_fig12(values):
    # Must show 5 (Fig. 10, 12, Eq. 16-17): FRF_DP delay ~ configured residual delay (13 ms);
    # feedforward + feedback tracks 1.6 Pa rms with less phase error below 2 Hz than FF alone.
    configured = residual_delay(values['plant_sim'])
    assert configured == pytest.approx(0.013)
    both = pressure_tracking(values, 1.6, duration=200.0, seed=1)
    ff = pressure_tracking(values, 1.6, duration=200.0, seed=1, feedback=False)
    assert abs(both.delay - configured) < 0.002
    assert abs(ff.delay - configured) < 0.0005
    assert both.low_frequency_phase_error < 0.5 * ff.low_frequency_phase_error
    big = pressure_tracking(values, 80.0, duration=100.0, seed=2)
    assert abs(big.delay - both.delay) < 0.0005  # linear: same at 80 Pa


def test_unstable_configuration_is_caught_by_the_divergence_detector(values, passive):
    # Eq. (9) with the controller's own past command (delayed_input = commanded) and the 13 ms
    # actuator at b = 35 000: the poles say unstable. Without the divergence detector the
    # oscillation grows until the valve's 0-5 V range and the anti-windup hold it in a limit
    # cycle far above the passive motion; with it (default), TDC trips off within a fraction
    # of a second and the table ends up passive, not unstable (issue "Reliability", item 4).
    free = {'tdc_controller': {'delayed_input': 'commanded', 'divergence_time': 0.0}}
    run = simulate(values, 'all', 20.0, 0.0, user=free)
    late = run['payload_accel'][10000:]
    assert np.std(late) > 20 * np.std(passive['payload_accel'])  # a sustained oscillation
    assert np.ptp(run['valve_voltage']) == 5.0  # the valve swings rail to rail
    guarded = simulate(
        values, 'all', 20.0, 0.0, user={'tdc_controller': {'delayed_input': 'commanded'}}
    )
    assert guarded.meta['tdc_fault'] is not None and 'divergence' in guarded.meta['tdc_fault']
    blend = guarded['tdc_blend']
    trip = int(np.flatnonzero(blend == 0.0)[0])
    assert trip < 500  # caught within 0.5 s of the start
    tail = guarded['payload_accel'][trip + 5000 :]  # 5 s after the trip: passive motion
    assert np.std(tail) < 2.0 * np.std(passive['payload_accel'])
    with pytest.raises(InstabilityError, match='delayed_input = commanded'):
        loop = build_loop(apply_scenario(values, SCENARIOS['all'], free), SCENARIOS['all'])
        loop.divergence_limit = 0.01  # 20x the passive peak
        loop.run(20.0)
