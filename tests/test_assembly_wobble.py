"""Phase II's wobble probe: the support pattern estimator and the probe on a scripted rim contact."""

from __future__ import annotations

import numpy as np
import pytest
from assembly_helpers import (
    TOOL_DOWN,
    RimContact,
    ScriptedRobot,
    ScriptedSensor,
    probe_strategies,
    scripted_ctx,
    six_phase_params,
)
from scipy.spatial.transform import Rotation

from earphone_plugins.assembly.control_loop import ControlLoop, pose_R
from earphone_plugins.assembly.phases import Phases
from earphone_plugins.assembly.probes.wobble import support_arc, wobble


def _pattern(hole_deg: float, half_width_deg: float, n: int = 500, chatter_deg: float = 3.0, seed: int = 0):
    """One revolution of samples: 5 N where the rim rests, 0 over the hole, chatter at the two edges."""
    rng = np.random.default_rng(seed)
    psi = np.deg2rad(np.linspace(0.0, 359.0, n) + 17.0)
    d = np.rad2deg(np.abs(np.angle(np.exp(1j * (psi - np.deg2rad(hole_deg))))))
    unsup = d < half_width_deg
    edge = np.abs(d - half_width_deg) < chatter_deg
    unsup = np.where(edge, rng.random(n) < 0.5, unsup)
    f = np.where(unsup, 0.0, 5.0) + rng.normal(0.0, 0.05, n)
    return np.angle(np.exp(1j * psi)), f  # wrapped to (-π, π] as the probe reports it


@pytest.mark.parametrize("hole_deg", [0.0, 100.0, 215.0, 359.0])
def test_support_arc_finds_the_centre_of_the_unsupported_arc(hole_deg):
    psi, f = _pattern(hole_deg, 60.0)
    a = support_arc(psi, f)
    assert abs((a["theta_deg"] - hole_deg + 180.0) % 360.0 - 180.0) < 3.0
    assert a["unsupported_frac"] == pytest.approx(120.0 / 360.0, abs=0.03)
    assert a["n_arcs"] == 1
    assert 0.0 < a["std_deg"] < 5.0  # the chatter at the edges, a few degrees


def test_support_arc_counts_separate_arcs_and_ignores_blips():
    psi, f = _pattern(90.0, 50.0)
    blip = np.abs(np.angle(np.exp(1j * (psi - np.deg2rad(270.0))))) < np.deg2rad(2.0)  # a 4° dropout: chatter
    a = support_arc(psi, np.where(blip, 0.0, f))
    assert a["n_arcs"] == 1
    gap = np.abs(np.angle(np.exp(1j * (psi - np.deg2rad(270.0))))) < np.deg2rad(30.0)  # a real second hole side
    b = support_arc(psi, np.where(gap, 0.0, f))
    assert b["n_arcs"] == 2
    assert abs((b["theta_deg"] - 90.0 + 180.0) % 360.0 - 180.0) < 2.0  # the larger arc decides the centre


def test_support_arc_without_a_pattern_is_maximally_uncertain():
    psi, _ = _pattern(0.0, 60.0)
    flat = support_arc(psi, np.full(len(psi), 5.0))  # supported all round: no hole side
    assert np.isnan(flat["theta_deg"]) and flat["std_deg"] == 180.0
    part = support_arc(psi[:200], _pattern(0.0, 60.0)[1][:200])  # the sweep did not go round
    assert np.isnan(part["theta_deg"])
    bad = support_arc(psi, np.where(np.arange(len(psi)) == 7, np.nan, 5.0))
    assert np.isnan(bad["theta_deg"])


def test_wobble_rolls_once_round_and_comes_back_flat(tmp_path):
    t = np.deg2rad(120.0)
    hole = np.array([np.cos(t), -np.sin(t)]) * 0.8e-3  # tool z down: tool y = -base y
    robot = ScriptedRobot([0.0, 0.0, -0.00002, *TOOL_DOWN[3:]])
    sensor = ScriptedSensor(robot, [RimContact(hole, stiffness_n_per_mm=300.0)])
    ctx = scripted_ctx(robot, sensor, tmp_path, None)
    p = six_phase_params()
    loop = ControlLoop(ctx, ctx.guard, p)
    ph = Phases(loop, p, ctx, probe_strategies())
    loop.hold(0.02)
    R_flat = pose_R(loop.pose())
    t0 = robot.robot_time_s()
    res = wobble(ph.m, R_flat, p.probe.tilt_deg, p.probe.wobble)
    sweep_s = (1.0 + p.probe.wobble.overlap_deg / 360.0) / p.probe.wobble.rev_s
    assert robot.robot_time_s() - t0 == pytest.approx(sweep_s + 2 * p.probe.wobble.ramp_s, abs=0.01)
    un = np.unwrap(res["psi"])
    assert un[-1] - un[0] > np.deg2rad(330.0)  # read all the way round, from the measured orientation
    a = support_arc(res["psi"], res["fz"])
    assert abs((a["theta_deg"] - 120.0 + 180.0) % 360.0 - 180.0) < 10.0
    assert np.max(res["fz"]) <= p.probe.wobble.force_max_n + 3.0  # the reference gives way above the ceiling
    back = pose_R(robot.getActualTCPPose()) * Rotation.from_rotvec(TOOL_DOWN[3:]).inv()
    assert np.rad2deg(back.magnitude()) < 0.3


def test_support_plot_draws_the_wobble_pattern_or_nothing():
    from earphone_plugins.assembly.report import support_plot

    prof = [5.0] * 16 + [0.0] * 8
    png = support_plot([{"name": "I"}, {"name": "II", "support_fz_per_15deg_n": prof, "theta_contact_deg": 300.0,
                                        "theta_regressor_deg": 305.0, "theta_deg": 302.0}])
    assert png is not None and png[:8] == b"\x89PNG\r\n\x1a\n"
    assert support_plot([{"name": "II", "theta_deg": 10.0}]) is None  # tilt steps: no pattern to draw
    assert support_plot([]) is None


class SidePush:
    """A constant push on the horn along base +x (N), as a wrist sensor reads it (tool frame)."""

    def __init__(self, force_n: float):
        self.force_n = force_n

    def __call__(self, robot) -> np.ndarray:
        return np.concatenate([robot.rot.inv().apply([self.force_n, 0.0, 0.0]), np.zeros(3)])


@pytest.mark.parametrize("period_s", [0.002, 0.008])
def test_the_wobble_yields_across_the_axis_through_the_rate_scaled_damping(tmp_path, period_s):
    """Across the hole's axis the wobble follows the contact force through the admittance damping the contact
    phases use: at a CB3's 125 Hz twice the gains' damping (contact_reference_rate_hz 250), so a side push
    moves the horn half as fast as at 500 Hz."""
    robot = ScriptedRobot([0.0, 0.0, 0.001, *TOOL_DOWN[3:]])
    robot.control_period_s = period_s
    sensor = ScriptedSensor(robot, [SidePush(3.0)])
    ctx = scripted_ctx(robot, sensor, tmp_path, None)
    p = six_phase_params()
    loop = ControlLoop(ctx, ctx.guard, p)
    ph = Phases(loop, p, ctx, probe_strategies())
    x0, t0 = robot.pos[0], robot.robot_time_s()
    wobble(ph.m, pose_R(loop.pose()), p.probe.tilt_deg, p.probe.wobble)
    speed_mm_s = (robot.pos[0] - x0) * 1000.0 / (robot.robot_time_s() - t0)
    scale = 1.0 / p.contact_scale(period_s)  # 2 at 8 ms, 1 at 2 ms
    assert scale == pytest.approx(2.0 if period_s == 0.008 else 1.0)
    assert speed_mm_s == pytest.approx(1000.0 * 3.0 / (p.gains.damping[0] * scale), rel=0.05)
