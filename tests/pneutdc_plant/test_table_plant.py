"""The four-mount table: the rigid top on four isolators, its floor, loads and discretisation."""

from __future__ import annotations

import numpy as np
import pytest

from pneutdc_common.errors import ParameterError
from pneutdc_common.rigid import sensing_matrix, warp_pattern
from pneutdc_plant.actuator import IdealPressureActuator, ValveActuator, ValveParameters
from pneutdc_plant.config import build_floor, build_table, build_table_parameters, plant_values
from pneutdc_plant.ground import band_limited_random
from pneutdc_plant.plant import PlantSimulator, SensorNoise
from pneutdc_plant.table import (
    GRAVITY,
    TableParameters,
    TablePlant,
    compose_floor,
    discretise_table,
)

QUIET = SensorNoise(0.0, 0.0, 0.0)


def test_the_symmetric_table_is_the_single_mount(table1):
    # Identical mounts, no CoG offset, the same floor under every mount and the same valve
    # voltages: every mount moves as the one-mount plant of Eq. (2) with m = M / 4.
    table = TableParameters(table1, mass=4 * table1.payload_mass, cog_x=0.0, cog_y=0.0)
    assert table.static_pressures == [table1.static_pressure] * 4
    ground = band_limited_random(20.0, seed=1)
    plant = TablePlant(
        table,
        [ValveActuator(ValveParameters()) for _ in range(4)],
        compose_floor(table.positions, ground),
        QUIET,
    )
    single = PlantSimulator(table1, ValveActuator(ValveParameters()), ground, QUIET)
    volts = 2.5 + 0.02 * np.random.default_rng(0).standard_normal(20_000)
    worst = {'payload_accel': 0.0, 'payload_displacement': 0.0, 'chamber_pressure': 0.0}
    scale = dict.fromkeys(worst, 0.0)
    for v in volts:
        ref, ref_truth = single.measure(), single.truth()
        for m, t in zip(plant.measure(), plant.truth(), strict=True):
            for name, a, b in (
                ('payload_accel', m.payload_accel, ref.payload_accel),
                ('payload_displacement', t.payload_displacement, ref_truth.payload_displacement),
                ('chamber_pressure', m.chamber_pressure, ref.chamber_pressure),
            ):
                worst[name] = max(worst[name], abs(a - b))
                scale[name] = max(scale[name], abs(b))
        plant.advance([v] * 4)
        single.advance(v)
    for name in worst:
        assert worst[name] <= 1e-12 * scale[name], (name, worst[name], scale[name])


def _discrete_modal_transmissibility(table, frequencies):
    """Floor heave/pitch/roll to top heave/pitch/roll of the exact discrete update."""
    d = discretise_table(table, 1e-3)
    e = table.kinematics
    g = sensing_matrix(e)
    width = d.behind + d.ahead + 1
    phi = d.step[:, :6]
    base = d.step[:, 8 : 8 + 4 * width].reshape(6, width, 4)
    out = []
    for f in frequencies:
        z = np.exp(2j * np.pi * f * 1e-3)
        gain = sum(base[:, j, :] * z ** (j - d.behind) for j in range(width)) @ e
        state = np.linalg.solve(z * np.eye(6) - phi, gain)
        out.append(g @ d.accel[:, :6] @ state)
    return np.array(out)


def test_the_discrete_top_follows_the_analytic_3x3_transmissibility_to_100hz():
    # The cubic floor interpolation of the single mount (0.23 % low at 100 Hz), now for the
    # coupled top: every element of the 3 x 3 matrix, cross terms in the scale of their row.
    table = build_table_parameters(plant_values())
    f = np.geomspace(0.5, 100.0, 60)
    discrete = _discrete_modal_transmissibility(table, f)
    analytic = table.transmissibility(f)
    row_error = np.linalg.norm(discrete - analytic, axis=2) / np.linalg.norm(analytic, axis=2)
    assert row_error.max() < 0.003
    assert row_error[f < 10.0].max() < 1e-4
    # the CoG offset couples the modes: floor heave moves pitch and roll at the resonances
    assert np.abs(analytic[:, 1, 0]).max() > 0.5


def test_static_loads_carry_the_weight_without_warp_and_pressures_follow_them(table1):
    table = TableParameters(table1)
    loads = table.static_loads
    e = table.kinematics
    weight = table.mass * GRAVITY
    np.testing.assert_allclose(e.T @ loads, weight * np.array([1.0, 0.08, -0.05]), rtol=1e-12)
    assert warp_pattern(e) @ loads == pytest.approx(0.0, abs=1e-9)
    # CoG forward (+x) and right (-y): the front right mount carries most
    assert int(np.argmax(loads)) == 1 and int(np.argmin(loads)) == 2
    gauge = np.array(table.static_pressures) - table.atmospheric_pressure
    np.testing.assert_allclose(
        gauge / loads, (table1.static_pressure - 101325.0) / (87.0 * GRAVITY), rtol=1e-12
    )
    stiff = [m.stiffness for m in table.mounts]
    assert np.argsort(stiff).tolist() == np.argsort(loads).tolist()


def test_a_warp_of_the_chamber_pressures_moves_nothing(table1):
    table = TableParameters(table1)
    floor = compose_floor(table.positions, band_limited_random(2.0, 0.0, seed=0))
    pattern = warp_pattern(table.kinematics)
    plant = TablePlant(table, [IdealPressureActuator() for _ in range(4)], floor, QUIET)
    for _ in range(500):
        plant.advance((100.0 * pattern).tolist())
    q, v = plant.modal_state()
    assert np.abs(q).max() < 1e-18 and np.abs(v).max() < 1e-16
    plant.advance([100.0, 0.0, 0.0, 0.0])  # one chamber alone does move the top
    assert np.abs(plant.modal_state()[1]).max() > 1e-6


def test_the_floor_is_common_plus_tilt_plus_incoherent_and_seeded():
    values = plant_values({'ground_period': 20.0})
    table = build_table_parameters(values)
    floor = build_floor(values, table)
    again = build_floor(values, table)
    np.testing.assert_array_equal(floor.acceleration, again.acceleration)
    g = sensing_matrix(table.kinematics)
    modal_velocity = floor.velocity @ g.T
    # heave: the single mount's ground (same seed) plus the mean of the incoherent parts
    common = band_limited_random(20.0, 30e-6, seed=0)
    heave_rest = modal_velocity[:, 0] - common.velocity
    assert np.std(heave_rest) == pytest.approx(3e-6 / 2.0, rel=0.1)
    assert np.std(modal_velocity[:, 1]) == pytest.approx(2e-5, rel=0.1)
    assert np.std(modal_velocity[:, 2]) == pytest.approx(2e-5, rel=0.15)
    # the parts are independent: the floor's pitch and roll hardly correlate
    c = np.corrcoef(modal_velocity[:, 1], modal_velocity[:, 2])[0, 1]
    assert abs(c) < 0.05
    zero = build_floor({**values, 'ground_kind': 'none'}, table)
    assert not np.any(zero.acceleration)


def test_bad_table_parameters_are_refused_in_one_line(table1):
    with pytest.raises(ParameterError) as info:
        TableParameters(table1, cog_x=0.4, cog_y=0.1)
    message = str(info.value)
    assert '\n' not in message
    assert 'table_cog_x = 0.4 m' in message and 'must be < 1, got 1.09' in message
    with pytest.raises(ParameterError, match=r'table_inertia_roll must be > 0 kg m\^2, got -1'):
        TableParameters(table1, inertia_roll=-1.0)
    with pytest.raises(ParameterError, match=r'atmospheric_pressure must be in \[0, static'):
        TableParameters(table1, atmospheric_pressure=4e5)
    with pytest.raises(ParameterError, match="'table_mount_x' must be >= 0.001 m"):
        plant_values({'table_mount_x': 0.0})


def test_the_table_plant_state_round_trips():
    # Stateful: set_state(get_state()) restores the top and the four valves exactly
    values = plant_values(
        {'ground_period': 5.0, 'payload_accel_noise': 0.0, 'base_accel_noise': 0.0}
    )
    plant = build_table(values)
    commands = [2.6, 2.4, 2.5, 2.55]
    for _ in range(200):
        plant.advance(commands)
    state, index = plant.get_state(), plant.index
    assert len(state) == 6 + 4 * len(plant.actuators[0].get_state())

    def run() -> list[float]:
        out = []
        for _ in range(50):
            out.extend(m.payload_accel for m in plant.measure())
            plant.advance(commands)
        return out

    first = run()
    plant.set_state(state)
    plant.index = index
    assert run() == first
