"""Side rule and horn frame conventions (requirement III-A-2), as the executor consumes them."""

from __future__ import annotations

import numpy as np
import pytest

from earphone_plugins.matching.horn import base_aligned_horn, dispensing_target_deg, gripper_rotation_deg, wrap_deg
from earphone_plugins.matching.register import rot_z


def T_yaw(deg: float, xyz=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rot_z(np.deg2rad(deg))
    T[:3, 3] = xyz
    return T


@pytest.mark.parametrize("a,expected", [(190.0, -170.0), (-180.0, 180.0), (540.0, 180.0), (-10.0, -10.0)])
def test_wrap_deg(a, expected):
    assert wrap_deg(a) == pytest.approx(expected)


def test_bead_faces_away_from_the_tab():
    # left housing: tab at +x_H, so the bead must face -x_H; right housing (mirror): +x_H
    assert dispensing_target_deg(T_yaw(0.0), "left") == pytest.approx(180.0)
    assert dispensing_target_deg(T_yaw(0.0), "right") == pytest.approx(0.0)
    assert dispensing_target_deg(T_yaw(30.0), "left") == pytest.approx(-150.0)
    assert dispensing_target_deg(T_yaw(30.0), "right") == pytest.approx(30.0)


@pytest.mark.parametrize("side", ["left", "right"])
@pytest.mark.parametrize("housing_yaw,bead_deg", [(0.0, 10.0), (75.0, -120.0), (-160.0, 170.0)])
def test_rotation_brings_bead_to_the_side(side, housing_yaw, bead_deg):
    T_h = T_yaw(housing_yaw)
    rot = gripper_rotation_deg(T_h, side, bead_deg)
    assert -180.0 < rot <= 180.0
    bead_after = np.deg2rad(bead_deg + rot)
    d_base = np.array([np.cos(bead_after), np.sin(bead_after), 0.0])
    d_H = T_h[:3, :3].T @ d_base
    sign = 1.0 if side == "left" else -1.0
    np.testing.assert_allclose(d_H, [-sign, 0.0, 0.0], atol=1e-9)


def test_base_aligned_horn_keeps_the_axis_and_reads_the_bead():
    T_bead = T_yaw(70.0, (400.0, -100.0, 15.0))
    T, angle = base_aligned_horn(T_bead)
    assert angle == pytest.approx(70.0)
    np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], T_bead[:3, 3])
    # a tilted horn: {N} z stays the horn axis, x is base x projected onto the rim plane
    from scipy.spatial.transform import Rotation

    T_tilt = T_bead.copy()
    T_tilt[:3, :3] = Rotation.from_euler("xyz", [2.0, -1.5, 70.0], degrees=True).as_matrix()
    T2, angle2 = base_aligned_horn(T_tilt)
    np.testing.assert_allclose(T2[:3, 2], T_tilt[:3, 2], atol=1e-12)
    assert abs(T2[:3, 0] @ np.cross(T2[:3, 2], [1.0, 0.0, 0.0])) < 1e-12  # x in span(base x, axis)
    assert angle2 == pytest.approx(70.0, abs=0.1)


def test_executor_fallback_agrees_with_matcher():
    """The six_phase executor computes the rotation itself when the matcher gives none (the side rule of its
    brace plan); with our yaw-aligned horn frame both give the same answer."""
    brace = pytest.importorskip("earphone_plugins.assembly.brace")

    T_h = T_yaw(40.0, (420.0, -120.0, 21.0))
    T_n, bead = base_aligned_horn(T_yaw(-65.0, (478.0, -118.0, 15.0)))
    for side in ("left", "right"):
        theirs = brace.side_rule_turn_deg(bead, side, T_h, T_n, None)
        assert theirs == pytest.approx(gripper_rotation_deg(T_h, side, bead), abs=1e-9)
