"""UR5 kinematics and the sim_ur5 robot's motion contract (ur_rtde names, errors, not clamps)."""

import inspect

import numpy as np
import pytest
from sim_helpers import TOOL_DOWN_RV, make_cell

from earphone_plugins.sim import kinematics as kin
from earphone_plugins.sim.robot import SimUR5
from pipeline_core import transforms as tf
from pipeline_core.interfaces import RobotBackend

LIMITS = [(-2 * np.pi, 2 * np.pi)] * 6


def test_ik_of_fk_round_trip_on_random_reachable_poses():
    rng = np.random.default_rng(11)
    worst_m, worst_rot, n = 0.0, 0.0, 0
    for _ in range(300):
        q = rng.uniform(-np.pi, np.pi, 6)
        T = kin.fk_flange(q)
        sols = kin.ik_flange_all(T)
        assert 1 <= len(sols) <= 8
        for s in sols:  # every one of the 8 solutions reaches the pose
            Ts = kin.fk_flange(s)
            worst_m = max(worst_m, float(np.linalg.norm(Ts[:3, 3] - T[:3, 3])))
            worst_rot = max(worst_rot, float(np.linalg.norm(tf.rotvec_between(Ts[:3, :3], T[:3, :3]))))
            n += 1
        near = kin.nearest_solution(sols, q, LIMITS)
        assert np.allclose(near, q, atol=1e-6)  # the nearest solution is the one we started from
    assert n >= 1200
    assert worst_m < 1e-6 and worst_rot < 1e-6


def test_pose_conversions_round_trip_near_pi():
    for rv in ([0, np.pi, 0], [np.pi, 0, 0], [0.3, -2.9, 0.1], [1e-9, 0, 0]):
        T = tf.pose_to_T([0.1, 0.2, 0.3, *rv])
        back = tf.pose_to_T(tf.T_to_pose(T))
        assert np.allclose(back, T, atol=1e-9)


def test_analytic_fk_matches_the_mujoco_chain():
    # random joint moves sweep the whole workspace: the scanner (a collision body) is mounted out of reach
    world, robot, _ = make_cell(scene={"scanner_origin_mm": (0.0, 0.0, 3000.0)})
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform(-2.5, 2.5, 6)
        assert robot.moveJ(q.tolist(), 3.0, 10.0)
        fk = tf.pose_to_T(robot.getForwardKinematics(world.q().tolist()))
        assert np.allclose(fk, world.T_base_tcp(), atol=1e-7)


def test_unreachable_pose_raises_and_nothing_moves():
    world, robot, _ = make_cell()
    q0 = world.q()
    with pytest.raises(ValueError, match="reach"):
        robot.moveL([1.5, 0.0, 0.2, *TOOL_DOWN_RV])
    with pytest.raises(ValueError, match="reach"):
        robot.getInverseKinematics([0.0, 0.0, 1.5, *TOOL_DOWN_RV])
    assert np.allclose(world.q(), q0)


def test_joint_limit_violations_are_errors_not_clamps():
    world, robot, _ = make_cell()
    with pytest.raises(ValueError, match="limits of joint"):
        robot.moveJ([0.0, -1.5, 3.5, 0.0, 1.5, 0.0])  # elbow beyond +-pi
    # a tight wrist-3 range: the pose exists but every solution is outside the limits
    lim = list(map(tuple, np.array([(-6.3, 6.3)] * 6)))
    lim[5] = (0.5, 0.6)
    world2, robot2, _ = make_cell(joint_limits_rad=tuple(lim), q_home_rad=(2.8244, -1.9303, 2.0875, -1.7279,
                                                                            -1.5708, 0.55))
    pose = robot2.getActualTCPPose()
    R = tf.rotvec_to_matrix(pose[3:]) @ tf.rotvec_to_matrix([0, 0, 1.0])  # turn the tool 1 rad about z
    with pytest.raises(ValueError, match="joint limits"):
        robot2.moveL([*pose[:3], *tf.matrix_to_rotvec(R)])


def test_movel_reaches_the_pose_and_time_advances():
    world, robot, _ = make_cell()
    t0 = robot.robot_time_s()
    target = [0.42, 0.05, 0.12, *TOOL_DOWN_RV]
    assert robot.moveL(target, 0.25, 1.2)
    got = robot.getActualTCPPose()
    assert np.linalg.norm(np.subtract(got[:3], target[:3])) < 5e-5
    # travel of >= 0.25 m at 0.25 m/s (plus a half-turn about z at 0.25 rad/s) takes robot time
    assert robot.robot_time_s() - t0 > 1.0
    assert np.allclose(robot.getInverseKinematics(got), robot.getActualQ(), atol=1e-4)


def test_servol_tracks_a_moving_target_at_500_hz():
    world, robot, _ = make_cell()
    p0 = robot.getActualTCPPose()
    for k in range(500):  # 10 mm/s along y for 1 s
        t = robot.initPeriod()
        robot.servoL([p0[0], p0[1] + 0.01 * (k + 1) * 0.002, *p0[2:]], 0.1, 0.1, 0.002, 0.1, 300)
        robot.waitPeriod(t)
    assert robot.robot_time_s() == pytest.approx(1.0, abs=1e-6)
    assert robot.getActualTCPPose()[1] - p0[1] == pytest.approx(0.01, abs=2e-4)


def test_protective_stop_freezes_the_arm_until_the_end():
    world, robot, _ = make_cell()
    robot.triggerProtectiveStop()
    assert robot.isProtectiveStopped()
    q0 = world.q()
    assert robot.moveL([0.40, 0.0, 0.2, *TOOL_DOWN_RV]) is False
    assert robot.moveJ(robot.getActualQ()) is False
    robot.speedL([0.05, 0, 0, 0, 0, 0])
    for _ in range(50):
        robot.waitPeriod(robot.initPeriod())
    assert np.allclose(world.q(), q0, atol=1e-6)


def test_method_names_match_ur_rtde():
    rtde_control = pytest.importorskip("rtde_control")
    rtde_receive = pytest.importorskip("rtde_receive")
    rtde_io = pytest.importorskip("rtde_io")
    real = set(dir(rtde_control.RTDEControlInterface)) | set(dir(rtde_receive.RTDEReceiveInterface)) | set(
        dir(rtde_io.RTDEIOInterface))
    abstract = {n for n, m in inspect.getmembers(RobotBackend) if getattr(m, "__isabstractmethod__", False)}
    assert abstract and not SimUR5.__abstractmethods__
    assert abstract <= real, abstract - real


def test_move_until_contact_stops_on_the_housing_and_retracts():
    from sim_helpers import over_housing, pick_horn

    world, robot, ft = make_cell()
    pick_horn(world, robot)
    c = over_housing(world, robot, "left", height_m=0.003, dx_m=0.002)  # off the hole: lands on the top face
    assert robot.moveUntilContact([0, 0, -0.01, 0, 0, 0])
    z_mm = (robot.getActualTCPPose()[2] - c[2]) * 1000
    assert -0.05 < z_mm < 0.05  # back at the first touch of the top face
    assert not robot.isProtectiveStopped()
    # nothing below within the timeout: False, and the arm is stopped
    world2, robot2, _ = make_cell(contact_timeout_s=0.2)
    assert robot2.moveUntilContact([0, 0, 0.01, 0, 0, 0]) is False


@pytest.mark.parametrize("call", [
    lambda r: r.moveL([0.4, 0.0, float("nan"), *TOOL_DOWN_RV]),
    lambda r: r.moveL([0.4, 0.0, 0.2, *TOOL_DOWN_RV], 0.0, 1.0),
    lambda r: r.moveJ(r.getActualQ(), 1.0, 0.0),
    lambda r: r.servoL([0.4, float("inf"), 0.2, *TOOL_DOWN_RV], 0.1, 0.1, 0.002, 0.1, 300),
    lambda r: r.speedL([0.0, 0.0, float("nan"), 0, 0, 0]),
    lambda r: r.getInverseKinematics([0.4, 0.0]),
])
def test_bad_commands_are_errors_and_nothing_moves(call):
    world, robot, _ = make_cell()
    q0 = world.q()
    with pytest.raises(ValueError):
        call(robot)
    assert np.allclose(world.q(), q0)
