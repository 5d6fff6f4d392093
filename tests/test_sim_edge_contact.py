"""The held horn pressed onto the hole's edge: the convex collider reports no spurious deep contact.

The sim runs the convex collider with ccd_tolerance 1e-9 m. On MuJoCo 3.x MuJoCo's default (1e-6 m, as large as
these parts' micrometre penetrations) made the cylinder-on-box-ring contact at the edge of a tilted housing come
out up to 0.5 mm too deep now and then: a 60-200 N force pop that tripped the guard. MuJoCo 4.2 (the locked
version) changed the collider: both tolerances now give the same micrometre depths, measured below. The tight
tolerance stays, since it costs nothing here and guards against that failure if a collider changes again.
"""

import numpy as np
import pytest
from sim_helpers import QUIET_FT, TOOL_DOWN_RV, make_cell, pick_horn, push_down


def _edge_penetrations_mm(side: str, **robot_params) -> np.ndarray:
    world, robot, ft = make_cell(ft=QUIET_FT, scene={"housing_pose": "pose2"}, **robot_params)  # pitched -4°, yaw -30°
    pick_horn(world, robot)
    c = world.truth()["T_base_housing_mm"][side][:3, 3] / 1000.0
    out = []
    for a in np.radians(np.arange(0, 360, 30)):
        off = 0.0007 * np.array([np.cos(a), np.sin(a), 0.0])  # 0.7 mm off the axis: the rim rests on the edge
        assert robot.moveL([*(c + off + [0, 0, 0.0004]), *TOOL_DOWN_RV], 0.05, 0.5)
        ft.bias()
        world.max_horn_penetration_m = 0.0
        push_down(robot, ft, 5.0, 0.15)
        out.append(world.max_horn_penetration_m * 1000.0)
        assert robot.moveL([*(c + off + [0, 0, 0.001]), *TOOL_DOWN_RV], 0.05, 0.5)
        assert not robot.isProtectiveStopped()
    return np.asarray(out)


@pytest.mark.parametrize("side", ["left", "right"])
def test_edge_contact_depth_stays_physical(side):
    pen = _edge_penetrations_mm(side)
    assert np.all(pen > 0)  # it did touch everywhere
    assert pen.max() < 0.015, pen.round(4)  # 5 N on a stiff edge: micrometres, never tens of micrometres


def test_the_default_collider_tolerance_now_gives_the_same_depths():
    """Same presses with MuJoCo's default tolerance: on MuJoCo 4.2 as physical as with the sim's 1e-9 m, and
    press by press within a micrometre of it (on 3.x some came out 0.03-0.5 mm deep)."""
    default = _edge_penetrations_mm("right", ccd_tolerance_m=1e-6)
    tight = _edge_penetrations_mm("right")
    assert np.all(default > 0) and default.max() < 0.015, default.round(4)
    assert np.abs(default - tight).max() < 0.001, (default - tight).round(4)
