"""The ur_rtde backend against a controller: the UR controller emulator (``pipeline serve ur-controller``,
started here on a loopback address of its own), or URSim / a real controller when EARPHONE_URSIM_HOST is set:

    docker run --rm -it -p 5900:5900 -p 6080:6080 -p 29999:29999 -p 30001-30004:30001-30004 \\
        universalrobots/ursim_e-series
    # power on and release the brakes in PolyScope (http://localhost:6080/vnc.html), then:
    EARPHONE_URSIM_HOST=127.0.0.1 .venv/bin/pytest tests/test_cellio_ursim.py tests/test_cellio_ur.py

The robot moves (5 mm): never point this at a real arm with anything in reach.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

HOST = os.environ.get("EARPHONE_URSIM_HOST")
pytest.importorskip("rtde_control")


@pytest.fixture(scope="module", params=["e-series", "cb3"] if not HOST else ["external"])
def robot(request):
    from earphone_plugins.cellio.params import UrRtdeParams
    from earphone_plugins.cellio.ur_robot import UrRtdeRobot
    from earphone_plugins.cellio.urctl.process import EmulatorProcess, loopback_for

    emu = None
    if not HOST:
        emu = EmulatorProcess(request.param, loopback_for(os.getpid() + 3 + len(request.param)))
    # an emulator on a loaded machine runs slower than real time: its moves may take longer than nominal
    margin = {} if HOST else {"move_timeout_margin_s": 30.0}
    r = UrRtdeRobot(UrRtdeParams(host=HOST or emu.host, watchdog_min_hz=10.0, **margin))
    yield r
    r.close()
    if emu is not None:
        print("emulator log:", emu.messages())  # shown with a failure
        emu.close()


def test_receive_is_finite_and_not_stopped(robot):
    assert len(robot.getActualTCPPose()) == 6 and np.all(np.isfinite(robot.getActualQ()))
    assert not robot.isProtectiveStopped()


def test_moveL_up_and_back_is_followed_to_the_target(robot):
    start = robot.getActualTCPPose()
    up = [*start[:2], start[2] + 0.005, *start[3:]]
    assert robot.moveL(up, 0.05, 0.5)
    assert abs(robot.getActualTCPPose()[2] - up[2]) < 2e-4
    assert robot.moveL(start, 0.05, 0.5)


def test_fixed_rate_loop_kicks_the_watchdog(robot):
    for _ in range(50):  # 0.1-0.4 s at 125-500 Hz, longer than the 10 Hz watchdog period
        t = robot.initPeriod()
        robot.speedL([0, 0, 0, 0, 0, 0], 0.5)
        robot.waitPeriod(t)
    robot.stopL(1.0)
    assert not robot.isProtectiveStopped()


def test_ik_fk_round_trip(robot):
    pose = robot.getActualTCPPose()
    q = robot.getInverseKinematics(pose)
    np.testing.assert_allclose(robot.getForwardKinematics(q)[:3], pose[:3], atol=1e-4)
