"""The stream of braces in MuJoCo: two horn nests, the conveyor's exchange and arrival (per-brace seeded
draws, replayable from any brace), moving collision boxes, refilled horns, sim time, per-brace faults."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError
from sim_helpers import QUIET_FT, TOOL_DOWN_RV, make_cell, over_housing, pick_horn, push_down

from earphone_plugins.sim.params import SimUR5Params
from pipeline_core.errors import UserInputError

NESTS = {"left": (-16.0, 20.0), "right": (16.0, 20.0)}
STREAM = {"horn_nests_mm": NESTS, "perturb_xy_mm": 0.5, "perturb_yaw_deg": 2.0}


def _pick(world, robot, label: str) -> None:
    hp = world.truth()["horns"][label]["T_base_horn_mm"][:3, 3] / 1000.0
    assert robot.moveL([*(hp + [0, 0, 0.02]), *TOOL_DOWN_RV], 1.0, 3.0)
    assert robot.moveL([*hp, *TOOL_DOWN_RV], 0.05, 0.5)
    robot.setStandardDigitalOut(0, True)
    assert robot.moveL([*(hp + [0, 0, 0.02]), *TOOL_DOWN_RV], 0.1, 0.5)


def _housings(world) -> dict:
    return {s: T.copy() for s, T in world.truth()["T_base_housing_mm"].items()}


def _beads(world) -> dict:
    return {h: v["dispensing_deg_in_horn"] for h, v in world.truth()["horns"].items()}


def test_two_horns_sit_in_their_nests_with_their_own_beads_and_each_is_graspable():
    world, robot, _ = make_cell(seed=4, scene=STREAM)
    horns = world.truth()["horns"]
    assert set(horns) == {"horn_left", "horn_right"} and "T_base_horn_mm" not in world.truth()
    for side, (x, y) in NESTS.items():
        T = horns[f"horn_{side}"]["T_base_horn_mm"]
        assert T[:3, 3] == pytest.approx([450.0 + x, y, 0.0], abs=1e-3)  # brace origin (450, 0, 0) + nest
    assert horns["horn_left"]["dispensing_deg_in_horn"] != horns["horn_right"]["dispensing_deg_in_horn"]
    # the scanner sees each horn with its own bead: the bead's highest points lie at that horn's angle
    meshes = dict(world.scene_meshes_mm())
    for label, h in horns.items():
        v = meshes[label].vertices_mm
        top = v[v[:, 2] > world.variant.horn.height_mm + 0.05]
        d = top[:, :2].mean(axis=0) - h["T_base_horn_mm"][:2, 3]
        got = math.degrees(math.atan2(d[1], d[0])) % 360.0
        assert abs((got - h["dispensing_deg_in_horn"] + 180) % 360 - 180) < 1.0
    for label in ("horn_right", "horn_left"):  # whichever is under the gripper is the one gripped
        _pick(world, robot, label)
        assert world.grasped_horn == label and world.truth()["horns"][label]["grasped"]
        assert world.truth()["horns"][label]["T_base_horn_mm"][2, 3] > 15.0  # lifted with the gripper
        other = "horn_left" if label == "horn_right" else "horn_right"
        assert world.truth()["horns"][other]["T_base_horn_mm"][2, 3] < 1.0
        robot.setStandardDigitalOut(0, False)
        assert not world.grasped


def test_the_scan_covers_both_nests_first():
    """The scanner (origin at {B} y = 36, travel towards -y) sees the top of both horns, before the housings."""
    from earphone_plugins.sim.cell import make_cell as make_full_cell

    c = make_full_cell(seed=2, robot={"scene": STREAM}, laser={"profile_pitch_mm": 0.5, "n_px": 1024,
                                                    "resolution_x_mm": 0.098, "dropout_prob": 0.0})
    scan = c.line_scanner.scan()
    T = c.world.T_base_scanner_true_mm()
    pts = scan.points_scanner_mm @ T[:3, :3].T + T[:3, 3]
    h_top = c.world.variant.horn.height_mm
    for label, h in c.world.truth()["horns"].items():
        xy = h["T_base_horn_mm"][:2, 3]
        on_top = (np.linalg.norm(pts[:, :2] - xy, axis=1) < 3.0) & (np.abs(pts[:, 2] - h_top) < 0.2)
        assert on_top.sum() > 50, label
        assert c.world.scene.scanner_origin_mm[1] > xy[1] > max(T_h[1, 3] for T_h in
                                                          c.world.truth()["T_base_housing_mm"].values())


def test_arrive_lays_out_brace_k_as_a_world_started_at_k():
    world, robot, _ = make_cell(seed=7, scene=STREAM)
    first = _housings(world), _beads(world)
    world.begin_exchange()
    assert world.truth()["exchanging"] and world.truth()["T_base_housing_mm"] == {}
    assert [n for n, _ in world.scene_meshes_mm() if n.startswith("housing")] == []  # the brace has left
    beads_1 = _beads(world)  # refilled at the exchange: the next brace's horns
    world.arrive(1, 0.2)
    world.begin_exchange()
    world.arrive(2, 0.2)
    assert world.brace_index == 2
    replay, _, _ = make_cell(seed=7, first_brace=2, scene=STREAM)
    for side, T in _housings(world).items():
        np.testing.assert_allclose(T, _housings(replay)[side], atol=1e-9)
    assert _beads(world) == _beads(replay)
    again, _, _ = make_cell(seed=7, first_brace=1, scene=STREAM)
    assert _beads(again) == beads_1
    # every brace is its own draw
    assert not np.allclose(first[0]["left"], _housings(world)["left"])
    assert first[1] != beads_1 != _beads(world)
    # the one-nest cell keeps its keys and names
    single, _, _ = make_cell(seed=7)
    assert single.horn_labels == ("horn",) and "T_base_horn_mm" in single.truth()


def test_the_collision_boxes_move_with_the_housing_and_the_horn_goes_into_the_new_hole():
    world, robot, ft = make_cell(seed=5, ft=QUIET_FT, scene={"perturb_xy_mm": 3.0, "perturb_yaw_deg": 10.0})
    before = world.truth()["T_base_housing_mm"]["left"][:3, 3].copy()
    world.begin_exchange()
    world.arrive(1, 0.0)
    now = world.truth()["T_base_housing_mm"]["left"]
    assert np.linalg.norm(now[:2, 3] - before[:2]) > 1.0  # further than the clearance: the old hole is wrong
    m, d = world.model, world.data
    b = world._mj.mj_name2id(m, world._mj.mjtObj.mjOBJ_BODY, "housing_left")
    np.testing.assert_allclose(d.xpos[b] * 1000.0, now[:3, 3], atol=1e-6)  # the body (its boxes) is there
    pick_horn(world, robot)
    c = over_housing(world, robot, "left")
    ft.bias()
    push_down(robot, ft, 20.0, 1.5)
    depth_mm = (c[2] - robot.getActualTCPPose()[2]) * 1000.0
    assert depth_mm == pytest.approx(world.variant.housing.hole_depth_mm, abs=0.05)  # seated in the new hole
    assert not robot.isProtectiveStopped()


def test_the_exchange_refills_the_nests_with_new_horns_at_rest():
    world, robot, _ = make_cell(seed=3, scene=STREAM)
    _pick(world, robot, "horn_left")
    beads = _beads(world)
    world.begin_exchange()  # a horn still held is dropped and replaced
    assert not world.grasped and world.grasped_horn is None
    truth = world.truth()
    for side, (x, y) in NESTS.items():
        h = truth["horns"][f"horn_{side}"]
        assert h["T_base_horn_mm"][:3, 3] == pytest.approx([450.0 + x, y, 0.0], abs=1e-6)
        np.testing.assert_allclose(h["T_base_horn_mm"][:3, :3], np.eye(3), atol=1e-9)
    assert all(beads[h] != _beads(world)[h] for h in beads)
    qvel = world.data.qvel[[world.stream._horn_vadr[h] + i for h in world.horn_labels for i in range(6)]]
    assert np.all(qvel == 0.0)
    # the visual bead geom turned with the draw (the render shows the new horn)
    g, pos0, _, bead0 = world.stream._bead_geom["horn_left"]
    a = math.radians(_beads(world)["horn_left"] - bead0)
    assert world.model.geom_pos[g][:2] == pytest.approx(
        [pos0[0] * math.cos(a) - pos0[1] * math.sin(a), pos0[0] * math.sin(a) + pos0[1] * math.cos(a)])
    world.advance_idle(0.3)  # they stay in their nests
    assert world.truth()["horns"]["horn_right"]["T_base_horn_mm"][2, 3] == pytest.approx(0.0, abs=0.05)


def test_sim_time_passes_by_exchange_s_minus_what_the_robot_used():
    world, robot, _ = make_cell(seed=1)
    world.begin_exchange()
    t0 = world.time_s
    pose = robot.getActualTCPPose()
    assert robot.moveL([pose[0], pose[1], pose[2] + 0.02, *pose[3:]], 0.1, 0.5)  # the robot works meanwhile
    used = world.time_s - t0
    assert 0.1 < used < 1.0
    waited = world.arrive(1, 1.0)
    assert waited == pytest.approx(1.0 - used, abs=1e-9)
    assert world.time_s - t0 == pytest.approx(1.0, abs=world.p.control_period_s + 1e-9)
    assert world.arrive(1, 1.0) == 0.0  # already there
    world.begin_exchange()
    t1 = world.time_s
    assert robot.moveL([pose[0], pose[1], pose[2], *pose[3:]], 0.1, 0.5)
    used = world.time_s - t1
    assert world.arrive(2, used / 2) == 0.0 and world.time_s == pytest.approx(t1 + used)  # the robot took longer


def test_a_missing_housing_is_absent_from_scene_truth_and_physics():
    world, robot, _ = make_cell(seed=2, ft=QUIET_FT, scene={"brace_faults": [{"brace": 1, "missing_housing": "left"}]})
    where = world.truth()["T_base_housing_mm"]["left"][:3, 3] / 1000.0
    world.begin_exchange()
    world.arrive(1, 0.0)
    truth = world.truth()
    assert set(truth["T_base_housing_mm"]) == {"right"}
    assert "housing_left" not in dict(world.scene_meshes_mm()) and "housing_right" in dict(world.scene_meshes_mm())
    assert world.housings_mm(1).keys() == {"right"} and world.housings_mm(0).keys() == {"left", "right"}
    m = world.model
    b = world._mj.mj_name2id(m, world._mj.mjtObj.mjOBJ_BODY, "housing_left")
    g0, n = m.body_geomadr[b], m.body_geomnum[b]
    assert not m.geom_contype[g0:g0 + n].any() and not m.geom_conaffinity[g0:g0 + n].any()
    # physics: the held horn goes down through where the housing's block stood, onto the brace plate
    pick_horn(world, robot)
    target = where + [0.005, 0.0, -0.004]  # 5 mm off the hole's axis, 2 mm above the plate: inside the block
    assert robot.moveL([*(target + [0, 0, 0.02]), *TOOL_DOWN_RV], 0.5, 2.0)
    assert robot.moveL([*target, *TOOL_DOWN_RV], 0.02, 0.5)
    assert not robot.isProtectiveStopped()
    assert robot.getActualTCPPose()[2] == pytest.approx(target[2], abs=2e-4)
    names = {m.geom(int(gid)).name for c in world.data.contact[:world.data.ncon] for gid in c.geom}
    assert not any(n.startswith("housing_left") for n in names)
    world.begin_exchange()
    world.arrive(2, 0.0)  # the next brace has both again
    assert set(world.truth()["T_base_housing_mm"]) == {"left", "right"}
    assert m.geom_contype[g0:g0 + n].any()


def test_a_blocked_hole_of_one_brace_gets_its_plug_only_then():
    v_depth = 3.0
    world, _, _ = make_cell(seed=2, scene={"brace_faults": [{"brace": 1, "hole_blocked": {"right": 1.0}}]})
    mj, m, d = world._mj, world.model, world.data
    b = mj.mj_name2id(m, mj.mjtObj.mjOBJ_BODY, "jam_right")
    g = m.body_geomadr[b]
    assert mj.mj_name2id(m, mj.mjtObj.mjOBJ_BODY, "jam_left") == -1
    assert d.xpos[b][2] < -10 and m.geom_contype[g] == 0  # brace 0: parked
    world.begin_exchange()
    world.arrive(1, 0.0)
    T_h = world.truth()["T_base_housing_mm"]["right"]
    plug_top_mm = (d.xpos[b] + d.xmat[b].reshape(3, 3)[:, 2] * m.geom_size[g][1]) * 1000.0
    below = T_h[:3, :3].T @ (plug_top_mm - T_h[:3, 3])
    assert below == pytest.approx([0.0, 0.0, -1.0], abs=1e-6)  # the plug's top 1 mm below the opening
    assert m.geom_size[g][1] * 2000.0 == pytest.approx(v_depth - 1.0)  # down to the hole's floor
    assert m.geom_contype[g] == 1
    world.begin_exchange()
    world.arrive(2, 0.0)
    assert d.xpos[b][2] < -10 and m.geom_contype[g] == 0


@pytest.mark.parametrize("params, message", [
    ({"brace_faults": [{"brace": 1}]}, "name a fault"),
    ({"brace_faults": [{"brace": 1, "missing_housing": "left"}, {"brace": 1, "hole_blocked": {"right": 1}}]},
     "brace 1 is listed twice"),
    ({"brace_faults": [{"brace": 1, "missing_housing": "left", "hole_blocked": {"left": 1}}]},
     "on the missing housing"),
    ({"brace_faults": [{"brace": 1, "hole_blocked": {"left": -1}}]}, "depth >= 0"),
    ({"brace_faults": [{"brace": -1, "missing_housing": "left"}]}, "greater than or equal to 0"),
    ({"brace_faults": [{"brace": 1, "missing_housing": "middle"}]}, "'left' or 'right'"),
    ({"horn_nests_mm": {"left": (0, 20)}}, "expected both nests"),
])
def test_bad_stream_params_say_what_is_expected(params, message):
    with pytest.raises(ValidationError, match=message):
        SimUR5Params(scene=params)


def test_a_scene_key_beside_the_robots_is_refused_with_its_place():
    """A recipe that still writes the world's scene beside the robot's keys (schema 2) is refused at its line
    with each key's place under ``scene:`` (the migration table's sim_ur5 entry)."""
    from pipeline_core.errors import RecipeError
    from pipeline_core.plugins import get_plugins
    from pipeline_core.recipe import load_recipe

    left = Path(__file__).resolve().parents[1] / "recipes" / "left_housing.yaml"
    with pytest.raises(RecipeError) as ei:
        load_recipe(left, get_plugins().registry, ["cell.robot.params.housing_pose=pose1",
                                                   "cell.robot.params.perturb_xy_mm=0.5"], check_files=False)
    got = [str(i) for i in ei.value.issues]
    for key in ("housing_pose", "perturb_xy_mm"):
        assert any(f"'{key}' moved to 'scene.{key}': write it as cell.robot.params.scene.{key}" in g
                   for g in got), got
    assert SimUR5Params(scene={"housing_pose": "pose1"}).scene.housing_pose == "pose1"


def test_overlapping_nests_are_refused_by_name():
    with pytest.raises(UserInputError, match=r"horn_nests_mm: the nests .* overlap"):
        make_cell(scene={"horn_nests_mm": {"left": (-4.0, 20.0), "right": (4.0, 20.0)}})


def test_the_migration_table_moves_every_scene_key():
    from earphone_plugins.sim.params import SimSceneParams
    from pipeline_core.migrations import moved_keys

    assert moved_keys("sim_ur5") == {k: f"scene.{k}" for k in SimSceneParams.model_fields}
