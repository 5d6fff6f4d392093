"""surface_match on a line brace: a horn in each of two nests (horn_left / horn_right with their own bead
angles), and empty slots (a missing housing or horn) that the recipe allows or requires."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest
from matching_helpers import TEST_SCAN, brace_scan, models
from pydantic import ValidationError

from earphone_plugins.matching.horn import gripper_rotation_deg
from earphone_plugins.matching.stage import SurfaceMatchParams, match_brace
from earphone_plugins.matching.synthetic import TWO_NESTS_BASE_MM, synthetic_brace_scan
from pipeline_core.errors import StageFailed
from pipeline_core.variant import Variant

NESTS = {k: list(v) for k, v in TWO_NESTS_BASE_MM.items()}
HORNS = ("horn_left", "horn_right")


@lru_cache(maxsize=8)
def line_scan(seed: int, absent: tuple[str, ...] = ()):
    return synthetic_brace_scan(Variant(), seed, nests_base_mm=TWO_NESTS_BASE_MM, absent=absent, **TEST_SCAN)


def _bead_err(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


@pytest.mark.parametrize("seed", [0, 1])
def test_two_horns_are_named_by_their_nest_with_their_own_beads(seed):
    sc = line_scan(seed)
    poses, report = match_brace(sc.scan, models(), SurfaceMatchParams(horn_nests_base_mm=NESTS), "left", seed)
    assert set(poses.matches) == {"left_housing", "right_housing", *HORNS}
    assert poses.horn_dispensing_deg is None and poses.gripper_rotation_deg is None  # per horn, in its meta
    for label in HORNS:
        m, T_true = poses.matches[label], sc.T_base_part[label]
        assert np.linalg.norm(m.T_base_part[:3, 3] - T_true[:3, 3]) < 0.1  # as today's one-horn test
        assert _bead_err(m.meta["bead_deg"], sc.bead_deg[label]) < 1.0
        assert m.meta["nest"] == label.removeprefix("horn_") and m.meta["bead_found"] is True
        assert abs(m.T_base_part[1, 0]) < 1e-6  # {N} yaw-aligned with the base, as for the one horn
        side = m.meta["nest"]  # each horn goes into the housing of its side
        want = gripper_rotation_deg(poses.matches[f"{side}_housing"].T_base_part, side, m.meta["bead_deg"])
        assert m.meta["gripper_rotation_deg"] == pytest.approx(want)
        assert report[label]["bead_deg"] == m.meta["bead_deg"] and report[label]["score"] >= 0.9
    assert abs(sc.bead_deg["horn_left"] - sc.bead_deg["horn_right"]) > 1.0  # the scene's beads differ
    assert "absent" not in report and "failure" not in report


def test_without_nest_positions_the_smaller_x_is_the_left_nest():
    sc = line_scan(0)
    by_nest, _ = match_brace(sc.scan, models(), SurfaceMatchParams(horn_nests_base_mm=NESTS), "left", 0)
    by_x, _ = match_brace(sc.scan, models(), SurfaceMatchParams(horn_count=2), "left", 0)
    for label in HORNS:
        np.testing.assert_allclose(by_x.matches[label].T_base_part, by_nest.matches[label].T_base_part)


def test_one_nest_keeps_horn_and_gives_its_bead_in_meta():
    sc = brace_scan(0)
    poses, _ = match_brace(sc.scan, models(), SurfaceMatchParams(), "left", 0)
    assert "horn" in poses.matches and not set(HORNS) & set(poses.matches)
    assert poses.matches["horn"].meta["bead_deg"] == poses.horn_dispensing_deg
    assert poses.gripper_rotation_deg == poses.matches["horn"].meta["gripper_rotation_deg"]


def test_a_missing_housing_is_left_out_with_its_reason_or_fails_when_required():
    sc = line_scan(2, ("left_housing",))
    p = SurfaceMatchParams(horn_nests_base_mm=NESTS, optional=["left_housing", "right_housing"])
    poses, report = match_brace(sc.scan, models(), p, "left", 2)
    assert set(poses.matches) == {"right_housing", *HORNS}
    rec = report["left_housing"]
    assert rec["found"] is False and "no left_housing found" in rec["reason"]
    assert "1 of 2 instances" in rec["reason"]
    # the best candidate is the right housing's instance seen as a left one: scored, and named
    assert 0.5 < rec["best_score"] < report["right_housing"]["score"]
    assert f"{rec['best_score']:.3f}" in rec["reason"] and "right_housing instance" in rec["reason"]
    assert report["absent"] == ["left_housing"] and "score" not in rec  # not a match: the metric ignores it
    dt = np.linalg.norm(poses.matches["right_housing"].T_base_part[:3, 3] - sc.T_base_part["right_housing"][:3, 3])
    assert dt < 0.1
    with pytest.raises(StageFailed, match="no left_housing found") as exc:
        match_brace(sc.scan, models(), SurfaceMatchParams(horn_nests_base_mm=NESTS), "left", 2)
    assert exc.value.report["failure"] and "horn_left" in exc.value.report  # the rest is still reported


def test_an_empty_nest_is_left_out_or_fails_when_required():
    sc = line_scan(3, ("horn_right",))
    p = SurfaceMatchParams(horn_nests_base_mm=NESTS, optional=["horn_right"])
    poses, report = match_brace(sc.scan, models(), p, "right", 3)
    assert set(poses.matches) == {"left_housing", "right_housing", "horn_left"}
    assert report["horn_right"]["found"] is False and "no horn_right found" in report["horn_right"]["reason"]
    assert _bead_err(poses.matches["horn_left"].meta["bead_deg"], sc.bead_deg["horn_left"]) < 1.0
    with pytest.raises(StageFailed, match="no horn_right found"):
        match_brace(sc.scan, models(), p.model_copy(update={"optional": []}), "right", 3)


def test_a_horn_in_no_nest_is_not_named():
    sc = line_scan(0)
    far = {"left": NESTS["left"], "right": [NESTS["right"][0] + 30.0, NESTS["right"][1]]}
    p = SurfaceMatchParams(horn_nests_base_mm=far, optional=["horn_right"])
    poses, report = match_brace(sc.scan, models(), p, "left", 0)
    assert "horn_right" not in poses.matches and "horn_left" in poses.matches
    assert "lies in no nest" in report["horn_right"]["reason"] and report["horn_notes"]


@pytest.mark.parametrize("kw, msg", [
    ({"horn_nests_base_mm": NESTS, "optional": ["horn"]}, "did you mean horn_left/horn_right"),
    ({"required": ["horn_left"]}, "not a part of this cell"),
    ({"horn_nests_base_mm": {"left": [1, 2]}}, "expected both nests"),
    ({"horn_nests_base_mm": NESTS, "horn_count": 1}, "contradicts"),
    ({"required": ["left_housing"], "optional": ["left_housing"]}, "both list"),
])
def test_nest_params_are_checked(kw, msg):
    with pytest.raises(ValidationError, match=msg):
        SurfaceMatchParams(**kw)


def test_two_nests_in_the_simulated_cell():
    """The sim's two-nest dispenser (horns against their nests' walls): both horns named, beads as the truth."""
    pytest.importorskip("earphone_plugins.sim")
    from earphone_plugins.sim.laser import SimLaser
    from earphone_plugins.sim.params import SimLaserParams, SimUR5Params
    from earphone_plugins.sim.world import SimWorld

    nests_B = {"left": (-16.0, 20.0), "right": (16.0, 20.0)}
    up = SimUR5Params(scene={"perturb_xy_mm": 1.0, "perturb_yaw_deg": 2.0, "horn_nests_mm": nests_B})
    world = SimWorld(up, Variant(), 5)
    try:
        scan = SimLaser(SimLaserParams(), world).scan()
        truth = world.truth()
    finally:
        world.close()
    nests = {k: [450.0 + x, y] for k, (x, y) in nests_B.items()}  # brace origin (450, 0), yaw 0
    poses, _ = match_brace(scan, models(), SurfaceMatchParams(horn_nests_base_mm=nests), "left", 5,
                           truth["T_base_scanner_true_mm"])
    assert set(poses.matches) == {"left_housing", "right_housing", *HORNS}
    for label in HORNS:
        h = truth["horns"][label]
        assert np.linalg.norm(poses.matches[label].T_base_part[:3, 3] - h["T_base_horn_mm"][:3, 3]) < 0.1
        assert _bead_err(poses.matches[label].meta["bead_deg"], h["dispensing_deg_base"]) < 1.0
