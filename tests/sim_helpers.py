"""Helpers for the sim tests: a world with its robot, sensor and scanner; a pick routine."""

from __future__ import annotations

import numpy as np

from earphone_plugins.sim.cell import make_cell as _make_cell
from earphone_plugins.sim.params import SimLaserParams
from pipeline_core.variant import Variant

QUIET_FT = {"noise_std": (0,) * 6, "bias_initial_max": (0,) * 6, "bias_drift_per_sqrt_s": (0,) * 6,
            "resolution": (1e-6,) * 6}
TOOL_DOWN_RV = [0.0, np.pi, 0.0]  # rotation pi about y: tool z along base -z


def make_cell(seed: int = 0, variant: Variant | None = None, ft: dict | None = None, first_brace: int = 0,
              scene: dict | None = None, **robot_params):
    """World, sim_ur5 and sim_gamma; ``scene``: the world's scene params (sim_ur5's ``scene:`` block)."""
    robot = {**robot_params, "scene": scene} if scene else robot_params
    c = _make_cell(seed, variant, robot=robot, ft=ft, first_brace=first_brace)
    return c.world, c.robot, c.ft_sensor


def laser_params(**kw) -> SimLaserParams:
    return SimLaserParams(**kw)


def pick_horn(world, robot) -> None:
    """Above the nest, down to the grasp pose, close, lift 30 mm."""
    hp = world.truth()["T_base_horn_mm"][:3, 3] / 1000.0
    assert robot.moveL([*(hp + [0, 0, 0.03]), *TOOL_DOWN_RV], 1.0, 3.0)
    assert robot.moveL([*hp, *TOOL_DOWN_RV], 0.05, 0.5)
    robot.setStandardDigitalOut(0, True)
    assert world.grasped
    assert robot.moveL([*(hp + [0, 0, 0.03]), *TOOL_DOWN_RV], 0.1, 0.5)


def over_housing(world, robot, side: str = "left", height_m: float = 0.0005, dx_m: float = 0.0) -> np.ndarray:
    """Move the held horn's bottom ``height_m`` above the hole centre; returns the hole centre (m)."""
    H = world.truth()["T_base_housing_mm"][side]
    c = H[:3, 3] / 1000.0
    assert robot.moveL([*(c + [dx_m, 0, 0.01]), *TOOL_DOWN_RV], 0.5, 2.0)
    assert robot.moveL([*(c + [dx_m, 0, height_m]), *TOOL_DOWN_RV], 0.05, 0.5)
    return c


def push_down(robot, sensor, force_n: float, duration_s: float, vmax_m_s: float = 0.004) -> list:
    """Simple force loop with speedL: descend until contact, then hold ``force_n`` down. Returns samples."""
    out = []
    t0 = robot.robot_time_s()
    while robot.robot_time_s() - t0 < duration_s:
        c = robot.initPeriod()
        s = sensor.read()
        out.append(s)
        fz_up = -s.wrench[2]  # the environment pushes the tool up: sensor z points down the tool
        v = -vmax_m_s if fz_up < 0.3 else -1e-4 * (force_n - fz_up)
        robot.speedL([0, 0, float(v), 0, 0, 0], 2.0, robot.control_period_s)
        robot.waitPeriod(c)
    return out
