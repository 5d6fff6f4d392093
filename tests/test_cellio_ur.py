"""The ur_rtde backend against a fake controller whose signatures match the installed ur_rtde."""

from __future__ import annotations

import pytest
from cellio_helpers import FakeUr, make_fake_ur, signature_mismatches

from earphone_plugins.cellio.params import UrRtdeParams
from earphone_plugins.cellio.ur_robot import UrRtdeRobot
from pipeline_core.errors import InfrastructureError
from pipeline_core.interfaces import RobotBackend

rtde_control = pytest.importorskip("rtde_control")
rtde_receive = pytest.importorskip("rtde_receive")
rtde_io = pytest.importorskip("rtde_io")
dashboard_client = pytest.importorskip("dashboard_client")


def test_fake_matches_installed_ur_rtde_signatures():
    fakes = make_fake_ur(FakeUr())
    reals = (rtde_control.RTDEControlInterface, rtde_receive.RTDEReceiveInterface, rtde_io.RTDEIOInterface,
             dashboard_client.DashboardClient)
    problems = [p for f, r in zip(fakes, reals) for p in signature_mismatches(f, r)]
    assert problems == []


def test_signature_check_catches_drift():
    class Drifted:
        def moveL(self, pose, velocity=0.25):  # wrong name, missing parameters
            return True

        def moveToTheMoon(self):
            return True

    problems = signature_mismatches(Drifted, rtde_control.RTDEControlInterface)
    assert any("moveL" in p for p in problems) and any("moveToTheMoon" in p for p in problems)


@pytest.fixture
def ur():
    state = FakeUr()
    robot = UrRtdeRobot(UrRtdeParams(host="10.0.0.5", move_timeout_margin_s=0.2), classes=make_fake_ur(state))
    yield robot, state
    robot.close()


def test_watchdog_is_armed_by_the_first_motion_not_at_connect(ur):
    robot, state = ur
    assert isinstance(robot, RobotBackend)
    assert state.names()[:5] == ["dashboard_connect", "dashboard_disconnect", "receive_init", "control_init",
                                 "io_init"]
    robot.getActualTCPPose()
    assert "setWatchdog" not in state.names() and state.watchdog_kicks == 0  # scan and match run first
    robot.speedL([0, 0, -0.01, 0, 0, 0])
    assert ("setWatchdog", 10.0) in state.calls
    assert state.watchdog_kicks == 0  # the streamed command feeds the watchdog: no kick may replace it


def test_moveL_is_sent_async_and_followed_to_its_target(ur):
    robot, state = ur
    target = [0.45, -0.12, 0.25, 0.0, 3.1416, 0.1]
    assert robot.moveL(target, 0.5, 1.0) is True
    call = next(c for c in state.calls if c[0] == "moveL")
    assert call[1] == target and call[4] is True  # asynchronous
    assert state.pose == target
    assert "triggerProtectiveStop" not in state.names()


def test_move_that_never_arrives_stops_and_protective_stops(ur):
    robot, state = ur
    state.never_arrive = True
    with pytest.raises(InfrastructureError, match=r"UR robot at 10\.0\.0\.5: moveL did not reach its target"):
        robot.moveL([0.5, -0.1, 0.3, 0, 3.14, 0], 1.0, 1.0)
    assert "stopL" in state.names() and state.protective_stopped


def test_call_returning_false_triggers_protective_stop(ur):
    robot, state = ur
    state.fail["speedL"] = False
    with pytest.raises(InfrastructureError, match="speedL returned False.*protective stop"):
        robot.speedL([0, 0, -0.01, 0, 0, 0])
    assert state.protective_stopped


def test_lost_connection_is_an_infrastructure_error_with_protective_stop(ur):
    robot, state = ur
    state.connected = False
    with pytest.raises(InfrastructureError, match="lost the RTDE"):
        robot.getActualTCPPose()
    assert "triggerProtectiveStop" in state.names()


def test_exception_in_call_is_mapped(ur):
    robot, state = ur
    state.fail["zeroFtSensor"] = RuntimeError("RTDE control script is not running")
    with pytest.raises(InfrastructureError, match="zeroFtSensor raised RTDE control script is not running"):
        robot.zeroFtSensor()


def test_nan_pose_from_controller_is_a_fault(ur):
    robot, state = ur
    state.fail["getActualTCPPose"] = [float("nan")] * 6
    with pytest.raises(InfrastructureError, match="non-finite"):
        robot.getActualTCPPose()
    assert state.protective_stopped


def test_force_mode_sets_damping_and_gain_before_entering(ur):
    robot, state = ur
    robot.forceMode([0] * 6, [0, 0, 1, 0, 0, 0], [0, 0, -5, 0, 0, 0], 2, [0.01] * 6)
    names = [n for n in state.names() if n.startswith("forceMode")]
    assert names == ["forceModeSetDamping", "forceModeSetGainScaling", "forceMode"]
    assert ("forceModeSetDamping", 0.005) in state.calls


def test_move_until_contact_and_protective_stop_seen_during_move(ur):
    robot, state = ur
    assert robot.moveUntilContact([0, 0, -0.01, 0, 0, 0], [0, 0, -1, 0, 0, 0], 0.5) is True
    state.protective_stopped = True
    with pytest.raises(InfrastructureError, match="sees a protective stop"):
        robot.moveJ([0.1] * 6)


def test_contact_primitives_are_part_of_the_robot_interface(ur):
    robot, state = ur
    for name in ("moveUntilContact", "forceMode", "forceModeStop", "teachMode", "endTeachMode"):
        assert getattr(type(robot), name) is not getattr(RobotBackend, name)
    assert robot.teachMode() and robot.endTeachMode()
    assert state.names()[-2:] == ["teachMode", "endTeachMode"]


def test_unreachable_pose_is_value_error(ur):
    robot, state = ur
    state.fail["getInverseKinematicsHasSolution"] = False
    with pytest.raises(ValueError, match="no inverse kinematics"):
        robot.getInverseKinematics([2.0, 0, 0, 0, 0, 0])
    assert "getInverseKinematics" not in state.names()  # asked first: an IK without solution stops the script


def test_connect_failure_names_robot():
    state = FakeUr()
    state.fail["control_init"] = RuntimeError("ur_rtde: Failed to start control script")
    with pytest.raises(InfrastructureError, match="UR robot at 10.0.0.9: cannot connect via RTDE.*Remote Control"):
        UrRtdeRobot(UrRtdeParams(host="10.0.0.9"), classes=make_fake_ur(state))
    assert "receive_disconnect" in state.names()
