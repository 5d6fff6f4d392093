"""Phase II's probe strategies behind one interface: the two-tilt probe on a scripted rim contact, the
fallback to the wobble, the open registry (a strategy from an outside plugin, registered through the
assembly plugin's own hook and chosen by a recipe), and the probe block's errors."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from assembly_helpers import (
    TOOL_DOWN,
    FixedPredictor,
    RimContact,
    ScriptedRobot,
    ScriptedSensor,
    probe_strategies,
    scripted_ctx,
    six_phase_params,
)
from probe_fixture_plugin import FixedGuess, OutsidePlugin
from pydantic import ValidationError
from scipy.spatial.transform import Rotation

from earphone_plugins.assembly.control_loop import ControlLoop, pose_R
from earphone_plugins.assembly.params import SixPhaseParams
from earphone_plugins.assembly.phases import PhaseError, Phases
from earphone_plugins.assembly.probes.contract import ProbeStrategy
from earphone_plugins.assembly.probes.registry import STRATEGIES
from earphone_plugins.assembly.probes.two_tilt import theta_from_tilts, turn_wrench_z
from pipeline_core import hookimpl
from pipeline_core.errors import PluginError
from pipeline_core.plugins import get_plugins, load_plugins

ROOT = Path(__file__).resolve().parent.parent


def _probe(**kw):
    return six_phase_params().probe.model_copy(update=kw)


def _rim_cell(tmp_path, theta_true_deg, e_mm=0.8, params=None, hole=True):
    """The horn 0.5 mm over a face with a round hole whose axis lies e_mm away in the tool-frame direction
    θ; phase I lands it on the rim. The scripted contact gives its torques about the TCP, so the sensor
    origin is put there (tcp_in_sensor_mm 0)."""
    t = np.deg2rad(theta_true_deg)
    hole_xy = np.array([np.cos(t), -np.sin(t)]) * e_mm / 1000.0 if hole else np.array([0.05, 0.05])
    robot = ScriptedRobot([0.0, 0.0, 0.0005, *TOOL_DOWN[3:]])
    sensor = ScriptedSensor(robot, [RimContact(hole_xy, stiffness_n_per_mm=300.0)])
    ctx = scripted_ctx(robot, sensor, tmp_path)
    p = params or six_phase_params()
    p = p.with_tool(p.tool.model_copy(update={"tcp_in_sensor_mm": (0.0, 0.0, 0.0)}))
    loop = ControlLoop(ctx, ctx.guard, p)
    ph = Phases(loop, p, ctx, probe_strategies())
    ph.approach(np.zeros(3), hole_depth_mm=3.0)
    return robot, ctx, loop, ph


def _err(a, b):
    return abs((a - b + 180.0) % 360.0 - 180.0)


@pytest.mark.parametrize("theta_true", [0.0, 145.0, 250.0])
@pytest.mark.parametrize("e_mm", [0.4, 1.2])
def test_two_tilt_finds_theta_from_two_point_contacts(tmp_path, theta_true, e_mm):
    p = six_phase_params(probe=_probe(mode="two_tilt"))
    robot, ctx, loop, ph = _rim_cell(tmp_path, theta_true, e_mm, p)
    t0 = robot.robot_time_s()
    est = ph.estimate_theta(FixedPredictor([(theta_true + 3.0, 6.0)]))
    rec = ctx.state.phases[-1]
    assert rec["name"] == "II" and rec["probe_mode"] == "two_tilt" and rec["reprobes"] == 0
    assert len(rec["tilt_sides_deg"]) == 2 and rec["ends"] == 2  # two tilts, each rocked onto an end of the arc
    assert _err(est["theta_contact_deg"], theta_true) < 2.0  # eq. 1-2 on the contact points alone
    r = ph.m.horn_radius_m * 1000.0
    assert all(abs(x - r) < 0.2 for x in rec["contact_radius_mm"])  # point contacts on the rim (eq. 3)
    assert _err(est["theta_deg"], theta_true) < 3.0 and est["std_deg"] <= est["std_contact_deg"]
    assert robot.robot_time_s() - t0 < 0.35  # two short tilts, each back flat at 40°/s (the wobble takes 0.6 s)
    back = pose_R(robot.getActualTCPPose()) * Rotation.from_rotvec(TOOL_DOWN[3:]).inv()
    assert np.rad2deg(back.magnitude()) < 0.2  # back flat
    assert np.all(np.isfinite(est["wrench_phi"]))  # W_φ for the regressor: the contacts turned onto φ


def test_two_tilt_refused_falls_back_to_the_wobble(tmp_path):
    # no contact counts as an end of the supported arc: the two-tilt estimate is refused, the wobble decides
    never = six_phase_params().probe.two_tilt.model_copy(update={"min_swing_deg": 89.0})
    p = six_phase_params(probe=_probe(mode="two_tilt", fallback="wobble", two_tilt=never))
    robot, ctx, loop, ph = _rim_cell(tmp_path, 60.0, 0.8, p)
    model = FixedPredictor([(62.0, 8.0), (62.0, 8.0)])
    est = ph.estimate_theta(model)
    rec = ctx.state.phases[-1]
    assert rec["probe_mode"] == "wobble" and rec["reprobes"] == 1 and rec["tilt_deg"] == p.probe.tilt_deg
    refused = rec["refused_before"][0]
    assert refused.startswith("two_tilt: ") and "no tilt rocked onto an end" in refused
    assert model.calls == 1  # the refused two-tilt had no θ, so no W_φ to ask the regressor about
    assert _err(est["theta_deg"], 60.0) < 10.0


def test_two_tilt_without_a_hole_is_uncertain_and_says_why(tmp_path):
    p = six_phase_params(probe=_probe(mode="two_tilt"), max_reprobes=1)
    robot, ctx, loop, ph = _rim_cell(tmp_path, 0.0, params=p, hole=False)
    with pytest.raises(PhaseError, match=r"set 1 \(two_tilt, tilt 3.0°\).*set 2 \(two_tilt, tilt 4.5°\)"):
        ph.estimate_theta(FixedPredictor([(0.0, 2.0), (0.0, 2.0)]))


def test_two_tilt_geometry_on_known_contact_points():
    tt = six_phase_params().probe.two_tilt
    at = lambda deg, r=5.0: r * np.array([np.cos(np.deg2rad(deg)), np.sin(np.deg2rad(deg))])
    # hole towards 30°, ends of the supported arc at 30 ± 92°: tilt A (60°) rocks onto 122°, tilt B (-8°) onto -62°
    th, sd, text, fig = theta_from_tilts(60.0, at(122.0), 30.0 + 92.0 - 180.0 + 50.0, at(-62.0), 5.0, tt)
    assert th == pytest.approx(30.0) and sd == tt.std_floor_deg and fig["ends"] == 2 and "two ends" in text
    # the same across 0/360 and with the hole taking more than half the rim (ends nearer across the face)
    th, *_ = theta_from_tilts(20.0, at(95.0), -40.0, at(-95.0), 5.0, tt)
    assert _err(th, 0.0) < 1e-9
    # tilt A rested where it tilted (the face under it): only B's end, θ = that end less arc_half_deg
    th, sd, text, fig = theta_from_tilts(200.0, at(200.0), 20.0, at(100.0), 5.0, tt)
    assert th == pytest.approx(10.0) and sd == tt.std_floor_deg + tt.one_end_std_deg and "one end" in text
    # both rocked the same way, or a contact far inside the rim: refused
    assert np.isnan(theta_from_tilts(60.0, at(120.0), 10.0, at(60.0), 5.0, tt)[0])
    th, _, text, _ = theta_from_tilts(60.0, at(120.0), 0.0, at(-60.0, 1.0), 5.0, tt)
    assert np.isnan(th) and "not near the rim" in text


def test_a_rim_contact_turned_about_the_axis_is_the_contact_elsewhere_on_the_rim():
    def contact(deg):  # 5 N up on the rim point at deg (tool z down: F along -z), torque about the origin
        r = 0.005 * np.array([np.cos(np.deg2rad(deg)), np.sin(np.deg2rad(deg)), 0.0])
        F = np.array([0.3, -0.2, -5.0])
        F = Rotation.from_euler("z", deg, degrees=True).apply(F)
        return np.concatenate([F, np.cross(r, F)])
    assert np.allclose(turn_wrench_z(contact(20.0), 130.0), contact(150.0))


# ----------------------------------------------------------------------------- the open registry


def test_an_outside_plugins_strategy_is_registered_and_chosen(tmp_path):
    plugins = load_plugins(extra=[("outside", OutsidePlugin())])
    strategies = plugins.registry.table(STRATEGIES)
    assert {"wobble", "tilt_steps", "two_tilt", "fixed_guess"} <= set(strategies)
    assert strategies["fixed_guess"].provider == "outside (local)"
    assert strategies["wobble"].provider.startswith("assembly (earphone-cell ")
    # the recipe's params, validated against this plugin set: the outside key and its options are accepted
    model = plugins.registry.stage("phase_executor", "six_phase").params
    params = model.model_validate({"probe": {"mode": "fixed_guess", "fixed_guess": {"theta_deg": 33.0}}})
    with pytest.raises(ValidationError, match="did you mean 'fixed_guess'"):
        model.model_validate({"probe": {"mode": "fixed_gues", "fixed_guess": {"theta_deg": 33.0}}})
    with pytest.raises(ValidationError, match="theta_deg"):
        model.model_validate({"probe": {"mode": "fixed_guess", "fixed_guess": {"theta_deg": 400}}})
    # the stage factory of that plugin set builds an executor that knows the strategy; phase II uses it
    robot, ctx, loop, _ = _rim_cell(tmp_path, 120.0)
    executor = plugins.registry.stage("phase_executor", "six_phase").factory(params, ctx)
    assert "fixed_guess" in executor.strategies
    ph = Phases(loop, params, ctx, executor.strategies)
    est = ph.estimate_theta(FixedPredictor([(0.0, 180.0)]))  # the regressor abstains: the guess decides
    assert est["probe_mode"] == "fixed_guess" and est["theta_deg"] == pytest.approx(33.0) and est["guess_calls"] == 1
    assert isinstance(ph.strategy("fixed_guess"), ProbeStrategy)


def test_the_installed_plugin_set_does_not_know_an_outside_strategy():
    with pytest.raises(ValidationError) as ei:
        six_phase_params(probe={"mode": "fixed_guess"})
    msg = str(ei.value)
    assert "probe.mode" in msg and "unknown probe strategy 'fixed_guess'" in msg
    assert "installed: learned, tilt_steps, two_tilt, wobble" in msg
    with pytest.raises(ValidationError, match="did you mean 'two_tilt'"):
        six_phase_params(probe={"fallback": "two_tilts"})
    with pytest.raises(ValidationError, match="probe.fixed_guess"):  # no such strategy, no such block
        six_phase_params(probe={"fixed_guess": {"theta_deg": 33.0}})
    with pytest.raises(ValidationError, match="the block named by its key, probe.wobble"):
        six_phase_params(probe={"mode": "wobble", "options": {"rev_s": 1.0}})


def test_a_strategy_key_registered_twice_names_both_plugins():
    class Again:
        @hookimpl
        def pipeline_register_probe_strategies(self, register):
            register.strategy("wobble", factory=FixedGuess)

    twice = r"'wobble' is registered twice: by (again \(local\) and by assembly|assembly .* and by again)"
    with pytest.raises(PluginError, match=twice):
        load_plugins(extra=[("again", Again())])


# ----------------------------------------------------------------------------- the recipe schema


def _recipe(tmp_path, params: str) -> Path:
    path = tmp_path / "r.yaml"
    path.write_text(textwrap.dedent(f"""\
        extends: {ROOT / 'recipes' / 'right_housing.yaml'}
        schema_version: 3
        name: probe_keys
        stages:
          - name: assemble
            params:
        """) + textwrap.indent(params, " " * 6))
    return path


def _validate(path):
    return subprocess.run([sys.executable, "-m", "pipeline_core.cli", "validate", str(path)], capture_output=True,
                          text=True, cwd=ROOT, timeout=120)


def test_old_flat_probe_keys_name_their_new_place(tmp_path):
    path = _recipe(tmp_path, "probe_tilt_deg: 4.0\nwobble_rev_s: 3.0\nprobe_mode: tilt_steps\n")
    r = _validate(path)
    assert r.returncode == 2, r.stdout + r.stderr
    out = r.stdout + r.stderr
    assert f"{path}:7:7: stages.4.params.probe_tilt_deg: 'probe_tilt_deg' moved to 'probe.tilt_deg'" in out
    assert f"{path}:8:7: stages.4.params.wobble_rev_s: 'wobble_rev_s' moved to 'probe.wobble.rev_s'" in out
    assert "'probe_mode' moved to 'probe.mode'" in out


def test_an_unknown_probe_mode_is_refused_at_validation_with_the_closest_key(tmp_path):
    r = _validate(_recipe(tmp_path, "probe: {mode: wobbel}\n"))
    assert r.returncode == 2
    out = r.stdout + r.stderr
    assert ":7:" in out
    assert "stages.4.params.probe.mode: Value error, unknown probe strategy 'wobbel'; did you mean 'wobble'?" in out
    ok = _validate(_recipe(tmp_path, "probe: {mode: two_tilt, fallback: wobble, tilt_deg: 3.0}\n"))
    assert ok.returncode == 0, ok.stdout + ok.stderr


@pytest.mark.parametrize(("block", "where", "why"), [
    ("wobble: {rev_s: 50}", "probe.wobble.rev_s", "less than or equal to 20 (got 50)"),
    ("fixed_guess: {theta_deg: 400}", "probe.fixed_guess.theta_deg", "less than 360 (got 400)"),
])
def test_a_plugins_strategy_and_a_built_in_one_validate_their_blocks_alike(tmp_path, block, where, why):
    """The built-in wobble and the outside plugin's fixed_guess (tests/probe_fixture_plugin.py) each registered
    their params model; a recipe's bad option in either block is refused when the recipe is loaded, at its own
    line and column, in the same words."""
    from pipeline_core.recipe import RecipeError, load_recipe

    plugins = load_plugins(extra=[("outside", OutsidePlugin())])
    mode = block.split(":")[0]
    path = _recipe(tmp_path, f"probe:\n  mode: {mode}\n  {block}\n")
    with pytest.raises(RecipeError) as ei:
        load_recipe(path, plugins.registry, [])
    line = path.read_text().splitlines()[8]  # line 9: the block; the error points at the bad value
    col = line.index(block.split(": ")[-1].strip("}")) + 1
    assert f"{path}:9:{col}: stages.4.params.{where}: Input should be {why}" in str(ei.value)
    good = _recipe(tmp_path, f"probe:\n  mode: {mode}\n  {block.replace('50', '1.5').replace('400', '40')}\n")
    params = load_recipe(good, plugins.registry, []).stage_params[4]
    assert type(getattr(params.probe, mode)) is plugins.registry.table(STRATEGIES)[mode].params  # its own model
    # the installed plugin set knows no fixed_guess: neither the mode nor the block
    if mode == "fixed_guess":
        with pytest.raises(RecipeError, match="unknown probe strategy 'fixed_guess'"):
            load_recipe(good, get_plugins().registry, [])


def test_the_taught_contact_is_one_model_for_teach_and_the_executor():
    from earphone_plugins.learning.teach_params import TeachParams
    from earphone_plugins.parts.probe import ProbeParams

    ex, te = SixPhaseParams().probe, TeachParams().probe
    assert type(te) is ProbeParams and isinstance(ex, ProbeParams)
    shared = set(ProbeParams.model_fields)
    assert shared == {"tilt_deg", "force_n"} and ex.model_dump(include=shared) == te.model_dump()
    assert not shared & set(TeachParams.model_fields) - {"probe"}  # defined once: not also flat in teach
    assert not {f"probe_{k}" for k in shared} & set(SixPhaseParams.model_fields)  # nor flat in the executor
