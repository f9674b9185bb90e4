"""Rigid-top kinematics: heave/pitch/roll from four mounts, and the warp left over."""

from __future__ import annotations

import numpy as np
import pytest

from pneutdc_common.errors import ParameterError
from pneutdc_common.rigid import (
    kinematic_matrix,
    mount_positions,
    sensing_matrix,
    warp_combination,
    warp_pattern,
)


@pytest.mark.parametrize('origin', [(0.0, 0.0), (0.08, -0.05)])
def test_sensing_recovers_a_rigid_motion_and_ignores_the_warp(origin):
    e = kinematic_matrix(mount_positions(0.5, 0.35), origin)
    g = sensing_matrix(e)
    np.testing.assert_allclose(g @ e, np.eye(3), atol=1e-14)
    q = np.array([1e-6, 2e-6, -3e-6])
    w = warp_pattern(e)
    np.testing.assert_allclose(g @ (e @ q + 5e-6 * w), q, atol=1e-20)
    # the warp is what no motion produces: orthogonal to every column of E
    np.testing.assert_allclose(e.T @ w, 0.0, atol=1e-14)
    assert warp_combination(e) @ (e @ q + 5e-6 * w) == pytest.approx(5e-6, rel=1e-12)


def test_the_rectangle_warps_plus_minus_minus_plus_and_the_origin_does_not_matter():
    pos = mount_positions(0.5, 0.35)
    assert warp_pattern(kinematic_matrix(pos)).tolist() == [1.0, -1.0, -1.0, 1.0]
    np.testing.assert_allclose(
        warp_pattern(kinematic_matrix(pos, (0.1, 0.2))), [1.0, -1.0, -1.0, 1.0], atol=1e-14
    )
    assert warp_combination(kinematic_matrix(pos)).tolist() == [0.25, -0.25, -0.25, 0.25]


def test_mounts_on_one_line_and_bad_spacings_are_refused():
    with pytest.raises(ParameterError, match='lie on one line'):
        kinematic_matrix(np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]]))
    with pytest.raises(ParameterError, match=r'mount half spacing x must be > 0 m, got 0.0'):
        mount_positions(0.0, 0.35)
