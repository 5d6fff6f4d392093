"""The executor's free moves: ruckig trajectories within the UR5's ratings (sampled at the control period,
checked by finite differences), fractions above the ratings refused, a blended pick and transfer in the
MuJoCo cell that passes its waypoints without stopping, and the brace's plan (horn assignment by the
smallest side-rule turns, the order by the shortest path, a missing housing)."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError
from scipy.spatial.transform import Rotation

from earphone_plugins.assembly.brace import plan_brace, side_rule_turn_deg
from earphone_plugins.assembly.params import SixPhaseParams
from earphone_plugins.assembly.trajectory import (
    UR5_RATED_SPEED_RAD_S,
    JointLimits,
    Waypoint,
    check_limits,
    plan,
)
from pipeline_core.artifacts import Match, PartPoses

pytest.importorskip("ruckig")


def _random_waypoints(rng, limits: JointLimits, n: int = 4) -> tuple[np.ndarray, list[Waypoint]]:
    q0 = rng.uniform(-2.0, 2.0, 6)
    wps = []
    for k in range(n):
        q = q0 + rng.uniform(-1.5, 1.5, 6)
        qd = np.zeros(6) if k == n - 1 else rng.uniform(-0.5, 0.5, 6) * limits.v
        wps.append(Waypoint(q, qd))
    return q0, wps


@pytest.mark.parametrize("rate_hz", [500, 125])
@pytest.mark.parametrize("fractions", [(1.0, 1.0, 1.0), (0.95, 0.5, 0.3)])
def test_a_sampled_trajectory_keeps_every_joint_within_its_speed_and_acceleration(rate_hz, fractions):
    dt = 1.0 / rate_hz
    limits = JointLimits.rated(*fractions)
    rng = np.random.default_rng(7)
    for _ in range(5):
        q0, wps = _random_waypoints(rng, limits)
        traj = plan(q0, wps, limits, dt)
        t, q, qd, _ = traj.sample(dt)
        # finite differences of the sampled positions, every joint
        v_fd = np.abs(np.diff(q, axis=0)) / dt
        a_fd = np.abs(np.diff(q, 2, axis=0)) / dt**2
        assert np.all(v_fd <= limits.v * (1 + 1e-6)), v_fd.max(axis=0)
        assert np.all(a_fd <= limits.a * (1 + 1e-6)), a_fd.max(axis=0)
        assert check_limits(traj, limits, dt) == []
        # it is time-optimal: some joint reaches its speed or acceleration limit
        assert np.max(v_fd / limits.v) > 0.9 or np.max(a_fd / limits.a) > 0.9
        # every waypoint is passed at its position and velocity
        for wp, tw in zip(wps, traj.waypoint_times):
            qw, qdw, _ = traj.at(tw)
            np.testing.assert_allclose(qw, wp.q, atol=1e-9)
            np.testing.assert_allclose(qdw, wp.qd, atol=1e-9)
        np.testing.assert_allclose(q[-1], wps[-1].q, atol=1e-9)
    assert limits.v.max() <= UR5_RATED_SPEED_RAD_S


def test_the_check_catches_a_trajectory_above_the_limits():
    fast = JointLimits.rated(1.0, 1.0, 1.0)
    slow = JointLimits.rated(0.5, 0.5, 0.5)
    q0, wps = _random_waypoints(np.random.default_rng(3), fast)
    problems = check_limits(plan(q0, wps, fast, 0.002), slow, 0.002)
    assert any("speed" in p for p in problems) and any("acceleration" in p for p in problems)


@pytest.mark.parametrize("field", ["speed_fraction", "accel_fraction", "jerk_fraction"])
def test_fractions_above_the_rating_are_refused_naming_the_field(field):
    with pytest.raises(ValidationError) as exc:
        SixPhaseParams(motion={field: 1.2})
    text = str(exc.value)
    assert f"motion.{field}" in text and "rating" in text
    assert SixPhaseParams(motion={field: 1.0}).motion.model_dump()[field] == 1.0
    with pytest.raises(ValidationError, match=field):
        SixPhaseParams(motion={field: 0.0})


def test_a_pass_velocity_above_the_speed_limit_is_refused():
    limits = JointLimits.rated(0.5)
    with pytest.raises(ValueError, match="above the speed limit"):
        plan(np.zeros(6), [Waypoint(np.ones(6), np.full(6, 2.0)), Waypoint(np.zeros(6), np.zeros(6))], limits, 0.002)


# ---------------------------------------------------------------------------------------------- in the sim
def _tcp_speed(loop, i0: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.asarray(loop.trace.t_s[i0:])
    p = np.asarray(loop.trace.pose_base[i0:])[:, :3]
    v = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(t)
    return t[1:], p[1:], v


def _passes(pos: np.ndarray, v: np.ndarray, point: np.ndarray, tol_m: float = 0.75e-3) -> float:
    """The TCP speed where the sampled path (a polyline) comes closest to ``point``; asserts it is within tol
    (the servo lags the plan by up to about 0.5 mm while the arm accelerates, at 125 Hz as at 500 Hz)."""
    a, b = pos[:-1], pos[1:]
    ab = b - a
    u = np.clip(np.einsum("ij,ij->i", point - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18), 0, 1)
    d = np.linalg.norm(a + ab * u[:, None] - point, axis=1)
    k = int(np.argmin(d))
    assert d[k] < tol_m, f"the path passes {d[k] * 1000:.3f} mm from the waypoint"
    return float(v[k + 1])


@pytest.mark.parametrize("rate_hz", [500, 125])
def test_a_blended_pick_and_transfer_pass_their_waypoints_without_stopping(tmp_path, rate_hz):
    pytest.importorskip("mujoco")
    from assembly_helpers import scripted_ctx
    from sim_helpers import make_cell

    from earphone_plugins.assembly.control_loop import ControlLoop, tool_down
    from earphone_plugins.assembly.freemoves import FreeMoves
    from earphone_plugins.assembly.primitives import pose_above

    world, robot, ft = make_cell(control_rate_hz=rate_hz)
    ctx = scripted_ctx(robot, ft, tmp_path)
    events: list[tuple[str, dict]] = []
    ctx.live.subscribe(lambda topic, data: events.append((topic, data)))
    p = SixPhaseParams()
    loop = ControlLoop(ctx, ctx.guard, p)
    loop.side = "left"
    loop.set_phase("pick")
    moves = FreeMoves(loop, p)
    truth = world.truth()
    horn = truth["T_base_horn_mm"][:3, 3] / 1000.0
    R_pick = tool_down(0.3)
    i0 = len(loop.trace.t_s)
    moves.to_grasp(horn, R_pick)
    t, pos, v = _tcp_speed(loop, i0)
    pick = moves.log[-1]
    above = np.asarray(pose_above(horn, R_pick, p.approach_clearance_mm)[:3])
    # the waypoint above the nest is passed moving down, not stopped at
    assert _passes(pos, v, above) > 0.05
    inside = (t > t[0] + 0.02) & (t < t[0] + pick["planned_s"] - 0.02)
    assert v[inside].min() > 0.01, "the pick stopped on its way"
    assert np.linalg.norm(pos[-1] - horn) < 0.1e-3
    robot.setStandardDigitalOut(0, True)
    assert world.grasped
    loop.hold(0.05)

    # transfer to the left housing, turning the horn 60° on the way
    H = truth["T_base_housing_mm"]["left"]
    R_base_H = Rotation.from_matrix(H[:3, :3])
    loop.set_task_frame(H[:3, 3] / 1000.0, R_base_H)
    R_place = tool_down(0.3 + np.deg2rad(60.0))
    lift_mm = 10.0
    lifted = []
    i1 = len(loop.trace.t_s)
    moves.to_housing(horn, R_pick, lift_mm, R_place, lambda: lifted.append(robot.robot_time_s()))
    assert len(lifted) == 1 and world.grasped
    t, pos, v = _tcp_speed(loop, i1)
    lift = np.asarray(pose_above(horn, R_pick, lift_mm)[:3])
    assert _passes(pos, v, lift) > 0.05
    over = np.asarray(loop.to_base(pose_above(np.zeros(3), R_place, p.approach_clearance_mm))[:3])
    assert _passes(pos, v, over) > 0.05
    tr = moves.log[-1]
    inside = (t > t[0] + 0.02) & (t < t[0] + tr["planned_s"] - 0.02)
    assert v[inside].min() > 0.01, "the transfer stopped on its way"
    # never below the approach height over the housing; ends there precisely, turned by the rule
    end = loop.last.pose  # the period the precise descent ended in (within its 0.01 mm)
    assert abs(end[2] * 1000 - p.approach_height_mm) <= 0.0101
    assert np.linalg.norm(end[:2]) * 1000 <= 0.0101
    in_H = np.array([loop.to_task(list(q))[:3] for q in loop.trace.pose_base[i1:]])
    near = np.linalg.norm(in_H[:, :2], axis=1) < 0.015  # over the housing
    # (the precise straight-line descent's servo overshoot, about 0.15 mm as before the blending, stays clear)
    assert in_H[near, 2].min() * 1000 > p.approach_height_mm / 2
    turn = (Rotation.from_rotvec(loop.robot.getActualTCPPose()[3:]) * R_pick.inv()).magnitude()
    assert np.rad2deg(turn) == pytest.approx(60.0, abs=0.1)
    assert ctx.guard.event is None
    # live events: the phase, and the wrench at most every 20 ms of robot time
    assert events[0] == ("phase", {"name": "pick", "side": "left", "t_s": 0.0})
    w_t = [d["t_s"] for t, d in events if t == "wrench"]
    assert len(w_t) > 20 and min(np.diff(w_t)) >= 0.02 - 1e-9 and max(np.diff(w_t)) <= 0.02 + 1.0 / rate_hz + 1e-9
    assert all(len(d["w"]) == 6 and d["side"] == "left" for t, d in events if t == "wrench")


# ---------------------------------------------------------------------------------------------- the brace
def _T(yaw_deg: float, xyz) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("z", yaw_deg, degrees=True).as_matrix()
    T[:3, 3] = xyz
    return T


def _brace(bead_left: float, bead_right: float, housings=("left", "right")) -> PartPoses:
    m = {f"{s}_housing": Match(f"{s}_housing", _T(0.0, (430.0, y, 10.0)), 1.0)
         for s, y in (("left", -30.0), ("right", 30.0)) if s in housings}
    m["horn_left"] = Match("horn_left", _T(0.0, (470.0, -20.0, 0.0)), 1.0, {"bead_deg": bead_left})
    m["horn_right"] = Match("horn_right", _T(0.0, (470.0, 20.0, 0.0)), 1.0, {"bead_deg": bead_right})
    return PartPoses(m)


NESTS = {"left": (470.0, -20.0, 0.0), "right": (470.0, 20.0, 0.0)}


def test_the_horns_go_where_the_side_rule_turns_are_smallest():
    # left wants the bead at 180°, right at 0°: the left nest's horn has it at 0° (a 180° turn on the
    # left, none on the right), the right nest's at 170° (10° on the left): swapped, the turns are 10° and 0°
    poses = _brace(0.0, 170.0)
    plan = plan_brace(poses, ["left", "right"], NESTS, None, None, np.array([470.0, 60.0, 40.0]))
    by_side = {a.side: a for a in plan}
    assert by_side["left"].horn == "horn_right" and by_side["right"].horn == "horn_left"
    assert abs(by_side["left"].turn_deg) == pytest.approx(10.0) and abs(by_side["right"].turn_deg) == pytest.approx(0.0)
    np.testing.assert_allclose(by_side["left"].horn_mm, NESTS["right"])
    # measured the other way round, they stay in their own nests
    plan2 = {a.side: a for a in plan_brace(_brace(170.0, 10.0), ["left", "right"], NESTS, None, None,
                                           np.zeros(3))}
    assert plan2["left"].horn == "horn_left" and plan2["right"].horn == "horn_right"
    assert abs(plan2["left"].turn_deg) == pytest.approx(10.0) and abs(plan2["right"].turn_deg) == pytest.approx(10.0)
    # the turn is the side rule's: bead + turn faces the side's direction
    assert side_rule_turn_deg(170.0, "left", _T(0.0, (0, 0, 0)), _T(0.0, (0, 0, 0)), None) == pytest.approx(10.0)


def test_the_order_is_the_shortest_path_from_the_tool():
    poses = _brace(170.0, 10.0)
    near_right = plan_brace(poses, ["left", "right"], NESTS, None, None, np.array([470.0, 80.0, 40.0]))
    near_left = plan_brace(poses, ["left", "right"], NESTS, None, None, np.array([470.0, -80.0, 40.0]))
    assert [a.side for a in near_right] == ["right", "left"]
    assert [a.side for a in near_left] == ["left", "right"]


def test_a_missing_housing_fails_its_side_and_leaves_the_other():
    poses = _brace(0.0, 170.0, housings=("right",))
    plan = plan_brace(poses, ["left", "right"], NESTS, None, None, np.zeros(3))
    assert [a.side for a in plan] == ["right", "left"]
    right, left = plan
    assert right.reason == "" and right.horn == "horn_left"  # the horn needing no turn for the right side
    assert "no 'left_housing'" in left.reason and left.horn is None


def test_a_horn_without_a_measured_bead_is_not_used():
    poses = _brace(0.0, 170.0)
    poses.matches["horn_right"].meta.pop("bead_deg")
    plan = {a.side: a for a in plan_brace(poses, ["left", "right"], NESTS, None, None, np.zeros(3))}
    assert plan["right"].horn == "horn_left"
    assert plan["left"].horn is None and "no measured bead angle" in plan["left"].reason
