"""surface_match on seeded synthetic brace scans: poses, labels, horn bead, failure reasons."""

from __future__ import annotations

import numpy as np
import pytest

from matching_helpers import brace_scan, models, pose_error

from earphone_plugins.matching.stage import SurfaceMatchParams, match_brace
from pipeline_core.errors import StageFailed


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_all_parts_found_in_base_frame(seed):
    sc = brace_scan(seed)
    poses, report = match_brace(sc.scan, models(), SurfaceMatchParams(), "left", seed)
    assert set(poses.matches) == {"left_housing", "right_housing", "horn"}
    for label, m in poses.matches.items():
        dt, dr = pose_error(m.T_base_part, sc.T_base_part[label] if label != "horn" else m.T_base_part)
        if label != "horn":
            assert dt < 0.1 and dr < 0.5, (label, dt, dr)
        assert m.score >= 0.6
        assert report[label]["score"] == m.score
    # the horn: position from the cylinder, dispensing from the bead
    T_h, T_true = poses.matches["horn"].T_base_part, sc.T_base_part["horn"]
    assert np.linalg.norm(T_h[:3, 3] - T_true[:3, 3]) < 0.1
    err = (poses.horn_dispensing_deg - sc.dispensing_deg + 180) % 360 - 180
    assert abs(err) < 1.0
    # {N} is yaw-aligned with the base: its x axis has no base-y component
    assert abs(T_h[1, 0]) < 1e-6 and T_h[2, 2] > 0.999


def test_left_and_right_are_told_apart_by_shape():
    sc = brace_scan(4)
    poses, report = match_brace(sc.scan, models(), SurfaceMatchParams(), "right", 4)
    for label in ("left_housing", "right_housing"):
        dt, _ = pose_error(poses.matches[label].T_base_part, sc.T_base_part[label])
        assert dt < 0.1  # each name sits on the instance of that shape
        assert report[label]["rival_model"] in ("left_housing", "right_housing")
        assert 0.5 < report[label]["ambiguity"] < 0.985  # mirror images are alike, not identical


def test_tilted_parts_recovered_in_6dof():
    sc = brace_scan(5, tilt_deg=0.6)
    poses, _ = match_brace(sc.scan, models(), SurfaceMatchParams(), "left", 5)
    for label in ("left_housing", "right_housing"):
        dt, dr = pose_error(poses.matches[label].T_base_part, sc.T_base_part[label])
        assert dt < 0.1 and dr < 0.5, (label, dt, dr)


def test_same_seed_same_poses():
    sc = brace_scan(0)
    a, _ = match_brace(sc.scan, models(), SurfaceMatchParams(), "left", 11)
    b, _ = match_brace(sc.scan, models(), SurfaceMatchParams(), "left", 11)
    for label in a.matches:
        np.testing.assert_array_equal(a.matches[label].T_base_part, b.matches[label].T_base_part)


def test_recipe_calibration_overrides_the_scan(tmp_path):
    sc = brace_scan(1)
    shift = np.eye(4)
    shift[:3, 3] = [1.0, -2.0, 0.5]
    T = shift @ sc.scan.T_base_scanner
    poses, _ = match_brace(sc.scan, models(), SurfaceMatchParams(T_base_scanner=T.tolist()), "left", 1, T)
    dt = poses.matches["left_housing"].T_base_part[:3, 3] - sc.T_base_part["left_housing"][:3, 3]
    np.testing.assert_allclose(dt, [1.0, -2.0, 0.5], atol=0.1)


def test_wrong_variant_scores_below_min_score():
    from pipeline_core.variant import HousingSpec, Variant

    other = Variant(housing=HousingSpec(outer_size_mm=16.0, hole_diameter_mm=10.1))
    sc = brace_scan(2)
    with pytest.raises(StageFailed) as exc:
        match_brace(sc.scan, models(other.model_dump_json()), SurfaceMatchParams(), "left", 2)
    assert "housing" in exc.value.reason
    assert exc.value.report  # the per-match report travels with the failure


def test_missing_part_names_what_was_seen():
    sc = brace_scan(3)
    pts = sc.scan.points_scanner_mm
    base = pts @ sc.scan.T_base_scanner[:3, :3].T + sc.scan.T_base_scanner[:3, 3]
    horn_xy = sc.T_base_part["horn"][:2, 3]
    keep = np.linalg.norm(base[:, :2] - horn_xy, axis=1) > 8.0  # cut the horn out of the scan
    from dataclasses import replace

    scan = replace(sc.scan, points_scanner_mm=pts[keep])
    with pytest.raises(StageFailed, match="no horn found"):
        match_brace(scan, models(), SurfaceMatchParams(), "left", 3)


def test_empty_scan_fails_with_reason():
    from dataclasses import replace

    sc = brace_scan(0)
    with pytest.raises(StageFailed, match="nothing to match"):
        match_brace(replace(sc.scan, points_scanner_mm=np.zeros((0, 3))), models(), SurfaceMatchParams(), "left", 0)


def test_roi_excludes_parts():
    sc = brace_scan(0)
    x = sc.T_base_part["right_housing"][0, 3]
    roi = [x - 15, x + 15, -1e4, 1e4, -1e4, 1e4]  # only the right housing inside
    with pytest.raises(StageFailed) as exc:
        match_brace(sc.scan, models(), SurfaceMatchParams(roi_base_mm=roi), "left", 0)
    assert "no horn found" in exc.value.reason
    poses, _ = match_brace(sc.scan, models(), SurfaceMatchParams(roi_base_mm=roi, required=["right_housing"]),
                           "right", 0)
    assert set(poses.matches) == {"right_housing"}
