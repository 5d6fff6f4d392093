"""The ur_rtde backend driven through the unmodified ur_rtde library against the UR controller emulator
(``pipeline serve ur-controller`` in its own process, on a loopback address of its own): what ur_rtde puts on
the wire reaches a model of its control script, which fails the way a controller does."""

from __future__ import annotations

import math
import os
import time

import pytest

from earphone_plugins.cellio.params import UrRtdeParams
from earphone_plugins.cellio.urctl.process import EmulatorProcess, loopback_for
from pipeline_core.errors import InfrastructureError, UserInputError

pytest.importorskip("rtde_control")


@pytest.fixture(scope="module")
def emu():
    e = EmulatorProcess("e-series", loopback_for(os.getpid()))
    e.ask("quick_unlock")
    yield e
    e.close()


@pytest.fixture
def robot(emu):
    from earphone_plugins.cellio.ur_robot import UrRtdeRobot

    made = []

    def make(**kw):
        # an emulator on a loaded machine runs slower than real time: its moves may take longer than nominal
        r = UrRtdeRobot(UrRtdeParams(host=emu.host, **{"move_timeout_margin_s": 30.0, **kw}))
        made.append(r)
        return r

    yield make
    for r in made:
        r.close()
    _recover(emu)


def _recover(emu) -> None:
    """Leave the controller as the next test expects it: no protective stop, normal speed."""
    import dashboard_client

    emu.fault("speed_slider", 1.0)
    emu.fault("reduced", 1.0)
    if emu.state()["safety_mode"] == 3:
        d = dashboard_client.DashboardClient(emu.host)
        d.connect()
        d.unlockProtectiveStop()
        d.disconnect()


def _streamed(emu, name: str) -> dict:
    return emu.stats()["stats"]["streaming"].get(name, {"received": 0, "executed": 0})


def test_every_streamed_speedL_reaches_the_control_script(emu, robot):
    r = robot()
    r.moveL(r.getActualTCPPose(), 0.1, 0.5)  # arms the watchdog
    before = _streamed(emu, "speedL")
    n = 40
    for _ in range(n):
        t = r.initPeriod()
        r.speedL([0.0, 0.0, 0.004, 0.0, 0.0, 0.0], 0.5)
        r.waitPeriod(t)
        time.sleep(0.025)  # wider than the lag of an emulator on a loaded machine (the benchmark streams at rate)
    r.stopL(1.0)
    after = _streamed(emu, "speedL")
    assert after["received"] - before["received"] == n
    assert after["executed"] - before["executed"] == n  # no kick replaced one before the script read it


def test_the_watchdog_survives_the_wait_between_stages(emu, robot):
    r = robot(watchdog_min_hz=10.0)
    start = r.getActualTCPPose()
    up = [*start[:2], start[2] + 0.003, *start[3:]]
    assert r.moveL(up, 0.05, 0.5)
    time.sleep(1.0)  # the next brace, its scan and match: nothing to send for ten watchdog periods
    assert emu.state()["runtime_state"] == 2
    assert r.moveL(start, 0.05, 0.5)


def test_a_pc_that_stops_streaming_is_stopped_by_the_watchdog(emu, robot):
    r = robot(watchdog_min_hz=10.0)
    r.speedL([0.0, 0.0, 0.002, 0.0, 0.0, 0.0], 0.5)
    time.sleep(0.6)  # a hung PC mid-stream: no commands, and the kicker must not cover for it
    assert emu.state()["runtime_state"] == 1
    assert any("watchdog" in m for m in emu.messages())


def test_forward_kinematics_uses_the_controller_tcp_after_an_ik(emu, robot):
    r = robot()
    q, pose = r.getActualQ(), r.getActualTCPPose()
    r.getInverseKinematics(pose, q)  # leaves qnear in the registers FK(q) reads its TCP offset from
    fk = r.getForwardKinematics(q)
    assert max(abs(a - b) for a, b in zip(fk[:3], pose[:3])) < 1e-4


def test_speed_mode_is_ended_so_the_next_move_keeps_the_script(emu, robot):
    r = robot()
    for _ in range(5):
        r.speedL([0.0, 0.0, 0.005, 0.0, 0.0, 0.0], 1.0)
        time.sleep(0.03)
    r.stopL(2.0)
    start = r.getActualTCPPose()
    assert r.moveL([*start[:2], start[2] - 0.002, *start[3:]], 0.05, 0.5)
    assert emu.state()["runtime_state"] == 2


def test_an_unreachable_pose_is_a_value_error_and_the_script_keeps_running(emu, robot):
    r = robot()
    with pytest.raises(ValueError, match="no inverse kinematics"):
        r.getInverseKinematics([3.0, 0.0, 0.2, 0.0, math.pi, 0.0])
    assert emu.state()["runtime_state"] == 2
    pose = r.getActualTCPPose()
    assert r.moveL(pose, 0.05, 0.5)


@pytest.mark.parametrize("call", [
    lambda r, p: r.servoL(p, 0.1, 0.1, 0.008, 0.5, 300),  # lookahead outside ur_rtde's [0.03, 0.2]
    lambda r, p: r.moveL([math.nan, *p[1:]], 0.05, 0.5),
])
def test_range_errors_and_nan_poses_end_in_the_protective_stop(emu, robot, call):
    r = robot()
    with pytest.raises(InfrastructureError, match="protective stop triggered"):
        call(r, r.getActualTCPPose())
    assert emu.state()["safety_mode"] == 3


def test_trigger_protective_stop_reports_the_stop_it_caused(emu, robot):
    r = robot()
    assert r.triggerProtectiveStop() is True
    assert emu.state()["safety_mode"] == 3


def test_force_mode_sends_damping_and_gain_once(emu, robot):
    r = robot()
    pose = r.getActualTCPPose()
    for _ in range(3):
        r.forceMode(pose, [0, 0, 1, 0, 0, 0], [0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 2, [0.01] * 6)
        time.sleep(0.02)
    r.forceModeStop()
    commands = emu.stats()["stats"]["commands"]
    assert commands.get("forceModeSetDamping") == 1 and commands.get("forceModeSetGainScaling") == 1


def test_a_safety_reduced_mode_counts_like_the_speed_slider(emu, robot):
    r = robot()
    emu.fault("reduced", 0.5)
    time.sleep(0.1)
    with pytest.raises(InfrastructureError, match="speed scaled to 50% by the controller"):
        r.moveL(r.getActualTCPPose(), 0.05, 0.5)


def test_a_stopped_program_ends_the_motion_with_its_own_message(emu, robot):
    r = robot()
    emu.fault("stop_program")
    time.sleep(0.1)  # the next data packages carry it
    with pytest.raises(InfrastructureError, match="control script not running"):
        r.speedL([0.0] * 6, 0.5)


def test_cb3_move_until_contact_runs_on_the_pc_and_finds_no_contact_in_free_air():
    from earphone_plugins.cellio.ur_robot import UrRtdeRobot

    with EmulatorProcess("cb3", loopback_for(os.getpid() + 1)) as emu:
        r = UrRtdeRobot(UrRtdeParams(host=emu.host, contact_timeout_s=0.5))
        try:
            assert r.series == "cb3" and r.control_rate_hz == 125
            assert r.moveUntilContact([0.0, 0.0, 0.01, 0.0, 0.0, 0.0]) is False  # ur_rtde's stripped call: True
            assert emu.state()["runtime_state"] == 2
            r.p = r.p.model_copy(update={"force_mode_gain_scaling": 0.5})  # ur_rtde strips it on CB3
            with pytest.raises(UserInputError, match="no gain scaling"):
                r.forceMode(r.getActualTCPPose(), [0, 0, 1, 0, 0, 0], [0.0] * 6, 2, [0.01] * 6)
        finally:
            r.close()

