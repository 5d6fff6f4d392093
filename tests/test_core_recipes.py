"""Recipe validation: every malformed recipe fails with exit 2 and the right PATH:LINE:COL."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from pipeline_core.errors import RecipeError
from pipeline_core.recipe import load_recipe

GOOD = """\
schema_version: 3
name: good
cell:
  robot: {plugin: paper_robot}
guard: {plugin: test_guard, params: {max_force_n: 40}}
stages:
  - kind: scanner
    plugin: grid_scan
    params: {size_mm: 4, pitch_mm: 1}
  - kind: matcher
    plugin: centroid
"""


def write(tmp_path: Path, text: str, name: str = "r.yaml") -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def issues_of(path, plugins, overrides=None) -> list[str]:
    with pytest.raises(RecipeError) as ei:
        load_recipe(path, plugins.registry, overrides)
    return [str(i) for i in ei.value.issues]


def test_good_recipe_loads_with_plugin_params_typed(tmp_path, fixture_plugins):
    loaded = load_recipe(write(tmp_path, GOOD), fixture_plugins.registry)
    assert loaded.stage_params[0].size_mm == 4.0
    assert loaded.stage_params[1].mode == "mean"  # plugin default filled in
    assert loaded.guard_params.max_force_n == 40


CASES = [
    # (id, recipe text, overrides, expected substring(s) of one issue: "LINE:COL: field: message")
    ("bad_yaml", "schema_version: 3\nname: [unclosed\n", None, ["r.yaml:3:1", "invalid YAML"]),
    ("not_a_mapping", "- 1\n- 2\n", None, ["r.yaml:1:1", "must be a mapping"]),
    ("wrong_type", GOOD.replace("seed", "x").replace("name: good", "name: good\nseed: many"), None,
     ["r.yaml:3:7: seed:", "integer"]),
    ("unknown_top_key", GOOD.replace("name: good", "name: good\nstagse: []"), None,
     ["r.yaml:3:1: stagse: unknown key 'stagse'; did you mean 'stages'?"]),
    ("unknown_param_key", GOOD.replace("size_mm: 4", "sise_mm: 4"), None,
     ["r.yaml:9:14: stages.0.params.sise_mm: unknown key 'sise_mm'; did you mean 'size_mm'?"]),
    ("param_out_of_range", GOOD.replace("size_mm: 4", "size_mm: -4"), None,
     ["r.yaml:9:23: stages.0.params.size_mm:", "greater than 0"]),
    ("unknown_plugin", GOOD.replace("plugin: centroid", "plugin: centriod"), None,
     ["r.yaml:11:13: stages.1.plugin: unknown matcher stage 'centriod'; did you mean 'centroid'?"]),
    ("unknown_backend", GOOD.replace("paper_robot", "papr_robot"), None,
     ["r.yaml:4:19: cell.robot.plugin: unknown robot backend 'papr_robot'; did you mean 'paper_robot'?"]),
    ("bad_stage_kind", GOOD.replace("kind: matcher", "kind: matchr"), None,
     ["r.yaml:10:11: stages.1.kind:", "'scanner', 'matcher', 'regressor' or 'phase_executor'"]),
    ("missing_required", GOOD.replace("name: good\n", ""), None, ["r.yaml:1:1: name: required field is missing"]),
    ("missing_stage_input", GOOD.replace("""  - kind: scanner
    plugin: grid_scan
    params: {size_mm: 4, pitch_mm: 1}
""", ""), None, ["r.yaml:7:5: stages.0:", "consumes 'scan', which no earlier stage produces"]),
    ("wrong_schema_version", GOOD.replace("schema_version: 3", "schema_version: 4"), None,
     ["r.yaml:1:17: schema_version: schema_version 4 is not supported; this pipeline reads 3"]),
    ("old_schema_version", GOOD.replace("schema_version: 3", "schema_version: 1"), None,
     ["r.yaml:1:17: schema_version: schema_version 1 is not supported; this pipeline reads 3; from 1: version 2 "
      "moved", "probe_tilt_deg -> probe.tilt_deg", "line_publish", "then write `schema_version: 2`",
      "; from 2: version 3 moved the tool"]),
    ("schema_version_2", GOOD.replace("schema_version: 3", "schema_version: 2"), None,
     ["r.yaml:1:17: schema_version: schema_version 2 is not supported; this pipeline reads 3; from 2: version 3 "
      "moved the tool and sensor geometry", "six_phase's tool_mass_kg -> tool.mass_kg",
      "tool_com_sensor_mm -> tool.com_in_sensor_mm", "teach's sensor_yaw_deg", "then write `schema_version: 3`"]),
    ("no_guard", GOOD.replace("guard: {plugin: test_guard, params: {max_force_n: 40}}\n", ""), None,
     ["r.yaml:4:3: cell.robot: a recipe that drives a robot must configure a safety guard"]),
    ("guard_param_too_high", GOOD.replace("max_force_n: 40", "max_force_n: 400"), None,
     ["r.yaml:5:51: guard.params.max_force_n:", "less than or equal to 130"]),
    ("empty_stages", GOOD.split("stages:")[0] + "stages: []\n", None, ["r.yaml:6:9: stages:", "at least 1 item"]),
    ("duplicate_stage_name", GOOD + "  - kind: matcher\n    plugin: centroid\n", None,
     ["stage name 'matcher' is used twice"]),
    ("bad_set_syntax", GOOD, ["stages.scanner.params.size_mm"],
     ["--set: stages.scanner.params.size_mm: expected KEY=VALUE"]),
    ("bad_set_item", GOOD, ["stages.scaner.params.size_mm=3"], ["no list item 'scaner'", "did you mean 'scanner'?"]),
    ("bad_set_value_type", GOOD, ["stages.scanner.params.size_mm=big"], ["--set stages.scanner.params.size_mm=big",
                                                                          "stages.0.params.size_mm"]),
    ("duplicate_key", GOOD.replace("name: good", "name: good\nname: again"), None,
     ["r.yaml:3:1", "duplicate key 'name'"]),
    ("params_not_mapping", GOOD.replace("params: {size_mm: 4, pitch_mm: 1}", "params: 7"), None,
     ["r.yaml:9:13: stages.0.params:", "valid dictionary"]),
]


@pytest.mark.parametrize("text,overrides,expected", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_malformed_recipe_is_located(tmp_path, fixture_plugins, text, overrides, expected):
    got = issues_of(write(tmp_path, text), fixture_plugins, overrides)
    joined = "\n".join(got)
    assert any(all(e in line for e in expected) for line in got), joined


def test_all_errors_reported_at_once(tmp_path, fixture_plugins):
    text = GOOD.replace("size_mm: 4", "sise_mm: 4").replace("plugin: centroid", "plugin: nope")
    text = text.replace("name: good", "name: good\nseed: x")
    got = issues_of(write(tmp_path, text), fixture_plugins)
    assert len(got) == 3, got
    assert {g.split(": ")[1].split(":")[0] for g in got} >= {"seed", "stages.0.params.sise_mm", "stages.1.plugin"}


def test_extends_merges_and_locates_child_errors(tmp_path, fixture_plugins):
    write(tmp_path, GOOD, "base.yaml")
    child = write(tmp_path, """\
        extends: base.yaml
        name: child
        stages:
          - kind: scanner
            params: {size_mm: 2}
        """, "child.yaml")
    loaded = load_recipe(child, fixture_plugins.registry)
    assert loaded.recipe.name == "child"
    assert loaded.stage_params[0].size_mm == 2 and loaded.stage_params[0].pitch_mm == 1
    assert [s.plugin for s in loaded.recipe.stages] == ["grid_scan", "centroid"]
    bad = write(tmp_path, "extends: base.yaml\nstages:\n  - kind: scanner\n    params: {size_mm: 0}\n", "bad.yaml")
    got = issues_of(bad, fixture_plugins)
    assert any(g.startswith(f"{bad}:4:23: stages.0.params.size_mm") for g in got), got
    # an error that lives in the base is reported at the base's line
    write(tmp_path, GOOD.replace("pitch_mm: 1", "pitch_mm: -1"), "base2.yaml")
    got = issues_of(write(tmp_path, "extends: base2.yaml\nname: c\n", "c2.yaml"), fixture_plugins)
    assert any("base2.yaml:9:36: stages.0.params.pitch_mm" in g for g in got), got


def test_extends_cycle_and_missing_base(tmp_path, fixture_plugins):
    write(tmp_path, "extends: b.yaml\n" + GOOD, "a.yaml")
    write(tmp_path, "extends: a.yaml\n" + GOOD, "b.yaml")
    got = issues_of(tmp_path / "a.yaml", fixture_plugins)
    assert any("cycle in extends" in g and "a.yaml -> " in g for g in got), got
    got = issues_of(write(tmp_path, "extends: nowhere.yaml\n" + GOOD, "m.yaml"), fixture_plugins)
    assert any("m.yaml:1:10: extends: base recipe 'nowhere.yaml' not found" in g for g in got), got


def test_set_overrides_by_name_and_index(tmp_path, fixture_plugins):
    p = write(tmp_path, GOOD)
    loaded = load_recipe(p, fixture_plugins.registry, ["stages.scanner.params.size_mm=7", "stages.1.params.mode=median",
                                                       "seed=5"])
    assert loaded.stage_params[0].size_mm == 7
    assert loaded.stage_params[1].mode == "median"
    assert loaded.recipe.seed == 5


def test_missing_file(tmp_path, fixture_plugins):
    got = issues_of(tmp_path / "absent.yaml", fixture_plugins)
    assert got == [f"{tmp_path / 'absent.yaml'}: file not found"]


def test_inherited_relative_paths_resolve_against_the_base_file(tmp_path, fixture_plugins):
    base_dir = tmp_path / "base"
    base_dir.mkdir()
    (base_dir / "data.csv").write_text("x\n")
    child_dir = tmp_path / "child"
    child_dir.mkdir()
    from pipeline_core.recipe_yaml import rebase_inherited_paths
    from pipeline_core.yamlpos import Mark

    data = {"stages": [{"params": {"data": "data.csv", "other": "not-a-file.csv"}}]}
    pos = {("stages", 0, "params", "data"): Mark(str(base_dir / "base.yaml"), 3, 3),
           ("stages", 0, "params", "other"): Mark(str(base_dir / "base.yaml"), 4, 3)}
    rebase_inherited_paths(data, pos, child_dir / "child.yaml")
    assert data["stages"][0]["params"]["data"] == str((base_dir / "data.csv").resolve())
    assert data["stages"][0]["params"]["other"] == "not-a-file.csv"  # left for the plugin to report
    # a value written in the recipe being run stays relative to it
    data = {"stages": [{"params": {"data": "data.csv"}}]}
    rebase_inherited_paths(data, {("stages", 0, "params", "data"): Mark(str(child_dir / "child.yaml"), 3, 3)},
                            child_dir / "child.yaml")
    assert data["stages"][0]["params"]["data"] == "data.csv"
