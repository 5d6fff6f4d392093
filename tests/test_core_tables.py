"""One registry shape: named tables with the duplicate check and the did-you-mean, a plugin's own table
filled through its own hook per plugin manager, and a stage's ``check`` reported at validation with
FILE:LINE like every other recipe error."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from core_table_plugin import GRIPPERS, GripperPlugin, SuctionPlugin

from pipeline_core.errors import PluginError, RecipeError, UserInputError
from pipeline_core.plugins import load_plugins
from pipeline_core.recipe import load_recipe
from pipeline_core.tables import Table, UnknownName

TESTS = Path(__file__).resolve().parent


def test_a_table_refuses_a_key_twice_naming_both_providers():
    t: Table[str, int] = Table("widget")
    t.add("spanner", 1, "first (a 1.0)")
    with pytest.raises(PluginError, match=r"widget 'spanner' is registered twice: by first \(a 1.0\) and by "
                                          r"second \(b 2.0\)"):
        t.add("spanner", 2, "second (b 2.0)")
    assert t["spanner"] == 1 and t.provider("spanner") == "first (a 1.0)" and list(t) == ["spanner"]


def test_an_unknown_key_names_the_closest_and_the_installed_ones():
    t: Table[str, int] = Table("widget", sort_names=False)
    for n, k in enumerate(("spanner", "hammer")):
        t.add(k, n, "p")
    with pytest.raises(UnknownName) as ei:
        t.lookup("spaner")
    assert isinstance(ei.value, KeyError)
    assert str(ei.value) == ("unknown widget 'spaner'; did you mean 'spanner'? "
                             "(installed: spanner, hammer; see `pipeline plugins`)")
    with pytest.raises(UserInputError) as ui:
        t.require("hamer", "--widget")
    assert str(ui.value).startswith("--widget: unknown widget 'hamer'; did you mean 'hammer'?")
    with pytest.raises(UserInputError) as at:
        t.require("x", "tool", file="cell.yaml", line=4)
    assert str(at.value).startswith("cell.yaml:4:1: tool: unknown widget 'x' (installed: spanner, hammer")


def test_a_kind_scoped_key_looks_among_its_own_kind():
    t: Table[tuple[str, str], int] = Table("stage")
    t.add(("matcher", "centroid"), 1, "p")
    t.add(("scanner", "centroids"), 2, "p")
    msg = t.unknown(("matcher", "centriod"))
    assert msg.startswith("unknown matcher stage 'centriod'; did you mean 'centroid'? (installed: centroid;")
    with pytest.raises(PluginError, match=r"stage matcher/'centroid' is registered twice"):
        t.add(("matcher", "centroid"), 3, "q")


def test_a_plugins_own_table_is_filled_through_its_hook_per_manager():
    owner = GripperPlugin()
    plugins = load_plugins(extra=[("grippers", owner), ("suction", SuctionPlugin())])
    grippers = plugins.registry.table(GRIPPERS)
    assert list(grippers) == ["parallel", "suction"]  # call order: the declaring plugin's is tryfirst
    assert owner.seen_at_registration == ["parallel", "suction"]  # reachable from the register
    assert grippers.provider("suction") == "suction (local)"
    assert plugins.registry.table(GRIPPERS) is grippers  # collected once per manager
    other = load_plugins(extra=[("grippers", GripperPlugin())])
    assert list(other.registry.table(GRIPPERS)) == ["parallel"]  # no process-global table


def test_a_key_registered_twice_in_a_plugins_table_fails_the_load():
    with pytest.raises(PluginError, match=r"gripper 'parallel' is registered twice: by grippers \(local\) and by "
                                          r"copycat \(local\)"):
        load_plugins(extra=[("grippers", GripperPlugin()), ("copycat", SuctionPlugin("parallel", 5.0))])


def test_a_table_whose_hook_no_plugin_declares_is_a_plugin_error():
    plugins = load_plugins(extra=[("suction_only", object())])
    with pytest.raises(PluginError, match="no gripper table: no loaded plugin declares the hook "
                                          "pipeline_register_grippers"):
        plugins.registry.table(GRIPPERS)


RECIPE = """\
schema_version: 3
name: pick
stages:
  - kind: phase_executor
    plugin: gripper_pick
    params:
      gripper: sucton
      part_width_mm: 8
"""


def test_a_stage_check_reports_its_issues_at_validation_with_file_and_line(tmp_path):
    plugins = load_plugins(extra=[("grippers", GripperPlugin()), ("suction", SuctionPlugin())])
    r = tmp_path / "r.yaml"
    r.write_text(RECIPE)
    with pytest.raises(RecipeError) as ei:
        load_recipe(r, plugins.registry)
    assert [str(i) for i in ei.value.issues] == [
        f"{r}:7:16: stages.0.params.gripper: unknown gripper 'sucton'; did you mean 'suction'? "
        "(installed: parallel, suction; see `pipeline plugins`)"]
    r.write_text(RECIPE.replace("sucton", "suction").replace("width_mm: 8", "width_mm: 9.5"))
    with pytest.raises(RecipeError) as ei:
        load_recipe(r, plugins.registry)
    assert [str(i) for i in ei.value.issues] == [
        f"{r}:8:22: stages.0.params.part_width_mm: gripper 'suction' opens 9.0 mm, the part is 9.5 mm wide"]
    r.write_text(RECIPE.replace("sucton", "parallel"))
    assert load_recipe(r, plugins.registry).stage_params[0].gripper == "parallel"


def test_pipeline_validate_reports_a_stage_check_with_the_other_recipe_errors(tmp_path):
    r = tmp_path / "r.yaml"
    r.write_text(textwrap.dedent(RECIPE) + "expect:\n  bogus_max: 1\n")
    code = ("import sys, core_table_plugin as t; t.plugins_for_cli(); sys.argv = ['pipeline', 'validate', "
            f"{str(r)!r}]; from pipeline_core.cli import main; main()")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 2, out.stderr
    assert f"{r}:7:16: stages.0.params.gripper: unknown gripper 'sucton'; did you mean 'suction'?" in out.stderr
    assert f"{r}:10:3: expect.bogus_max: no stage or backend" in out.stderr  # reported together
    assert "Traceback" not in out.stderr
