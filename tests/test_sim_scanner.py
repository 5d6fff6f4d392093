"""The scanner as an obstacle (MuJoCo, Open3D, the real guard): the head follows the axis travel in
simulated time, a contact with it trips the guard with rule ``collision`` at the first check after it, an
arm in the laser's way makes the pass fail with ScanOccluded, an arm moving clear of it changes nothing."""

from __future__ import annotations

import numpy as np
import pytest
from assembly_helpers import ScriptedRobot, scripted_ctx
from sim_helpers import make_cell

from earphone_plugins.assembly.control_loop import ControlLoop
from earphone_plugins.assembly.params import SixPhaseParams
from earphone_plugins.safety.guard import GuardParams, WrenchGuard
from earphone_plugins.sim.cell import make_cell as make_sim_cell
from pipeline_core.context import RunState
from pipeline_core.errors import IncompleteScan, SafetyStop, ScanOccluded

#: the tool pointing along base +x (z of the tool), its x down: a gripper reaching in under the head's path
TOOL_ALONG_X = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])


def _head_y_mm(world) -> float:
    """Where the carriage body is along base y (mm)."""
    import mujoco

    b = mujoco.mj_name2id(world.model, mujoco.mjtObj.mjOBJ_BODY, "scanner_carriage")
    return float(world.data.xpos[b][1] * 1000.0)


def _run_until(robot, t_s: float) -> None:
    while robot.robot_time_s() < t_s - 1e-9:
        robot.waitPeriod(robot.initPeriod())


def test_the_head_moves_with_the_axis_travel_in_simulated_time():
    c = make_sim_cell(0)
    w, lp, laser = c.world, c.line_scanner.p, c.line_scanner
    y_origin = w.T_base_scanner_true_mm()[1, 3]  # {C} y = -base y at the default scanner_rpy_deg
    assert _head_y_mm(w) == pytest.approx(y_origin - lp.park_travel_mm, abs=1e-6)  # parked at the start
    laser.arm()  # returns at once: the head comes from its park to travel 0, then the pass begins
    assert w.time_s == 0.0
    t0 = lp.park_travel_mm / lp.traverse_speed_mm_s
    _run_until(c.robot, t0 / 2)
    assert _head_y_mm(w) == pytest.approx(y_origin - lp.park_travel_mm / 2, abs=0.5)
    _run_until(c.robot, t0)
    assert _head_y_mm(w) == pytest.approx(y_origin, abs=0.5)
    for frac in (0.25, 0.5, 0.75):
        _run_until(c.robot, t0 + frac * laser.pass_duration_s())
        travel = (w.time_s - t0) * lp.scan_speed_mm_s
        assert _head_y_mm(w) == pytest.approx(y_origin - travel, abs=1e-6)
        assert w.scanner.travel_now_mm() == pytest.approx(travel, abs=1e-9)
    laser.finish()
    assert w.time_s == pytest.approx(t0 + laser.pass_duration_s(), abs=w.p.control_period_s)
    assert _head_y_mm(w) == pytest.approx(y_origin - lp.scan_length_mm, abs=0.5)
    # then on to the park at the traverse speed, and at rest there
    t_park = t0 + laser.pass_duration_s() + (lp.park_travel_mm - lp.scan_length_mm) / lp.traverse_speed_mm_s
    assert laser.head_clear_at_s() == pytest.approx(t_park)
    _run_until(c.robot, t_park + 0.1)
    assert laser.head_clear_at_s() == pytest.approx(w.time_s)  # parked: clear now
    assert _head_y_mm(w) == pytest.approx(y_origin - lp.park_travel_mm, abs=1e-6)
    assert w.scanner_contacts() == [] and w.scanner.collision is None  # the wait pose is clear of it all


@pytest.mark.parametrize("rate_hz", [500, 125])
def test_driving_the_tool_into_the_head_trips_the_guard_with_rule_collision(tmp_path, rate_hz):
    w, robot, ft = make_cell(control_rate_hz=rate_hz)
    w.scanner.return_to_start()  # the head over the brace, next to the robot's wait pose
    _run_until(robot, 0.5)
    assert w.scanner_contacts() == [] and not robot.isProtectiveStopped()
    ctx = scripted_ctx(robot, ft, tmp_path)
    loop = ControlLoop(ctx, ctx.guard, SixPhaseParams())
    loop.set_phase("pick")
    touched_at = None  # the loop cycle in whose period the tool touched the head
    n = 0
    with pytest.raises(SafetyStop) as ei:
        for n in range(int(2.0 * rate_hz)):  # -y at 50 mm/s, the F/T sensor 18 mm from the head's edge
            loop.cycle(lambda s: np.array([0.0, -0.05, 0.0, 0.0, 0.0, 0.0]))
            if touched_at is None and w.scanner.collision is not None:
                touched_at = n
                assert robot.isProtectiveStopped()  # the controller braked in the period of the contact
    assert touched_at is not None and n == touched_at + 1  # the guard's first check after the contact
    ev = ei.value.event
    assert ev["rule"] == "collision" and ev["phase"] == "pick"
    assert "ft_sensor touches scanner_head" in ev["detail"]
    assert ctx.state.safety_events == [ev]
    assert robot.obstacle_contacts() == w.scanner.collision
    q = w.q()
    with pytest.raises(SafetyStop):
        ctx.guard.robot.speedL([0.0, -0.05, 0.0, 0.0, 0.0, 0.0])
    _run_until(robot, robot.robot_time_s() + 0.1)  # the head moves on; the braked arm does not
    assert np.allclose(w.q(), q)


def test_the_head_moving_onto_a_still_arm_is_a_collision_the_guard_names():
    """No motion command at all: the axis drives the head into an arm parked in its path."""
    w, robot, ft = make_cell()
    hp = w.truth()["T_base_horn_mm"][:3, 3] / 1000.0  # above the horn nest: in the head's path
    assert robot.moveL([*(hp + [0.0, 0.0, 0.03]), 0.0, np.pi, 0.0], 1.0, 3.0)
    guard = WrenchGuard(GuardParams(), robot, ft, RunState())
    w.scanner.return_to_start()
    with pytest.raises(SafetyStop) as ei:
        for _ in range(1000):
            t = robot.initPeriod()
            guard.read()
            robot.waitPeriod(t)
    assert ei.value.event["rule"] == "collision"
    assert "scanner_head" in ei.value.event["detail"]
    assert robot.protective_stop_reason.startswith("collision with the scanner")


def test_guard_rule_collision_from_the_backend_capability_and_none_when_it_cannot_tell():
    from assembly_helpers import ScriptedSensor

    class Touching(ScriptedRobot):
        touching: list = []

        def obstacle_contacts(self):
            return list(self.touching)

    robot = Touching([0.0, 0.0, 0.1, 0.0, np.pi, 0.0])
    guard = WrenchGuard(GuardParams(), robot, ScriptedSensor(robot), RunState())
    for _ in range(5):
        guard.robot.waitPeriod(guard.robot.initPeriod())
        guard.read()
    robot.touching = [("gripper", "scanner_carriage")]
    with pytest.raises(SafetyStop) as ei:
        guard.read()
    assert ei.value.event["rule"] == "collision" and robot.stopped
    assert "gripper touches scanner_carriage" in ei.value.event["detail"]
    # a backend that cannot tell (the interface's default: a real UR) never trips this rule
    plain = ScriptedRobot([0.0, 0.0, 0.1, 0.0, np.pi, 0.0])
    assert plain.obstacle_contacts() is None
    g2 = WrenchGuard(GuardParams(), plain, ScriptedSensor(plain), RunState())
    g2.read()
    assert not g2.tripped


def _park_gripper_under_the_laser(world, robot) -> None:
    """The gripper reaching in level under the head's path, the wrist outside it (tool along +x)."""
    T = np.eye(4)
    T[:3, :3] = TOOL_ALONG_X
    T[:3, 3] = [0.45, 0.0, 0.03]
    from pipeline_core import transforms as tf

    q = robot.getInverseKinematics(tf.T_to_pose(T))
    assert robot.moveJ(q, 1.0, 3.0)
    assert world.scanner_contacts() == []


def test_an_arm_parked_under_the_laser_makes_the_pass_fail_with_scan_occluded():
    c = make_sim_cell(0)
    _park_gripper_under_the_laser(c.world, c.robot)
    with pytest.raises(ScanOccluded) as ei:
        c.line_scanner.scan()
    err = ei.value
    assert isinstance(err, IncompleteScan)  # so line_scan's rescans apply
    assert "gripper" in err.occluders and "profiles" in str(err) and "travel" in str(err)
    k0, k1 = err.profiles
    # the palm is at base y 0 = travel 36 mm: the occluded profiles include it
    assert k0 <= 360 <= k1 and err.travel_mm[0] <= 36.0 <= err.travel_mm[1]
    assert c.world.scanner.collision is None and not c.robot.isProtectiveStopped()  # occluded, not touched


def test_an_arm_moving_clear_of_the_fan_during_the_pass_gives_the_static_scan():
    still = make_sim_cell(7)
    ref = still.line_scanner.scan()
    moving = make_sim_cell(7)
    w, robot, laser = moving.world, moving.robot, moving.line_scanner
    laser.arm()
    t_arm = w.time_s
    p0 = robot.getActualTCPPose()
    # the arm moves during the pass (away from the head and back): robot time passes under the laser
    assert robot.moveL([p0[0] - 0.05, p0[1] + 0.04, p0[2] + 0.05, *p0[3:]], 0.3, 2.0)
    assert robot.moveL(p0, 0.3, 2.0)
    assert w.time_s - t_arm > 0.3
    scan = laser.finish()
    assert scan.meta["t_start_s"] == ref.meta["t_start_s"]
    np.testing.assert_array_equal(scan.points_scanner_mm, ref.points_scanner_mm)
    np.testing.assert_array_equal(scan.profiles_z_mm, ref.profiles_z_mm)
    assert w.scanner.collision is None


def test_a_reverse_pass_runs_from_the_far_end_and_sees_what_a_forward_one_sees():
    fwd = make_sim_cell(5).line_scanner.scan()
    c = make_sim_cell(5, laser={"scan_direction": "reverse"})
    w, lp, laser = c.world, c.line_scanner.p, c.line_scanner
    y_origin = w.T_base_scanner_true_mm()[1, 3]
    laser.arm()
    t0 = (lp.park_travel_mm - lp.scan_length_mm) / lp.traverse_speed_mm_s  # the nearer end first
    _run_until(c.robot, t0)
    assert _head_y_mm(w) == pytest.approx(y_origin - lp.scan_length_mm, abs=0.5)
    _run_until(c.robot, t0 + laser.pass_duration_s() / 2)
    assert _head_y_mm(w) == pytest.approx(y_origin - lp.scan_length_mm / 2, abs=0.5)
    rev = laser.finish()
    assert rev.meta["t_start_s"] == pytest.approx(t0) and rev.meta["scan_direction"] == "reverse"
    np.testing.assert_array_equal(rev.profiles_z_mm, fwd.profiles_z_mm)  # ordered by travel either way
    np.testing.assert_array_equal(rev.points_scanner_mm, fwd.points_scanner_mm)


def test_a_held_horn_moving_during_the_pass_leaves_the_parts_scene_and_is_checked_as_an_occluder():
    from sim_helpers import pick_horn

    def held_at_wait(seed: int):
        c = make_sim_cell(seed)
        wait = c.robot.getActualTCPPose()
        pick_horn(c.world, c.robot)  # the head is parked: the nest is free
        assert c.robot.moveL(wait, 0.5, 2.0)
        return c, wait

    still, _ = held_at_wait(11)
    ref = still.line_scanner.scan()
    c, wait = held_at_wait(11)
    c.line_scanner.arm()
    assert c.robot.moveL([wait[0], wait[1] + 0.03, wait[2] + 0.04, *wait[3:]], 0.3, 2.0)  # away from the head
    scan = c.line_scanner.finish()
    np.testing.assert_array_equal(scan.profiles_z_mm, ref.profiles_z_mm)
    # a held horn reaching in under the laser's path, moved during the pass: an occluder where it was then
    c2, _ = held_at_wait(11)
    _park_gripper_under_the_laser(c2.world, c2.robot)
    c2.line_scanner.arm()
    p2 = c2.robot.getActualTCPPose()
    assert c2.robot.moveL([p2[0], p2[1] + 0.02, *p2[2:]], 0.1, 1.0)  # before the head arrives
    with pytest.raises(ScanOccluded) as ei:
        c2.line_scanner.finish()
    assert "horn" in ei.value.occluders
    assert c2.world.scanner.collision is None
