"""Phase II from the learning (issue 14, decision 5): ``probe.mode: learned`` makes two short tilts, asks the
regressor about each tilt's wrench, and its uncertainty gate decides when the wobble probes again; the teach
protocol ``phase2`` makes exactly the probes the executor makes. On the scripted rim contact (a face with a
round hole at a known θ) and on the pure gate."""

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

from earphone_plugins.assembly.control_loop import ControlLoop
from earphone_plugins.assembly.fusion import FusionLimits, GateLimits, combine_predictions, fuse_theta, gate_theta
from earphone_plugins.assembly.phases import Phases
from earphone_plugins.assembly.primitives import pose_above
from earphone_plugins.learning.teach_params import TeachParams
from earphone_plugins.learning.teach_phase2 import teach_phase2
from pipeline_core.tool import ToolSpec

HOLE_XY_M = np.array([0.01, -0.02])


def _err(a, b):
    return abs((a - b + 180.0) % 360.0 - 180.0)


def _params(**probe):
    base = six_phase_params()
    return base.model_copy(update={"probe": base.probe.model_copy(update={"mode": "learned", **probe})}).with_tool(
        ToolSpec(tcp_in_sensor_mm=(0.0, 0.0, 0.0)))


def _cell(tmp_path, start_xy_m, p):
    """The scripted face with its hole at HOLE_XY_M, the horn (tool down) above ``start_xy_m``, the loop's
    task frame at the hole (as the executor's, axes of the base: {H} = base turned by nothing)."""
    robot = ScriptedRobot([*np.asarray(start_xy_m, float).tolist(), 0.004, *TOOL_DOWN[3:]])
    sensor = ScriptedSensor(robot, [RimContact(HOLE_XY_M, stiffness_n_per_mm=300.0)])
    ctx = scripted_ctx(robot, sensor, tmp_path)
    loop = ControlLoop(ctx, ctx.guard, p)
    from scipy.spatial.transform import Rotation

    loop.set_task_frame([*HOLE_XY_M, 0.0], Rotation.identity())
    return robot, ctx, loop, Phases(loop, p, ctx, probe_strategies())


def _on_rim(tmp_path, theta_tool_deg, rho_mm, p):
    """The executor's way onto the rim: over the hole off by ρ so that O' lies at ``theta_tool_deg`` in the
    tool frame (tool y is base -y), down to the approach height, tare, phase I."""
    t = np.deg2rad(theta_tool_deg)
    off = -np.array([np.cos(t), -np.sin(t)]) * rho_mm / 1000.0  # the horn axis O, from O'
    robot, ctx, loop, ph = _cell(tmp_path, HOLE_XY_M + off, p)
    from earphone_plugins.assembly.control_loop import pose_R

    loop.move_to(pose_above(np.array([*off, 0.0]), pose_R(TOOL_DOWN), p.approach_height_mm), p.grasp_speed_mm_s,
                 tol_mm=0.01, tol_deg=0.02)
    loop.tare()
    contact = ph.approach(np.zeros(3), 3.0)
    assert contact["position_error"]
    return robot, ctx, loop, ph


class TiltFramePredictor:
    """A regressor that knows the answer: θ seen from each tilt's side (θ − ψ, the rows' frames), with a
    fixed std; ``theta_deg`` in the tool frame, the sides from a first, identical run (the scripted cell is
    deterministic)."""

    method = "scripted"

    def __init__(self, theta_deg, psis_deg, std_deg):
        self.theta = theta_deg
        self.answers = [(theta_deg - s) % 360.0 for s in psis_deg]
        self.std = std_deg
        self.calls = 0

    def predict(self, rows):
        self.calls += 1
        if len(rows) == 1:  # the wobble's W_φ, sensor frame = tool frame here
            return np.array([self.theta]), np.array([self.std])
        assert len(rows) == len(self.answers)
        return np.asarray(self.answers, float), np.full(len(rows), self.std, float)


def _sides(tmp_path, theta_true, rho_mm, p):
    """The tilt sides ψ the learned probe takes for this placement (a run of its own)."""
    robot, ctx, loop, ph = _on_rim(tmp_path / "sides", theta_true, rho_mm, p)
    from earphone_plugins.assembly.control_loop import pose_R

    return [x["psi_deg"] for x in ph.probe_once("learned", pose_R(loop.pose()), p.probe.tilt_deg, 0).probes]


def _truth(tmp_path, theta_deg, rho_mm, p, std_deg, theta_true=None):
    return TiltFramePredictor(theta_deg, _sides(tmp_path, theta_deg if theta_true is None else theta_true,
                                                 rho_mm, p), std_deg)


@pytest.mark.parametrize("theta_true", [20.0, 200.0, 300.0])
def test_learned_two_tilts_give_theta_and_a_row_per_tilt(tmp_path, theta_true):
    p = _params(fallback="wobble")
    model = _truth(tmp_path, theta_true + 2.0, 0.8, p, 4.0, theta_true)
    robot, ctx, loop, ph = _on_rim(tmp_path, theta_true, 0.8, p)
    t0 = robot.robot_time_s()
    est = ph.estimate_theta(model)
    rec = ctx.state.phases[-1]
    assert rec["probe_mode"] == "learned" and rec["probe_fallback"] is False and rec["fallback_reason"] == ""
    assert rec["gate"] == "certain" and rec["reprobes"] == 0
    assert [x["kind"] for x in rec["probes"]] == ["tilt", "tilt"]  # at most two short tilts, nothing else
    assert len(rec["theta_regressor_probes_deg"]) == 2 and model.calls == 1  # both tilts asked in one call
    assert _err(est["theta_contact_deg"], theta_true) < 3.0  # the scripted contact at a known θ
    assert _err(est["theta_deg"], theta_true) < 3.0
    assert robot.robot_time_s() - t0 < 0.35  # the wobble alone takes 0.6 s


def test_an_uncertain_prediction_falls_back_to_the_wobble_and_says_why(tmp_path):
    p = _params(fallback="wobble")
    model = _truth(tmp_path, 121.0, 0.8, p, 40.0, 120.0)  # agrees, but its std is over the gate's 25°
    robot, ctx, loop, ph = _on_rim(tmp_path, 120.0, 0.8, p)
    t0 = robot.robot_time_s()
    est = ph.estimate_theta(model)
    rec = ctx.state.phases[-1]
    assert rec["probe_mode"] == "wobble" and rec["probe_fallback"] is True
    assert rec["fallback_reason"].startswith("learned: ") and "regressor std" in rec["fallback_reason"]
    assert [x["kind"] for x in rec["probes"]] == ["wobble"]
    assert len(est["attempts"]) == 2 and est["attempts"][0]["gate"] != "certain"
    assert _err(est["theta_deg"], 120.0) < 10.0
    assert robot.robot_time_s() - t0 > 0.6  # the two tilts, then the wobble


def test_a_prediction_that_disagrees_with_the_contact_falls_back(tmp_path):
    p = _params(fallback="wobble")
    model = _truth(tmp_path, 160.0, 0.8, p, 3.0, 120.0)  # certain, but 40° off the contact (gate: 20°)
    robot, ctx, loop, ph = _on_rim(tmp_path, 120.0, 0.8, p)
    est = ph.estimate_theta(model)
    rec = ctx.state.phases[-1]
    assert rec["probe_fallback"] is True and "disagree" in rec["fallback_reason"]
    assert est["probe_mode"] == "wobble"


def test_without_a_fallback_the_gate_only_reports(tmp_path):
    p = _params()
    model = _truth(tmp_path, 121.0, 0.8, p, 40.0, 120.0)
    robot, ctx, loop, ph = _on_rim(tmp_path, 120.0, 0.8, p)
    est = ph.estimate_theta(model)
    assert est["probe_mode"] == "learned" and est["probe_fallback"] is False and "regressor std" in est["gate"]


def test_a_model_taught_on_the_probes_is_not_asked_about_another_strategys_wrench():
    from types import SimpleNamespace

    from earphone_plugins.assembly.phases import taught_on_probes

    def model(*protocols):
        return SimpleNamespace(meta={"data": {"files": [{"sidecar": {"params": {"protocol": x}}} for x in protocols]}})
    assert taught_on_probes(model("phase2", "phase2"))
    assert not taught_on_probes(model("press")) and not taught_on_probes(model("phase2", "press"))
    assert not taught_on_probes(SimpleNamespace()) and not taught_on_probes(model())


def test_the_gate_on_known_numbers():
    lim, g = FusionLimits(), GateLimits(regressor_std_max_deg=10.0, contact_agree_max_deg=20.0,
                                        probes_agree_max_deg=25.0)
    th, sd, spread = combine_predictions([100.0, 104.0], [5.0, 5.0])
    assert th == pytest.approx(102.0) and spread == pytest.approx(4.0) and sd == pytest.approx(np.hypot(5 / 2**0.5, 2))
    certain = fuse_theta(98.0, 10.0, th, sd, lim)
    assert gate_theta(certain, 98.0, spread, g) == []
    wide = fuse_theta(98.0, 10.0, 102.0, 12.0, lim)  # std over the gate: uncertain, though fusion accepts it
    assert wide.ok and gate_theta(wide, 98.0, 0.0, g) == ["regressor std 12.0° > 10.0°"]
    apart = fuse_theta(70.0, 10.0, 102.0, 4.0, lim)  # 32° from the contact (fusion's limit is 60°)
    assert apart.ok and any("disagree by 32.0°" in r for r in gate_theta(apart, 70.0, 0.0, g))
    assert any("differ by 30.0°" in r for r in gate_theta(certain, 98.0, 30.0, g))
    assert any("no contact estimate" in r for r in gate_theta(fuse_theta(np.nan, 180.0, 102.0, 4.0, lim), np.nan,
                                                             0.0, g))
    abstains = fuse_theta(98.0, 10.0, 0.0, 120.0, lim)
    assert any("no regressor prediction" in r for r in gate_theta(abstains, 98.0, 0.0, g))
    # across 0/360; a non-finite prediction is left out
    th, sd, spread = combine_predictions([358.0, 4.0, np.nan], [3.0, 3.0, 1.0])
    assert _err(th, 1.0) < 1e-9 and spread == pytest.approx(6.0)
    assert np.isnan(combine_predictions([np.nan], [1.0])[0])


def test_teach_phase2_makes_the_probes_the_executor_makes(tmp_path):
    """The same placement taught and assembled: the same probe list (the probes' kind, sides, pivots, tilt,
    force and timing), and teach's label is the θ the executor acts on."""
    p = _params(fallback="wobble")
    phi_deg, rho_mm = 250.0, 0.7
    # teach: horn axis ρ from O' towards φ (base = {H} axes): O' lies at 180° + φ in {H}, tool y = -y_H
    robot, ctx, loop, ph = _cell(tmp_path / "teach", HOLE_XY_M, p)
    T_base_H = np.eye(4)
    T_base_H[:2, 3] = HOLE_XY_M * 1000.0
    tp = TeachParams(protocol="phase2", n_points=1, start_deg=phi_deg, offset_mm=rho_mm)
    result, records = teach_phase2(ph, T_base_H, tp, 3.0)
    assert result.kind == ["tilt_A", "tilt_B"] and len(result.wrench) == 2
    theta_taught = records[0]["theta_tool_deg"]  # the θ the executor acts on, in the tool frame
    assert _err(theta_taught, -(phi_deg + 180.0)) < 1.0
    # each row's label is θ seen from its tilt side (its frame turned by ψ), as phase II turns it back
    psis = [x["psi_deg"] for x in records[0]["probes"]]
    assert np.allclose([_err(t + s, theta_taught) for t, s in zip(result.theta_deg, psis)], 0.0, atol=1e-3)
    assert result.turned == pytest.approx(psis)
    taught = records[0]["probes"]
    # the executor on the same placement
    robot2, ctx2, loop2, ph2 = _on_rim(tmp_path / "run", theta_taught, rho_mm, p)
    est = ph2.estimate_theta(TiltFramePredictor(theta_taught, [x["psi_deg"] for x in taught], 4.0))
    ran = est["probes"]
    assert [x["kind"] for x in ran] == [x["kind"] for x in taught] == ["tilt", "tilt"]
    for a, b in zip(taught, ran):
        assert {k: v for k, v in a.items() if k not in ("psi_deg", "pivot_deg")} == \
            {k: v for k, v in b.items() if k not in ("psi_deg", "pivot_deg")}
        # the same decisions on contacts reached by slightly other paths (teach comes over from the transfer height)
        assert _err(a["psi_deg"], b["psi_deg"]) < 5.0 and _err(a["pivot_deg"], b["pivot_deg"]) < 5.0
    assert np.allclose(np.asarray(est["regressor_rows"]), result.wrench, atol=0.05)  # the rows the regressor saw


def test_a_tilt_that_sinks_into_the_hole_stops_and_the_wobble_decides(tmp_path):
    """Barely off the hole (ρ 0.08 mm, the rim on a sliver of the face): a tilt lets the horn sink over the
    hole's edge; it stops there and lifts back flat, there is no second tilt, and the wobble decides from where
    phase I left the horn — nothing pressed into the hole's wall, no guard trip."""
    base = _params(fallback="wobble")
    # the scripted face is a stiff spring without the hole's wall: the horn sinks less than in the MuJoCo cell
    p = base.model_copy(update={"probe": base.probe.model_copy(update={
        "two_tilt": base.probe.two_tilt.model_copy(update={"max_sink_mm": 0.03})})})
    robot, ctx, loop, ph = _on_rim(tmp_path, 75.0, 0.08, p)
    z_I = ph.m.phase_I["z_contact_m"]
    est = ph.estimate_theta(_truth(tmp_path, 75.0, 0.08, p, 4.0))
    first = est["attempts"][0]
    assert "sank" in first["pattern"] and first["sank_mm"] > p.probe.two_tilt.max_sink_mm
    assert [x.get("stopped", False) for x in first["probes"]] == [True, False]  # the second is not made
    assert est["probe_mode"] == "wobble" and est["probe_fallback"] is True and "sank" in est["fallback_reason"]
    assert est["drift_before_mm"] >= 0.0
    assert ctx.state.safety_events == [] and not robot.stopped
    assert abs(ph.m.phase_I["z_contact_m"] - z_I) < 1e-12
