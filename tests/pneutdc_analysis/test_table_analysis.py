"""The four-mount table offline: closed loops, poles, modal transmissibility, warp, CLI.

The full-length figures (130 s, 600 s) are printed by ``benchmarks/bench_table.py``; these
tests run the same code at reduced length.
"""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest

from pneutdc_analysis import spectral
from pneutdc_analysis.graphvalues import graph_values
from pneutdc_analysis.mimo import mimo_h1
from pneutdc_analysis.runs import simulate
from pneutdc_analysis.scenarios import SCENARIOS, apply_scenario, build_loop
from pneutdc_analysis.sim_cli import main
from pneutdc_analysis.table_report import modal_records
from pneutdc_analysis.table_sim import build_controller, build_table_loop, simulate_table
from pneutdc_common.errors import ParameterError
from pneutdc_common.rigid import kinematic_matrix
from pneutdc_plant.config import build_table_parameters

SHORT = 20.0


def _symmetric_values(**controller):
    # identical mounts (J = M a^2, M b^2: every mode has the single mount's mass per mount),
    # no CoG offset, the same floor under every mount, no sensor noise
    top = {'table_cog_x': 0.0, 'table_cog_y': 0.0, 'table_mass': 348.0}
    top.update(table_inertia_pitch=348.0 * 0.5**2, table_inertia_roll=348.0 * 0.35**2)
    plant = {
        **top,
        'floor_pitch_rms_rate': 0.0,
        'floor_roll_rms_rate': 0.0,
        'floor_incoherent_rms_velocity': 0.0,
        'payload_accel_noise': 0.0,
        'base_accel_noise': 0.0,
        'pressure_noise': 0.0,
        'ground_period': 12.0,
    }
    knowledge = {
        'cog_x': 0.0,
        'cog_y': 0.0,
        'inertia_pitch': top['table_inertia_pitch'],
        'inertia_roll': top['table_inertia_roll'],
        **controller,
    }
    return graph_values(overrides={'plant_sim': plant, 'table_controller': knowledge})


@pytest.mark.parametrize('structure', ['per_mount', 'modal'])
def test_the_symmetric_table_loops_are_the_single_mount_loop(structure):
    # Both structures on the symmetric table with b = 35 000 in heave are the paper's loop
    # (scenario all) at every mount: same order per sample, same latency, same rounding.
    # The plant alone agrees to 1e-12 (tests/pneutdc_plant/test_table_plant.py); in the loop the
    # round-off of the matrix products accumulates through the marginal static-height mode
    # (about 1e-11 after 8 s), hence 1e-10 here.
    b = 35000.0
    values = _symmetric_values(per_mount_gain=b, gain_fraction=b / (87.0 / 2.518e-3))
    single = build_loop(apply_scenario(values, SCENARIOS['all']), SCENARIOS['all'])
    table = build_table_loop(values, structure)
    assert [t.config.gain for t in table.controller.tdcs][0] == pytest.approx(b, rel=1e-12)
    bias = 2.5
    worst = np.zeros(3)
    scale = np.zeros(3)
    for _ in range(8000):
        meas, _, _, command = single.step()
        t_meas, _, _, t_commands = table.step()
        for m, c in zip(t_meas, t_commands, strict=True):
            diff = [
                m.payload_accel - meas.payload_accel,
                m.chamber_pressure - meas.chamber_pressure,
                c - command,
            ]
            ref = [meas.payload_accel, meas.chamber_pressure, command - bias]
            worst = np.maximum(worst, np.abs(diff))
            scale = np.maximum(scale, np.abs(ref))
    assert np.all(worst <= 1e-10 * scale), (worst, scale)


@pytest.fixture(scope='module')
def table_run(tmp_path_factory):
    """``pneutdc-sim table`` at reduced length: (summary, output directory, printed text)."""
    out = tmp_path_factory.mktemp('table')
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        status = main(
            [
                'table',
                '--duration',
                f'{SHORT:g}',
                '--long-duration',
                f'{SHORT:g}',
                '--settle',
                '2',
                '--resolution',
                '0.5',
                '--no-progress',
                '--no-timeseries',
                '--out',
                str(out),
            ]
        )
    assert status == 0
    return json.loads((out / 'summary.json').read_text()), out, printed.getvalue()


def test_both_structures_are_stable_and_per_mount_has_the_warp_as_a_fourth_marginal_mode(
    table_run,
):
    stability = table_run[0]['stability']
    assert stability['modal']['stable'] and stability['per_mount']['stable']
    # static height, pitch and roll (the modified integrators reject DC) ...
    assert stability['modal']['marginal_poles_at_1'] == 3
    # ... and, per mount, the warp of the pressures: no TDC sees it
    assert stability['per_mount']['marginal_poles_at_1'] == 4


def test_modal_control_isolates_every_mode_and_meets_the_heave_target(table_run):
    improvement = table_run[0]['improvement']
    modal, per_mount = improvement['modal'], improvement['per_mount']
    assert modal['heave']['rms_1.6-10Hz'] >= 6.0 and modal['heave']['rms_1.6-100Hz'] >= 5.0
    for mode in ('heave', 'pitch', 'roll'):
        assert modal[mode]['rms_1.6-10Hz'] > 4.0, mode
        assert per_mount[mode]['rms_1.6-10Hz'] > 3.0, mode
    # per mount one b serves every mode, set by the lightest (pitch): heave gets 0.42 of its
    # bound, and is where the modal structure gains most
    assert modal['heave']['rms_1.6-10Hz'] > 1.5 * per_mount['heave']['rms_1.6-10Hz']
    targets = table_run[0]['targets']['modal']
    assert targets['heave']['rms_1.6-10Hz']['met'] is True


def test_each_modal_tdc_isolates_like_a_single_mount_with_that_modes_dynamics(table_run):
    # pitch and roll fall short of heave because their stiffness and damping per inertia are
    # twice heave's: a single mount given the same k/m and c/m isolates exactly as well
    summary = table_run[0]
    values = graph_values()
    table = build_table_parameters(values['plant_sim'])
    e = kinematic_matrix(table.positions, (table.cog_x, table.cog_y))
    stiffness = e.T @ np.diag([m.stiffness for m in table.mounts]) @ e
    damping = e.T @ np.diag([m.diaphragm_damping for m in table.mounts]) @ e
    m = 87.0
    for j, (mode, inertia) in enumerate(
        (('pitch', table.inertia_pitch), ('roll', table.inertia_roll)), start=1
    ):
        plant = {
            'diaphragm_stiffness': m * stiffness[j, j] / inertia - table.mount.chamber_stiffness,
            'diaphragm_damping': m * damping[j, j] / inertia,
        }
        runs = [
            simulate(values, name, SHORT, 2.0, user={'plant_sim': plant})
            for name in ('passive', 'all')
        ]
        curves = [
            spectral.transmissibility(r['base_accel'], r['payload_accel'], 1000.0, resolution=0.5)
            for r in runs
        ]
        for key, band in (('rms_1.6-10Hz', (1.6, 10.0)), ('rms_1.6-100Hz', (1.6, 100.0))):
            single = spectral.band_rms(curves[0], *band) / spectral.band_rms(curves[1], *band)
            modal = summary['improvement']['modal'][mode][key]
            assert modal == pytest.approx(single, rel=0.1), (mode, key, modal, single)


def test_the_modal_warp_holds_its_bound_and_the_per_mount_warp_walks(table_run):
    warp = table_run[0]['warp']
    bound = warp['bound']
    # modal: the demand has no warp; the four pressure loops hold it at the sensor-noise level
    assert warp['modal']['rms_over_stationary_rms'] == pytest.approx(1.0, abs=0.1)
    assert warp['modal']['within_peak_bound'] is True
    # per mount: nothing restores it, it wanders far beyond that in 20 s
    assert warp['per_mount']['rms'] > 100 * bound['peak_bound']


def test_the_passive_mimo_h1_matches_the_analytic_top():
    # Reduced length: 60 s at 0.25 Hz. At the heave resonance the Hann kernel biases single
    # bins (the full-length 5 % check is at 0.05 Hz over 600 s, benchmarks/bench_table.py);
    # 90 % of the bins agree to 2 %, and a model 10 % off in pitch inertia does not.
    values = graph_values(overrides={'plant_sim': {'ground_period': 70.0}})
    table = build_table_parameters(values['plant_sim'])
    run = simulate_table(values, None, 60.0, settle=2.0, tdc=False)
    h = mimo_h1(*modal_records(table, run), 1000.0, resolution=0.25, overlap=2 / 3)

    def p90(model):
        analytic = model.transmissibility(h.frequency)
        out = []
        for i in range(3):
            mask = (h.frequency >= 1.0) & (h.frequency <= 100.0)
            mask &= h.multiple_coherence[:, i] > 0.95
            err = np.linalg.norm(h.response[mask, i] - analytic[mask, i], axis=1)
            out.append(np.percentile(err / np.linalg.norm(analytic[mask, i], axis=1), 90))
        return np.array(out)

    assert np.all(p90(table) < 0.02)
    wrong = build_table_parameters({**values['plant_sim'], 'table_inertia_pitch': 41.76 * 1.1})
    assert p90(wrong).max() > 0.05


def test_pneutdc_sim_table_writes_summary_csv_and_plots(table_run):
    summary, out, printed = table_run
    assert 'modal      pitch' in printed and 'warp per_mount' in printed
    for key in (
        'table',
        'run',
        'modal',
        'mounts',
        'improvement',
        'targets',
        'analysis',
        'passive_vs_analytic',
        'warp',
        'stability',
        'parameters',
    ):
        assert key in summary, key
    assert set(summary['modal']) == {'passive', 'modal', 'per_mount'}
    assert 'pitch_from_heave' in summary['modal']['modal']['cross']
    assert set(summary['mounts']['per_mount']) == {'fl', 'fr', 'rl', 'rr'}
    header = (out / 'modal_transmissibility.csv').read_text().splitlines()[0].split(',')
    assert (
        'modal_roll_from_pitch_mag' in header and 'analytic_passive_heave_from_heave_mag' in header
    )
    assert (out / 'mount_transmissibility.csv').read_text().startswith('frequency_hz,passive_fl')
    for name in ('modal_transmissibility', 'modal_coherence', 'mount_transmissibility', 'warp'):
        assert (out / f'{name}.png').stat().st_size > 10_000
    assert summary['passive_vs_analytic']['max_relative_error'] is None  # 20 s: too short
    assert summary['warp']['modal']['duration'] == SHORT


def test_bad_table_settings_are_refused_in_one_line(capsys, tmp_path):
    status = main(['table', '--set', 'plant_sim.table_cog_x=0.6', '--out', str(tmp_path)])
    assert status == 2
    err = capsys.readouterr().err.strip()
    assert err.count('\n') == 0 and 'table_cog_x = 0.6 m' in err
    with pytest.raises(ParameterError, match='structure must be one of modal, per_mount'):
        build_controller(graph_values(), 'central')
