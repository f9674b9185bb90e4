"""The table's control structures: modal sensing and actuation, gains, the cores."""

from __future__ import annotations

import numpy as np
import pytest

from pneutdc_common.errors import ParameterError
from pneutdc_common.paramspec import apply_overrides
from pneutdc_common.rigid import warp_pattern
from pneutdc_common.shared import SHARED_PARAMETERS
from pneutdc_controller.config import TDC_PARAMETERS, tdc_config
from pneutdc_controller.estimator import EstimatorConfig, StateEstimator
from pneutdc_controller.modal import (
    TABLE_CONTROLLER_PARAMETERS,
    ModalController,
    ModalDecomposition,
    PerMountController,
    TableModel,
    modal_tdc_configs,
    per_mount_tdc_config,
)
from pneutdc_controller.tdc import TdcConfig, TimeDelayController


def _values(**over):
    return apply_overrides('table_controller', TABLE_CONTROLLER_PARAMETERS, over)


def test_sensing_gives_the_cog_motion_and_ignores_the_warp():
    model = TableModel()
    dec = ModalDecomposition(model)
    q = [1e-3, -2e-3, 5e-4]  # heave of the CoG, pitch, roll accelerations
    mounts = model.kinematics @ q + 0.01 * warp_pattern(model.kinematics)
    np.testing.assert_allclose(dec.modal_accel(mounts.tolist()), q, atol=1e-15)
    assert dec.warp(mounts.tolist()) == pytest.approx(0.01, rel=1e-12)


def test_actuation_has_no_warp_and_makes_the_modal_input_diagonal():
    model = TableModel()
    dec = ModalDecomposition(model)
    t = model.actuation
    # E^T A T = diag(D): a modal pressure acts on its own mode only (about the CoG)
    forces = model.kinematics.T @ (model.piston_area * t)
    np.testing.assert_allclose(forces, np.diag(model.effective_areas), atol=1e-15)
    np.testing.assert_allclose(np.abs(t).max(axis=0), 1.0)
    for modal in ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [3.0, -2.0, 7.0]):
        chambers = dec.chamber_pressures(modal)
        assert dec.warp(chambers) == pytest.approx(0.0, abs=1e-12)
        np.testing.assert_allclose(dec.modal_pressure(chambers), modal, atol=1e-12)
    # the heave pattern is the static load pattern: a force through the CoG
    assert np.argmax(t[:, 0]) == 1 and np.argmin(t[:, 0]) == 2


def test_each_modal_gain_is_eq10_with_the_modal_mass_over_the_effective_area(table1):
    symmetric = TableModel(cog_x=0.0, cog_y=0.0)
    assert symmetric.gain_bounds[0] == pytest.approx(table1.mass_per_area, rel=1e-12)
    assert symmetric.effective_areas[0] == pytest.approx(4 * table1.piston_area, rel=1e-12)
    model = TableModel()
    base = TdcConfig()
    configs = modal_tdc_configs(model, base, _values())
    for j, cfg in enumerate(configs):
        assert cfg.gain == pytest.approx(model.gain_bounds[j], rel=1e-12)
        assert cfg.mass_per_area == pytest.approx(model.gain_bounds[j], rel=1e-12)
        assert cfg.reference_frequency == 0.5 and cfg.reference_damping == 1.0
    # a rotation trips at the same acceleration of its farthest mount as heave
    assert configs[1].divergence_accel * model.arms[1] == pytest.approx(base.divergence_accel)
    own = modal_tdc_configs(model, base, _values(gain_fraction=0.5, roll_reference_frequency=1.5))
    assert own[2].gain == pytest.approx(0.5 * model.gain_bounds[2])
    assert own[2].reference_frequency == 1.5 and own[0].reference_frequency == 0.5


def test_the_per_mount_gain_respects_the_lightest_mode_a_mount_sees():
    model = TableModel()
    e = model.kinematics
    mobility = e @ np.diag(1.0 / model.modal_masses) @ e.T
    eig = np.linalg.eigvalsh(mobility)
    assert eig[0] == pytest.approx(0.0, abs=1e-12)  # the warp: no mode, no mass
    assert model.lightest_mount_mass == pytest.approx(1.0 / eig[-1], rel=1e-12)
    cfg = per_mount_tdc_config(model, TdcConfig(), _values())
    assert cfg.gain == pytest.approx(model.lightest_mount_mass / model.piston_area)
    # the single mount's b = 35 000 is above 2 m_min / Ap: the pitch mode would go unstable
    with pytest.raises(ParameterError, match=r'TDC gain b must be in \(0, 2 m/Ap\) = \(0, 3'):
        per_mount_tdc_config(model, TdcConfig(), _values(per_mount_gain=35000.0))


def test_a_centre_of_gravity_outside_the_mounts_is_refused():
    with pytest.raises(ParameterError, match=r'\|cog_x\| / mount_x \+ \|cog_y\| / mount_y'):
        TableModel(cog_x=0.45, cog_y=0.1)
    with pytest.raises(ParameterError, match="'gain_fraction' must be <= 1.999"):
        _values(gain_fraction=2.0)


def _modal_controller(model=None):
    model = model or TableModel()
    tdc_values = apply_overrides('tdc', SHARED_PARAMETERS + TDC_PARAMETERS, {})
    configs = modal_tdc_configs(model, tdc_config(tdc_values), _values())
    return ModalController(
        ModalDecomposition(model),
        [StateEstimator(EstimatorConfig()) for _ in range(3)],
        [TimeDelayController(c) for c in configs],
    )


def test_a_fault_in_one_mode_trips_all_three():
    ctl = _modal_controller()
    ctl.enable(immediately=True)
    model = ctl.decomposition.model
    shake = (model.kinematics @ [0.0, 5.0, 0.0]).tolist()  # a violent pitch only
    for _ in range(200):
        out = ctl.step(shake, [0.0] * 4)
        if ctl.fault is not None:
            break
    assert ctl.fault is not None and ctl.fault.startswith('pitch: divergence')
    assert all(t.fault is not None for t in ctl.tdcs)
    assert out == [0.0, 0.0, 0.0, 0.0] and ctl.blends == [0.0] * 4
    ctl.enable()
    assert ctl.fault is None


def test_the_cores_are_stateful():
    ctl = _modal_controller()
    ctl.enable(immediately=True)
    rng = np.random.default_rng(0)
    for _ in range(100):
        ctl.step(rng.normal(0, 1e-3, 4).tolist(), rng.normal(0, 1.0, 4).tolist())
    state = ctl.get_state()
    inputs = [(rng.normal(0, 1e-3, 4).tolist(), rng.normal(0, 1.0, 4).tolist()) for _ in range(20)]
    first = [ctl.step(a, p) for a, p in inputs]
    ctl.set_state(state)
    assert [ctl.step(a, p) for a, p in inputs] == first
    per = PerMountController(
        [StateEstimator() for _ in range(4)], [TimeDelayController() for _ in range(4)]
    )
    assert len(per.get_state()) == 4 * (len(StateEstimator().get_state()) + 2)
    with pytest.raises(ParameterError, match='needs 4 estimators and 4 TDCs'):
        PerMountController([StateEstimator()], [TimeDelayController()])
